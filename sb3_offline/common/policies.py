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

from sb3_offline.common.buffers import CHUNK_ROWS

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


def chunked_mean_std(x: np.ndarray, chunk_rows: int = CHUNK_ROWS) -> tuple[np.ndarray, np.ndarray]:
    """Per-column mean and (population) standard deviation of ``x`` (N, d), accumulated in float64 over chunks
    of ``chunk_rows`` rows (two passes: the mean, then the squared deviations from it).

    Same values as ``x.mean(0, dtype=float64)`` / ``x.std(0, dtype=float64)`` up to float64 rounding, without
    their full-size float64 temporaries (an (N, d) float64 copy is twice the size of float32 data).
    """
    n = len(x)
    if n == 0:
        raise ValueError("cannot compute statistics of 0 rows")
    total = np.zeros(x.shape[1:], dtype=np.float64)
    for start in range(0, n, chunk_rows):
        total += x[start : start + chunk_rows].sum(axis=0, dtype=np.float64)
    mean = total / n
    squares = np.zeros_like(mean)
    for start in range(0, n, chunk_rows):
        dev = x[start : start + chunk_rows].astype(np.float64) - mean
        squares += np.einsum("ij,ij->j", dev, dev) if dev.ndim == 2 else (dev * dev).sum(axis=0)
    return mean, np.sqrt(squares / n)


def describe_space(space: spaces.Space) -> str:
    """A one-line description of a space for error messages: ``Box(shape=(4,), float32)``, ``Discrete(3)``;
    never the bounds (which can run to pages for large spaces)."""
    if isinstance(space, spaces.Box):
        return f"Box(shape={tuple(space.shape)}, {space.dtype})"
    if isinstance(space, spaces.Discrete):
        start = int(space.start)
        return f"Discrete({int(space.n)})" if start == 0 else f"Discrete({int(space.n)}, start={start})"
    return f"{type(space).__name__}(shape={space.shape})"
