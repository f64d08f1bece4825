"""Calibration report: PI-CONST (and FQI) through the 2017 test year vs the thesis (Tables 6.4, 6.6).

    python benchmarks/hvac/calibrate.py                 # PI-CONST, both zones (seconds)
    python benchmarks/hvac/calibrate.py --fqi           # + FQI (trains online through 2016, then
                                                        #   keeps learning through 2017; minutes)
    python benchmarks/hvac/calibrate.py --fqi-frozen    # + FQI trained online through 2016, acting
                                                        #   greedily through 2017 without learning

Writes ``calibration.json`` and ``calibration.md`` (monthly breakdown too) and the action heatmaps
``heatmap-<controller>-<zone>-2017.png`` to a new ``benchmarks/results/runs/<UTC time>/`` folder (git-ignored),
or to ``--out DIR``; ``--out benchmarks/hvac/results`` updates the committed figures (an existing
``calibration.json`` there is updated, not replaced).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _output import output_folder  # noqa: E402

from hvac_gym.evaluation import evaluate_year  # noqa: E402
from hvac_gym.offline.datasets import generate_dataset  # noqa: E402
from hvac_gym.offline.plots import plot_action_heatmaps  # noqa: E402

THESIS = {
    "pi-const": {"E": (-328.63, -200.05), "B": (-118.44, -133.37)},
    "fqi": {"E": (-317.26, -201.41), "B": (-104.95, -117.98)},
}
RESULTS = Path(__file__).resolve().parent / "results"


def monthly(result) -> dict:
    months = np.array([d.month for d in result.episode_dates])
    return {str(m): float(result.returns[months == m].mean()) for m in range(1, 13) if (months == m).any()}


def main(argv=None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--fqi", action="store_true", help="also run the FQI baseline (slow)")
    p.add_argument(
        "--fqi-frozen",
        action="store_true",
        help="also run the 2016-trained FQI agent greedily through 2017, without test-time learning (run 'fqi-frozen')",
    )
    p.add_argument("--zones", nargs="+", default=["E", "B"])
    p.add_argument("--out", default=None, help=f"output folder (default: a new run folder; committed: {RESULTS})")
    args = p.parse_args(argv)
    out = output_folder(args.out)
    print(f"results in {out}/", flush=True)
    path = out / "calibration.json"
    controllers = ["pi-const"] + (["fqi"] if args.fqi else []) + (["fqi-frozen"] if args.fqi_frozen else [])
    for c in controllers:
        for z in args.zones:
            t0 = time.perf_counter()
            if c == "fqi-frozen":
                res = evaluate_year("fqi", z, 2017, seed=0, fqi_online=False)
            else:
                res = evaluate_year(c, z, 2017, seed=0)
            plot_action_heatmaps(res, out / f"heatmap-{c}-{z}-2017.png", title=f"{c} zone {z}, 2017")
            m12_t, m6_t = THESIS["fqi" if c == "fqi-frozen" else c][z]
            entry = {
                "controller": c,
                "zone": z,
                "mean_12m": res.mean_12m,
                "mean_6m": res.mean_6m,
                "thesis_12m": m12_t,
                "thesis_6m": m6_t,
                "rel_err_12m": res.mean_12m / m12_t - 1.0,
                "rel_err_6m": res.mean_6m / m6_t - 1.0,
                "first_half_mean": float(np.mean([r for r, d in zip(res.returns, res.episode_dates) if d.month < 7])),
                "monthly_mean_return": monthly(res),
                "kpis_2017": res.kpis,
                "distinct_actions": int((sum(res.action_counts.values()).sum(axis=1) > 0).sum()),
                "seconds": round(time.perf_counter() - t0, 1),
            }
            if c.startswith("fqi"):  # the 2016 online-training returns (where FQI settings are chosen; cached)
                meta = generate_dataset(z, "fqi", 2016, seed=0).metadata
                entry["train_2016_12m"] = meta["behavior_return_12m"]
                entry["train_2016_6m"] = meta["behavior_return_6m"]
            # re-read before writing: runs of other zones in parallel processes keep their entries
            report = json.loads(path.read_text()) if path.exists() else {}
            report[f"{c}-{z}"] = r = entry
            print(
                f"{c:8s} {z}: 12m {r['mean_12m']:8.2f} (thesis {m12_t:8.2f}, {100 * r['rel_err_12m']:+5.1f} %)  "
                f"6m {r['mean_6m']:8.2f} (thesis {m6_t:8.2f}, {100 * r['rel_err_6m']:+5.1f} %)  [{r['seconds']} s]",
                flush=True,
            )
            path.write_text(json.dumps(report, indent=1))
    report = json.loads(path.read_text()) if path.exists() else {}
    lines = [
        "| controller | zone | 12m (ours) | 12m (thesis) | err | 6m (ours) | 6m (thesis) | err |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in report.values():
        lines.append(
            f"| {r['controller']} | {r['zone']} | {r['mean_12m']:.2f} | {r['thesis_12m']:.2f} | "
            f"{100 * r['rel_err_12m']:+.1f} % | {r['mean_6m']:.2f} | {r['thesis_6m']:.2f} | "
            f"{100 * r['rel_err_6m']:+.1f} % |"
        )
    lines += [
        "",
        "Monthly mean episode return (2017):",
        "",
        "| run | " + " | ".join(str(m) for m in range(1, 13)) + " |",
    ]
    lines.append("|---" * 13 + "|")
    for k, r in report.items():
        mm = r["monthly_mean_return"]
        lines.append(f"| {k} | " + " | ".join(f"{mm.get(str(m), float('nan')):.0f}" for m in range(1, 13)) + " |")
    (out / "calibration.md").write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
