"""rl-zoo3 and Optuna integration of the offline algorithms (both are regular dependencies of sb3-offline).

``register()`` adds ``td3bc`` and ``td4bc`` to rl-zoo3's tables (``ALGOS``, ``HYPERPARAMS_SAMPLER``,
``HYPERPARAMS_CONVERTER``); ``python -m sb3_offline.zoo train ...`` (console script
``sb3-offline-zoo``) is rl-zoo3's ``train`` with them registered. See ``sb3_offline/zoo/README.md``.
"""

from __future__ import annotations

from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER
from rl_zoo3.utils import ALGOS

from sb3_offline.td3bc import TD3BC
from sb3_offline.td4bc import TD4BC
from sb3_offline.zoo.samplers import THESIS_GRID, convert_offline_params, grid_sampler, sample_offline_params

__all__ = [
    "THESIS_GRID",
    "convert_offline_params",
    "grid_sampler",
    "register",
    "sample_offline_params",
]


def register() -> dict[str, type]:
    """Register ``td3bc`` and ``td4bc`` with rl-zoo3 (idempotent); returns ``{name: class}``.

    rl-zoo3's modules share one dict per table, so after this call ``rl_zoo3.ALGOS``,
    ``rl_zoo3.utils.ALGOS`` and the ``--algo`` choices of ``train``/``enjoy`` (built when they run)
    all know the two algorithms.
    """
    algos: dict[str, type] = {"td3bc": TD3BC, "td4bc": TD4BC}
    for name, cls in algos.items():
        ALGOS[name] = cls
        HYPERPARAMS_SAMPLER[name] = sample_offline_params
        HYPERPARAMS_CONVERTER[name] = convert_offline_params
    return algos
