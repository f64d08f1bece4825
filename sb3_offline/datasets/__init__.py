"""Offline RL datasets: the :class:`OfflineDataset` object, file formats, collection and a registry.

Quick use::

    from sb3_offline.datasets import as_dataset
    ds = as_dataset("data.npz", env.observation_space, env.action_space)
    train, val = ds.split(0.1, seed=0)
"""

from sb3_offline.datasets.core import (
    DatasetError,
    OfflineDataset,
    as_dataset,
    d4rl_score,
    space_from_json,
    space_to_json,
)

__all__ = [
    "DatasetError",
    "OfflineDataset",
    "as_dataset",
    "d4rl_score",
    "space_from_json",
    "space_to_json",
]
