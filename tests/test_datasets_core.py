"""Core OfflineDataset behaviour: coercion, validation, episodes, split, npz/h5 round trips."""

import json

import numpy as np
import pytest
from gymnasium import spaces

from sb3_offline.datasets import DatasetError, OfflineDataset, as_dataset, d4rl_score


def _episodic(n_ep: int = 4, length: int = 5, obs_dim: int = 3, n_actions: int = 4, seed: int = 0) -> dict:
    """Consistent episodes: next_observations[t] == observations[t + 1] inside an episode."""
    rng = np.random.default_rng(seed)
    obs, nobs, term, tout = [], [], [], []
    for e in range(n_ep):
        traj = rng.normal(size=(length + 1, obs_dim)).astype(np.float32)
        obs.append(traj[:-1])
        nobs.append(traj[1:])
        end = np.zeros(length, bool)
        end[-1] = True
        term.append(end if e % 2 == 0 else np.zeros(length, bool))
        tout.append(np.zeros(length, bool) if e % 2 == 0 else end)
    n = n_ep * length
    return {
        "observations": np.concatenate(obs),
        "actions": rng.integers(0, n_actions, n),
        "rewards": rng.normal(size=n).astype(np.float32),
        "next_observations": np.concatenate(nobs),
        "terminals": np.concatenate(term),
        "timeouts": np.concatenate(tout),
    }


def test_dtypes_and_inferred_spaces():
    ds = as_dataset(_episodic())
    assert ds.observations.dtype == np.float32 and ds.actions.dtype == np.int64
    assert ds.rewards.dtype == np.float32 and ds.terminals.dtype == bool and ds.timeouts.dtype == bool
    assert set(np.unique(ds.actions)) == {0, 1, 2, 3}  # every action occurs, so n = max + 1 = 4 exactly
    assert ds.action_space == spaces.Discrete(4)
    both = np.concatenate([ds.observations, ds.next_observations])
    assert ds.observation_space == spaces.Box(both.min(axis=0), both.max(axis=0), (3,), np.float32)
    assert len(ds) == 20 and ds.n_episodes == 4
    np.testing.assert_array_equal(ds.episode_starts, [0, 5, 10, 15])


def test_float_actions_box_inference():
    d = _episodic()
    d["actions"] = np.random.default_rng(1).uniform(-1, 1, size=(20, 2))
    ds = as_dataset(d)
    assert ds.action_space == spaces.Box(-1.0, 1.0, (2,), np.float32)
    d["actions"] = d["actions"] * 3  # beyond [-1, 1]: the per-dimension range of the data
    ds = as_dataset(d)
    acts = d["actions"].astype(np.float32)
    assert ds.action_space == spaces.Box(acts.min(axis=0), acts.max(axis=0), (2,), np.float32)
    assert np.all(ds.action_space.high > 1) and np.all(ds.action_space.low < -1)
    d["metadata"] = {"action_low": [-3.0, -4.0], "action_high": [3.0, 4.0]}  # the metadata's bounds win
    assert as_dataset(d).action_space == spaces.Box(np.array([-3.0, -4.0]), np.array([3.0, 4.0]), (2,), np.float32)


def test_timeouts_default_zero_and_int_terminals():
    d = _episodic()
    del d["timeouts"]
    d["terminals"] = d["terminals"].astype(np.float64)
    ds = as_dataset(d)
    assert not ds.timeouts.any() and ds.terminals.dtype == bool


@pytest.mark.parametrize(
    "field,value,needle",
    [
        ("rewards", "nan", "rewards"),
        ("observations", "inf", "observations"),
        ("terminals", "two", "terminals"),
        ("next_observations", "short", "next_observations"),
        ("actions", "neg", "actions"),
    ],
)
def test_validation_names_field_and_index(field, value, needle):
    d = _episodic()
    if value == "nan":
        d[field] = d[field].copy()
        d[field][7] = np.nan
    elif value == "inf":
        d[field] = d[field].copy()
        d[field][7, 1] = np.inf
    elif value == "two":
        d[field] = d[field].astype(np.int64)
        d[field][7] = 2
    elif value == "short":
        d[field] = d[field][:-1]
    elif value == "neg":
        d[field] = d[field].copy()
        d[field][7] = 9
    with pytest.raises(DatasetError) as err:
        as_dataset(d, action_space=spaces.Discrete(4))
    assert needle in str(err.value) and "<dict>" in str(err.value)
    if value != "short":
        assert "index 7" in str(err.value) or "index (7, 1)" in str(err.value)


def test_missing_key_and_empty():
    d = _episodic()
    del d["rewards"]
    with pytest.raises(DatasetError, match="rewards"):
        as_dataset(d)
    d = {k: v[:0] for k, v in _episodic().items()}
    with pytest.raises(DatasetError, match="at least one"):
        as_dataset(d)


def test_masks_must_allow_logged_action():
    d = _episodic()
    masks = np.ones((20, 4), bool)
    masks[3, d["actions"][3]] = False
    with pytest.raises(DatasetError, match="index 3"):
        as_dataset({**d, "action_masks": masks})


def test_env_space_mismatch():
    with pytest.raises(DatasetError, match="observation shape"):
        as_dataset(_episodic(), observation_space=spaces.Box(-1, 1, (4,)))


def test_split_by_episode_and_summary():
    ds = as_dataset(_episodic(n_ep=10))
    tr, va = ds.split(0.2, seed=0)
    assert len(tr) + len(va) == len(ds) and va.n_episodes == 2 and tr.n_episodes == 8
    # whole episodes, disjoint, together all rows: each row's observation is in exactly one part
    rows = {o.tobytes() for o in ds.observations}
    tr_rows, va_rows = {o.tobytes() for o in tr.observations}, {o.tobytes() for o in va.observations}
    assert tr_rows | va_rows == rows and not tr_rows & va_rows
    assert sorted(np.concatenate([tr.episode_returns(), va.episode_returns()])) == pytest.approx(
        sorted(ds.episode_returns())
    )
    assert ds.split(0.2, seed=1)[1].observations.tobytes() != va.observations.tobytes()  # the seed matters
    s = json.loads(json.dumps(ds.summary(), allow_nan=False))
    assert s["size"] == 50 and s["episodes"] == 10
    assert s["terminals"] == int(ds.terminals.sum()) == 5 and s["timeouts"] == int(ds.timeouts.sum()) == 5
    assert s["action_coverage"]["counts"] == np.bincount(ds.actions, minlength=4).tolist()
    assert s["returns"]["mean"] == pytest.approx(float(ds.episode_returns().mean()))
    assert s["returns"]["min"] == pytest.approx(float(ds.episode_returns().min()))
    assert s["episode_length"] == {"mean": 5.0, "min": 5, "max": 5}
    assert s["observation_ranges"]["max"] == pytest.approx(ds.observations.max(axis=0).tolist())


def test_npz_h5_roundtrip_bit_exact(tmp_path):
    d = _episodic()
    d["action_masks"] = np.ones((20, 4), bool)
    d["infos"] = {"qpos": np.arange(20.0)}
    ds = OfflineDataset.from_dict(d, metadata={"env_id": "X", "ref_min_score": -1.0, "ref_max_score": 1.0})
    for ext in ("npz", "h5", "hdf5"):
        path = tmp_path / f"d.{ext}"
        ds.save(path)
        back = as_dataset(str(path))
        for key, val in ds.to_dict().items():
            if key == "infos":
                np.testing.assert_array_equal(back.infos["qpos"], val["qpos"])
                continue
            got = getattr(back, key)
            assert got.dtype == val.dtype and got.tobytes() == val.tobytes(), key
        assert back.metadata == ds.metadata
        assert back.action_space == ds.action_space and back.observation_space == ds.observation_space
        assert [p.name for p in tmp_path.iterdir() if ".tmp" in p.name] == []


def test_npz_never_unpickles(tmp_path):
    path = tmp_path / "evil.npz"
    np.savez(path, observations=np.array([object()], dtype=object))
    with pytest.raises(DatasetError, match="evil.npz"):
        as_dataset(str(path))


def test_d4rl_score():
    assert d4rl_score(50.0, 0.0, 200.0) == 25.0
    ds = as_dataset({**_episodic(), "metadata": {"ref_min_score": -100.0, "ref_max_score": 100.0}})
    assert ds.normalized_score(0.0) == 50.0


def test_replace_derives_a_validated_dataset_keeping_the_other_fields():
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(6, 2))
    masks = np.ones((6, 3), dtype=bool)
    ds = OfflineDataset(
        obs,
        rng.integers(0, 3, 6),
        rng.normal(size=6),
        obs + 1,
        np.arange(6) == 5,
        action_masks=masks,
        infos={"k": np.arange(6)},
        metadata={"m": 1},
        source="orig",
    )
    new = ds.replace(rewards=np.zeros(6), source="derived")
    assert new.source == "derived" and (new.rewards == 0).all() and new.metadata == {"m": 1}
    assert (new.observations == ds.observations).all() and (new.action_masks == masks).all()
    assert (new.infos["k"] == np.arange(6)).all() and new.action_space == ds.action_space
    with pytest.raises(DatasetError):  # validated like the constructor
        ds.replace(rewards=np.zeros(5))
    with pytest.raises(TypeError, match="unknown fields"):
        ds.replace(reward=np.zeros(6))
    half = ds.subset(slice(0, 3))
    assert len(half) == 3 and half.action_masks.shape == (3, 3) and half.infos["k"].tolist() == [0, 1, 2]
