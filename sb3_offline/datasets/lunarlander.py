"""Deprecated: the LunarLander datasets moved to the package :mod:`sb3_offline_lunarlander` (installed with
``sb3-offline``; the library core knows no environment). Import from there instead; this alias will be removed.
The ``lunarlander-*`` registry ids are unchanged (they register through the ``sb3_offline.datasets`` entry point).
"""

from __future__ import annotations

import warnings

from sb3_offline_lunarlander.agents import (
    DDQN,
    ENV_ID,
    THRESHOLDS,
    TRAIN_ACTION_NOISE,
    TRAIN_EPSILON,
    VARIANTS,
    WINDOW,
    QualityCheckpoint,
    make_agent,
    train_behaviour_agents,
)
from sb3_offline_lunarlander.generate import DEFAULT_N_TRANSITIONS, QUALITIES, dataset_id, make_datasets
from sb3_offline_lunarlander.registry import N_ENV, QUICK_N_TRANSITIONS, register, registry_generator

warnings.warn(
    "sb3_offline.datasets.lunarlander is deprecated: import from sb3_offline_lunarlander instead",
    DeprecationWarning,
    stacklevel=2,
)

__all__ = [
    "DDQN",
    "DEFAULT_N_TRANSITIONS",
    "ENV_ID",
    "N_ENV",
    "QUALITIES",
    "QUICK_N_TRANSITIONS",
    "THRESHOLDS",
    "TRAIN_ACTION_NOISE",
    "TRAIN_EPSILON",
    "VARIANTS",
    "WINDOW",
    "QualityCheckpoint",
    "dataset_id",
    "make_agent",
    "make_datasets",
    "register",
    "registry_generator",
    "train_behaviour_agents",
]
