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
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_offline import TD4BC
from sb3_offline.td4bc.policies import MlpPolicy
from sb3_offline.td4bc.td4bc import resolve_callable
from tests._toy import (
    MaskedEnv,
    fix_critics,
    masked_env_data,
    parity_mask,
    random_continuous_data,
    random_discrete_data,
    train_log,
)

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


def test_action_space_and_policy_kwargs_reach_the_networks():
    model = TD4BC.load_dataset(
        random_discrete_data(n=64), action_space=spaces.Discrete(6), policy_kwargs=dict(net_arch=[8]), seed=0
    )  # more actions than the data holds (3)
    assert model.action_space == spaces.Discrete(6)
    assert [layer.out_features for layer in model.actor.logits_net if isinstance(layer, th.nn.Linear)] == [8, 6]


def test_continuous_actions_are_refused():
    with pytest.raises(ValueError, match="TD4BC supports action spaces .*Discrete.*, got Box"):
        TD4BC.load_dataset(random_continuous_data(n=16), **TINY)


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


def test_with_bc_the_loss_is_alpha_scaled_rl_plus_cross_entropy_on_the_first_critic(tmp_path):
    model = _model(alpha=3.0, learning_rate=1e-5, policy_delay=1)
    fix_critics(model, 50.0, -50.0)
    log = train_log(model, tmp_path, 2)
    assert (log["train/q_mean"] > 40).all() and (log["train/q_pi_mean"] > 40).all()  # Q_1, not Q_2
    np.testing.assert_allclose(log["train/rl_loss"], -3.0, rtol=1e-4)  # -alpha with E_pi Q_1 > 0
    np.testing.assert_allclose(log["train/actor_loss"], log["train/rl_loss"] + log["train/bc_loss"], rtol=1e-5)
    # cross-entropy of a near-uniform initial policy over 3 actions: about log 3
    assert (abs(log["train/bc_loss"] - np.log(3)) < 0.3).all()


def test_train_gives_the_target_the_masks_of_s_next_of_its_batch():
    data = masked_env_data(n=64)
    model = TD4BC.load_dataset(data, **TINY, seed=0)
    seen, batches = [], []
    target_q, sample = model._target_q, model.replay_buffer.sample
    model._target_q = lambda next_obs, rewards, dones, next_masks: (
        seen.append(next_masks) or target_q(next_obs, rewards, dones, next_masks)
    )
    model.replay_buffer.sample = lambda batch_size: batches.append(sample(batch_size)) or batches[-1]
    model.set_logger(Logger(None, []))
    model.train(gradient_steps=2, batch_size=16)
    assert len(seen) == 2
    for masks, batch in zip(seen, batches):
        assert masks is not None and th.equal(masks, batch.next_action_masks)
        assert not masks.all()  # real masks (the parity masks of s'), not all-True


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


def test_predict_names_the_observation_whose_masks_forbid_every_action():
    model = _model()
    obs = random_discrete_data(n=3)["observations"]
    masks = np.array([[True, False, False], [True, True, True], [False, False, False]])
    with pytest.raises(ValueError, match="forbid every action for observation index 2"):
        model.predict(obs, action_masks=masks)


def test_predict_samples_by_default_and_hands_the_state_back():
    model = _model()  # untrained: a near-uniform policy over 3 actions
    obs = random_discrete_data(n=1)["observations"][0]
    th.manual_seed(0)
    drawn = {int(model.predict(obs)[0]) for _ in range(40)}  # SB3's default: deterministic=False
    assert len(drawn) > 1
    greedy = {int(model.predict(obs, deterministic=True)[0]) for _ in range(10)}
    assert len(greedy) == 1
    state = (np.zeros(3),)
    assert model.predict(obs, state=state)[1] is state  # not recurrent: the state passes through as SB3's


def test_masks_of_s_next_come_from_the_terminal_observation_and_acting_goes_on_from_the_reset_one():
    # one-step episodes: every s' is a terminal observation, never the observation the env was reset to
    env = DummyVecEnv([lambda: MaskedEnv(episode_length=1)])
    model = TD4BC("MlpPolicy", env, action_mask_fn=parity_mask, learning_starts=100, seed=0, **TINY)
    model.learn(30)
    fields = model.replay_buffer.fields()
    next_obs = fields["next_observations"].numpy()
    np.testing.assert_array_equal(fields["next_action_masks"].numpy(), parity_mask(next_obs))
    assert not np.array_equal(next_obs[:-1], fields["observations"].numpy()[1:])  # s' is not the next s
    np.testing.assert_array_equal(model._last_obs, env.buf_obs[None])  # acting goes on from the reset obs


def test_an_episode_end_without_a_terminal_observation_stores_the_new_observation_as_s_next():
    # as SB3's _store_transition: s' is info["terminal_observation"] only where the env gives one
    model = TD4BC("MlpPolicy", MaskedEnv(), action_mask_fn=parity_mask, seed=0, **TINY)
    model._last_obs = np.array([[0.5, 0.5]], np.float32)
    model._last_action_masks = parity_mask(model._last_obs)
    new_obs = np.array([[-0.5, 0.5]], np.float32)
    model._store_transition(model.replay_buffer, np.array([1]), new_obs, np.array([0.0]), np.array([True]), [{}])
    fields = model.replay_buffer.fields()
    np.testing.assert_array_equal(fields["next_observations"].numpy(), new_obs)
    np.testing.assert_array_equal(fields["next_action_masks"].numpy(), parity_mask(new_obs))


def test_env_masks_of_s_next_after_an_episode_end_allow_every_action():
    # masks from env.action_masks(): after an episode end the env has reset already, the masks of the
    # terminal observation are unknown, so every action counts as feasible there
    env = DummyVecEnv([lambda: MaskedEnv(episode_length=3)])
    model = TD4BC("MlpPolicy", env, learning_starts=100, seed=0, **TINY)
    model.learn(12)
    fields = model.replay_buffer.fields()
    ends = np.arange(12) % 3 == 2  # time-outs: stored as dones = 0 (bootstrapped), the env reset after them
    next_masks = fields["next_action_masks"].numpy()
    assert next_masks[ends].all()
    np.testing.assert_array_equal(next_masks[~ends], parity_mask(fields["next_observations"].numpy()[~ends]))


def test_acting_state_carries_the_masks_of_s_across_a_checkpoint():
    # a checkpoint taken between env.step and storing the step keeps _acting_state() with the pending step;
    # the resumed model gets it back through _set_acting_state, so the step is stored with the masks of s
    # under which its action was chosen (_last_action_masks itself is not saved)
    model, resumed = _model(), _model()
    masks = np.array([[True, False, True]])
    model._last_action_masks = masks
    state = model._acting_state()
    assert state.keys() == {"last_action_masks"}
    resumed._set_acting_state(state)
    assert resumed._last_action_masks is masks
    model._last_action_masks = None
    assert model._acting_state() == {}  # nothing to carry
    resumed._set_acting_state({})
    assert resumed._last_action_masks is masks  # an empty state changes nothing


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
