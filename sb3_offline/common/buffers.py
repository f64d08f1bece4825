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
        self._staged_masks: tuple[Any, Any] = (None, None)
        self.masks_used = False  # True once a stored mask forbids some action; until then batches carry None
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
        if self.with_masks:
            fields["action_masks"] = th.ones((rows, self.n_actions), dtype=th.bool, **kw)
            fields["next_action_masks"] = th.ones((rows, self.n_actions), dtype=th.bool, **kw)
        return fields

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

        def put(x: Any, dtype: th.dtype, shape: tuple[int, ...]) -> th.Tensor:
            return (
                th.as_tensor(np.asarray(x) if not isinstance(x, th.Tensor) else x, device=self.device)
                .to(dtype)
                .reshape(shape)
            )

        rows = self._rows_for(n)
        d = self._data
        d["observations"][rows] = put(observations, th.float32, (n, self.obs_dim))
        d["next_observations"][rows] = put(next_observations, th.float32, (n, self.obs_dim))
        if self.discrete:
            d["actions"][rows] = put(actions, th.long, (n,))
        else:
            d["actions"][rows] = put(actions, th.float32, (n, self.action_dim))
        d["rewards"][rows] = put(rewards, th.float32, (n,))
        d["dones"][rows] = put(dones, th.float32, (n,))
        if self.with_masks:
            self.masks_used = self.masks_used or not all(
                m is None or bool(np.all(np.asarray(m))) for m in (action_masks, next_action_masks)
            )
            ones = th.ones((n, self.n_actions), dtype=th.bool, device=self.device)
            d["action_masks"][rows] = ones if action_masks is None else put(action_masks, th.bool, ones.shape)
            d["next_action_masks"][rows] = (
                ones if next_action_masks is None else put(next_action_masks, th.bool, ones.shape)
            )
        if offline:
            self.n_offline = self.size

    # ------------------------------------------------------------------ SB3 interface
    def stage_masks(self, action_masks: np.ndarray | None, next_action_masks: np.ndarray | None) -> None:
        """Masks for the next :meth:`add` call, which SB3's ``_store_transition`` makes without them."""
        self._staged_masks = (action_masks, next_action_masks)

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
        is stored as not-done so that the target still bootstraps."""
        if action_masks is None and next_action_masks is None:
            action_masks, next_action_masks = self._staged_masks
        self._staged_masks = (None, None)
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

    def fields(self) -> dict[str, th.Tensor]:
        """The stored rows of every field, e.g. ``fields()["observations"]`` of shape (size, obs_dim)."""
        return {name: values[: self.size] for name, values in self._data.items()}

    def to(self, device: th.device | str) -> TensorReplayBuffer:
        self.device = th.device(device)
        self._data = {k: v.to(self.device) for k, v in self._data.items()}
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
        if set(fields) != set(self._data):
            raise ValueError(f"saved replay buffer fields {sorted(fields)}, expected {sorted(self._data)}")
        for name, values in fields.items():
            expected = (size - first, *self._data[name].shape[1:])
            if not isinstance(values, th.Tensor) or tuple(values.shape) != expected:
                got = tuple(values.shape) if isinstance(values, th.Tensor) else type(values).__name__
                raise ValueError(f"saved replay buffer field {name!r} has shape {got}, expected {expected}")
        if first == 0:
            self._allocate(max(size, 1))
        elif self.n_offline != first or self.size != self.n_offline:
            raise ValueError(
                f"the saved replay buffer holds only online rows, after {first} offline rows: attach the same dataset "
                f"({first} rows) to an otherwise empty buffer first (this buffer: {self.n_offline} offline rows, "
                f"{self.size - self.n_offline} online rows), or save with include_offline=True"
            )
        else:
            self._grow(size)
        for name, values in fields.items():
            self._data[name][first:size] = values.to(device=self.device, dtype=self._data[name].dtype)
        self.size, self.n_offline, self._next_online = size, n_offline, int(state["next_online"])
        self.masks_used = bool(state["masks_used"]) or (first > 0 and self.masks_used)
        self._staged_masks = (None, None)
