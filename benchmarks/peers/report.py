"""Ours next to d3rlpy's algorithms on the same data: D4RL scores with their intervals, from the committed rows.

Reads the peers' rows (``benchmarks/results/peers/rows.jsonl``, made by ``run.py`` in the peers' venv) and the
``converged`` protocol's rows of Table 6.3 (TD4-BC α 5, lr 3e-4, p-freq 3 on the discrete data; TD3-BC α 2.5 on
the continuous data), and writes the table, with each of ours against each peer on the same dataset (Welch's t
on the two algorithms' seeds, 95 %: the seeds of two algorithms are not pairs), into the ``peers`` block of the
files named with ``--docs``::

    python benchmarks/peers/report.py --docs docs/thesis.md
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from benchmarks.blocks import write_block  # noqa: E402
from benchmarks.thesis.store import ResultStore  # noqa: E402
from benchmarks.thesis.tables import QUALITIES, lunar_layout  # noqa: E402
from sb3_offline.common.compare import welch_samples  # noqa: E402

ROWS = REPO / "benchmarks" / "results" / "peers" / "rows.jsonl"
BLOCK_BEGIN = "<!-- peers: begin (written by benchmarks/peers/report.py --docs from the committed rows) -->"
BLOCK_END = "<!-- peers: end -->"
PEERS = {"discrete": ("DiscreteCQL", "DiscreteBC", "DiscreteBCQ"), "continuous": ("TD3PlusBC", "IQL")}
OURS = {"discrete": "TD4-BC", "continuous": "TD3-BC"}


def peer_scores(rows_path: Path = ROWS) -> dict[tuple[str, str], list[float]]:
    """``{(algorithm, quality): [score per seed]}`` of the peers' rows."""
    out: dict[tuple[str, str], list[float]] = {}
    if rows_path.exists():
        for line in rows_path.read_text().splitlines():
            row = json.loads(line)
            out.setdefault((row["algo"], row["quality"]), []).append(float(row["metrics"]["d4rl"]))
    return out


def our_scores(results: Path | None = None) -> dict[tuple[str, str], list[float]]:
    """``{(our algorithm, quality): [score per seed]}`` of the converged protocol's Table 6.3 rows."""
    rows = ResultStore(results, "converged").rows()
    by_run: dict[str, list[float]] = {}
    for row in rows:
        by_run.setdefault(row["run_id"], []).append(float(row["metrics"]["d4rl"]))
    out = {}
    for label, runs in lunar_layout("6.3"):
        for quality, run in runs.items():
            out[(label, quality)] = by_run.get(run.run_id, [])
    return out


def _cell(values: list[float]) -> str:
    if not values:
        return "–"
    if len(values) == 1:
        return f"{values[0]:.2f} (n=1)"
    return f"{np.mean(values):.2f} ± {np.std(values):.2f} (n={len(values)})"


def markdown(rows_path: Path = ROWS, results: Path | None = None) -> str:
    peers, ours = peer_scores(rows_path), our_scores(results)
    lines = [
        "D4RL score, mean ± std over seeds (n), 100,000 gradient steps, the same data, evaluation episodes and "
        "scoring; ours from the `converged` protocol's rows, the peers from `benchmarks/results/peers/rows.jsonl` "
        "(d3rlpy 2.8.1, its defaults otherwise). Ours − peer: Welch's t, 95 %.",
        "",
        "| data | algorithm | " + " | ".join(q.capitalize() for q in QUALITIES[::-1]) + " |",
        "|---|---|" + "---|" * len(QUALITIES),
    ]
    versus = []
    for variant in ("discrete", "continuous"):
        mine = OURS[variant]
        lines.append(
            f"| {variant} | **{mine} (ours)** | " + " | ".join(_cell(ours[(mine, q)]) for q in QUALITIES[::-1]) + " |"
        )
        for peer in PEERS[variant]:
            lines.append(
                f"| {variant} | {peer} | " + " | ".join(_cell(peers.get((peer, q), [])) for q in QUALITIES[::-1]) + " |"
            )
            cells = []
            for q in QUALITIES[::-1]:
                a, b = ours[(mine, q)], peers.get((peer, q), [])
                cells.append(welch_samples(a, b).cell() if len(a) >= 2 and len(b) >= 2 else "–")
            versus.append(f"| {mine} − {peer} | " + " | ".join(cells) + " |")
    lines += ["", "| ours − peer | " + " | ".join(q.capitalize() for q in QUALITIES[::-1]) + " |"]
    lines += ["|---|" + "---|" * len(QUALITIES), *versus]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--docs", type=Path, action="append", default=[], metavar="MD")
    p.add_argument("--rows", type=Path, default=ROWS)
    args = p.parse_args(argv)
    text = markdown(args.rows)
    print(text)
    for doc in args.docs:
        print(f"wrote {write_block(doc, BLOCK_BEGIN, BLOCK_END, text)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
