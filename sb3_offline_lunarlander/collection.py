"""Collect one LunarLander dataset (thesis §5.1.3) into ``staging/``: the datasets' ids, their collection
settings (seeds, parallel envs, exploration) and the collection itself.

Each dataset is collected by the frozen behaviour agent (:mod:`.agents`) acting as it did when it reached its
threshold, i.e. with its training-time exploration (epsilon-greedy with epsilon 0.1 for DDQN, Gaussian action
noise 0.1 for TD3), because the thresholds are measured on those exploring training episodes; ``epsilon=0``
collects greedily instead. "random" uses uniform random actions. :func:`collect_member` keeps each dataset in
``staging/`` (resumable and parallel) until :func:`.generate.finalize` gives it its reference scores.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import torch as th
from stable_baselines3.common.env_util import make_vec_env

from sb3_offline.datasets.collect import collect_dataset
from sb3_offline.datasets.core import OfflineDataset
from sb3_offline.datasets.errors import DatasetError
from sb3_offline.datasets.io import load_npz

from .agents import (
    ENV_ID,
    THRESHOLDS,
    TRAIN_ACTION_NOISE,
    TRAIN_EPSILON,
    VARIANTS,
    WINDOW,
    agent_path,
    env_kwargs,
    load_agent,
)

QUALITIES = ("random", "medium", "expert")
DEFAULT_N_TRANSITIONS = 1_000_000  # thesis §5.1.3: "collect 10^6 transitions"

#: behaviour D4RL score of the medium datasets in the thesis: Table 5.4 (continuous) and Table 5.5 (discrete)
THESIS_MEDIUM_D4RL = {"continuous": 70.83, "discrete": 72.20}
#: exploration with which the medium agent collects the thesis-matched medium dataset: epsilon of the epsilon-greedy
#: DDQN / Gaussian action-noise std of TD3; None: found by :func:`.generate.calibrate_exploration` for the agent at
#: hand. Both agents are already near-expert with their training exploration when they first reach a mean10 >= 100 (D4RL
#: of the default medium datasets: discrete 96.3 and 100.7 in the generations of 2026-12-12 and -14, continuous 95.6 in
#: that of 2026-12-23, which no longer renders while training), and how much more exploration brings them to the
#: thesis's 72.2 / 70.83 depends on the agent, so it is searched for each generated agent. (The continuous default was
#: kept as the thesis-matched one while its agent, trained with rendering on, gave 73.7;
#: benchmarks/lunarlander/README.md.)
THESIS_MEDIUM_EXPLORATION: dict[str, float | None] = {"discrete": None, "continuous": None}
#: the default medium datasets' exploration (the agents' training-time exploration)
TRAIN_EXPLORATION = {"discrete": TRAIN_EPSILON, "continuous": TRAIN_ACTION_NOISE}
#: the datasets of one variant: the three qualities and the thesis-matched medium
MEMBERS = (*QUALITIES, "medium-thesis")
#: folder (inside the output folder) of collected datasets waiting for their reference scores
STAGING = "staging"
#: collection seed offsets (added to the run's seed): random, medium, expert, thesis-matched medium
SEED_OFFSETS = {"random": 1000, "medium": 2000, "expert": 3000, "medium-thesis": 4000, "calibration": 5000}
#: parallel envs while collecting (each env's share of the transitions is stored contiguously, so this is part of
#: what a dataset is: a regeneration must use the same number to give the same transitions)
COLLECTION_ENVS = 32
#: parallel envs of the quick (smoke-test) datasets: 2,000 transitions over 32 envs would leave ~60 steps per env,
#: too few for complete episodes
QUICK_COLLECTION_ENVS = 16


def dataset_id(variant: str, quality: str, thesis: bool = False) -> str:
    """Registry id, e.g. ``lunarlander-discrete-medium-v0`` / ``lunarlander-discrete-medium-thesis-v0``.

    :param variant: "discrete" or "continuous"
    :param quality: "random", "medium" or "expert"
    :param thesis: the thesis-matched id
    """
    return f"lunarlander-{variant}-{quality}{'-thesis' if thesis else ''}-v0"


def thesis_medium_is_default(variant: str) -> bool:
    """True when the thesis-matched medium dataset of ``variant`` is collected as the default one (same file).

    :param variant: "discrete" or "continuous"
    """
    return THESIS_MEDIUM_EXPLORATION[variant] == TRAIN_EXPLORATION[variant]


def _exploration(variant: str, value: float) -> tuple[float, float]:
    """``(epsilon, action_noise)`` for :func:`collect_dataset` from one exploration value."""
    return (value, 0.0) if variant == "discrete" else (0.0, value)


def collect_quality(
    variant: str,
    quality: str,
    agent_dir: Path,
    n_transitions: int,
    seed: int,
    exploration: float,
    n_envs: int,
    progress_bar: bool,
    metadata: dict[str, Any],
) -> OfflineDataset:
    """One dataset: ``n_transitions`` of the uniform random policy or of a saved agent.

    :param variant: "discrete" or "continuous"
    :param quality: "random" (uniform random actions) or the saved agent's quality ("medium", "expert")
    :param agent_dir: the saved agents' folder
    :param n_transitions: transitions in all
    :param seed: env and exploration seed
    :param exploration: epsilon (discrete) or Gaussian action-noise std (continuous); ignored for random
    :param n_envs: parallel envs (each env's transitions are stored contiguously)
    :param progress_bar: show collection progress
    :param metadata: stored with the dataset
    """
    venv = make_vec(variant, n_envs, seed)
    threads = th.get_num_threads()
    # one thread, always: the agents' 256-256 nets on n_envs rows are as fast on one, and the actions (so the
    # dataset, which a train_many checkpoint pins by its sha256) must not depend on how many threads the
    # calling process has (another reduction order could flip an argmax)
    th.set_num_threads(1)
    try:
        if quality == "random":
            policy: Any = "random"
            eps, noise = 0.0, 0.0
        else:
            policy = load_agent(agent_path(agent_dir, variant, quality), variant)
            eps, noise = _exploration(variant, exploration)
        return collect_dataset(
            venv,
            policy,
            n_transitions,
            epsilon=eps,
            action_noise=noise,
            seed=seed,
            deterministic=True,
            progress_bar=progress_bar,
            metadata=metadata,
        )
    finally:
        th.set_num_threads(threads)
        venv.close()


def make_vec(variant: str, n_envs: int, seed: int) -> Any:
    """``n_envs`` LunarLander envs of ``variant`` (no rendering).

    :param variant: "discrete" or "continuous"
    :param n_envs: number of envs
    :param seed: seed of the first env
    """
    return make_vec_env(ENV_ID, n_envs=n_envs, seed=seed, env_kwargs=env_kwargs(variant))


def _behaviour_description(variant: str, quality: str, exploration: float | None = None) -> str:
    if quality == "random":
        return "uniform random"
    agent = "DDQN" if variant == "discrete" else "TD3"
    text = f"{agent} trained until mean return of last {WINDOW} episodes >= {THRESHOLDS[quality]:g}"
    if exploration is not None:
        kind = "epsilon-greedy, epsilon" if variant == "discrete" else "Gaussian action noise, std"
        text += f", collected with {kind} {exploration:g}"
    return text


def member_id(variant: str, member: str) -> str:
    """Registry id of a member of :data:`MEMBERS` (``medium-thesis``: the thesis-matched medium id).

    :param variant: "discrete" or "continuous"
    :param member: "random", "medium", "expert" or "medium-thesis"
    """
    return dataset_id(variant, "medium", thesis=True) if member == "medium-thesis" else dataset_id(variant, member)


def staged_path(out_dir: str | Path, variant: str, member: str) -> Path:
    """Where :func:`collect_member` keeps a dataset until :func:`.generate.finalize` gives it its reference scores.

    :param out_dir: the output folder
    :param variant: "discrete" or "continuous"
    :param member: a member of :data:`MEMBERS`
    """
    return Path(out_dir) / STAGING / f"{member_id(variant, member)}.npz"


def member_exploration(variant: str, member: str, exploration: float | None = None) -> float:
    """Exploration of a member's collection: 0 for random, else ``exploration`` or the member's default.

    :param variant: "discrete" or "continuous"
    :param member: a member of :data:`MEMBERS`
    :param exploration: epsilon (discrete) / action-noise std (continuous); None: the member's default
    """
    if member == "random":
        return 0.0
    if exploration is not None:
        return float(exploration)
    if member != "medium-thesis":
        return TRAIN_EXPLORATION[variant]
    value = THESIS_MEDIUM_EXPLORATION[variant]
    if value is None:
        raise ValueError(
            f"the {variant} thesis-matched medium exploration is calibrated: pass calibrate_exploration()'s"
        )
    return value


def _require(variant: str, paths: list[Path]) -> None:
    missing = [str(p) for p in paths if not p.exists()]
    if missing:
        raise FileNotFoundError(f"the {variant} datasets need make_datasets({variant!r}) first; missing: {missing}")


def collect_member(
    variant: str,
    member: str,
    out_dir: str | Path,
    n_transitions: int = DEFAULT_N_TRANSITIONS,
    seed: int = 0,
    quick: bool = False,
    exploration: float | None = None,
    n_envs: int = COLLECTION_ENVS,
    progress_bar: bool = True,
) -> OfflineDataset:
    """Collect one dataset into ``<out_dir>/staging/`` (no reference scores yet: :func:`.generate.finalize` adds them).

    A staged file of the same collection (size, seed, exploration, envs) is reused, so an interrupted
    generation resumes dataset by dataset, and several processes can collect the members in parallel.
    The medium / expert members need the saved agent (``<out_dir>/agents/``), not its training record.

    :param variant: "discrete" or "continuous"
    :param member: a member of :data:`MEMBERS`
    :param out_dir: the output folder
    :param n_transitions: transitions
    :param seed: the generation seed; collection uses ``seed + SEED_OFFSETS[member]``
    :param quick: mark the dataset as a quick (smoke-test) one
    :param exploration: see :func:`member_exploration`
    :param n_envs: parallel envs
    :param progress_bar: show collection progress
    """
    if variant not in VARIANTS or member not in MEMBERS:
        raise ValueError(f"variant must be one of {VARIANTS} and member one of {MEMBERS}, got {variant!r}, {member!r}")
    out_dir = Path(out_dir)
    quality = "medium" if member == "medium-thesis" else member
    value = member_exploration(variant, member, exploration)
    collection = {"n_transitions": n_transitions, "seed": seed + SEED_OFFSETS[member], "exploration": value}
    collection.update(n_envs=n_envs, quick=bool(quick))
    path = staged_path(out_dir, variant, member)
    if path.exists():
        try:
            staged = load_npz(path)
            if staged.metadata.get("collection") == collection:
                return staged
        except DatasetError:
            pass  # a torn or foreign file: collected again
    if quality != "random":
        _require(variant, [agent_path(out_dir / "agents", variant, quality)])
    meta: dict[str, Any] = {
        "env_id": ENV_ID,
        "env_kwargs": env_kwargs(variant),
        "dataset_id": member_id(variant, member),
        "quality": quality,
        "behavior_policy": _behaviour_description(variant, quality, value if member == "medium-thesis" else None),
        "quick": bool(quick),
        "collection": collection,
    }
    if member == "medium-thesis":
        meta["thesis_d4rl_score"] = THESIS_MEDIUM_D4RL[variant]
        meta["reference_datasets"] = {q: dataset_id(variant, q) for q in ("random", "expert")}
    t0 = time.time()
    ds = collect_quality(
        variant, quality, out_dir / "agents", n_transitions, collection["seed"], value, n_envs, progress_bar, meta
    )
    ds.metadata["collect_seconds"] = time.time() - t0
    ds.save(path)
    return ds
