"""collect_dataset, the dataset registry, the LunarLander generator (quick mode) and heatmaps."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env

from sb3_offline.datasets import DatasetError, OfflineDataset, as_dataset, registry
from sb3_offline.datasets.collect import collect_dataset
from sb3_offline.datasets.core import ARRAY_KEYS


class MaskedToy(gym.Env):
    """1-D walk; action 2 is forbidden on even steps; terminates at |x| >= 3, truncates at 6 steps."""

    observation_space = spaces.Box(-10.0, 10.0, (2,), np.float32)
    action_space = spaces.Discrete(3)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.x = 0, float(self.np_random.integers(-1, 2))
        return self._obs(), {}

    def _obs(self):
        return np.array([self.x, self.t], dtype=np.float32)

    def action_masks(self):
        return np.array([True, True, self.t % 2 == 1])

    def step(self, action):
        assert self.action_masks()[action], "masked action taken"
        self.x += float(action) - 1.0
        self.t += 1
        terminated = abs(self.x) >= 3
        truncated = self.t >= 6 and not terminated
        return self._obs(), -abs(self.x), terminated, truncated, {}


def _toy_vec(n_envs: int = 1):
    return make_vec_env(MaskedToy, n_envs=n_envs)


def test_collect_is_reproducible_and_respects_masks():
    a = collect_dataset(_toy_vec(2), "random", 50, seed=3, progress_bar=False)
    b = collect_dataset(_toy_vec(2), "random", 50, seed=3, progress_bar=False)
    for key in ARRAY_KEYS:
        assert getattr(a, key).tobytes() == getattr(b, key).tobytes(), key
    assert len(a) == 50 and a.action_masks is not None and a.action_masks.shape == (50, 3)
    assert a.timeouts.any() and a.terminals.any() and not (a.timeouts & a.terminals).any()
    # a terminal/timeout transition's next observation is the true last observation, not the reset one
    ends = np.flatnonzero(a.dones)
    assert np.all(a.next_observations[ends, 1] == a.observations[ends, 1] + 1)
    c = collect_dataset(_toy_vec(2), "random", 50, seed=4, progress_bar=False)
    assert a.actions.tobytes() != c.actions.tobytes()
    assert "behavior_score" in a.metadata


def test_collect_callable_and_epsilon():
    env = MaskedToy()
    ds = collect_dataset(env, lambda obs: 1, 30, seed=0, progress_bar=False)  # "stay": only timeouts
    assert np.all(ds.actions == 1) and ds.timeouts.sum() == 5 and not ds.terminals.any()
    ds = collect_dataset(
        MaskedToy(), lambda obs: 0 if obs[1] % 2 == 0 else 2, 60, epsilon=0.5, seed=0, progress_bar=False
    )
    assert set(np.unique(ds.actions)) == {0, 1, 2}
    ds.validate()  # masks allow every logged action, exploration included


def test_collect_with_sb3_model_on_vecenv():
    from stable_baselines3 import DQN

    venv = make_vec_env("CartPole-v1", n_envs=3, seed=0)
    model = DQN("MlpPolicy", venv, seed=0, policy_kwargs={"net_arch": [8]})
    a = collect_dataset(venv, model, 40, seed=1, progress_bar=False)
    b = collect_dataset(venv, model, 40, seed=1, progress_bar=False)
    assert a.observations.tobytes() == b.observations.tobytes() and len(a) == 40
    ds = as_dataset(a, venv.observation_space, venv.action_space)
    assert ds.action_space == spaces.Discrete(2)


def _tiny(n: int = 8) -> OfflineDataset:
    rng = np.random.default_rng(0)
    return OfflineDataset(
        rng.normal(size=(n, 2)),
        rng.integers(0, 2, n),
        np.ones(n),
        rng.normal(size=(n, 2)),
        np.arange(n) == n - 1,
    )


def test_registry_generate_cache_verify_regenerate(tmp_path, monkeypatch):
    monkeypatch.setenv("SB3_OFFLINE_CACHE", str(tmp_path))
    calls = []

    def gen(directory, quick):
        calls.append((directory, quick))
        _tiny().save(directory / "toy-v0.npz")

    registry.register_dataset("toy-v0", gen, overwrite=True)
    assert "toy-v0" in registry.list_datasets()
    ds = as_dataset("toy-v0")  # generated on first use
    assert len(ds) == 8 and len(calls) == 1 and calls[0][0] == tmp_path
    assert (tmp_path / "toy-v0.npz.sha256").exists()
    as_dataset("toy-v0")  # cached and verified: no regeneration
    assert len(calls) == 1
    with open(tmp_path / "toy-v0.npz", "r+b") as f:  # corrupt it
        f.seek(100)
        f.write(b"\x00garbage\x00")
    with pytest.warns(UserWarning, match="checksum"):
        ds = registry.load_registered("toy-v0")
    assert len(ds) == 8 and len(calls) == 2
    with pytest.raises(DatasetError, match="registered"):
        registry.load_registered("no-such-v0")


def test_hvac_ids_registered():
    ids = registry.list_datasets()
    assert "hvac-E-pi-const-2016-v0" in ids and "hvac-B-fqi-2016-v0" in ids
    assert "lunarlander-discrete-medium-v0" in ids and "lunarlander-continuous-expert-v0" in ids


@pytest.mark.slow
def test_lunarlander_quick_via_registry(tmp_path, monkeypatch):
    monkeypatch.setenv("SB3_OFFLINE_CACHE", str(tmp_path))
    monkeypatch.setenv("SB3_OFFLINE_QUICK", "1")
    monkeypatch.setenv("SB3_OFFLINE_LUNAR_N", "500")
    ds = as_dataset("lunarlander-discrete-medium-v0")
    assert len(ds) == 500 and ds.action_space == spaces.Discrete(4) and ds.observation_space.shape == (8,)
    m = ds.metadata
    assert {"behavior_score", "ref_min_score", "ref_max_score", "d4rl_score", "training"} <= set(m)
    assert m["quick"] is True
    for q in ("random", "expert"):  # the whole family is generated together
        assert (tmp_path / "quick" / f"lunarlander-discrete-{q}-v0.npz").exists()
    assert (tmp_path / "quick" / "agents" / "lunarlander-discrete-expert.pt").exists()
    expert = as_dataset("lunarlander-discrete-expert-v0")
    assert expert.metadata["d4rl_score"] == pytest.approx(100.0)


@pytest.mark.slow
def test_make_datasets_cli_quick_continuous(tmp_path):
    import importlib.util
    from pathlib import Path

    script = Path(__file__).parents[1] / "benchmarks" / "lunarlander" / "make_datasets.py"
    spec = importlib.util.spec_from_file_location("make_datasets", script)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "out"
    assert (
        mod.main(
            [
                "--variant",
                "continuous",
                "--quick",
                "--n-transitions",
                "300",
                "--out",
                str(out),
                "--results",
                str(tmp_path / "res"),
                "--no-progress",
            ]
        )
        == 0
    )
    ds = as_dataset(str(out / "lunarlander-continuous-random-v0.npz"))
    assert ds.actions.shape == (300, 2) and ds.metadata["d4rl_score"] == pytest.approx(0.0)
    assert (tmp_path / "res" / "lunarlander-continuous-quick-summary.json").exists()


def test_action_heatmap(tmp_path):
    from sb3_offline.datasets.plots import action_coverage, plot_action_heatmap

    ds = collect_dataset(_toy_vec(), "random", 60, seed=0, progress_bar=False)
    panels, rows, times = action_coverage(ds, time_step=1, condition=lambda o: np.where(o[:, 0] >= 0, "E", "W"))
    assert set(panels) <= {"E", "W"} and sum(int(c.sum()) for c in panels.values()) == 60
    assert list(rows) == [0, 1, 2]
    fig = plot_action_heatmap(
        ds,
        condition=lambda o: o[:, 0] >= 0,
        condition_names={True: "x>=0", False: "x<0"},
        path=str(tmp_path / "h.png"),
    )
    assert (tmp_path / "h.png").stat().st_size > 0 and len(fig.axes) >= 2
    box = OfflineDataset.from_dict(
        {
            **ds.to_dict(),
            "actions": ds.actions.astype(np.float32)[:, None] - 1,
            "action_masks": None,
            "next_action_masks": None,
        }
    )
    panels, rows, _ = action_coverage(box, action_bins=4)
    assert len(rows) == 4


def test_collect_box_actions_with_noise_stay_in_bounds():
    env = gym.make("Pendulum-v1", max_episode_steps=20)
    ds = collect_dataset(
        env, lambda obs: np.array([1.9], dtype=np.float32), 40, action_noise=0.5, seed=0, progress_bar=False
    )
    assert ds.actions.dtype == np.float32 and ds.actions.shape == (40, 1)
    assert np.all(np.abs(ds.actions) <= 2.0) and len(np.unique(ds.actions)) > 5
    assert ds.timeouts.sum() == 2 and ds.metadata["action_noise"] == 0.5
    assert ds.action_space == env.action_space


class OddWalk(gym.Env):
    """Action 2 is allowed only at odd steps. Episodes truncate at step 5 (an odd step: action 2 allowed in the
    final observation) or terminate at |x| >= 2; every reset is at step 0 (action 2 forbidden), so a next mask
    taken after the auto-reset is wrong at every episode end."""

    observation_space = spaces.Box(-10.0, 10.0, (2,), np.float32)
    action_space = spaces.Discrete(3)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.x = 0, 0.0
        return self._obs(), {}

    def _obs(self):
        return np.array([self.x, self.t], dtype=np.float32)

    def step(self, action):
        self.x += float(action) - 1.0
        self.t += 1
        terminated = abs(self.x) >= 2
        return self._obs(), 1.0, terminated, self.t >= 5 and not terminated, {}


class OddToy(OddWalk):
    """:class:`OddWalk` with sb3-contrib style ``action_masks()``."""

    def action_masks(self):
        return np.array([True, True, self.t % 2 == 1])


def _true_masks(obs: np.ndarray) -> np.ndarray:
    return np.stack([np.ones(len(obs), bool), np.ones(len(obs), bool), obs[:, 1] % 2 == 1], axis=1)


@pytest.mark.parametrize("n_envs", [1, 3])
def test_next_action_masks_are_the_masks_of_next_observations(n_envs):
    """Every row's next mask is the env's mask of its next observation: at time-outs, terminals, the seams where
    sub-envs are laid end to end, and the last row of each sub-env; never the next episode's first mask."""
    ds = collect_dataset(make_vec_env(OddToy, n_envs=n_envs), "random", 61, seed=0, progress_bar=False)
    assert ds.next_action_masks is not None and ds.next_action_masks.shape == (61, 3)
    np.testing.assert_array_equal(ds.action_masks, _true_masks(ds.observations))
    np.testing.assert_array_equal(ds.next_action_masks, _true_masks(ds.next_observations))
    assert ds.timeouts.any() and ds.terminals.any()
    ends = np.flatnonzero(ds.timeouts)
    assert ds.next_action_masks[ends, 2].all()  # step 5: allowed; the reset state (step 0) forbids it
    # stitching the rows' own masks (mask of the next row) would be wrong exactly at the episode ends
    stitched = np.ones_like(ds.action_masks)
    stitched[:-1] = ds.action_masks[1:]
    assert (stitched[ends] != ds.next_action_masks[ends]).any()


def test_next_action_masks_from_action_mask_fn_without_env_masks():
    def fn(obs):
        return np.array([True, True, obs[1] % 2 == 1])

    ds = collect_dataset(OddWalk(), lambda o: 1, 20, seed=0, progress_bar=False, action_mask_fn=fn)
    np.testing.assert_array_equal(ds.action_masks, _true_masks(ds.observations))
    np.testing.assert_array_equal(ds.next_action_masks, _true_masks(ds.next_observations))
    assert ds.timeouts.sum() == 4


def test_next_action_masks_survive_every_format(tmp_path):
    ds = collect_dataset(make_vec_env(OddToy, n_envs=2), "random", 30, seed=1, progress_bar=False)
    for ext in ("npz", "h5", "csv", "parquet"):
        ds.save(tmp_path / f"d.{ext}")
        back = as_dataset(str(tmp_path / f"d.{ext}"))
        assert back.next_action_masks.tobytes() == ds.next_action_masks.tobytes(), ext
    sub = ds.subset(slice(3, 9))
    np.testing.assert_array_equal(sub.next_action_masks, ds.next_action_masks[3:9])
    both = OfflineDataset.concatenate([ds, ds])
    np.testing.assert_array_equal(both.next_action_masks[30:], ds.next_action_masks)


def test_collect_logs_progress_lines_when_not_a_tty(monkeypatch, caplog):
    import logging
    import sys

    from sb3_offline.datasets import collect

    now = {"t": 0.0}

    def clock():  # every call: 4 s later
        now["t"] += 4.0
        return now["t"]

    monkeypatch.setattr(collect, "PROGRESS_CLOCK", clock)
    assert not sys.stderr.isatty()
    with caplog.at_level(logging.INFO, logger="sb3_offline.progress"):
        collect_dataset(make_vec_env(OddToy, n_envs=2), "random", 40, seed=0, progress_bar=True)
    lines = [r.getMessage() for r in caplog.records if r.name == "sb3_offline.progress"]
    middle = [line for line in lines if "/40 transitions" in line]
    assert lines[0].startswith("collecting 40 transitions") and "started" in lines[0]
    assert middle and all("transitions/s" in line and "ETA" in line for line in middle)
    assert "done, 40 transitions" in lines[-1]


def test_timeouts_bootstrap_in_the_learner_buffer():
    """A time-out is not a terminal: the buffer's ``dones`` (the (1 - done) of the target) are the terminals
    only, so the value of the state after a time limit is still bootstrapped."""
    from sb3_offline import TD4BC

    ds = collect_dataset(make_vec_env(OddToy, n_envs=1), "random", 40, seed=0, progress_bar=False)
    assert ds.timeouts.any() and ds.terminals.any()
    model = TD4BC.load_dataset(ds, policy_kwargs={"net_arch": [8]}, seed=0)
    dones = model.replay_buffer.fields()["dones"].cpu().numpy().reshape(-1).astype(bool)
    np.testing.assert_array_equal(dones, ds.terminals)
    assert not dones[ds.timeouts].any()


def test_behaviour_agent_training_says_what_it_does(tmp_path, caplog):
    """The LunarLander behaviour-agent callback logs start, progress (steps of the budget) and end lines."""
    import logging

    from stable_baselines3 import DQN

    from sb3_offline_lunarlander import QualityCheckpoint

    cb = QualityCheckpoint({"medium": 1e9}, tmp_path, "toy", total_timesteps=64)
    model = DQN("MlpPolicy", make_vec_env("CartPole-v1", n_envs=1, seed=0), policy_kwargs={"net_arch": [4]}, seed=0)
    with caplog.at_level(logging.INFO, logger="sb3_offline.progress"):
        model.learn(64, callback=cb)
    lines = [r.getMessage() for r in caplog.records if r.name == "sb3_offline.progress"]
    assert lines[0] == "training the toy behaviour agent (until expert level): started (64 steps)"
    assert lines[-1].startswith("training the toy behaviour agent (until expert level): done, 64 steps")
