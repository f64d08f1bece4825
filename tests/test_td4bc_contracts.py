"""TD4BC's contracts, stated one by one: the documented defaults (thesis §4.4 and Tables 6.1-6.2), that every
constructor argument reaches the model, the import-path resolution of ``action_mask_fn``, the sampled and the
expected target value, the actor's lambda and losses with and without BC, epsilon-greedy acting and what a
save leaves out.

Written for the mutation benchmark (docs/mutation.md): each test states a behaviour that a silent bug in
``sb3_offline/td4bc/td4bc.py`` would break.
"""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pandas as pd
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.logger import Logger, configure

from sb3_offline import TD4BC
from sb3_offline.td4bc.policies import MlpPolicy
from sb3_offline.td4bc.td4bc import resolve_callable
from tests._toy import MaskedEnv, masked_env_data, parity_mask, random_discrete_data

TINY = dict(policy_kwargs=dict(net_arch=[16, 16]), batch_size=32)
#: the heads _create_heads builds from the policy, and the acting state; a save must not hold them
NOT_SAVED = ("pi_net", "pi_target_net", "q_nets", "q_target_nets", "_last_action_masks")


def _model(**kwargs) -> TD4BC:
    return TD4BC.load_dataset(random_discrete_data(n=128), **{**TINY, "seed": 0, **kwargs})


def test_defaults_are_the_thesis_tuned_values():
    # thesis: alpha = 5 and p-freq = 3 (Tables 6.1-6.2), lr 3e-4 (§6.1.2), the rest "following the TD3-BC
    # paper settings" (batch 256, tau 0.005, gamma 0.99, eps 1e-3); the sampled target action (Algorithm 7);
    # online epsilon-greedy from 1.0 decayed over 10 % of the run as SB3's DQN, to the thesis's final 0.02 (§6.4)
    model = TD4BC(dataset=random_discrete_data(n=64), seed=0)  # no policy given: "MlpPolicy"
    assert type(model.policy) is MlpPolicy
    assert model.alpha == 5.0 and model.policy_delay == 3 and model.target_policy == "sample"
    assert model.use_bc is True and model.action_mask_fn is None
    assert model.exploration_initial_eps == 1.0 and model.exploration_final_eps == 0.02
    assert model.exploration_fraction == 0.1
    assert model.tau == 0.005 and model.gamma == 0.99 and model.batch_size == 256
    assert model.learning_rate == 3e-4 and model.actor.optimizer.param_groups[0]["lr"] == 3e-4
    assert model.learning_starts == 0 and model.gradient_steps == 1 and model.train_freq.frequency == 1
    assert model.normalize_observations is True and model.normalization_eps == 1e-3
    assert model.evict_offline is False and model.compile_train is False and model.compile_kwargs is None
    assert model.buffer_size is None and model._stats_window_size == 100
    assert model.tensorboard_log is None and model.verbose == 0 and model._last_action_masks is None


def test_every_constructor_argument_reaches_the_model(tmp_path):
    obs_space = spaces.Box(-7.0, 7.0, (2,), np.float32)  # wider than the data: given, not inferred
    model = TD4BC.load_dataset(
        masked_env_data(n=64),
        policy_kwargs=dict(net_arch=[8]),
        learning_rate=1e-3,
        buffer_size=5000,
        learning_starts=7,
        batch_size=16,
        tau=0.02,
        gamma=0.9,
        train_freq=3,
        gradient_steps=2,
        alpha=1.5,
        policy_delay=4,
        target_policy="expectation",
        use_bc=False,
        action_mask_fn=parity_mask,
        exploration_initial_eps=0.7,
        exploration_final_eps=0.1,
        exploration_fraction=0.4,
        normalize_observations=False,
        normalization_eps=0.5,
        evict_offline=True,
        compile_kwargs={"dynamic": False},
        observation_space=obs_space,
        stats_window_size=7,
        tensorboard_log=str(tmp_path),
        verbose=1,
        seed=3,
        device="cpu:0",  # not what "auto" gives on a CPU (cpu without index)
    )
    assert model.learning_rate == 1e-3 and model.buffer_size == 5000 and model.replay_buffer.max_size == 5000
    assert model.learning_starts == 7 and model.batch_size == 16 and model.tau == 0.02 and model.gamma == 0.9
    assert model.train_freq.frequency == 3 and model.gradient_steps == 2
    assert model.alpha == 1.5 and model.policy_delay == 4 and model.use_bc is False
    assert model.target_policy == "expectation" and model.action_mask_fn is parity_mask
    assert (model.exploration_initial_eps, model.exploration_final_eps, model.exploration_fraction) == (0.7, 0.1, 0.4)
    assert model.normalize_observations is False and model.normalization_eps == 0.5 and model.evict_offline
    assert model.compile_kwargs == {"dynamic": False} and model.compile_train is False
    assert model.observation_space == obs_space
    assert model._stats_window_size == 7 and model.tensorboard_log == str(tmp_path) and model.verbose == 1
    assert model.seed == 3 and model.device == th.device("cpu:0")


def test_compile_train_reaches_the_model(monkeypatch):
    compiled = []
    monkeypatch.setattr(th, "compile", lambda module, **kwargs: compiled.append(kwargs) or module)
    model = _model(compile_train=True, compile_kwargs={"dynamic": False})
    assert model.compile_train is True
    assert compiled == [{"dynamic": False}] * 6  # the actor, its target and the two critics with their targets


def test_bad_target_policy_and_policy_delay_are_refused_with_their_values():
    with pytest.raises(ValueError, match=r"target_policy must be one of \('sample', 'expectation'\), got 'max'"):
        _model(target_policy="max")
    with pytest.raises(ValueError, match="policy_delay must be >= 1, got 0"):
        _model(policy_delay=0)


def test_resolve_callable_takes_callables_and_both_import_path_forms():
    assert resolve_callable(None) is None and resolve_callable(parity_mask) is parity_mask
    assert resolve_callable("tests._toy:parity_mask") is parity_mask
    assert resolve_callable("tests._toy.parity_mask") is parity_mask
    with pytest.raises(TypeError, match="expected a callable or an import path string, got int"):
        resolve_callable(3)
    with pytest.raises(ValueError, match=r"cannot import 'tests\._toy\.nothing_here'"):
        resolve_callable("tests._toy.nothing_here")
    with pytest.raises(ValueError, match="cannot import 'no_such_module_xyz:f'") as raised:
        resolve_callable("no_such_module_xyz:f")
    assert isinstance(raised.value.__cause__, ImportError)  # the import error is kept as the cause
    with pytest.raises(ValueError, match="cannot import 'nodots'"):  # no module part at all
        resolve_callable("nodots")
    with pytest.raises(TypeError, match=r"'tests\._toy:__doc__' is not callable"):
        resolve_callable("tests._toy:__doc__")


# ---------------------------------------------------------------------------- the TD target
class _FixedQ(th.nn.Module):
    """A target critic with fixed Q(s', .) rows, (B, n)."""

    def __init__(self, values: th.Tensor) -> None:
        super().__init__()
        self.values = values

    def forward(self, x: th.Tensor) -> th.Tensor:
        return self.values


def _target_model(logits: th.Tensor, q1: th.Tensor, q2: th.Tensor, **kwargs) -> TD4BC:
    model = _model(**kwargs)
    model.pi_target_net = lambda s: logits  # noqa: E731
    model.q_target_nets = [_FixedQ(q1), _FixedQ(q2)]
    return model


def test_sampled_target_action_follows_the_masked_softmax():
    # a~ ~ softmax(pi'(s')) over the feasible actions; y = r + gamma (1 - done) min_i Q'_i(s', a~)
    n = 20000
    logits = th.tensor([0.0, 1.0, 2.0, 3.0]).repeat(n, 1)
    action_values = th.tensor([10.0, 20.0, 30.0, 40.0])
    q1, q2 = action_values.repeat(n, 1), (action_values + 1.0).repeat(n, 1)  # min: Q'_1
    model = _target_model(logits, q1, q2, gamma=1.0)
    masks = th.tensor([True, True, True, False]).repeat(n, 1)  # the most likely action is infeasible
    th.manual_seed(0)
    y = model._target_q(th.zeros(n, 4), th.zeros(n), th.zeros(n), masks)
    chosen = ((y / 10.0).round() - 1).long()
    assert set(chosen.unique().tolist()) == {0, 1, 2}  # every feasible action is drawn, never the masked one
    frequencies = th.bincount(chosen, minlength=4).float() / n
    expected = th.softmax(th.tensor([0.0, 1.0, 2.0]), dim=0)
    th.testing.assert_close(frequencies[:3], expected, atol=0.015, rtol=0.0)
    # terminal rows do not bootstrap; gamma scales the rest
    model.gamma = 0.5
    dones = (th.arange(n) % 2 == 0).float()
    y = model._target_q(th.zeros(n, 4), th.ones(n), dones, masks)
    assert (y[dones == 1] == 1.0).all() and (y[dones == 0] >= 1.0 + 0.5 * 10.0).all()


def test_expected_target_value_is_the_policy_weighted_min_q():
    # y = r + gamma (1 - done) sum_a softmax(pi'(s'))_a min_i Q'_i(s', a), masked actions weighted 0
    logits = th.tensor([[0.0, 1.0, 2.0], [2.0, 0.0, -1.0]])
    q1 = th.tensor([[1.0, 5.0, -2.0], [4.0, 0.0, 3.0]])
    q2 = th.tensor([[2.0, 4.0, -1.0], [3.0, 1.0, 6.0]])
    model = _target_model(logits, q1, q2, gamma=0.9, target_policy="expectation")
    rewards, dones = th.tensor([0.5, -1.0]), th.tensor([0.0, 0.0])
    y = model._target_q(th.zeros(2, 4), rewards, dones, None)
    v = (th.softmax(logits, dim=1) * th.minimum(q1, q2)).sum(dim=1)
    th.testing.assert_close(y, rewards + 0.9 * v)
    masks = th.tensor([[True, True, False], [False, True, True]])
    y = model._target_q(th.zeros(2, 4), rewards, th.tensor([0.0, 1.0]), masks)
    masked_v = (th.softmax(logits.masked_fill(~masks, -th.inf), dim=1) * th.minimum(q1, q2)).sum(dim=1)
    th.testing.assert_close(y, th.stack([rewards[0] + 0.9 * masked_v[0], rewards[1]]))


def test_q1_is_the_first_critic_at_the_given_actions():
    model = _model()
    obs, actions = th.randn(10, 4), th.tensor([0, 1, 2, 0, 1, 2, 0, 1, 2, 0])
    with th.no_grad():
        q1 = model._q1(obs, actions.float())  # float actions (as the validation batch holds them) work too
        first, second = (q(obs)[th.arange(10), actions] for q in model.q_nets)
    th.testing.assert_close(q1, first)
    assert not th.allclose(q1, second)


# ---------------------------------------------------------------------------- the update
def _fixed_critics(model: TD4BC, q1: float, q2: float) -> None:
    """Both critics (and their targets) constant: Q_1(s, .) = q1, Q_2(s, .) = q2 (zero last-layer weights)."""
    with th.no_grad():
        for nets in (model.critic.q_networks, model.critic_target.q_networks):
            for q, value in zip(nets, (q1, q2)):
                q[-1].weight.zero_()
                q[-1].bias.fill_(value)


def _log(model: TD4BC, tmp_path, steps: int) -> pd.DataFrame:
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn_offline(steps, log_interval=steps)
    return pd.read_csv(tmp_path / "progress.csv")


def test_without_bc_lambda_is_one_over_mean_abs_q_and_the_loss_is_the_rl_term(tmp_path):
    model = _model(use_bc=False, alpha=7.0, learning_rate=1e-5, policy_delay=1)
    _fixed_critics(model, 50.0, 60.0)
    log = _log(model, tmp_path, 4)
    np.testing.assert_allclose(log["train/rl_loss"], -1.0, rtol=1e-4)  # -lambda mean E_pi Q with Q > 0
    np.testing.assert_allclose(log["train/lambda"] * log["train/q_pi_mean"], 1.0, rtol=1e-4)
    np.testing.assert_allclose(log["train/actor_loss"], log["train/rl_loss"], rtol=1e-6)
    assert (log["train/bc_loss"] > 0).all() and (log["train/bc_coef"] == 0.0).all()


def test_with_bc_the_loss_is_alpha_scaled_rl_plus_cross_entropy_on_the_first_critic(tmp_path):
    model = _model(alpha=3.0, learning_rate=1e-5, policy_delay=1)
    _fixed_critics(model, 50.0, -50.0)
    log = _log(model, tmp_path, 2)
    assert (log["train/q_mean"] > 40).all() and (log["train/q_pi_mean"] > 40).all()  # Q_1, not Q_2
    np.testing.assert_allclose(log["train/rl_loss"], -3.0, rtol=1e-4)  # -alpha with E_pi Q_1 > 0
    np.testing.assert_allclose(log["train/actor_loss"], log["train/rl_loss"] + log["train/bc_loss"], rtol=1e-5)
    # cross-entropy of a near-uniform initial policy over 3 actions: about log 3
    assert (abs(log["train/bc_loss"] - np.log(3)) < 0.3).all()


def test_lambda_is_alpha_over_mean_abs_q_also_for_small_q(tmp_path):
    # only a zero mean |E_pi Q| is guarded (clamped at 1e-8): |Q| = 0.01 gives lambda = alpha / 0.01
    model = _model(alpha=2.0, learning_rate=0.0, policy_delay=1)
    _fixed_critics(model, 0.01, 0.02)
    log = _log(model, tmp_path, 2)
    np.testing.assert_allclose(log["train/lambda"], 200.0, rtol=1e-4)
    np.testing.assert_allclose(log["train/rl_loss"], -2.0, rtol=1e-4)


def test_train_samples_the_default_batch_of_256():
    model = _model()
    sizes = []
    sample = model.replay_buffer.sample
    model.replay_buffer.sample = lambda batch_size: sizes.append(batch_size) or sample(batch_size)
    model.set_logger(Logger(None, []))
    model.train(gradient_steps=2)  # SB3 passes batch_size; called without, it is the paper's 256
    assert sizes == [256, 256]


# ---------------------------------------------------------------------------- acting online
def test_online_epsilon_decays_linearly_over_the_exploration_fraction():
    model = TD4BC("MlpPolicy", MaskedEnv(), exploration_initial_eps=0.8, exploration_final_eps=0.2,
                  exploration_fraction=0.5, seed=0, **TINY)  # fmt: skip
    for remaining, eps in ((1.0, 0.8), (0.75, 0.5), (0.5, 0.2), (0.1, 0.2)):
        model._current_progress_remaining = remaining
        assert model._epsilon() == pytest.approx(eps)


def test_epsilon_greedy_acts_greedily_at_zero_and_uniformly_over_feasible_actions_at_one():
    model = TD4BC("MlpPolicy", MaskedEnv(), action_mask_fn=parity_mask, seed=0, **TINY)
    model._last_obs = np.array([[0.5, 0.5]], np.float32)  # feasible: actions 0, 1
    greedy, _ = model.predict(model._last_obs, deterministic=True, action_masks=parity_mask(model._last_obs))
    model.exploration_initial_eps = model.exploration_final_eps = 0.0
    model.num_timesteps = 10
    for _ in range(20):
        actions, buffer_actions = model._sample_action(learning_starts=0)
        assert actions.tolist() == list(greedy) and buffer_actions.tolist() == list(greedy)
    np.testing.assert_array_equal(model._last_action_masks, parity_mask(model._last_obs))
    # from learning_starts on (num_timesteps == learning_starts included) epsilon applies: here 0, greedy
    assert model._sample_action(learning_starts=10)[0].tolist() == list(greedy)
    # before learning_starts every action is random, but only feasible ones are drawn
    drawn = [int(model._sample_action(learning_starts=100)[0][0]) for _ in range(200)]
    assert set(drawn) == {0, 1}


def test_on_step_logs_the_exploration_rate():
    model = TD4BC("MlpPolicy", MaskedEnv(), exploration_initial_eps=0.6, seed=0, **TINY)
    model.set_logger(Logger(None, []))
    model._current_progress_remaining = 1.0
    model._on_step()
    assert model.logger.name_to_value["rollout/exploration_rate"] == pytest.approx(0.6)


# ---------------------------------------------------------------------------- saving
def test_save_leaves_out_the_heads_and_the_acting_masks_and_load_rebuilds_the_heads(tmp_path):
    model = TD4BC.load_dataset(masked_env_data(n=64), env=MaskedEnv(), **TINY, seed=0)
    model.finetune(MaskedEnv(), total_timesteps=3)
    assert model._last_action_masks is not None
    model.save(tmp_path / "m.zip")
    with zipfile.ZipFile(tmp_path / "m.zip") as archive:
        saved = set(json.loads(archive.read("data")))
    assert not saved & set(NOT_SAVED), saved & set(NOT_SAVED)
    assert {"alpha", "policy_delay", "target_policy", "exploration_final_eps"} <= saved
    loaded = TD4BC.load(tmp_path / "m.zip")
    assert loaded.pi_net is loaded.actor.logits_net and loaded.pi_target_net is loaded.actor_target.logits_net
    assert [q is c for q, c in zip(loaded.q_nets, loaded.critic.q_networks)] == [True, True]
    assert [q is c for q, c in zip(loaded.q_target_nets, loaded.critic_target.q_networks)] == [True, True]
