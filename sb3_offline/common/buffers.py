"""A replay buffer that lives in tensors on the model's device.

Offline training samples the same frozen dataset hundreds of thousands of times, so the data is
copied to the device once and a mini-batch is a single ``torch.randint`` plus one gather per field:
no numpy -> torch copy and no Python loop over samples per step. Online transitions (fine-tuning)
are appended after the offline block; the offline data is never evicted unless asked.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces

from sb3_offline.common.dataset_masks import MaskFn, dataset_masks

#: rows per chunk in whole-dataset passes (action scaling, statistics): 65,536 rows of 17 float64 values are
#: ~9 MB, small next to a dataset of millions of rows and large enough that the Python loop costs nothing
CHUNK_ROWS = 65_536

_NUMPY_DTYPES = {th.float32: np.float32, th.long: np.int64, th.bool: np.bool_}

#: tag and version of a saved buffer (``TensorReplayBuffer.state_dict``), checked when it is loaded
BUFFER_FORMAT = "sb3_offline.TensorReplayBuffer"
BUFFER_FORMAT_VERSION = 1


class OfflineBufferSamples(NamedTuple):
    """One mini-batch. Shapes: observations (B, obs_dim) raw (not normalised); actions (B,) int64 for
    discrete spaces or (B, act_dim) float32 in SB3's scaled [-1, 1] space for Box; rewards (B,);
    dones (B,) float, 1 only for a true terminal (a time-out bootstraps); action masks (B, n) bool or None.
    """

    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor
    dones: th.Tensor
    rewards: th.Tensor
    action_masks: th.Tensor | None
    next_action_masks: th.Tensor | None


class TensorReplayBuffer:
    """Growable replay buffer stored as torch tensors.

    :param observation_space: observation space (flat Box or Discrete observations)
    :param action_space: ``Discrete`` or ``Box`` action space
    :param device: where the tensors live (the model's device)
    :param capacity: initial number of rows allocated; grows by doubling when full
    :param max_size: optional cap on the number of rows. Once reached, new online transitions overwrite the
        oldest *online* ones, or the oldest of all when ``evict_offline`` is True.
    :param evict_offline: allow online transitions to overwrite offline data once ``max_size`` is reached
    :param with_masks: store action masks (discrete action spaces only)
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "cpu",
        capacity: int = 1024,
        max_size: int | None = None,
        evict_offline: bool = False,
        with_masks: bool = False,
    ) -> None:
        self.observation_space = observation_space
        self.action_space = action_space
        self.device = th.device(device)
        self.obs_dim = spaces.flatdim(observation_space)
        self.discrete = isinstance(action_space, spaces.Discrete)
        self.n_actions = int(action_space.n) if self.discrete else None
        self.action_dim = 1 if self.discrete else int(np.prod(action_space.shape))
        self.max_size = max_size
        self.evict_offline = evict_offline
        self.with_masks = with_masks and self.discrete
        self.size = 0  # rows holding data
        self.n_offline = 0  # rows [0, n_offline) are the offline dataset
        self._next_online = 0  # ring position among online rows once max_size is reached
        self.masks_used = False  # True once a stored mask forbids some action; until then batches carry None
        self._borrowed_rows = 0  # rows [0, _borrowed_rows) share memory with a dataset's arrays (see from_dataset)
        self._allocate(max(int(capacity), 1))

    # ------------------------------------------------------------------ storage
    def _empty(self, rows: int) -> dict[str, th.Tensor]:
        kw = {"device": self.device}
        fields = {
            "observations": th.zeros((rows, self.obs_dim), dtype=th.float32, **kw),
            "next_observations": th.zeros((rows, self.obs_dim), dtype=th.float32, **kw),
            "actions": (
                th.zeros((rows,), dtype=th.long, **kw)
                if self.discrete
                else th.zeros((rows, self.action_dim), dtype=th.float32, **kw)
            ),
            "rewards": th.zeros((rows,), dtype=th.float32, **kw),
            "dones": th.zeros((rows,), dtype=th.float32, **kw),
        }
        if self.masks_used:  # mask fields exist only once a mask forbids something (they cost n bytes a row each)
            fields["action_masks"] = th.ones((rows, self.n_actions), dtype=th.bool, **kw)
            fields["next_action_masks"] = th.ones((rows, self.n_actions), dtype=th.bool, **kw)
        return fields

    def _add_mask_fields(self) -> None:
        """Creates the (all-True) mask fields for every allocated row, the first time a mask forbids an action."""
        self.masks_used = True
        for name in ("action_masks", "next_action_masks"):
            self._data[name] = th.ones((self.capacity, self.n_actions), dtype=th.bool, device=self.device)

    def _allocate(self, rows: int) -> None:
        self.capacity = rows
        self._data = self._empty(rows)

    def _grow(self, needed: int) -> None:
        new_cap = self.capacity
        while new_cap < needed:
            new_cap *= 2
        if self.max_size is not None:
            new_cap = min(new_cap, self.max_size)
        if new_cap <= self.capacity:
            return
        extra = self._empty(new_cap - self.capacity)
        self._data = {k: th.cat([v, extra[k]]) for k, v in self._data.items()}
        self.capacity = new_cap
        self._borrowed_rows = 0  # th.cat made new storage: nothing is shared with a dataset any more

    def __len__(self) -> int:
        return self.size

    def _rows_for(self, n: int) -> th.Tensor:
        """Row indices where the next ``n`` transitions are written (appending, growing or evicting)."""
        if self.max_size is None or self.size + n <= self.max_size:
            self._grow(self.size + n)
            rows = th.arange(self.size, self.size + n, device=self.device)
            self.size += n
            return rows
        # at the cap: overwrite a ring over the online rows (or over everything if allowed)
        first = 0 if self.evict_offline else self.n_offline
        span = self.max_size - first
        if span <= 0:
            raise ValueError(
                f"The buffer is full of offline data (max_size={self.max_size}, "
                f"offline rows={self.n_offline}) and evict_offline=False: raise max_size or allow eviction."
            )
        free = self.max_size - self.size
        rows = []
        for _ in range(n):
            if free > 0:
                rows.append(self.size)
                self.size += 1
                free -= 1
            else:
                rows.append(first + self._next_online % span)
                self._next_online += 1
        self._grow(self.size)
        if self.evict_offline:
            # an overwritten offline row is now online data
            self.n_offline = max(0, min(self.n_offline, min(rows)))
        return th.as_tensor(rows, device=self.device)

    def extend(
        self,
        observations: np.ndarray | th.Tensor,
        actions: np.ndarray | th.Tensor,
        rewards: np.ndarray | th.Tensor,
        next_observations: np.ndarray | th.Tensor,
        dones: np.ndarray | th.Tensor,
        action_masks: np.ndarray | th.Tensor | None = None,
        next_action_masks: np.ndarray | th.Tensor | None = None,
        offline: bool = False,
    ) -> None:
        """Append a block of transitions. ``dones`` must already be ``terminal and not timeout``."""
        n = len(observations)
        if n == 0:
            return
        if offline and self.size != self.n_offline:
            raise ValueError("Offline data must be added before any online transition.")
        if offline and self.max_size is not None and self.size + n > self.max_size:
            raise ValueError(
                f"max_size={self.max_size} cannot hold {self.size + n} offline rows: "
                f"{self.size + n - self.max_size} would be dropped."
            )

        def put(x: Any, dtype: th.dtype, shape: tuple[int, ...]) -> th.Tensor:
            return (
                th.as_tensor(np.asarray(x) if not isinstance(x, th.Tensor) else x, device=self.device)
                .to(dtype)
                .reshape(shape)
            )

        if (
            self.with_masks
            and not self.masks_used
            and not all(m is None or bool(np.all(np.asarray(m))) for m in (action_masks, next_action_masks))
        ):
            self._add_mask_fields()
        rows = self._rows_for(n)
        if self._borrowed_rows and int(rows.min()) < self._borrowed_rows:
            # about to overwrite rows whose memory is a dataset's arrays (eviction): copy them first
            self._data = {k: v.clone() for k, v in self._data.items()}
            self._borrowed_rows = 0
        d = self._data
        d["observations"][rows] = put(observations, th.float32, (n, self.obs_dim))
        d["next_observations"][rows] = put(next_observations, th.float32, (n, self.obs_dim))
        if self.discrete:
            d["actions"][rows] = put(actions, th.long, (n,))
        else:
            d["actions"][rows] = put(actions, th.float32, (n, self.action_dim))
        d["rewards"][rows] = put(rewards, th.float32, (n,))
        d["dones"][rows] = put(dones, th.float32, (n,))
        if self.masks_used:
            ones = th.ones((n, self.n_actions), dtype=th.bool, device=self.device)
            d["action_masks"][rows] = ones if action_masks is None else put(action_masks, th.bool, ones.shape)
            d["next_action_masks"][rows] = (
                ones if next_action_masks is None else put(next_action_masks, th.bool, ones.shape)
            )
        if offline:
            self.n_offline = self.size

    # ------------------------------------------------------------------ SB3 interface
    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
        action_masks: np.ndarray | None = None,
        next_action_masks: np.ndarray | None = None,
    ) -> None:
        """SB3 ``ReplayBuffer.add`` signature (one row per env); a ``TimeLimit.truncated`` episode end
        is stored as not-done so that the target still bootstraps. ``action_masks`` / ``next_action_masks``:
        bool (n_envs, n) masks of ``obs`` / ``next_obs`` (None: all actions allowed)."""
        done = np.asarray(done, dtype=bool).reshape(-1)
        truncated = np.array([bool(info.get("TimeLimit.truncated", False)) for info in infos], dtype=bool)
        self.extend(
            obs,
            action,
            reward,
            next_obs,
            done & ~truncated,
            action_masks=action_masks,
            next_action_masks=next_action_masks,
        )

    def sample(self, batch_size: int, env: Any = None) -> OfflineBufferSamples:
        """Uniform mini-batch over all stored rows (offline and online alike)."""
        if self.size == 0:
            raise ValueError("Cannot sample from an empty replay buffer.")
        idx = th.randint(0, self.size, (batch_size,), device=self.device)
        d = self._data
        return OfflineBufferSamples(
            observations=d["observations"][idx],
            actions=d["actions"][idx],
            next_observations=d["next_observations"][idx],
            dones=d["dones"][idx],
            rewards=d["rewards"][idx],
            action_masks=d["action_masks"][idx] if self.masks_used else None,
            next_action_masks=d["next_action_masks"][idx] if self.masks_used else None,
        )

    # ------------------------------------------------------------------ offline data
    @classmethod
    def from_dataset(
        cls,
        dataset: Any,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "cpu",
        action_mask_fn: MaskFn | None = None,
        max_size: int | None = None,
        evict_offline: bool = False,
    ) -> TensorReplayBuffer:
        """A buffer holding ``dataset`` as its offline rows (see :meth:`add_dataset`).

        :param dataset: an ``OfflineDataset`` (validated, canonical dtypes)
        :param observation_space: the model's observation space
        :param action_space: the model's action space (``Discrete`` with ``start == 0``, or ``Box``)
        :param device: where the tensors live
        :param action_mask_fn: optional ``raw observations (N, obs_dim) -> bool masks (N, n)`` (or None)
        :param max_size: cap on the number of rows (``None``: no cap); must hold the whole dataset
        :param evict_offline: see the class
        """
        buffer = cls(
            observation_space,
            action_space,
            device=device,
            capacity=1,
            max_size=max_size,
            evict_offline=evict_offline,
            with_masks=isinstance(action_space, spaces.Discrete),
        )
        buffer.add_dataset(dataset, action_mask_fn=action_mask_fn)
        return buffer

    def add_dataset(self, dataset: Any, action_mask_fn: MaskFn | None = None) -> None:
        """Puts every transition of ``dataset`` into this (empty) buffer as offline rows.

        * Box actions are mapped to SB3's scaled [-1, 1] space (in float32, chunk by chunk);
        * ``dones`` = ``terminals`` only: a time-out bootstraps;
        * masks of ``s`` and ``s'`` come from :func:`dataset_masks` (discrete actions);
        * on the CPU, observations, next observations, rewards and discrete actions *share memory* with the
          dataset's arrays (no second copy of the data); rows shared this way are copied before anything
          overwrites them (``evict_offline``), so the dataset is never modified.

        :raises ValueError: when ``max_size`` is smaller than the dataset (rows would be dropped)
        :raises DatasetError: masks that forbid a logged action, or of the wrong shape
        """
        n = len(dataset)
        if self.size != 0:
            raise ValueError(f"add_dataset needs an empty buffer; this one holds {self.size} rows.")
        if self.max_size is not None and n > self.max_size:
            raise ValueError(
                f"buffer_size={self.max_size} is smaller than the dataset ({n} transitions): "
                f"{n - self.max_size} rows would be dropped. Use buffer_size=None (no cap) or >= {n}."
            )
        masks, next_masks = (None, None)
        if self.discrete:
            masks, next_masks = dataset_masks(dataset, self.n_actions, action_mask_fn)
        observations = np.asarray(dataset.observations).reshape(n, self.obs_dim)
        next_observations = np.asarray(dataset.next_observations).reshape(n, self.obs_dim)
        if self.discrete:
            actions = np.asarray(dataset.actions).reshape(n)
        else:
            actions = scale_box_actions(np.asarray(dataset.actions).reshape(n, self.action_dim), self.action_space)
        fields = {
            "observations": self._adopt(observations, th.float32),
            "next_observations": self._adopt(next_observations, th.float32),
            "actions": self._adopt(actions, th.long if self.discrete else th.float32),
            "rewards": self._adopt(np.asarray(dataset.rewards).reshape(n), th.float32),
            "dones": self._adopt(np.asarray(dataset.terminals, dtype=np.float32).reshape(n), th.float32),
        }
        self.masks_used = self.with_masks and not all(m is None or bool(m.all()) for m in (masks, next_masks))
        if self.masks_used:
            ones = np.ones((n, self.n_actions), dtype=bool)
            fields["action_masks"] = self._adopt(ones if masks is None else masks, th.bool)
            fields["next_action_masks"] = self._adopt(ones if next_masks is None else next_masks, th.bool)
        self._data = fields
        self.capacity = self.size = self.n_offline = n
        self._next_online = 0
        self._borrowed_rows = n if self.device.type == "cpu" else 0

    def _adopt(self, array: np.ndarray, dtype: th.dtype) -> th.Tensor:
        """``array`` as a tensor of ``dtype`` on the buffer's device. On the CPU a contiguous, writable array of
        that dtype is shared, not copied; anything else is converted once."""
        np_dtype = _NUMPY_DTYPES[dtype]
        if not (array.dtype == np_dtype and array.flags.c_contiguous and array.flags.writeable):
            array = np.array(array, dtype=np_dtype, order="C")
        tensor = th.from_numpy(array)
        return tensor if self.device.type == "cpu" else tensor.to(self.device)

    def fields(self) -> dict[str, th.Tensor]:
        """The stored rows of every field, e.g. ``fields()["observations"]`` of shape (size, obs_dim)."""
        return {name: values[: self.size] for name, values in self._data.items()}

    def to(self, device: th.device | str) -> TensorReplayBuffer:
        self.device = th.device(device)
        self._data = {k: v.to(self.device) for k, v in self._data.items()}
        if self.device.type != "cpu":
            self._borrowed_rows = 0  # copied to the device
        return self

    # ------------------------------------------------------------------ saving (save_replay_buffer)
    def state_dict(self, include_offline: bool = True) -> dict[str, Any]:
        """The stored rows and their bookkeeping as plain tensors and numbers (loadable with
        ``torch.load(weights_only=True)``, no pickle of code).

        :param include_offline: keep the offline rows too; False keeps only the online rows (the dataset
            is then attached again before :meth:`load_state_dict`)
        """
        first = 0 if include_offline else self.n_offline
        return {
            "format": BUFFER_FORMAT,
            "version": BUFFER_FORMAT_VERSION,
            "obs_dim": self.obs_dim,
            "action_dim": self.action_dim,
            "discrete": self.discrete,
            "n_actions": self.n_actions,
            "with_masks": self.with_masks,
            "size": self.size,
            "n_offline": self.n_offline,
            "next_online": self._next_online,
            "masks_used": self.masks_used,
            "first_row": first,
            "fields": {name: values[first : self.size].detach().cpu().clone() for name, values in self._data.items()},
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restores rows and bookkeeping saved by :meth:`state_dict`. A state with the offline rows replaces
        everything; one with only the online rows needs this buffer to hold exactly the same number of offline
        rows (the dataset attached again) and no online row."""
        if not isinstance(state, dict) or state.get("format") != BUFFER_FORMAT:
            raise ValueError(f"not a saved {type(self).__name__} (no format tag {BUFFER_FORMAT!r})")
        if state.get("version") != BUFFER_FORMAT_VERSION:
            raise ValueError(f"replay buffer format version {state.get('version')}, expected {BUFFER_FORMAT_VERSION}")
        for key in ("obs_dim", "action_dim", "discrete", "n_actions", "with_masks"):
            if state[key] != getattr(self, key):
                raise ValueError(
                    f"saved replay buffer has {key}={state[key]}, this model's buffer {getattr(self, key)}"
                )
        size, first, n_offline = int(state["size"]), int(state["first_row"]), int(state["n_offline"])
        if not (0 <= n_offline <= size and first in (0, n_offline)):
            raise ValueError(
                f"saved replay buffer bookkeeping is inconsistent: {size=}, {n_offline=}, first_row={first}"
            )
        if self.max_size is not None and size > self.max_size:
            raise ValueError(
                f"saved replay buffer holds {size} rows, more than this model's buffer_size={self.max_size}"
            )
        fields = state["fields"]
        # mask fields exist only once a mask forbade something (see _empty): either both or none
        mask_fields = {"action_masks", "next_action_masks"}
        saved_masks = mask_fields <= set(fields)
        expected_fields = (set(self._data) - mask_fields) | (mask_fields if saved_masks else set())
        if set(fields) != expected_fields:
            raise ValueError(f"saved replay buffer fields {sorted(fields)}, expected {sorted(expected_fields)}")
        for name, values in fields.items():
            width = (self.n_actions,) if name in mask_fields else self._data[name].shape[1:]
            expected = (size - first, *width)
            if not isinstance(values, th.Tensor) or tuple(values.shape) != expected:
                got = tuple(values.shape) if isinstance(values, th.Tensor) else type(values).__name__
                raise ValueError(f"saved replay buffer field {name!r} has shape {got}, expected {expected}")
        if first == 0:
            self.masks_used = saved_masks
            self._allocate(max(size, 1))
        elif self.n_offline != first or self.size != self.n_offline:
            raise ValueError(
                f"the saved replay buffer holds only online rows, after {first} offline rows: attach the same dataset "
                f"({first} rows) to an otherwise empty buffer first (this buffer: {self.n_offline} offline rows, "
                f"{self.size - self.n_offline} online rows), or save with include_offline=True"
            )
        else:
            self._grow(size)
            if saved_masks and not self.masks_used:
                self._add_mask_fields()
        for name, values in fields.items():
            self._data[name][first:size] = values.to(device=self.device, dtype=self._data[name].dtype)
        self.size, self.n_offline, self._next_online = size, n_offline, int(state["next_online"])
        self.masks_used = bool(state["masks_used"]) or (first > 0 and self.masks_used)


def scale_box_actions(actions: np.ndarray, action_space: spaces.Box) -> np.ndarray:
    """Actions (N, act_dim) within the Box bounds -> SB3's scaled space ``2 (a - low) / (high - low) - 1``, float32.

    The same float32 operations as SB3's ``BasePolicy.scale_action`` (so offline rows equal what online
    rows would store), done in place on one output array, chunk by chunk: no float64 or full-size
    temporaries. Actions already in a ``[-1, 1]`` Box are returned as they are (no copy).
    """
    low = np.asarray(action_space.low, dtype=np.float32).reshape(-1)
    high = np.asarray(action_space.high, dtype=np.float32).reshape(-1)
    if np.all(low == -1.0) and np.all(high == 1.0) and actions.dtype == np.float32:
        return actions
    out = np.empty(actions.shape, dtype=np.float32)
    span = high - low
    for start in range(0, len(actions), CHUNK_ROWS):
        rows = slice(start, start + CHUNK_ROWS)
        chunk = out[rows]
        np.subtract(actions[rows], low, out=chunk, dtype=np.float32)
        np.divide(chunk, span, out=chunk)
        np.multiply(chunk, np.float32(2.0), out=chunk)
        np.subtract(chunk, np.float32(1.0), out=chunk)
    return out
