"""Contracts of dataset validation and the dataset object, stated one by one (issue 14, mutation score): every bad
input raises :class:`DatasetError` naming the source, the field, the first bad index, what was expected and what was
found, and the coercions, inference rules and episode bookkeeping of :class:`OfflineDataset` do what they document."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from sb3_offline.datasets import validation as v
from sb3_offline.datasets.core import OfflineDataset
from sb3_offline.datasets.validation import DatasetError

PROPS = settings(max_examples=30, deadline=None)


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
    err = _raises(v.check_keys, "f.h5", ["observations", "timeout"], KNOWN, what="HDF5 dataset")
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
        v.check_keys("<dict>", ["rewardz"], KNOWN)
    with pytest.warns(UserWarning) as record:
        v.check_keys("<dict>", ["zeta", "observations", "rwd", 5, "infos/qpos", "metadata/algo"], KNOWN)
    assert len(record) == 1
    assert str(record[0].message) == (
        "<dict>: ignoring unknown keys ['5', 'rwd', 'zeta'] (understood: ['observations', 'timeouts', 'rewards'])"
    )


def test_known_and_prefixed_keys_pass_silently():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        v.check_keys("<dict>", ["observations", "rewards", "infos/anything", "metadata/x"], KNOWN)
        v.check_keys("<dict>", [], KNOWN)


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
        out = v._to_bool("s", "terminals", arr, n)
        assert out.dtype == np.bool_ and out.shape == (n,) and out.tolist() == [x == 1 for x in values]
    else:
        i = next(k for k, x in enumerate(values) if x not in (0, 1))
        err = _raises(v._to_bool, "s", "terminals", arr, n)
        assert err.index == i and err.expected == "boolean values (bool, or 0/1)" and err.field == "terminals"
        assert err.source == "s" and err.got == repr(np.array(values)[i])


def test_bool_fields_keep_bools_and_a_column_of_one():
    b = np.array([True, False, True])
    assert v._to_bool("s", "t", b, 3).tolist() == [True, False, True]
    assert v._to_bool("s", "t", b[:, None], 3).tolist() == [True, False, True]
    assert v._to_bool("s", "t", np.array([0.0, 1.0, 1.0]), 3).tolist() == [False, True, True]


@pytest.mark.parametrize("shape", [(4,), (3, 2), (3, 1, 1), (1, 3)])
def test_bool_fields_of_a_wrong_shape_name_both_shapes(shape):
    err = _raises(v._to_bool, "f.npz", "timeouts", np.zeros(shape, dtype=bool), 3)
    assert _parts(err) == ("f.npz", "timeouts", None, "shape (3,)", f"shape {shape}")


def test_masks_accept_bools_and_0_1_and_name_the_first_other_value():
    ints = np.array([[1, 0, 1], [0, 1, 1]])
    assert v._to_masks("s", "action_masks", ints, 2).tolist() == [[True, False, True], [False, True, True]]
    assert v._to_masks("s", "action_masks", ints.astype(bool), 2).dtype == np.bool_
    bad = np.array([[1, 0, 1], [0, 2, 3]])
    err = _raises(v._to_masks, "m.h5", "next_action_masks", bad, 2)
    assert _parts(err) == ("m.h5", "next_action_masks", (1, 1), "boolean values", "np.int64(2)")


@pytest.mark.parametrize("shape", [(2,), (3, 4), (2, 0), (2, 2, 2)])
def test_masks_of_a_wrong_shape_name_both_shapes(shape):
    err = _raises(v._to_masks, "m.npz", "action_masks", np.ones(shape, dtype=bool), 2)
    assert _parts(err) == ("m.npz", "action_masks", None, "shape (2, n_actions)", f"shape {shape}")


# ------------------------------------------------------------------------------------------------ metadata
def test_metadata_is_copied_through_json():
    meta = {"a": (1, 2), "b": {"c": None}}
    out = v._json_check("s", meta)
    assert out == {"a": [1, 2], "b": {"c": None}} and out is not meta
    assert v._json_check("s", None) == {}


@pytest.mark.parametrize(("meta", "got"), [([1, 2], "list"), ("x", "str"), (3, "int")])
def test_metadata_that_is_not_a_dict_is_refused(meta, got):
    assert _parts(_raises(v._json_check, "s.npz", meta)) == ("s.npz", "metadata", None, "a dict", got)


@pytest.mark.parametrize(("meta", "got"), [({"x": float("nan")}, "Out of range float values are not JSON compliant")])
def test_metadata_with_nan_is_refused(meta, got):
    err = _raises(v._json_check, "s.npz", meta)
    assert _parts(err)[:4] == ("s.npz", "metadata", None, "a JSON-serialisable dict") and got in err.got


def test_metadata_that_json_cannot_write_is_refused_naming_the_problem():
    err = _raises(v._json_check, "s.npz", {"x": object()})
    assert _parts(err)[:4] == ("s.npz", "metadata", None, "a JSON-serialisable dict")
    assert "not JSON serializable" in err.got
