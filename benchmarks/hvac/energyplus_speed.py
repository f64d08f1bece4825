"""Speed of the EnergyPlus backend: one full opening-hours year under a policy (target <= 60 s on 2 cores).

Usage::

    python benchmarks/hvac/energyplus_speed.py --zone E --year 2017 [--days N] [--policy pi-const|random]

Prints the wall time of the year (all ``reset()`` + ``step()`` calls, including EnergyPlus sizing, warm-up
and nights), steps per second, the mean episode return and the 1-minute load average before / after
(the machine may be shared). Writes ``benchmarks/hvac/results/energyplus_speed_<zone><year>.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from hvac_gym import action_mask
from hvac_gym.controllers import PIConstController
from hvac_gym.energyplus import HVACSupermarketEplusEnv


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--zone", default="E", choices=("E", "B"))
    p.add_argument("--year", type=int, default=2017)
    p.add_argument("--days", type=int, default=None, help="only the first N opening days")
    p.add_argument("--policy", default="pi-const", choices=("pi-const", "random"))
    p.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results"))
    args = p.parse_args()
    env = HVACSupermarketEplusEnv(zone=args.zone, year=args.year)
    days = len(env.episode_days) if args.days is None else min(args.days, len(env.episode_days))
    rng = np.random.default_rng(0)
    pi_const = PIConstController()
    load0 = os.getloadavg()[0]
    cpu0 = time.process_time()
    t0 = time.perf_counter()
    obs, _ = env.reset(seed=0)
    steps = 0
    returns = []
    for k in range(days):
        if k:
            obs, _ = env.reset()
        ret, done = 0.0, False
        while not done:
            if args.policy == "random":
                a = int(rng.choice(np.flatnonzero(action_mask(obs))))
            else:
                a = pi_const(obs)
            obs, r, term, trunc, _ = env.step(a)
            ret += r
            steps += 1
            done = term or trunc
        returns.append(ret)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - cpu0
    env.close()
    res = {
        "zone": args.zone,
        "year": args.year,
        "policy": args.policy,
        "days": days,
        "steps": steps,
        "wall_s": round(wall, 2),
        "cpu_s": round(cpu, 2),
        "steps_per_s": round(steps / wall, 1),
        "mean_return": round(float(np.mean(returns)), 3),
        "loadavg_1min_before": load0,
        "loadavg_1min_after": os.getloadavg()[0],
        "cpu_count": os.cpu_count(),
    }
    print(json.dumps(res, indent=1))
    os.makedirs(args.out, exist_ok=True)
    suffix = "" if args.days is None else f"_{days}d"
    with open(os.path.join(args.out, f"energyplus_speed_{args.zone}{args.year}{suffix}.json"), "w") as f:
        json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()
