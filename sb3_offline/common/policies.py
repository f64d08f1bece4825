"""Pieces shared by the offline policies: state normalisation as a features extractor.

TD3+BC and TD4-BC normalise states with the dataset statistics, ``s = (s - mu) / (sigma + eps)``
(thesis eq. 4.7 / 4.13, eps = 1e-3). Putting the statistics in a features extractor's buffers makes
them part of the policy's ``state_dict``: they are saved and loaded with the model and applied to raw
observations inside ``predict``, so a reloaded model needs no dataset.
"""

from __future__ import annotations

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

MASKED_LOGIT = -1e8  # logit given to infeasible actions: softmax probability exactly 0 in float32


class NormalizedFlattenExtractor(BaseFeaturesExtractor):
    """Flattens the observation and applies ``(obs - mean) / std``.

    ``mean`` and ``std`` are buffers of shape (obs_dim,), identity until :meth:`set_statistics` is called;
    ``std`` already includes the ``eps`` of the thesis (``sigma + eps``).
    """

    def __init__(self, observation_space: spaces.Space) -> None:
        dim = spaces.flatdim(observation_space)
        super().__init__(observation_space, dim)
        self.flatten = th.nn.Flatten()
        self.register_buffer("mean", th.zeros(dim, dtype=th.float32))
        self.register_buffer("std", th.ones(dim, dtype=th.float32))

    def set_statistics(self, mean: np.ndarray | th.Tensor, std: np.ndarray | th.Tensor) -> None:
        self.mean.copy_(th.as_tensor(mean, dtype=th.float32).reshape(-1))
        self.std.copy_(th.as_tensor(std, dtype=th.float32).reshape(-1))

    def forward(self, observations: th.Tensor) -> th.Tensor:
        return (self.flatten(observations) - self.mean) / self.std


def set_normalization(policy: BasePolicy, mean: np.ndarray, std: np.ndarray) -> None:
    """Writes the statistics into every :class:`NormalizedFlattenExtractor` of ``policy``
    (actor, critics and their targets each hold one)."""
    for module in policy.modules():
        if isinstance(module, NormalizedFlattenExtractor):
            module.set_statistics(mean, std)


def get_normalization(policy: BasePolicy) -> tuple[np.ndarray, np.ndarray]:
    """The (mean, std) the policy applies to raw observations, as numpy arrays of shape (obs_dim,)."""
    for module in policy.modules():
        if isinstance(module, NormalizedFlattenExtractor):
            return module.mean.cpu().numpy().copy(), module.std.cpu().numpy().copy()
    raise ValueError(f"{type(policy).__name__} has no NormalizedFlattenExtractor")
