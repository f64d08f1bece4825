"""Bad input that used to load silently: each case now raises a DatasetError naming the field (and index) or
warns naming the feature."""

import numpy as np
import pandas as pd
import pytest
from gymnasium import spaces

from sb3_offline.datasets import DatasetError, OfflineDataset, as_dataset, from_table


def _valid(n: int = 10, n_actions: int = 3) -> dict:
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(n + 1, 2)).astype(np.float32)
    return {
        "observations": obs[:-1],
        "actions": np.arange(n) % n_actions,
        "rewards": rng.normal(size=n).astype(np.float32),
        "next_observations": obs[1:],
        "terminals": np.arange(n) == n - 1,
        "timeouts": np.zeros(n, bool),
    }


def test_misspelled_optional_key_is_an_error_naming_the_intended_key():
    d = _valid()
    d["timeout"] = d.pop("timeouts") | (np.arange(10) == 4)
    with pytest.raises(DatasetError, match=r"did you mean 'timeouts'") as err:
        as_dataset(d)
    assert err.value.field == "timeout"
    d = _valid()
    d["action_mask"] = np.ones((10, 3), bool)
    with pytest.raises(DatasetError, match="action_masks"):
        as_dataset(d)


def test_unknown_keys_are_listed_in_a_warning():
    d = {**_valid(), "episode_returns": np.zeros(3), "policy_weights": np.zeros(4)}
    with pytest.warns(UserWarning, match=r"\['episode_returns', 'policy_weights'\]"):
        ds = as_dataset(d)
    assert len(ds) == 10
    with_infos = as_dataset({**_valid(), "infos/qpos": np.arange(10.0)})  # D4RL's flattened infos are understood
    np.testing.assert_array_equal(with_infos.infos["qpos"], np.arange(10.0))


def test_npz_with_a_misspelled_key_is_refused(tmp_path):
    d = _valid()
    d["timeout"] = d.pop("timeouts")
    np.savez(tmp_path / "d.npz", **d)
    with pytest.raises(DatasetError, match="timeouts"):
        as_dataset(str(tmp_path / "d.npz"))


def test_default_table_layout_with_a_misspelled_column_is_refused():
    from sb3_offline.datasets import to_dataframe

    df = to_dataframe(as_dataset({**_valid(), "timeouts": np.arange(10) == 4}))
    with pytest.raises(DatasetError, match="did you mean 'timeout'"):
        as_dataset(df.rename(columns={"timeout": "timeouts"}))  # would silently lose every time-out
    with pytest.warns(UserWarning, match=r"\['operator'\]"):
        as_dataset(df.assign(operator="bob"))


def test_unknown_hdf5_groups_are_listed(tmp_path):
    import h5py

    path = tmp_path / "d.hdf5"
    with h5py.File(path, "w") as f:
        for k, v in _valid().items():
            f.create_dataset(k, data=v)
        f.create_dataset("extras/a", data=np.zeros(3))
        f.create_dataset("weights/b", data=np.zeros(3))
    with pytest.warns(UserWarning, match=r"\['extras', 'weights'\]"):
        as_dataset(str(path))
    with h5py.File(path, "a") as f:
        f["next_observation"] = f["next_observations"][()]  # one letter short
        del f["next_observations"]
    with pytest.raises(DatasetError, match="did you mean 'next_observations'"):
        as_dataset(str(path))


def _log() -> pd.DataFrame:
    return pd.DataFrame(
        {
            "day": [1, 1, 1, 2, 2, 2],
            "step": [1, 2, 3, 1, 2, 3],
            "obs_0": [1.0, 2, 3, 4, 5, 6],
            "obs_2": [1.0, 2, 3, 4, 5, 6],
            "a": [0, 1, 2, 1, 0, 1],
            "r": [0.5, 0.1, 0.2, 0.3, 0.4, 0.0],
        }
    )


def test_csv_mapping_lists_every_missing_column():
    with pytest.raises(DatasetError) as err:
        from_table(_log(), observations=["obs_0", "obs_1", "t_out"], actions="a", rewards="r", episode="day")
    assert "'obs_1'" in str(err.value) and "'t_out'" in str(err.value)
    with pytest.raises(DatasetError, match="reward"):
        from_table(_log(), observations=["obs_0"], actions="a", rewards="reward", episode="day")
    with pytest.raises(DatasetError, match="'dya'"):
        from_table(_log(), observations=["obs_0"], actions="a", rewards="r", episode="dya")


def test_csv_mapping_prefix_with_a_gap_is_refused():
    """``observations="obs_"`` with obs_0 and obs_2 but no obs_1 used to give a 2-feature dataset."""
    with pytest.raises(DatasetError, match="obs_1"):
        from_table(_log(), observations="obs_", actions="a", rewards="r", episode="day", time="step")


def test_parquet_strings_and_datetimes_are_not_parsed_as_floats(tmp_path):
    df = _log()
    df["r"] = ["0.5", "0.1", "0.2", "0.3", "0.4", "0.0"]  # numbers written as strings
    df.to_parquet(tmp_path / "s.parquet")
    with pytest.raises(DatasetError, match=r"field 'r', index 0: expected numeric values, got str"):
        from_table(str(tmp_path / "s.parquet"), observations=["obs_0"], actions="a", rewards="r", episode="day")
    df = _log()
    df["obs_0"] = pd.date_range("2016-01-01", periods=6, freq="h")
    df.to_parquet(tmp_path / "t.parquet")
    with pytest.raises(DatasetError, match="obs_0.*dates"):
        from_table(str(tmp_path / "t.parquet"), observations=["obs_0"], actions="a", rewards="r", episode="day")
    # a timestamp is fine where an order is expected
    ds = from_table(
        _log().assign(step=pd.date_range("2016-01-01", periods=6, freq="h")), "obs_0", "a", "r", time="step"
    )
    assert len(ds) == 5


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_infos_are_an_error(bad):
    info = np.arange(10.0)
    info[6] = bad
    with pytest.raises(DatasetError, match=r"infos/kpi', index 6"):
        as_dataset({**_valid(), "infos": {"kpi": info}})


def test_observations_without_features_are_refused():
    d = _valid()
    d["observations"] = np.zeros((10, 0), np.float32)
    d["next_observations"] = np.zeros((10, 0), np.float32)
    with pytest.raises(DatasetError, match=r"observations.*at least one feature.*\(10, 0\)"):
        as_dataset(d)


def test_extreme_and_constant_features_warn_naming_the_feature():
    d = _valid()
    d["observations"] = d["observations"].copy()
    d["observations"][3, 1] = 1e30  # one corrupt value
    with pytest.warns(UserWarning, match=r"observation feature 1 has an extreme std .* at index 3"):
        as_dataset(d)
    d = _valid()
    d["observations"] = d["observations"].copy()
    d["observations"][:, 0] = 21.5
    with pytest.warns(UserWarning, match=r"observation feature 0 \('t_in'\) = 21.5") as rec:
        as_dataset({**d, "metadata": {"observation_names": ["t_in", "t_out"]}})
    assert "t_out" not in " ".join(str(w.message) for w in rec)


def test_no_scale_warning_for_ordinary_features():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        as_dataset(_valid())


def test_corrupt_action_does_not_infer_a_huge_action_space():
    d = _valid(n=200, n_actions=4)
    d["actions"] = d["actions"].copy()
    d["actions"][57] = 1_000_000
    with pytest.raises(DatasetError, match=r"actions', index 57.*action_space") as err:
        as_dataset(d)
    assert err.value.index == 57
    with pytest.raises(DatasetError, match="index 57"):  # the env's space names the outlier too
        as_dataset(d, action_space=spaces.Discrete(4))
    ds = as_dataset(_valid(n=200, n_actions=15))  # a normal inference still works
    assert ds.action_space == spaces.Discrete(15)


def test_discrete_start_other_than_zero_is_refused():
    d = _valid()
    with pytest.raises(DatasetError, match="start=0") as err:
        as_dataset({**d, "actions": d["actions"] + 1}, action_space=spaces.Discrete(3, start=1))
    assert "start=1" in str(err.value)
    import gymnasium as gym

    from sb3_offline.datasets.collect import collect_dataset

    class Shifted(gym.Env):
        observation_space = spaces.Box(-1, 1, (1,), np.float32)
        action_space = spaces.Discrete(2, start=1)

        def reset(self, seed=None, options=None):
            raise AssertionError("refused before any step")

    with pytest.raises(DatasetError, match="start=1"):
        collect_dataset(Shifted(), "random", 10, progress_bar=False)


def test_next_action_masks_are_checked():
    d = _valid()
    with pytest.raises(DatasetError, match="next_action_masks"):
        as_dataset({**d, "action_masks": np.ones((10, 3), bool), "next_action_masks": np.ones((10, 4), bool)})
    with pytest.raises(DatasetError, match=r"next_action_masks', index \(2, 1\)"):
        bad = np.ones((10, 3))
        bad[2, 1] = 0.5
        as_dataset({**d, "next_action_masks": bad})
    empty = np.ones((10, 3), bool)
    empty[9] = False  # the last row is terminal: its next mask is never used
    assert as_dataset({**d, "next_action_masks": empty}).next_action_masks[9].sum() == 0
    empty[4] = False
    with pytest.raises(DatasetError, match=r"next_action_masks', index 4: expected at least one allowed"):
        as_dataset({**d, "next_action_masks": empty})
    with pytest.raises(DatasetError, match="continuous"):
        OfflineDataset.from_dict(
            {**d, "actions": np.zeros((10, 1), np.float32), "next_action_masks": np.ones((10, 3), bool)},
            action_space=spaces.Box(-1, 1, (1,)),
        )
