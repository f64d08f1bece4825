"""Heatmaps of the 2016 datasets (thesis Figs 5.2-5.5): action x time-step of the day, winter | summer.

python benchmarks/hvac/dataset_heatmaps.py      # generates the datasets first if not cached (~1 min each, FQI
                                                # ~4.5 min each on a 2-core CPU)
Writes to a new ``benchmarks/results/runs/<UTC time>/`` folder unless ``--out DIR`` (``--out
benchmarks/hvac/results`` updates the committed figures).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _output import output_folder  # noqa: E402

from hvac_gym.evaluation import YearResult  # noqa: E402
from hvac_gym.offline.datasets import dataset_action_counts, generate_dataset  # noqa: E402
from hvac_gym.offline.plots import plot_action_heatmaps  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default=None, help=f"output folder (default: a new run folder; committed: {RESULTS})")
    out = output_folder(p.parse_args(argv).out)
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
            path = out / f"dataset-heatmap-{ctrl}-{zone}-2016.png"
            plot_action_heatmaps(res, path, title=f"{ctrl} dataset, zone {zone}, 2016")
            print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
