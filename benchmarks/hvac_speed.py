"""Speed of HVACSupermarket-v0 on one CPU core: env steps per second and seconds per simulated year.

    python benchmarks/hvac_speed.py [--zone E] [--year 2017] [--repeats 3] [--json out.json]

Measures (best of ``--repeats``), with a fixed cheap policy (the PI-CONST rule) so the numbers are
the simulator's cost:

* ``raw``: ``HVACSupermarketEnv`` used directly (the cost of the simulator itself);
* ``gym.make``: through ``gym.make`` and its default wrappers (what most users call);
* a full year: all opening days of the year, resets (nights) included.

Both wall-clock and CPU time (``time.process_time``) are reported; on a shared machine the CPU
time is the meaningful single-core number.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import gymnasium as gym  # noqa: E402

import hvac_gym  # noqa: E402, F401
from hvac_gym.controllers import PIConstController  # noqa: E402
from hvac_gym.env import HVACSupermarketEnv  # noqa: E402


def run_year(env, policy) -> tuple[int, float, float]:
    t0 = time.perf_counter()
    c0 = time.process_time()
    n = 0
    obs, _ = env.reset(seed=0)
    for ep in range(len(env.unwrapped.episode_days)):
        if ep:
            obs, _ = env.reset()
        done = False
        while not done:
            obs, _, term, trunc, _ = env.step(policy(obs))
            done = term or trunc
            n += 1
    return n, time.perf_counter() - t0, time.process_time() - c0


def main(argv=None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--zone", default="E")
    p.add_argument("--year", type=int, default=2017)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):
        try:
            os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core
        except OSError:
            pass
    pol = PIConstController()
    t0 = time.perf_counter()
    raw = HVACSupermarketEnv(zone=args.zone, year=args.year)
    setup = time.perf_counter() - t0
    made = gym.make("HVACSupermarket-v0", zone=args.zone, year=args.year)
    out = {"zone": args.zone, "year": args.year, "first_construction_s": round(setup, 3)}
    for name, env in (("raw", raw), ("gym.make", made)):
        best = cpu = None
        for _ in range(args.repeats):
            n, dt, dc = run_year(env, pol)
            best = dt if best is None or dt < best else best
            cpu = dc if cpu is None or dc < cpu else cpu
        out[name] = {
            "steps": n,
            "seconds_per_year": round(best, 3),
            "steps_per_s": round(n / best),
            "cpu_seconds_per_year": round(cpu, 3),
            "steps_per_cpu_s": round(n / cpu),
        }
        print(
            f"{name:9s}: {n} steps, {best:.3f} s wall ({n / best:,.0f} steps/s), "
            f"{cpu:.3f} s CPU ({n / cpu:,.0f} steps per CPU-second) per simulated year"
        )
    print(f"first construction (weather + prices for the year, cached afterwards): {setup:.2f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
