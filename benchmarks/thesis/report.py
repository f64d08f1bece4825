"""``--report``: markdown tables (ours next to the thesis's) and figures, rebuilt from ``rows.jsonl`` alone.

Cells are ``mean ± std (n=k)`` over seeds (numpy's population std, ``ddof=0``; ``n=1`` shows no ±, a cell
with no row shows "–"); a LunarLander "Total" is the sum of the three means ± the sum of the three stds, which
is how the thesis's totals add up (e.g. Table 6.1, alpha 2.5, lr 3e-4: 4.38 + 3.07 + 7.28 = 14.73). Every
comparison a report states is computed (:mod:`sb3_offline.common.compare`): ours vs the thesis by Welch's t, a
TD4-BC row vs the behaviour baseline and a fine-tuned row vs its offline start by paired per-seed differences,
each with its 95 % interval and a verdict ``beats`` / ``ties`` / ``loses``. Rows made from a dirty tree are
left out unless reproduced from their commit (``reproduced.json``, :mod:`benchmarks.thesis.reproduce`) or asked
for (``include_dirty``). Figures (PNG, ``figures/``): learning curves with a mean ± std band and the
behaviour policy's score, ``E_pi Q`` and critic-loss curves, return-delta curves against the behaviour
policy over 2017 (7-episode rolling mean) and winter / summer action heatmaps.
"""

from __future__ import annotations

import os
from collections import defaultdict
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.blocks import read_block, same_block, write_block  # noqa: E402
from hvac_gym.evaluation import YearResult  # noqa: E402
from hvac_gym.offline.plots import plot_action_heatmaps  # noqa: E402
from sb3_offline.common.atomic import atomic_write_text  # noqa: E402
from sb3_offline.common.compare import Comparison, paired, welch  # noqa: E402

from .progress import InFlight, in_flight  # noqa: E402
from .protocols import PROTOCOLS, get_protocol  # noqa: E402
from .store import ResultStore, is_dirty, read_reproduced, safe_name  # noqa: E402
from .tables import (  # noqa: E402
    ALL_TABLES,
    BASELINE_LABEL,
    HVAC_COLUMNS,
    HVAC_TABLES,
    QUALITIES,
    THESIS_BEHAVIOUR_MEDIUM,
    THESIS_HVAC,
    THESIS_HVAC_STEPS,
    THESIS_LUNAR,
    ZONES,
    baseline_run_id,
    finetune_run_id,
    lunar_layout,
    offline_run_id,
    online_run_id,
    steps_label,
)

DOC_BEGIN = "<!-- thesis-report {protocol}: begin (written by --report --docs; edits below are lost) -->"
DOC_END = "<!-- thesis-report {protocol}: end -->"
SMOOTH_EPISODES = 7  # rolling mean of the return-delta curves (one shop week)
TABLE_TITLES = {
    "6.1": "TD4-BC, alpha x learning rate (p-freq 2), D4RL score",
    "6.2": "TD4-BC alpha 5, p-freq x learning rate, D4RL score",
    "6.3": "TD3-BC (LunarLanderContinuous) vs TD4-BC, D4RL score",
    "6.4": "TD4-BC on FQI data, mean 2017 return (12m / last 6m)",
    "6.5": "Fine-tuning TD4-BC on FQI data through 2017",
    "6.6": "TD4-BC on PI-CONST data, mean 2017 return (12m / last 6m)",
    "6.7": "Fine-tuning TD4-BC on PI-CONST data through 2017, and TD4 online",
}


def _stats(values: list[float]) -> tuple[float, float, int]:
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if v.size == 0:
        return float("nan"), float("nan"), 0
    return float(v.mean()), float(v.std()), int(v.size)


def _cell(mean: float, std: float, n: int) -> str:
    """``mean ± std (n=k)``; ``mean (n=1)``; ``–`` without rows."""
    if n == 0:
        return "–"
    if n == 1:
        return f"{mean:.2f} (n=1)"
    return f"{mean:.2f} ± {std:.2f} (n={n})"


def _thesis_cell(thesis: tuple[float, float] | None) -> str:
    return "–" if thesis is None else f"{thesis[0]:.2f} ± {thesis[1]:.2f}"


NOT_IN_PROTOCOL = "thesis protocol only"


class Report:
    """Builds the report of one protocol from its rows.

    :param store: the protocol's results
    :param include_dirty: also count rows made from dirty trees that were not reproduced from their commit
    :param draw: write the figures (False: the same markdown, links included, without drawing; for checks)
    """

    def __init__(self, store: ResultStore, include_dirty: bool = False, draw: bool = True) -> None:
        self.store = store
        self.draw = draw
        reproduced = read_reproduced(store)
        self.all_rows = store.rows()
        self.left_out = [
            r
            for r in self.all_rows
            if is_dirty(r) and not include_dirty and (r["table"], r["commit"]) not in reproduced
        ]
        self.reproduced = reproduced
        excluded = {id(r) for r in self.left_out}
        self.rows = [r for r in self.all_rows if id(r) not in excluded]
        self.by_run: dict[str, list[dict[str, Any]]] = defaultdict(list)
        for row in self.rows:
            self.by_run[row["run_id"]].append(row)
        for rows in self.by_run.values():
            rows.sort(key=lambda r: int(r["seed"]))
        self.figures = store.folder / "figures"
        self._drawn: dict[str, list[Path]] = {}  # table -> its figures, drawn once per report
        self._in_flight: dict[tuple[str, ...], tuple[list[InFlight], list[Path]]] = {}  # tables -> runs, figure
        try:
            self.protocol = get_protocol(store.protocol)
        except ValueError:
            self.protocol = None
        self.n_seeds = len(self.protocol.seeds) if self.protocol else 5

    # ------------------------------------------------------------------ helpers
    def metric(self, run_id: str, key: str) -> tuple[float, float, int]:
        return _stats([r["metrics"].get(key) for r in self.by_run.get(run_id, [])])

    def per_seed(self, run_id: str, key: str) -> dict[int, float]:
        """``{seed: metric}`` of a run's rows (the pairs of :func:`~benchmarks.thesis.compare.paired`)."""
        return {int(r["seed"]): r["metrics"].get(key) for r in self.by_run.get(run_id, [])}

    def covers(self, run: Any) -> bool:
        """Whether this protocol runs ``run`` (``converged`` leaves out the slower learning rates)."""
        rates = self.protocol.lunar_learning_rates if self.protocol else None
        return rates is None or any(abs(run.learning_rate - lr) < 1e-12 for lr in rates)

    def _fig(self, name: str) -> Path:
        return self.figures / f"{safe_name(name)}.png"

    def _save(self, fig: Any, path: Path, dpi: int) -> None:
        """Writes a figure (not with ``draw=False``: the check of a report's text draws nothing)."""
        if self.draw:
            path.parent.mkdir(parents=True, exist_ok=True)
            fig.savefig(path, dpi=dpi)

    # ------------------------------------------------------------------ LunarLander
    def lunar_table(self, table: str) -> str:
        head = ["config"] + [f"{q.capitalize()} {w}" for q in (*QUALITIES[::-1], "total") for w in ("ours", "thesis")]
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        thesis = THESIS_LUNAR[table]
        for label, runs in lunar_layout(table):
            cells = [label]
            means, stds, ns = [], [], []
            for q in QUALITIES[::-1]:  # the thesis's column order: Expert, Medium, Random
                ours = self.metric(runs[q].run_id, "d4rl")
                means.append(ours[0])
                stds.append(ours[1])
                ns.append(ours[2])
                ref = thesis.get(label, {}).get(q)
                ours_text = _cell(*ours) if self.covers(runs[q]) or ours[2] else NOT_IN_PROTOCOL
                if ours[2] and self.rising(runs[q].run_id):
                    ours_text += " ↑"
                cells += [ours_text, _thesis_cell(ref)]
            total = (float(np.sum(means)), float(np.sum(stds)), min(ns)) if min(ns) > 0 else (np.nan, np.nan, 0)
            ref = thesis.get(label, {}).get("total")
            covered = all(self.covers(r) for r in runs.values()) or total[2]
            cells += [_cell(*total) if covered else NOT_IN_PROTOCOL, _thesis_cell(ref)]
            lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines) + self._datasets_line(table)

    def rising(self, run_id: str) -> bool:
        """Whether a run's score is still rising where it is taken: the per-seed slopes of the D4RL score over
        the last ``final_evals`` evaluations are above 0 by a 95 % t interval (marked ↑ in the tables)."""
        slopes = {}
        n = self.protocol.final_evals if self.protocol else 10
        for row in self.by_run.get(run_id, []):
            evals = row["curves"].get("eval", [])[-n:]
            if len(evals) >= 3:
                slopes[int(row["seed"])] = float(
                    np.polyfit([e["step"] for e in evals], [e["d4rl"] for e in evals], 1)[0]
                )
        c = paired(slopes, {s: 0.0 for s in slopes}) if len(slopes) >= 2 else None
        return c is not None and c.verdict == "beats"

    def convergence_lines(self, tables: tuple[str, ...], heading: str) -> list[str]:
        """For the ``converged`` protocol: how far the thesis-protocol runs in progress (10^6 steps, the same
        seeds) moved after this protocol's last step, from their checkpoints; paired per seed."""
        if self.protocol is None or self.protocol.name != "converged":
            return []
        longer = in_flight(ResultStore(self.store.root, "thesis"), tables)
        end, n = self.protocol.lunar_steps, self.protocol.final_evals
        out = []
        for item in longer:
            steps = item.eval_steps
            window = (steps > end - n * self.protocol.eval_freq) & (steps <= end)
            if window.sum() < n or item.step <= end:
                continue
            at_end = {s: float(v) for s, v in zip(item.seeds, item.d4rl[:, window].mean(axis=1), strict=True)}
            latest = {s: float(v) for s, v in zip(item.seeds, item.d4rl[:, -n:].mean(axis=1), strict=True)}
            c = paired(latest, at_end)
            out.append(
                f"| {item.table} | {item.label} | {item.run.quality} | {_cell(*_stats(list(at_end.values())))} "
                f"| {item.step:,} | {_cell(*_stats(list(latest.values())))} | {c.cell() if c else '–'} |"
            )
        if not out:
            return []
        return [
            "",
            f"{heading} Has 100k converged? The 10^6-step runs",
            "",
            f"The `thesis` protocol's runs in progress, same seeds and evaluation: the score at {end:,} steps (the "
            f"mean of the {n} evaluations up to it) against the same score at the latest checkpoint; the difference "
            "is paired per seed (95 % t).",
            "",
            f"| table | config | data | at {end:,} | latest step | at the latest step | latest − at {end:,} |",
            "|---|---|---|---|---|---|---|",
            *out,
        ]

    def lunar_comparisons(self, table: str) -> list[tuple[str, str, Comparison]]:
        """``(config, quality, ours - thesis)`` of every cell with rows (Welch t on the thesis's mean and std)."""
        out = []
        thesis = THESIS_LUNAR[table]
        for label, runs in lunar_layout(table):
            for q in QUALITIES[::-1]:
                ref = thesis.get(label, {}).get(q)
                values = [v for v in self.per_seed(runs[q].run_id, "d4rl").values() if v is not None]
                if ref is not None and values:
                    out.append((label, q, welch(values, ref[0], ref[1], n_b=5)))
        return out

    def lunar_comparison_table(self, table: str) -> str:
        """Ours − thesis per cell, D4RL points, with the verdict."""
        found = {(label, q): c for label, q, c in self.lunar_comparisons(table)}
        if not found:
            return ""
        head = ["config"] + [q.capitalize() for q in QUALITIES[::-1]]
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for label, _ in lunar_layout(table):
            if any((label, q) in found for q in QUALITIES):
                cells = [found[(label, q)].cell() if (label, q) in found else "–" for q in QUALITIES[::-1]]
                lines.append("| " + " | ".join([label, *cells]) + " |")
        return (
            "Ours − thesis, D4RL points: difference [95 % Welch t interval], our seeds vs the thesis's 5 "
            "(its std read as a sample std); `beats` / `loses` when the interval excludes 0, else `ties`.\n\n"
            + "\n".join(lines)
        )

    def _datasets_line(self, table: str) -> str:
        """Which datasets the rows used and their behaviour D4RL scores (the thesis's medium: Tables 5.4-5.5)."""
        seen: dict[tuple[str, str], set[str]] = defaultdict(set)
        for _, runs in lunar_layout(table):
            for q, run in runs.items():
                for row in self.by_run.get(run.run_id, []):
                    ds = row["dataset"]
                    score = ds.get("behavior_d4rl")
                    text = f"`{ds.get('source')}` ({ds.get('transitions')} transitions, behaviour D4RL "
                    text += f"{score:.2f}" if score is not None else "?"
                    # the transitions' sha256: rows trained on regenerated data show as another entry
                    text += f", sha256 {ds['sha256'][:12]})" if ds.get("sha256") else ")"
                    seen[(run.variant, q)].add(text)
        if not seen:
            return ""
        parts = []
        for (variant, q), texts in sorted(seen.items()):
            ref = f", thesis {THESIS_BEHAVIOUR_MEDIUM[variant]:.2f}" if q == "medium" else ""
            parts.append(f"{variant} {q}: {' / '.join(sorted(texts))}{ref}")
        return "\n\nDatasets: " + "; ".join(parts) + "."

    def _curve(self, rows: list[dict], curve: str, key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        series = []
        for row in rows:
            points = [(p["step"], p[key]) for p in row["curves"].get(curve, []) if key in p and p[key] is not None]
            if points:
                series.append(dict(points))
        if not series:
            return None
        steps = sorted(set.intersection(*(set(s) for s in series)))
        if not steps:
            return None
        values = np.asarray([[s[t] for t in steps] for s in series], dtype=float)
        return np.asarray(steps), values.mean(axis=0), values.std(axis=0)

    def lunar_figures(self, table: str) -> list[Path]:
        """One PNG per group of lines: learning curve | E_pi Q | critic loss."""
        layout = lunar_layout(table)
        groups: dict[str, list[tuple[str, Any]]] = defaultdict(list)
        for label, runs in layout:
            for q, run in runs.items():
                if table == "6.1":
                    alpha, lr = label.split(" ")
                    groups[f"{q} {lr}"].append((alpha, run))
                else:
                    groups[q].append((label, run))
        paths = []
        for group, lines in groups.items():
            if not any(self.by_run.get(run.run_id) for _, run in lines):
                continue
            fig, axes = plt.subplots(1, 3, figsize=(16, 4.2))
            behaviour = None
            for label, run in lines:
                rows = self.by_run.get(run.run_id, [])
                if not rows:
                    continue
                behaviour = rows[0]["dataset"].get("behavior_d4rl", behaviour)
                for ax, curve, key in zip(
                    axes, ("eval", "train", "train"), ("d4rl", "q_pi_mean", "critic_loss"), strict=True
                ):
                    c = self._curve(rows, curve, key)
                    if c is None:
                        continue
                    steps, mean, std = c
                    ax.plot(steps, mean, label=f"{label} (n={len(rows)})")
                    ax.fill_between(steps, mean - std, mean + std, alpha=0.2)
            if behaviour is not None:
                axes[0].axhline(behaviour, color="k", ls="--", lw=1, label=f"behaviour ({behaviour:.1f})")
            for ax, title in zip(axes, ("D4RL score", "E_pi Q (train/q_pi_mean)", "critic loss"), strict=True):
                ax.set_title(title)
                ax.set_xlabel("gradient step")
            axes[2].set_yscale("log")
            axes[0].legend(fontsize=7)
            fig.suptitle(f"Table {table}: {group} ({self.store.protocol}); mean ± std over seeds")
            fig.tight_layout()
            path = self._fig(f"table{table}-{group}")
            self._save(fig, path, dpi=90)
            plt.close(fig)
            paths.append(path)
        return paths

    # ------------------------------------------------------------------ HVAC
    def hvac_layout(self, table: str) -> list[tuple[str, str | None, dict[str, str]]]:
        """``(our label, thesis label, {zone: run_id})`` rows of an HVAC table."""
        data, part = HVAC_TABLES[table]
        base = BASELINE_LABEL[data]
        rows: list[tuple[str, str | None, dict[str, str]]] = [
            (base, base, {z: baseline_run_id(data, z) for z in ZONES})
        ]
        steps = self.protocol.hvac_steps if self.protocol else THESIS_HVAC_STEPS
        if part == "offline":
            for i, n in enumerate(steps):
                ref = f"tr-steps={steps_label(THESIS_HVAC_STEPS[i])}" if i < len(THESIS_HVAC_STEPS) else None
                ours = f"TD4-BC tr-steps={steps_label(n)}"
                rows.append((ours, ref, {z: offline_run_id(data, z, n) for z in ZONES}))
            return rows
        b = self.protocol.finetune_base if self.protocol else 50_000
        rows.append(
            (
                f"TD4-BC tr-steps={steps_label(b)} (no fine-tuning)",
                "TD4-BC" if table == "6.5" else None,
                {z: offline_run_id(data, z, b) for z in ZONES},
            )
        )
        if table == "6.7":
            rows.append(("TD4 Online eps-start=1", "TD4 Online eps-start=1", {z: online_run_id(z) for z in ZONES}))
        planned = {(f.method, f.eps_start) for f in self.protocol.finetunes} if self.protocol else None
        for method in ("FTC", "FT"):
            for eps in (0.2, 0.02):
                label = f"TD4-BC-{method} eps-start={eps:g}"
                run_ids = {z: finetune_run_id(data, z, b, method, eps) for z in ZONES}
                has_rows = any(self.by_run.get(r) for r in run_ids.values())
                if planned is None or (method, eps) in planned or has_rows:
                    rows.append((label, label, run_ids))
        return rows

    def hvac_table(self, table: str) -> str:
        head = ["row"] + [f"{c} {w}" for c in HVAC_COLUMNS for w in ("ours", "thesis")]
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        thesis = THESIS_HVAC[table]
        for label, ref_label, run_ids in self.hvac_layout(table):
            cells = [label if ref_label in (None, label) else f"{label} (thesis: {ref_label})"]
            for col in HVAC_COLUMNS:
                zone, period = col.split(" ")
                ref = thesis.get(ref_label, {}).get(col) if ref_label else None
                cells += [_cell(*self.metric(run_ids[zone], period)), _thesis_cell(ref)]
            lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines)

    def hvac_comparisons(self, table: str) -> list[tuple[str, str, str, Comparison]]:
        """``(row, against, column, comparison)``: every TD4-BC row against the behaviour baseline, and every
        fine-tuned row against its offline start (paired per seed; a baseline of one seed as a constant)."""
        layout = self.hvac_layout(table)
        base_label, _, base_ids = layout[0]
        start = next(((lb, ids) for lb, _, ids in layout if lb.endswith("(no fine-tuning)")), None)
        out = []
        for label, _, run_ids in layout[1:]:
            against = [(base_label, base_ids)]
            if start is not None and label.startswith("TD4-BC-F"):
                against.append(start)
            for other, other_ids in against:
                for col in HVAC_COLUMNS:
                    zone, period = col.split(" ")
                    c = paired(self.per_seed(run_ids[zone], period), self.per_seed(other_ids[zone], period))
                    if c is not None:
                        out.append((label, other, col, c))
        return out

    def hvac_comparison_table(self, table: str) -> str:
        """The comparisons of :meth:`hvac_comparisons` as one table (difference in return per episode)."""
        found = self.hvac_comparisons(table)
        if not found:
            return ""
        pairs = list(dict.fromkeys((row, other) for row, other, _, _ in found))
        by = {(row, other, col): c for row, other, col, c in found}
        lines = ["| row − against | " + " | ".join(HVAC_COLUMNS) + " |", "|" + "---|" * (len(HVAC_COLUMNS) + 1)]
        for row, other in pairs:
            cells = [by[(row, other, col)].cell() if (row, other, col) in by else "–" for col in HVAC_COLUMNS]
            lines.append(f"| {row} − {other} | " + " | ".join(cells) + " |")
        return (
            "Differences in mean return per episode (higher is better) with their 95 % t interval over the paired "
            "per-seed differences (a baseline of one seed: as a constant); `beats` / `loses` when the interval "
            "excludes 0, else `ties`.\n\n" + "\n".join(lines)
        )

    def _baseline_returns(self, data: str, zone: str) -> np.ndarray | None:
        rows = self.by_run.get(baseline_run_id(data, zone), [])
        if not rows:
            return None
        n = min(len(r["curves"]["returns"]) for r in rows)
        return np.mean([r["curves"]["returns"][:n] for r in rows], axis=0)

    def hvac_figures(self, table: str) -> list[Path]:
        data, part = HVAC_TABLES[table]
        paths = []
        layout = [r for r in self.hvac_layout(table) if not r[0].endswith("baseline")]
        for zone in ZONES:
            base = self._baseline_returns(data, zone)
            if base is None:
                continue
            fig, ax = plt.subplots(figsize=(11, 4.5))
            drawn = False
            for label, _, run_ids in layout:
                rows = self.by_run.get(run_ids[zone], [])
                if not rows:
                    continue
                n = min(len(base), *(len(r["curves"]["returns"]) for r in rows))
                deltas = np.asarray([np.asarray(r["curves"]["returns"][:n]) - base[:n] for r in rows])
                k = min(SMOOTH_EPISODES, n)
                kernel = np.ones(k) / k
                smooth = np.asarray([np.convolve(d, kernel, mode="valid") for d in deltas])
                x = np.arange(smooth.shape[1]) + (k - 1)
                mean, std = smooth.mean(axis=0), smooth.std(axis=0)
                ax.plot(x, mean, marker="o" if len(x) < 20 else None, label=f"{label} (n={len(rows)})")
                ax.fill_between(x, mean - std, mean + std, alpha=0.2)
                drawn = True
            if not drawn:
                plt.close(fig)
                continue
            ax.axhline(0.0, color="k", lw=1, ls="--", label=BASELINE_LABEL[data])
            ax.set_xlabel("test episode (opening day of 2017)")
            ax.set_ylabel(f"return - behaviour return ({SMOOTH_EPISODES}-episode mean)")
            ax.set_title(f"Table {table}, zone {zone}: return deltas vs {BASELINE_LABEL[data]} ({self.store.protocol})")
            ax.legend(fontsize=7)
            fig.tight_layout()
            path = self._fig(f"table{table}-deltas-{zone}")
            self._save(fig, path, dpi=90)
            plt.close(fig)
            paths.append(path)
        paths += self._heatmaps(table)
        if part == "offline":
            paths += self._hvac_train_curves(table)
        return paths

    def _heatmaps(self, table: str) -> list[Path]:
        """Action counts summed over seeds (thesis Figs 6.17-6.18, 6.21-6.24, 6.27-6.28, 6.31-6.34)."""
        data, part = HVAC_TABLES[table]
        b = self.protocol.finetune_base if self.protocol else 50_000
        if part == "offline":
            chosen = [(f"TD4-BC {steps_label(b)}", lambda z: offline_run_id(data, z, b))]
        else:
            chosen = [
                ("TD4-BC-FTC eps 0.02", lambda z: finetune_run_id(data, z, b, "FTC", 0.02)),
                ("TD4-BC-FT eps 0.2", lambda z: finetune_run_id(data, z, b, "FT", 0.2)),
            ]
        paths = []
        for name, run_id_of in chosen:
            for zone in ZONES:
                rows = self.by_run.get(run_id_of(zone), [])
                if not rows:
                    continue
                counts = {
                    s: np.sum([np.asarray(r["curves"]["action_counts"][s]) for r in rows], axis=0)
                    for s in ("winter", "summer")
                }
                result = YearResult(zone, 2017, np.zeros(0), [], float("nan"), float("nan"), action_counts=counts)
                fig = plot_action_heatmaps(result, title=f"Table {table}: {name}, zone {zone}, 2017, {len(rows)} seeds")
                path = self._fig(f"table{table}-heatmap-{name}-{zone}")
                self._save(fig, path, dpi=80)
                plt.close(fig)
                paths.append(path)
        return paths

    def _hvac_train_curves(self, table: str) -> list[Path]:
        data, _ = HVAC_TABLES[table]
        steps = self.protocol.hvac_steps if self.protocol else THESIS_HVAC_STEPS
        fig, axes = plt.subplots(1, 2, figsize=(12, 4))
        drawn = False
        for zone in ZONES:
            rows = self.by_run.get(offline_run_id(data, zone, max(steps)), [])
            for ax, key in zip(axes, ("q_pi_mean", "critic_loss"), strict=True):
                c = self._curve(rows, "train", key)
                if c is None:
                    continue
                x, mean, std = c
                ax.plot(x, mean, label=f"zone {zone} (n={len(rows)})")
                ax.fill_between(x, mean - std, mean + std, alpha=0.2)
                drawn = True
        if not drawn:
            plt.close(fig)
            return []
        for ax, title in zip(axes, ("E_pi Q", "critic loss"), strict=True):
            ax.set_title(title)
            ax.set_xlabel("gradient step")
            ax.legend(fontsize=7)
        axes[1].set_yscale("log")
        fig.suptitle(f"Table {table}: offline TD4-BC training statistics ({self.store.protocol})")
        fig.tight_layout()
        path = self._fig(f"table{table}-training")
        self._save(fig, path, dpi=90)
        plt.close(fig)
        return [path]

    # ------------------------------------------------------------------ the whole report
    def provenance(self) -> str:
        """Where the rows come from: commits (clean, reproduced, or left out), data, versions, machines."""
        commits = sorted({r.get("commit", "?") for r in self.rows})
        machines = sorted(
            {
                f"{r['machine'].get('cpu', '?')} x{r['machine'].get('cpu_count', '?')}, torch "
                f"{r['machine'].get('torch', '?')}, {r['machine'].get('torch_threads', '?')} thread(s)"
                for r in self.rows
                if isinstance(r.get("machine"), dict)
            }
        )
        times = sorted(r.get("finished_utc", "") for r in self.rows)
        lines = [
            f"- rows: {len(self.rows)} in `{self.store.rows_path.name}` ({times[0]} .. {times[-1]})" if times else "",
            f"- commit(s): {', '.join(commits)}" if self.rows else "- rows: none yet",
            f"- machine(s): {'; '.join(machines)}" if machines else "",
        ]
        used = {(r["table"], r["commit"]) for r in self.rows if is_dirty(r)}
        for table, commit in sorted(used & set(self.reproduced)):
            info = self.reproduced[(table, commit)]
            lines.append(
                f"- Table {table}, rows of `{commit}` (a dirty tree): reproduced from the clean commit "
                f"`{info['clean_commit']}` ({info['row']}: largest difference {info['max_abs_diff']:.1e})"
            )
        if used - set(self.reproduced):
            lines.append(f"- included on request: rows of dirty trees {', '.join(sorted(c for _, c in used))}")
        if self.left_out:
            by: dict[tuple[str, str], int] = defaultdict(int)
            for r in self.left_out:
                by[(r["table"], r["commit"])] += 1
            lines.append(
                "- left out: "
                + ", ".join(f"{n} row(s) of Table {t} from the dirty tree `{c}`" for (t, c), n in sorted(by.items()))
                + " (not reproduced from a clean commit; `--include-dirty` counts them)"
            )
        if self.protocol is not None:
            lines.insert(0, f"- {self.protocol.describe()}")
        return "\n".join(line for line in lines if line)

    # ------------------------------------------------------------------ runs still training
    def in_progress(self, tables: tuple[str, ...]) -> tuple[list[InFlight], list[Path]]:
        """The unfinished LunarLander runs of ``tables`` (from their checkpoints) and their figure, drawn once."""
        if tables not in self._in_flight:  # read (checkpoints of ~17 MB) and drawn once per report
            items = in_flight(self.store, tables)
            self._in_flight[tables] = (items, [self._in_progress_figure(items)] if items else [])
        return self._in_flight[tables]

    def _in_progress_figure(self, items: list[InFlight]) -> Path:
        fig, axes = plt.subplots(1, len(items), figsize=(max(6.5, 4.2 * len(items)), 3.8), squeeze=False)
        for ax, item in zip(axes[0], items, strict=True):
            if item.eval_steps.size:
                mean, std = item.d4rl.mean(axis=0), item.d4rl.std(axis=0)
                ax.plot(item.eval_steps, mean, label=f"ours, seeds {list(item.seeds)}")
                ax.fill_between(item.eval_steps, mean - std, mean + std, alpha=0.2)
            ref = item.thesis()
            if ref is not None:
                ax.axhline(ref[0], color="k", ls="--", lw=1, label=f"thesis final {ref[0]:.1f} ± {ref[1]:.1f}")
                ax.axhspan(ref[0] - ref[1], ref[0] + ref[1], color="k", alpha=0.07)
            if self.protocol is not None:
                ax.set_xlim(0, self.protocol.lunar_steps)
            ax.set_title(f"{item.run.algo} {item.run.quality} (step {item.step})", fontsize=9)
            ax.set_xlabel("gradient step")
            ax.legend(fontsize=7)
        axes[0][0].set_ylabel("D4RL score")
        fig.suptitle(f"Runs in progress ({self.store.protocol}), from their checkpoints: mean ± std over seeds")
        fig.tight_layout()
        path = self._fig(f"in-progress-{self.store.protocol}")
        self._save(fig, path, dpi=90)
        plt.close(fig)
        return path

    def in_progress_markdown(self, tables: tuple[str, ...], figures_link: str, heading: str) -> list[str]:
        """The "runs in progress" section (empty when every started run has its rows)."""
        items, figures = self.in_progress(tables)
        if not items:
            return []
        n_final = self.protocol.final_evals if self.protocol is not None else 10
        total = self.protocol.lunar_steps if self.protocol is not None else None
        lines = [
            "",
            f"{heading} Runs in progress",
            "",
            "Read from their last checkpoints; these are not table cells. A run's score is the mean of its "
            f'last {n_final} evaluations at the end of training: the "so far" column is that mean over the '
            "evaluations done until now, and the thesis's column is its final score.",
            "",
            "| table | config | data | seeds | step reached | D4RL, last evaluation | so far | thesis (final) |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for item in items:
            last = item.d4rl[:, -1] if item.d4rl.shape[1] else np.asarray([np.nan])
            so_far = item.so_far(n_final)
            reached = f"{item.step:,}" + (f" / {total:,}" if total else "") + f" ({item.saved_utc} UTC)"
            lines.append(
                f"| {item.table} | {item.label} | {item.run.quality} | {', '.join(map(str, item.seeds))} | {reached} "
                f"| {_cell(float(last.mean()), float(last.std()), last.size)} "
                f"| {_cell(*so_far, len(item.seeds))} | {_thesis_cell(item.thesis())} |"
            )
        if figures:
            lines += ["", "Figure: " + ", ".join(f"[{p.stem}]({figures_link}/{p.name})" for p in figures)]
        return lines

    def table_figures(self, table: str) -> list[Path]:
        """The figures of ``table``, drawn on the first call (``build`` and every ``splice`` share them)."""
        if table not in self._drawn:
            self._drawn[table] = self.lunar_figures(table) if table in THESIS_LUNAR else self.hvac_figures(table)
        return self._drawn[table]

    def markdown(self, tables: tuple[str, ...] = ALL_TABLES, figures_link: str = "figures", heading: str = "##") -> str:
        """The tables (and links to their figures, under ``figures_link``) with the provenance, as markdown;
        writes the figures."""
        parts = [
            "Rebuilt from the rows alone by "
            f"`python -m benchmarks.thesis --report --protocol {self.store.protocol}"
            + (f" --tag {self.store.tag}`." if self.store.tag else "`."),
            "",
            self.provenance(),
            "",
            "Cells: mean ± std over seeds (population std) and the number of seeds n; n=1 shows no ±; – = no "
            "row. LunarLander: D4RL score, mean of the last evaluations of each run; Total = sum of means ± sum "
            "of stds, as the thesis adds them. HVAC: mean episode return over 2017 (12m) and over its last six "
            "months (6m); our baselines act with the training seeds. Each table is followed by the comparisons "
            "it supports, computed from the seeds (`sb3_offline/common/compare.py`). ↑: the score is still rising "
            "over the evaluations it averages (per-seed slopes above 0, 95 % t).",
        ]
        for table in tables:
            lunar_table = table in THESIS_LUNAR
            body = self.lunar_table(table) if lunar_table else self.hvac_table(table)
            compared = self.lunar_comparison_table(table) if lunar_table else self.hvac_comparison_table(table)
            figures = self.table_figures(table)
            parts += ["", f"{heading} Table {table}: {TABLE_TITLES[table]}", "", body]
            if compared:
                parts += ["", compared]
            if figures:
                parts += ["", "Figures: " + ", ".join(f"[{p.stem}]({figures_link}/{p.name})" for p in figures)]
        parts += self.in_progress_markdown(tables, figures_link, heading)
        parts += self.convergence_lines(tuple(t for t in tables if t in THESIS_LUNAR), heading)
        return "\n".join(parts) + "\n"

    def build(self, tables: tuple[str, ...] = ALL_TABLES) -> Path:
        """Writes ``report.md`` and the figures; returns the report's path."""
        title = f"# Thesis chapter 6, protocol `{self.store.protocol}`" + (
            f", `{self.store.tag}`" if self.store.tag else ""
        )
        path = self.store.folder / "report.md"
        self.store.folder.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, title + "\n\n" + self.markdown(tables))
        return path

    def splice(self, doc: str | Path, tables: tuple[str, ...] = ALL_TABLES) -> Path:
        """Replaces the text between ``DOC_BEGIN`` and ``DOC_END`` in the markdown file ``doc`` with the tables
        (``###`` headings, figure links relative to ``doc``); the rest of the file is kept."""
        begin, end = DOC_BEGIN.format(protocol=self.store.protocol), DOC_END.format(protocol=self.store.protocol)
        return write_block(doc, begin, end, self.doc_markdown(doc, tables))

    def doc_markdown(self, doc: str | Path, tables: tuple[str, ...] = ALL_TABLES) -> str:
        """What :meth:`splice` writes into ``doc``."""
        link = Path(os.path.relpath(self.figures, Path(doc).resolve().parent)).as_posix()
        return self.markdown(tables, figures_link=link, heading="###")


def spliced_tables(doc: str | Path, protocol: str) -> tuple[str, ...]:
    """The tables of ``doc``'s block of ``protocol`` (from its ``### Table X:`` headings)."""
    body = read_block(doc, DOC_BEGIN.format(protocol=protocol), DOC_END.format(protocol=protocol))
    return tuple(line.split()[2].rstrip(":") for line in body.splitlines() if line.startswith("### Table "))


def stale_blocks(doc: str | Path, root: str | Path | None = None) -> list[str]:
    """The protocols whose block in ``doc`` differs from what ``--report --docs`` would write now (rows in
    ``root``, default ``benchmarks/results/thesis``); figures are not drawn."""
    text = Path(doc).read_text()
    stale = []
    for protocol in sorted(PROTOCOLS):
        begin, end = DOC_BEGIN.format(protocol=protocol), DOC_END.format(protocol=protocol)
        if begin not in text:
            continue
        report = Report(ResultStore(root, protocol), draw=False)
        if not same_block(doc, begin, end, report.doc_markdown(doc, spliced_tables(doc, protocol))):
            stale.append(protocol)
    return stale


def table_markdown(store: ResultStore, table: str) -> str:
    """One table's markdown from the current rows (printed after a run)."""
    report = Report(store)
    return report.lunar_table(table) if table in THESIS_LUNAR else report.hvac_table(table)
