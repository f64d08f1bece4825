"""Named datasets, generated on first use and cached with a sha256 checksum.

The cache directory is ``$SB3_OFFLINE_CACHE`` or ``~/.cache/sb3_offline``. Each id maps to
``<cache>/<id>.npz`` plus ``<cache>/<id>.npz.sha256``; with ``SB3_OFFLINE_QUICK=1`` (or
``quick=True``) tiny smoke-test versions live in ``<cache>/quick/`` instead. A file whose checksum
does not match (or that fails to load) is regenerated.
"""

from __future__ import annotations

import hashlib
import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sb3_offline.datasets.core import DatasetError, OfflineDataset

CACHE_ENV = "SB3_OFFLINE_CACHE"


def cache_dir(quick: bool = False) -> Path:
    """The dataset cache directory (``$SB3_OFFLINE_CACHE`` or ``~/.cache/sb3_offline``)."""
    root = Path(os.environ.get(CACHE_ENV) or Path.home() / ".cache" / "sb3_offline").expanduser()
    return root / "quick" if quick else root


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    """Hex sha256 of a file."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def write_checksum(path: str | os.PathLike) -> str:
    """Write ``<path>.sha256`` (``"<hex>  <name>"``) and return the digest."""
    path = Path(path)
    digest = sha256_file(path)
    tmp = path.with_name(path.name + ".sha256.tmp")
    tmp.write_text(f"{digest}  {path.name}\n")
    os.replace(tmp, path.with_name(path.name + ".sha256"))
    return digest


def verify_checksum(path: str | os.PathLike) -> bool:
    """True when ``path`` and its sidecar exist and the digest matches."""
    path = Path(path)
    side = path.with_name(path.name + ".sha256")
    if not path.is_file() or not side.is_file():
        return False
    try:
        expected = side.read_text().split()[0]
    except (OSError, IndexError):
        return False
    return sha256_file(path) == expected


Generator = Callable[[Path, bool], None]
"""``generator(cache_dir, quick)`` writes ``<cache_dir>/<id>.npz`` (and may write sibling ids)."""


@dataclass
class DatasetSpec:
    """A registered dataset: its id, generator and a one-line description."""

    id: str
    generator: Generator
    description: str = ""
    kwargs: dict[str, Any] = field(default_factory=dict)


_REGISTRY: dict[str, DatasetSpec] = {}


def register_dataset(dataset_id: str, generator: Generator, description: str = "", overwrite: bool = False) -> None:
    """Register ``dataset_id``; ``generator(cache_dir, quick)`` must write ``<cache_dir>/<id>.npz``."""
    if dataset_id in _REGISTRY and not overwrite:
        raise ValueError(f"dataset id {dataset_id!r} is already registered")
    _REGISTRY[dataset_id] = DatasetSpec(dataset_id, generator, description)


def list_datasets() -> list[str]:
    """Registered dataset ids, sorted."""
    return sorted(_REGISTRY)


def dataset_path(dataset_id: str, quick: bool | None = None) -> Path:
    """Where the cached file of ``dataset_id`` lives."""
    from sb3_offline.datasets.lunarlander import quick_mode

    quick = quick_mode() if quick is None else quick
    return cache_dir(quick) / f"{dataset_id}.npz"


def load_registered(dataset_id: str, quick: bool | None = None, regenerate: bool = False, **kw: Any) -> OfflineDataset:
    """Load a registered dataset, generating it (or regenerating a corrupt copy) when needed.

    ``quick`` defaults to the ``SB3_OFFLINE_QUICK`` environment variable; extra keywords
    (``observation_space``, ``action_space``) go to the loader.
    """
    if dataset_id not in _REGISTRY:
        raise DatasetError(dataset_id, "<id>", f"a registered dataset id ({', '.join(list_datasets())})", "unknown")
    from sb3_offline.datasets.io import load_npz
    from sb3_offline.datasets.lunarlander import quick_mode

    quick = quick_mode() if quick is None else quick
    path = dataset_path(dataset_id, quick)
    if not regenerate and path.exists():
        if verify_checksum(path):
            try:
                return load_npz(path, **kw)
            except DatasetError as exc:
                warnings.warn(f"cached {path} does not load ({exc}); regenerating", stacklevel=2)
        else:
            warnings.warn(f"checksum of cached {path} does not match; regenerating", stacklevel=2)
    path.parent.mkdir(parents=True, exist_ok=True)
    _REGISTRY[dataset_id].generator(path.parent, quick)
    if not path.exists():
        raise DatasetError(str(path), "<file>", f"the generator of {dataset_id} to write this file", "no file")
    if not Path(str(path) + ".sha256").exists():
        write_checksum(path)
    return load_npz(path, **kw)


# --------------------------------------------------------------------------------------------
# Built-in ids
# --------------------------------------------------------------------------------------------


def _lunarlander_generator(variant: str) -> Generator:
    def gen(directory: Path, quick: bool) -> None:
        from sb3_offline.datasets import lunarlander

        n = int(os.environ.get("SB3_OFFLINE_LUNAR_N", 0)) or (2_000 if quick else lunarlander.DEFAULT_N_TRANSITIONS)
        lunarlander.make_datasets(
            variant,
            directory,
            n_transitions=n,
            quick=quick,
            progress_bar=not quick,
            verbose=0 if quick else 1,
        )

    return gen


def _hvac_generator(zone: str, controller: str, year: int) -> Generator:
    def gen(directory: Path, quick: bool) -> None:
        try:
            from hvac_gym.datasets import generate_dataset
        except ImportError as exc:
            raise DatasetError(
                f"hvac-{zone}-{controller}-{year}-v0",
                "<generator>",
                "hvac_gym.datasets.generate_dataset to be importable",
                str(exc),
            ) from exc
        ds = generate_dataset(
            zone=zone, controller=controller, year=year, seed=0, cache_dir=str(directory / "hvac_gym")
        )
        ds = ds if isinstance(ds, OfflineDataset) else OfflineDataset.from_dict(ds)
        path = directory / f"hvac-{zone}-{controller}-{year}-v0.npz"
        ds.save(path)
        write_checksum(path)

    return gen


for _variant in ("discrete", "continuous"):
    for _quality in ("random", "medium", "expert"):
        register_dataset(
            f"lunarlander-{_variant}-{_quality}-v0",
            _lunarlander_generator(_variant),
            f"LunarLander-v3 ({_variant}) {_quality} dataset, thesis §5.1.3",
        )
for _zone in ("E", "B"):
    for _ctrl in ("pi-const", "fqi"):
        for _year in (2016, 2017):
            register_dataset(
                f"hvac-{_zone}-{_ctrl}-{_year}-v0",
                _hvac_generator(_zone, _ctrl, _year),
                f"HVACSupermarket-v0 zone {_zone}, {_ctrl} controller, year {_year}",
            )
