"""Generate the LunarLander-v3 random / medium / expert datasets of thesis §5.1.3 (Tables 5.4-5.5).

Examples::

    python benchmarks/lunarlander/make_datasets.py --variant discrete            # 10^6 transitions each
    python benchmarks/lunarlander/make_datasets.py --variant both --quick        # CI smoke test
    python benchmarks/lunarlander/make_datasets.py --variant continuous --n-transitions 200000 --out DIR
    python benchmarks/lunarlander/make_datasets.py --variant discrete --thesis   # + the thesis-matched medium
    # the same in parallel processes, one dataset each, then the reference scores:
    python benchmarks/lunarlander/make_datasets.py --variant discrete --collect random     # (and medium, expert, ...)
    python benchmarks/lunarlander/make_datasets.py --variant discrete --finalize random medium expert

Datasets go to the registry cache (``$SB3_OFFLINE_CACHE`` or ``~/.cache/sb3_offline``, ``quick/`` in
quick mode) unless ``--out`` is given, so ``load_dataset("lunarlander-discrete-medium-v0")`` finds them.
The behaviour agents are saved under ``<out>/agents/``; a summary with scores and timings is written to
``<out>/lunarlander-<variant>-summary.json`` and copied to ``--results`` (default next to this script).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _output import output_folder  # noqa: E402

import sb3_offline_lunarlander as lunarlander  # noqa: E402
from sb3_offline.common.threads import add_threads_argument, set_num_threads  # noqa: E402
from sb3_offline.datasets.registry import cache_dir  # noqa: E402
from sb3_offline_lunarlander.agents import DDQN_EXPLORATION_STEPS, DEFAULT_MAX_TIMESTEPS, ship_agents  # noqa: E402
from sb3_offline_lunarlander.collection import COLLECTION_ENVS, MEMBERS, collect_member  # noqa: E402
from sb3_offline_lunarlander.generate import finalize, make_thesis_medium  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--variant", choices=["discrete", "continuous", "both"], default="both")
    p.add_argument("--n-transitions", type=int, default=None, help="per dataset (default 10^6, quick 2000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quick", action="store_true", help="tiny training and datasets for smoke tests")
    p.add_argument(
        "--epsilon",
        type=float,
        default=None,
        help="exploration while collecting medium/expert: epsilon (discrete) or Gaussian action-noise "
        "std (continuous); default: the agent's training-time exploration (0.1); 0 = greedy",
    )
    p.add_argument(
        "--max-timesteps",
        type=int,
        default=DEFAULT_MAX_TIMESTEPS,
        help=f"cap on behaviour-agent training (DDQN's epsilon decays over {DDQN_EXPLORATION_STEPS:,} steps "
        "whatever the cap)",
    )
    p.add_argument("--max-train-minutes", type=float, default=None, help="wall-clock cap on agent training")
    p.add_argument(
        "--n-envs", type=int, default=COLLECTION_ENVS, help="parallel envs while collecting (part of the data)"
    )
    p.add_argument("--out", type=Path, default=None, help="output directory (default: the registry cache)")
    p.add_argument(
        "--results",
        type=Path,
        default=None,
        help="where the summaries are copied (default: a new run folder; committed: benchmarks/lunarlander/results)",
    )
    # the behaviour agents' nets are small: one thread is as fast (sb3_offline.common.threads.SMALL_MATMUL_MACS)
    add_threads_argument(p, default="1")
    p.add_argument("--retrain", action="store_true", help="retrain agents even if saved ones exist")
    p.add_argument(
        "--collect",
        choices=list(MEMBERS),
        default=None,
        help="only collect this dataset into <out>/staging/ (random needs no agent; medium/expert/medium-thesis "
        "need the saved agent), so that several processes can collect a variant's datasets in parallel; "
        "then run with --finalize",
    )
    p.add_argument(
        "--finalize",
        nargs="+",
        choices=list(MEMBERS),
        default=None,
        help="only give these staged datasets their reference scores and save them under their ids",
    )
    p.add_argument(
        "--thesis", action="store_true", help="also make the thesis-matched medium dataset (after the variant's)"
    )
    p.add_argument(
        "--thesis-exploration",
        type=float,
        default=None,
        help="exploration of the thesis-matched medium dataset (default: THESIS_MEDIUM_EXPLORATION)",
    )
    p.add_argument(
        "--ship",
        action="store_true",
        help="after generating, copy the seed-0 agents into the package (sb3_offline_lunarlander/behaviour_agents/)",
    )
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)

    set_num_threads(args.threads)
    out = args.out or cache_dir(quick=args.quick)
    n = args.n_transitions or (2_000 if args.quick else lunarlander.DEFAULT_N_TRANSITIONS)
    variants = lunarlander.VARIANTS if args.variant == "both" else (args.variant,)
    if args.collect or args.finalize:
        for variant in variants:
            if args.collect:
                value = args.thesis_exploration if args.collect == "medium-thesis" else args.epsilon
                ds = collect_member(
                    variant, args.collect, out, n, args.seed, args.quick, value, args.n_envs, not args.no_progress
                )
                print(f"[make_datasets] staged {variant} {args.collect}: behaviour {ds.metadata['behavior_score']:.2f}")
            if args.finalize:
                for member, ds in finalize(variant, out, tuple(args.finalize)).items():
                    m = ds.metadata
                    print(f"  {member:13s} behaviour={m['behavior_score']:.2f} D4RL={m['d4rl_score']:.2f}", flush=True)
        return 0
    for variant in variants:
        t0 = time.time()
        print(f"[make_datasets] {variant}: n={n} seed={args.seed} quick={args.quick} out={out}", flush=True)
        datasets = lunarlander.make_datasets(
            variant,
            out,
            n_transitions=n,
            seed=args.seed,
            quick=args.quick,
            epsilon=args.epsilon,
            n_envs=args.n_envs,
            max_timesteps=args.max_timesteps,
            progress_bar=not args.no_progress,
            retrain=args.retrain,
            max_train_seconds=None if args.max_train_minutes is None else 60.0 * args.max_train_minutes,
        )
        for quality, ds in datasets.items():
            m = ds.metadata
            print(
                f"  {quality:7s} size={len(ds)} episodes={ds.n_episodes} behaviour={m['behavior_score']:.2f} "
                f"D4RL={m['d4rl_score']:.2f}",
                flush=True,
            )
        args.results = output_folder(args.results)
        suffix = "-quick" if args.quick else ""
        summary = out / f"lunarlander-{variant}-summary.json"
        shutil.copy(summary, args.results / f"lunarlander-{variant}{suffix}-summary.json")
        if args.thesis:
            ds = make_thesis_medium(
                variant,
                out,
                n,
                args.seed,
                args.quick,
                args.n_envs,
                not args.no_progress,
                exploration=args.thesis_exploration,
            )
            print(f"  medium-thesis D4RL={ds.metadata['d4rl_score']:.2f}", flush=True)
            name = f"lunarlander-{variant}-medium-thesis-summary.json"
            shutil.copy(out / name, args.results / name.replace("-summary", f"{suffix}-summary"))
        if args.ship:
            for path in ship_agents(variant, out / "agents"):
                print(f"[make_datasets] shipped {path}", flush=True)
        print(f"[make_datasets] {variant} done in {time.time() - t0:.0f} s", flush=True)
        print(json.dumps(json.loads(summary.read_text())["seconds"]), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
