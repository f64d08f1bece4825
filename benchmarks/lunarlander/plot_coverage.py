"""Action-coverage heatmaps of the discrete LunarLander datasets (action x time step of the episode),
split by the side of the landing pad the lander is on (observation x < 0 or >= 0).

Usage: ``python benchmarks/lunarlander/plot_coverage.py [--max-step 400] [--out DIR]``; without ``--out`` the
figures go to a new ``benchmarks/results/runs/<UTC time>/`` folder (``--out benchmarks/lunarlander/results``
updates the committed ones).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _output import output_folder  # noqa: E402

from sb3_offline.datasets import as_dataset  # noqa: E402
from sb3_offline.datasets.plots import plot_action_heatmap  # noqa: E402

ACTIONS = {0: "noop", 1: "left engine", 2: "main engine", 3: "right engine"}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--max-step", type=int, default=400, help="clip the time axis (episodes last up to 1000)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: a new run folder)")
    args = p.parse_args(argv)
    args.out = output_folder(args.out)
    for quality in ("random", "medium", "expert"):
        ds = as_dataset(f"lunarlander-discrete-{quality}-v0")
        steps = np.concatenate([np.arange(1, b - a + 1) for a, b in ds.episode_bounds()])
        keep = steps <= args.max_step
        sub = ds.subset(keep)
        plot_action_heatmap(
            sub,
            time_step=steps[keep],
            condition=lambda o: np.where(o[:, 0] < 0, "left of pad (x < 0)", "right of pad (x >= 0)"),
            action_names=ACTIONS,
            title=f"lunarlander-discrete-{quality}-v0: share of each action per time step",
            path=str(args.out / f"coverage-discrete-{quality}.png"),
        )
        print(f"wrote {args.out / f'coverage-discrete-{quality}.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
