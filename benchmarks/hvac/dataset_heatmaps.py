"""Heatmaps of the 2016 datasets (thesis Figs 5.2-5.5): action x time-step of the day, winter | summer.

python benchmarks/hvac/dataset_heatmaps.py      # generates the datasets first if not cached
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from hvac_gym.datasets import dataset_action_counts, generate_dataset  # noqa: E402
from hvac_gym.evaluation import YearResult, plot_action_heatmaps  # noqa: E402

OUT = Path(__file__).resolve().parent / "results"


def main() -> int:
    OUT.mkdir(parents=True, exist_ok=True)
    for zone in ("E", "B"):
        for ctrl in ("fqi", "pi-const"):
            ds = generate_dataset(zone, ctrl, 2016)
            md = ds.metadata
            res = YearResult(
                zone,
                2016,
                np.asarray(md["episode_returns"]),
                [],
                md["behavior_return_12m"],
                md["behavior_return_6m"],
                dataset_action_counts(ds),
            )
            path = OUT / f"dataset-heatmap-{ctrl}-{zone}-2016.png"
            plot_action_heatmaps(res, path, title=f"{ctrl} dataset, zone {zone}, 2016")
            print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
