"""Loading dispatch: a dataset from a path (by suffix), a DataFrame, a Minari dataset or a registered id.

The formats (:mod:`.io`: ``.npz`` / HDF5, :mod:`.tabular`: CSV / parquet, :mod:`.formats`: Minari and SB3
replay buffers) and the registry (:mod:`.registry`) each know only :mod:`.core`; this module sits above them
all and installs :meth:`OfflineDataset.save` / :meth:`OfflineDataset.load` (``core.FILE_IO``).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pandas as pd
from gymnasium import spaces

from sb3_offline.datasets import formats, registry, tabular
from sb3_offline.datasets.core import FILE_IO, OfflineDataset
from sb3_offline.datasets.errors import DatasetError
from sb3_offline.datasets.io import load_hdf5, load_npz, save_hdf5, save_npz

__all__ = ["SAVERS", "as_dataset", "load", "load_any", "save"]

#: writers by suffix (the tabular ones are dispatched below)
SAVERS = {".npz": save_npz, ".h5": save_hdf5, ".hdf5": save_hdf5}


def _suffix(path: str | os.PathLike) -> str:
    name = str(path).lower()
    for ext in (".parquet", ".hdf5", ".h5", ".npz", ".csv", ".pkl", ".pickle"):
        if name.endswith(ext):
            return ext
    return Path(name).suffix


def save(ds: OfflineDataset, path: str | os.PathLike) -> None:
    """Save by extension: ``.npz`` (also when there is no extension), ``.h5``/``.hdf5``,
    ``.csv`` (plus a ``.meta.json`` sidecar), ``.parquet``."""
    ext = _suffix(path)
    if ext in SAVERS:
        SAVERS[ext](ds, path)
    elif ext in (".csv", ".parquet"):
        tabular.save_table(ds, path)
    elif ext == "":
        save_npz(ds, path)
    else:
        raise ValueError(f"unknown dataset extension {ext!r} for {path}; use .npz, .h5, .hdf5, .csv or .parquet")


def load(path: str | os.PathLike, allow_pickle: bool = False, **kw: Any) -> OfflineDataset:
    """Load a dataset file by extension (see :func:`save`; ``.pkl`` needs ``allow_pickle=True``)."""
    ext = _suffix(path)
    if not Path(path).exists():
        raise DatasetError(str(path), "<file>", "an existing file or directory", "no such path")
    if ext == ".npz":
        return load_npz(path, **kw)
    if ext in (".h5", ".hdf5"):
        return load_hdf5(path, **kw)
    if ext in (".csv", ".parquet"):
        return tabular.load_table(path, **kw)
    if ext in (".pkl", ".pickle"):
        if not allow_pickle:
            raise DatasetError(
                str(path),
                "<file>",
                "allow_pickle=True to read a pickled SB3 replay buffer (unpickling runs arbitrary code)",
                "allow_pickle=False",
            )
        return formats.load_replay_buffer(path, **kw)
    raise DatasetError(str(path), "<file>", "a .npz, .h5, .hdf5, .csv, .parquet or .pkl file", f"extension {ext!r}")


def load_any(
    data: Any,
    allow_pickle: bool = False,
    observation_space: spaces.Space | None = None,
    action_space: spaces.Space | None = None,
) -> OfflineDataset:
    """Load a path, a DataFrame, a Minari dataset (id or directory) or a registered dataset id."""
    kw = {"observation_space": observation_space, "action_space": action_space}
    if isinstance(data, str | os.PathLike):
        p = Path(data)
        if p.is_file():
            return load(p, allow_pickle=allow_pickle, **kw)
        if p.is_dir():
            return formats.load_minari(p, **kw)
        name = str(data)
        if name in registry.list_datasets():
            return registry.load_registered(name, **kw)
        if _suffix(name) in (".npz", ".h5", ".hdf5", ".csv", ".parquet", ".pkl", ".pickle"):
            raise DatasetError(name, "<file>", "an existing file", "no such file")
        if formats.minari_dataset_exists(name):  # only local Minari datasets: never downloads, creates nothing
            return formats.load_minari(name, **kw)
        raise registry.unknown_id_error(name)
    if isinstance(data, pd.DataFrame):
        return tabular.from_dataframe(data, **kw)
    raise DatasetError(
        f"<{type(data).__name__}>",
        "<root>",
        "an OfflineDataset, a dict of arrays, a path, a DataFrame or a dataset id",
        type(data).__name__,
    )


def as_dataset(
    data: Any,
    observation_space: spaces.Space | None = None,
    action_space: spaces.Space | None = None,
    *,
    allow_pickle: bool = False,
) -> OfflineDataset:
    """Turn ``data`` into a validated :class:`OfflineDataset`.

    ``data`` may be an :class:`OfflineDataset`, a D4RL-style dict of arrays, a path
    (``.npz``, ``.h5``/``.hdf5``, ``.csv``, ``.parquet``; an SB3 replay-buffer ``.pkl`` only with
    ``allow_pickle=True`` because unpickling can run arbitrary code), a pandas DataFrame in the
    default column layout, a Minari dataset id or directory, or a registered dataset id
    (see :mod:`sb3_offline.datasets.registry`). When spaces are given (usually the env's), the
    data is validated against them and they become the dataset's spaces.
    """
    if isinstance(data, OfflineDataset):
        ds = data
    elif isinstance(data, Mapping):
        ds = OfflineDataset.from_dict(data, observation_space=observation_space, action_space=action_space)
    else:
        ds = load_any(data, allow_pickle=allow_pickle, observation_space=observation_space, action_space=action_space)
    obs_differs = observation_space is not None and observation_space != ds.observation_space
    act_differs = action_space is not None and action_space != ds.action_space
    if obs_differs or act_differs:
        # Rebuild with the env's spaces (coerces the actions and validates against them).
        ds = ds.replace(
            observation_space=observation_space if observation_space is not None else ds.observation_space,
            action_space=action_space if action_space is not None else ds.action_space,
        )
    return ds


FILE_IO.update(save=save, load=load)
