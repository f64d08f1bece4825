"""Tables, importances and plots of the Optuna studies, from their journals alone (no training).

::

    python benchmarks/optuna/report.py                 # every journal in benchmarks/results/optuna/
    python benchmarks/optuna/report.py --out DIR       # another results folder (as run_studies.py --out)

Per study ``S`` (journal ``S.log``) it writes ``S-trials.csv`` / ``S-trials.md`` (one row per trial: state,
value, parameters, per-seed scores, spread over seeds, minutes), ``S-history.png`` (Optuna's optimisation
history) and ``S-importance.png`` (fANOVA parameter importances, :func:`optuna.importance.get_param_importances`),
and ``README.md`` sums them up: best value and parameters, the YAML's (thesis's) trial against the best one
measured against the spread over seeds, importances, and for the HVAC study the Spearman rank correlation
between the offline objective and the online 2017 return (``S-online.csv``, written by ``run_studies.py``).
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only, no display
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import optuna  # noqa: E402
import pandas as pd  # noqa: E402
from optuna.trial import FrozenTrial, TrialState  # noqa: E402
from scipy.stats import spearmanr  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from sb3_offline.zoo.storage import make_storage  # noqa: E402

RESULTS = REPO / "benchmarks" / "results" / "optuna"
PARAMS = ("alpha", "learning_rate", "policy_delay")


def per_seed_scores(trial: FrozenTrial) -> list[float]:
    """Every seed's share of the trial's value: its score (online: mean return of its last evaluations;
    offline: minus its TD error), summed over the datasets of a multi-dataset trial. The value is their mean."""
    attrs = trial.user_attrs
    if "mean_return_per_seed" in attrs:
        return [float(v) for v in attrs["mean_return_per_seed"]]
    if "validation_td_error_per_seed" in attrs:
        return [-float(v) for v in attrs["validation_td_error_per_seed"]]
    labels = list(attrs.get("value_per_dataset", {}))
    if labels:
        key = "mean_return_per_seed" if f"{labels[0]}/mean_return_per_seed" in attrs else "validation_td_error_per_seed"
        sign = 1.0 if key == "mean_return_per_seed" else -1.0
        return [sign * float(sum(v)) for v in zip(*(attrs[f"{label}/{key}"] for label in labels), strict=True)]
    return []


def d4rl_mean(trial: FrozenTrial) -> float:
    """Mean over seeds of the D4RL score (summed over the datasets of a multi-dataset trial); NaN without one."""
    attrs = trial.user_attrs
    if "d4rl_score_per_seed" in attrs:
        return float(np.mean(attrs["d4rl_score_per_seed"]))
    labels = list(attrs.get("value_per_dataset", {}))
    if labels and all(f"{label}/d4rl_score_per_seed" in attrs for label in labels):
        return float(sum(np.mean(attrs[f"{label}/d4rl_score_per_seed"]) for label in labels))
    return float("nan")


def trials_frame(study: optuna.Study, online: pd.DataFrame | None = None) -> pd.DataFrame:
    """One row per trial (all states): number, state, value, parameters, seed spread, D4RL, minutes, online return."""
    rows = []
    for t in study.trials:
        scores = per_seed_scores(t)
        minutes = (t.datetime_complete - t.datetime_start).total_seconds() / 60 if t.datetime_complete else np.nan
        row: dict[str, Any] = {
            "trial": t.number,
            "state": t.state.name,
            "value": t.value,
            **{p: t.params.get(p) for p in PARAMS},
            "seeds": " ".join(map(str, t.user_attrs.get("seeds", []))),
            "per_seed": " ".join(f"{s:.4g}" for s in scores),
            "seed_std": float(np.std(scores, ddof=1)) if len(scores) > 1 else np.nan,
            "d4rl": d4rl_mean(t),
            "yaml": bool(t.user_attrs.get("enqueued")),
            "minutes": minutes,
        }
        for label, value in t.user_attrs.get("value_per_dataset", {}).items():
            row[f"value[{label}]"] = value
        rows.append(row)
    frame = pd.DataFrame(rows)
    if online is not None and len(frame):
        means = online.groupby("trial")["mean_12m"].agg(["mean", "std", "count"])
        frame["online_2017"] = frame["trial"].map(means["mean"])
        frame["online_2017_std"] = frame["trial"].map(means["std"])
    if frame["d4rl"].isna().all():
        frame = frame.drop(columns="d4rl")
    return frame


def _md_table(frame: pd.DataFrame) -> str:
    def cell(v: Any) -> str:
        if isinstance(v, float):
            return "" if np.isnan(v) else (f"{v:.3g}" if abs(v) < 1e-2 else f"{v:.2f}")
        return str(v)

    lines = ["| " + " | ".join(frame.columns) + " |", "|" + "---|" * len(frame.columns)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in frame.itertuples(index=False)]
    return "\n".join(lines) + "\n"


def importances(study: optuna.Study) -> dict[str, float]:
    """fANOVA importances (Optuna's default evaluator, seeded); ``{}`` when there are too few complete trials."""
    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if len(complete) < 2:
        return {}
    evaluator = optuna.importance.FanovaImportanceEvaluator(seed=0)
    return optuna.importance.get_param_importances(study, evaluator=evaluator)


def plots(study: optuna.Study, out: Path, has_importance: bool) -> list[str]:
    """Optuna's optimisation-history and importance plots (matplotlib) as PNGs; returns the file names."""
    written = []
    ax = optuna.visualization.matplotlib.plot_optimization_history(study)
    ax.set_title(f"{study.study_name}: optimisation history")
    ax.figure.tight_layout()
    ax.figure.savefig(out / f"{study.study_name}-history.png", dpi=110)
    plt.close(ax.figure)
    written.append(f"{study.study_name}-history.png")
    if has_importance:
        evaluator = optuna.importance.FanovaImportanceEvaluator(seed=0)
        ax = optuna.visualization.matplotlib.plot_param_importances(study, evaluator=evaluator)
        ax.set_title(f"{study.study_name}: parameter importances (fANOVA)", loc="left")
        ax.figure.tight_layout()
        ax.figure.savefig(out / f"{study.study_name}-importance.png", dpi=110)
        plt.close(ax.figure)
        written.append(f"{study.study_name}-importance.png")
    return written


def compare_yaml(frame: pd.DataFrame) -> dict[str, Any]:
    """The YAML (thesis) trial against the best one: difference of values vs the spread over seeds.

    "within noise" when the best trial's lead is at most the larger of the two trials' standard deviations
    over seeds (one seed's spread, not the standard error of the 3-seed mean: a quick study cannot rank
    configurations closer than that).
    """
    done = frame[frame["state"] == "COMPLETE"]
    if done.empty:
        return {}
    best = done.loc[done["value"].idxmax()]
    yaml_rows = done[done["yaml"]]
    result: dict[str, Any] = {"best_trial": int(best["trial"]), "best_value": float(best["value"]),
                              "best_seed_std": float(best["seed_std"])}  # fmt: skip
    result["best_params"] = {p: (int(best[p]) if p == "policy_delay" else float(best[p])) for p in PARAMS}
    if not yaml_rows.empty:
        y = yaml_rows.iloc[0]
        noise = float(np.nanmax([best["seed_std"], y["seed_std"]]))
        result.update(yaml_trial=int(y["trial"]), yaml_value=float(y["value"]), yaml_seed_std=float(y["seed_std"]))
        result["yaml_params"] = {p: (int(y[p]) if p == "policy_delay" else float(y[p])) for p in PARAMS}
        result["lead_over_yaml"] = float(best["value"] - y["value"])
        result["within_noise"] = bool(result["lead_over_yaml"] <= noise)
    return result


def online_ranking(frame: pd.DataFrame) -> dict[str, Any]:
    """Spearman rank correlation between the offline objective and the online 2017 return over complete trials,
    and where the offline choice ranks online."""
    done = frame[(frame["state"] == "COMPLETE") & frame["online_2017"].notna()]
    if len(done) < 3:
        return {"n": len(done)}
    rho, p = spearmanr(done["value"], done["online_2017"])
    chosen = done.loc[done["value"].idxmax()]
    online_rank = int((done["online_2017"] > chosen["online_2017"]).sum()) + 1
    best_online = done.loc[done["online_2017"].idxmax()]
    yaml_rows = done[done["yaml"]]
    yaml_online = {}
    if not yaml_rows.empty:
        y = yaml_rows.iloc[0]
        yaml_online = {
            "yaml_online_2017": float(y["online_2017"]),
            "yaml_online_rank": int((done["online_2017"] > y["online_2017"]).sum()) + 1,
        }
    return {
        **yaml_online,
        "n": len(done),
        "spearman_rho": float(rho),
        "p_value": float(p),
        "offline_choice": int(chosen["trial"]),
        "offline_choice_online_2017": float(chosen["online_2017"]),
        "offline_choice_online_rank": online_rank,
        "online_best_trial": int(best_online["trial"]),
        "online_best_2017": float(best_online["online_2017"]),
    }


def report_study(journal: Path, out: Path, cpu: pd.DataFrame | None) -> dict[str, Any]:
    """Write the files of one study; returns its summary (also written as ``<study>-summary.json``)."""
    storage = make_storage(str(journal))
    (name,) = optuna.get_all_study_names(storage)
    study = optuna.load_study(study_name=name, storage=storage)
    online_file = out / f"{name}-online.csv"
    online = pd.read_csv(online_file) if online_file.exists() else None
    frame = trials_frame(study, online)
    frame.to_csv(out / f"{name}-trials.csv", index=False)
    (out / f"{name}-trials.md").write_text(_md_table(frame))
    imp = importances(study)
    summary: dict[str, Any] = {
        "study": name,
        "protocol": study.user_attrs.get("protocol", ""),
        "objective": study.user_attrs.get("objective", ""),
        # {dataset: sha256 of its transitions}; absent from journals written before run_studies.py recorded it
        "datasets_sha256": study.user_attrs.get("datasets_sha256"),
        "n_complete": int((frame["state"] == "COMPLETE").sum()) if len(frame) else 0,
        "n_trials": len(frame),
        "importances": imp,
        **(compare_yaml(frame) if len(frame) else {}),
    }
    if cpu is not None and len(cpu):
        rows = cpu[cpu["study"] == name]
        summary["cpu_minutes"] = round(float(rows["cpu_s"].sum()) / 60, 1)
        summary["wall_minutes"] = round(float(rows["wall_s"].sum()) / 60, 1)
    if online is not None:
        summary["online"] = online_ranking(frame)
    summary["plots"] = plots(study, out, bool(imp)) if summary["n_complete"] else []
    (out / f"{name}-summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def readme(summaries: list[dict[str, Any]]) -> str:
    """``README.md`` of the results folder: one row per study, then the details."""
    lines = [
        "# Optuna studies (quick protocol)",
        "",
        "Written by `python benchmarks/optuna/report.py` from the journals (`*.log`); the studies are run by",
        '`python benchmarks/optuna/run_studies.py` (see docs/zoo.md, "Tuned with Optuna"). Quick protocol:',
        "5,000 gradient steps per seed, not the thesis's 10^6; each trial = 3 seeds in one batch, value = their mean.",
        "",
        "| study | objective | trials (complete) | CPU min | best value (seed std) | best alpha / lr / p-freq "
        "| YAML (thesis) trial value (seed std) | best - YAML | verdict |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s in summaries:
        bp = s.get("best_params", {})
        params = f"{bp['alpha']:.2f} / {bp['learning_rate']:.2e} / {bp['policy_delay']}" if bp else ""
        verdict = ""
        if "within_noise" in s:
            verdict = "thesis values within noise of the best" if s["within_noise"] else "best beats the thesis values"
        yaml_v = f"{s['yaml_value']:.3f} ({s['yaml_seed_std']:.3f})" if "yaml_value" in s else ""
        best_v = f"{s['best_value']:.3f} ({s['best_seed_std']:.3f})" if "best_value" in s else ""
        lead = f"{s['lead_over_yaml']:+.3f}" if "lead_over_yaml" in s else ""
        lines.append(
            f"| {s['study']} | {s['objective']} | {s['n_trials']} ({s['n_complete']}) | {s.get('cpu_minutes', '')} "
            f"| {best_v} | {params} | {yaml_v} | {lead} | {verdict} |"
        )
    for s in summaries:
        lines += ["", f"## {s['study']}", "", f"Protocol: {s['protocol']}.", ""]
        data = s.get("datasets_sha256")
        if data:
            lines += [
                "Data (sha256 of the transitions): " + ", ".join(f"{k} `{v[:12]}`" for k, v in data.items()) + ".",
                "",
            ]
        else:
            lines += ["Data: not recorded (a journal from before run_studies.py recorded it).", ""]
        if s["importances"]:
            lines.append("fANOVA importances: " + ", ".join(f"{k} {v:.2f}" for k, v in s["importances"].items()) + ".")
        if "online" in s and "spearman_rho" in s["online"]:
            o = s["online"]
            lines.append(
                f"Online 2017 ranking ({o['n']} trials): Spearman rho(offline objective, 2017 12-month mean return) = "
                f"{o['spearman_rho']:.2f} (p = {o['p_value']:.2f}); the offline objective's choice (trial "
                f"{o['offline_choice']}) ranks {o['offline_choice_online_rank']} of {o['n']} online "
                f"({o['offline_choice_online_2017']:.2f}; the online best, trial {o['online_best_trial']}: "
                f"{o['online_best_2017']:.2f})."
            )
            if "yaml_online_2017" in o:
                lines.append(
                    f"The YAML's (thesis's) values rank {o['yaml_online_rank']} of {o['n']} online "
                    f"({o['yaml_online_2017']:.2f})."
                )
        lines += ["", f"Trials: [{s['study']}-trials.md]({s['study']}-trials.md)."]
        lines += [f"![{p}]({p})" for p in s["plots"]]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=RESULTS, help="results folder with the journals")
    args = parser.parse_args(argv)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)  # the matplotlib plots are "experimental"
    cpu_file = args.out / "cpu.csv"
    cpu = pd.read_csv(cpu_file) if cpu_file.exists() else None
    summaries = [report_study(journal, args.out, cpu) for journal in sorted(args.out.glob("*.log"))]
    (args.out / "README.md").write_text(readme(summaries))
    for s in summaries:
        print(json.dumps({k: v for k, v in s.items() if k != "plots"}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
