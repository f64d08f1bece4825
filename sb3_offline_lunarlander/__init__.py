"""LunarLander benchmark datasets of the thesis (§5.1.3, Tables 5.4-5.5): behaviour agents, collection and the
``lunarlander-*`` registry ids.

Not part of the library core: ``sb3_offline`` knows no environment. This package is installed with it and adds
its ids through the ``sb3_offline.datasets`` entry point ``lunarlander`` (``setup.cfg``), as any third-party
package would. Modules: :mod:`.agents` (DDQN, the quality checkpoint callback, the agents' hyperparameters),
:mod:`.collection` (the dataset ids and the collection of one dataset), :mod:`.generate` (reference scores, the
thesis-matched medium datasets, summaries), :mod:`.registry` (the ids).
User guide: ``docs/datasets.md`` and ``benchmarks/lunarlander/README.md``.
"""

from .agents import DDQN, ENV_ID, THRESHOLDS, VARIANTS, QualityCheckpoint, make_agent, train_behaviour_agents
from .collection import DEFAULT_N_TRANSITIONS, QUALITIES, THESIS_MEDIUM_D4RL, THESIS_MEDIUM_EXPLORATION, dataset_id
from .generate import make_datasets, make_thesis_medium
from .registry import register

__all__ = [
    "DDQN",
    "DEFAULT_N_TRANSITIONS",
    "ENV_ID",
    "QUALITIES",
    "THESIS_MEDIUM_D4RL",
    "THESIS_MEDIUM_EXPLORATION",
    "THRESHOLDS",
    "VARIANTS",
    "QualityCheckpoint",
    "dataset_id",
    "make_agent",
    "make_datasets",
    "make_thesis_medium",
    "register",
    "train_behaviour_agents",
]
