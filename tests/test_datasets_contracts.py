"""Contracts of dataset validation and the dataset object, stated one by one (issue 14, mutation score): every bad
input raises :class:`DatasetError` naming the source, the field, the first bad index, what was expected and what was
found, and the coercions, inference rules and episode bookkeeping of :class:`OfflineDataset` do what they document."""

from __future__ import annotations

import os
import warnings

import numpy as np
import pytest
from gymnasium import spaces
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from sb3_offline.datasets import errors
from sb3_offline.datasets import validation as v
from sb3_offline.datasets.core import OfflineDataset, d4rl_score
from sb3_offline.datasets.errors import DatasetError

PROPS = settings(max_examples=30, deadline=None)
#: mutmut's trampolines add stack frames, so a warning's ``stacklevel`` cannot be checked on a mutant
NOT_UNDER_MUTMUT = pytest.mark.skipif("MUTANT_UNDER_TEST" in os.environ, reason="stack depth differs under mutmut")


def _parts(err: DatasetError) -> tuple:
    return err.source, err.field, err.index, err.expected, err.got


def _raises(fn, *args, **kw) -> DatasetError:
    with pytest.raises(DatasetError) as info:
        fn(*args, **kw)
    return info.value


# ------------------------------------------------------------------------------------------------ DatasetError
@pytest.mark.parametrize(("index", "shown"), [(None, "-"), (0, "0"), (7, "7"), ((3, 1), "(3, 1)")])
def test_dataset_error_message_names_source_field_index_expected_and_got(index, shown):
    err = DatasetError("data.npz", "rewards", "finite values", "nan", index=index)
    assert str(err) == f"data.npz: field 'rewards', index {shown}: expected finite values, got nan"
    assert _parts(err) == ("data.npz", "rewards", index, "finite values", "nan")
    assert isinstance(err, ValueError)


def test_dataset_error_attributes_are_strings():
    err = DatasetError(3, 4, 5, 6)
    assert _parts(err) == ("3", "4", None, "5", "6") and str(err) == "3: field '4', index -: expected 5, got 6"


# ------------------------------------------------------------------------------------------------ check_keys
KNOWN = ("observations", "timeouts", "rewards")


def test_a_misspelled_key_is_an_error_naming_the_intended_key():
    err = _raises(errors.check_keys, "f.h5", ["observations", "timeout"], KNOWN, what="HDF5 dataset")
    assert _parts(err) == (
        "f.h5",
        "timeout",
        None,
        "a known HDF5 dataset (did you mean 'timeouts'?)",
        "unknown HDF5 dataset 'timeout'",
    )


def test_only_keys_close_to_a_known_one_are_errors_others_are_listed_in_one_warning():
    # "rewardz" is close (ratio 0.86 >= 0.8) to "rewards"; "rwd" is not (0.6): a warning, not an error
    with pytest.raises(DatasetError, match="did you mean 'rewards'"):
        errors.check_keys("<dict>", ["rewardz"], KNOWN)
    with pytest.warns(UserWarning) as record:
        errors.check_keys("<dict>", ["zeta", "observations", "rwd", 5, "infos/qpos", "metadata/algo"], KNOWN)
    assert len(record) == 1
    assert str(record[0].message) == (
        "<dict>: ignoring unknown keys ['5', 'rwd', 'zeta'] (understood: ['observations', 'timeouts', 'rewards'])"
    )


def test_known_and_prefixed_keys_pass_silently():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        errors.check_keys("<dict>", ["observations", "rewards", "infos/anything", "metadata/x"], KNOWN)
        errors.check_keys("<dict>", [], KNOWN)


@NOT_UNDER_MUTMUT
def test_unknown_key_warning_points_at_the_callers_line():
    # stacklevel 3: check_keys <- from_dict <- the user's call
    data = {"observations": np.array([[0.0], [1.0]]), "actions": [0, 1], "rewards": [0, 0]}
    data.update(next_observations=np.array([[1.0], [2.0]]), terminals=[0, 1], unrelated_stuff=[1, 2])
    with pytest.warns(UserWarning, match="unrelated_stuff") as record:
        OfflineDataset.from_dict(data)
    assert record[0].filename == __file__


# ------------------------------------------------------------------------------------------------ helpers
def test_first_bad_is_an_int_in_1d_and_a_tuple_in_nd_in_c_order():
    assert v._first_bad(np.array([False, False, True, True])) == 2
    assert type(v._first_bad(np.array([True]))) is int
    m = np.zeros((3, 4), dtype=bool)
    m[2, 0] = m[1, 3] = True
    assert v._first_bad(m) == (1, 3)
    assert v._first_bad(np.ones((1, 1), dtype=bool)) == (0, 0)


@pytest.mark.parametrize("value", [[1, 2], np.arange(3, dtype=np.uint8), [True, False], [[0.5]]])
def test_numeric_and_boolean_arrays_are_accepted(value):
    assert np.array_equal(v._as_numeric("s", "f", value), np.asarray(value))


@pytest.mark.parametrize(("value", "dtype"), [(["a", "b"], "<U1"), ([1 + 2j], "complex128"), ([object()], "object")])
def test_other_dtypes_are_refused_naming_the_dtype(value, dtype):
    err = _raises(v._as_numeric, "s.csv", "actions", value)
    assert _parts(err) == ("s.csv", "actions", None, "a numeric or boolean array", f"dtype {dtype}")


def test_a_value_numpy_cannot_convert_is_refused_naming_its_type():
    class Bad:
        def __array__(self, *a, **k):
            raise RuntimeError("no conversion")

    err = _raises(v._as_numeric, "s", "observations", Bad())
    assert _parts(err) == ("s", "observations", None, "an array", "Bad (no conversion)")


def test_f32_overflow_becomes_inf_silently_and_is_then_caught_as_non_finite():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "overflow encountered in cast" RuntimeWarning
        out = v._f32(np.array([[1.0, 1e300]]))
        err = _raises(OfflineDataset, [[0.0], [1e300]], [0, 1], [0, 0], [[0.0], [0.0]], [0, 1])
    assert out.dtype == np.float32 and out.flags.c_contiguous and out[0, 0] == 1.0 and np.isinf(out[0, 1])
    assert _parts(err) == ("<memory>", "observations", (1, 0), "finite values", "inf")
    strided = v._f32(np.arange(12.0).reshape(3, 4)[:, ::2])
    assert strided.flags.c_contiguous and strided.tolist() == [[0, 2], [4, 6], [8, 10]]


@pytest.mark.parametrize("row", [0, 1, 65_535, 65_536, 65_537, 69_999])
def test_the_first_non_finite_row_is_named_in_every_chunk(row):
    arr = np.zeros(70_000, dtype=np.float32)  # more rows than one chunk of the check (65 536)
    arr[row] = np.nan
    arr[-1] = np.inf if row != 69_999 else np.nan
    err = _raises(v._check_finite, "big.npz", "rewards", arr)
    assert _parts(err) == ("big.npz", "rewards", row, "finite values", "nan")


@pytest.mark.parametrize("row", [0, 2, 65_536, 65_540])
def test_the_first_non_finite_entry_of_a_2d_array_is_named_by_row_and_column(row):
    arr = np.zeros((66_000, 3), dtype=np.float64)
    arr[row, 2] = -np.inf
    err = _raises(v._check_finite, "s", "observations", arr)
    assert _parts(err) == ("s", "observations", (row, 2), "finite values", "-inf")


def test_finite_check_of_0d_empty_and_integer_arrays():
    v._check_finite("s", "f", np.float32(1.0) * np.ones(()))  # 0-d, finite
    v._check_finite("s", "f", np.zeros((0, 3)))
    v._check_finite("s", "f", np.array([2**62], dtype=np.int64))  # integers are finite
    err = _raises(v._check_finite, "s", "f", np.array(np.nan))
    assert _parts(err) == ("s", "f", (), "finite values", "nan")


@PROPS
@given(hnp.arrays(np.float64, st.integers(1, 40), elements=st.floats(allow_nan=True, allow_infinity=True)))
def test_finite_check_names_exactly_the_first_non_finite_value(arr):
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size == 0:
        v._check_finite("s", "f", arr)
    else:
        err = _raises(v._check_finite, "s", "f", arr)
        assert err.index == int(bad[0]) and err.got == repr(arr[bad[0]].item())


# ------------------------------------------------------------------------------------------------ bools, masks
@PROPS
@given(st.lists(st.integers(-2, 3), min_size=1, max_size=20), st.booleans())
def test_bool_fields_accept_exactly_0_and_1_and_name_the_first_other_value(values, column):
    arr = np.array(values)[:, None] if column else np.array(values)
    n = len(values)
    if set(values) <= {0, 1}:
        out = v.coerce_flags("s", "terminals", arr, n)
        assert out.dtype == np.bool_ and out.shape == (n,) and out.tolist() == [x == 1 for x in values]
    else:
        i = next(k for k, x in enumerate(values) if x not in (0, 1))
        err = _raises(v.coerce_flags, "s", "terminals", arr, n)
        assert err.index == i and err.expected == "boolean values (bool, or 0/1)" and err.field == "terminals"
        assert err.source == "s" and err.got == repr(np.array(values)[i])


def test_bool_fields_keep_bools_and_a_column_of_one():
    b = np.array([True, False, True])
    assert v.coerce_flags("s", "t", b, 3).tolist() == [True, False, True]
    assert v.coerce_flags("s", "t", b[:, None], 3).tolist() == [True, False, True]
    assert v.coerce_flags("s", "t", np.array([0.0, 1.0, 1.0]), 3).tolist() == [False, True, True]


@pytest.mark.parametrize("shape", [(4,), (3, 2), (3, 1, 1), (1, 3)])
def test_bool_fields_of_a_wrong_shape_name_both_shapes(shape):
    err = _raises(v.coerce_flags, "f.npz", "timeouts", np.zeros(shape, dtype=bool), 3)
    assert _parts(err) == ("f.npz", "timeouts", None, "shape (3,)", f"shape {shape}")


def test_masks_accept_bools_and_0_1_and_name_the_first_other_value():
    ints = np.array([[1, 0, 1], [0, 1, 1]])
    assert v._to_masks("s", "action_masks", ints, 2).tolist() == [[True, False, True], [False, True, True]]
    assert v._to_masks("s", "action_masks", ints.astype(bool), 2).dtype == np.bool_
    bad = np.array([[1, 0, 1], [0, 2, 3]])
    err = _raises(v._to_masks, "m.h5", "next_action_masks", bad, 2)
    assert _parts(err) == ("m.h5", "next_action_masks", (1, 1), "boolean values (bool, or 0/1)", "np.int64(2)")


@pytest.mark.parametrize("shape", [(2,), (3, 4), (2, 0), (2, 2, 2)])
def test_masks_of_a_wrong_shape_name_both_shapes(shape):
    err = _raises(v._to_masks, "m.npz", "action_masks", np.ones(shape, dtype=bool), 2)
    assert _parts(err) == ("m.npz", "action_masks", None, "shape (2, n_actions)", f"shape {shape}")


# ------------------------------------------------------------------------------------------------ metadata
def test_metadata_is_copied_through_json():
    meta = {"a": (1, 2), "b": {"c": None}}
    out = v.coerce_metadata("s", meta)
    assert out == {"a": [1, 2], "b": {"c": None}} and out is not meta
    assert v.coerce_metadata("s", None) == {}


@pytest.mark.parametrize(("meta", "got"), [([1, 2], "list"), ("x", "str"), (3, "int")])
def test_metadata_that_is_not_a_dict_is_refused(meta, got):
    assert _parts(_raises(v.coerce_metadata, "s.npz", meta)) == ("s.npz", "metadata", None, "a dict", got)


@pytest.mark.parametrize(("meta", "got"), [({"x": float("nan")}, "Out of range float values are not JSON compliant")])
def test_metadata_with_nan_is_refused(meta, got):
    err = _raises(v.coerce_metadata, "s.npz", meta)
    assert _parts(err)[:4] == ("s.npz", "metadata", None, "a JSON-serialisable dict") and got in err.got


def test_metadata_that_json_cannot_write_is_refused_naming_the_problem():
    err = _raises(v.coerce_metadata, "s.npz", {"x": object()})
    assert _parts(err)[:4] == ("s.npz", "metadata", None, "a JSON-serialisable dict")
    assert "not JSON serializable" in err.got


# ------------------------------------------------------------------------------------------------ OfflineDataset
N = 4


def _base(**changes):
    """Constructor arguments of a valid 4-transition, 2-feature, Discrete(3) dataset (one episode), changed."""
    obs = np.arange(2 * (N + 1), dtype=np.float32).reshape(N + 1, 2)
    kw = dict(observations=obs[:-1], actions=np.array([0, 1, 2, 1]), rewards=np.zeros(N))
    kw.update(next_observations=obs[1:], terminals=np.array([0, 0, 0, 1]))
    kw.update(changes)
    return kw


def _with(field: str, index, value, **changes):
    kw = _base(**changes)
    arr = np.array(kw[field], dtype=np.float64)
    arr[index] = value
    kw[field] = arr
    return kw


_MASKS_3 = np.ones((N, 3))
_BOX1 = spaces.Box(-1, 1, (1,))
_BOX3 = spaces.Box(-1, 1, (3,))
_F3 = np.zeros((N, 3), dtype=np.float32)
#: every construction error: (arguments, (source, field, index, expected, got))
BAD = {
    "obs_1d": (_base(observations=np.arange(4.0)),
               ("observations", None, "an array of shape (N, *obs_shape)", "shape (4,)")),
    "obs_empty": (_base(observations=np.zeros((0, 2)), next_observations=np.zeros((0, 2))),
                  ("observations", None, "at least one transition", "0 transitions")),
    "obs_no_features": (_base(observations=np.zeros((4, 0)), next_observations=np.zeros((4, 0))),
                        ("observations", None, "at least one feature per observation", "shape (4, 0)")),
    "obs_nan": (_with("observations", (2, 1), np.nan), ("observations", (2, 1), "finite values", "nan")),
    "nobs_shape": (_base(next_observations=np.zeros((4, 3))),
                   ("next_observations", None, "shape (4, 2)", "shape (4, 3)")),
    "nobs_inf": (_with("next_observations", (3, 0), np.inf), ("next_observations", (3, 0), "finite values", "inf")),
    "rew_shape": (_base(rewards=np.zeros(5)), ("rewards", None, "shape (4,)", "shape (5,)")),
    "rew_2col": (_base(rewards=np.zeros((4, 2))), ("rewards", None, "shape (4,)", "shape (4, 2)")),
    "rew_nan": (_with("rewards", 1, np.nan), ("rewards", 1, "finite values", "nan")),
    "term_value": (_base(terminals=np.array([0, 2, 0, 1])),
                   ("terminals", 1, "boolean values (bool, or 0/1)", "np.int64(2)")),
    "term_shape": (_base(terminals=np.zeros(5)), ("terminals", None, "shape (4,)", "shape (5,)")),
    "timeouts_shape": (_base(timeouts=np.zeros(3)), ("timeouts", None, "shape (4,)", "shape (3,)")),
    "masks_shape": (_base(action_masks=np.ones((3, 3))),
                    ("action_masks", None, "shape (4, n_actions)", "shape (3, 3)")),
    "next_masks_shape": (_base(next_action_masks=np.ones((4,))),
                         ("next_action_masks", None, "shape (4, n_actions)", "shape (4,)")),
    "masks_mismatch": (_base(action_masks=_MASKS_3, next_action_masks=np.ones((4, 2))),
                       ("next_action_masks", None, "shape (4, 3) (as action_masks)", "(4, 2)")),
    "space_kind": (_base(action_space=spaces.MultiDiscrete([3])),
                   ("action_space", None, "a Discrete or Box space", "MultiDiscrete([3])")),
    "discrete_start": (_base(action_space=spaces.Discrete(3, start=1)),
                       ("action_space", None,
                        "a Discrete space with start=0 (shift the actions by -start and use Discrete(n))",
                        "Discrete(3, start=1)")),
    "disc_shape": (_base(actions=np.zeros((4, 2), dtype=np.int64)),
                   ("actions", None, "shape (4,) of discrete actions", "shape (4, 2)")),
    "disc_float_frac": (_base(actions=np.array([0.0, 1.0, 1.5, 2.0]), action_space=spaces.Discrete(3)),
                        ("actions", 2, "integer-valued discrete actions", "np.float64(1.5)")),
    "disc_float_nan": (_base(actions=np.array([0.0, np.nan, 1.0, 2.0]), action_space=spaces.Discrete(3)),
                       ("actions", 1, "finite values", "nan")),
    "disc_float_big": (_base(actions=np.array([0.0, 1.0, 2.0**60, 2.0]), action_space=spaces.Discrete(3)),
                       ("actions", 2, "a valid discrete action", "np.float64(1.152921504606847e+18)")),
    # 2**53 is still exactly representable: converted, then refused as outside the space
    "disc_float_2p53": (_base(actions=np.array([0.0, 1.0, 2.0**53, 2.0]), action_space=spaces.Discrete(3)),
                        ("actions", 2, "actions in [0, 3)", "9007199254740992")),
    "box_shape": (_base(actions=np.zeros((4, 1, 1), dtype=np.float32)),
                  ("actions", None, "shape (4, act_dim)", "shape (4, 1, 1)")),
    "box_rows": (_base(actions=np.zeros((3, 2), dtype=np.float32)),
                 ("actions", None, "shape (4, act_dim)", "shape (3, 2)")),
    "box_nan": (_base(actions=np.array([[0.0], [0.0], [np.nan], [0.0]])), ("actions", (2, 0), "finite values", "nan")),
    "infos_kind": (_base(infos=[1, 2]), ("infos", None, "a dict of arrays", "list")),
    "infos_len": (_base(infos={"x": np.zeros(3)}), ("infos/x", None, "length 4", "shape (3,)")),
    "infos_0d": (_base(infos={"x": np.float64(1.0)}), ("infos/x", None, "length 4", "shape ()")),
    "infos_nan": (_base(infos={"x": np.array([0, 0, 0, np.nan])}), ("infos/x", 3, "finite values", "nan")),
    "infos_str": (_base(infos={"x": np.array(["a"] * 4)}),
                  ("infos/x", None, "a numeric or boolean array", "dtype <U1")),
    "meta_kind": (_base(metadata=[("a", 1)]), ("metadata", None, "a dict", "list")),
    "meta_n_bad": (_base(metadata={"n_actions": "abc"}), ("metadata/n_actions", None, "an integer", "'abc'")),
    "meta_n_none": (_base(metadata={"n_actions": None}), ("metadata/n_actions", None, "an integer", "None")),
    "meta_n_zero": (_base(metadata={"n_actions": 0}), ("metadata/n_actions", None, "a positive integer", "0")),
    "neg_action": (_base(actions=np.array([0, -2, 1, -3])), ("actions", 3, "non-negative discrete actions", "-3")),
    "corrupt_big": (_base(actions=np.array([0, 1, 64, 2])),
                    ("actions", 2, "an action_space (or metadata['n_actions'] / action_masks): inferring n_actions = "
                     "max + 1 = 65 from 4 distinct actions looks like a corrupt action", "action 64 (the largest)")),
    "box_meta_bounds": (_base(actions=np.zeros((4, 2), dtype=np.float32),
                              metadata={"action_low": [0, 0, 0], "action_high": 1}),
                        ("metadata/action_low", None, "bounds of shape (2,)", "[0, 0, 0]")),
    "box_meta_high_bad": (_base(actions=np.zeros((4, 2), dtype=np.float32),
                                metadata={"action_low": 0, "action_high": [1, 2, 3]}),
                          ("metadata/action_low", None, "bounds of shape (2,)", "0")),
    "box_meta_long": (_base(actions=np.zeros((4, 2), dtype=np.float32),
                            metadata={"action_low": list(range(100)), "action_high": 1}),
                      ("metadata/action_low", None, "bounds of shape (2,)", repr(list(range(100)))[:100])),
    "obs_space_kind": (_base(observation_space=spaces.Discrete(3)),
                       ("observation_space", None, "a Box space", "Discrete(3)")),
    "obs_space_shape": (_base(observation_space=spaces.Box(-1, 1, (3,))),
                        ("observations", None, "observation shape (3,) (the space)", "(2,)")),
    "actions_out_of_range": (_base(action_space=spaces.Discrete(2)), ("actions", 2, "actions in [0, 2)", "2")),
    "next_mask_width": (_base(next_action_masks=np.ones((4, 2)), action_space=spaces.Discrete(3)),
                        ("next_action_masks", None, "width 3 (the action space)", "width 2")),
    "next_mask_empty": (_base(next_action_masks=np.array([[1, 1, 1], [0, 0, 0], [1, 1, 1], [0, 0, 0]])),
                        ("next_action_masks", 1, "at least one allowed action in every non-terminal next state",
                         "an all-False mask")),
    "mask_width": (_base(action_masks=np.ones((4, 2)), action_space=spaces.Discrete(3)),
                   ("action_masks", None, "width 3 (the action space)", "width 2")),
    "mask_forbids_logged": (_base(action_masks=np.array([[1, 1, 1], [1, 1, 1], [1, 1, 0], [1, 1, 1]])),
                            ("action_masks", 2, "the logged action to be allowed by its mask", "action 2 masked out")),
    "box_space_shape": (_base(actions=np.zeros((4, 2), dtype=np.float32), action_space=_BOX3),
                        ("actions", None, "float actions of shape (N, (3,)) for the Box",
                         "dtype float32, shape (4, 2)")),
    "box_out_of_bounds": (_base(actions=np.array([[0.0], [0.5], [1.5], [0.0]]), action_space=_BOX1),
                          ("actions", (2, 0), "actions within [[-1.], [1.]]", "np.float32(1.5)")),
    "box_below_bounds": (_base(actions=np.array([[0.0], [-1.0], [1.0], [-1.01]]), action_space=_BOX1),
                         ("actions", (3, 0), "actions within [[-1.], [1.]]", "np.float32(-1.01)")),
    "box_with_masks": (_base(actions=_F3, action_masks=_MASKS_3, action_space=_BOX3),
                       ("action_masks", None, "no masks for a continuous action space", "masks")),
    "box_with_next_masks": (_base(actions=_F3, next_action_masks=_MASKS_3, action_space=_BOX3),
                            ("next_action_masks", None, "no masks for a continuous action space", "masks")),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(BAD))
def test_every_construction_error_names_source_field_index_expected_and_got(case):
    kwargs, parts = BAD[case]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # feature-scale warnings of the tiny data are not the point here
        err = _raises(OfflineDataset, **kwargs, source="run7.npz")
    assert _parts(err) == ("run7.npz", *parts)


def _ds(**changes) -> OfflineDataset:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return OfflineDataset(**_base(**changes))


def test_coercions_of_a_valid_dataset():
    ds = _ds(rewards=np.zeros((N, 1)), actions=np.array([[0], [1], [2], [1]]), terminals=[[0], [0], [0], [1]])
    assert ds.rewards.shape == (N,) and ds.rewards.dtype == np.float32
    assert ds.actions.tolist() == [0, 1, 2, 1] and ds.actions.dtype == np.int64
    assert ds.terminals.tolist() == [False, False, False, True] and ds.timeouts.tolist() == [False] * N
    assert ds.observations.dtype == ds.next_observations.dtype == np.float32
    assert ds.action_space == spaces.Discrete(3) and ds.source == "<memory>" and ds.metadata == {}
    assert ds.infos is None and ds.action_masks is None and ds.next_action_masks is None
    assert ds.observation_space == spaces.Box(np.array([0, 1]), np.array([8, 9]), (2,), np.float32)
    rew = _ds(rewards=np.array([[1.0], [2.0], [3.0], [4.0]])).rewards  # the one column is kept, not the first row
    assert rew.tolist() == [1.0, 2.0, 3.0, 4.0]
    acts = _ds(actions=np.array([[2], [1], [0], [1]]), action_space=spaces.Discrete(3)).actions
    assert acts.tolist() == [2, 1, 0, 1]
    floats = _ds(actions=np.array([[0.0], [1.0], [2.0], [1.0]]), action_space=spaces.Discrete(3)).actions
    assert floats.tolist() == [0, 1, 2, 1] and floats.dtype == np.int64


def test_infos_are_kept_per_key_as_contiguous_arrays_with_string_keys():
    col = np.arange(8.0).reshape(4, 2)[:, 1]  # a strided view
    ds = _ds(infos={5: col, "flag": np.array([True, False, True, False])})
    assert set(ds.infos) == {"5", "flag"} and ds.infos["5"].flags.c_contiguous
    assert ds.infos["5"].tolist() == [1.0, 3.0, 5.0, 7.0] and ds.infos["flag"].dtype == np.bool_
    assert _ds(infos={}).infos == {}


def test_discrete_or_box_is_decided_by_the_dtype_the_masks_or_the_space():
    floats = np.array([0.0, 1.0, 2.0, 1.0])
    assert _ds(actions=floats).action_space == spaces.Box(0.0, 2.0, (1,), np.float32)  # floats: a Box ...
    assert _ds(actions=floats, action_masks=_MASKS_3).action_space == spaces.Discrete(3)  # ... unless masked
    assert _ds(actions=floats, next_action_masks=_MASKS_3).action_space == spaces.Discrete(3)
    assert _ds(actions=np.array([True, False, True, True])).action_space == spaces.Discrete(2)
    assert _ds(actions=np.array([0, 1, 2, 1], dtype=np.uint8)).action_space == spaces.Discrete(3)
    box = spaces.Box(-5, 5, (1,))
    assert _ds(actions=np.array([0, 1, 2, 1]), action_space=box).actions.dtype == np.float32


def test_number_of_discrete_actions_comes_from_masks_then_metadata_then_the_largest_action():
    assert _ds(action_masks=np.ones((N, 5))).action_space.n == 5
    assert _ds(next_action_masks=np.ones((N, 6))).action_space.n == 6
    assert (
        _ds(action_masks=np.ones((N, 5)), next_action_masks=np.ones((N, 5)), metadata={"n_actions": 9}).n_actions == 5
    )
    assert _ds(metadata={"n_actions": 7}).action_space.n == 7
    assert _ds(metadata={"n_actions": "8"}).action_space.n == 8
    assert _ds().action_space.n == 3
    # up to 64 actions are trusted from max + 1; beyond, only when at least a quarter of them occur
    assert _ds(actions=np.array([0, 1, 63, 2])).action_space.n == 64
    seen = np.arange(17)
    many = _base(actions=np.append(seen[:-1], 64)[: len(seen)])  # 17 distinct actions, max 64: 65 <= 4 * 17
    n17 = len(many["actions"])
    obs = np.arange(2 * (n17 + 1), dtype=np.float32).reshape(n17 + 1, 2)
    many.update(observations=obs[:-1], next_observations=obs[1:], rewards=np.zeros(n17), terminals=np.zeros(n17))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert OfflineDataset(**many).action_space.n == 65
        few = {**many, "actions": np.append(np.arange(15), [64, 64])}  # 16 distinct: 65 > 4 * 16
        assert _raises(OfflineDataset, **few).field == "actions"


def test_box_bounds_come_from_metadata_then_minus_one_one_then_the_data():
    acts = np.array([[0.5, -1.0], [1.0, 0.0], [0.0, 0.0], [-0.5, 0.25]], dtype=np.float32)
    assert _ds(actions=acts).action_space == spaces.Box(-1.0, 1.0, (2,), np.float32)  # |a| <= 1, edges included
    wide = acts * 3
    space = _ds(actions=wide).action_space
    assert space.low.tolist() == [-1.5, -3.0] and space.high.tolist() == [3.0, 0.75]
    meta = _ds(actions=wide, metadata={"action_low": -4, "action_high": [4, 5]}).action_space
    assert meta.low.tolist() == [-4.0, -4.0] and meta.high.tolist() == [4.0, 5.0] and meta.dtype == np.float32
    only_low = _ds(actions=wide, metadata={"action_low": -4}).action_space  # both bounds are needed
    assert only_low.low.tolist() == [-1.5, -3.0]
    only_high = _ds(actions=wide, metadata={"action_high": 9}).action_space
    assert only_high.high.tolist() == [3.0, 0.75]


def test_the_observation_space_spans_observations_and_next_observations():
    obs = np.array([[0.0, 5.0], [1.0, 4.0], [2.0, 3.0], [3.0, 2.0]])
    nobs = np.array([[1.0, 4.0], [2.0, 3.0], [3.0, 2.0], [-7.0, 9.0]])
    space = _ds(observations=obs, next_observations=nobs).observation_space
    assert space.low.tolist() == [-7.0, 2.0] and space.high.tolist() == [3.0, 9.0] and space.dtype == np.float32


def test_validate_against_env_spaces_with_and_without_observation_bounds():
    ds = _ds()  # observations 0..7, next observations 2..9
    ds.validate(spaces.Box(-100, 100, (2,)), spaces.Discrete(3))
    narrow = spaces.Box(0.0, 8.0, (2,), np.float32)
    ds.validate(narrow, check_observation_bounds=False)  # bounds only checked on request
    ds.validate(observation_space=narrow)
    err = _raises(ds.validate, narrow, check_observation_bounds=True)
    assert _parts(err) == ("<memory>", "next_observations", (3, 1), f"values inside {narrow}", "np.float32(9.0)")
    low = spaces.Box(1.0, 100.0, (2,), np.float32)
    err = _raises(ds.validate, low, check_observation_bounds=True)
    assert _parts(err) == ("<memory>", "observations", (0, 0), f"values inside {low}", "np.float32(0.0)")
    ds.validate(spaces.Box(0.0, 9.0, (2,), np.float32), check_observation_bounds=True)  # edges are inside
    err = _raises(ds.validate, action_space=spaces.Discrete(2))
    assert _parts(err) == ("<memory>", "actions", 2, "actions in [0, 2)", "2")
    err = _raises(ds.validate, action_space=spaces.MultiBinary(3))
    assert _parts(err) == ("<memory>", "action_space", None, "a Discrete or Box space", "MultiBinary(3)")
    err = _raises(ds.validate, action_space=spaces.Box(-1, 1, (1,)))
    assert _parts(err)[1:3] == ("actions", None) and err.got == "dtype int64, shape (4,)"
    box = _ds(actions=np.zeros((N, 1)))
    err = _raises(box.validate, action_space=spaces.Discrete(3))
    assert _parts(err) == (
        "<memory>",
        "actions",
        None,
        "integer actions of shape (N,) for Discrete(3)",
        "dtype float32, shape (4, 1)",
    )


def test_validate_with_a_shifted_discrete_env_space_uses_its_start():
    ds = _ds(actions=np.array([1, 2, 3, 1]))
    ds.validate(action_space=spaces.Discrete(3, start=1))
    err = _raises(ds.validate, action_space=spaces.Discrete(3, start=2))
    assert _parts(err) == ("<memory>", "actions", 0, "actions in [2, 5)", "1")


def test_a_terminal_next_state_may_have_no_allowed_action():
    masks = np.array([[1, 1, 1], [1, 0, 0], [0, 1, 0], [0, 0, 0]])
    assert _ds(next_action_masks=masks).next_action_masks[3].tolist() == [False, False, False]


# ------------------------------------------------------------------------------------------------ episodes
@settings(max_examples=40, deadline=None)
@given(
    st.integers(1, 12),
    st.data(),
    st.sampled_from([(2,), (2, 2)]),
)
def test_episodes_end_after_a_done_or_at_a_seam_between_next_and_following_observation(n, data, shape):
    term = np.array(data.draw(st.lists(st.booleans(), min_size=n, max_size=n)))
    tout = np.array(data.draw(st.lists(st.booleans(), min_size=n, max_size=n)))
    seams = data.draw(st.lists(st.booleans(), min_size=n, max_size=n))  # seams[i]: next_obs[i-1] != obs[i]
    rewards = np.array(data.draw(st.lists(st.integers(-5, 5), min_size=n, max_size=n)), dtype=np.float64)
    obs = np.arange(n * int(np.prod(shape)), dtype=np.float32).reshape(n, *shape)
    nobs = np.roll(obs, -1, axis=0)
    for i in range(1, n):
        if seams[i]:
            nobs[i - 1].flat[-1] += 0.5  # one differing entry is a seam
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = OfflineDataset(obs, np.zeros(n, dtype=np.int64), rewards, nobs, term, tout)
    starts = [0] + [i for i in range(1, n) if term[i - 1] or tout[i - 1] or seams[i]]
    stops = starts[1:] + [n]
    bounds = ds.episode_bounds()
    assert bounds.dtype == np.int64 and bounds.shape == (len(starts), 2)
    assert bounds.tolist() == [[a, b] for a, b in zip(starts, stops, strict=True)]
    assert ds.episode_starts.tolist() == starts and ds.n_episodes == len(starts)
    assert ds.episodes() == [slice(a, b) for a, b in zip(starts, stops, strict=True)]
    assert ds.episode_lengths().tolist() == [b - a for a, b in zip(starts, stops, strict=True)]
    returns = [float(rewards[a:b].sum()) for a, b in zip(starts, stops, strict=True)]
    assert ds.episode_returns().tolist() == returns and ds.episode_returns().dtype == np.float64
    complete = [r for r, b in zip(returns, stops, strict=True) if term[b - 1] or tout[b - 1]]
    assert ds.episode_returns(complete_only=True).tolist() == complete
    assert ds.dones.tolist() == (term | tout).tolist()


def _episodic(n_ep: int, length: int = 3, **changes) -> OfflineDataset:
    n = n_ep * length
    obs = np.arange(2 * (n + 1), dtype=np.float32).reshape(n + 1, 2)
    term = np.arange(n) % length == length - 1
    kw = dict(observations=obs[:-1], actions=np.arange(n) % 3, rewards=np.arange(n, dtype=np.float32))
    kw.update(next_observations=obs[1:], terminals=term, infos={"step": np.arange(n)})
    kw.update(changes)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return OfflineDataset(**kw)


@pytest.mark.parametrize(("fraction", "n_val"), [(0.01, 1), (0.3, 3), (0.34, 3), (0.36, 4), (0.5, 5), (0.99, 9)])
def test_split_draws_whole_episodes_at_least_one_each_side(fraction, n_val):
    ds = _episodic(10)
    train, val = ds.split(fraction, seed=3)
    assert len(val) == 3 * n_val and len(train) == 3 * (10 - n_val)
    assert val.n_episodes == n_val and train.n_episodes == 10 - n_val
    steps = sorted(train.infos["step"].tolist() + val.infos["step"].tolist())
    assert steps == list(range(30))  # a partition of the transitions ...
    for part in (train, val):
        assert all(b - a == 3 for a, b in part.episode_bounds())  # ... into whole episodes
    again = ds.split(fraction, seed=3)[1]
    assert again.infos["step"].tolist() == val.infos["step"].tolist()  # the seed fixes the draw


def test_split_seeds_draw_different_episodes_and_bad_arguments_are_refused():
    ds = _episodic(12)
    draws = {tuple(ds.split(0.25, seed=s)[1].infos["step"][::3].tolist()) for s in range(6)}
    assert len(draws) > 1
    for bad in (0.0, 1.0, -0.1, 1.5):
        with pytest.raises(ValueError, match=rf"val_fraction must be in \(0, 1\), got {bad}"):
            ds.split(bad)
    err = _raises(_episodic(1).split, 0.5)
    assert _parts(err) == ("<memory>", "episodes", None, "at least 2 episodes to split", "1")


def test_subset_keeps_every_field_and_the_source_unless_given():
    masks = np.ones((6, 3))
    ds = _episodic(2, source="orig.npz", action_masks=masks, next_action_masks=masks, timeouts=np.arange(6) == 4)
    sub = ds.subset(slice(2, 5))
    assert sub.source == "orig.npz" and len(sub) == 3
    assert sub.infos["step"].tolist() == [2, 3, 4] and sub.timeouts.tolist() == [False, False, True]
    assert sub.action_masks.shape == (3, 3) and sub.next_action_masks.shape == (3, 3)
    assert sub.rewards.tolist() == [2.0, 3.0, 4.0] and sub.actions.tolist() == [2, 0, 1]
    assert ds.subset(np.arange(6) < 2, source="head").source == "head"
    plain = _ds().subset(slice(0, 2))
    assert plain.infos is None and plain.action_masks is None


def test_replace_refuses_unknown_fields_naming_them():
    with pytest.raises(TypeError, match=r"OfflineDataset.replace\(\): unknown fields \['bogus', 'zz'\]; fields: \["):
        _ds().replace(zz=1, bogus=2)
    assert _ds().replace(source="new").source == "new"


# ------------------------------------------------------------------------------------------------ statistics
def test_summary_of_a_discrete_dataset():
    obs = np.array([[0, 10], [1, 10], [2, 10], [3, 10], [4, 10], [5, 14]], dtype=np.float32)
    nobs = np.array([[1, 10], [9, 9], [3, 10], [4, 10], [5, 14], [6, 14]], dtype=np.float32)
    masks = np.array([[1, 1, 0, 1]] * 5 + [[1, 1, 1, 1]])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = OfflineDataset(obs, [0, 1, 1, 3, 0, 0], [1, 2, 3, 4, 5, 6], nobs, [0, 1, 0, 0, 0, 1],
                            [0, 0, 0, 1, 0, 0], action_masks=masks)  # fmt: skip
    s = ds.summary()
    assert s["size"] == 6 and s["episodes"] == 3 and s["terminals"] == 2 and s["timeouts"] == 1
    assert s["episode_length"] == {"mean": 2.0, "min": 2, "max": 2}
    assert s["returns"] == {"mean": 7.0, "std": pytest.approx(np.std([3, 7, 11])), "min": 3.0, "p25": 5.0,
                            "median": 7.0, "p75": 9.0, "max": 11.0}  # fmt: skip
    assert s["reward"] == {"mean": 3.5, "min": 1.0, "max": 6.0}
    cov = s["action_coverage"]
    assert cov["counts"] == [3, 2, 0, 1] and cov["fraction"] == [0.5, 2 / 6, 0.0, 1 / 6]
    assert cov["unseen_actions"] == [2] and cov["allowed_fraction"] == [1.0, 1.0, 1 / 6, 1.0]
    ranges = s["observation_ranges"]
    assert ranges["min"] == [0.0, 10.0] and ranges["max"] == [5.0, 14.0]
    assert ranges["mean"] == pytest.approx([2.5, 64 / 6]) and ranges["std"] == pytest.approx(obs.std(axis=0))
    assert "allowed_fraction" not in _ds().summary()["action_coverage"]


def test_summary_of_a_continuous_dataset():
    acts = np.array([[0.5, -1.0], [1.0, 0.0], [0.0, 0.0], [-0.5, 0.2]], dtype=np.float32)
    cov = _ds(actions=acts).summary()["action_coverage"]
    assert cov["min"] == [-0.5, -1.0] and cov["max"] == [1.0, pytest.approx(0.2)]
    assert cov["mean"] == pytest.approx([0.25, -0.2]) and cov["std"] == pytest.approx(acts.std(axis=0))
    assert set(cov) == {"min", "max", "mean", "std"}


def test_normalized_score_uses_the_reference_scores_of_the_metadata():
    ds = _ds(metadata={"ref_min_score": -20, "ref_max_score": 80})
    assert ds.normalized_score(30.0) == 50.0 and type(ds.normalized_score(30.0)) is float
    assert ds.normalized_score(np.array([-20.0, 80.0, 180.0])).tolist() == [0.0, 100.0, 200.0]
    for missing, meta in (("ref_min_score", {"ref_max_score": 1}), ("ref_max_score", {"ref_min_score": 0})):
        err = _raises(_ds(metadata=meta, source="d.h5").normalized_score, 1.0)
        assert _parts(err) == ("d.h5", f"metadata/{missing}", None, "a reference score", "missing")


# ------------------------------------------------------------------------------------------------ to_dict, header, repr
def test_to_dict_has_the_optional_keys_only_when_present():
    assert list(_ds().to_dict()) == ["observations", "actions", "rewards", "next_observations", "terminals", "timeouts"]
    ds = _ds(action_masks=_MASKS_3, next_action_masks=_MASKS_3, infos={"k": np.arange(4)})
    d = ds.to_dict()
    assert d["action_masks"] is ds.action_masks and d["next_action_masks"] is ds.next_action_masks
    assert d["infos"] == ds.infos and d["infos"] is not ds.infos and d["observations"] is ds.observations


def test_header_and_repr():
    ds = _ds(metadata={"env_id": "X-v0"}, source="f.npz")
    h = ds.header()
    assert h["format"] == "sb3_offline.OfflineDataset" and h["version"] == 1 and h["metadata"] == {"env_id": "X-v0"}
    assert h["action_space"] == {"type": "Discrete", "n": 3, "start": 0} or h["action_space"]["type"] == "Discrete"
    assert h["observation_space"]["type"] == "Box" and len(h) == 5
    assert repr(ds) == (
        "OfflineDataset(n=4, episodes=1, obs=Box([0. 1.], [8. 9.], (2,), float32), act=Discrete(3), source='f.npz')"
    )
    assert len(ds) == 4 and ds.is_discrete and ds.n_actions == 3
    box = _ds(actions=np.zeros((4, 2)))
    assert not box.is_discrete and box.n_actions is None


# ------------------------------------------------------------------------------------------------ feature scales
def test_constant_and_extreme_features_are_named_with_the_metadata_names():
    obs = np.array([[1.0, 0.0, 5.0], [1.0, 1e9, 5.0], [1.0, 2.0, 5.0], [1.0, 3.0, 5.0]])
    names = {"observation_names": ["bias", "spike", "flat"]}
    with pytest.warns(UserWarning) as record:
        _raw = OfflineDataset(obs, [0, 1, 0, 1], np.zeros(4), obs + 0, [0, 0, 0, 1], metadata=names, source="s.npz")
    messages = [str(w.message) for w in record]
    assert messages[0] == (
        "s.npz: 2 constant observation feature(s) (std 0 over 4 rows; they carry no information and normalisation "
        "leaves them unscaled): observation feature 0 ('bias') = 1.0, observation feature 2 ('flat') = 5.0"
    )
    std = float(obs[:, 1].std())
    assert messages[1] == (
        f"s.npz: observation feature 1 ('spike') has an extreme std {std:.3g} (> 1e+06); most extreme value "
        "1000000000.0 at index 1 (corrupt data?)"
    )
    assert len(messages) == 2


@NOT_UNDER_MUTMUT
def test_feature_scale_warnings_point_at_the_callers_line():
    with pytest.warns(UserWarning, match="constant") as record:
        OfflineDataset([[1.0], [1.0]], [0, 1], [0, 0], [[1.0], [1.0]], [0, 1])
    assert record[0].filename == __file__


@pytest.mark.parametrize("names", [["a", "b"], ["a", 2, "c"], "abc", None])
def test_feature_names_are_used_only_when_they_fit(names):
    obs = np.array([[1.0, 0.0, 5.0], [1.0, 1.0, 5.0]])
    with pytest.warns(UserWarning) as record:
        OfflineDataset(obs, [0, 1], [0, 0], obs + 0, [0, 1], metadata={"observation_names": names})
    message = str(record[0].message)
    if isinstance(names, list) and len(names) == 3:  # the string names are used, a non-string one is not
        assert "observation feature 0 ('a') = 1.0, observation feature 2 ('c') = 5.0" in message
        names = [7, *names[1:]]  # a copy: the parameter list is shared between runs in one process
        with pytest.warns(UserWarning, match=r"observation feature 0 = 1.0, observation feature 2 \('c'\) = 5.0"):
            OfflineDataset(obs, [0, 1], [0, 0], obs + 0, [0, 1], metadata={"observation_names": names})
    else:
        assert "observation feature 0 = 1.0, observation feature 2 = 5.0" in message


def test_no_scale_warning_for_a_single_row():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        OfflineDataset([[1.0, 1.0]], [0], [0], [[1.0, 1.0]], [1])


# ------------------------------------------------------------------------------------------------ combination
def test_concatenate_joins_every_field_in_order():
    a = _episodic(1, source="a.npz", metadata={"who": "a"}, action_masks=np.ones((3, 3)), timeouts=[0, 0, 1])
    b = _episodic(2, source="b.npz", metadata={"who": "b"}, action_masks=np.ones((6, 3)), timeouts=np.zeros(6))
    b = b.replace(rewards=b.rewards + 100, infos={"step": b.infos["step"] + 10})
    c = OfflineDataset.concatenate([a, b])
    assert len(c) == 9 and c.source == "a.npz" and c.metadata == {"who": "a"}
    assert c.rewards.tolist() == [0, 1, 2] + [100 + x for x in range(6)]
    assert c.infos["step"].tolist() == [0, 1, 2] + [10 + x for x in range(6)]
    assert c.timeouts.tolist() == [False, False, True] + [False] * 6 and c.terminals.sum() == 3
    assert c.action_masks.shape == (9, 3) and c.next_action_masks is None
    assert c.observation_space is a.observation_space and c.action_space is a.action_space
    np.testing.assert_array_equal(c.next_observations, np.concatenate([a.next_observations, b.next_observations]))
    np.testing.assert_array_equal(c.actions, np.concatenate([a.actions, b.actions]))
    assert OfflineDataset.concatenate([a, b], metadata={"m": 1}).metadata == {"m": 1}
    nm = _episodic(1, next_action_masks=np.ones((3, 3)))
    joined = OfflineDataset.concatenate([nm, nm])
    assert joined.next_action_masks.shape == (6, 3) and joined.action_masks is None


def test_concatenate_refuses_mixes_naming_the_odd_dataset():
    a = _episodic(1, action_masks=np.ones((3, 3)))
    plain = _episodic(1, source="p.npz")
    err = _raises(OfflineDataset.concatenate, [a, plain])
    assert _parts(err) == ("p.npz", "action_masks", None, "masks in all or none of the datasets", "a mix")
    nm = _episodic(1, next_action_masks=np.ones((3, 3)))
    err = _raises(OfflineDataset.concatenate, [nm, plain])
    assert _parts(err) == ("p.npz", "next_action_masks", None, "masks in all or none of the datasets", "a mix")
    other = _episodic(1, infos={"other": np.arange(3)}, source="o.npz")
    err = _raises(OfflineDataset.concatenate, [plain, other])
    assert _parts(err) == ("o.npz", "infos", None, "the same info keys {'step'}", "{'other'}")
    none = _episodic(1, infos=None, source="n.npz")
    err = _raises(OfflineDataset.concatenate, [plain, none])
    assert _parts(err) == ("n.npz", "infos", None, "the same info keys {'step'}", "None")
    assert OfflineDataset.concatenate([none, none]).infos is None
    err = _raises(OfflineDataset.concatenate, [])
    assert _parts(err) == ("<memory>", "datasets", None, "at least one dataset", "none")


# ------------------------------------------------------------------------------------------------ from_dict
def test_from_dict_requires_a_mapping_with_every_required_key():
    err = _raises(OfflineDataset.from_dict, [1, 2], source="x.pkl")
    assert _parts(err) == ("x.pkl", "<root>", None, "a dict of arrays", "list")
    data = _base()
    del data["rewards"]
    err = _raises(OfflineDataset.from_dict, data)
    keys = "['actions', 'next_observations', 'observations', 'terminals']"
    assert _parts(err) == ("<dict>", "rewards", None, "the key to be present", f"keys {keys}")


def test_from_dict_passes_every_optional_key_and_merges_metadata():
    data = _base(timeouts=[0, 1, 0, 0], action_masks=_MASKS_3, next_action_masks=_MASKS_3)
    data["metadata"] = {"env_id": "E", "keep": 1}
    data["infos/qpos"] = np.arange(4)
    data["infos"] = {"qvel": np.arange(4) * 2, "qpos": np.arange(4) + 10}
    box = spaces.Box(-100, 100, (2,), np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = OfflineDataset.from_dict(data, observation_space=box, source="d4rl.h5", metadata={"env_id": "F"})
    assert ds.metadata == {"env_id": "F", "keep": 1} and ds.source == "d4rl.h5" and ds.observation_space == box
    assert ds.timeouts.tolist() == [False, True, False, False]
    assert ds.action_masks.shape == ds.next_action_masks.shape == (4, 3)
    assert ds.infos["qpos"].tolist() == [10, 11, 12, 13] and ds.infos["qvel"].tolist() == [0, 2, 4, 6]
    flat_only = {**_base(), "infos/qpos": np.arange(4)}
    assert OfflineDataset.from_dict(flat_only).infos["qpos"].tolist() == [0, 1, 2, 3]
    act_box = spaces.Box(-5, 5, (1,), np.float32)
    assert OfflineDataset.from_dict(_base(), action_space=act_box).action_space == act_box
    assert OfflineDataset.from_dict({**_base(), "metadata": "junk"}).metadata == {}
    err = _raises(OfflineDataset.from_dict, {**_base(), "infos/a": np.arange(4), "infos": [1]})
    assert (err.field, err.expected) == ("infos", "a dict of arrays")


@pytest.mark.parametrize(("convert", "field"), [(v._to_masks, "action_masks"), (v.coerce_flags, "terminals")])
def test_non_numeric_bools_and_masks_name_the_source_and_the_field(convert, field):
    err = _raises(convert, "m.npz", field, np.array([["a", "b"]] * 2), 2)
    assert _parts(err) == ("m.npz", field, None, "a numeric or boolean array", "dtype <U1")


def test_unknown_key_warning_is_not_attributed_to_the_validation_module():
    # (the exact caller line is checked above; this part also holds under mutmut's extra frames)
    data = {"observations": np.array([[0.0], [1.0]]), "actions": [0, 1], "rewards": [0, 0]}
    data.update(next_observations=np.array([[1.0], [2.0]]), terminals=[0, 1], unrelated_stuff=[1, 2])
    with pytest.warns(UserWarning, match="unrelated_stuff") as record:
        OfflineDataset.from_dict(data)
    assert record[0].filename != errors.__file__


def test_masks_are_checked_against_a_shifted_env_space_column_by_column():
    masks = np.array([[0, 1, 1], [1, 1, 1], [1, 1, 1], [1, 1, 1]])  # column k: action start + k of the env
    ds = _ds(actions=np.array([1, 2, 1, 2]), action_masks=masks)
    err = _raises(ds.validate, action_space=spaces.Discrete(3, start=1))
    assert _parts(err) == ("<memory>", "action_masks", 0, "the logged action to be allowed by its mask",
                           "action 1 masked out")  # fmt: skip
    _ds(actions=np.array([1, 2, 1, 2]), action_masks=np.ones((4, 3))).validate(action_space=spaces.Discrete(3, start=1))


def test_a_single_action_and_the_edges_of_the_default_box():
    assert _ds(actions=np.zeros(N, dtype=np.int64)).action_space == spaces.Discrete(1)
    assert _ds(metadata={"n_actions": 3}, actions=np.zeros(N, dtype=np.int64)).action_space == spaces.Discrete(3)
    just_out = _ds(actions=np.array([[1.5], [-0.5], [0.0], [1.0]])).action_space  # |a| > 1: the data's range
    assert just_out.low.tolist() == [-0.5] and just_out.high.tolist() == [1.5]


def test_observation_bounds_are_not_checked_unless_asked():
    narrow = spaces.Box(0.0, 1.0, (2,), np.float32)  # the data go up to 9
    ds = _ds(observation_space=narrow)
    assert ds.observation_space is narrow
    ds.validate()
    with pytest.raises(DatasetError, match="values inside"):
        ds.validate(check_observation_bounds=True)


def test_save_and_the_load_classmethod_round_trip_with_loader_keywords(tmp_path):
    ds = _ds(metadata={"env_id": "X-v0"})
    ds.save(tmp_path / "d.npz")
    box = spaces.Box(-100.0, 100.0, (2,), np.float32)
    back = OfflineDataset.load(tmp_path / "d.npz", observation_space=box)
    assert back.observation_space == box and back.metadata == {"env_id": "X-v0"}
    np.testing.assert_array_equal(back.observations, ds.observations)
    np.testing.assert_array_equal(back.actions, ds.actions)
    assert OfflineDataset.load(str(tmp_path / "d.npz")).observation_space == ds.observation_space


def test_split_defaults_and_the_smallest_splittable_dataset():
    ds = _episodic(20)
    default_val = ds.split()[1]
    assert default_val.infos["step"].tolist() == ds.split(0.1, seed=0)[1].infos["step"].tolist()
    assert default_val.n_episodes == 2  # 10 % of 20 episodes
    train, val = _episodic(2).split(0.5)
    assert train.n_episodes == val.n_episodes == 1


def test_summary_counts_every_action_of_the_space_even_unseen_largest_ones():
    cov = _ds(action_masks=np.ones((N, 5))).summary()["action_coverage"]  # actions 0, 1, 2, 1 of Discrete(5)
    assert cov["counts"] == [1, 2, 1, 0, 0] and cov["unseen_actions"] == [3, 4]
    assert cov["fraction"] == [0.25, 0.5, 0.25, 0.0, 0.0] and cov["allowed_fraction"] == [1.0] * 5


def test_d4rl_score_in_float64_and_equal_references_refused():
    out = d4rl_score(np.array([1.0, 2.0], dtype=np.float32), 0.0, 3.0)
    assert out.dtype == np.float64 and out.tolist() == [100.0 / 3.0, 200.0 / 3.0]
    assert d4rl_score(np.float32(1.0), 0.0, 3.0) == 100.0 / 3.0
    with pytest.raises(ValueError, match=r"^expert_score and random_score must differ$"):
        d4rl_score(1.0, 2.0, 2.0)


def test_metadata_box_bounds_are_taken_as_float32_without_a_precision_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # gymnasium warns when float64 bounds are cast down
        space = OfflineDataset(
            np.arange(8.0).reshape(4, 2), np.zeros((4, 2)), np.zeros(4), np.arange(8.0).reshape(4, 2) + 1, [0, 0, 0, 1],
            metadata={"action_low": -0.1, "action_high": [0.1, 0.3]},
        ).action_space  # fmt: skip
    assert space.low.tolist() == [np.float32(-0.1)] * 2 and space.high.tolist() == [np.float32(0.1), np.float32(0.3)]


def test_episode_returns_are_summed_in_float64():
    ds = _ds(rewards=np.array([1e8, 1.0, 1.0, -1e8], dtype=np.float32))  # float32 sums would lose the two 1s
    assert ds.episode_returns().tolist() == [2.0]


def test_inferred_action_count_at_exactly_four_times_the_seen_actions_is_trusted():
    acts = np.append(np.arange(16), 67)  # 17 distinct actions, max + 1 = 68 = 4 * 17: not "beyond" the factor
    n = len(acts)
    obs = np.arange(2 * (n + 1), dtype=np.float32).reshape(n + 1, 2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = OfflineDataset(obs[:-1], acts, np.zeros(n), obs[1:], np.zeros(n))
    assert ds.action_space == spaces.Discrete(68)


def test_a_constant_feature_is_found_whatever_its_float32_value():
    obs = np.column_stack([np.full(7, 0.1), np.arange(7.0)])  # float32 0.1 x 7: a float32 std would be 7e-9, not 0
    with pytest.warns(UserWarning, match=r"1 constant observation feature\(s\) .*observation feature 0 = "):
        OfflineDataset(obs, np.zeros(7, dtype=np.int64), np.zeros(7), obs + 0, np.zeros(7))


def test_an_extreme_std_is_beyond_1e6_and_names_the_value_farthest_from_the_median():
    at_limit = np.column_stack([[-1e6, 1e6, -1e6, 1e6], np.arange(4.0)])  # std exactly 1e6: not reported
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        OfflineDataset(at_limit, [0, 1, 0, 1], np.zeros(4), at_limit + 0, [0, 0, 0, 1])
    spread = np.column_stack([[1e7, 1e7, 1e7, -3e6], np.arange(4.0)])
    with pytest.warns(UserWarning, match=r"most extreme value -3000000.0 at index 3 \(corrupt data\?\)"):
        OfflineDataset(spread, [0, 1, 0, 1], np.zeros(4), spread + 0, [0, 0, 0, 1])


def test_from_dict_names_its_source_in_key_errors_and_keeps_flat_infos_next_to_the_infos_dict():
    err = _raises(OfflineDataset.from_dict, {**_base(), "timeout": np.zeros(4)}, source="x.h5")
    assert (err.source, err.field) == ("x.h5", "timeout")
    data = {**_base(), "infos/extra": np.arange(4), "infos": {"qvel": np.arange(4) * 2}}
    assert sorted(OfflineDataset.from_dict(data).infos) == ["extra", "qvel"]


@pytest.mark.parametrize("field", ["observations", "next_observations", "rewards", "actions"])
def test_a_non_numeric_field_is_named_with_the_source(field):
    kw = _base()
    kw[field] = np.full(np.shape(kw[field]), "x")
    err = _raises(OfflineDataset, **kw, source="s.csv")
    assert _parts(err) == ("s.csv", field, None, "a numeric or boolean array", "dtype <U1")


def test_actions_at_float64_env_bounds_are_compared_in_float32():
    acts = np.array([[0.1], [-0.1], [0.0], [0.05]], dtype=np.float32)  # float32(0.1) is a bit above 0.1
    ds = _ds(actions=acts)
    ds.validate(action_space=spaces.Box(np.array([-0.1]), np.array([0.1]), dtype=np.float64))


def test_float_discrete_actions_beyond_2_to_53_are_refused_before_conversion():
    big = 2.0**53 + 2  # exactly representable, but past the range where every integer is
    kw = _base(actions=np.array([0.0, big, 1.0, 2.0]), action_space=spaces.Discrete(3))
    err = _raises(OfflineDataset, **kw)
    assert _parts(err) == ("<memory>", "actions", 1, "a valid discrete action", f"{np.float64(big)!r}")
