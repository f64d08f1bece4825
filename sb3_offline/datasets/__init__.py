"""Offline RL datasets: the :class:`OfflineDataset` object, file formats, collection and a registry.

Quick use::

    from sb3_offline.datasets import as_dataset
    ds = as_dataset("data.npz", env.observation_space, env.action_space)
    train, val = ds.split(0.1, seed=0)

Formats: ``.npz`` and D4RL-style HDF5 (:mod:`.io`), CSV/parquet/DataFrame logs (:mod:`.tabular`),
Minari and SB3 replay buffers (:mod:`.formats`); every save is atomic and interrupted saves are
cleaned up (:mod:`.cache`). Collection: :func:`collect_dataset`. Named datasets (one verified,
locked cache): :mod:`.registry`. Heatmaps: :mod:`.plots`. The thesis's LunarLander datasets live in the
separate package :mod:`sb3_offline_lunarlander` (registered through an entry point). User guide: ``docs/datasets.md``.
"""

from sb3_offline.datasets.collect import collect_dataset
from sb3_offline.datasets.core import OfflineDataset, d4rl_score
from sb3_offline.datasets.errors import DatasetError
from sb3_offline.datasets.formats import load_minari, load_replay_buffer, to_minari
from sb3_offline.datasets.io import load_hdf5, load_npz, save_hdf5, save_npz
from sb3_offline.datasets.loading import as_dataset, load, save
from sb3_offline.datasets.plots import action_coverage, plot_action_heatmap, plot_count_panels
from sb3_offline.datasets.registry import list_datasets, load_registered, register_dataset
from sb3_offline.datasets.space_json import space_from_json, space_to_json
from sb3_offline.datasets.tabular import from_dataframe, from_table, load_table, save_table, to_dataframe

__all__ = [
    "DatasetError",
    "OfflineDataset",
    "as_dataset",
    "action_coverage",
    "collect_dataset",
    "d4rl_score",
    "from_dataframe",
    "from_table",
    "list_datasets",
    "load",
    "load_hdf5",
    "load_minari",
    "load_npz",
    "load_registered",
    "load_replay_buffer",
    "load_table",
    "plot_action_heatmap",
    "plot_count_panels",
    "register_dataset",
    "save",
    "save_hdf5",
    "save_npz",
    "save_table",
    "space_from_json",
    "space_to_json",
    "to_dataframe",
    "to_minari",
]
