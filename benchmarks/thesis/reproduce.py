"""Rows made from a dirty tree, tied back to a commit: rerun one row per (table, commit) from the clean commit.

A row stamped ``<hash>-dirty`` (or ``"dirty": true``) was made by code that differs from ``<hash>`` in ways
the row does not record. This reruns one row of each such (table, commit) group from a clean worktree of
``<hash>`` (:mod:`benchmarks.thesis.pinned`), in a scratch results folder, stops the run as soon as that row
is written, and compares every number of its metrics and curves with the stored row. The evidence goes to
``<protocol folder>/reproduced.json`` (the difference found, the row, the rerun's machine); the report counts
a group's rows again when the largest difference is at most 1e-6 (``store.REPRODUCED_TOLERANCE``) and keeps
leaving them out otherwise::

    python -m benchmarks.thesis.reproduce --protocol quick --tables 6.1 6.2 6.3
    python -m benchmarks.thesis.reproduce --protocol thesis --list     # the groups and the row each would rerun
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

from sb3_offline.common.atomic import atomic_write_text

from .pinned import ensure_worktree
from .protocols import PROTOCOLS
from .store import LOGGER, REPRODUCED_FILE, REPRODUCED_TOLERANCE, ResultStore, is_dirty, utc_now

#: keys whose values are timings or bookkeeping, not results: never compared
SKIP_KEYS = {"train_seconds", "wall_seconds", "finished_utc", "saved_utc", "dates"}


def numbers(value: Any, path: str = "") -> dict[str, float]:
    """Every number under ``value`` (dicts and lists, recursively) by its path, e.g. ``curves.eval[3].d4rl``."""
    out: dict[str, float] = {}
    if isinstance(value, dict):
        for key, item in value.items():
            if key not in SKIP_KEYS:
                out.update(numbers(item, f"{path}.{key}" if path else str(key)))
    elif isinstance(value, list | tuple):
        for i, item in enumerate(value):
            out.update(numbers(item, f"{path}[{i}]"))
    elif isinstance(value, bool):
        out[path] = float(value)
    elif isinstance(value, int | float):
        out[path] = float(value)
    return out


def row_difference(stored: dict[str, Any], rerun: dict[str, Any]) -> tuple[float, int, str]:
    """``(largest absolute difference, numbers compared, where)`` over the rows' ``metrics`` and ``curves``; a
    number present in one row only counts as an infinite difference (NaN equals NaN)."""
    a = numbers({"metrics": stored.get("metrics"), "curves": stored.get("curves")})
    b = numbers({"metrics": rerun.get("metrics"), "curves": rerun.get("curves")})
    worst, where = 0.0, ""
    for key in sorted(set(a) | set(b)):
        if key not in a or key not in b:
            return math.inf, len(a), f"{key} only in the {'stored' if key in a else 'rerun'} row"
        x, y = a[key], b[key]
        if math.isnan(x) and math.isnan(y):
            continue
        diff = abs(x - y) if not (math.isnan(x) or math.isnan(y)) else math.inf
        if diff > worst:
            worst, where = diff, key
    return worst, len(a), where


def dirty_groups(rows: list[dict[str, Any]]) -> dict[tuple[str, str], list[dict[str, Any]]]:
    """``{(table, commit): rows}`` of the rows made from dirty trees."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for row in rows:
        if is_dirty(row):
            groups[(row["table"], row["commit"])].append(row)
    return dict(groups)


def target(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The row of a group to rerun: the first by (run id, seed), the least work for an HVAC offline run (the
    shortest milestone is written first)."""
    return min(rows, key=lambda r: (r["kind"] == "hvac" and "steps=" not in r["run_id"], r["run_id"], r["seed"]))


def clean_commit(commit: str) -> str:
    return commit.removesuffix("-dirty")


def rerun_command(row: dict[str, Any], protocol: str, results: Path) -> list[str]:
    """The runner command that remakes ``row`` (its whole ``train_many`` batch for a batched LunarLander row)."""
    seeds = row.get("batch_seeds") or [row["seed"]]
    cmd = ["-m", "benchmarks.thesis", row["table"], "--protocol", protocol, "--results", str(results)]
    cmd += ["--seeds", *map(str, seeds), "--only", row["run_id"].replace("[", "[[]")]
    return cmd


def _find(store: ResultStore, row: dict[str, Any]) -> dict[str, Any] | None:
    return next((r for r in store.rows() if (r["run_id"], r["seed"]) == (row["run_id"], row["seed"])), None)


def rerun(row: dict[str, Any], protocol: str, timeout_s: float, tree: Path, log: Path) -> dict[str, Any] | None:
    """Runs the row's command in ``tree`` until its row appears (then stops the run); the rerun row, or None on a
    failure or timeout (the child's output is in ``log``)."""
    with tempfile.TemporaryDirectory(prefix="reproduce-") as tmp:
        results = Path(tmp)
        store = ResultStore(results, protocol)
        cmd = [sys.executable, *rerun_command(row, protocol, results)]
        env = {**os.environ, "PYTHONPATH": str(tree)}
        with open(log, "w") as out:
            child = subprocess.Popen(cmd, cwd=tree, env=env, stdout=out, stderr=subprocess.STDOUT)
            deadline = time.monotonic() + timeout_s
            found = None
            try:
                while found is None and time.monotonic() < deadline:
                    exited = child.poll() is not None
                    found = _find(store, row)
                    if exited:
                        break
                    time.sleep(2.0)
            finally:
                if child.poll() is None:
                    child.send_signal(signal.SIGTERM)
                    try:
                        child.wait(timeout=30)
                    except subprocess.TimeoutExpired:
                        child.kill()
                        child.wait()
        return found


def write_evidence(store: ResultStore, entry: dict[str, Any]) -> None:
    """Adds (or replaces) the entry of its (table, commit) in ``reproduced.json``, atomically."""
    path = store.folder / REPRODUCED_FILE
    entries = json.loads(path.read_text()) if path.exists() else []
    entries = [e for e in entries if (e["table"], e["commit"]) != (entry["table"], entry["commit"])] + [entry]
    entries.sort(key=lambda e: (e["table"], e["commit"]))
    atomic_write_text(path, json.dumps(entries, indent=1, allow_nan=False) + "\n")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.thesis.reproduce", description=__doc__.split("\n")[0])
    p.add_argument("--protocol", required=True, choices=sorted(PROTOCOLS))
    p.add_argument("--results", default=None, help="results folder (default benchmarks/results/thesis)")
    p.add_argument("--tables", nargs="*", default=None, help="only these tables' groups")
    p.add_argument("--list", action="store_true", help="only list the groups and the row each would rerun")
    p.add_argument("--again", action="store_true", help="rerun groups that already have evidence")
    p.add_argument("--timeout-min", type=float, default=60.0, help="give up a rerun after this many minutes")
    p.add_argument(
        "--clean-commit",
        default=None,
        help="rerun from this commit instead of the rows' own hash (e.g. the commit that later took the dirty "
        "tree's changes); the evidence names it",
    )
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="[%(asctime)s] %(message)s", datefmt="%H:%M:%S")
    store = ResultStore(args.results, args.protocol)
    done_path = store.folder / REPRODUCED_FILE
    done = {(e["table"], e["commit"]) for e in (json.loads(done_path.read_text()) if done_path.exists() else [])}
    for (table, commit), rows in sorted(dirty_groups(store.rows()).items()):
        if args.tables and table not in args.tables:
            continue
        row = target(rows)
        label = f"{row['run_id']} seed {row['seed']}"
        if args.list or ((table, commit) in done and not args.again):
            state = "has evidence" if (table, commit) in done else "to rerun"
            print(f"Table {table} @ {commit}: {len(rows)} rows; {state}: {label}")
            continue
        source = args.clean_commit or clean_commit(commit)
        tree = ensure_worktree(source)
        log = store.folder / f"reproduce-{table}-{source}.log"
        LOGGER.info("Table %s @ %s (%d rows): rerunning %s from %s", table, commit, len(rows), label, tree)
        t0 = time.perf_counter()
        found = rerun(row, args.protocol, args.timeout_min * 60, tree, log)
        if found is None:
            LOGGER.warning(
                "Table %s @ %s: the rerun wrote no row within %.0f min (see %s)", table, commit, args.timeout_min, log
            )
            continue
        diff, n, where = row_difference(row, found)
        entry = {
            "table": table,
            "commit": commit,
            "clean_commit": source,
            "row": label,
            "rows_in_group": len(rows),
            "max_abs_diff": diff if math.isfinite(diff) else 1e300,
            "numbers_compared": n,
            "largest_at": where,
            "rerun_seconds": round(time.perf_counter() - t0, 1),
            "rerun_utc": utc_now(),
            "rerun_machine": found.get("machine"),  # the rerun row's own (its process, its threads)
            "stored_machine": row.get("machine"),
            "command": "python " + " ".join(rerun_command(row, args.protocol, Path("<scratch>"))),
        }
        write_evidence(store, entry)
        rerun_path = store.folder / "reproduced" / f"{table}-{source}.json"  # the rerun row itself, to look at
        rerun_path.parent.mkdir(exist_ok=True)
        atomic_write_text(rerun_path, json.dumps(found, allow_nan=True) + "\n")
        verdict = "reproduced" if diff <= REPRODUCED_TOLERANCE else "NOT reproduced"
        LOGGER.info(
            "Table %s @ %s: %s (largest difference %.3g at %s, %d numbers)", table, commit, verdict, diff, where, n
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
