"""Round trips through every format (bit for bit) and the tabular column mapping."""

import numpy as np
import pandas as pd
import pytest
from gymnasium import spaces

from sb3_offline.datasets import DatasetError, OfflineDataset, as_dataset, from_table, load_replay_buffer
from sb3_offline.datasets.formats import load_minari, to_minari


def _dataset(discrete: bool = True, masks: bool = False, seed: int = 0) -> OfflineDataset:
    rng = np.random.default_rng(seed)
    n_ep, length = 3, 4
    obs, nobs, term, tout = [], [], [], []
    for e in range(n_ep):
        traj = rng.normal(size=(length + 1, 3)).astype(np.float32)
        obs.append(traj[:-1])
        nobs.append(traj[1:])
        end = np.zeros(length, bool)
        end[-1] = True
        term.append(end if e == 0 else np.zeros(length, bool))
        tout.append(end if e == 1 else np.zeros(length, bool))  # last episode unfinished
    n = n_ep * length
    actions = rng.integers(0, 3, n) if discrete else rng.uniform(-2, 2, (n, 2)).astype(np.float32)
    return OfflineDataset(
        np.concatenate(obs),
        actions,
        rng.normal(size=n),
        np.concatenate(nobs),
        np.concatenate(term),
        np.concatenate(tout),
        action_masks=np.ones((n, 3), bool) if masks else None,
        metadata={"env_id": "Toy-v0", "ref_min_score": -3.0, "ref_max_score": 5.0},
        action_space=spaces.Discrete(3) if discrete else spaces.Box(-2.0, 2.0, (2,), np.float32),
    )


def _assert_same(a: OfflineDataset, b: OfflineDataset, masks: bool = True) -> None:
    for key in ("observations", "actions", "rewards", "next_observations", "terminals", "timeouts"):
        x, y = getattr(a, key), getattr(b, key)
        assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), key
    if masks:
        assert (a.action_masks is None) == (b.action_masks is None)
        if a.action_masks is not None:
            assert a.action_masks.tobytes() == b.action_masks.tobytes()
    assert a.action_space == b.action_space
    assert a.observation_space == b.observation_space


@pytest.mark.parametrize("ext", ["npz", "h5", "csv", "parquet"])
@pytest.mark.parametrize("discrete", [True, False])
def test_file_roundtrip_bit_exact(tmp_path, ext, discrete):
    ds = _dataset(discrete, masks=discrete)
    path = tmp_path / f"data.{ext}"
    ds.save(path)
    back = as_dataset(str(path))
    _assert_same(ds, back)
    assert back.metadata == ds.metadata


def test_dataframe_roundtrip():
    from sb3_offline.datasets import to_dataframe

    ds = _dataset(True, masks=True)
    _assert_same(ds, as_dataset(to_dataframe(ds), action_space=spaces.Discrete(3)))


def test_minari_roundtrip(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    for discrete, name in ((True, "toy/discrete-v0"), (False, "toy/box-v0")):
        ds = _dataset(discrete)
        to_minari(ds, name)
        back = load_minari(name)
        _assert_same(ds, back, masks=False)
        assert back.metadata["ref_max_score"] == 5.0 and back.metadata["env_id"] == "Toy-v0"
        _assert_same(ds, as_dataset(name), masks=False)  # an id goes through as_dataset too
        _assert_same(ds, as_dataset(str(tmp_path / name)), masks=False)  # and a directory


def test_minari_unknown_id_is_dataset_error(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    with pytest.raises(DatasetError, match="nope/missing-v0"):
        as_dataset("nope/missing-v0")


def test_replay_buffer_opt_in(tmp_path):
    from stable_baselines3.common.buffers import ReplayBuffer
    from stable_baselines3.common.save_util import save_to_pkl

    obs_space = spaces.Box(-np.inf, np.inf, (3,), np.float32)
    buf = ReplayBuffer(16, obs_space, spaces.Discrete(3), n_envs=2, handle_timeout_termination=True)
    rng = np.random.default_rng(0)
    o = rng.normal(size=(2, 3)).astype(np.float32)
    for t in range(11):  # wraps around the 8 slots per env
        no = rng.normal(size=(2, 3)).astype(np.float32)
        done = np.array([t % 5 == 4, t % 3 == 2])
        infos = [{"TimeLimit.truncated": bool(t % 5 == 4)}, {}]
        buf.add(o, no, np.array([[t % 3], [(t + 1) % 3]]), np.array([t, -t], dtype=np.float32), done, infos)
        o = no
    path = tmp_path / "rb.pkl"
    save_to_pkl(path, buf)
    with pytest.raises(DatasetError, match="allow_pickle"):
        as_dataset(str(path))
    ds = as_dataset(str(path), allow_pickle=True)
    assert len(ds) == 16
    # env 0 in time order: rewards t = 3..10
    np.testing.assert_array_equal(ds.rewards[:8], np.arange(3, 11, dtype=np.float32))
    np.testing.assert_array_equal(ds.timeouts[:8], (np.arange(3, 11) % 5 == 4))
    assert not ds.terminals[:8].any()
    np.testing.assert_array_equal(ds.terminals[8:], (np.arange(3, 11) % 3 == 2))
    _assert_same(ds, load_replay_buffer(buf))


def _log() -> pd.DataFrame:
    # Two days logged out of order; step 1..3 each; the columns as a BMS would export them.
    return pd.DataFrame(
        {
            "date": ["2016-01-05"] * 3 + ["2016-01-04"] * 3,
            "step": [3, 1, 2, 2, 1, 3],
            "t_in": [22.0, 20.0, 21.0, 11.0, 10.0, 12.0],
            "t_out": [7.0, 5.0, 6.0, 2.0, 1.0, 3.0],
            "setpoint": [0, 1, 2, 2, 1, 0],
            "reward": [-3.0, -1.0, -2.0, -5.0, -4.0, -6.0],
            "closed": [1, 0, 0, 0, 0, 0],
        }
    )


def test_table_mapping_rebuilds_next_obs_and_terminals(tmp_path):
    df = _log()
    kw = dict(observations=["t_in", "t_out"], actions="setpoint", rewards="reward", episode="date", time="step")
    ds = from_table(df, **kw)  # default: last row of a day has no next state -> dropped, timeout before it
    np.testing.assert_array_equal(ds.observations, [[10, 1], [11, 2], [20, 5], [21, 6]])
    np.testing.assert_array_equal(ds.next_observations, [[11, 2], [12, 3], [21, 6], [22, 7]])
    np.testing.assert_array_equal(ds.actions, [1, 2, 1, 2])
    np.testing.assert_array_equal(ds.rewards, [-4, -5, -1, -2])
    np.testing.assert_array_equal(ds.timeouts, [False, True, False, True])
    assert not ds.terminals.any() and ds.n_episodes == 2

    ds = from_table(df, **kw, episode_end="terminal")  # each day's last action ends the episode
    assert len(ds) == 6
    np.testing.assert_array_equal(ds.terminals, [False, False, True, False, False, True])
    np.testing.assert_array_equal(ds.next_observations[:2], [[11, 2], [12, 3]])

    ds = from_table(df, **kw, terminals="closed")  # an explicit terminal column keeps that row
    assert len(ds) == 5 and ds.terminals.sum() == 1 and ds.timeouts.sum() == 1
    np.testing.assert_array_equal(ds.observations[-1], [22, 7])

    path = tmp_path / "bms.csv"
    df.to_csv(path, index=False)
    from_csv = as_dataset(from_table(str(path), **kw))
    np.testing.assert_array_equal(from_csv.next_observations, [[11, 2], [12, 3], [21, 6], [22, 7]])
    path = tmp_path / "bms.parquet"
    df.to_parquet(path)
    np.testing.assert_array_equal(from_table(str(path), **kw).actions, [1, 2, 1, 2])


def test_table_mapping_errors_name_the_column():
    df = _log()
    with pytest.raises(DatasetError, match="'nope'"):
        from_table(df, observations=["t_in", "nope"], actions="setpoint", rewards="reward", episode="date")
    df["reward"] = ["x"] * 6
    with pytest.raises(DatasetError, match="reward"):
        from_table(df, observations=["t_in"], actions="setpoint", rewards="reward", episode="date")


def test_table_without_episode_column_uses_time_resets():
    df = _log().sort_values(["date", "step"])
    ds = from_table(df, observations=["t_in"], actions="setpoint", rewards="reward", time="step")
    assert ds.n_episodes == 2 and len(ds) == 4


def test_foreign_d4rl_hdf5(tmp_path):
    """An HDF5 file in D4RL's own layout (no sb3_offline header): metadata/ and infos/ groups."""
    import h5py

    ds = _dataset(False)
    path = tmp_path / "hopper-medium-v2.hdf5"
    with h5py.File(path, "w") as f:
        for key in ("observations", "actions", "rewards", "next_observations", "terminals", "timeouts"):
            f.create_dataset(key, data=getattr(ds, key))
        f.create_dataset("infos/qpos", data=np.arange(len(ds) * 2.0).reshape(len(ds), 2))
        f.create_dataset("metadata/algorithm", data=b"SAC")
        f.create_dataset("metadata/policy/fc0/weight", data=np.zeros((2, 2)))  # nested groups are skipped
    back = as_dataset(str(path))
    assert back.metadata == {"algorithm": "SAC"} and back.infos["qpos"].shape == (len(ds), 2)
    assert back.actions.tobytes() == ds.actions.tobytes()
    # no header: the Box is inferred from the data (actions beyond [-1, 1] -> their per-dimension range)
    acts = ds.actions
    assert back.action_space == spaces.Box(acts.min(axis=0), acts.max(axis=0), (2,), np.float32)
    assert back.observation_space.shape == (3,) and back.timeouts.tobytes() == ds.timeouts.tobytes()
