"""TD3BC's contracts, stated one by one: the documented defaults (TD3+BC paper / thesis Algorithm 6), that
every constructor argument reaches the model, the smoothed target action and the TD target, the actor's
lambda and losses with and without BC, the exploration noises and what a save leaves out.

Written against the survivors of the mutation benchmark (docs/mutation.md): each test states a behaviour
that a silent bug in ``sb3_offline/td3bc/td3bc.py`` would break.
"""

from __future__ import annotations

import json
import zipfile

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger, configure
from stable_baselines3.common.noise import NormalActionNoise

from sb3_offline import TD3BC
from sb3_offline.td3bc.policies import MlpPolicy
from tests._toy import random_continuous_data

TINY = dict(policy_kwargs=dict(net_arch=[16, 16]), batch_size=32)
#: the heads _create_heads builds from the policy; a save must not hold them
HEADS = ("pi_net", "pi_target_net", "q_nets", "q_target_nets")


def _model(**kwargs) -> TD3BC:
    return TD3BC.load_dataset(random_continuous_data(n=128), **{**TINY, "seed": 0, **kwargs})


def test_defaults_are_the_td3bc_papers():
    # Fujimoto & Gu 2021 (TD3+BC), thesis Algorithm 6 and §6.1 ("all the hyperparameters ... following the
    # original TD3-BC paper"): alpha 2.5, eps 1e-3, policy delay 2, target noise 0.2 clipped at 0.5,
    # tau 0.005, gamma 0.99, Adam lr 3e-4, batch 256; SB3 TD3's train_freq / gradient_steps of 1.
    model = TD3BC(dataset=random_continuous_data(n=64), seed=0)  # no policy given: "MlpPolicy"
    assert type(model.policy) is MlpPolicy
    assert model.alpha == 2.5 and model.policy_delay == 2
    assert model.target_policy_noise == 0.2 and model.target_noise_clip == 0.5
    assert model.tau == 0.005 and model.gamma == 0.99 and model.batch_size == 256
    assert model.learning_rate == 3e-4 and model.lr_schedule(1.0) == 3e-4
    assert model.actor.optimizer.param_groups[0]["lr"] == 3e-4
    assert model.learning_starts == 0 and model.gradient_steps == 1 and model.train_freq.frequency == 1
    assert model.use_bc is True and model.normalize_observations is True and model.normalization_eps == 1e-3
    assert model.evict_offline is False and model.compile_train is False and model.compile_kwargs is None
    assert model.buffer_size is None  # no cap: the dataset and the online rows are all kept
    assert model._stats_window_size == 100 and model.tensorboard_log is None and model.verbose == 0
    assert model.action_noise is None  # offline: no exploration noise


def test_every_constructor_argument_reaches_the_model(tmp_path):
    noise = NormalActionNoise(np.zeros(2), 0.3 * np.ones(2))
    obs_space = spaces.Box(-7.0, 7.0, (4,), np.float32)  # wider than the data: given, not inferred
    model = TD3BC.load_dataset(
        random_continuous_data(n=64),
        policy_kwargs=dict(net_arch=[8]),
        learning_rate=1e-3,
        buffer_size=5000,
        learning_starts=7,
        batch_size=16,
        tau=0.02,
        gamma=0.9,
        train_freq=3,
        gradient_steps=2,
        action_noise=noise,
        alpha=1.5,
        policy_delay=4,
        target_policy_noise=0.1,
        target_noise_clip=0.25,
        use_bc=False,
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
    assert model.train_freq.frequency == 3 and model.gradient_steps == 2 and model.action_noise is noise
    assert model.alpha == 1.5 and model.policy_delay == 4 and model.use_bc is False
    assert model.target_policy_noise == 0.1 and model.target_noise_clip == 0.25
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


def test_policy_delay_below_one_is_refused_with_its_value():
    with pytest.raises(ValueError, match="policy_delay must be >= 1, got 0"):
        _model(policy_delay=0)


# ---------------------------------------------------------------------------- the TD target
class _RecordQ(th.nn.Module):
    """A target critic that records its input [s', a~] and returns a fixed value per row, (B, 1)."""

    def __init__(self, values: th.Tensor) -> None:
        super().__init__()
        self.values, self.inputs = values, []

    def forward(self, x: th.Tensor) -> th.Tensor:
        self.inputs.append(x.clone())
        return self.values[:, None]


@pytest.mark.parametrize("sigma, clip", [(0.4, 0.5), (2.0, 1.5)])
def test_target_action_is_clipped_smoothing_noise_on_the_target_action(sigma, clip):
    # a~ = clip(pi'(s') + clip(sigma z, -c, c), -1, 1) with z ~ N(0, 1), one draw per action component
    model = _model(target_policy_noise=sigma, target_noise_clip=clip, gamma=0.9)
    n, obs_dim = 400, 4
    pi_target = th.full((n, 2), 0.3)
    model.pi_target_net = lambda s: pi_target  # noqa: E731
    q1, q2 = th.linspace(-1.0, 1.0, n), th.linspace(1.0, -1.0, n)
    model.q_target_nets = [_RecordQ(q1), _RecordQ(q2)]
    next_obs, rewards = th.randn(n, obs_dim), th.randn(n)
    dones = (th.arange(n) % 3 == 0).float()
    th.manual_seed(5)
    y = model._target_q(next_obs, rewards, dones, None)
    th.manual_seed(5)
    z = th.randn(n, 2)
    expected = (pi_target + (sigma * z).clamp(-clip, clip)).clamp(-1.0, 1.0)
    for recorder in model.q_target_nets:
        (inputs,) = recorder.inputs
        th.testing.assert_close(inputs[:, :obs_dim], next_obs)
        th.testing.assert_close(inputs[:, obs_dim:], expected)
    noise = expected - pi_target
    if clip < 1.0:  # the noise reaches both clip bounds, never beyond
        assert noise.min() == pytest.approx(-clip) and noise.max() == pytest.approx(clip)
    else:  # the action reaches both action bounds
        assert expected.min() == -1.0 and expected.max() == 1.0
    # y = r + gamma (1 - done) min_i Q'_i(s', a~)
    th.testing.assert_close(y, rewards + 0.9 * (1.0 - dones) * th.minimum(q1, q2))


def test_q1_is_the_first_critic():
    model = _model()
    obs, actions = th.randn(10, 4), th.rand(10, 2) * 2 - 1
    with th.no_grad():
        q1 = model._q1(obs, actions)
        first, second = (q(th.cat([obs, actions], dim=1)).squeeze(1) for q in model.q_nets)
    th.testing.assert_close(q1, first)
    assert not th.allclose(q1, second)


# ---------------------------------------------------------------------------- the update
def _fixed_critics(model: TD3BC, q1: float, q2: float) -> None:
    """Both critics (and their targets) constant: Q_1 = q1, Q_2 = q2 everywhere (zero last-layer weights)."""
    with th.no_grad():
        for nets in (model.critic.q_networks, model.critic_target.q_networks):
            for q, value in zip(nets, (q1, q2)):
                q[-1].weight.zero_()
                q[-1].bias.fill_(value)


def _log(model: TD3BC, tmp_path, steps: int) -> pd.DataFrame:
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn_offline(steps, log_interval=steps)
    return pd.read_csv(tmp_path / "progress.csv")


def test_without_bc_lambda_is_one_over_mean_abs_q_and_the_loss_is_the_rl_term(tmp_path):
    # use_bc=False (naive fine-tuning / plain TD3): lambda = 1 / mean |Q_1(s, pi(s))|, actor loss = RL term
    model = _model(use_bc=False, alpha=7.0, learning_rate=1e-5, policy_delay=1)
    _fixed_critics(model, 50.0, 60.0)
    log = _log(model, tmp_path, 4)
    np.testing.assert_allclose(log["train/rl_loss"], -1.0, rtol=1e-4)  # -lambda mean Q with Q > 0
    np.testing.assert_allclose(log["train/lambda"] * log["train/q_pi_mean"], 1.0, rtol=1e-4)
    np.testing.assert_allclose(log["train/actor_loss"], log["train/rl_loss"], rtol=1e-6)
    assert (log["train/bc_loss"] > 0).all() and (log["train/bc_coef"] == 0.0).all()


def test_lambda_is_alpha_over_mean_abs_q_also_for_small_q(tmp_path):
    # only a zero mean |Q| is guarded (clamped at 1e-8): |Q| = 0.01 gives lambda = alpha / 0.01
    model = _model(alpha=2.0, learning_rate=0.0, policy_delay=1)
    _fixed_critics(model, 0.01, 0.02)
    log = _log(model, tmp_path, 2)
    np.testing.assert_allclose(log["train/lambda"], 200.0, rtol=1e-4)
    np.testing.assert_allclose(log["train/rl_loss"], -2.0, rtol=1e-4)


def test_logged_q_values_are_the_first_critics(tmp_path):
    model = _model(learning_rate=1e-5, policy_delay=1)
    _fixed_critics(model, 50.0, -50.0)
    log = _log(model, tmp_path, 2)
    assert (log["train/q_mean"] > 40).all() and (log["train/q_pi_mean"] > 40).all()  # Q_1, not Q_2
    np.testing.assert_allclose(log["train/rl_loss"], -2.5, rtol=1e-4)  # -alpha with Q_1 > 0


def test_train_samples_the_default_batch_of_256():
    model = _model()
    sizes = []
    sample = model.replay_buffer.sample
    model.replay_buffer.sample = lambda batch_size: sizes.append(batch_size) or sample(batch_size)
    model.set_logger(Logger(None, []))
    model.train(gradient_steps=2)  # SB3 passes batch_size; called without, it is the paper's 256
    assert sizes == [256, 256]


# ---------------------------------------------------------------------------- exploration
def test_online_exploration_noise_is_zero_mean_gaussian_std_01():
    model = TD3BC("MlpPolicy", "Pendulum-v1", seed=0, **TINY)
    draws = np.stack([model.action_noise() for _ in range(4000)])
    assert draws.shape == (4000, 1) and np.isfinite(draws).all()
    assert abs(draws.mean()) < 0.01 and abs(draws.std() - 0.1) < 0.005  # TD3's N(0, 0.1)


def test_finetune_noise_is_zero_mean_float32_with_the_exploration_rate_as_std():
    model = _model()
    model._exploration_eps = (0.3, 0.3, 1)  # exploration_rate 0.3 throughout
    noise = model._finetune_noise()
    draws = np.stack([noise() for _ in range(4000)])
    assert draws.dtype == np.float32 and draws.shape == (4000, 2)
    assert abs(draws.mean()) < 0.02 and abs(draws.std() - 0.3) < 0.01


def _pendulum_data(env: gym.Env, n: int = 64) -> dict:
    env.observation_space.seed(0)
    env.action_space.seed(0)
    obs = np.stack([env.observation_space.sample() for _ in range(n)]).astype(np.float32)
    return dict(
        observations=obs,
        actions=np.stack([env.action_space.sample() for _ in range(n)]),
        rewards=np.zeros(n, np.float32),
        next_observations=obs,
        terminals=np.zeros(n, bool),
    )


def test_finetune_passes_positional_arguments_on():
    env = gym.make("Pendulum-v1")
    model = TD3BC.load_dataset(_pendulum_data(env), env=env, **TINY, seed=0)
    seen = []

    class Record(BaseCallback):
        def _on_step(self) -> bool:
            seen.append(self.model.use_bc)
            return True

    model.finetune(env, 6, False, callback=Record())  # conservative=False given positionally: no BC term
    assert seen == [False] * 6 and model.use_bc  # restored afterwards


# ---------------------------------------------------------------------------- saving
def test_save_leaves_out_the_heads_and_load_rebuilds_them(tmp_path):
    model = _model()
    model.save(tmp_path / "m.zip")
    with zipfile.ZipFile(tmp_path / "m.zip") as archive:
        saved = set(json.loads(archive.read("data")))
    assert not saved & set(HEADS), saved & set(HEADS)
    assert {"alpha", "policy_delay", "target_policy_noise", "target_noise_clip"} <= saved
    loaded = TD3BC.load(tmp_path / "m.zip")
    assert loaded.pi_net is loaded.actor.mu and loaded.pi_target_net is loaded.actor_target.mu
    assert [q is c for q, c in zip(loaded.q_nets, loaded.critic.q_networks)] == [True, True]
    assert [q is c for q, c in zip(loaded.q_target_nets, loaded.critic_target.q_networks)] == [True, True]
