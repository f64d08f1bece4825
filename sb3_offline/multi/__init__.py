"""Many runs in one graph: K seeds / configurations of TD3-BC or TD4-BC trained as stacked networks.

``train_many(TD4BC, dataset, seeds=[0, 1, 2, 3, 4], total_steps=100_000, alpha=[2.5, 5, 5, 7.5, 5])``
returns K ordinary models plus per-run training logs and evaluation curves. See ``docs/many_seeds.md``.
"""

from sb3_offline.multi.batched import StackedAdam, StackedMLP
from sb3_offline.multi.evaluation import BatchedEvaluator
from sb3_offline.multi.learner import BatchedLearner, LearnerGroup
from sb3_offline.multi.trainer import TrainManyResult, train_many

__all__ = [
    "BatchedEvaluator",
    "BatchedLearner",
    "LearnerGroup",
    "StackedAdam",
    "StackedMLP",
    "TrainManyResult",
    "train_many",
]
