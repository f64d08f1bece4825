"""Print a markdown table of the generated LunarLander datasets next to the thesis (Tables 5.4-5.5).

Usage: ``python benchmarks/lunarlander/report.py [results_dir] > benchmarks/lunarlander/results/datasets.md``
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

THESIS = {  # D4RL score of each dataset in the thesis (Table 5.4 continuous, Table 5.5 discrete)
    ("continuous", "random"): 0.0,
    ("continuous", "medium"): 70.83,
    ("continuous", "expert"): 100.0,
    ("discrete", "random"): 0.0,
    ("discrete", "medium"): 72.20,
    ("discrete", "expert"): 100.0,
}


def table(results: Path, suffix: str = "") -> str:
    lines = [
        "| variant | dataset | transitions | episodes (complete) | behaviour score (mean ± std) | D4RL score | "
        "thesis D4RL | agent reached threshold | agent train steps | collect time (s) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    timing = []
    for variant in ("discrete", "continuous"):
        path = results / f"lunarlander-{variant}{suffix}-summary.json"
        if not path.exists():
            lines.append(f"| {variant} | (not generated) | | | | | | | | |")
            continue
        s = json.loads(path.read_text())
        train = s["training"]
        for quality in ("random", "medium", "expert"):
            d = s["datasets"][quality]
            if quality == "random":
                reached, steps = "-", "-"
            else:
                rec = train[quality]
                reached = f"{'yes' if rec['reached'] else 'NO'} (mean10 {rec['mean_last_10']:.1f})"
                steps = str(rec["timesteps"])
            lines.append(
                f"| {variant} | {quality} | {d['size']} | {d['episodes']} ({d['completed_episodes']}) | "
                f"{d['behavior_score']:.2f} ± {d['behavior_score_std']:.2f} | {d['d4rl_score']:.2f} | "
                f"{THESIS[(variant, quality)]:.2f} | {reached} | {steps} | {d['collect_seconds']:.0f} |"
            )
        thesis_path = results / f"lunarlander-{variant}-medium-thesis{suffix}-summary.json"
        if thesis_path.exists():  # the thesis-matched medium dataset (same agent, calibrated exploration)
            t = json.loads(thesis_path.read_text())
            d = t["dataset"]
            rec = train["medium"]
            lines.append(
                f"| {variant} | medium-thesis (exploration {t['collection']['exploration']:.3f}) | {d['size']} | "
                f"{d['episodes']} ({d['completed_episodes']}) | {d['behavior_score']:.2f} ± "
                f"{d['behavior_score_std']:.2f} | {d['d4rl_score']:.2f} | {THESIS[(variant, 'medium')]:.2f} | "
                f"{'yes' if rec['reached'] else 'NO'} (mean10 {rec['mean_last_10']:.1f}) | {rec['timesteps']} | "
                f"{d['collect_seconds']:.0f} |"
            )
        secs = s["seconds"]
        capped = ", stopped by the wall-clock cap" if train.get("stopped_by_time_limit") else ""
        timing.append(
            f"- {variant}: agent training {train['train_seconds'] / 60:.1f} min ({train['train_timesteps']} env steps"
            f"{capped}), total generation {secs['total'] / 60:.1f} min "
            f"(n = {s['n_transitions']} per dataset, seed {s['seed']})"
        )
    return "\n".join(lines) + "\n\nTimings:\n\n" + "\n".join(timing) + "\n"


if __name__ == "__main__":
    res = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).parent / "results"
    print(table(res, sys.argv[2] if len(sys.argv) > 2 else ""))
