"""``train_many``: K independent TD3-BC / TD4-BC runs (seeds and/or configurations) trained in one graph."""

from __future__ import annotations

import datetime
import os
import sys
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch as th
from tqdm import tqdm

from sb3_offline.common.atomic import atomic_write
from sb3_offline.common.losses import ACTOR_STATS, CRITIC_STATS
from sb3_offline.common.offline_algorithm import DEFAULT_OFFLINE_LOG_INTERVAL, OfflineAlgorithm
from sb3_offline.common.progress import ProgressLog
from sb3_offline.datasets import OfflineDataset, as_dataset
from sb3_offline.multi.evaluation import BatchedEvaluator, EnvSource
from sb3_offline.multi.group import LearnerGroup, default_chunk_size
from sb3_offline.multi.shared import generator_from_global, update_algorithm
from sb3_offline.td3bc import TD3BC
from sb3_offline.td4bc import TD4BC

#: version of the checkpoint layout written by :func:`train_many`
CHECKPOINT_VERSION = 1


class TrainManyResult(NamedTuple):
    """What :func:`train_many` returns.

    :param models: the K trained models, ordinary ``TD3BC`` / ``TD4BC`` instances (run k: ``seeds[k]``)
    :param logs: per run, the training statistics averaged over every ``log_interval`` steps:
        ``{"step": [...], "critic_loss": [...], "q_mean": [...], "actor_loss": [...], "rl_loss": [...],
        "bc_loss": [...], "q_pi_mean": [...] (E_pi Q), "lambda": [...]}``
    :param evaluations: per run, ``{"steps": [...], "mean_return": [...], "std_return": [...],
        "returns": [[...]], "lengths": [[...]]}`` plus ``"d4rl_score"`` when the dataset has reference
        returns; empty lists without ``eval_env``
    :param stop_steps: per run, the gradient step at which it stopped early, or None
    """

    models: list[OfflineAlgorithm]
    logs: list[dict[str, list[float]]]
    evaluations: list[dict[str, list[Any]]]
    stop_steps: list[int | None]


def _per_run(name: str, value: Any, k: int) -> list[Any]:
    """``value`` broadcast to K runs, or checked to be a list of K values."""
    if isinstance(value, list | tuple | np.ndarray):
        values = list(value)
        if len(values) != k:
            raise ValueError(f"{name} has {len(values)} values for {k} seeds; give one per seed or a scalar")
        return values
    return [value] * k


def _reference(dataset: OfflineDataset) -> tuple[float, float] | None:
    meta = getattr(dataset, "metadata", None) or {}
    if "ref_min_score" in meta and "ref_max_score" in meta and meta["ref_min_score"] != meta["ref_max_score"]:
        return float(meta["ref_min_score"]), float(meta["ref_max_score"])
    return None


def _config(
    algo_class: type, seeds: Sequence[int], models: Sequence[OfflineAlgorithm], data: OfflineDataset | None
) -> dict[str, Any]:
    """What a checkpoint must agree on to be resumed by this call (``dataset``: the transitions' sha256, so a
    regenerated dataset resumes only when it holds the same transitions; hashed only when ``data`` is given,
    i.e. when the call checkpoints or resumes)."""
    first = models[0]
    config = {
        "algo": algo_class.__name__,
        "seeds": [int(s) for s in seeds],
        "alpha": [float(m.alpha) for m in models],
        "learning_rate": [m.learning_rate if isinstance(m.learning_rate, float | int) else "schedule" for m in models],
        "batch_size": int(first.batch_size),
        "policy_delay": int(first.policy_delay),
        "n_rows": len(first.replay_buffer),
    }
    if data is not None:
        config["dataset"] = data.fingerprint()
    return config


def _stopped_state(model: OfflineAlgorithm) -> dict[str, Any]:
    return {
        "policy": {name: t.detach().clone() for name, t in model.policy.state_dict().items()},
        "actor_optimizer": model.actor.optimizer.state_dict(),
        "critic_optimizer": model.critic.optimizer.state_dict(),
        "n_updates": int(model._n_updates),
        "num_timesteps": int(model.num_timesteps),
    }


def _restore_stopped(model: OfflineAlgorithm, state: dict[str, Any]) -> None:
    model.policy.load_state_dict(state["policy"])
    model.actor.optimizer.load_state_dict(state["actor_optimizer"])
    model.critic.optimizer.load_state_dict(state["critic_optimizer"])
    model._n_updates = int(state["n_updates"])
    model.num_timesteps = int(state["num_timesteps"])


class _Progress:
    """A tqdm bar on a terminal, :class:`ProgressLog` lines otherwise."""

    def __init__(self, total: int, initial: int, desc: str, interval_s: float | None = None) -> None:
        self.bar = None
        self.log = None
        if sys.stderr.isatty():
            self.bar = tqdm(total=total, initial=initial, desc=desc, unit="step")
        else:
            kwargs = {} if interval_s is None else {"interval_s": interval_s}
            self.log = ProgressLog(total=total - initial, desc=desc, unit="steps", **kwargs)

    def update(self) -> None:
        (self.bar or self.log).update(1)

    def close(self) -> None:
        (self.bar or self.log).close()


def train_many(
    algo_class: type[TD3BC] | type[TD4BC],
    dataset: Any,
    seeds: Sequence[int],
    total_timesteps: int,
    *,
    alpha: float | Sequence[float] | None = None,
    learning_rate: float | Callable[[float], float] | Sequence[float | Callable[[float], float]] | None = None,
    eval_env: EnvSource | None = None,
    eval_freq: int = 5000,
    n_eval_episodes: int = 10,
    eval_seed: int = 0,
    patience: int | None = None,
    min_evals: int = 0,
    best_model_save_path: str | os.PathLike[str] | None = None,
    on_eval: Callable[[int, list[dict[str, list[Any]]]], bool | None] | None = None,
    checkpoint_freq: int = 0,
    checkpoint_path: str | os.PathLike[str] | None = None,
    resume_from: str | os.PathLike[str] | None = None,
    log_interval: int = DEFAULT_OFFLINE_LOG_INTERVAL,
    progress_bar: bool = False,
    progress_desc: str | None = None,
    progress_interval_s: float | None = None,
    compile_train: bool = False,
    compile_kwargs: dict[str, Any] | None = None,
    chunk_size: int | None = None,
    **hyperparams: Any,
) -> TrainManyResult:
    """Trains K = ``len(seeds)`` independent offline runs on one dataset as one batched graph.

    Run ``k`` is the single run ``algo_class.load_dataset(dataset, seed=seeds[k], alpha=alpha[k],
    learning_rate=learning_rate[k], **hyperparams).learn_offline(total_timesteps)``: same initial weights, same
    mini-batch indices and target noise, its own Adam state and target networks (equal up to float rounding,
    see ``docs/many_seeds.md``).

    :param algo_class: ``TD3BC`` or ``TD4BC``
    :param dataset: anything ``load_dataset`` accepts (read once, shared by all runs)
    :param seeds: one seed per run (K >= 1)
    :param total_timesteps: gradient steps per run (the name of SB3's ``learn`` and of ``learn_offline``)
    :param alpha: per-run ``alpha`` (list of K) or one value for all; None: the class default
    :param learning_rate: per-run learning rate or schedule (list of K) or one for all; None: the class default
    :param eval_env: env id, env factory, or list / ``DummyVecEnv`` of K x ``n_eval_episodes`` envs; evaluated
        every ``eval_freq`` steps, deterministic policies, all runs in lockstep
    :param eval_freq: gradient steps between evaluations
    :param n_eval_episodes: episodes per run and evaluation
    :param eval_seed: episode ``j`` of every run and evaluation starts from ``reset(seed=eval_seed + j)``
    :param patience: stop a run after this many evaluations without a new best mean return (SB3's
        ``StopTrainingOnNoModelImprovement(max_no_improvement_evals=patience, min_evals=min_evals)``); None: never
    :param min_evals: evaluations before ``patience`` counts
    :param best_model_save_path: folder; run k's best model goes to ``<folder>/run_<k>/best_model.zip``
    :param on_eval: ``on_eval(step, evaluations)`` after every evaluation; returning False stops all runs
        (e.g. an Optuna pruner)
    :param checkpoint_freq: gradient steps between checkpoints of the whole batch (0: none)
    :param checkpoint_path: folder of the checkpoints ``batch_<step>_steps.pt``
    :param resume_from: a checkpoint file to continue from (same algorithm, seeds, alpha, learning rates, data);
        the result equals the uninterrupted run's
    :param log_interval: gradient steps between two entries of the training logs (0: one entry at the end)
    :param progress_bar: a bar over gradient steps (plain log lines when stderr is not a terminal)
    :param progress_desc: the bar's / lines' name (default ``train_many <algorithm> x<K>``)
    :param progress_interval_s: seconds between two plain log lines (default: ``ProgressLog``'s)
    :param compile_train: run the stacked networks through ``torch.compile`` (and build the models with it)
    :param compile_kwargs: arguments for ``torch.compile``
    :param chunk_size: most runs per stacked graph; the chunks are stepped one after the other and give the
        same results. None: all runs on accelerators, on a CPU as many as keep the critics' stacked activation
        tensor (runs x n_critics x batch x widest layer) within about half a core's L2 cache (2 runs with twin
        critics, 256-wide layers and batch 256)
    :param hyperparams: any other ``load_dataset`` argument, shared by all runs (``batch_size``,
        ``policy_delay``, ``policy_kwargs``, ``target_policy``, ``action_mask_fn``, ``device``, ``env``, ...)
    :return: a :class:`TrainManyResult`
    """
    update_algorithm(algo_class)  # TD3BC, TD4BC or a subclass keeping their update, else TypeError
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("train_many needs at least one seed")
    if total_timesteps < 0:
        raise ValueError(f"total_timesteps must be >= 0, got {total_timesteps}")
    if "seed" in hyperparams:
        raise ValueError("give the seeds as `seeds`, not `seed`")
    if checkpoint_freq and checkpoint_path is None:
        raise ValueError("checkpoint_freq needs a checkpoint_path (a folder)")
    k = len(seeds)
    alphas = _per_run("alpha", alpha, k)
    rates = _per_run("learning_rate", learning_rate, k)
    data = as_dataset(dataset)  # read / generated once for all runs

    models: list[OfflineAlgorithm] = []
    generators = []
    for seed, run_alpha, rate in zip(seeds, alphas, rates):
        kwargs = dict(hyperparams)
        if run_alpha is not None:
            kwargs["alpha"] = float(run_alpha)
        if rate is not None:
            kwargs["learning_rate"] = rate
        model = algo_class.load_dataset(
            data, seed=seed, compile_train=compile_train, compile_kwargs=compile_kwargs, **kwargs
        )
        models.append(model)
        # the RNG state this model leaves: what its own learn_offline would draw its batches from
        generators.append(generator_from_global(model.device))
    chunk = default_chunk_size(models) if chunk_size is None else int(chunk_size)
    learner = LearnerGroup(models, generators, chunk, compile_train=compile_train, compile_kwargs=compile_kwargs)
    config = _config(algo_class, seeds, models, data if checkpoint_freq or resume_from is not None else None)

    logs: list[dict[str, list[float]]] = [{"step": [], **{n: [] for n in CRITIC_STATS + ACTOR_STATS}} for _ in seeds]
    evaluations: list[dict[str, list[Any]]] = [
        {"steps": [], "mean_return": [], "std_return": [], "returns": [], "lengths": []} for _ in seeds
    ]
    best = [-np.inf] * k
    no_improvement = [0] * k
    n_evals = 0
    stop_steps: list[int | None] = [None] * k
    stopped_states: dict[int, dict[str, Any]] = {}
    step = 0

    if resume_from is not None:
        ckpt = th.load(resume_from, map_location=learner.device, weights_only=True)
        if ckpt.get("version") != CHECKPOINT_VERSION:
            raise ValueError(f"{resume_from}: checkpoint version {ckpt.get('version')}, expected {CHECKPOINT_VERSION}")
        for key, value in config.items():
            if key not in ckpt["config"]:  # written before the key was recorded (the dataset's, 2026-12-23)
                warnings.warn(
                    f"{resume_from}: the checkpoint does not record {key!r}; resuming without checking it", stacklevel=2
                )
            elif ckpt["config"][key] != value:
                raise ValueError(f"{resume_from}: checkpoint {key}={ckpt['config'][key]!r}, this call {value!r}")
        learner.load_state_dict(ckpt["learner"])
        step = int(ckpt["step"])
        logs, evaluations = ckpt["logs"], ckpt["evaluations"]
        best, no_improvement, n_evals = list(ckpt["best"]), list(ckpt["no_improvement"]), int(ckpt["n_evals"])
        stop_steps = list(ckpt["stop_steps"])
        stopped_states = {int(run): state for run, state in ckpt["stopped"].items()}
        for run, state in stopped_states.items():
            _restore_stopped(models[run], state)

    evaluator = None
    if eval_env is not None:
        reference = _reference(models[0]._dataset) if models[0]._dataset is not None else None
        evaluator = BatchedEvaluator(eval_env, k, n_eval_episodes, models[0], seed=eval_seed, reference=reference)

    def record_logs() -> None:
        for run, values in learner.pop_stats().items():
            logs[run]["step"].append(step)
            for name in CRITIC_STATS + ACTOR_STATS:
                logs[run][name].append(values.get(name, float("nan")))

    def stop(runs: list[int]) -> None:
        learner.write_back(runs, num_timesteps=step)
        for run in runs:
            stop_steps[run] = step
            stopped_states[run] = _stopped_state(models[run])
        learner.drop(runs)

    def save_checkpoint() -> None:
        target = Path(checkpoint_path) / f"batch_{step}_steps.pt"
        state = {
            "version": CHECKPOINT_VERSION,
            "config": config,
            "step": step,
            "learner": learner.state_dict(),
            "logs": logs,
            "evaluations": evaluations,
            "best": best,
            "no_improvement": no_improvement,
            "n_evals": n_evals,
            "stop_steps": stop_steps,
            "stopped": stopped_states,
            # when it was written (a file's time is its checkout's once the checkpoint travels in a repository)
            "saved_utc": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        }
        with atomic_write(target) as tmp:
            th.save(state, tmp)

    desc = progress_desc or f"train_many {algo_class.__name__} x{k}"
    progress = _Progress(total_timesteps, step, desc, progress_interval_s) if progress_bar else None
    try:
        while step < total_timesteps and learner.n_active:
            learner.train_step(progress_remaining=1.0 - step / total_timesteps)
            step += 1
            if progress is not None:
                progress.update()
            if log_interval and step % log_interval == 0:
                record_logs()
            if evaluator is not None and eval_freq > 0 and step % eval_freq == 0:
                n_evals += 1
                results = evaluator.evaluate(learner.actor_outputs, learner.active)
                to_stop = []
                for run, record in results.items():
                    evaluations[run]["steps"].append(step)
                    for name, value in record.items():
                        evaluations[run].setdefault(name, []).append(value)
                    if record["mean_return"] > best[run]:
                        best[run] = record["mean_return"]
                        no_improvement[run] = 0
                        if best_model_save_path is not None:
                            learner.write_back([run], num_timesteps=step)
                            folder = Path(best_model_save_path) / f"run_{run}"
                            folder.mkdir(parents=True, exist_ok=True)
                            models[run].save(folder / "best_model")
                    elif n_evals > min_evals:
                        no_improvement[run] += 1
                    if patience is not None and n_evals > min_evals and no_improvement[run] > patience:
                        to_stop.append(run)
                if on_eval is not None and on_eval(step, evaluations) is False:
                    to_stop = list(learner.active)
                if to_stop:
                    stop(to_stop)
            if checkpoint_freq and step % checkpoint_freq == 0:
                save_checkpoint()
    finally:
        if progress is not None:
            progress.close()
        if evaluator is not None:
            evaluator.close()
    if learner.has_stats:
        record_logs()
    learner.write_back(num_timesteps=step)
    for model in models:
        model._current_progress_remaining = 1.0 - model.num_timesteps / max(total_timesteps, 1)
    return TrainManyResult(models, logs, evaluations, stop_steps)


__all__ = ["TrainManyResult", "train_many"]
