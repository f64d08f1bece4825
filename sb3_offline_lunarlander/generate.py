"""Collect the LunarLander random / medium / expert datasets (thesis §5.1.3, Tables 5.4-5.5) and their summary.

Each dataset is collected by :mod:`.collection` (the frozen behaviour agent with its training-time exploration,
or uniform random actions). D4RL reference scores: random = mean return of the random dataset's episodes,
expert = mean return of the expert dataset's episodes.

The *thesis-matched* medium dataset (:func:`make_thesis_medium`) is collected by the same medium agent with the
exploration of :data:`.collection.THESIS_MEDIUM_EXPLORATION` or, where that is None (discrete), the one that
:func:`calibrate_exploration` finds for the agent, so that its behaviour D4RL score is that of the thesis's
Tables 5.4 / 5.5 (within :data:`THESIS_TOLERANCE`). Every dataset is collected into ``staging/`` first
(:func:`.collection.collect_member`, resumable and parallel) and then given its reference scores
(:func:`finalize`).
"""

from __future__ import annotations

import json
import time
import warnings
from pathlib import Path
from typing import Any

import torch as th

from sb3_offline.common.atomic import atomic_write_text
from sb3_offline.datasets.cache import verify_checksum, write_checksum
from sb3_offline.datasets.core import OfflineDataset, d4rl_score
from sb3_offline.datasets.io import load_npz

from .agents import (
    DEFAULT_MAX_TIMESTEPS,
    TRAIN_EPSILON,
    VARIANTS,
    agent_path,
    install_shipped_agents,
    train_behaviour_agents,
    training_record_path,
)
from .collection import (
    COLLECTION_ENVS,
    DEFAULT_N_TRANSITIONS,
    QUALITIES,
    SEED_OFFSETS,
    THESIS_MEDIUM_D4RL,
    THESIS_MEDIUM_EXPLORATION,
    _require,
    collect_member,
    collect_quality,
    dataset_id,
    member_id,
    staged_path,
)

#: how far (D4RL points) a thesis-matched dataset may be from the thesis's score
THESIS_TOLERANCE = 5.0
#: the calibration's search interval: between the training exploration and uniformly random actions
CALIBRATION_RANGE = (TRAIN_EPSILON, 1.0)
#: bisection steps of the calibration: the interval shrinks to 0.9 / 2^7 = 0.007. Near the target the D4RL
#: score falls by ~4 points per 0.01 of epsilon (the discrete agent of 2026-12-23), so 6 steps (0.014) left up to
#: ~3 points of resolution error on top of the noise below
CALIBRATION_STEPS = 7
#: bisection steps of a quick (smoke-test) dataset's calibration: its tiny agent is far from any target anyway
QUICK_CALIBRATION_STEPS = 2
#: transitions collected per calibration step: ~350 episodes of the medium agents, a standard error of ~1.5 D4RL
#: points. 50,000 (~85 episodes, ~3 points) put the discrete dataset of 2026-12-23 at 78.1, 5.9 from the thesis's
#: 72.2, after its last step had measured 71.2 (benchmarks/lunarlander/README.md)
CALIBRATION_TRANSITIONS = 200_000
#: seconds between two looks for the reference datasets (``make_thesis_medium(wait_for_references=...)``)
REFERENCE_POLL_SECONDS = 10.0


def _set_reference_scores(ds: OfflineDataset, ref_min: float, ref_max: float) -> None:
    ds.metadata["ref_min_score"] = float(ref_min)
    ds.metadata["ref_max_score"] = float(ref_max)
    ds.metadata["d4rl_score"] = float(d4rl_score(ds.metadata["behavior_score"], ref_min, ref_max))


def _summary_entry(ds: OfflineDataset, path: Path) -> dict[str, Any]:
    return {
        "path": str(path),
        "size": len(ds),
        "episodes": int(ds.n_episodes),
        "behavior_score": ds.metadata["behavior_score"],
        "behavior_score_std": ds.metadata["behavior_score_std"],
        "completed_episodes": ds.metadata["behavior_episodes"],
        "d4rl_score": ds.metadata["d4rl_score"],
        "collect_seconds": ds.metadata.get("collect_seconds"),
        "collect_epsilon": ds.metadata["epsilon"],
        "collect_action_noise": ds.metadata["action_noise"],
    }


def write_summary(path: Path, summary: dict[str, Any]) -> None:
    """Write a generation summary (scores, sizes, timings) as JSON, atomically.

    :param path: the JSON file
    :param summary: what to write
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(summary, indent=2))


def _record_path(out_dir: Path, variant: str) -> Path:
    return training_record_path(out_dir / "agents", variant)


def _training_record(
    variant: str,
    out_dir: Path,
    seed: int,
    quick: bool,
    verbose: int,
    retrain: bool,
    max_timesteps: int,
    max_train_seconds: float | None,
) -> dict[str, Any]:
    """The saved agents' training record; when the agents are missing, the shipped ones are copied (full size,
    their seed) or else they are trained; ``retrain`` trains them whatever is there."""
    agent_dir = out_dir / "agents"
    record_path = _record_path(out_dir, variant)
    have_agents = all(agent_path(agent_dir, variant, q).exists() for q in ("medium", "expert"))
    if not (have_agents and record_path.exists()) and not (retrain or quick):
        have_agents = install_shipped_agents(variant, agent_dir, seed)
    if have_agents and record_path.exists() and not retrain:
        return json.loads(record_path.read_text())
    record = train_behaviour_agents(
        variant, agent_dir, seed, max_timesteps, quick=quick, verbose=verbose, max_train_seconds=max_train_seconds
    )
    record["seed"] = seed
    write_summary(record_path, record)
    return record


def _reference_scores(out_dir: Path, variant: str) -> tuple[float, float]:
    """Mean returns of the random and expert datasets: the final files if there, else the staged ones."""
    scores = []
    for quality in ("random", "expert"):
        final = out_dir / f"{dataset_id(variant, quality)}.npz"
        path = final if verify_checksum(final) else staged_path(out_dir, variant, quality)
        _require(variant, [path])
        scores.append(float(load_npz(path).metadata["behavior_score"]))
    return scores[0], scores[1]


def finalize(variant: str, out_dir: str | Path, members: tuple[str, ...] = QUALITIES) -> dict[str, OfflineDataset]:
    """Give the staged ``members`` the reference scores of the random and expert datasets (D4RL score) and the
    agent's training record, save each under its id with its checksum, remove the staged files and write the
    summaries: ``lunarlander-<variant>-summary.json`` once the three qualities are final (they may be finalized
    in parts, e.g. random and expert first), ``lunarlander-<variant>-medium-thesis-summary.json`` for the
    thesis-matched medium.

    :param variant: "discrete" or "continuous"
    :param out_dir: the output folder
    :param members: the staged members to finalize
    """
    out_dir = Path(out_dir)
    _require(variant, [_record_path(out_dir, variant)] + [staged_path(out_dir, variant, m) for m in members])
    record = json.loads(_record_path(out_dir, variant).read_text())
    ref_min, ref_max = _reference_scores(out_dir, variant)
    datasets: dict[str, OfflineDataset] = {}
    for member in members:
        ds = load_npz(staged_path(out_dir, variant, member))
        if ds.metadata["quality"] != "random":
            ds.metadata["training"] = record[ds.metadata["quality"]]
        _set_reference_scores(ds, ref_min, ref_max)
        target = THESIS_MEDIUM_D4RL[variant]
        if member == "medium-thesis" and abs(ds.metadata["d4rl_score"] - target) > THESIS_TOLERANCE:
            warnings.warn(
                f"{member_id(variant, member)}: behaviour D4RL score {ds.metadata['d4rl_score']:.2f} is more than "
                f"{THESIS_TOLERANCE:g} from the thesis's {target:g} (exploration "
                f"{ds.metadata['collection']['exploration']:g})",
                UserWarning,
                stacklevel=2,
            )
        path = out_dir / f"{member_id(variant, member)}.npz"
        ds.save(path)
        write_checksum(path)
        datasets[member] = ds
    finals = {q: out_dir / f"{dataset_id(variant, q)}.npz" for q in QUALITIES}
    if all(verify_checksum(p) for p in finals.values()):  # the family is complete (maybe finalized in parts)
        family = {q: datasets[q] if q in datasets else load_npz(p) for q, p in finals.items()}
        summary = {"variant": variant, "seed": record.get("seed"), "training": record}
        summary["collections"] = {q: ds.metadata.get("collection") for q, ds in family.items()}
        summary["datasets"] = {q: _summary_entry(ds, finals[q]) for q, ds in family.items()}
        summary["n_transitions"] = summary["datasets"]["medium"]["size"]
        collect = sum(e["collect_seconds"] or 0.0 for e in summary["datasets"].values())
        train = float(record.get("train_seconds") or 0.0)
        # "total": training plus the collections one after the other (parallel collections take less wall clock)
        summary["seconds"] = {"training_recorded": train, "collection": collect, "total": train + collect}
        write_summary(out_dir / f"lunarlander-{variant}-summary.json", summary)
    if "medium-thesis" in datasets:
        ds = datasets["medium-thesis"]
        summary = {"variant": variant, "thesis_d4rl_score": THESIS_MEDIUM_D4RL[variant], "tolerance": THESIS_TOLERANCE}
        summary.update(
            collection=ds.metadata["collection"],
            dataset=_summary_entry(ds, out_dir / f"{ds.metadata['dataset_id']}.npz"),
        )
        write_summary(out_dir / f"lunarlander-{variant}-medium-thesis-summary.json", summary)
    for member in members:
        staged_path(out_dir, variant, member).unlink(missing_ok=True)
    return datasets


def make_datasets(
    variant: str,
    out_dir: str | Path,
    n_transitions: int = DEFAULT_N_TRANSITIONS,
    seed: int = 0,
    quick: bool = False,
    epsilon: float | None = None,
    n_envs: int = COLLECTION_ENVS,
    max_timesteps: int = DEFAULT_MAX_TIMESTEPS,
    progress_bar: bool = True,
    verbose: int = 1,
    retrain: bool = False,
    max_train_seconds: float | None = None,
) -> dict[str, OfflineDataset]:
    """Train (or reuse) the behaviour agents and write ``<out_dir>/lunarlander-<variant>-<quality>-v0.npz``.

    Returns the three datasets by quality, each with metadata ``behavior_score``, ``ref_min_score`` (random),
    ``ref_max_score`` (expert), ``d4rl_score`` and the agent's training record. A
    ``<out_dir>/lunarlander-<variant>-summary.json`` with timings is written too. Resumable: saved agents and
    datasets already collected into ``<out_dir>/staging/`` (:func:`collect_member`) are reused.

    :param variant: "discrete" or "continuous"
    :param out_dir: the output folder (the registry cache for the registry ids); agents in ``<out_dir>/agents``
    :param n_transitions: transitions per dataset
    :param seed: agent-training seed; collection seeds are offset from it (:data:`SEED_OFFSETS`)
    :param quick: shrink everything for smoke tests (at most 1000 training steps: the thresholds are then
        usually not reached and the metadata says so)
    :param epsilon: exploration while collecting medium/expert (epsilon-greedy for discrete, Gaussian
        action-noise std for continuous); None = the agent's training-time exploration (0.1), 0 = greedy
    :param n_envs: parallel envs while collecting
    :param max_timesteps: env-step budget of agent training
    :param progress_bar: show collection progress
    :param verbose: agent-training lines
    :param retrain: retrain the agents even if saved ones exist
    :param max_train_seconds: wall-clock budget of agent training
    """
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    threads = th.get_num_threads()
    if quick:  # tiny networks: extra threads only add overhead
        th.set_num_threads(1)
    try:
        out_dir = Path(out_dir)
        if quick:
            max_timesteps = min(max_timesteps, 1000)
        _training_record(variant, out_dir, seed, quick, verbose, retrain, max_timesteps, max_train_seconds)
        for quality in QUALITIES:
            collect_member(variant, quality, out_dir, n_transitions, seed, quick, epsilon, n_envs, progress_bar)
        return finalize(variant, out_dir, QUALITIES)
    finally:
        th.set_num_threads(threads)


def calibrate_exploration(
    variant: str,
    out_dir: str | Path,
    seed: int = 0,
    n_envs: int = COLLECTION_ENVS,
    n_transitions: int = CALIBRATION_TRANSITIONS,
    steps: int = CALIBRATION_STEPS,
) -> tuple[float, dict[str, Any]]:
    """The exploration with which the medium agent's behaviour D4RL score is the thesis's (Tables 5.4 / 5.5), by
    bisection over :data:`CALIBRATION_RANGE` (the return falls as exploration grows).

    Each step collects ``n_transitions`` with the medium agent and compares the mean return of their episodes to
    the thesis's score on the reference scores of the random and expert datasets in ``out_dir``.
    Returns ``(exploration, record)``; the record lists every step.

    :param variant: "discrete" or "continuous"
    :param out_dir: the folder of the default datasets (or their staged copies) and ``agents/``
    :param seed: the generation seed; step ``k`` collects with ``seed + SEED_OFFSETS["calibration"] + k``
    :param n_envs: parallel envs
    :param n_transitions: transitions per step
    :param steps: bisection steps
    """
    out_dir = Path(out_dir)
    ref_min, ref_max = _reference_scores(out_dir, variant)
    target = THESIS_MEDIUM_D4RL[variant]
    target_return = ref_min + target / 100.0 * (ref_max - ref_min)
    lo, hi = CALIBRATION_RANGE
    trials = []
    for k in range(steps):
        mid = 0.5 * (lo + hi)
        step_seed = seed + SEED_OFFSETS["calibration"] + k
        ds = collect_quality(variant, "medium", out_dir / "agents", n_transitions, step_seed, mid, n_envs, False, {})
        score = float(ds.metadata["behavior_score"])
        trials.append(
            {
                "exploration": mid,
                "behavior_score": score,
                "behavior_score_std": float(ds.metadata["behavior_score_std"]),
                "episodes": int(ds.metadata["behavior_episodes"]),
                "d4rl_score": float(d4rl_score(score, ref_min, ref_max)),
            }
        )
        lo, hi = (mid, hi) if score > target_return else (lo, mid)
    value = 0.5 * (lo + hi)
    record = {"target_d4rl": target, "target_return": target_return, "ref_min_score": ref_min}
    record.update(ref_max_score=ref_max, n_transitions=n_transitions, trials=trials, exploration=value)
    return value, record


def make_thesis_medium(
    variant: str,
    out_dir: str | Path,
    n_transitions: int = DEFAULT_N_TRANSITIONS,
    seed: int = 0,
    quick: bool = False,
    n_envs: int = COLLECTION_ENVS,
    progress_bar: bool = True,
    exploration: float | None = None,
    wait_for_references: float = 0.0,
) -> OfflineDataset:
    """Write ``<out_dir>/lunarlander-<variant>-medium-thesis-v0.npz``: the medium agent of :func:`make_datasets`
    collecting with the thesis-matched exploration (:data:`THESIS_MEDIUM_EXPLORATION`, or
    :func:`calibrate_exploration`'s where that is None; the calibration is stored in the metadata).

    Its D4RL score uses the reference scores of the default random and expert datasets in ``out_dir``; a
    warning says when it is more than :data:`THESIS_TOLERANCE` from the thesis's (expected with ``quick``).

    :param variant: "discrete" or "continuous"
    :param out_dir: the folder of the default datasets and their ``agents/``
    :param n_transitions: transitions
    :param seed: the seed of :func:`make_datasets`; collection uses ``seed + SEED_OFFSETS["medium-thesis"]``
    :param quick: mark the dataset as a quick (smoke-test) one
    :param n_envs: parallel envs while collecting
    :param progress_bar: show collection progress
    :param exploration: epsilon (discrete) / action-noise std (continuous) instead of the default or calibrated one
    :param wait_for_references: seconds to wait for the agents' training record and the random and expert datasets
        (with their checksums) when another process is still making them; 0: they must exist already
    """
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    out_dir = Path(out_dir)
    finals = [out_dir / f"{dataset_id(variant, q)}.npz" for q in ("random", "expert")]
    _require(variant, [agent_path(out_dir / "agents", variant, "medium")])
    deadline = time.time() + wait_for_references
    while time.time() < deadline and not (
        _record_path(out_dir, variant).exists() and all(verify_checksum(p) for p in finals)
    ):
        time.sleep(REFERENCE_POLL_SECONDS)
    _require(variant, [_record_path(out_dir, variant), *finals])
    calibration = None
    if exploration is None and THESIS_MEDIUM_EXPLORATION[variant] is None:
        n_calibration = min(CALIBRATION_TRANSITIONS, n_transitions)
        steps = QUICK_CALIBRATION_STEPS if quick else CALIBRATION_STEPS
        exploration, calibration = calibrate_exploration(variant, out_dir, seed, n_envs, n_calibration, steps)
    ds = collect_member(
        variant, "medium-thesis", out_dir, n_transitions, seed, quick, exploration, n_envs, progress_bar
    )
    if calibration is not None and "calibration" not in ds.metadata:
        ds.metadata["calibration"] = calibration
        ds.save(staged_path(out_dir, variant, "medium-thesis"))
    return finalize(variant, out_dir, ("medium-thesis",))["medium-thesis"]
