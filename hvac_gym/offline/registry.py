"""The ``hvac-<zone>-<controller>-<year>-v0`` ids of :mod:`sb3_offline.datasets.registry`.

:func:`register` is the ``sb3_offline.datasets`` entry point (``setup.cfg``): the registry calls it the first
time ids are listed or looked up, so ``load_dataset("hvac-E-fqi-2016-v0")`` works without importing
``hvac_gym`` first, while ``sb3_offline`` itself never imports the simulator.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from hvac_gym.offline import datasets as hvac_datasets
from sb3_offline.datasets.registry import Generator, register_dataset

ZONES = ("E", "B")
YEARS = (2016, 2017)


def hvac_filename(zone: str, controller: str, year: int, **env_kwargs: Any) -> Callable[[], str]:
    """The id's file relative to the cache: the one :func:`hvac_gym.offline.datasets.generate_dataset` caches,
    so that the registry and direct calls share one verified copy.

    :param zone: "E" or "B"
    :param controller: "pi-const" or "fqi"
    :param year: the simulated year
    :param env_kwargs: extra ``HVACSupermarketEnv`` arguments
    """

    def filename() -> str:
        name = hvac_datasets.cache_path(zone, controller, year, 0, cache_dir=".", **env_kwargs).name
        return f"{hvac_datasets.CACHE_SUBDIR}/{name}"

    return filename


def hvac_generator(zone: str, controller: str, year: int, **env_kwargs: Any) -> Generator:
    """``generator(cache_dir, quick)`` writing the id's file under ``<cache_dir>/hvac/``.

    :param zone: "E" or "B"
    :param controller: "pi-const" or "fqi"
    :param year: the simulated year
    :param env_kwargs: extra ``HVACSupermarketEnv`` arguments
    """

    def gen(directory: Path, quick: bool) -> None:
        hvac_datasets.generate_dataset(
            zone=zone,
            controller=controller,
            year=year,
            seed=0,
            cache_dir=str(directory / hvac_datasets.CACHE_SUBDIR),
            regenerate=True,
            **env_kwargs,
        )

    return gen


def register() -> None:
    """Register the thesis's HVAC ids (zones E/B x controllers x 2016/2017); calling it again is harmless."""
    for zone in ZONES:
        for ctrl in hvac_datasets.CONTROLLERS:
            for year in YEARS:
                register_dataset(
                    f"hvac-{zone}-{ctrl}-{year}-v0",
                    hvac_generator(zone, ctrl, year),
                    f"HVACSupermarket-v0 zone {zone}, {ctrl} controller, year {year}",
                    filename=hvac_filename(zone, ctrl, year),
                    overwrite=True,
                )
