"""FQI against PI-CONST on both engines: the FQI agent trained online through 2016 on the RC model, acting
greedily (frozen, no learning) through 2017 on the RC model and on EnergyPlus, next to PI-CONST on both.

This is the EnergyPlus half of issue 12 section 4 within a CPU budget: the agent is not retrained on
EnergyPlus (an online 2016 run on EnergyPlus costs the same 52 refits as on the RC model plus the EnergyPlus
year); it tests whether the policy learnt on the fast model still beats PI-CONST on the reference engine.

Usage::

    SB3_OFFLINE_CACHE=DIR python benchmarks/hvac/fqi_energyplus.py --zones E B [--energyplus-cache DIR] [--out DIR]

The agent comes from the HVAC dataset cache (``hvac_gym.offline.datasets.load_fqi_agent``; trained there if
missing, which takes tens of minutes per zone). PI-CONST's EnergyPlus traces are read from
``--energyplus-cache`` when ``validate_energyplus.py`` wrote them. Writes ``fqi_energyplus.json`` to ``--out``
(default ``benchmarks/hvac/results/hvac_validation``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from validate_energyplus import POLICIES, YEAR, _energyplus_year, returns_12m_6m, run_year  # noqa: E402

from hvac_gym.energyplus import HVACSupermarketEplusEnv  # noqa: E402
from hvac_gym.env import HVACSupermarketEnv  # noqa: E402
from hvac_gym.offline.datasets import load_fqi_agent  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--zones", nargs="+", default=["E", "B"])
    p.add_argument("--energyplus-cache", default=None, help="folder of validate_energyplus.py's EnergyPlus traces")
    p.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "hvac_validation"))
    args = p.parse_args()
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, "fqi_energyplus.json")
    report = json.loads(Path(path).read_text()) if os.path.exists(path) else {}
    for zone in args.zones:
        rc_env = HVACSupermarketEnv(zone=zone, year=YEAR)
        agent = load_fqi_agent(zone, 2016, 0)
        t0 = time.perf_counter()
        fqi_rc = returns_12m_6m(run_year(rc_env, agent, None), rc_env)
        ep_env = HVACSupermarketEplusEnv(zone=zone, year=YEAR)
        try:
            fqi_ep = returns_12m_6m(run_year(ep_env, agent, None), rc_env)
        finally:
            ep_env.close()
        pi_rc = returns_12m_6m(run_year(HVACSupermarketEnv(zone=zone, year=YEAR), POLICIES["PI-CONST"], None), rc_env)
        pi_ep = returns_12m_6m(
            _energyplus_year(zone, "PI-CONST", POLICIES["PI-CONST"], None, args.energyplus_cache), rc_env
        )
        report[zone] = {
            "fqi_frozen_rc": {"12m": fqi_rc[0], "6m": fqi_rc[1]},
            "fqi_frozen_energyplus": {"12m": fqi_ep[0], "6m": fqi_ep[1]},
            "pi_const_rc": {"12m": pi_rc[0], "6m": pi_rc[1]},
            "pi_const_energyplus": {"12m": pi_ep[0], "6m": pi_ep[1]},
            "seconds": round(time.perf_counter() - t0, 1),
        }
        print(zone, json.dumps(report[zone]), flush=True)
        with open(path, "w") as f:
            json.dump(report, f, indent=1)


if __name__ == "__main__":
    main()
