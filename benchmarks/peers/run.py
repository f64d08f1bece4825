"""d3rlpy's offline algorithms on the thesis-matched LunarLander datasets, scored as the `converged` protocol.

Runs in the peers' own virtual environment (``bash benchmarks/peers/setup_venv.sh``), which has d3rlpy 2.8 and
the Gymnasium it pins, and reads the project's dataset files with numpy alone (``allow_pickle=False``):

    benchmarks/peers/.venv/bin/python benchmarks/peers/run.py --algos DiscreteCQL DiscreteBC --seeds 0 1 2
    benchmarks/peers/.venv/bin/python benchmarks/peers/run.py --list     # what is done and what is left

The protocol is ours (``benchmarks/thesis/protocols.py``, ``converged``): 100,000 gradient steps, batch 256,
learning rate 3e-4, observations standardised with the dataset's mean and std, an evaluation every 5,000 steps
of 10 greedy episodes, episode ``j`` from ``reset(seed=j)`` at every evaluation (``sb3_offline.train_many``'s
evaluation seeds), the score = the mean D4RL score of the last 10 evaluations, on the dataset's own reference
returns. Every other setting is the d3rlpy default of that algorithm. Each finished (algorithm, dataset, seed)
appends one JSON row to ``benchmarks/results/peers/rows.jsonl`` under a file lock; a rerun skips finished rows
(a run is not checkpointed: a killed one starts again).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as dt
import fcntl
import hashlib
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
ROWS = REPO / "benchmarks" / "results" / "peers" / "rows.jsonl"
CACHE = Path(os.environ.get("SB3_OFFLINE_CACHE") or Path.home() / ".cache" / "sb3_offline")

STEPS, EVAL_FREQ, EPISODES, FINAL_EVALS, BATCH, LR = 100_000, 5_000, 10, 10, 256, 3e-4
DISCRETE = ("DiscreteCQL", "DiscreteBC", "DiscreteBCQ")
CONTINUOUS = ("TD3PlusBC", "IQL")
QUALITIES = ("random", "medium", "expert")


def dataset_file(variant: str, quality: str) -> Path:
    """The thesis-matched id's file: random and expert are the default ids' files (docs/datasets.md)."""
    name = f"lunarlander-{variant}-medium-thesis-v0" if quality == "medium" else f"lunarlander-{variant}-{quality}-v0"
    return CACHE / f"{name}.npz"


def load(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The transitions and the metadata of one of the project's ``.npz`` files (no pickles)."""
    if not path.exists():
        raise SystemExit(
            f"{path} is missing: make it in the project's environment first, e.g. "
            f"python -c \"from sb3_offline.datasets import as_dataset; as_dataset('{path.stem}')\""
        )
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if not k.startswith("__")}
        header = json.loads(str(z["__sb3_offline__"]))
    return arrays, header["metadata"]


def episode_ends(arrays: dict[str, np.ndarray]) -> np.ndarray:
    """Where an episode ends: a terminal, a time-out, a row whose next observation is not the next row's
    observation (the collection's parallel envs stitched together), and the last row."""
    obs, nxt = arrays["observations"], arrays["next_observations"]
    ends = arrays["terminals"].astype(bool) | arrays.get("timeouts", np.zeros(len(obs), bool)).astype(bool)
    ends[:-1] |= np.any(nxt[:-1] != obs[1:], axis=1)
    ends[-1] = True
    return ends


def mdp_dataset(arrays: dict[str, np.ndarray], discrete: bool) -> Any:
    import d3rlpy

    ends = episode_ends(arrays)
    terminals = arrays["terminals"].astype(np.float32)
    timeouts = (ends & ~arrays["terminals"].astype(bool)).astype(np.float32)
    space = d3rlpy.constants.ActionSpace.DISCRETE if discrete else d3rlpy.constants.ActionSpace.CONTINUOUS
    actions = arrays["actions"].reshape(-1, 1) if discrete else arrays["actions"]
    return d3rlpy.dataset.MDPDataset(
        arrays["observations"], actions, arrays["rewards"], terminals, timeouts=timeouts, action_space=space
    )


def make_algo(name: str, seed: int) -> Any:
    import d3rlpy
    import torch

    d3rlpy.seed(seed)
    torch.manual_seed(seed)
    scaler = d3rlpy.preprocessing.StandardObservationScaler()
    common = {"batch_size": BATCH, "observation_scaler": scaler}
    if name in DISCRETE:
        config = getattr(d3rlpy.algos, f"{name}Config")(learning_rate=LR, **common)
    else:
        config = getattr(d3rlpy.algos, f"{name}Config")(actor_learning_rate=LR, critic_learning_rate=LR, **common)
    return config.create(device="cpu:0")


def evaluate(algo: Any, discrete: bool, ref: tuple[float, float], episodes: int) -> dict[str, float]:
    """``episodes`` greedy episodes, episode ``j`` from ``reset(seed=j)``; their mean return and D4RL score."""
    import gymnasium as gym

    returns = []
    env = gym.make("LunarLander-v3", continuous=not discrete)
    for j in range(episodes):
        obs, _ = env.reset(seed=j)
        done, total = False, 0.0
        while not done:
            action = algo.predict(np.asarray(obs, dtype=np.float32)[None])[0]
            obs, reward, terminated, truncated, _ = env.step(int(action) if discrete else action)
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    env.close()
    mean = float(np.mean(returns))
    return {
        "return_mean": mean,
        "return_std": float(np.std(returns)),
        "d4rl": 100 * (mean - ref[0]) / (ref[1] - ref[0]),
    }


def sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def commit() -> str:
    try:
        head = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=REPO, capture_output=True, text=True,
                              check=True).stdout.strip()  # fmt: skip
        changed = subprocess.run(["git", "diff", "--name-only", "HEAD", "--", ".", ":(exclude)benchmarks/results"],
                                 cwd=REPO, capture_output=True, text=True, check=True).stdout.strip()  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("-dirty" if changed else "")


def read_rows(path: Path = ROWS) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        with contextlib.suppress(json.JSONDecodeError):
            rows.append(json.loads(line))
    return rows


def append_row(row: dict[str, Any], path: Path = ROWS) -> None:
    """Appends ``row`` under a file lock unless its (algorithm, dataset, seed) is there already."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.parent / ".rows.lock", "a+") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        done = {(r["algo"], r["dataset"], r["seed"]) for r in read_rows(path)}
        if (row["algo"], row["dataset"], row["seed"]) in done:
            return
        with open(path, "a") as f:
            f.write(json.dumps(row) + "\n")
            f.flush()
            os.fsync(f.fileno())


def run(name: str, quality: str, seed: int, steps: int = STEPS, eval_freq: int = EVAL_FREQ,
        episodes: int = EPISODES) -> dict[str, Any]:  # fmt: skip
    import d3rlpy
    import torch

    discrete = name in DISCRETE
    variant = "discrete" if discrete else "continuous"
    path = dataset_file(variant, quality)
    arrays, meta = load(path)
    ref = (float(meta["ref_min_score"]), float(meta["ref_max_score"]))
    algo = make_algo(name, seed)
    data = mdp_dataset(arrays, discrete)
    evals: list[dict[str, float]] = []
    t0 = time.perf_counter()
    train_s = 0.0
    fitter = algo.fitter(data, n_steps=steps, n_steps_per_epoch=eval_freq, show_progress=False, save_interval=10**9,
                         experiment_name=f"peers-{name}-{quality}-{seed}", with_timestamp=False,
                         logger_adapter=d3rlpy.logging.NoopAdapterFactory())  # fmt: skip
    mark = time.perf_counter()
    for epoch, metrics in fitter:
        train_s += time.perf_counter() - mark
        scores = evaluate(algo, discrete, ref, episodes)
        record = {"step": epoch * eval_freq, **scores, **{k: float(v) for k, v in metrics.items()}}
        evals.append(record)
        print(f"{name} {quality} seed {seed}: step {record['step']}, D4RL {record['d4rl']:.1f}", flush=True)
        mark = time.perf_counter()
    last = evals[-FINAL_EVALS:]
    return {
        "algo": name,
        "dataset": path.stem,
        "variant": variant,
        "quality": quality,
        "seed": seed,
        "metrics": {"d4rl": float(np.mean([e["d4rl"] for e in last])), "n_evals": len(last)},
        "curves": {"eval": evals},
        "sizes": {
            "gradient_steps": steps,
            "eval_freq": eval_freq,
            "n_eval_episodes": episodes,
            "batch_size": BATCH,
            "learning_rate": LR,
            "observation_scaler": "standard",
            "final_evals": FINAL_EVALS,
        },  # fmt: skip
        "dataset_file_sha256": sha256_file(path),
        "ref_scores": ref,
        "train_seconds": round(train_s, 1),
        "wall_seconds": round(time.perf_counter() - t0, 1),
        "commit": commit(),
        "versions": {"d3rlpy": d3rlpy.__version__, "torch": torch.__version__, "numpy": np.__version__},
        "machine": {"host": platform.node(), "cpu_count": os.cpu_count(), "torch_threads": torch.get_num_threads()},
        "finished_utc": dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--algos", nargs="+", default=["DiscreteCQL", "DiscreteBC", "TD3PlusBC", "IQL", "DiscreteBCQ"],
                   choices=DISCRETE + CONTINUOUS)  # fmt: skip
    p.add_argument("--qualities", nargs="+", default=list(QUALITIES), choices=QUALITIES)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1, as the runner)")
    p.add_argument("--list", action="store_true", help="only list what is done and what is left")
    p.add_argument("--steps", type=int, default=STEPS, help="a smoke run's sizes (with --rows elsewhere)")
    p.add_argument("--eval-freq", type=int, default=EVAL_FREQ)
    p.add_argument("--episodes", type=int, default=EPISODES)
    p.add_argument("--rows", type=Path, default=ROWS, help=f"results file (default {ROWS.relative_to(REPO)})")
    args = p.parse_args(argv)
    done = {(r["algo"], r["dataset"], r["seed"]) for r in read_rows(args.rows)}
    todo = []
    for name in args.algos:  # the order given: the issue runs DiscreteBCQ last
        variant = "discrete" if name in DISCRETE else "continuous"
        for quality in args.qualities:
            for seed in args.seeds:
                key = (name, dataset_file(variant, quality).stem, seed)
                (print(f"done: {key}") if key in done else todo.append((name, quality, seed)))
    print(f"{len(todo)} runs to do", flush=True)
    if args.list:
        return 0
    import torch

    torch.set_num_threads(args.threads)
    for name, quality, seed in todo:
        append_row(run(name, quality, seed, args.steps, args.eval_freq, args.episodes), args.rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
