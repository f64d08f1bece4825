"""Many runs in one graph: K seeds / configurations of TD3-BC or TD4-BC trained as stacked networks.

``train_many(TD4BC, dataset, seeds=[0, 1, 2, 3, 4], total_timesteps=100_000, alpha=[2.5, 5, 5, 7.5, 5])``
returns K ordinary models plus per-run training logs and evaluation curves. See ``docs/many_seeds.md``.

The machinery lives in its modules (not exported here): ``shared`` (what a batch must share), ``batched``
(stacked MLPs and Adam), ``learner`` (the update of K runs, on the losses of ``sb3_offline.common.losses``),
``group`` (chunks), ``evaluation`` (K policies played together), ``trainer`` (``train_many``).
"""

from sb3_offline.multi.trainer import TrainManyResult, train_many

__all__ = ["TrainManyResult", "train_many"]
