"""Off-policy evaluation: estimate a policy's value from logged data, without an environment.

* :func:`evaluate` ``(model, dataset, method="fqe" | "wis" | "dr")`` -> :class:`OPEResult` (value and 95 % interval);
* :func:`evaluate_many`: FQE of K policies with their critics trained in one graph (``sb3_offline.multi.batched``);
* :func:`compare`: ``V(pi) - V(beta)`` against the logged policy or a controller, with a verdict;
* :class:`OffPolicyEvalCallback`: model selection during ``learn_offline`` by the interval's lower bound.

See ``docs/ope.md`` for what each estimator assumes.
"""

from sb3_offline.ope.callbacks import OffPolicyEvalCallback
from sb3_offline.ope.estimate import DEFAULT_VAL_FRACTION, METHODS, compare, episode_split, evaluate, evaluate_many
from sb3_offline.ope.fqe import FQEConfig
from sb3_offline.ope.importance import CoverageWarning, fit_behaviour
from sb3_offline.ope.result import OPEComparison, OPEResult

__all__ = [
    "DEFAULT_VAL_FRACTION",
    "METHODS",
    "CoverageWarning",
    "FQEConfig",
    "OPEComparison",
    "OPEResult",
    "OffPolicyEvalCallback",
    "compare",
    "episode_split",
    "evaluate",
    "evaluate_many",
    "fit_behaviour",
]
