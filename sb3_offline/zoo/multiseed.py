"""Optuna trials scored over several seeds trained in one batch (``sb3-offline-zoo train -optimize --n-seeds N``).

A single-seed offline trial is mostly noise: the spread over seeds of one configuration is often larger
than the difference between configurations. With ``--n-seeds N`` each trial trains N seeds of the sampled
configuration at once with :func:`sb3_offline.train_many` and its value is the mean of the per-seed
objectives:

* ``--objective online``: each seed's mean return at the last evaluation (rl-zoo3's objective), or over the
  last K evaluations with ``--final-evals K`` (the thesis scores the final 10), every evaluation played by
  all N policies in lockstep on ``N x --eval-episodes`` environments; the mean over seeds of every
  evaluation is reported to the pruner;
* ``--objective offline``: minus each seed's critic TD error on the held-out episodes, reported once at
  the end (no environment is reset or stepped).

``--datasets a,b,c`` scores a trial on several datasets of the same environment: the value is the *sum* over
the datasets of the objective above, each dataset trained as one batch of the same N seeds with the same
hyperparameters (the thesis picks alpha and the learning rate by the total over random / medium / expert,
Tables 6.1-6.2). Only the sum is reported to the pruner, once at the end; the per-dataset values are the
user attribute ``value_per_dataset``. ``--save-models FOLDER`` keeps every seed's final model
(:func:`model_path`), e.g. to rank trials later by an online evaluation the objective did not use.

Seeds of trial ``t`` are ``seed + t * N + i`` (``i < N``), so no two trials share a seed.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import optuna
from rl_zoo3.hyperparams_opt import HYPERPARAMS_SAMPLER
from rl_zoo3.utils import ALGOS
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper

from sb3_offline import ope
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


def dataset_label(reference: Any, index: int) -> str:
    """A short name of a ``dataset`` reference for user attributes and file names: the id or file stem of a
    string/path, ``dataset<index>`` for anything else (a dict of arrays, a loaded dataset)."""
    if isinstance(reference, str | os.PathLike):
        name = os.fspath(reference)
        return Path(name).stem if Path(name).suffix else name
    return f"dataset{index}"


def multiseed_objective(manager: Any, trial: optuna.Trial, n_seeds: int) -> float:
    """The mean over ``n_seeds`` seeds, trained in one batch, of rl-zoo3's objective for one trial; with
    ``--datasets`` the sum of that mean over the datasets (the same seeds and hyperparameters on each).

    :param manager: the :class:`~sb3_offline.zoo.exp_manager.OfflineExperimentManager` running the study; its
        ``trial_datasets`` (``[(label, dataset), ...]``, set by ``hyperparameters_optimization``) are the
        datasets, else the ``dataset`` hyperparameter
    :param trial: the Optuna trial (its sampled hyperparameters apply to every seed and dataset)
    :param n_seeds: seeds per trial (and per dataset)
    """
    if n_seeds < 1:
        raise ValueError(f"--n-seeds must be >= 1, got {n_seeds}")
    options = manager.zoo_options
    n_evaluations = max(int(manager.n_evaluations or 1), 1)
    if options.objective == "online" and options.final_evals > n_evaluations:
        raise ValueError(
            f"--final-evals {options.final_evals} needs as many evaluations, --n-evaluations is {n_evaluations}"
        )
    kwargs = manager._hyperparams.copy()
    kwargs.update(HYPERPARAMS_SAMPLER[manager.algo](trial, manager.n_actions, 1, {}))
    reference = kwargs.pop("dataset", None)
    datasets = getattr(manager, "trial_datasets", None) or [(dataset_label(reference, 0), reference)]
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
    if len(datasets) == 1:
        return _dataset_objective(manager, trial, datasets[0], seeds, common, report=True, prefix="")
    values = {}
    for label, dataset in datasets:
        values[label] = _dataset_objective(
            manager, trial, (label, dataset), seeds, common, report=False, prefix=f"{label}/"
        )
    trial.set_user_attr("value_per_dataset", values)
    total = float(sum(values.values()))
    trial.report(total, 1)
    return total


def _dataset_objective(
    manager: Any,
    trial: optuna.Trial,
    labelled: tuple[str, Any],
    seeds: list[int],
    common: dict[str, Any],
    report: bool,
    prefix: str,
) -> float:
    """One dataset's objective for one trial: the mean over ``seeds`` (one batch) of each seed's score.

    :param manager: the experiment manager
    :param trial: the Optuna trial
    :param labelled: ``(label, dataset reference)``
    :param seeds: the trial's seeds
    :param common: keyword arguments of every run (spaces, device, the sampled and the YAML hyperparameters)
    :param report: report to the pruner (single dataset); with several datasets only the sum is reported
    :param prefix: prefix of the user attributes (``"<label>/"`` with several datasets)
    """
    algo_class = ALGOS[manager.algo]
    options = manager.zoo_options
    label, reference = labelled
    dataset = as_dataset(reference)
    n_evaluations = max(int(manager.n_evaluations or 1), 1)
    eval_freq = max(int(manager.n_timesteps / n_evaluations), 1)
    if options.objective == "fqe":
        train_set, val_set = dataset.split(options.val_fraction, seed=manager.seed)
        result = _train(algo_class, train_set, seeds, manager.n_timesteps, trial, **common)
        _save_models(options.save_models, trial, label if prefix else None, seeds, result.models)
        estimates = ope.evaluate_many(
            result.models, val_set, n_steps=options.fqe_steps, seed=manager.seed, val_fraction=None,
            n_ensemble=options.fqe_ensemble,
        )  # fmt: skip
        lows = [float(e.ci_low) for e in estimates]
        trial.set_user_attr(f"{prefix}fqe_value_per_seed", [float(e.value) for e in estimates])
        trial.set_user_attr(f"{prefix}fqe_ci_low_per_seed", lows)
        if not np.all(np.isfinite(lows)):
            raise optuna.exceptions.TrialPruned()
        score = float(np.mean(lows))
        trial.set_user_attr(f"{prefix}fqe_ci_low", score)
        if report:
            trial.report(score, 1)
        return score
    if options.objective == "offline":
        train_set, val_set = dataset.split(options.val_fraction, seed=manager.seed)
        result = _train(algo_class, train_set, seeds, manager.n_timesteps, trial, **common)
        _save_models(options.save_models, trial, label if prefix else None, seeds, result.models)
        errors = [float(model.validation_td_error(val_set)) for model in result.models]
        trial.set_user_attr(f"{prefix}validation_td_error_per_seed", errors)
        if not np.all(np.isfinite(errors)):
            raise optuna.exceptions.TrialPruned()
        score = -float(np.mean(errors))
        trial.set_user_attr(f"{prefix}validation_td_error", -score)
        if report:
            trial.report(score, 1)
        return score

    n_seeds = len(seeds)
    eval_env = _plain_envs(manager.create_envs(n_seeds * manager.n_eval_episodes, eval_env=True, no_log=True))
    pruned = []

    def on_eval(step: int, evaluations: list[dict[str, list[Any]]]) -> bool:
        if not report:
            return True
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
    _save_models(options.save_models, trial, label if prefix else None, seeds, result.models)
    k = options.final_evals
    if any(len(e["mean_return"]) < k for e in result.evaluations):
        raise ValueError(
            f"--n-seeds needs at least {k} evaluation(s) per seed (--final-evals): -n {manager.n_timesteps} "
            f"gradient steps with --n-evaluations {n_evaluations} gives "
            f"{min(len(e['mean_return']) for e in result.evaluations)}"
        )
    finals = [float(np.mean(e["mean_return"][-k:])) for e in result.evaluations]
    trial.set_user_attr(f"{prefix}mean_return_per_seed", finals)
    if all("d4rl_score" in e for e in result.evaluations):
        trial.set_user_attr(
            f"{prefix}d4rl_score_per_seed", [float(np.mean(e["d4rl_score"][-k:])) for e in result.evaluations]
        )
    score = float(np.mean(finals))
    if prefix:
        trial.set_user_attr(f"{prefix}mean_return", score)
    return score


def model_path(folder: str | os.PathLike[str], trial_number: int, seed: int, label: str | None = None) -> Path:
    """Where ``--save-models FOLDER`` puts the model of one seed of one trial:
    ``FOLDER/trial_<n>/seed_<s>.zip``, or ``FOLDER/trial_<n>/<label>/seed_<s>.zip`` with several datasets."""
    trial_folder = Path(folder) / f"trial_{trial_number}"
    return (trial_folder / label if label else trial_folder) / f"seed_{seed}.zip"


def _save_models(
    folder: str | None, trial: optuna.Trial, label: str | None, seeds: list[int], models: list[Any]
) -> None:
    """Save every seed's final model under ``folder`` (see :func:`model_path`); nothing when ``folder`` is None."""
    if folder is None:
        return
    for seed, model in zip(seeds, models, strict=True):
        path = model_path(folder, trial.number, seed, label)
        path.parent.mkdir(parents=True, exist_ok=True)
        model.save(path)
    trial.set_user_attr("model_folder", str(model_path(folder, trial.number, seeds[0]).parent))


def _train(algo_class: type, dataset: Any, seeds: list[int], total_timesteps: int, trial: optuna.Trial, **kwargs: Any):
    """``train_many``, a sampled configuration that cannot train (e.g. bad shapes) marked pruned as in rl-zoo3."""
    try:
        return train_many(algo_class, dataset, seeds, total_timesteps, log_interval=0, **kwargs)
    except (AssertionError, ValueError) as error:
        print(f"trial {trial.number} failed ({error}); pruned")
        raise optuna.exceptions.TrialPruned() from error
