"""Find the exploration with which the medium behaviour agent matches the thesis's medium D4RL score.

Usage::

    python benchmarks/lunarlander/calibrate_thesis.py --variant discrete --values 0.3 0.4 0.5 \
        --out benchmarks/lunarlander/results/thesis-calibration-discrete.json

For each value (epsilon of the epsilon-greedy DDQN, or Gaussian action-noise std of TD3) the agent saved at the
first mean10 >= 100 (``<cache>/agents/lunarlander-<variant>-medium.zip``) collects ``--n-transitions``
transitions; the mean return of the completed episodes is turned into a D4RL score with the reference scores of
the default random / expert datasets in the cache (or ``--ref-min`` / ``--ref-max``). The chosen value goes into
``sb3_offline_lunarlander.generate.THESIS_MEDIUM_EXPLORATION``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _output import output_path  # noqa: E402

from sb3_offline.common.threads import add_threads_argument, set_num_threads  # noqa: E402
from sb3_offline.datasets import d4rl_score, load_npz  # noqa: E402
from sb3_offline.datasets.registry import cache_dir  # noqa: E402
from sb3_offline_lunarlander.generate import THESIS_MEDIUM_D4RL, collect_quality, dataset_id  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--variant", choices=["discrete", "continuous"], default="discrete")
    p.add_argument("--values", type=float, nargs="+", required=True, help="epsilons / action-noise stds to try")
    p.add_argument("--n-transitions", type=int, default=100_000, help="per value")
    p.add_argument(
        "--agent",
        choices=["medium", "expert"],
        default="medium",
        help="the saved agent that collects (expert: "
        "an estimate of the expert reference score before the expert dataset exists)",
    )
    p.add_argument("--n-envs", type=int, default=32)
    p.add_argument("--seed", type=int, default=7000, help="collection seed (not the datasets' seeds)")
    p.add_argument("--cache", type=Path, default=None, help="folder of agents/ and the default datasets")
    p.add_argument("--ref-min", type=float, default=None, help="random reference return (default: the dataset's)")
    p.add_argument("--ref-max", type=float, default=None, help="expert reference return (default: the dataset's)")
    p.add_argument("--out", default=None, help="JSON file (default: a new run folder)")
    add_threads_argument(p, default="1")
    args = p.parse_args(argv)
    set_num_threads(args.threads)
    cache = args.cache or cache_dir()
    refs = {}
    for name, quality, given in (("ref_min", "random", args.ref_min), ("ref_max", "expert", args.ref_max)):
        if given is None:
            given = load_npz(cache / f"{dataset_id(args.variant, quality)}.npz").metadata["behavior_score"]
        refs[name] = given
    target = THESIS_MEDIUM_D4RL[args.variant]
    results = []
    for value in args.values:
        ds = collect_quality(
            args.variant, args.agent, cache / "agents", args.n_transitions, args.seed, value, args.n_envs, False, {}
        )
        m = ds.metadata
        n_ep = int(m["behavior_episodes"])
        score = float(d4rl_score(m["behavior_score"], refs["ref_min"], refs["ref_max"]))
        se = 100.0 * float(m["behavior_score_std"]) / np.sqrt(max(n_ep, 1)) / (refs["ref_max"] - refs["ref_min"])
        results.append(
            {
                "exploration": value,
                "behavior_score": float(m["behavior_score"]),
                "behavior_score_std": float(m["behavior_score_std"]),
                "completed_episodes": n_ep,
                "d4rl_score": score,
                "d4rl_standard_error": se,
            }
        )
        print(f"{args.variant} exploration {value:g}: D4RL {score:.2f} ± {se:.2f} (SE, {n_ep} episodes)", flush=True)
    best = min(results, key=lambda r: abs(r["d4rl_score"] - target))
    out = output_path(args.out, f"thesis-calibration-{args.variant}.json")
    record = {"variant": args.variant, "agent": args.agent, "target_d4rl": target, **refs}
    record["n_transitions"] = args.n_transitions
    record.update({"seed": args.seed, "results": results, "closest": best["exploration"]})
    out.write_text(json.dumps(record, indent=2))
    print(f"closest to the thesis's {target:g}: exploration {best['exploration']:g} -> {out}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
