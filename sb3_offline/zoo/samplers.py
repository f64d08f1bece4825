"""Optuna samplers of TD3BC / TD4BC hyperparameters for rl-zoo3's ``-optimize``.

Three hyperparameters are searched, the ones the thesis tunes (§6.1.2, Tables 6.1-6.2):

* ``alpha``: the RL/BC balance of the actor loss, ``lambda = alpha / mean |Q|``;
* ``learning_rate``: Adam step size of actor and critics;
* ``policy_delay``: the thesis's "p-freq", critic updates per actor/target update.

With ``--sampler grid`` the thesis grid {2.5, 5, 7.5} x {3e-4, 3e-5, 3e-6} x {2, 3} is enumerated
(18 points); every other sampler (TPE, random, ...) draws from continuous ranges around it.
"""

from __future__ import annotations

from typing import Any

import optuna

#: The thesis grid (§6.1.2): alpha x learning rate, then p-freq {2, 3}.
THESIS_GRID: dict[str, list[Any]] = {
    "alpha": [2.5, 5.0, 7.5],
    "learning_rate": [3e-4, 3e-5, 3e-6],
    "policy_delay": [2, 3],
}

#: Continuous search ranges used by TPE / random sampling; they contain the thesis grid.
ALPHA_RANGE: tuple[float, float] = (1.0, 10.0)
LEARNING_RATE_RANGE: tuple[float, float] = (1e-6, 1e-3)
POLICY_DELAY_RANGE: tuple[int, int] = (1, 4)


def _uses_grid(trial: optuna.Trial) -> bool:
    return isinstance(getattr(trial.study, "sampler", None), optuna.samplers.GridSampler)


def sample_offline_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """Propose ``alpha``, ``learning_rate`` and ``policy_delay`` for one trial.

    The signature is the one rl-zoo3 expects of an entry of ``HYPERPARAMS_SAMPLER``; the extra
    arguments are unused (offline training has no action noise and a single, absent, environment).
    On a study driven by :class:`optuna.samplers.GridSampler` the values come from
    :data:`THESIS_GRID` (declared as categorical so the grid values are used verbatim), otherwise
    from :data:`ALPHA_RANGE`, :data:`LEARNING_RATE_RANGE` (log scale) and :data:`POLICY_DELAY_RANGE`.
    """
    del n_actions, n_envs, additional_args
    if _uses_grid(trial):
        params = {name: trial.suggest_categorical(name, values) for name, values in THESIS_GRID.items()}
    else:
        params = {
            "alpha": trial.suggest_float("alpha", *ALPHA_RANGE),
            "learning_rate": trial.suggest_float("learning_rate", *LEARNING_RATE_RANGE, log=True),
            "policy_delay": trial.suggest_int("policy_delay", *POLICY_DELAY_RANGE),
        }
    return convert_offline_params(params)


def convert_offline_params(sampled_params: dict[str, Any]) -> dict[str, Any]:
    """Turn a trial's ``params`` back into constructor keyword arguments (``--trial-id`` loading).

    The sampled names already are constructor arguments; only the types are normalised.
    """
    hyperparams = dict(sampled_params)
    if "alpha" in hyperparams:
        hyperparams["alpha"] = float(hyperparams["alpha"])
    if "learning_rate" in hyperparams:
        hyperparams["learning_rate"] = float(hyperparams["learning_rate"])
    if "policy_delay" in hyperparams:
        hyperparams["policy_delay"] = int(hyperparams["policy_delay"])
    return hyperparams


def grid_sampler(seed: int = 0) -> optuna.samplers.GridSampler:
    """A :class:`~optuna.samplers.GridSampler` over :data:`THESIS_GRID`.

    The seed fixes the order in which grid points are visited. Optuna maps trial number ``k`` to
    the ``k``-th point of the shuffled grid, and trial numbers are allocated by the storage, so
    workers that share one study **must** use the same seed: then no grid point is evaluated twice,
    however many workers run. That is why the CLI does not tie this seed to ``--seed``.
    """
    return optuna.samplers.GridSampler(THESIS_GRID, seed=seed)
