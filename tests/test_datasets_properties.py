"""Property tests: malformed inputs to every loader raise DatasetError and nothing else."""

import json
import os
import tempfile

import numpy as np
import pandas as pd
from gymnasium import spaces
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from sb3_offline.datasets import DatasetError, OfflineDataset, as_dataset, space_from_json, space_to_json
from sb3_offline.datasets.tabular import from_table

FIELDS = ("observations", "actions", "rewards", "next_observations", "terminals", "timeouts", "action_masks")
SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _valid(n: int = 6) -> dict:
    rng = np.random.default_rng(0)
    return {
        "observations": rng.normal(size=(n, 2)).astype(np.float32),
        "actions": rng.integers(0, 3, n),
        "rewards": rng.normal(size=n).astype(np.float32),
        "next_observations": rng.normal(size=(n, 2)).astype(np.float32),
        "terminals": np.zeros(n, bool),
        "timeouts": np.zeros(n, bool),
        "action_masks": np.ones((n, 3), bool),
    }


_dtypes = st.sampled_from([np.float32, np.float64, np.int64, np.int8, np.uint8, np.bool_, np.complex64, "U3"])
_arrays = _dtypes.flatmap(lambda dt: hnp.arrays(dt, hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=7)))
_specials = st.sampled_from([np.nan, np.inf, -np.inf, 2.0, -1.0, 1e40, 3.5])
_mutation = st.one_of(
    st.tuples(st.just("drop"), st.sampled_from(FIELDS)),
    st.tuples(st.just("replace"), st.sampled_from(FIELDS), _arrays),
    st.tuples(st.just("poke"), st.sampled_from(FIELDS), st.integers(0, 5), _specials),
    st.tuples(st.just("truncate"), st.sampled_from(FIELDS), st.integers(0, 5)),
    st.tuples(st.just("object"), st.sampled_from(FIELDS)),
)


def _mutate(d: dict, muts: list) -> dict:
    d = dict(d)
    for m in muts:
        kind, field = m[0], m[1]
        if kind == "drop":
            d.pop(field, None)
        elif kind == "replace":
            d[field] = m[2]
        elif kind == "poke" and isinstance(d.get(field), np.ndarray) and d[field].dtype.kind in "biuf":
            arr = np.array(d[field], dtype=np.float64)
            if arr.size:
                arr.reshape(-1)[m[2] % arr.size] = m[3]
            d[field] = arr
        elif kind == "truncate" and isinstance(d.get(field), np.ndarray) and d[field].ndim > 0:
            d[field] = np.asarray(d[field])[: m[2]]
        elif kind == "object":
            d[field] = [[1, 2], [3]]  # ragged
    return d


def _only_dataset_error(fn, *args, **kw):
    try:
        out = fn(*args, **kw)
    except DatasetError:
        return None
    assert isinstance(out, OfflineDataset)
    # Anything that loads satisfies the contract's invariants.
    n = len(out)
    assert n > 0 and out.rewards.shape == (n,) and out.terminals.dtype == bool
    assert np.isfinite(out.observations).all() and np.isfinite(out.rewards).all()
    return out


@SETTINGS
@given(st.lists(_mutation, min_size=1, max_size=3))
def test_dict_loader_only_raises_dataset_error(muts):
    _only_dataset_error(as_dataset, _mutate(_valid(), muts))


@SETTINGS
@given(st.lists(_mutation, min_size=1, max_size=3), st.sampled_from(["npz", "h5"]))
def test_file_loaders_only_raise_dataset_error(muts, ext):
    import h5py

    d = _mutate(_valid(), muts)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, f"bad.{ext}")
        arrays = {k: np.asarray(v, dtype=object) if isinstance(v, list) else np.asarray(v) for k, v in d.items()}
        if ext == "npz":
            np.savez(path, **arrays)  # object arrays get pickled: the loader must refuse them
        else:
            with h5py.File(path, "w") as f:
                for k, v in arrays.items():
                    if v.dtype == object:
                        continue
                    if v.dtype.kind == "U":
                        v = np.char.encode(v, "utf-8")
                    f.create_dataset(k, data=v)
        before = set(os.listdir(tmp))
        _only_dataset_error(as_dataset, path)
        assert set(os.listdir(tmp)) == before  # loading never writes


@SETTINGS
@given(st.binary(min_size=0, max_size=300), st.sampled_from(["npz", "h5", "hdf5", "csv", "parquet", "pkl"]))
def test_garbage_files_only_raise_dataset_error(blob, ext):
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, f"junk.{ext}")
        with open(path, "wb") as f:
            f.write(blob)
        _only_dataset_error(as_dataset, path)  # .pkl without allow_pickle -> refused


@SETTINGS
@given(st.integers(0, 10_000), st.integers(1, 64), st.sampled_from(["npz", "h5", "csv", "parquet"]))
def test_corrupted_valid_files_only_raise_dataset_error(pos, width, ext):
    ds = OfflineDataset.from_dict(_valid())
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, f"d.{ext}")
        ds.save(path)
        raw = bytearray(open(path, "rb").read())
        start = pos % max(len(raw), 1)
        raw[start : start + width] = bytes((b ^ 0xA5) for b in raw[start : start + width])
        with open(path, "wb") as f:
            f.write(bytes(raw))
        _only_dataset_error(as_dataset, path)


_header_values = st.one_of(
    st.none(),
    st.integers(),
    st.text(max_size=5),
    st.lists(st.integers(-3, 3), max_size=3),
    st.dictionaries(
        st.sampled_from(["type", "n", "shape", "low", "high", "dtype"]),
        st.one_of(st.integers(-2, 5), st.text(max_size=4), st.lists(st.integers(-2, 2), max_size=3)),
    ),
)


@SETTINGS
@given(st.sampled_from(["metadata", "observation_space", "action_space"]), _header_values)
def test_malformed_header_only_raises_dataset_error(key, value):
    ds = OfflineDataset.from_dict(_valid())
    header = ds.header()
    header[key] = value
    arrays = {k: v for k, v in ds.to_dict().items() if k != "infos"}
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "h.npz")
        np.savez(path, __sb3_offline__=np.array(json.dumps(header)), **arrays)
        _only_dataset_error(as_dataset, path)


@SETTINGS
@given(
    st.lists(st.sampled_from(["drop", "text", "nan", "shuffle"]), min_size=1, max_size=3),
    st.sampled_from(["t_in", "a", "r", "day", "step"]),
)
def test_table_mapping_only_raises_dataset_error(ops, column):
    df = pd.DataFrame(
        {
            "day": [1, 1, 1, 2, 2],
            "step": [1, 2, 3, 1, 2],
            "t_in": [1.0, 2, 3, 4, 5],
            "a": [0, 1, 2, 1, 0],
            "r": [0.5, 0.1, 0.2, 0.3, 0.4],
        }
    )
    for op in ops:
        if op == "drop" and column in df:
            df = df.drop(columns=[column])
        elif op == "text" and column in df:
            df[column] = ["x", "y", "z", "w", "v"]
        elif op == "nan" and column in df:
            df[column] = [np.nan] * 5
        elif op == "shuffle":
            df = df.sample(frac=1.0, random_state=0)
    _only_dataset_error(from_table, df, observations=["t_in"], actions="a", rewards="r", episode="day", time="step")


_bounds = st.floats(-1e6, 1e6, allow_nan=False, width=32) | st.sampled_from([-np.inf, np.inf])


@SETTINGS
@given(st.lists(st.tuples(_bounds, _bounds), min_size=1, max_size=4), st.integers(1, 50))
def test_space_json_round_trips_exactly_as_strict_json(bounds, n):
    """Spaces go to strict JSON (no pickles, no NaN/inf literals) and come back equal, infinite bounds included."""
    low = np.array([min(a, b) for a, b in bounds], np.float32)
    high = np.array([max(a, b) for a, b in bounds], np.float32)
    for space in (spaces.Box(low, high, low.shape, np.float32), spaces.Discrete(n)):
        text = json.dumps(space_to_json(space), allow_nan=False)
        back = space_from_json(json.loads(text))
        assert back == space and type(back) is type(space)
        if isinstance(space, spaces.Box):
            assert back.low.tobytes() == space.low.tobytes() and back.high.tobytes() == space.high.tobytes()


@st.composite
def _datasets(draw):
    n = draw(st.integers(1, 12))
    dim = draw(st.integers(1, 4))
    discrete = draw(st.booleans())
    rng = np.random.default_rng(draw(st.integers(0, 2**16)))
    obs = rng.normal(size=(n, dim)).astype(np.float32) * 10.0
    kw = {}
    if discrete:
        n_actions = draw(st.integers(1, 5))
        actions = rng.integers(0, n_actions, n)
        action_space = spaces.Discrete(n_actions)
        if draw(st.booleans()):
            masks = rng.random((n, n_actions)) < 0.7
            masks[np.arange(n), actions] = True
            next_masks = rng.random((n, n_actions)) < 0.5
            next_masks[np.arange(n), rng.integers(0, n_actions, n)] = True  # some action allowed in every s'
            kw = {"action_masks": masks, "next_action_masks": next_masks}
    else:
        actions = rng.uniform(-1, 1, (n, draw(st.integers(1, 3)))).astype(np.float32)
        action_space = spaces.Box(-1.0, 1.0, actions.shape[1:], np.float32)
    term = rng.random(n) < 0.2
    if draw(st.booleans()):
        kw["infos"] = {"kpi": rng.normal(size=n), "flag": rng.random(n) < 0.5}
    return OfflineDataset(
        obs,
        actions,
        rng.normal(size=n).astype(np.float32),
        rng.normal(size=(n, dim)).astype(np.float32),
        term,
        (rng.random(n) < 0.2) & ~term,
        metadata={"note": draw(st.text(max_size=8))},
        action_space=action_space,
        **kw,
    )


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_datasets(), st.sampled_from(["npz", "h5", "csv", "parquet"]))
def test_every_format_round_trips_any_valid_dataset_bit_for_bit(ds, ext):
    import warnings

    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # constant features of tiny datasets
        path = os.path.join(tmp, f"d.{ext}")
        ds.save(path)
        back = as_dataset(path)
        for key, val in ds.to_dict().items():
            if key == "infos":
                for k, v in val.items():
                    assert back.infos[k].tobytes() == v.astype(back.infos[k].dtype).tobytes(), k
                continue
            got = getattr(back, key)
            assert got is not None and got.dtype == val.dtype and got.tobytes() == val.tobytes(), key
        assert back.next_action_masks is None or ds.next_action_masks is not None
        assert back.metadata == ds.metadata and back.action_space == ds.action_space
        assert sorted(os.listdir(tmp)) == sorted(["d.csv", "d.csv.meta.json"] if ext == "csv" else [f"d.{ext}"])


@SETTINGS
@given(st.sampled_from(["timeouts", "action_masks", "next_action_masks", "next_observations", "rewards"]), st.data())
def test_one_typo_in_a_key_is_always_named(key, data):
    """Dropping, doubling or swapping one letter of a known key gives an error that names the intended key."""
    i = data.draw(st.integers(0, len(key) - 2))
    typo = data.draw(
        st.sampled_from(
            [key[:i] + key[i + 1 :], key[:i] + key[i] + key[i:], key[:i] + key[i + 1] + key[i] + key[i + 2 :]]
        )
    )
    if typo == key:
        return
    d = _valid()
    d[typo] = d.pop(key) if key in d else np.ones((6, 3), bool)
    try:
        as_dataset(d)
    except DatasetError as exc:
        assert key in str(exc), str(exc)
    else:
        raise AssertionError(f"{typo!r} for {key!r} was accepted")


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_datasets(), st.sampled_from(["npz", "h5"]), st.sampled_from(["rewards", "observations", "terminals"]))
def test_fingerprint_survives_a_round_trip_and_sees_one_changed_value(ds, ext, field):
    """The fingerprint names the transitions: the same after saving and loading (metadata aside), another one
    when a single value of any array changes."""
    import warnings

    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # constant features of tiny datasets
        path = os.path.join(tmp, f"d.{ext}")
        ds.save(path)
        back = as_dataset(path)
        assert back.fingerprint() == ds.fingerprint() == ds.replace(metadata={"other": 1}).fingerprint()
        changed = getattr(ds, field).copy()
        flat = changed.reshape(-1)
        flat[0] = ~flat[0] if flat.dtype == bool else flat[0] + 1.0
        assert ds.replace(**{field: changed}).fingerprint() != ds.fingerprint()
