"""Optuna trials scored over several seeds trained in one batch (``sb3-offline-zoo train -optimize --n-seeds N``).

A single-seed offline trial is mostly noise: the spread over seeds of one configuration is often larger
than the difference between configurations. With ``--n-seeds N`` each trial trains N seeds of the sampled
configuration at once with :func:`sb3_offline.train_many` and its value is the mean of the per-seed
objectives:

* ``--objective online``: each seed's mean return at the last evaluation (rl-zoo3's objective), every
  evaluation played by all N policies in lockstep on ``N x --eval-episodes`` environments; the mean over
  seeds of every evaluation is reported to the pruner;
* ``--objective offline``: minus each seed's critic TD error on the held-out episodes, reported once at
  the end (no environment is reset or stepped).

Seeds of trial ``t`` are ``seed + t * N + i`` (``i < N``), so no two trials share a seed.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import optuna
from rl_zoo3.hyperparams_opt import HYPERPARAMS_SAMPLER
from rl_zoo3.utils import ALGOS
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper

from sb3_offline.datasets import as_dataset
from sb3_offline.multi import train_many


def trial_seeds(base_seed: int, trial_number: int, n_seeds: int) -> list[int]:
    """The seeds of one trial: ``base_seed + trial_number * n_seeds + i`` for ``i < n_seeds``."""
    start = int(base_seed) + int(trial_number) * int(n_seeds)
    return list(range(start, start + int(n_seeds)))


def _plain_envs(venv: VecEnv) -> DummyVecEnv:
    """The ``DummyVecEnv`` under rl-zoo3's VecEnv wrappers (the batched evaluator steps its envs itself)."""
    while isinstance(venv, VecEnvWrapper):
        venv = venv.venv
    if not isinstance(venv, DummyVecEnv):
        raise ValueError(f"--n-seeds evaluates on a DummyVecEnv's envs, got {type(venv).__name__}")
    return venv


def multiseed_objective(manager: Any, trial: optuna.Trial, n_seeds: int) -> float:
    """The mean over ``n_seeds`` seeds, trained in one batch, of rl-zoo3's objective for one trial.

    :param manager: the :class:`~sb3_offline.zoo.exp_manager.OfflineExperimentManager` running the study
    :param trial: the Optuna trial (its sampled hyperparameters apply to every seed)
    :param n_seeds: seeds per trial
    """
    if n_seeds < 1:
        raise ValueError(f"--n-seeds must be >= 1, got {n_seeds}")
    algo_class = ALGOS[manager.algo]
    kwargs = manager._hyperparams.copy()
    kwargs.update(HYPERPARAMS_SAMPLER[manager.algo](trial, manager.n_actions, 1, {}))
    dataset = as_dataset(kwargs.pop("dataset"))
    seeds = trial_seeds(manager.seed, trial.number, n_seeds)
    trial.set_user_attr("seeds", seeds)
    env = manager.create_envs(1, no_log=True)
    observation_space, action_space = env.observation_space, env.action_space
    env.close()
    common = dict(
        observation_space=observation_space,
        action_space=action_space,
        device=manager.device,
        verbose=manager.verbose if manager.verbose >= 2 else 0,
        **kwargs,
    )
    n_evaluations = max(int(manager.n_evaluations or 1), 1)
    eval_freq = max(int(manager.n_timesteps / n_evaluations), 1)
    if manager.zoo_options.objective == "offline":
        train_set, val_set = dataset.split(manager.zoo_options.val_fraction, seed=manager.seed)
        result = _train(algo_class, train_set, seeds, manager.n_timesteps, trial, **common)
        errors = [float(model.validation_td_error(val_set)) for model in result.models]
        trial.set_user_attr("validation_td_error_per_seed", errors)
        if not np.all(np.isfinite(errors)):
            raise optuna.exceptions.TrialPruned()
        score = -float(np.mean(errors))
        trial.set_user_attr("validation_td_error", -score)
        trial.report(score, 1)
        return score

    eval_env = _plain_envs(manager.create_envs(n_seeds * manager.n_eval_episodes, eval_env=True, no_log=True))
    pruned = []

    def on_eval(step: int, evaluations: list[dict[str, list[Any]]]) -> bool:
        mean = float(np.mean([e["mean_return"][-1] for e in evaluations]))
        trial.report(mean, len(evaluations[0]["steps"]))
        if trial.should_prune():
            pruned.append(step)
            return False
        return True

    result = _train(
        algo_class,
        dataset,
        seeds,
        manager.n_timesteps,
        trial,
        eval_env=eval_env,
        eval_freq=eval_freq,
        n_eval_episodes=manager.n_eval_episodes,
        eval_seed=manager.seed,
        on_eval=on_eval,
        **common,
    )
    eval_env.close()
    if pruned:
        raise optuna.exceptions.TrialPruned()
    finals = [e["mean_return"][-1] for e in result.evaluations if e["mean_return"]]
    if len(finals) != n_seeds:
        raise ValueError(
            f"--n-seeds needs at least one evaluation per seed: -n {manager.n_timesteps} gradient steps with "
            f"--n-evaluations {n_evaluations} gives none"
        )
    trial.set_user_attr("mean_return_per_seed", finals)
    return float(np.mean(finals))


def _train(algo_class: type, dataset: Any, seeds: list[int], total_steps: int, trial: optuna.Trial, **kwargs: Any):
    """``train_many``, a sampled configuration that cannot train (e.g. bad shapes) marked pruned as in rl-zoo3."""
    try:
        return train_many(algo_class, dataset, seeds, total_steps, log_interval=0, **kwargs)
    except (AssertionError, ValueError) as error:
        print(f"trial {trial.number} failed ({error}); pruned")
        raise optuna.exceptions.TrialPruned() from error
