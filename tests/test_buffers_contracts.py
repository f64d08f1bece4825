"""Contracts of the tensor replay buffer (sb3_offline/common/buffers.py), stated directly on the buffer: defaults,
storage dtypes and shapes, growth, the max_size ring and eviction, truncation, sampling, masks, memory sharing
with a dataset, save/load validation and Box action scaling. No training here: every test runs in milliseconds."""

from __future__ import annotations

import signal
import warnings

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_offline import DatasetError, OfflineDataset
from sb3_offline.common import buffers as buffers_module
from sb3_offline.common.buffers import (
    BUFFER_FORMAT,
    BUFFER_FORMAT_VERSION,
    TensorReplayBuffer,
    scale_box_actions,
)
from sb3_offline.common.dataset_masks import dataset_masks

# the small datasets here end without a terminal: the buffer warns that the last row's next-state mask is unknown
pytestmark = pytest.mark.filterwarnings("ignore:.*next-state mask is unknown:UserWarning")

OBS = spaces.Box(-1, 1, (3,))
DISCRETE = spaces.Discrete(4)
BOX2_ACTIONS = spaces.Box(-1, 1, (2,))


def _rows(n: int, start: int = 0, obs_dim: int = 3) -> dict[str, np.ndarray]:
    """n transitions whose every field encodes the row number (start, start + 1, ...)."""
    k = np.arange(start, start + n, dtype=np.float32)
    return dict(
        observations=np.repeat(k[:, None], obs_dim, axis=1),
        actions=(np.arange(start, start + n) % 4).astype(np.int64),
        rewards=k + 0.5,
        next_observations=np.repeat(k[:, None] + 1000, obs_dim, axis=1),
        dones=np.zeros(n, np.float32),
    )


def _buffer(**kw) -> TensorReplayBuffer:
    return TensorReplayBuffer(OBS, DISCRETE, **kw)


def _dataset(n: int = 12, masks: bool = True, seed: int = 0, **kw) -> OfflineDataset:
    """A discrete dataset (4 actions) of one long episode; masks forbid action 3 on even rows."""
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(n + 1, 3)).astype(np.float32)
    actions = rng.integers(0, 3, n).astype(np.int64)
    action_masks = np.ones((n, 4), bool)
    action_masks[::2, 3] = False
    fields = dict(
        observations=obs[:-1],
        actions=actions,
        rewards=rng.normal(size=n).astype(np.float32),
        next_observations=obs[1:],
        terminals=np.zeros(n, bool),
        action_masks=action_masks if masks else None,
    )
    fields.update(kw)
    return OfflineDataset(**fields)


# ---------------------------------------------------------------------------- construction and storage
def test_constructor_defaults_and_derived_sizes():
    buffer = _buffer()
    assert buffer.device == th.device("cpu") and buffer.capacity == 1024
    assert buffer.max_size is None and buffer.evict_offline is False and buffer.with_masks is False
    assert (buffer.size, buffer.n_offline, buffer._next_online, len(buffer)) == (0, 0, 0, 0)
    assert buffer.masks_used is False and buffer._borrowed_rows == 0
    assert (buffer.obs_dim, buffer.discrete, buffer.n_actions, buffer.action_dim) == (3, True, 4, 1)
    box = TensorReplayBuffer(spaces.Box(-1, 1, (2, 3)), spaces.Box(-1, 1, (2, 3)), capacity=5, with_masks=True)
    assert (box.obs_dim, box.discrete, box.n_actions, box.action_dim, box.capacity) == (6, False, None, 6, 5)
    assert box.with_masks is False  # masks exist for discrete actions only
    assert _buffer(with_masks=True).with_masks is True
    assert _buffer(capacity=0).capacity == 1 and _buffer(capacity=-3).capacity == 1


def test_storage_dtypes_shapes_and_zero_initialisation():
    fields = _buffer(capacity=6)._data
    assert set(fields) == {"observations", "next_observations", "actions", "rewards", "dones"}
    for name, shape, dtype in [
        ("observations", (6, 3), th.float32),
        ("next_observations", (6, 3), th.float32),
        ("actions", (6,), th.long),
        ("rewards", (6,), th.float32),
        ("dones", (6,), th.float32),
    ]:
        assert fields[name].shape == shape and fields[name].dtype == dtype, name
        assert not fields[name].any(), name
    box = TensorReplayBuffer(OBS, spaces.Box(-1, 1, (2,)), capacity=6)._data["actions"]
    assert box.shape == (6, 2) and box.dtype == th.float32 and not box.any()


def test_extend_stores_every_field_converted_to_the_buffer_dtypes():
    buffer = _buffer(capacity=2)
    rows = _rows(3)
    rows["dones"] = np.array([True, False, True])
    rows["actions"] = rows["actions"].astype(np.float64)  # any numeric input is converted
    buffer.extend(th.as_tensor(rows["observations"]), rows["actions"], rows["rewards"].tolist(),
                  rows["next_observations"], rows["dones"])  # fmt: skip
    got = buffer.fields()
    assert buffer.size == 3 and buffer.n_offline == 0
    np.testing.assert_array_equal(got["observations"].numpy(), rows["observations"])
    np.testing.assert_array_equal(got["next_observations"].numpy(), rows["next_observations"])
    assert got["actions"].dtype == th.long and got["actions"].tolist() == [0, 1, 2]
    np.testing.assert_array_equal(got["rewards"].numpy(), [0.5, 1.5, 2.5])
    assert got["dones"].dtype == th.float32 and got["dones"].tolist() == [1.0, 0.0, 1.0]
    # Box actions keep their shape
    box = TensorReplayBuffer(OBS, spaces.Box(-1, 1, (2,)))
    box.extend(rows["observations"], np.array([[0.1, -0.2], [0.3, 0.4], [-1, 1]]), rows["rewards"],
               rows["next_observations"], rows["dones"])  # fmt: skip
    np.testing.assert_allclose(box.fields()["actions"].numpy(), [[0.1, -0.2], [0.3, 0.4], [-1, 1]], rtol=1e-6)


def test_extend_of_nothing_changes_nothing():
    buffer = _buffer(max_size=2)
    buffer.extend(*[np.zeros((0, 3))] * 5, offline=True)
    assert buffer.size == 0 and buffer.n_offline == 0
    buffer.extend(**_rows(2), offline=True)
    buffer.extend(np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros((0, 3)), np.zeros(0), offline=True)
    assert buffer.size == 2 and buffer.n_offline == 2


def test_capacity_doubles_as_needed_and_is_capped_by_max_size():
    buffer = _buffer(capacity=2)
    buffer.extend(**_rows(2))
    assert buffer.capacity == 2
    buffer.extend(**_rows(1, 2))
    assert buffer.capacity == 4
    buffer.extend(**_rows(5, 3))
    assert buffer.capacity == 8 and buffer.size == 8
    np.testing.assert_array_equal(buffer.fields()["rewards"].numpy(), np.arange(8) + 0.5)
    capped = _buffer(capacity=2, max_size=5)
    capped.extend(**_rows(3))
    assert capped.capacity == 4
    capped.extend(**_rows(2, 3))
    assert capped.capacity == 5 and capped.size == 5
    for name, values in capped._data.items():
        assert len(values) == 5, name


def test_no_reallocation_while_capacity_suffices():
    buffer = _buffer(capacity=8)
    pointers = {k: v.data_ptr() for k, v in buffer._data.items()}
    buffer.extend(**_rows(3))
    buffer.extend(**_rows(5, 3))
    assert {k: v.data_ptr() for k, v in buffer._data.items()} == pointers


# ---------------------------------------------------------------------------- max_size: ring and eviction
def test_max_size_ring_overwrites_the_oldest_online_rows_only():
    buffer = _buffer(max_size=5)
    buffer.extend(**_rows(2), offline=True)
    buffer.extend(**_rows(2, 100))
    assert buffer.size == 4 and buffer._next_online == 0
    buffer.extend(**_rows(3, 200))  # one free row (row 4), then the ring from the oldest online row (row 2)
    assert buffer.size == 5 and buffer._next_online == 2 and buffer.n_offline == 2
    np.testing.assert_array_equal(buffer.fields()["rewards"].numpy(), [0.5, 1.5, 201.5, 202.5, 200.5])
    buffer.extend(**_rows(2, 300))  # the ring goes on at row 4, then wraps to row 2
    np.testing.assert_array_equal(buffer.fields()["rewards"].numpy(), [0.5, 1.5, 301.5, 202.5, 300.5])
    assert buffer._next_online == 4 and buffer.n_offline == 2


def test_max_size_ring_exactly_at_the_cap_writes_row_by_row():
    buffer = _buffer(max_size=3)
    buffer.extend(**_rows(3))  # exactly fills the cap: appended, no ring yet
    assert buffer.size == 3 and buffer._next_online == 0
    buffer.extend(**_rows(1, 10))
    np.testing.assert_array_equal(buffer.fields()["rewards"].numpy(), [10.5, 1.5, 2.5])
    assert buffer._next_online == 1


def test_evict_offline_overwrites_offline_rows_and_shrinks_n_offline():
    buffer = _buffer(max_size=4, evict_offline=True)
    buffer.extend(**_rows(4), offline=True)
    assert buffer.n_offline == 4
    buffer.extend(**_rows(1, 50))
    assert buffer.n_offline == 0  # row 0 was offline data and is now online
    np.testing.assert_array_equal(buffer.fields()["rewards"].numpy(), [50.5, 1.5, 2.5, 3.5])
    kept = _buffer(max_size=6, evict_offline=True)
    kept.extend(**_rows(3), offline=True)
    kept.extend(**_rows(2, 10))
    kept.extend(**_rows(2, 20))  # one free row, then row 0
    assert kept.n_offline == 0 and kept.size == 6
    between = _buffer(max_size=4, evict_offline=True)
    between.extend(**_rows(2), offline=True)
    between._next_online = 1  # the ring's next write is row 1: rows [0, 1) stay offline
    between.extend(**_rows(2, 10))
    between.extend(**_rows(1, 20))
    assert between.n_offline == 1


def test_full_of_offline_data_without_eviction_is_a_clear_error():
    buffer = _buffer(max_size=3)
    buffer.extend(**_rows(3), offline=True)
    full = r"full of offline data \(max_size=3, offline rows=3\) and evict_offline=False"
    with pytest.raises(ValueError, match=full):
        buffer.extend(**_rows(1, 10))
    assert buffer.size == 3


def test_offline_rows_must_come_first_and_fit_max_size():
    buffer = _buffer(max_size=4)
    buffer.extend(**_rows(2), offline=True)
    buffer.extend(**_rows(1, 10), offline=True)  # still only offline rows: allowed
    assert buffer.n_offline == 3
    with pytest.raises(ValueError, match="max_size=4 cannot hold 5 offline rows: 1 would be dropped"):
        buffer.extend(**_rows(2, 20), offline=True)
    buffer.extend(**_rows(1, 30))
    assert buffer.n_offline == 3
    with pytest.raises(ValueError, match="Offline data must be added before any online transition"):
        buffer.extend(**_rows(1, 40), offline=True)
    exact = _buffer(max_size=2)
    exact.extend(**_rows(2), offline=True)  # exactly the cap is fine
    assert exact.n_offline == 2


# ---------------------------------------------------------------------------- SB3 add: truncation
def test_add_stores_time_outs_as_not_done_and_flattens_done():
    buffer = _buffer()
    obs = np.arange(9, dtype=np.float32).reshape(3, 3)
    infos = [{"TimeLimit.truncated": True}, {}, {"TimeLimit.truncated": False}]
    buffer.add(obs, obs + 1, np.array([[1], [2], [3]]), np.array([1.0, 2.0, 3.0]), np.array([[1], [1], [0]]), infos)
    got = buffer.fields()
    assert got["dones"].tolist() == [0.0, 1.0, 0.0]
    assert got["actions"].tolist() == [1, 2, 3] and got["rewards"].tolist() == [1.0, 2.0, 3.0]
    np.testing.assert_array_equal(got["observations"].numpy(), obs)
    np.testing.assert_array_equal(got["next_observations"].numpy(), obs + 1)


def test_add_passes_masks_of_obs_and_next_obs():
    buffer = _buffer(with_masks=True)
    obs = np.zeros((2, 3), np.float32)
    mask = np.array([[1, 1, 0, 1], [1, 1, 1, 1]], bool)
    next_mask = np.array([[1, 0, 1, 1], [0, 1, 1, 1]], bool)
    zeros = np.zeros(2)
    buffer.add(obs, obs, zeros, zeros, zeros, [{}, {}], action_masks=mask, next_action_masks=next_mask)
    assert buffer.masks_used
    np.testing.assert_array_equal(buffer.fields()["action_masks"].numpy(), mask)
    np.testing.assert_array_equal(buffer.fields()["next_action_masks"].numpy(), next_mask)


# ---------------------------------------------------------------------------- masks online
def test_mask_fields_appear_only_once_a_mask_forbids_an_action():
    buffer = _buffer(with_masks=True, capacity=4)
    allowed = np.ones((2, 4), bool)
    buffer.extend(**_rows(2), action_masks=allowed, next_action_masks=allowed)
    assert not buffer.masks_used and "action_masks" not in buffer._data
    assert buffer.sample(4).action_masks is None and buffer.sample(4).next_action_masks is None
    forbid = allowed.copy()
    forbid[1, 2] = False
    buffer.extend(**_rows(2, 2), action_masks=None, next_action_masks=forbid)
    assert buffer.masks_used
    masks = buffer.fields()
    assert masks["action_masks"].dtype == th.bool and masks["action_masks"].shape == (4, 4)
    assert masks["action_masks"].all()  # earlier rows and a missing mask: everything allowed
    np.testing.assert_array_equal(masks["next_action_masks"].numpy(), np.concatenate([allowed, forbid]))
    buffer.extend(**_rows(1, 4), action_masks=forbid[1:])  # growth keeps the mask fields
    assert buffer._data["action_masks"].shape == (8, 4) and buffer._data["next_action_masks"][5:].all()
    assert buffer.fields()["action_masks"][4].tolist() == [True, True, False, True]
    assert buffer.fields()["next_action_masks"][4].all()
    sample = buffer.sample(64)
    assert sample.action_masks.shape == (64, 4) and sample.next_action_masks.shape == (64, 4)
    # without with_masks, or for Box actions, masks are ignored
    plain = _buffer(capacity=4)
    plain.extend(**_rows(2), action_masks=forbid)
    assert not plain.masks_used and plain.sample(2).action_masks is None


def test_masks_forbidding_only_in_the_first_argument_are_noticed():
    buffer = _buffer(with_masks=True)
    forbid = np.ones((1, 4), bool)
    forbid[0, 0] = False
    buffer.extend(**_rows(1), action_masks=forbid, next_action_masks=None)
    assert buffer.masks_used and buffer.fields()["action_masks"][0].tolist() == [False, True, True, True]


# ---------------------------------------------------------------------------- sampling
def test_sample_draws_uniformly_over_exactly_the_stored_rows():
    buffer = _buffer(capacity=64)
    buffer.extend(**_rows(5))
    th.manual_seed(0)
    batch = buffer.sample(2000)
    assert batch.observations.shape == (2000, 3) and batch.next_observations.shape == (2000, 3)
    assert batch.actions.shape == (2000,) and batch.rewards.shape == (2000,) and batch.dones.shape == (2000,)
    rows = batch.rewards - 0.5  # each field encodes its row: every row, and only stored rows, appear
    assert sorted(set(rows.long().tolist())) == [0, 1, 2, 3, 4]
    counts = th.bincount(rows.long(), minlength=5).float()
    assert counts.min() > 300  # uniform: 400 expected per row
    np.testing.assert_array_equal(batch.observations[:, 0].numpy(), rows.numpy())
    np.testing.assert_array_equal(batch.next_observations[:, 0].numpy(), rows.numpy() + 1000)
    np.testing.assert_array_equal(batch.actions.numpy(), rows.long().numpy() % 4)
    assert not batch.dones.any() and batch.action_masks is None and batch.next_action_masks is None
    assert batch.observations.device == buffer.device


def test_sample_of_an_empty_buffer_is_a_clear_error():
    with pytest.raises(ValueError, match="Cannot sample from an empty replay buffer"):
        _buffer().sample(4)
    one = _buffer()
    one.extend(**_rows(1))
    assert one.sample(3).rewards.tolist() == [0.5, 0.5, 0.5]


# ---------------------------------------------------------------------------- from a dataset
def test_from_dataset_holds_the_dataset_as_offline_rows():
    data = _dataset(12, terminals=np.arange(12) % 5 == 4, timeouts=np.arange(12) == 6)
    buffer = TensorReplayBuffer.from_dataset(data, OBS, DISCRETE, max_size=20)
    assert buffer.with_masks and buffer.masks_used and buffer.max_size == 20 and not buffer.evict_offline
    assert (buffer.size, buffer.n_offline, buffer.capacity, buffer._next_online, buffer._borrowed_rows) == (
        12, 12, 12, 0, 12)  # fmt: skip
    got = buffer.fields()
    np.testing.assert_array_equal(got["observations"].numpy(), data.observations)
    np.testing.assert_array_equal(got["next_observations"].numpy(), data.next_observations)
    np.testing.assert_array_equal(got["actions"].numpy(), data.actions)
    np.testing.assert_array_equal(got["rewards"].numpy(), data.rewards)
    assert got["dones"].dtype == th.float32
    np.testing.assert_array_equal(got["dones"].numpy(), data.terminals.astype(np.float32))  # time-outs bootstrap
    np.testing.assert_array_equal(got["action_masks"].numpy(), data.action_masks)
    assert got["actions"].dtype == th.long and got["action_masks"].dtype == th.bool
    # then online rows come after it
    buffer.extend(**_rows(2, 100))
    assert buffer.size == 14 and buffer.n_offline == 12 and buffer.capacity >= 14
    evicting = TensorReplayBuffer.from_dataset(data, OBS, DISCRETE, max_size=12, evict_offline=True)
    assert evicting.evict_offline
    evicting.extend(**_rows(1, 100))
    assert evicting.fields()["rewards"][0] == 100.5


def test_from_dataset_box_actions_are_scaled_and_masks_unused():
    space = spaces.Box(np.array([0.0, -2.0], np.float32), np.array([4.0, 2.0], np.float32))
    data = _dataset(4, masks=False, actions=np.array([[0, -2], [4, 2], [2, 0], [1, 1]], np.float32),
                    action_space=space)  # fmt: skip
    buffer = TensorReplayBuffer.from_dataset(data, OBS, space)
    assert not buffer.with_masks and not buffer.masks_used
    np.testing.assert_allclose(buffer.fields()["actions"].numpy(), [[-1, -1], [1, 1], [0, 0], [-0.5, 0.5]])
    assert buffer.fields()["actions"].dtype == th.float32


def test_dataset_with_all_true_masks_stores_no_mask_fields():
    data = _dataset(6, masks=False, action_masks=np.ones((6, 4), bool))
    buffer = TensorReplayBuffer.from_dataset(data, OBS, DISCRETE)
    assert not buffer.masks_used and "action_masks" not in buffer._data and buffer.sample(3).action_masks is None
    no_masks = TensorReplayBuffer(OBS, DISCRETE, with_masks=False)
    no_masks.add_dataset(_dataset(6))
    assert not no_masks.masks_used


def test_masks_of_next_state_only_are_stored():
    data = _dataset(6, masks=False)
    forbid_next = np.ones((6, 4), bool)
    forbid_next[2, 1] = False
    data.next_action_masks = forbid_next
    buffer = TensorReplayBuffer.from_dataset(data, OBS, DISCRETE)
    assert buffer.masks_used and buffer.fields()["action_masks"].all()
    np.testing.assert_array_equal(buffer.fields()["next_action_masks"].numpy(), forbid_next)


def test_action_mask_fn_is_applied_to_the_dataset():
    data = _dataset(8, masks=False, actions=np.zeros(8, np.int64))

    def mask_fn(obs):
        masks = np.ones((len(obs), 4), bool)
        masks[:, 3] = obs[:, 0] > 0
        return masks

    buffer = TensorReplayBuffer.from_dataset(data, OBS, DISCRETE, action_mask_fn=mask_fn)
    np.testing.assert_array_equal(buffer.fields()["action_masks"].numpy(), mask_fn(data.observations))
    np.testing.assert_array_equal(buffer.fields()["next_action_masks"].numpy(), mask_fn(data.next_observations))


def test_add_dataset_needs_an_empty_buffer_and_room():
    buffer = _buffer()
    buffer.extend(**_rows(1))
    with pytest.raises(ValueError, match="add_dataset needs an empty buffer; this one holds 1 rows"):
        buffer.add_dataset(_dataset(4))
    with pytest.raises(ValueError, match=r"buffer_size=3 is smaller than the dataset \(4 transitions\): 1 rows"):
        _buffer(max_size=3).add_dataset(_dataset(4))
    exact = _buffer(max_size=4)
    exact.add_dataset(_dataset(4))
    assert exact.size == 4


def test_offline_rows_are_shared_on_the_cpu_and_copied_before_eviction():
    data = _dataset(6, masks=False)
    buffer = TensorReplayBuffer.from_dataset(data, OBS, DISCRETE, max_size=6, evict_offline=True)
    assert buffer.fields()["observations"].data_ptr() == data.observations.ctypes.data
    buffer.to("cpu")  # staying on the CPU keeps the sharing, and so the copy-before-write
    assert buffer._borrowed_rows == 6
    before = data.observations.copy()
    buffer.extend(**_rows(2, 100))
    np.testing.assert_array_equal(data.observations, before)
    assert buffer.fields()["observations"][0, 0] == 100 and buffer._borrowed_rows == 0


def test_adopt_shares_only_contiguous_writable_arrays_of_the_right_dtype():
    buffer = _buffer()
    shared = np.arange(6, dtype=np.float32)
    assert buffer._adopt(shared, th.float32).data_ptr() == shared.ctypes.data
    for array in [np.arange(12, dtype=np.float32)[::2], np.arange(6, dtype=np.float64)]:
        tensor = buffer._adopt(array, th.float32)
        assert tensor.dtype == th.float32 and tensor.data_ptr() != array.ctypes.data
        np.testing.assert_array_equal(tensor.numpy(), array)
    frozen = np.arange(6, dtype=np.float32)
    frozen.flags.writeable = False
    tensor = buffer._adopt(frozen, th.float32)
    assert tensor.data_ptr() != frozen.ctypes.data
    tensor[0] = 9.0  # writable, and the frozen array is untouched
    assert frozen[0] == 0.0
    assert buffer._adopt(np.array([1, 0], np.int32), th.bool).dtype == th.bool
    assert buffer._adopt(np.array([1, 2], np.int32), th.long).dtype == th.long


def test_fields_are_the_stored_rows_only():
    buffer = _buffer(capacity=16)
    buffer.extend(**_rows(3))
    shapes = {k: tuple(v.shape) for k, v in buffer.fields().items()}
    assert shapes == {"observations": (3, 3), "next_observations": (3, 3), "actions": (3,), "rewards": (3,),
                      "dones": (3,)}  # fmt: skip


# ---------------------------------------------------------------------------- state_dict / load_state_dict
def _filled(masks: bool = True) -> TensorReplayBuffer:
    buffer = TensorReplayBuffer.from_dataset(_dataset(6, masks=masks), OBS, DISCRETE, max_size=10)
    buffer.extend(**_rows(3, 100))
    return buffer


def test_state_dict_holds_rows_and_bookkeeping():
    buffer = _filled()
    buffer._next_online = 2
    state = buffer.state_dict()
    assert state["format"] == BUFFER_FORMAT == "sb3_offline.TensorReplayBuffer" and state["version"] == 1
    assert BUFFER_FORMAT_VERSION == 1
    assert {k: state[k] for k in ("obs_dim", "action_dim", "discrete", "n_actions", "with_masks", "size",
                                  "n_offline", "next_online", "masks_used", "first_row")} == dict(
        obs_dim=3, action_dim=1, discrete=True, n_actions=4, with_masks=True, size=9, n_offline=6, next_online=2,
        masks_used=True, first_row=0)  # fmt: skip
    for name, values in buffer.fields().items():
        assert th.equal(state["fields"][name], values), name
        assert state["fields"][name].data_ptr() != values.data_ptr()  # a copy: later writes do not leak in
    online = buffer.state_dict(include_offline=False)
    assert online["first_row"] == 6 and online["fields"]["rewards"].tolist() == [100.5, 101.5, 102.5]


def test_load_state_dict_round_trips_with_and_without_offline_rows():
    buffer = _filled()
    buffer._next_online = 2
    whole = _buffer(with_masks=True, max_size=10)
    whole.load_state_dict(buffer.state_dict())
    online = TensorReplayBuffer.from_dataset(_dataset(6, masks=False), OBS, DISCRETE, max_size=10)
    assert not online.masks_used
    online.load_state_dict(buffer.state_dict(include_offline=False))
    for other in (whole, online):
        assert (other.size, other.n_offline, other._next_online, other.masks_used) == (9, 6, 2, True)
        assert other.capacity >= 9
    for name, values in buffer.fields().items():
        assert th.equal(whole.fields()[name], values), name
        if name not in ("action_masks", "next_action_masks"):
            assert th.equal(online.fields()[name][6:], values[6:]), name
    # the offline rows' masks of the attached dataset (all-True here) are kept: only online rows were loaded
    assert online.fields()["action_masks"][:6].all()
    # a buffer without masks loaded into one that had them: masks gone
    plain = _filled(masks=False)
    assert not plain.masks_used
    target = _filled()
    target.load_state_dict(plain.state_dict())
    assert not target.masks_used and "action_masks" not in target._data and target.size == 9
    empty_state = _buffer(with_masks=True).state_dict()
    target.load_state_dict(empty_state)
    assert target.size == 0 and target.capacity == 1


def test_load_state_dict_online_rows_keep_masks_used_of_the_attached_dataset():
    source = TensorReplayBuffer.from_dataset(_dataset(6, masks=False), OBS, DISCRETE, max_size=10)
    source.extend(**_rows(2, 100))
    assert not source.masks_used
    target = TensorReplayBuffer.from_dataset(_dataset(6), OBS, DISCRETE, max_size=10)
    assert target.masks_used
    target.load_state_dict(source.state_dict(include_offline=False))
    assert target.masks_used and target.size == 8
    np.testing.assert_array_equal(target.fields()["action_masks"][:6].numpy(), _dataset(6).action_masks)


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda s: "not a dict", "not a saved TensorReplayBuffer"),
        (lambda s: {**s, "format": "other"}, "no format tag 'sb3_offline.TensorReplayBuffer'"),
        (lambda s: {**s, "version": 2}, "replay buffer format version 2, expected 1"),
        (lambda s: {**s, "obs_dim": 5}, "saved replay buffer has obs_dim=5, this model's buffer 3"),
        (lambda s: {**s, "action_dim": 2}, "has action_dim=2"),
        (lambda s: {**s, "discrete": False}, "has discrete=False"),
        (lambda s: {**s, "n_actions": 5}, "has n_actions=5"),
        (lambda s: {**s, "with_masks": False}, "has with_masks=False"),
        (lambda s: {**s, "n_offline": 10}, r"inconsistent: size=9, n_offline=10, first_row=0"),
        (lambda s: {**s, "n_offline": -1}, "inconsistent"),
        (lambda s: {**s, "first_row": 3}, "inconsistent"),
        (lambda s: {**s, "size": 11, "n_offline": 0}, "holds 11 rows, more than this model's buffer_size=10"),
        (lambda s: {**s, "fields": {k: v for k, v in s["fields"].items() if k != "rewards"}}, "fields .*expected"),
        (lambda s: {**s, "fields": {k: v for k, v in s["fields"].items() if k != "action_masks"}}, "expected"),
        (lambda s: {**s, "fields": {**s["fields"], "rewards": th.zeros(8)}}, r"'rewards' has shape \(8,\), expected"),
        (lambda s: {**s, "fields": {**s["fields"], "observations": th.zeros(9, 2)}}, r"\(9, 2\), expected \(9, 3\)"),
        (lambda s: {**s, "fields": {**s["fields"], "action_masks": th.ones(9, 3)}}, r"expected \(9, 4\)"),
        (lambda s: {**s, "fields": {**s["fields"], "rewards": np.zeros(9)}}, "has shape ndarray"),
    ],
)
def test_load_state_dict_rejects_bad_states_with_a_clear_error(change, message):
    state = _filled().state_dict()
    target = _buffer(with_masks=True, max_size=10)
    with pytest.raises(ValueError, match=message):
        target.load_state_dict(change(state))
    assert target.size == 0


def test_load_state_dict_accepts_boundary_bookkeeping():
    state = _filled().state_dict()
    _buffer(with_masks=True, max_size=9).load_state_dict(state)  # exactly max_size rows
    all_offline = {**state, "n_offline": 9}
    target = _buffer(with_masks=True)
    target.load_state_dict(all_offline)
    assert target.n_offline == 9
    no_offline = {**state, "n_offline": 0}
    target.load_state_dict(no_offline)
    assert target.n_offline == 0


def test_online_rows_need_the_same_dataset_attached_to_an_otherwise_empty_buffer():
    online = _filled().state_dict(include_offline=False)
    with pytest.raises(ValueError, match=r"after 6 offline rows: attach the same dataset \(6 rows\).*this buffer: 0 "
                       r"offline rows, 0 online rows"):  # fmt: skip
        _buffer(with_masks=True).load_state_dict(online)
    busy = _filled()
    with pytest.raises(ValueError, match="this buffer: 6 offline rows, 3 online rows"):
        busy.load_state_dict(online)
    other = TensorReplayBuffer.from_dataset(_dataset(5), OBS, DISCRETE)
    with pytest.raises(ValueError, match="this buffer: 5 offline rows"):
        other.load_state_dict(online)


def test_loaded_rows_take_the_buffer_dtype_and_device():
    state = _filled().state_dict()
    state["fields"] = {k: (v.double() if v.dtype == th.float32 else v) for k, v in state["fields"].items()}
    target = _buffer(with_masks=True)
    target.load_state_dict(state)
    assert target.fields()["rewards"].dtype == th.float32 and target.fields()["observations"].dtype == th.float32


# ---------------------------------------------------------------------------- Box action scaling
def test_scale_box_actions_maps_bounds_to_minus_one_one_in_float32():
    space = spaces.Box(np.array([-2.0, 0.0], np.float32), np.array([2.0, 10.0], np.float32))
    actions = np.array([[-2, 0], [2, 10], [0, 5], [1, 2.5]], np.float32)
    out = scale_box_actions(actions, space)
    assert out.dtype == np.float32
    np.testing.assert_array_equal(out, [[-1, -1], [1, 1], [0, 0], [0.5, -0.5]])
    unit = spaces.Box(-1, 1, (2,))
    same = np.array([[0.3, -0.7]], np.float32)
    assert scale_box_actions(same, unit) is same  # already scaled: no copy
    as64 = np.array([[0.5, -0.5]], np.float64)
    scaled = scale_box_actions(as64, unit)
    assert scaled.dtype == np.float32 and scaled is not as64
    np.testing.assert_array_equal(scaled, [[0.5, -0.5]])
    half = spaces.Box(np.array([-1.0, -1.0], np.float32), np.array([1.0, 3.0], np.float32))
    np.testing.assert_array_equal(scale_box_actions(np.array([[1, 3]], np.float32), half), [[1, 1]])
    low_only = spaces.Box(np.array([-1.0, 0.0], np.float32), np.array([1.0, 1.0], np.float32))
    np.testing.assert_array_equal(scale_box_actions(np.array([[1, 0]], np.float32), low_only), [[1, -1]])


def test_scale_box_actions_covers_every_chunk(monkeypatch):
    monkeypatch.setattr(buffers_module, "CHUNK_ROWS", 3)
    space = spaces.Box(0.0, 4.0, (1,))
    actions = np.arange(8, dtype=np.float32).reshape(8, 1) / 2
    np.testing.assert_array_equal(scale_box_actions(actions, space)[:, 0], actions[:, 0] / 2 - 1)
    assert buffers_module.CHUNK_ROWS == 3


def test_chunk_rows_is_large():
    assert buffers_module.CHUNK_ROWS == 65_536  # one chunk of 65,536 rows x 17 float64 values is ~9 MB


# ---------------------------------------------------------------------------- dataset masks
def test_mask_arrays_of_the_wrong_shape_name_the_field():
    data = _dataset(5, masks=False)
    data.action_masks = np.ones((5, 3), bool)
    with pytest.raises(DatasetError, match=r"field 'action_masks'.*bool masks of shape \(5, 4\), got shape \(5, 3\)"):
        dataset_masks(data, 4)
    with pytest.raises(DatasetError, match=r"field 'action_mask_fn'.*shape \(4, 4\)"):
        dataset_masks(_dataset(5, masks=False), 4, lambda obs: np.ones((4, 4), bool))
    calls = []

    def fn(obs):
        calls.append(obs)
        return np.ones((5, 4), bool) if len(calls) == 1 else np.ones((5, 2), bool)

    with pytest.raises(DatasetError, match=r"field 'action_mask_fn\(next_observations\)'.*got shape \(5, 2\)"):
        dataset_masks(_dataset(5, masks=False), 4, fn)
    np.testing.assert_array_equal(calls[0], _dataset(5, masks=False).observations)
    np.testing.assert_array_equal(calls[1], _dataset(5, masks=False).next_observations)


def test_masks_of_another_dtype_are_converted_to_bool():
    data = _dataset(4, masks=False)
    data.action_masks = np.array([[1, 1, 1, 0]] * 4, np.int8)
    masks, next_masks = dataset_masks(data, 4)
    assert masks.dtype == bool and masks[:, 3].tolist() == [False] * 4
    as_bool = np.ones((4, 4), bool)
    data.action_masks = as_bool
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert dataset_masks(data, 4)[0] is as_bool  # no copy


def test_action_mask_fn_forbidding_a_logged_action_names_the_first_row():
    data = _dataset(10, masks=False, actions=np.array([0, 1, 2, 1, 0, 1, 2, 2, 0, 0], np.int64))

    def no_one(obs):
        masks = np.ones((len(obs), 4), bool)
        masks[:, 1] = False
        return masks

    with pytest.raises(DatasetError, match=r"index 1: .*action 1 forbidden; 3 of 10 rows \(30.0 %\)") as info:
        dataset_masks(data, 4, no_one)
    assert info.value.field == "action_mask_fn" and info.value.index == 1
    assert "masks that allow every logged action" in str(info.value)


def test_fn_masks_replace_missing_masks_but_stored_masks_win():
    data = _dataset(6)

    def forbid_three(obs):
        masks = np.ones((len(obs), 4), bool)
        masks[:, 3] = False
        return masks

    masks, next_masks = dataset_masks(data, 4, forbid_three)
    np.testing.assert_array_equal(masks, data.action_masks)  # the dataset's own masks of s win
    np.testing.assert_array_equal(next_masks, forbid_three(data.next_observations))
    masks, _ = dataset_masks(_dataset(6, masks=False), 4, forbid_three)
    np.testing.assert_array_equal(masks, forbid_three(data.observations))
    # a function that returns None: no masks from it
    none_masks, none_next = dataset_masks(_dataset(6, masks=False), 4, lambda obs: None)
    assert none_masks is None and none_next is None
    assert dataset_masks(_dataset(6, masks=False), 4) == (None, None)


def test_inferred_next_masks_shift_within_episodes_and_warn_with_the_count():
    terminals = np.zeros(8, bool)
    terminals[2] = True
    timeouts = np.zeros(8, bool)
    timeouts[5] = True
    data = _dataset(8, terminals=terminals, timeouts=timeouts)
    masks = data.action_masks.copy()
    masks[:, 0] = np.arange(8) % 3 != 0  # distinct rows
    data.action_masks = masks
    with pytest.warns(UserWarning, match=r"<memory>: 2 episode\(s\) end without a terminal"):
        got_masks, next_masks = dataset_masks(data, 4)
    with pytest.warns(UserWarning, match="next-state mask is unknown") as record:
        _buffer(with_masks=True).add_dataset(data)
    assert not record[0].filename.endswith("buffers.py")  # stacklevel points past the buffer, at its caller
    np.testing.assert_array_equal(got_masks, masks)
    expected = np.ones((8, 4), bool)
    for i in (0, 1, 3, 4, 6):
        expected[i] = masks[i + 1]
    np.testing.assert_array_equal(next_masks, expected)  # rows 2 (terminal), 5 (time-out), 7 (last): all-True
    only_terminals = _dataset(3, terminals=np.array([False, False, True]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # every episode ends in a terminal: nothing unknown, no warning
        dataset_masks(only_terminals, 4)


# ---------------------------------------------------------------------------- devices (meta stands for a GPU)
def test_tensors_live_on_the_buffer_device_not_the_default_device():
    with th.device("meta"):  # factory functions default to "meta" here: the buffer must name its own device
        buffer = _buffer(with_masks=True, capacity=2)
        forbid = np.ones((1, 4), bool)
        forbid[0, 1] = False
        buffer.extend(**_rows(1), action_masks=forbid)
        buffer.extend(**_rows(3, 1))
    assert {v.device.type for v in buffer._data.values()} == {"cpu"}
    assert buffer._data["action_masks"].shape == (4, 4)


def test_from_dataset_and_to_move_the_rows_to_the_device():
    data = _dataset(6)
    meta = TensorReplayBuffer.from_dataset(data, OBS, DISCRETE, device="meta")
    assert meta.device.type == "meta" and meta._borrowed_rows == 0  # copied to the device: nothing shared
    assert {v.device.type for v in meta._data.values()} == {"meta"}
    cpu = TensorReplayBuffer.from_dataset(data, OBS, DISCRETE)
    assert cpu._borrowed_rows == 6
    cpu.to("meta")
    assert cpu.device.type == "meta" and cpu._borrowed_rows == 0
    assert {v.device.type for v in cpu._data.values()} == {"meta"}


# ---------------------------------------------------------------------------- more state_dict edges
def test_a_state_with_only_mask_fields_names_every_expected_field():
    state = _filled().state_dict()
    state["fields"] = {k: v for k, v in state["fields"].items() if k in ("action_masks", "next_action_masks")}
    with pytest.raises(ValueError, match=r"expected \['action_masks', 'actions', 'dones', 'next_action_masks',"):
        _buffer(with_masks=True).load_state_dict(state)


def test_masks_used_comes_from_the_state_and_from_an_attached_dataset():
    plain_source = TensorReplayBuffer.from_dataset(_dataset(6, masks=False), OBS, DISCRETE)
    plain_source.extend(**_rows(2, 100))
    plain_target = TensorReplayBuffer.from_dataset(_dataset(6, masks=False), OBS, DISCRETE)
    plain_target.load_state_dict(plain_source.state_dict(include_offline=False))
    assert not plain_target.masks_used and plain_target.sample(4).action_masks is None
    flagged = _filled().state_dict()
    flagged["masks_used"] = False  # the state's own flag wins for a whole buffer
    target = _buffer(with_masks=True)
    target.load_state_dict(flagged)
    assert not target.masks_used
    one_source = TensorReplayBuffer.from_dataset(_dataset(1, masks=False), OBS, DISCRETE)
    one_source.extend(**_rows(2, 100))
    one_target = TensorReplayBuffer.from_dataset(_dataset(1), OBS, DISCRETE)  # a single offline row, masked
    assert one_target.masks_used
    one_target.load_state_dict(one_source.state_dict(include_offline=False))
    assert one_target.masks_used and one_target.size == 3


def test_scale_box_actions_of_a_float64_multidimensional_box_is_float32_arithmetic():
    rng = np.random.default_rng(0)
    low = rng.uniform(-3, 0, (2, 3))
    high = low + rng.uniform(0.1, 3, (2, 3))
    space = spaces.Box(low, high, dtype=np.float64)
    actions = rng.uniform(low, high, (2000, 2, 3)).reshape(2000, 6).astype(np.float32)
    low32, high32 = space.low.astype(np.float32).reshape(-1), space.high.astype(np.float32).reshape(-1)
    expected = (actions - low32) / (high32 - low32) * np.float32(2) - np.float32(1)  # every step in float32
    assert expected.dtype == np.float32
    np.testing.assert_array_equal(scale_box_actions(actions, space), expected)


def test_scale_box_actions_of_float64_actions_rounds_them_to_float32_first():
    space = spaces.Box(np.float32(0.1), np.float32(0.7), (1,))
    actions = np.random.default_rng(1).uniform(0.1, 0.7, (5000, 1))  # float64, as a dataset might hold them
    low, high = np.float32(0.1), np.float32(0.7)
    expected = (actions.astype(np.float32) - low) / (high - low) * np.float32(2) - np.float32(1)
    np.testing.assert_array_equal(scale_box_actions(actions, space), expected)


class _CountingNumpy:
    """numpy, with the rows of every ``subtract`` call counted (for the chunking of scale_box_actions)."""

    def __init__(self) -> None:
        self.rows: list[int] = []

    def __getattr__(self, name):
        return getattr(np, name)

    def subtract(self, x, *args, **kwargs):
        if x is not kwargs.get("out"):  # the pass reading the actions (not the in-place "- 1" on the output)
            self.rows.append(len(x))
        return np.subtract(x, *args, **kwargs)


def test_scale_box_actions_passes_over_each_row_once_chunk_by_chunk(monkeypatch):
    counting = _CountingNumpy()
    monkeypatch.setattr(buffers_module, "np", counting)
    monkeypatch.setattr(buffers_module, "CHUNK_ROWS", 4)
    actions = np.linspace(0, 4, 10, dtype=np.float32).reshape(10, 1)
    out = scale_box_actions(actions, spaces.Box(0.0, 4.0, (1,)))
    np.testing.assert_allclose(out[:, 0], actions[:, 0] / 2 - 1, rtol=1e-6)
    assert counting.rows == [4, 4, 2]


# ---------------------------------------------------------------------------- whole messages, hangs, odd inputs
def _message(fn, error=ValueError) -> str:
    with pytest.raises(error) as info:
        fn()
    return str(info.value)


def test_error_messages_in_full():
    full = _buffer(max_size=3)
    full.extend(**_rows(3), offline=True)
    assert _message(lambda: full.extend(**_rows(1, 10))) == (
        "The buffer is full of offline data (max_size=3, offline rows=3) and evict_offline=False: raise max_size or "
        "allow eviction."
    )
    assert _message(lambda: _buffer(max_size=2).extend(**_rows(3), offline=True)) == (
        "max_size=2 cannot hold 3 offline rows: 1 would be dropped."
    )
    online = _buffer()
    online.extend(**_rows(1))
    assert _message(lambda: online.extend(**_rows(1), offline=True)) == (
        "Offline data must be added before any online transition."
    )
    assert _message(lambda: _buffer().sample(1)) == "Cannot sample from an empty replay buffer."
    assert _message(lambda: online.add_dataset(_dataset(4))) == (
        "add_dataset needs an empty buffer; this one holds 1 rows."
    )
    assert _message(lambda: _buffer(max_size=3).add_dataset(_dataset(4))) == (
        "buffer_size=3 is smaller than the dataset (4 transitions): 1 rows would be dropped. Use buffer_size=None "
        "(no cap) or >= 4."
    )
    state = _filled().state_dict()
    target = _buffer(with_masks=True, max_size=8)
    load = target.load_state_dict
    assert _message(lambda: load({})) == (
        "not a saved TensorReplayBuffer (no format tag 'sb3_offline.TensorReplayBuffer')"
    )
    assert _message(lambda: load({**state, "version": 7})) == "replay buffer format version 7, expected 1"
    assert _message(lambda: load({**state, "obs_dim": 5})) == "saved replay buffer has obs_dim=5, this model's buffer 3"
    assert _message(lambda: load({**state, "first_row": 2})) == (
        "saved replay buffer bookkeeping is inconsistent: size=9, n_offline=6, first_row=2"
    )
    assert _message(lambda: load(state)) == "saved replay buffer holds 9 rows, more than this model's buffer_size=8"
    no_rewards = {**state, "fields": {k: v for k, v in state["fields"].items() if k != "rewards"}}
    assert _message(lambda: _buffer(with_masks=True).load_state_dict(no_rewards)) == (
        f"saved replay buffer fields {sorted(no_rewards['fields'])}, expected {sorted(state['fields'])}"
    )
    short = {**state, "fields": {**state["fields"], "rewards": th.zeros(8)}}
    assert _message(lambda: _buffer(with_masks=True).load_state_dict(short)) == (
        "saved replay buffer field 'rewards' has shape (8,), expected (9,)"
    )
    online_state = _filled().state_dict(include_offline=False)
    assert _message(lambda: _buffer(with_masks=True).load_state_dict(online_state)) == (
        "the saved replay buffer holds only online rows, after 6 offline rows: attach the same dataset (6 rows) to an "
        "otherwise empty buffer first (this buffer: 0 offline rows, 0 online rows), or save with include_offline=True"
    )


def test_dataset_mask_messages_in_full():
    data = _dataset(5, masks=False)
    data.action_masks = np.ones((5, 3), bool)
    assert _message(lambda: dataset_masks(data, 4), DatasetError) == (
        "<memory>: field 'action_masks', index -: expected bool masks of shape (5, 4), got shape (5, 3)"
    )
    forbid = _dataset(4, masks=False, actions=np.array([0, 1, 1, 0], np.int64))

    def no_one(obs):
        masks = np.ones((len(obs), 4), bool)
        masks[:, 1] = False
        return masks

    assert _message(lambda: dataset_masks(forbid, 4, no_one), DatasetError) == (
        "<memory>: field 'action_mask_fn', index 1: expected masks that allow every logged action, got action 1 "
        "forbidden; 2 of 4 rows (50.0 %) have a logged action the function forbids"
    )
    with pytest.warns(UserWarning) as record:
        dataset_masks(_dataset(4), 4)
    assert str(record[0].message) == (
        "<memory>: 1 episode(s) end without a terminal (time-out, seam between stitched runs or the last row) and "
        "their next-state mask is unknown: every action counts as feasible in those targets. Store "
        "next_action_masks in the dataset or pass action_mask_fn."
    )


@pytest.fixture
def deadline():
    """Fails a test that runs longer than 20 s (a growth loop that never ends) instead of letting it hang."""
    if not hasattr(signal, "SIGALRM"):
        yield
        return

    def fail(signum, frame):
        raise TimeoutError("the buffer operation did not finish within 20 s")

    previous = signal.signal(signal.SIGALRM, fail)
    signal.alarm(20)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def test_growth_terminates_and_shares_nothing_afterwards(deadline):
    buffer = _buffer(capacity=1)
    buffer.extend(**_rows(3))
    buffer.extend(**_rows(20, 3))
    assert buffer.capacity == 32 and buffer.size == 23 and buffer._borrowed_rows == 0
    evicting = _buffer(capacity=2, max_size=4, evict_offline=True)
    evicting.extend(**_rows(4), offline=True)  # grown to the cap: new storage, nothing borrowed
    assert evicting._borrowed_rows == 0
    pointers = {k: v.data_ptr() for k, v in evicting._data.items()}
    evicting.extend(**_rows(1, 10))  # overwrites row 0 in place: no copy of the storage
    assert {k: v.data_ptr() for k, v in evicting._data.items()} == pointers


def test_ring_with_several_free_rows_and_a_ring_of_one_row():
    buffer = _buffer(max_size=5)
    buffer.extend(**_rows(2), offline=True)
    buffer.extend(**_rows(1, 100))
    buffer.extend(**_rows(3, 200))  # two free rows (3, 4), then the ring from the oldest online row (2)
    assert buffer.size == 5 and buffer._next_online == 1
    np.testing.assert_array_equal(buffer.fields()["rewards"].numpy(), [0.5, 1.5, 202.5, 200.5, 201.5])
    single = _buffer(max_size=3)
    single.extend(**_rows(2), offline=True)
    single.extend(**_rows(1, 10))
    single.extend(**_rows(1, 20))  # a ring of a single online row
    np.testing.assert_array_equal(single.fields()["rewards"].numpy(), [0.5, 1.5, 20.5])


def test_add_of_no_envs_and_extend_of_array_likes():
    buffer = _buffer()
    buffer.add(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros(0, bool), [])
    assert buffer.size == 0

    class ArrayLike:  # only the numpy protocol, as some array wrappers offer
        def __init__(self, values) -> None:
            self.values = np.asarray(values)

        def __array__(self, dtype=None, copy=None):
            return self.values if dtype is None else self.values.astype(dtype)

        def __len__(self) -> int:
            return len(self.values)

    rows = _rows(2)
    buffer.extend(ArrayLike(rows["observations"]), ArrayLike(rows["actions"]), ArrayLike(rows["rewards"]),
                  ArrayLike(rows["next_observations"]), ArrayLike(rows["dones"]))  # fmt: skip
    assert buffer.fields()["rewards"].tolist() == [0.5, 1.5]


def test_extend_takes_tensors_already_on_the_device():
    buffer = _buffer(capacity=4).to("meta")
    meta = {k: th.as_tensor(v).to("meta") for k, v in _rows(2).items()}
    buffer.extend(**meta)
    assert buffer.size == 2 and buffer._data["rewards"].device.type == "meta"


def test_writes_and_samples_do_not_depend_on_the_default_device():
    # under a "meta" default device, a tensor made without the buffer's device is a meta tensor, and writes from
    # it or through it are silently dropped: the stored values show whether every tensor names the buffer's device
    forbid = np.ones((2, 4), bool)
    forbid[:, 2] = False
    buffer = _buffer(with_masks=True, max_size=3)
    buffer.extend(**_rows(3), action_masks=forbid[:1].repeat(3, 0), next_action_masks=forbid[:1].repeat(3, 0))
    with th.device("meta"):
        buffer.extend(**_rows(1, 10))  # the ring overwrites row 0; its masks are now unknown: all-True
        th.manual_seed(0)
        batch = buffer.sample(64)
    fields = buffer.fields()
    assert fields["rewards"].tolist() == [10.5, 1.5, 2.5] and fields["observations"][0].tolist() == [10.0] * 3
    assert fields["actions"][0] == 10 % 4 and fields["next_observations"][0, 0] == 1010.0
    assert fields["action_masks"][0].all() and fields["next_action_masks"][0].all()
    assert not fields["action_masks"][1].all()
    assert batch.rewards.device.type == "cpu" and set(batch.rewards.tolist()) <= {10.5, 1.5, 2.5}
    np.testing.assert_array_equal(batch.observations[:, 0].numpy(), (batch.rewards - 0.5).numpy())


def test_adopted_copies_are_c_contiguous():
    fortran = np.asfortranarray(np.arange(12, dtype=np.float64).reshape(4, 3))
    tensor = _buffer()._adopt(fortran, th.float32)
    assert tensor.is_contiguous() and tensor.tolist() == fortran.tolist()


class _DuckDataset:
    """The least a dataset needs for the buffer: columns of shape (n, 1) where the buffer wants (n,), no ``source``
    and no mask attributes (anything with these fields and ``episode_bounds`` works, not only OfflineDataset)."""

    def __init__(self, n: int = 6) -> None:
        rng = np.random.default_rng(0)
        self.observations = rng.normal(size=(n, 3)).astype(np.float32)
        self.next_observations = rng.normal(size=(n, 3)).astype(np.float32)
        self.actions = (np.arange(n) % 3).astype(np.int64).reshape(n, 1)
        self.rewards = np.arange(n, dtype=np.float32).reshape(n, 1)
        self.terminals = (np.arange(n) == n - 1).reshape(n, 1)

    def __len__(self) -> int:
        return len(self.observations)

    def episode_bounds(self) -> np.ndarray:
        return np.array([[0, len(self)]])


def test_duck_typed_datasets_with_column_vectors():
    data = _DuckDataset()
    buffer = TensorReplayBuffer.from_dataset(data, OBS, DISCRETE)
    fields = buffer.fields()
    assert fields["actions"].shape == (6,) and fields["actions"].tolist() == [0, 1, 2, 0, 1, 2]
    assert fields["rewards"].shape == (6,) and fields["dones"].tolist() == [0, 0, 0, 0, 0, 1]
    assert not buffer.masks_used

    def no_one(obs):
        masks = np.ones((len(obs), 4), bool)
        masks[:, 1] = False
        return masks

    assert _message(lambda: dataset_masks(data, 4, no_one), DatasetError) == (
        "<dataset>: field 'action_mask_fn', index 1: expected masks that allow every logged action, got action 1 "
        "forbidden; 2 of 6 rows (33.3 %) have a logged action the function forbids"
    )
    assert _message(lambda: dataset_masks(data, 4, lambda obs: np.ones((2, 4), bool)), DatasetError) == (
        "<dataset>: field 'action_mask_fn', index -: expected bool masks of shape (6, 4), got shape (2, 4)"
    )


def test_a_mask_function_without_next_state_masks_leaves_them_all_true():
    data = _dataset(6, masks=False, actions=np.zeros(6, np.int64))
    calls = []

    def first_only(obs):  # masks for the states, None for the next states
        calls.append(len(obs))
        if len(calls) > 1:
            return None
        masks = np.ones((len(obs), 4), bool)
        masks[:, 3] = False
        return masks

    buffer = TensorReplayBuffer.from_dataset(data, OBS, DISCRETE, action_mask_fn=first_only)
    assert buffer.masks_used and not buffer.fields()["action_masks"][:, 3].any()
    assert buffer.fields()["next_action_masks"].all()


def test_inferred_next_masks_with_float_terminals_and_next_state_mask_messages():
    data = _DuckDataset()
    data.terminals = data.terminals.astype(np.float64)  # 0.0 / 1.0: read as bool
    data.action_masks = np.ones((6, 4), bool)
    data.action_masks[::2, 3] = False
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the one episode ends in a terminal: no unknown next mask
        masks, next_masks = dataset_masks(data, 4)
    np.testing.assert_array_equal(next_masks[:-1], data.action_masks[1:])
    calls = []

    def bad_next(obs):
        calls.append(1)
        return np.ones((6, 4), bool) if len(calls) == 1 else np.ones((6, 2), bool)

    assert _message(lambda: dataset_masks(_DuckDataset(), 4, bad_next), DatasetError) == (
        "<dataset>: field 'action_mask_fn(next_observations)', index -: expected bool masks of shape (6, 4), "
        "got shape (6, 2)"
    )


def test_fields_are_float32_whatever_the_default_dtype():
    previous = th.get_default_dtype()
    th.set_default_dtype(th.float64)
    try:
        fields = TensorReplayBuffer(OBS, BOX2_ACTIONS, capacity=2)._data
    finally:
        th.set_default_dtype(previous)
    assert {name: v.dtype for name, v in fields.items()} == dict.fromkeys(fields, th.float32)


def test_box_action_field_lives_on_the_buffer_device():
    with th.device("meta"):
        buffer = TensorReplayBuffer(OBS, BOX2_ACTIONS, capacity=2)
    assert {v.device.type for v in buffer._data.values()} == {"cpu"}


def test_stored_next_action_masks_of_the_wrong_shape_message_in_full():
    data = _dataset(5)
    data.next_action_masks = np.ones((5, 2), bool)
    assert _message(lambda: dataset_masks(data, 4), DatasetError) == (
        "<memory>: field 'next_action_masks', index -: expected bool masks of shape (5, 4), got shape (5, 2)"
    )


def test_appended_rows_do_not_depend_on_the_default_device():
    buffer = _buffer(capacity=8)
    buffer.extend(**_rows(2))
    with th.device("meta"):  # row indices made without the buffer's device would be meta: the write would be lost
        buffer.extend(**_rows(2, 2))
    assert buffer.fields()["rewards"].tolist() == [0.5, 1.5, 2.5, 3.5]
