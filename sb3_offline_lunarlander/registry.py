"""The ``lunarlander-*`` dataset ids, registered through the ``sb3_offline.datasets`` entry point ``lunarlander``
(``setup.cfg``): the defaults ``lunarlander-<variant>-<quality>-v0`` and the thesis-matched
``lunarlander-<variant>-<quality>-thesis-v0``.

A thesis-matched id whose data is collected exactly as the default one (random, expert, and the continuous
medium, whose default already scores within 5 D4RL points of the thesis) names the default id's file: one copy
on disk, one generation lock.
"""

from __future__ import annotations

import os
from pathlib import Path

from sb3_offline.datasets.registry import Generator, load_registered, register_dataset

from .agents import ENV_ID, VARIANTS
from .collection import (
    COLLECTION_ENVS,
    DEFAULT_N_TRANSITIONS,
    QUALITIES,
    QUICK_COLLECTION_ENVS,
    THESIS_MEDIUM_D4RL,
    dataset_id,
    thesis_medium_is_default,
)
from .generate import make_datasets, make_thesis_medium

#: environment variable overriding the transitions per dataset of a registry generation (smoke tests)
N_ENV = "SB3_OFFLINE_LUNAR_N"
#: transitions per dataset of the quick (smoke-test) versions
QUICK_N_TRANSITIONS = 2_000


def _n_transitions(quick: bool) -> int:
    return int(os.environ.get(N_ENV, 0)) or (QUICK_N_TRANSITIONS if quick else DEFAULT_N_TRANSITIONS)


def registry_generator(variant: str) -> Generator:
    """``generator(cache_dir, quick)`` writing the three default datasets of ``variant`` (one registry group).

    :param variant: "discrete" or "continuous"
    """

    def gen(directory: Path, quick: bool) -> None:
        make_datasets(
            variant,
            directory,
            n_transitions=_n_transitions(quick),
            quick=quick,
            n_envs=QUICK_COLLECTION_ENVS if quick else COLLECTION_ENVS,
            progress_bar=not quick,
            verbose=0 if quick else 1,
        )

    return gen


def thesis_generator(variant: str) -> Generator:
    """``generator(cache_dir, quick)`` writing ``lunarlander-<variant>-medium-thesis-v0`` (after the default
    family, generated first when missing: it provides the agent and the reference scores).

    :param variant: "discrete" or "continuous"
    """

    def gen(directory: Path, quick: bool) -> None:
        for quality in ("random", "expert"):  # generated (under their own lock) or verified
            load_registered(dataset_id(variant, quality), quick=quick)
        n_envs = QUICK_COLLECTION_ENVS if quick else COLLECTION_ENVS
        make_thesis_medium(
            variant, directory, n_transitions=_n_transitions(quick), quick=quick, n_envs=n_envs, progress_bar=not quick
        )

    return gen


def register() -> None:
    """Register the ``lunarlander-*`` ids (the ``sb3_offline.datasets`` entry point ``lunarlander`` of
    ``setup.cfg``); calling it again is harmless."""
    for variant in VARIANTS:
        group = f"lunarlander-{variant}"
        for quality in QUALITIES:
            default = dataset_id(variant, quality)
            register_dataset(
                default,
                registry_generator(variant),
                f"{ENV_ID} ({variant}) {quality} dataset, thesis §5.1.3",
                overwrite=True,
                group=group,
            )
            thesis = dataset_id(variant, quality, thesis=True)
            if quality == "medium" and not thesis_medium_is_default(variant):
                register_dataset(
                    thesis,
                    thesis_generator(variant),
                    f"{ENV_ID} ({variant}) medium dataset collected with the exploration that matches the thesis's "
                    f"D4RL score {THESIS_MEDIUM_D4RL[variant]:g}",
                    overwrite=True,
                    group=f"{group}-thesis",
                )
            else:
                register_dataset(
                    thesis,
                    registry_generator(variant),
                    f"{ENV_ID} ({variant}) {quality} dataset of the thesis's tables: the same data as {default}",
                    overwrite=True,
                    filename=f"{default}.npz",
                    group=group,
                )
