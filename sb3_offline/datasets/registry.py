"""Named datasets, generated on first use and cached with a sha256 checksum.

The cache directory is ``$SB3_OFFLINE_CACHE`` or ``~/.cache/sb3_offline``. Each id maps to one file
in it (``<cache>/<id>.npz`` unless registered with another ``filename``; the HVAC ids use
``<cache>/hvac/...``, the very file :func:`hvac_gym.offline.datasets.generate_dataset` caches) plus its
``.sha256`` sidecar; with ``SB3_OFFLINE_QUICK=1`` (or ``quick=True``) tiny smoke-test versions live
in ``<cache>/quick/`` instead.

* A cached file is used only when its checksum matches and it loads; otherwise it is regenerated
  (with a warning saying why), as it is with ``regenerate=True``.
* The checksum is written by the registry after each generation, from the freshly generated file,
  replacing any stale sidecar (a stale one used to make every later call regenerate).
* Generation runs under an inter-process file lock (``<file>.lock``, :mod:`filelock`): several
  processes asking for the same id at once generate it once; the others wait and then load it.
* Packages add their own ids: a ``register()`` function that calls :func:`register_dataset`, named as an
  entry point of the group ``sb3_offline.datasets`` (``hvac_gym.offline.registry:register`` adds the
  ``hvac-*`` ids). Entry points are loaded the first time ids are listed or looked up; the registry itself
  imports no environment package.
* An id that is not registered raises :class:`DatasetError` with the closest registered ids
  (and nothing is created on disk).
"""

from __future__ import annotations

import difflib
import importlib.metadata
import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sb3_offline.common.progress import ProgressLog
from sb3_offline.datasets.cache import cache_lock, cache_root, checksum_path, verify_checksum, write_checksum
from sb3_offline.datasets.core import OfflineDataset
from sb3_offline.datasets.errors import DatasetError
from sb3_offline.datasets.io import load_npz

__all__ = [
    "DatasetSpec",
    "cache_dir",
    "dataset_path",
    "list_datasets",
    "load_plugins",
    "load_registered",
    "register_dataset",
    "suggest_ids",
    "unknown_id_error",
    "verify_checksum",
    "write_checksum",
]

#: names that moved to :mod:`sb3_offline.datasets.cache`; ``registry.NAME`` still works, with a ``DeprecationWarning``

#: environment variable with a true value: tiny smoke-test versions of the datasets
QUICK_ENV = "SB3_OFFLINE_QUICK"


def quick_mode() -> bool:
    """True when the environment variable ``SB3_OFFLINE_QUICK`` is set to a true value."""
    return os.environ.get(QUICK_ENV, "").lower() in ("1", "true", "yes", "on")


def cache_dir(quick: bool = False) -> Path:
    """The dataset cache directory (``$SB3_OFFLINE_CACHE`` or ``~/.cache/sb3_offline``; ``quick/`` inside it
    for the smoke-test versions).

    :param quick: the directory of the quick versions
    """
    root = cache_root()
    return root / "quick" if quick else root


Generator = Callable[[Path, bool], None]
"""``generator(cache_dir, quick)`` writes the id's file ``<cache_dir>/<filename>`` (and may write sibling
ids). The registry writes the checksum afterwards."""


@dataclass
class DatasetSpec:
    """A registered dataset.

    :param id: the dataset id
    :param generator: ``generator(cache_dir, quick)`` writing ``<cache_dir>/<filename>``
    :param description: one line
    :param filename: the file inside the cache directory (default ``<id>.npz``)
    :param group: ids generated together (one generator call writes them all) share a group and so a lock
    """

    id: str
    generator: Generator
    description: str = ""
    filename: str | Callable[[], str] | None = None
    group: str | None = None

    @property
    def relative_path(self) -> str:
        """The cached file, relative to the cache directory."""
        if callable(self.filename):
            return self.filename()
        return self.filename or f"{self.id}.npz"


_REGISTRY: dict[str, DatasetSpec] = {}

#: entry-point group of the packages that register dataset ids (each entry point: a function of no arguments)
ENTRY_POINT_GROUP = "sb3_offline.datasets"
_plugins_loaded = False


def load_plugins() -> None:
    """Call every ``sb3_offline.datasets`` entry point once (later calls do nothing). A plugin that fails to
    load is skipped with a warning naming it (its ids are then missing, the others still work)."""
    global _plugins_loaded
    if _plugins_loaded:
        return
    _plugins_loaded = True
    for entry in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        try:
            entry.load()()
        except Exception as exc:  # a broken optional plugin must not break the other ids
            warnings.warn(f"dataset plugin {entry.name!r} ({entry.value}) failed to load: {exc}", stacklevel=2)


def register_dataset(
    dataset_id: str,
    generator: Generator,
    description: str = "",
    overwrite: bool = False,
    filename: str | Callable[[], str] | None = None,
    group: str | None = None,
) -> None:
    """Register ``dataset_id``.

    :param dataset_id: the id
    :param generator: ``generator(cache_dir, quick)`` must write ``<cache_dir>/<filename>``
    :param description: one line shown by listings
    :param overwrite: replace an existing registration
    :param filename: the file inside the cache directory (default ``<id>.npz``), or a function returning it
    :param group: ids written by one generator call share a group (and a generation lock)
    """
    if dataset_id in _REGISTRY and not overwrite:
        raise ValueError(f"dataset id {dataset_id!r} is already registered")
    _REGISTRY[dataset_id] = DatasetSpec(dataset_id, generator, description, filename=filename, group=group)


def list_datasets() -> list[str]:
    """Registered dataset ids, sorted."""
    load_plugins()
    return sorted(_REGISTRY)


def suggest_ids(name: str, n: int = 3) -> list[str]:
    """The registered ids closest to ``name`` (``difflib``), best first.

    :param name: a dataset id that is not registered
    :param n: at most this many
    """
    ids = list_datasets()
    close = difflib.get_close_matches(name, ids, n=n, cutoff=0.5)
    if not close:  # compare case-insensitively and without separators (hvac-E-piconst vs hvac-E-pi-const)
        norm = {i.lower().replace("-", "").replace("_", ""): i for i in ids}
        key = name.lower().replace("-", "").replace("_", "")
        close = [norm[k] for k in difflib.get_close_matches(key, list(norm), n=n, cutoff=0.5)]
    return close


def unknown_id_error(name: str) -> DatasetError:
    """The error for a dataset id that is not registered: the closest ids and what else is accepted.

    :param name: the id asked for
    """
    close = suggest_ids(name)
    hint = f"did you mean {' or '.join(repr(c) for c in close)}? " if close else ""
    return DatasetError(
        name,
        "<id>",
        f"a registered dataset id ({hint}registered: {', '.join(list_datasets())}), an existing file or "
        "directory, or the namespace/name id of a local Minari dataset",
        "unknown id",
    )


def dataset_path(dataset_id: str, quick: bool | None = None) -> Path:
    """Where the cached file of ``dataset_id`` lives (nothing is created).

    :param dataset_id: a registered id
    :param quick: the quick version (default: ``SB3_OFFLINE_QUICK``)
    """
    load_plugins()
    if dataset_id not in _REGISTRY:
        raise unknown_id_error(dataset_id)
    quick = quick_mode() if quick is None else quick
    return cache_dir(quick) / _REGISTRY[dataset_id].relative_path


def _load_cached(path: Path, dataset_id: str, **kw: Any) -> OfflineDataset | None:
    """The cached dataset when its checksum matches and it loads; None (with a warning saying why) else."""
    if not path.exists():
        return None
    if not verify_checksum(path):
        why = "has no checksum" if not checksum_path(path).exists() else "does not match its checksum"
        warnings.warn(f"cached {path} of {dataset_id} {why}; regenerating", UserWarning, stacklevel=3)
        return None
    try:
        return load_npz(path, **kw)
    except DatasetError as exc:
        warnings.warn(f"cached {path} of {dataset_id} does not load ({exc}); regenerating", UserWarning, stacklevel=3)
        return None


def load_registered(dataset_id: str, quick: bool | None = None, regenerate: bool = False, **kw: Any) -> OfflineDataset:
    """Load a registered dataset, generating it (or regenerating a corrupt copy) when needed.

    :param dataset_id: a registered id (see :func:`list_datasets`)
    :param quick: the tiny smoke-test version (default: the ``SB3_OFFLINE_QUICK`` environment variable)
    :param regenerate: generate afresh even when a verified copy is cached
    :param kw: ``observation_space`` / ``action_space`` for the loader
    """
    load_plugins()
    if dataset_id not in _REGISTRY:
        raise unknown_id_error(dataset_id)
    spec = _REGISTRY[dataset_id]
    quick = quick_mode() if quick is None else quick
    path = dataset_path(dataset_id, quick)
    if not regenerate and verify_checksum(path):  # the common case, without waiting for the lock
        try:
            return load_npz(path, **kw)
        except DatasetError:
            pass  # reported below, under the lock
    directory = cache_dir(quick)
    lock_file = directory / ".locks" / f"{spec.group or dataset_id}"
    with cache_lock(lock_file):
        # Checked again under the lock: another process may have generated it while this one waited.
        if not regenerate:
            ds = _load_cached(path, dataset_id, **kw)
            if ds is not None:
                return ds
        side = checksum_path(path)
        if side.exists():
            side.unlink()  # a stale checksum must not outlive the file it described
        with ProgressLog(None, f"generating dataset {dataset_id} (first use; cached in {path})", unit="files") as p:
            spec.generator(directory, quick)
            p.update()
        if not path.exists():
            raise DatasetError(str(path), "<file>", f"the generator of {dataset_id} to write this file", "no file")
        ds = load_npz(path, **kw)  # refuse to checksum a file that does not load
        write_checksum(path)
    return ds
