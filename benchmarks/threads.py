"""Torch thread count vs machine load: gradient steps/s of the main job's offline phase.

The offline phase of ``scripts/main.py``: TD4BC with the thesis settings (256-256 nets, batch 256,
policy_delay 3, alpha 5) on HVAC-shaped data (28 observations, 15 actions, 2016's 15,750 half-hour rows;
random values: the speed does not depend on them). Two experiments, each interleaved (every variant once
per repeat, the median reported) so that the other jobs of a shared machine hit all variants alike:

* ``--mode load``: ``2 threads`` (torch's old default on this 2-core machine) and ``auto``
  (:func:`sb3_offline.common.threads.set_num_threads`), first with no competitor, then while a competing
  process runs 2-thread torch matmuls; the ratio loaded/idle is the figure of merit (target >= 0.5);
* ``--mode small``: 1 vs 2 threads for several network sizes on the current machine, to see where one
  thread is within a few per cent.

    python benchmarks/threads.py --mode load            # ~3 minutes (waits for the load average to rise)
    python benchmarks/threads.py --mode small --steps 300

Results go to ``benchmarks/results/runs/<UTC time>/threads-<mode>.json`` unless ``--out`` names a file.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

if any(os.environ.get(name) for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")):
    # torch reads these at import and "auto" respects them: measure without them (re-run this script clean)
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    os.execve(sys.executable, [sys.executable, *sys.argv], env)

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import torch as th  # noqa: E402
from _output import output_path  # noqa: E402
from gymnasium import spaces  # noqa: E402
from stable_baselines3.common.logger import configure  # noqa: E402

from sb3_offline import TD4BC  # noqa: E402
from sb3_offline.common import threads  # noqa: E402

#: HVACSupermarket-v0: 28 observations, 15 actions; 2016 has 315 opening days x 50 half-hour slots
OBS_DIM, N_ACTIONS, N_ROWS = 28, 15, 315 * 50

COMPETITOR = """
import torch, time
torch.set_num_threads(2)
a = torch.randn(512, 512)
end = time.time() + {seconds}
while time.time() < end:
    a = torch.tanh(a @ a)
"""


def make_model(net_arch: list[int], seed: int = 0) -> TD4BC:
    """The main job's TD4BC on random HVAC-shaped data; ``net_arch`` as in ``policy_kwargs``."""
    rng = np.random.default_rng(seed)
    data = dict(
        observations=rng.normal(size=(N_ROWS, OBS_DIM)).astype(np.float32),
        actions=rng.integers(0, N_ACTIONS, N_ROWS),
        rewards=rng.normal(size=N_ROWS).astype(np.float32),
        next_observations=rng.normal(size=(N_ROWS, OBS_DIM)).astype(np.float32),
        terminals=rng.random(N_ROWS) < 1 / 50,
    )
    model = TD4BC.load_dataset(
        data,
        observation_space=spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32),
        action_space=spaces.Discrete(N_ACTIONS),
        alpha=5.0,
        learning_rate=3e-4,
        policy_delay=3,
        policy_kwargs=dict(net_arch=net_arch),
        device="cpu",
        seed=seed,
    )
    model.set_logger(configure(None, []))
    return model


def steps_per_s(model: TD4BC, steps: int, num_threads: threads.ThreadsArg) -> tuple[float, int]:
    """Gradient steps/s of one ``learn_offline(steps)`` and the thread count it ran with."""
    threads.set_num_threads(num_threads)
    used = th.get_num_threads()
    start = time.perf_counter()
    model.learn_offline(steps, log_interval=0, reset_num_timesteps=False, num_threads=None)
    return steps / (time.perf_counter() - start), used


def interleaved(models: dict[str, tuple[TD4BC, threads.ThreadsArg]], steps: int, repeats: int) -> dict:
    runs: dict[str, list[float]] = {name: [] for name in models}
    used: dict[str, list[int]] = {name: [] for name in models}
    loads: list[float] = []
    for _ in range(repeats):
        for name, (model, num_threads) in models.items():
            rate, n = steps_per_s(model, steps, num_threads)
            runs[name].append(rate)
            used[name].append(n)
            loads.append(threads.load_average() or float("nan"))
    return {
        "median_steps_per_s": {k: statistics.median(v) for k, v in runs.items()},
        "all_steps_per_s": runs,
        "threads_used": used,
        "load_average_1min": [round(x, 2) for x in loads],
    }


def wait_for_load(target: float, timeout_s: float) -> float:
    """Sleep until the 1-minute load average reaches ``target`` (or ``timeout_s``); returns it."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and (threads.load_average() or 0.0) < target:
        time.sleep(2.0)
    return threads.load_average() or float("nan")


def mode_load(args: argparse.Namespace) -> dict:
    models = {"2 threads": (make_model([256, 256]), 2), "auto": (make_model([256, 256]), "auto")}
    for model, _ in models.values():  # warm-up: first steps allocate
        model.learn_offline(20, log_interval=0, num_threads=None)
    result: dict = {"cores": threads.available_cores(), "load_before": threads.load_average()}
    result["idle"] = interleaved(models, args.steps, args.repeats)
    seconds = args.competitor_s
    competitor = subprocess.Popen([sys.executable, "-c", COMPETITOR.format(seconds=seconds)], env=dict(os.environ))
    try:
        # the load average is a 1-minute mean: let it see the competitor before measuring "auto"
        result["load_when_measuring"] = wait_for_load((threads.load_average() or 0.0) + 1.5, args.settle_s)
        result["loaded"] = interleaved(models, args.steps, args.repeats)
    finally:
        competitor.kill()
        competitor.wait()
    idle, loaded = result["idle"]["median_steps_per_s"], result["loaded"]["median_steps_per_s"]
    result["loaded_over_idle"] = {k: loaded[k] / idle[k] for k in idle}
    result["loaded_auto_over_idle_2_threads"] = loaded["auto"] / idle["2 threads"]
    return result


def mode_small(args: argparse.Namespace) -> dict:
    result: dict = {"cores": threads.available_cores(), "load_before": threads.load_average(), "by_net_arch": {}}
    for arch in ([32, 32], [64, 64], [128, 128], [256, 256]):
        models = {f"{n} thread(s)": (make_model(arch), n) for n in (1, 2)}
        for model, _ in models.values():
            model.learn_offline(20, log_interval=0, num_threads=None)
        res = interleaved(models, args.steps, args.repeats)
        med = res["median_steps_per_s"]
        res["one_over_two"] = med["1 thread(s)"] / med["2 thread(s)"]
        result["by_net_arch"][str(arch)] = res
        print(f"{arch}: 1 thread {med['1 thread(s)']:.0f}, 2 threads {med['2 thread(s)']:.0f} steps/s", flush=True)
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--mode", choices=("load", "small"), default="load")
    parser.add_argument("--steps", type=int, default=200, help="gradient steps per timed run")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--settle-s", type=float, default=45.0, help="max wait for the load average to rise")
    parser.add_argument("--competitor-s", type=float, default=240.0, help="lifetime cap of the competing job")
    parser.add_argument("--out", default=None, help="result file (default: a new run folder)")
    args = parser.parse_args(argv)
    result = mode_load(args) if args.mode == "load" else mode_small(args)
    result.update(torch=th.__version__, steps=args.steps, repeats=args.repeats)
    path = output_path(args.out, f"threads-{args.mode}.json")
    path.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps({k: v for k, v in result.items() if not isinstance(v, dict)}, indent=1))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
