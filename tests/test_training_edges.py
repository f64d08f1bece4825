"""Training correctness at the edges: next-state masks at episode ends, buffer size, masks against the logged
actions, unsupported spaces and extractors, memory sharing, the update rules (Polyak rate, policy delay,
bootstrapping), progress lines in logs and clear error messages."""

from __future__ import annotations

import io
import logging
import re
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from hypothesis import given, settings
from hypothesis import strategies as st
from stable_baselines3.common.logger import configure
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_offline import TD3BC, TD4BC, DatasetError, OfflineDataset
from sb3_offline.common.buffers import TensorReplayBuffer, scale_box_actions
from sb3_offline.common.callbacks import GradientStepProgressBar
from sb3_offline.common.dataset_masks import dataset_masks
from sb3_offline.common.policies import NormalizedFlattenExtractor, chunked_mean_std
from sb3_offline.datasets import as_dataset
from sb3_offline.datasets.collect import collect_dataset
from tests._toy import MaskedEnv, masked_env_data, parity_mask, random_continuous_data, random_discrete_data

TINY = dict(policy_kwargs=dict(net_arch=[16, 16]), batch_size=32)
DATA = {TD4BC: random_discrete_data, TD3BC: random_continuous_data}
ALGOS = [TD3BC, TD4BC]


def _next_masks(model) -> np.ndarray:
    return model.replay_buffer.fields()["next_action_masks"].numpy()


# ---------------------------------------------------------------------------- next-state masks
def test_next_masks_never_cross_a_seam_between_stitched_envs():
    env = DummyVecEnv([MaskedEnv, MaskedEnv])
    data = collect_dataset(env, "random", 150, seed=0, progress_bar=False)  # 75 rows per env: env 0 ends mid-episode
    assert not data.terminals.any() and data.timeouts.sum() > 0
    data.next_action_masks = None  # the buffer must infer them (a dataset with masks of s only)
    with pytest.warns(UserWarning, match="next-state mask is unknown"):
        model = TD4BC.load_dataset(data, **TINY)
    nxt = _next_masks(model)
    seam = 74  # last row of env 0; row 75 is env 1's first observation
    assert not np.array_equal(data.next_observations[seam], data.observations[seam + 1])
    assert nxt[seam].all()  # unknown there: all-True, never env 1's mask
    ends = data.episode_bounds()[:, 1] - 1
    assert nxt[ends].all()  # time-outs and the last row too
    inside = np.setdiff1d(np.arange(len(data)), ends)
    np.testing.assert_array_equal(nxt[inside], data.action_masks[inside + 1])


def test_stored_next_action_masks_win_then_action_mask_fn():
    data = as_dataset(masked_env_data(200))
    true_next = parity_mask(data.next_observations)
    assert data.timeouts.any()
    data.next_action_masks = true_next  # the attribute a dataset with masks stores
    model = TD4BC.load_dataset(data, **TINY)
    np.testing.assert_array_equal(_next_masks(model), true_next)  # time-out rows and the last row included
    # a stored mask wins over the function
    data.next_action_masks = np.ones_like(true_next)
    data.next_action_masks[:, 0] = False
    data.next_action_masks[:, 1] = True
    model = TD4BC.load_dataset(data, action_mask_fn=parity_mask, **TINY)
    np.testing.assert_array_equal(_next_masks(model), data.next_action_masks)
    # without a stored one: action_mask_fn on the true next observations, even at time-outs
    data.next_action_masks = None
    model = TD4BC.load_dataset(data, action_mask_fn=parity_mask, **TINY)
    np.testing.assert_array_equal(_next_masks(model), true_next)


def test_next_masks_of_wrong_shape_are_a_dataset_error():
    data = as_dataset(masked_env_data(50))
    data.next_action_masks = np.ones((50, 3), dtype=bool)
    with pytest.raises(DatasetError, match=r"next_action_masks.*shape \(50, 4\)"):
        TD4BC.load_dataset(data, **TINY)


# ---------------------------------------------------------------------------- bad configurations
def test_buffer_size_smaller_than_dataset_is_an_error():
    with pytest.raises(ValueError, match=r"buffer_size=100 is smaller than the dataset \(512 transitions"):
        TD4BC.load_dataset(random_discrete_data(), buffer_size=100, **TINY)
    model = TD4BC.load_dataset(random_discrete_data(), buffer_size=512, **TINY)
    assert len(model.replay_buffer) == 512
    buffer = TensorReplayBuffer(spaces.Box(-1, 1, (4,)), spaces.Discrete(3), max_size=10)
    with pytest.raises(ValueError, match="smaller than the dataset"):
        buffer.add_dataset(as_dataset(random_discrete_data(20)))


def test_action_mask_fn_must_allow_the_logged_actions():
    data = random_discrete_data(n=300)

    def forbid_zero(obs):
        masks = np.ones((len(obs), 3), dtype=bool)
        masks[:, 0] = False
        return masks

    first = int(np.flatnonzero(data["actions"] == 0)[0])
    count = int((data["actions"] == 0).sum())
    with pytest.raises(DatasetError, match=rf"index {first}.*action 0 forbidden; {count} of 300 rows") as err:
        TD4BC.load_dataset(data, action_mask_fn=forbid_zero, **TINY)
    assert err.value.field == "action_mask_fn" and err.value.index == first


class _MyExtractor(NormalizedFlattenExtractor):
    pass


@pytest.mark.parametrize("algo", ALGOS)
@pytest.mark.parametrize("extractor", [FlattenExtractor, _MyExtractor])
def test_custom_features_extractor_is_rejected(algo, extractor):
    kwargs = dict(policy_kwargs=dict(net_arch=[8], features_extractor_class=extractor))
    with pytest.raises(ValueError, match=rf"features extractor {extractor.__name__}.*bypasses"):
        algo.load_dataset(DATA[algo](), **kwargs)


def test_discrete_action_space_must_start_at_zero():
    data = random_discrete_data()
    data["actions"] = data["actions"] + 1
    with pytest.raises(ValueError) as err:
        TD4BC.load_dataset(data, action_space=spaces.Discrete(3, start=1), **TINY)
    assert str(err.value) == (
        "TD4BC needs a Discrete action space that starts at 0, got Discrete(3, start=1) (start=1): shift the actions "
        "to 0..n-1 (e.g. with a gymnasium ActionWrapper and `a - start` in the dataset)."
    )

    class Shifted(MaskedEnv):
        def __init__(self):
            super().__init__()
            self.action_space = spaces.Discrete(4, start=1)

    with pytest.raises(ValueError, match="starts at 0"):
        TD4BC("MlpPolicy", Shifted(), **TINY)


# ---------------------------------------------------------------------------- memory: one copy of the data
@pytest.mark.parametrize("algo", ALGOS)
def test_offline_rows_share_memory_with_the_dataset(algo):
    data = as_dataset(DATA[algo](), action_space=spaces.Box(-1, 1, (2,)) if algo is TD3BC else None)
    model = algo.load_dataset(data, **TINY)
    fields = model.replay_buffer.fields()
    for name in ("observations", "next_observations", "rewards") + (("actions",) if algo is TD4BC else ()):
        assert fields[name].data_ptr() == getattr(data, name).ctypes.data, name
    if algo is TD3BC:  # a [-1, 1] Box needs no scaling: shared too
        assert fields["actions"].data_ptr() == data.actions.ctypes.data


def test_eviction_never_writes_into_the_dataset():
    env = MaskedEnv()
    data = as_dataset(masked_env_data(100))
    before = data.observations.copy()
    model = TD4BC.load_dataset(data, env=env, buffer_size=100, evict_offline=True, **TINY)
    model.finetune(env, total_timesteps=30)
    np.testing.assert_array_equal(data.observations, before)
    assert not np.array_equal(model.replay_buffer.fields()["observations"][:30].numpy(), before[:30])


def test_chunked_statistics_and_action_scaling_match_the_reference():
    rng = np.random.default_rng(0)
    x = (rng.normal(size=(10_001, 5)) * 1e3 + 7).astype(np.float32)
    mean, std = chunked_mean_std(x, chunk_rows=997)
    np.testing.assert_allclose(mean, x.mean(0, dtype=np.float64), rtol=1e-12)
    np.testing.assert_allclose(std, x.std(0, dtype=np.float64), rtol=1e-10)
    space = spaces.Box(np.array([-2.0, 0.0], np.float32), np.array([2.0, 5.0], np.float32))
    actions = rng.uniform(space.low, space.high, (1000, 2)).astype(np.float32)
    reference = TD3BC("MlpPolicy", observation_space=spaces.Box(-1, 1, (3,)), action_space=space, **TINY)
    np.testing.assert_array_equal(scale_box_actions(actions, space), reference.policy.scale_action(actions))


# ---------------------------------------------------------------------------- the update rules
def test_truncation_bootstraps_online_and_offline():
    buffer = TensorReplayBuffer(spaces.Box(-1, 1, (2,)), spaces.Discrete(2))
    obs = np.zeros((3, 2), np.float32)
    infos = [{"TimeLimit.truncated": True}, {"TimeLimit.truncated": False}, {}]
    buffer.add(obs, obs, np.zeros(3), np.zeros(3), np.array([True, True, False]), infos)
    np.testing.assert_array_equal(buffer.fields()["dones"].numpy(), [0.0, 1.0, 0.0])
    # fine-tuning on an env whose episodes only ever time out: no online row is a terminal
    env = MaskedEnv(episode_length=5)
    model = TD4BC.load_dataset(masked_env_data(100), env=env, **TINY)
    model.finetune(env, total_timesteps=20)
    assert model.replay_buffer.fields()["dones"][100:].sum() == 0
    # offline: dones are the terminals, time-outs are not
    data = random_discrete_data()
    data["timeouts"] = ~data["terminals"] & (np.arange(512) % 7 == 0)
    stored = TD4BC.load_dataset(data, **TINY).replay_buffer.fields()["dones"].numpy()
    np.testing.assert_array_equal(stored, data["terminals"].astype(np.float32))


def _constant_target_critics(model, value: float) -> None:
    with th.no_grad():
        for q in model.critic_target.q_networks:
            q[-1].weight.zero_()
            q[-1].bias.fill_(value)


@pytest.mark.parametrize("algo", ALGOS)
def test_target_stops_bootstrapping_exactly_at_terminals(algo):
    model = algo.load_dataset(DATA[algo](), gamma=0.9, **TINY)
    _constant_target_critics(model, 10.0)
    next_obs = th.randn(4, 4)
    rewards = th.tensor([1.0, -2.0, 0.5, 3.0])
    dones = th.tensor([0.0, 1.0, 0.0, 1.0])
    y = model._target_q(next_obs, rewards, dones, None)
    np.testing.assert_allclose(y.numpy(), [1.0 + 9.0, -2.0, 0.5 + 9.0, 3.0], rtol=1e-6)


def _trainable(model):
    """``model`` ready for direct ``train`` calls (which record the learning rate in a logger)."""
    model.set_logger(configure(None, []))
    return model


def _target_params(model) -> list[th.Tensor]:
    return [p.detach().clone() for p in (*model.actor_target.parameters(), *model.critic_target.parameters())]


def _online_params(model) -> list[th.Tensor]:
    return [p.detach().clone() for p in (*model.actor.parameters(), *model.critic.parameters())]


@pytest.mark.parametrize("algo", ALGOS)
def test_targets_are_polyak_averaged_at_rate_tau(algo):
    tau = 0.3
    model = _trainable(algo.load_dataset(DATA[algo](), tau=tau, policy_delay=1, seed=0, learning_rate=1e-2, **TINY))
    old_target = _target_params(model)
    model.train(gradient_steps=1, batch_size=32)
    online, target = _online_params(model), _target_params(model)
    assert any(not th.equal(a, b) for a, b in zip(online, old_target))  # the update moved the online nets
    for old, new, theta in zip(old_target, target, online):
        th.testing.assert_close(new, (1 - tau) * old + tau * theta, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("algo", ALGOS)
def test_actor_and_targets_update_every_policy_delay_critic_steps(algo):
    model = _trainable(algo.load_dataset(DATA[algo](), policy_delay=3, seed=0, learning_rate=1e-2, **TINY))
    actor_steps, target_steps, critic_steps = [], [], []
    for step in range(1, 8):
        actor, critic, target = (
            [p.detach().clone() for p in model.actor.parameters()],
            [p.detach().clone() for p in model.critic.parameters()],
            _target_params(model),
        )
        model.train(gradient_steps=1, batch_size=32)
        changed = lambda before, module: any(not th.equal(a, b) for a, b in zip(before, module))  # noqa: E731
        actor_steps += [step] if changed(actor, model.actor.parameters()) else []
        critic_steps += [step] if changed(critic, model.critic.parameters()) else []
        target_steps += [step] if changed(target, _target_params(model)) else []
    assert critic_steps == list(range(1, 8))
    assert actor_steps == [3, 6] and target_steps == [3, 6]
    assert model._n_updates == 7


# ---------------------------------------------------------------------------- progress in logs
class _Stream(io.StringIO):
    def __init__(self, tty: bool) -> None:
        super().__init__()
        self.tty = tty

    def isatty(self) -> bool:
        return self.tty


class _Lines(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(record.getMessage())


@pytest.fixture
def progress_lines():
    logger = logging.getLogger("sb3_offline.progress")
    handler, level = _Lines(), logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    yield handler.lines
    logger.removeHandler(handler)
    logger.setLevel(level)


def test_progress_bar_logs_plain_lines_with_rate_and_eta_when_not_a_tty(progress_lines, monkeypatch):
    model = TD4BC.load_dataset(random_discrete_data(), **TINY)
    model.learn(12, callback=GradientStepProgressBar(interval_s=0.0, stream=_Stream(tty=False)))
    assert progress_lines[0] == "TD4BC training: started (12 steps)"
    steady = progress_lines[1:-1]
    assert len(steady) == 12
    assert steady[-1].startswith("TD4BC training: 12/12 steps (100.0%)")
    assert all(" steps/s" in line and "ETA" in line for line in steady)
    assert progress_lines[-1].startswith("TD4BC training: done, 12 steps in")
    # progress_bar=True with a non-terminal stdout (a file, a pipe, CI) logs too
    monkeypatch.setattr("sys.stdout", _Stream(tty=False))
    progress_lines.clear()
    model.learn(5, progress_bar=True)
    assert progress_lines[0] == "TD4BC training: started (5 steps)" and "done, 5 steps" in progress_lines[-1]
    env = MaskedEnv()
    progress_lines.clear()
    TD4BC.load_dataset(masked_env_data(100), env=env, **TINY).finetune(env, total_timesteps=7, progress_bar=True)
    assert "done, 7 steps" in progress_lines[-1]


def test_progress_bar_is_a_rich_bar_on_a_terminal(progress_lines):
    model = TD4BC.load_dataset(random_discrete_data(), **TINY)
    bar = GradientStepProgressBar(stream=_Stream(tty=True))
    model.learn(6, callback=bar)
    assert bar.progress_log is None and bar.pbar.n == 6 and progress_lines == []


# ---------------------------------------------------------------------------- error messages
def test_finetune_space_mismatch_names_the_shapes_in_one_short_line():
    model = TD4BC.load_dataset(random_discrete_data(obs_dim=28, n_actions=2), **TINY)
    with pytest.raises(ValueError) as err:
        model.finetune(gym.make("CartPole-v1"), total_timesteps=5)
    message = str(err.value)
    assert "observations Box(shape=(4,), float32) vs Box(shape=(28,), float32)" in message
    assert "\n" not in message and len(message) < 200


@pytest.mark.parametrize("algo", ALGOS)
def test_predict_on_a_wrong_shaped_observation_says_expected_and_got(algo):
    kwargs = dict(action_mask_fn=parity_mask) if algo is TD4BC else {}
    data = masked_env_data(60) if algo is TD4BC else random_continuous_data(obs_dim=2)
    model = algo.load_dataset(data, **TINY, **kwargs)
    for bad in (np.zeros(3, np.float32), np.zeros((5, 3), np.float32)):
        with pytest.raises(ValueError, match=rf"shape {re.escape(str(bad.shape))}.*expected \(2,\) or \(n_envs, 2\)"):
            model.predict(bad)
    assert model.predict(np.zeros((5, 2), np.float32))[0].shape[0] == 5


def test_dataset_keeps_its_episode_bounds_type():
    # the mask fallback relies on OfflineDataset.episode_bounds: (n_episodes, 2) [start, stop) rows
    data = as_dataset(masked_env_data(45))
    assert isinstance(data, OfflineDataset)
    np.testing.assert_array_equal(data.episode_bounds(), [[0, 20], [20, 40], [40, 45]])


@settings(max_examples=40, deadline=None)
@given(
    ends=st.lists(st.sampled_from(["", "terminal", "timeout", "seam"]), min_size=2, max_size=40),
    seed=st.integers(0, 2**16),
)
def test_inferred_next_masks_follow_the_episodes(ends, seed):
    """Random episode structures: inside an episode the next mask is the next row's, at the end of an
    episode (terminal, time-out, seam between stitched runs, last row) it is all-True."""
    rng = np.random.default_rng(seed)
    n = len(ends)
    obs = rng.normal(size=(n, 2)).astype(np.float32)
    nxt = np.empty_like(obs)
    nxt[:-1] = obs[1:]
    nxt[-1] = rng.normal(size=2)
    seams = np.array([e == "seam" for e in ends])
    nxt[:-1][seams[:-1]] += 10.0  # s' of a seam row is not the next row's s
    masks = rng.random((n, 3)) < 0.5
    masks[np.arange(n), rng.integers(0, 3, n)] = True
    actions = np.array([rng.choice(np.flatnonzero(m)) for m in masks])
    data = OfflineDataset(
        obs,
        actions,
        np.zeros(n, np.float32),
        nxt,
        np.array([e == "terminal" for e in ends]),
        np.array([e == "timeout" for e in ends]),
        action_masks=masks,
        action_space=spaces.Discrete(3),
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        got_masks, got_next = dataset_masks(data, 3)
    assert got_masks is masks or np.array_equal(got_masks, masks)
    end_of_episode = np.array([e != "" for e in ends])
    end_of_episode[-1] = True
    for i in range(n):
        expected = np.ones(3, bool) if end_of_episode[i] else masks[i + 1]
        np.testing.assert_array_equal(got_next[i], expected, err_msg=f"row {i} ({ends[i]!r})")
