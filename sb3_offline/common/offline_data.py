"""The frozen dataset of an offline model: attaching it to the buffer, the normalisation statistics it gives, and the
held-out TD error (mixed into :class:`~sb3_offline.common.offline_algorithm.OfflineAlgorithm`)."""

from __future__ import annotations

from typing import Any, TypeVar

import numpy as np
import torch as th

from sb3_offline.common.buffers import TensorReplayBuffer
from sb3_offline.common.policies import (
    chunked_mean_std,
    get_normalization,
    set_normalization,
)
from sb3_offline.datasets.loading import as_dataset

SelfModel = TypeVar("SelfModel", bound="OfflineDataMixin")


class OfflineDataMixin:
    """The dataset side of an offline model: the frozen buffer, ``(s - mu) / sigma`` from the dataset's statistics,
    and the hooks the algorithms fill (``_dataset_mask_fn`` for masks, ``_target_q`` / ``_q1`` for the critic)."""

    def attach_dataset(self, dataset: Any, update_normalization: bool = False) -> None:
        """Puts ``dataset`` in the (empty) buffer as offline data, e.g. after ``load``. The normalisation
        statistics are recomputed from it only with ``update_normalization``."""
        if len(self.replay_buffer) > 0:
            raise ValueError("attach_dataset needs an empty buffer; this model's buffer already holds data.")
        self._dataset = as_dataset(dataset, observation_space=self.observation_space, action_space=self.action_space)
        self.dataset_source = dataset if isinstance(dataset, str) else self.dataset_source
        self._load_into_buffer(self._dataset, update_normalization=update_normalization)

    def _load_into_buffer(self, dataset: Any, update_normalization: bool = True) -> None:
        """Puts the dataset in the buffer as offline rows (``TensorReplayBuffer.add_dataset``: shared with the
        dataset's arrays on the CPU, not copied) and (by default) sets the normalisation statistics from it."""
        if self.buffer_size is not None and len(dataset) > self.buffer_size:
            raise ValueError(
                f"{type(self).__name__}: buffer_size={self.buffer_size} is smaller than the dataset "
                f"({len(dataset)} transitions from {getattr(dataset, 'source', 'the dataset')}): "
                f"{len(dataset) - self.buffer_size} rows would be dropped. Use buffer_size=None (no cap) or >= "
                f"{len(dataset)}."
            )
        if update_normalization:
            self._set_normalization_from(dataset)
        self.replay_buffer.add_dataset(dataset, action_mask_fn=self._dataset_mask_fn())

    def _dataset_mask_fn(self) -> Any:
        """``fn(observations (N, obs_dim)) -> bool masks (N, n)`` for dataset rows without stored masks; None
        (the default) when the algorithm has no action masks."""
        return None

    def _set_normalization_from(self, dataset: Any) -> None:
        obs = np.asarray(dataset.observations).reshape(len(dataset), -1)
        if self.normalize_observations:
            mean, std = chunked_mean_std(obs)
            std = std + self.normalization_eps
        else:
            mean, std = np.zeros(obs.shape[1]), np.ones(obs.shape[1])
        set_normalization(self.policy, mean, std)

    @property
    def has_offline_data(self) -> bool:
        """True while the buffer holds a dataset (offline rows)."""
        return self.replay_buffer is not None and self.replay_buffer.n_offline > 0

    @property
    def observation_normalization(self) -> tuple[np.ndarray, np.ndarray]:
        """(mean, std) applied to raw observations, std including ``normalization_eps``."""
        return get_normalization(self.policy)

    def _normalize(self, obs: th.Tensor) -> th.Tensor:
        """``(s - mu) / (sigma + eps)`` with the model's statistics, (B, obs_dim) -> (B, obs_dim)."""
        return (obs.reshape(len(obs), -1) - self._obs_mean) / self._obs_std

    def validation_td_error(self, dataset: Any, batch_size: int = 4096) -> float:
        """Mean squared TD error ``(Q_1(s, a) - y)^2`` of the critic on held-out transitions (an offline
        model-selection signal that needs no environment). ``dataset``: anything ``load_dataset`` accepts."""
        data = as_dataset(dataset, observation_space=self.observation_space, action_space=self.action_space)
        held_out = TensorReplayBuffer.from_dataset(
            data, self.observation_space, self.action_space, device=self.device, action_mask_fn=self._dataset_mask_fn()
        )
        total = 0.0
        with th.no_grad():
            for start in range(0, len(held_out), batch_size):
                rows = slice(start, start + batch_size)
                f = {name: values[rows] for name, values in held_out.fields().items()}
                next_masks = f.get("next_action_masks")
                obs, next_obs = self._normalize(f["observations"]), self._normalize(f["next_observations"])
                y = self._target_q(next_obs, f["rewards"], f["dones"], next_masks)
                total += float(((self._q1(obs, f["actions"]) - y) ** 2).sum())
        return total / max(len(held_out), 1)

    def _target_q(self, next_obs: th.Tensor, rewards: th.Tensor, dones: th.Tensor, next_masks: Any) -> th.Tensor:
        """Critic target ``y`` (B,) from *normalised* next states."""
        raise NotImplementedError

    def _q1(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """``Q_1(s, a)`` (B,) from *normalised* states."""
        raise NotImplementedError
