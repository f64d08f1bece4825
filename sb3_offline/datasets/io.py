"""Reading and writing offline datasets as ``.npz`` and D4RL-style HDF5 (dispatch by suffix: :mod:`.loading`).

Every loader raises only :class:`~sb3_offline.datasets.core.DatasetError` for bad data, reads the
whole file into memory before building the dataset (so a failing file leaves nothing half-loaded),
and every writer writes a temporary file in the target directory and renames it into place.
No loader unpickles anything except :func:`load_replay_buffer`, which must be asked for explicitly.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from typing import Any

import h5py
import numpy as np

from sb3_offline.datasets.cache import clean_interrupted, dataset_write
from sb3_offline.datasets.core import ARRAY_KEYS, KNOWN_EXTRA_KEYS, OfflineDataset
from sb3_offline.datasets.errors import DatasetError, check_keys
from sb3_offline.datasets.headers import HEADER_KEY, decode_header, from_parts

INFO_PREFIX = "infos/"


# --------------------------------------------------------------------------------------------
# .npz
# --------------------------------------------------------------------------------------------


def save_npz(ds: OfflineDataset, path: str | os.PathLike, compress: bool = False) -> None:
    """Write ``ds`` as ``.npz`` (no object arrays; the header is a JSON string array)."""
    arrays: dict[str, np.ndarray] = {k: v for k, v in ds.to_dict().items() if k != "infos"}
    for k, v in (ds.infos or {}).items():
        arrays[INFO_PREFIX + k] = v
    arrays[HEADER_KEY] = np.array(json.dumps(ds.header()))
    with dataset_write(path) as tmp, open(tmp, "wb") as f:
        (np.savez_compressed if compress else np.savez)(f, **arrays)


def load_npz(path: str | os.PathLike, **kw: Any) -> OfflineDataset:
    """Read an ``.npz`` written by :func:`save_npz` or any npz with D4RL keys (never unpickles)."""
    source = str(path)
    clean_interrupted(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            files = list(z.files)
            # z[k] already reads a fresh array: no np.array() copy (it doubled the peak memory of large files)
            arrays = {k: z[k] for k in files if k in ARRAY_KEYS}
            infos = {k[len(INFO_PREFIX) :]: z[k] for k in files if k.startswith(INFO_PREFIX)}
            header = decode_header(z[HEADER_KEY], source) if HEADER_KEY in files else None
    except DatasetError:
        raise
    except Exception as exc:  # noqa: BLE001 - corrupt zip, pickled object arrays, I/O errors, ...
        raise DatasetError(
            source, "<file>", "a readable .npz file without pickled objects", f"{type(exc).__name__}: {exc}"
        ) from exc
    check_keys(source, files, ARRAY_KEYS + (HEADER_KEY,), "array")
    return from_parts(arrays, infos or None, header, source, **kw)


# --------------------------------------------------------------------------------------------
# HDF5 (D4RL layout)
# --------------------------------------------------------------------------------------------


def save_hdf5(ds: OfflineDataset, path: str | os.PathLike, compression: str | None = None) -> None:
    """Write ``ds`` in the D4RL HDF5 layout (root datasets, ``infos/`` and ``metadata/`` groups)."""
    with dataset_write(path) as tmp:
        with h5py.File(tmp, "w") as f:
            for k, v in ds.to_dict().items():
                if k == "infos":
                    continue
                f.create_dataset(k, data=v, compression=compression)
            if ds.infos:
                g = f.create_group("infos")
                for k, v in ds.infos.items():
                    g.create_dataset(k, data=v, compression=compression)
            f.attrs[HEADER_KEY] = json.dumps(ds.header())


def _h5_scalar(v: Any) -> Any:
    if isinstance(v, bytes):
        return v.decode("utf-8", "replace")
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist() if v.dtype.kind in "biuf" else None
    return v


def load_hdf5(path: str | os.PathLike, **kw: Any) -> OfflineDataset:
    """Read a D4RL-style HDF5 file (ours, or D4RL's own: ``metadata/*`` entries become metadata)."""
    source = str(path)
    clean_interrupted(path)
    try:
        with h5py.File(path, "r") as f:
            root_keys = list(f.keys())
            arrays = {}
            for k in ARRAY_KEYS:
                if k in f:
                    if not isinstance(f[k], h5py.Dataset):
                        raise DatasetError(source, k, "an HDF5 dataset", "a group")
                    arrays[k] = np.array(f[k][()])
            infos = {}
            if "infos" in f and isinstance(f["infos"], h5py.Group):
                for k, v in f["infos"].items():
                    if isinstance(v, h5py.Dataset):
                        infos[k] = np.array(v[()])
            header = decode_header(f.attrs[HEADER_KEY], source) if HEADER_KEY in f.attrs else None
            d4rl_meta = {}
            if header is None and "metadata" in f and isinstance(f["metadata"], h5py.Group):
                for k, v in f["metadata"].items():
                    if isinstance(v, h5py.Dataset) and v.size <= 64:
                        val = _h5_scalar(v[()])
                        if val is not None:
                            d4rl_meta[k] = val
    except DatasetError:
        raise
    except Exception as exc:  # noqa: BLE001 - unreadable/corrupt HDF5
        raise DatasetError(source, "<file>", "a readable HDF5 file", f"{type(exc).__name__}: {exc}") from exc
    if header is None and d4rl_meta:
        header = {"metadata": _json_safe(d4rl_meta)}
    check_keys(source, root_keys, ARRAY_KEYS + KNOWN_EXTRA_KEYS, "HDF5 group/dataset")
    return from_parts(arrays, infos or None, header, source, **kw)


def _json_safe(meta: Mapping) -> dict:
    out = {}
    for k, v in meta.items():
        try:
            json.dumps(v, allow_nan=False)
            out[k] = v
        except (TypeError, ValueError):
            out[k] = str(v)
    return out
