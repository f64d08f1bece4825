"""Gradient steps per second of ours and of d3rlpy's algorithms, measured in one run with interleaved repeats.

Run from the project's environment; the d3rlpy steps run in the peers' venv (``benchmarks/peers/setup_venv.sh``)
as child processes, one per (repeat, algorithm), in turn with ours::

    python benchmarks/peers/speed.py --steps 1000 --repeats 3 --out benchmarks/results/peers/speed.json

Each child builds its algorithm on the thesis-matched medium dataset of its action space (1 torch thread),
trains ``--steps`` warm-up steps, then times ``--steps`` steps of its own training loop (batch sampling and the
update: ``learn_offline`` for ours, ``fit`` for d3rlpy) on the process CPU clock and on the wall clock. A row
is the median over the repeats; the ratio column is each algorithm's steps/s over ours (TD4-BC for the
discrete algorithms, TD3-BC for the continuous ones), the median of the per-repeat ratios.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
PEERS_PY = REPO / "benchmarks" / "peers" / ".venv" / "bin" / "python"
OURS = {"TD4BC": "discrete", "TD3BC": "continuous"}
PEERS = {"DiscreteCQL": "discrete", "DiscreteBC": "discrete", "DiscreteBCQ": "discrete", "TD3PlusBC": "continuous",
         "IQL": "continuous"}  # fmt: skip
REFERENCE = {"discrete": "TD4BC", "continuous": "TD3BC"}

OUR_CHILD = """
import sys, time, torch
torch.set_num_threads(1)
from sb3_offline import TD3BC, TD4BC
from sb3_offline.datasets import as_dataset
algo, variant, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
cls = TD4BC if algo == "TD4BC" else TD3BC
kw = {"alpha": 5.0, "policy_delay": 3} if algo == "TD4BC" else {}
model = cls.load_dataset(as_dataset(f"lunarlander-{variant}-medium-thesis-v0"), seed=0, **kw)
model.learn_offline(n, log_interval=0, num_threads=1)
c0, w0 = time.process_time(), time.perf_counter()
model.learn_offline(n, log_interval=0, num_threads=1, reset_num_timesteps=False)
print(n / (time.process_time() - c0), n / (time.perf_counter() - w0))
"""

PEER_CHILD = """
import sys, time
sys.path.insert(0, sys.argv[4])
import torch
torch.set_num_threads(1)
import d3rlpy
from run import dataset_file, load, make_algo, mdp_dataset
algo, variant, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
arrays, _ = load(dataset_file(variant, "medium"))
data = mdp_dataset(arrays, variant == "discrete")
model = make_algo(algo, 0)
kw = dict(n_steps=n, n_steps_per_epoch=n, show_progress=False, save_interval=10**9, with_timestamp=False,
          logger_adapter=d3rlpy.logging.NoopAdapterFactory())
model.fit(data, experiment_name="warm", **kw)
c0, w0 = time.process_time(), time.perf_counter()
model.fit(data, experiment_name="timed", **kw)
print(n / (time.process_time() - c0), n / (time.perf_counter() - w0))
"""


def measure(algo: str, steps: int) -> tuple[float, float]:
    """``(steps/s on the CPU clock, steps/s on the wall clock)`` of one child process."""
    if algo in OURS:
        cmd = [sys.executable, "-c", OUR_CHILD, algo, OURS[algo], str(steps)]
    else:
        cmd = [str(PEERS_PY), "-c", PEER_CHILD, algo, PEERS[algo], str(steps), str(REPO / "benchmarks" / "peers")]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, check=False)
    if out.returncode != 0:
        raise SystemExit(f"{algo}: the timing child failed:\n{out.stderr[-2000:]}")
    cpu, wall = (float(x) for x in out.stdout.split()[-2:])
    return cpu, wall


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "peers" / "speed.json")
    args = p.parse_args(argv)
    if not PEERS_PY.exists():
        raise SystemExit(f"{PEERS_PY} is missing: bash benchmarks/peers/setup_venv.sh")
    algos = [*OURS, *PEERS]
    runs: dict[str, list[tuple[float, float]]] = {a: [] for a in algos}
    for repeat in range(args.repeats):  # interleaved: every algorithm once per repeat, in turn
        for algo in algos:
            runs[algo].append(measure(algo, args.steps))
            print(f"repeat {repeat}: {algo} {runs[algo][-1][0]:.1f} steps/s (CPU)", flush=True)
    table = {}
    for algo in algos:
        ref = REFERENCE[OURS.get(algo) or PEERS[algo]]
        cpu = [r[0] for r in runs[algo]]
        ratios = [a / b for a, b in zip(cpu, (r[0] for r in runs[ref]), strict=True)]
        wall = [r[1] for r in runs[algo]]
        table[algo] = {
            "cpu_steps_per_s": float(np.median(cpu)),
            "wall_steps_per_s": float(np.median(wall)),
            "vs_ours": float(np.median(ratios)),
            "reference": ref,
            "repeats": runs[algo],
        }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"steps": args.steps, "repeats": args.repeats, "table": table}, indent=1) + "\n")
    lines = ["| algorithm | steps/s (CPU clock) | steps/s (wall) | vs ours (median of per-repeat ratios) |",
             "|---|---|---|---|"]  # fmt: skip
    for algo, row in table.items():
        lines.append(f"| {algo} | {row['cpu_steps_per_s']:.1f} | {row['wall_steps_per_s']:.1f} | "
                     f"{row['vs_ours']:.2f}x of {row['reference']} |")  # fmt: skip
    args.out.with_suffix(".md").write_text(
        f"`python benchmarks/peers/speed.py --steps {args.steps} --repeats {args.repeats}`\n\n"
        + "\n".join(lines)
        + "\n"
    )
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
