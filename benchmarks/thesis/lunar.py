"""Tables 6.1-6.3: TD4-BC on LunarLander-v3 and TD3-BC on its continuous version, offline, over seeds.

A run trains ``protocol.lunar_steps`` gradient steps and is evaluated every ``protocol.eval_freq`` steps
(``n_eval_episodes`` greedy episodes); its score is the mean D4RL score of its last ``final_evals``
evaluations (thesis §6.1). Datasets come from the registry (the thesis-matched
``lunarlander-<variant>-<quality>-thesis-v0``, or any id / file given with ``--dataset``).
"""

from __future__ import annotations

import contextlib
import functools
import shutil
import time
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_offline import TD3BC, TD4BC, as_dataset
from sb3_offline.common.progress import ProgressLog, format_duration
from sb3_offline.datasets import OfflineDataset, load_registered
from sb3_offline.datasets.registry import dataset_path
from sb3_offline_lunarlander import ENV_ID, dataset_id

from . import engine
from .protocols import Protocol
from .store import LOGGER, ResultStore, read_state, safe_name
from .tables import LunarRun, lunar_runs, selected

ALGOS = {"TD4BC": TD4BC, "TD3BC": TD3BC}

#: minutes to generate a variant's datasets on a bare machine: collection only, from the shipped behaviour agents
#: (3 x 10^6 transitions and the thesis-matched medium's calibration; 2026-12-23, one core)
GENERATION_MINUTES = "15-20"


def batched_trainer() -> Any:
    """``sb3_offline.train_many`` (K seeds in one batch, issue 11) when the installed library has it, else
    None. The one place that decides between batched and sequential seeds."""
    try:
        from sb3_offline import train_many  # optional: newer library versions only
    except ImportError:
        return None
    return train_many


def default_dataset_id(variant: str, quality: str) -> str:
    """The thesis-matched registry id ``lunarlander-<variant>-<quality>-thesis-v0``: its behaviour D4RL score is
    within 5 points of the thesis's Tables 5.4 / 5.5 (``docs/datasets.md``)."""
    return dataset_id(variant, quality, thesis=True)


@functools.lru_cache(maxsize=6)
def _load_dataset(source: str, quick: bool) -> OfflineDataset:
    if Path(source).suffix and Path(source).exists():
        return as_dataset(source)
    if not quick and not dataset_path(source, quick=False).exists():
        LOGGER.warning(
            "dataset %s is not in the cache (%s): generating it now with the thesis's recipe (the shipped "
            "behaviour agents collect 3 x 10^6 transitions, and the thesis-matched medium): about %s min per "
            "variant on one core; see benchmarks/lunarlander/README.md",
            source,
            dataset_path(source, quick=False),
            GENERATION_MINUTES,
        )
    return load_registered(source, quick=quick)


def dataset_source(run: LunarRun, overrides: dict[str, str]) -> str:
    """The dataset id or path of a run; ``overrides`` maps ``"<variant>-<quality>"`` to an id/file."""
    return overrides.get(f"{run.variant}-{run.quality}", default_dataset_id(run.variant, run.quality))


def lunar_dataset(run: LunarRun, protocol: Protocol, overrides: dict[str, str]) -> tuple[str, OfflineDataset]:
    """``(dataset id or path, dataset)`` of a run (:func:`dataset_source`)."""
    source = dataset_source(run, overrides)
    return source, _load_dataset(source, protocol.lunar_quick_data)


def eval_seed(seed: int, step: int) -> int:
    """Env seed of the evaluation of run ``seed`` at ``step``: the same episodes after a resume."""
    return zlib.crc32(f"{seed}:{step}".encode()) & 0x7FFFFFFF


def eval_env_kwargs(run: LunarRun, protocol: Protocol) -> dict[str, Any]:
    """``gym.make`` arguments of the evaluation env."""
    kwargs: dict[str, Any] = {"continuous": run.variant == "continuous"}
    if protocol.eval_max_episode_steps is not None:
        kwargs["max_episode_steps"] = protocol.eval_max_episode_steps
    return kwargs


def make_evaluator(run: LunarRun, dataset: OfflineDataset, protocol: Protocol, seed: int):
    """``evaluate(model, step) -> {return_mean, return_std, d4rl}`` on ``n_eval_episodes`` greedy episodes."""
    venv = make_vec_env(ENV_ID, n_envs=1, seed=seed, env_kwargs=eval_env_kwargs(run, protocol))

    def evaluate(model: Any, step: int) -> dict[str, float]:
        venv.seed(eval_seed(seed, step))
        returns, _ = evaluate_policy(
            model, venv, n_eval_episodes=protocol.n_eval_episodes, deterministic=True, return_episode_rewards=True
        )
        returns = np.asarray(returns, dtype=float)
        return {
            "return_mean": float(returns.mean()),
            "return_std": float(returns.std()),
            "d4rl": float(np.mean(dataset.normalized_score(returns))),
        }

    return evaluate


def run_score(evals: list[dict[str, float]], final_evals: int) -> dict[str, float]:
    """The thesis's score of one run: mean D4RL score (and return) of its last ``final_evals`` evaluations."""
    last = evals[-final_evals:]
    if not last:
        return {"d4rl": float("nan"), "return": float("nan"), "n_evals": 0}
    return {
        "d4rl": float(np.mean([e["d4rl"] for e in last])),
        "return": float(np.mean([e["return_mean"] for e in last])),
        "n_evals": len(last),
    }


def _row(
    table: str,
    run: LunarRun,
    seed: int,
    source: str,
    dataset: OfflineDataset,
    protocol: Protocol,
    evals: list,
    train: list,
    extra: dict,
) -> dict[str, Any]:
    meta = dataset.metadata
    return {
        "table": table,
        "kind": "lunar",
        "run_id": run.run_id,
        "seed": int(seed),
        "config": {"algo": run.algo, "variant": run.variant, "quality": run.quality, **run.hyperparams},
        "dataset": {
            "source": source,
            "transitions": len(dataset),
            "sha256": dataset.fingerprint(),  # which transitions exactly (the datasets are regenerated per machine)
            "behavior_d4rl": meta.get("d4rl_score"),
            "ref_min_score": meta.get("ref_min_score"),
            "ref_max_score": meta.get("ref_max_score"),
        },
        "sizes": {
            "gradient_steps": protocol.lunar_steps,
            "eval_freq": protocol.eval_freq,
            "n_eval_episodes": protocol.n_eval_episodes,
            "eval_max_episode_steps": protocol.eval_max_episode_steps,
            "final_evals": protocol.final_evals,
            "net_arch": list(protocol.net_arch),
            "batch_size": protocol.batch_size,
        },
        "metrics": run_score(evals, protocol.final_evals),
        "curves": {"eval": evals, "train": train},
        **extra,
    }


def run_one_seed(
    store: ResultStore, table: str, run: LunarRun, seed: int, protocol: Protocol, overrides: dict, device: str
) -> bool:
    """Trains (or resumes) one seed of ``run`` and appends its row; False when another process holds it."""
    source, dataset = lunar_dataset(run, protocol, overrides)
    cls = ALGOS[run.algo]
    with store.claim(run.run_id, seed) as mine:
        if not mine:
            LOGGER.info("%s seed %d is being run by another process: skipped", run.run_id, seed)
            return False
        t0 = time.perf_counter()
        model, state = engine.train_resumable(
            store.checkpoint_dir(run.run_id, seed),
            run.run_id,
            seed,
            protocol.lunar_steps,
            build=lambda: cls.load_dataset(
                dataset,
                seed=seed,
                device=device,
                batch_size=protocol.batch_size,
                policy_kwargs=protocol.policy_kwargs,
                **run.hyperparams,
            ),
            load=lambda path: cls.load(path, dataset=dataset, device=device),
            checkpoint_freq=protocol.checkpoint_freq,
            log_freq=protocol.log_freq,
            evaluate=make_evaluator(run, dataset, protocol, seed),
            eval_freq=protocol.eval_freq,
        )
        extra = {
            "resumed_from_step": state["resumed_from"],
            "train_seconds": round(state["train_seconds"], 2),
            "wall_seconds": round(time.perf_counter() - t0, 2),
            "batched": False,
        }
        store.append(_row(table, run, seed, source, dataset, protocol, state["evals"], state["train"], extra))
        engine.keep_final_only(store.checkpoint_dir(run.run_id, seed))
    return True


def _curves_from_batched(evaluation: dict[str, list], log: dict[str, list], dataset: OfflineDataset) -> tuple:
    """Evaluation and training curves of one member of a ``train_many`` batch, in the rows' format.

    :param evaluation: the member's ``TrainManyResult.evaluations`` entry (``steps``, ``mean_return``, ...)
    :param log: the member's ``TrainManyResult.logs`` entry (``step``, ``critic_loss``, ``q_pi_mean``, ...)
    :param dataset: gives the D4RL reference scores
    """
    steps, means = evaluation["steps"], evaluation["mean_return"]
    stds = evaluation.get("std_return", [0.0] * len(steps))
    evals = [
        {"step": int(s), "return_mean": float(m), "return_std": float(sd), "d4rl": float(dataset.normalized_score(m))}
        for s, m, sd in zip(steps, means, stds, strict=True)
    ]
    train = [
        {"step": int(s), **{k: float(log[k][i]) for k in engine.TRAIN_KEYS if k in log and i < len(log[k])}}
        for i, s in enumerate(log.get("step", []))
    ]
    if not evals:
        raise KeyError("no evaluation curve in the batched result")
    return evals, train


class EvalLog:
    """``train_many``'s ``on_eval``: one log line per evaluation of a batch (step, D4RL score of every seed,
    their running final-``final_evals`` mean, rate and ETA), so that a run of hours shows in its log file.

    :param label: the batch's name in the lines
    :param dataset: gives the D4RL reference scores
    :param total_steps: gradient steps of the whole run
    :param final_evals: evaluations averaged by the run's score
    :param start_step: the step the batch (re)started from
    :param checkpoints: the batch's checkpoint folder: after each evaluation, every checkpoint but the newest is
        removed (one is ~17 MB with 5 seeds of 256-256 nets; a 10^6-step batch writes 20)
    :param clock: time source in seconds (tests)
    """

    def __init__(
        self,
        label: str,
        dataset: OfflineDataset,
        total_steps: int,
        final_evals: int,
        start_step: int = 0,
        checkpoints: Path | None = None,
        clock: Any = time.monotonic,
    ) -> None:
        self.label, self.dataset, self.total, self.final_evals = label, dataset, int(total_steps), int(final_evals)
        self.start_step, self.checkpoints, self.clock, self.t0 = int(start_step), checkpoints, clock, clock()

    def line(self, step: int, evaluations: list[dict[str, list]]) -> str:
        """The line for the evaluation at ``step`` (``evaluations``: ``train_many``'s per-run records)."""
        last = [float(self.dataset.normalized_score(ev["mean_return"][-1])) for ev in evaluations]
        final = [
            float(np.mean(self.dataset.normalized_score(np.asarray(ev["mean_return"][-self.final_evals :]))))
            for ev in evaluations
        ]
        elapsed = self.clock() - self.t0
        done = step - self.start_step
        eta = elapsed / done * (self.total - step) if done > 0 else float("inf")
        return (
            f"{self.label}: step {step}/{self.total}, D4RL now {' '.join(f'{v:.1f}' for v in last)} "
            f"(mean {np.mean(last):.1f}), mean of the last {self.final_evals} so far {np.mean(final):.1f} "
            f"+- {np.std(final):.1f}; {done / max(elapsed, 1e-9):.1f} steps/s, ETA {format_duration(eta)}"
        )

    def __call__(self, step: int, evaluations: list[dict[str, list]]) -> None:
        LOGGER.info("%s", self.line(step, evaluations))
        if self.checkpoints is not None:
            newest, _ = latest_batch_checkpoint(self.checkpoints)
            for old in self.checkpoints.glob("batch_*_steps.pt"):
                if old != newest:
                    old.unlink(missing_ok=True)


def batch_dir(store: ResultStore, run: LunarRun, seeds: list[int]) -> Path:
    """Checkpoint folder of one ``train_many`` batch (``batch_<step>_steps.pt``).

    :param store: the results
    :param run: the configuration
    :param seeds: the batch's seeds
    """
    return store.folder / "checkpoints" / safe_name(run.run_id) / f"batch-{'-'.join(map(str, seeds))}"


def latest_batch_checkpoint(folder: Path) -> tuple[Path | None, int]:
    """``(path, step)`` of the newest ``batch_<step>_steps.pt`` in ``folder``; ``(None, 0)`` when there is none."""
    found = []
    for path in folder.glob("batch_*_steps.pt"):
        try:
            found.append((int(path.name.split("_")[1]), path))
        except ValueError:
            continue
    if not found:
        return None, 0
    step, path = max(found)
    return path, step


def run_batched(
    store: ResultStore, table: str, run: LunarRun, seeds: list[int], protocol: Protocol, overrides: dict, device: str
) -> bool:
    """All ``seeds`` of ``run`` in one ``train_many`` batch, checkpointed every ``protocol.checkpoint_freq`` steps
    and resumed from its last checkpoint; False (nothing written) when another process holds one of the seeds
    or the batched trainer does not take these arguments, so that the caller runs the seeds one by one.

    Evaluation as ``train_many`` does it: the K runs in lockstep, episode ``j`` of every evaluation from
    ``reset(seed=j)`` (the same start states for all runs and evaluations).
    """
    trainer = batched_trainer()
    source, dataset = lunar_dataset(run, protocol, overrides)
    folder = batch_dir(store, run, seeds)
    with contextlib.ExitStack() as stack:
        if not all(stack.enter_context(store.claim(run.run_id, s)) for s in seeds):
            LOGGER.info("%s: a seed of %s is being run by another process", run.run_id, seeds)
            return False
        folder.mkdir(parents=True, exist_ok=True)
        resume, resumed_step = latest_batch_checkpoint(folder)
        if resume is not None:
            LOGGER.info(
                "%s seeds %s: resuming the batch from its checkpoint at step %d", run.run_id, seeds, resumed_step
            )
        t0 = time.perf_counter()
        try:
            result = trainer(
                ALGOS[run.algo],
                dataset,
                seeds,
                protocol.lunar_steps,
                eval_env=functools.partial(gym.make, ENV_ID, **eval_env_kwargs(run, protocol)),
                eval_freq=protocol.eval_freq,
                n_eval_episodes=protocol.n_eval_episodes,
                eval_seed=0,
                checkpoint_freq=protocol.checkpoint_freq,
                checkpoint_path=folder,
                resume_from=resume,
                log_interval=protocol.log_freq,
                on_eval=EvalLog(
                    f"{run.run_id} seeds {seeds}",
                    dataset,
                    protocol.lunar_steps,
                    protocol.final_evals,
                    resumed_step,
                    checkpoints=folder,
                ),
                batch_size=protocol.batch_size,
                policy_kwargs=protocol.policy_kwargs,
                device=device,
                **run.hyperparams,
            )
            curves = [
                _curves_from_batched(ev, log, dataset) for ev, log in zip(result.evaluations, result.logs, strict=True)
            ]
        except (TypeError, KeyError, AttributeError) as exc:  # another train_many than this runner knows
            LOGGER.warning("train_many did not run %s as expected (%s): running its seeds one by one", run.run_id, exc)
            return False
        wall = time.perf_counter() - t0
        for seed, model, (evals, train) in zip(seeds, result.models, curves, strict=True):
            engine.save_model(model, store.checkpoint_dir(run.run_id, seed) / "final.zip")
            extra = {
                "resumed_from_step": resumed_step,
                "train_seconds": round(wall / len(seeds), 2),
                "wall_seconds": round(wall, 2),
                "batched": True,
                "batch_seeds": list(seeds),
                "eval_seeds": f"reset(seed=j) for episode j < {protocol.n_eval_episodes}, at every evaluation",
            }
            store.append(_row(table, run, seed, source, dataset, protocol, evals, train, extra))
        shutil.rmtree(folder, ignore_errors=True)
    return True


def warn_other_data(
    store: ResultStore, runs: Sequence[LunarRun], protocol: Protocol, overrides: dict[str, str]
) -> list[str]:
    """Warns, per config, about finished rows trained on other transitions than the dataset the config uses now
    (their ``dataset.sha256`` differs: the data were regenerated). Such rows still count as done, so a rerun
    skips them; the warning says so and where they are. Only datasets already on disk are read (no generation
    for a check); rows from before the sha256 was recorded cannot be checked. Returns the warnings.
    """
    recorded: dict[str, set[str]] = {}
    for row in store.rows():
        sha = (row.get("dataset") or {}).get("sha256")
        if sha:
            recorded.setdefault(row["run_id"], set()).add(sha)
    messages = []
    for run in runs:
        if run.run_id not in recorded:
            continue
        source = dataset_source(run, overrides)
        on_disk = Path(source).exists() or dataset_path(source, quick=protocol.lunar_quick_data).exists()
        if not on_disk:
            continue
        current = _load_dataset(source, protocol.lunar_quick_data).fingerprint()
        other = sorted(recorded[run.run_id] - {current})
        if other:
            messages.append(
                f"{run.run_id}: rows in {store.rows_path} were trained on other transitions (dataset sha256 "
                f"{', '.join(o[:12] for o in other)}) than {source} now holds ({current[:12]}): they count as done; "
                "move them out of the rows file to train them again on the current data"
            )
    for message in messages:
        LOGGER.warning("%s", message)
    return messages


def table_units(
    store: ResultStore, table: str, protocol: Protocol, seeds: tuple[int, ...], only: Sequence[str] | None = None
) -> list[tuple[LunarRun, list[int]]]:
    """``(config, seeds without a row)`` of every config of a LunarLander table that still lacks rows (of the
    configs whose run id matches a pattern of ``only``, when given): the units of work, one batch each."""
    done = store.done()
    runs = [run for run in lunar_runs(table, protocol.lunar_learning_rates) if selected(run.run_id, only)]
    todo = [(run, [s for s in seeds if (run.run_id, s) not in done]) for run in runs]
    return [(run, s) for run, s in todo if s]


def run_unit(
    store: ResultStore,
    table: str,
    run: LunarRun,
    seeds: Sequence[int],
    protocol: Protocol,
    overrides: dict[str, str],
    device: str,
) -> int:
    """Trains the ``seeds`` of ``run`` (one ``train_many`` batch when they are more than one and none has a
    single-run checkpoint, else one by one) and appends their rows; returns how many seeds ran here."""
    seeds = list(seeds)
    fresh = all(read_state(store.checkpoint_dir(run.run_id, s)) is None for s in seeds)
    if batched_trainer() is not None and fresh and len(seeds) > 1:
        if run_batched(store, table, run, seeds, protocol, overrides, device):
            return len(seeds)
    return sum(run_one_seed(store, table, run, seed, protocol, overrides, device) for seed in seeds)


def run_table(
    store: ResultStore,
    table: str,
    protocol: Protocol,
    seeds: tuple[int, ...],
    overrides: dict[str, str] | None = None,
    device: str = "cpu",
    max_runs: int | None = None,
    only: Sequence[str] | None = None,
) -> int:
    """Runs every (config, seed) of a LunarLander table that has no row yet (of the configs whose run id matches
    a pattern of ``only``, when given: :func:`~benchmarks.thesis.tables.selected`); returns how many were run."""
    overrides = overrides or {}
    runs = [run for run in lunar_runs(table, protocol.lunar_learning_rates) if selected(run.run_id, only)]
    warn_other_data(store, runs, protocol, overrides)
    todo = table_units(store, table, protocol, seeds, only)
    n_units = sum(len(s) for _, s in todo)
    if max_runs is not None:
        n_units = min(n_units, max_runs)
    LOGGER.info("Table %s (%s): %d (config, seed) runs to do", table, protocol.name, n_units)
    ran = 0
    with ProgressLog(total=n_units, desc=f"Table {table} ({protocol.name})", unit="runs") as progress:
        for run, run_seeds in todo:
            if max_runs is not None and ran >= max_runs:
                break
            if max_runs is not None:
                run_seeds = run_seeds[: max_runs - ran]
            done_here = run_unit(store, table, run, run_seeds, protocol, overrides, device)
            ran += done_here
            progress.update(len(run_seeds))
    return ran
