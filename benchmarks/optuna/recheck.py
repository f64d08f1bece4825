"""Does a quick study's choice hold up when trained longer? The best trial against the YAML's (thesis's) values.

::

    python benchmarks/optuna/recheck.py lunar-discrete-medium --steps 30000
    python benchmarks/optuna/recheck.py lunar-continuous-medium-td3bc --steps 30000 --seeds 0 1 2
    python benchmarks/optuna/recheck.py lunar-discrete-sum --steps 20000

A study of ``run_studies.py`` ranks hyperparameters after 5,000 gradient steps; the thesis trains 10^6. This
trains the study's best parameters and the YAML entry's next to each other for ``--steps`` on the study's
dataset, the same seeds for both, with ``sb3_offline.train_many`` (one batch per policy delay: it is shared
inside a batch), evaluates every ``steps / 10`` steps on 5 episodes (episode ``j`` from ``reset(seed=j)``, as
the study) and scores each seed by the mean return of its last 5 evaluations (the study's objective).
Writes ``<out>/<study>-recheck-<steps>.json`` (per-seed scores and curves) and prints a line per config.
A summed study (``lunar-discrete-sum``) trains both on each of its datasets and sums a seed's scores over
them, as its objective does. Online LunarLander studies only (not the HVAC study: its objective is offline).
"""

from __future__ import annotations

import argparse
import ast
import functools
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
import yaml

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:  # run as a script from anywhere
    sys.path.insert(0, str(REPO))

from benchmarks.blocks import write_block  # noqa: E402
from benchmarks.optuna.run_studies import DATA_ATTR, RESULTS, STUDIES, Study, dataset_sources  # noqa: E402
from sb3_offline import TD3BC, TD4BC, OfflineDataset, as_dataset, train_many  # noqa: E402
from sb3_offline.common.atomic import atomic_write_text  # noqa: E402
from sb3_offline.common.compare import paired  # noqa: E402

ALGOS = {"td3bc": TD3BC, "td4bc": TD4BC}
TUNED = ("alpha", "learning_rate", "policy_delay")
#: YAML keys that are not constructor arguments (rl-zoo3's own, or set here)
NOT_ARGUMENTS = {"n_timesteps", "policy", "dataset", "env_kwargs", "normalize", *TUNED}
N_EVALUATIONS, EVAL_EPISODES, FINAL_EVALS = 10, 5, 5  # the study's protocol (run_studies.Protocol)


def policy_kwargs(text: str) -> dict[str, Any]:
    """rl-zoo3's ``"dict(net_arch=[256, 256])"`` as a dict, read with ``ast`` (literals only, nothing run)."""
    node = ast.parse(text, mode="eval").body
    is_dict = isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict"
    if not is_dict or node.args:
        raise ValueError(f"policy_kwargs {text!r}: expected dict(key=literal, ...)")
    return {kw.arg: ast.literal_eval(kw.value) for kw in node.keywords}


def yaml_entry(study: Study) -> dict[str, Any]:
    """The study's YAML entry (``hyperparams/<algo>.yml``, key ``conf_key``)."""
    entries = yaml.safe_load((REPO / "hyperparams" / f"{study.algo}.yml").read_text())
    return entries[study.conf_key]


def shared_hyperparams(entry: dict[str, Any]) -> dict[str, Any]:
    """The entry's constructor arguments other than the tuned ones."""
    kwargs = {k: v for k, v in entry.items() if k not in NOT_ARGUMENTS}
    if isinstance(kwargs.get("policy_kwargs"), str):
        kwargs["policy_kwargs"] = policy_kwargs(kwargs["policy_kwargs"])
    return kwargs


def score(returns: Sequence[float]) -> float:
    """A seed's score: the mean return of its last ``FINAL_EVALS`` evaluations."""
    return float(np.mean(returns[-FINAL_EVALS:]))


def _train_configs(
    study: Study,
    configs: dict[str, dict[str, Any]],
    entry: dict[str, Any],
    data: OfflineDataset,
    steps: int,
    eval_freq: int,
    seeds: list[int],
    device: str,
) -> dict[str, dict[str, Any]]:
    """Trains every config of ``configs`` on the dataset ``data`` for ``steps``, evaluated every ``eval_freq``,
    the same ``seeds`` for each (one ``train_many`` batch per policy delay); returns per config its per-seed
    scores and return curves."""
    env_kwargs = {"continuous": study.env == "LunarLanderContinuous-v3"}
    env_id = "LunarLander-v3"  # the continuous variant is LunarLander-v3(continuous=True)
    by_delay: dict[int, list[str]] = {}
    for name, params in configs.items():
        by_delay.setdefault(int(params["policy_delay"]), []).append(name)
    out: dict[str, dict[str, Any]] = {}
    for delay, names in sorted(by_delay.items()):
        runs = [(name, seed) for name in names for seed in seeds]
        batch = train_many(
            ALGOS[study.algo],
            data,
            [seed for _, seed in runs],
            steps,
            alpha=[float(configs[name]["alpha"]) for name, _ in runs],
            learning_rate=[float(configs[name]["learning_rate"]) for name, _ in runs],
            eval_env=functools.partial(gym.make, env_id, **env_kwargs),
            eval_freq=eval_freq,
            n_eval_episodes=EVAL_EPISODES,
            eval_seed=0,
            progress_bar=True,  # plain progress lines in a log file
            device=device,
            **{**shared_hyperparams(entry), "policy_delay": delay},
        )
        for name in names:
            curves = [ev for (n, _), ev in zip(runs, batch.evaluations, strict=True) if n == name]
            out[name] = {
                "per_seed": [score(ev["mean_return"]) for ev in curves],
                "curve_steps": [int(s) for s in curves[0]["steps"]],
                "curves": [[float(r) for r in ev["mean_return"]] for ev in curves],
            }
    return out


def recheck(study: Study, steps: int, seeds: list[int], out: Path, device: str = "cpu") -> dict[str, Any]:
    """Trains the best and the YAML parameters of ``study`` for ``steps`` and returns (and writes) the result.

    A summed study (``study.datasets``) trains both on each of its datasets; a seed's score is then the sum over
    the datasets of its per-dataset scores, as the study's objective, and ``per_dataset`` keeps the parts.
    Refuses data other than the study's (the summary's ``datasets_sha256``, where the study recorded it).
    """
    if study.objective != "online" or study.hvac_zone:
        raise ValueError(f"{study.name}: only online LunarLander studies can be rechecked")
    summary_path = out / f"{study.name}-summary.json"
    summary = json.loads(summary_path.read_text())
    configs = {"best": summary["best_params"], "yaml": summary["yaml_params"]}
    entry = yaml_entry(study)
    sources = dataset_sources(study)
    eval_freq = max(1, steps // N_EVALUATIONS)
    summed = f", summed over the {len(sources)} datasets" if len(sources) > 1 else ""
    result: dict[str, Any] = {
        "study": study.name,
        "steps": steps,
        "seeds": seeds,
        "datasets": sources,
        "protocol": f"eval every {eval_freq} steps on {EVAL_EPISODES} episodes (reset(seed=j)), score = mean "
        f"return of the last {FINAL_EVALS}{summed}",
        "configs": {},
    }
    if len(sources) == 1:
        result["dataset"] = sources[0]
    datasets = {source: as_dataset(source) for source in sources}
    result[DATA_ATTR] = {source: data.fingerprint() for source, data in datasets.items()}
    recorded = summary.get(DATA_ATTR)
    if recorded is not None and recorded != result[DATA_ATTR]:
        raise ValueError(
            f"{summary_path}: the study ran on other transitions than the datasets now give (sha256 recorded "
            f"{recorded}, now {result[DATA_ATTR]}); rerun the study first (benchmarks/optuna/run_studies.py)"
        )
    t0 = time.perf_counter()
    parts = {
        source: _train_configs(study, configs, entry, data, steps, eval_freq, seeds, device)
        for source, data in datasets.items()
    }
    for name, params in configs.items():
        per_seed = [float(v) for v in np.sum([parts[src][name]["per_seed"] for src in sources], axis=0)]
        cfg: dict[str, Any] = {
            "params": params,
            "study_value": summary["best_value" if name == "best" else "yaml_value"],
            "per_seed": per_seed,
            "mean": float(np.mean(per_seed)),
            "seed_std": float(np.std(per_seed, ddof=1)) if len(per_seed) > 1 else 0.0,
        }
        if len(sources) == 1:
            cfg.update({k: parts[sources[0]][name][k] for k in ("curve_steps", "curves")})
        else:
            cfg["per_dataset"] = {src: parts[src][name] for src in sources}
        result["configs"][name] = cfg
    result["wall_seconds"] = round(time.perf_counter() - t0, 1)
    best, ref = result["configs"]["best"], result["configs"]["yaml"]
    result["lead_of_best"] = best["mean"] - ref["mean"]
    result["best_still_ahead"] = bool(result["lead_of_best"] > 0)
    path = out / f"{study.name}-recheck-{steps}.json"
    atomic_write_text(path, json.dumps(result, indent=2) + "\n")
    return result


BLOCK_BEGIN = "<!-- optuna-recheck: begin (written by benchmarks/optuna/recheck.py --docs from its JSON files) -->"
BLOCK_END = "<!-- optuna-recheck: end -->"


def markdown(out: Path = RESULTS) -> str:
    """The rechecks in ``out`` as one table: each config's score over its seeds and the paired comparison of the
    study's top trial with the YAML's values (the same seeds), with the seeds named; generated, never typed."""
    lines = [
        "| study | steps | seeds | top trial's values | YAML values | top trial − YAML (95 % paired t) |",
        "|---|---|---|---|---|---|",
    ]
    for path in sorted(out.glob("*-recheck-*.json")):
        result = json.loads(path.read_text())
        best, ref = result["configs"]["best"], result["configs"]["yaml"]
        seeds = result["seeds"]
        c = paired(dict(zip(seeds, best["per_seed"], strict=True)), dict(zip(seeds, ref["per_seed"], strict=True)))
        cells = [
            f"`{result['study']}`",
            f"{result['steps']:,}",
            ", ".join(map(str, seeds)),
            f"{best['mean']:.1f} ± {np.std(best['per_seed']):.1f}",
            f"{ref['mean']:.1f} ± {np.std(ref['per_seed']):.1f}",
            c.cell(1),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return (
        "Scores: the study's objective (mean return of the last 5 evaluations, summed over the datasets of a summed "
        "study), mean ± std over the seeds. A study's top trial rests on the 3 seeds its trials were scored on; "
        "none was rechecked over 5 seeds, so no file calls it best.\n\n" + "\n".join(lines)
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("study", nargs="?", choices=sorted(STUDIES))
    parser.add_argument(
        "--docs", type=Path, action="append", default=[], metavar="MD",
        help="only rewrite the optuna-recheck block of this markdown file from the recheck JSONs (repeatable)",
    )  # fmt: skip
    parser.add_argument("--steps", type=int, default=30_000, help="gradient steps per run (the study: 5,000)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="seeds, shared by both configs")
    parser.add_argument("--out", type=Path, default=RESULTS, help="the studies' results folder")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args(argv)
    if args.docs:
        for doc in args.docs:
            print(f"wrote {write_block(doc, BLOCK_BEGIN, BLOCK_END, markdown(args.out))}")
        return 0
    if args.study is None:
        parser.error("name a study (or --docs MD)")
    if args.steps < N_EVALUATIONS:
        parser.error(f"--steps must be at least {N_EVALUATIONS}")
    th.set_num_threads(args.threads)
    result = recheck(STUDIES[args.study], args.steps, args.seeds, args.out)
    for name, cfg in result["configs"].items():
        params = ", ".join(f"{k} {cfg['params'][k]:.3g}" for k in TUNED)
        print(
            f"{args.study} {name} ({params}): {args.steps} steps {cfg['mean']:.1f} (seed std {cfg['seed_std']:.1f}); "
            f"at 5k in the study {cfg['study_value']:.1f}"
        )
        for source, part in cfg.get("per_dataset", {}).items():
            values = ", ".join(f"{v:.1f}" for v in part["per_seed"])
            print(f"  {source}: {np.mean(part['per_seed']):.1f} (per seed {values})")
    print(f"lead of the study's top trial over the YAML's values at {args.steps} steps: {result['lead_of_best']:+.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
