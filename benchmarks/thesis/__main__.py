"""Command line of the thesis runner (see benchmarks/thesis/README.md).

python -m benchmarks.thesis 6.3 --protocol quick          # run what Table 6.3 still lacks
python -m benchmarks.thesis all --protocol smoke          # every table, CI-sized
python -m benchmarks.thesis --report --protocol quick     # tables + figures from the rows alone
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys
from pathlib import Path
from typing import Any

import torch as th

from . import hvac, lunar
from .pinned import check_pinned_imports, run_pinned
from .plan import plan
from .protocols import PROTOCOLS, get_protocol
from .report import Report, table_markdown
from .store import LOGGER, DirtyTreeError, ResultStore
from .tables import ALL_TABLES, HVAC_TABLES


def _overrides(items: list[str]) -> dict[str, str]:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or key.count("-") != 1 or key.split("-")[0] not in ("discrete", "continuous"):
            raise SystemExit(f"--dataset expects <discrete|continuous>-<quality>=<id or file>, got {item!r}")
        out[key] = value
    return out


def _env_kwargs(items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.isidentifier():
            raise SystemExit(f"--hvac-env expects KEY=VALUE (VALUE as JSON, or a plain string), got {item!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.thesis",
        description="Reproduce the thesis's chapter 6 tables (resumable; rows in benchmarks/results/thesis/).",
    )
    p.add_argument("tables", nargs="*", help=f"tables to run: {', '.join(ALL_TABLES)} or 'all'")
    p.add_argument("--protocol", required=True, choices=sorted(PROTOCOLS))
    p.add_argument("--report", action="store_true", help="only rebuild report.md and the figures from the rows")
    p.add_argument(
        "--docs",
        type=Path,
        action="append",
        default=[],
        metavar="MD",
        help="with --report: also rewrite the tables between the protocol's thesis-report markers in this markdown "
        "file (e.g. docs/thesis.md)",
    )
    p.add_argument("--plan", action="store_true", help="only print the rows each table lacks and their CPU time")
    p.add_argument("--results", default=None, help="results folder (default benchmarks/results/thesis)")
    p.add_argument("--seeds", type=int, nargs="+", default=None, help="subset of the protocol's seeds")
    p.add_argument("--max-runs", type=int, default=None, help="stop each table after this many new runs")
    p.add_argument(
        "--only",
        action="append",
        default=[],
        metavar="PATTERN",
        help="run only the configs whose run id matches this shell pattern (repeatable), e.g. 'TD4BC*' or "
        "'*|lunarlander-discrete-medium|*': two processes can split a table by algorithm",
    )
    p.add_argument(
        "--dataset",
        action="append",
        default=[],
        metavar="VARIANT-QUALITY=ID",
        help="LunarLander dataset id or file to use instead of lunarlander-<variant>-<quality>-thesis-v0",
    )
    p.add_argument(
        "--hvac-env",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="extra HVACSupermarketEnv argument for the 2016 data and the 2017 tests (e.g. another "
        "engine); use it with --tag so that its rows live apart",
    )
    p.add_argument(
        "--pin",
        default=None,
        metavar="COMMIT",
        help="run from a clean git worktree of COMMIT (e.g. HEAD), rows into this tree's results folder: the code "
        "can be edited while a long run goes on",
    )
    p.add_argument(
        "--allow-dirty",
        action="store_true",
        help="write rows from a tree whose tracked code differs from HEAD (marked dirty; left out of the report)",
    )
    p.add_argument(
        "--include-dirty",
        action="store_true",
        help="with --report: also count rows made from dirty trees that were not reproduced from their commit",
    )
    p.add_argument(
        "--storage",
        default=None,
        metavar="URL",
        help="an RDB URL (e.g. postgresql://user@host/db): the plan and the rows live in an Optuna study there, and "
        "many processes on many machines take runs from it (benchmarks/thesis/distributed.py); checkpoints stay "
        "in --results, which the machines must share",
    )
    p.add_argument(
        "--heartbeat",
        type=float,
        default=None,
        metavar="S",
        help="with --storage: seconds between a worker's heartbeats (default 30); a unit whose worker is silent "
        "for 3x that goes back to the queue",
    )
    p.add_argument("--tag", default=None, help="results in <protocol>-<tag>/ instead of <protocol>/")
    p.add_argument("--device", default="cpu", help="torch device of the models (default cpu)")
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="[%(asctime)s] %(message)s", datefmt="%H:%M:%S")
    if args.pin:
        return run_pinned(args.pin, argv, args.results)
    check_pinned_imports()
    protocol = get_protocol(args.protocol)
    hvac_env = _env_kwargs(args.hvac_env)
    if hvac_env:
        if not args.tag:
            raise SystemExit("--hvac-env changes the HVAC experiments: give them a --tag (their own results folder)")
        protocol = dataclasses.replace(
            protocol,
            hvac_dataset_kwargs={**protocol.hvac_dataset_kwargs, **hvac_env},
            hvac_eval_kwargs={**protocol.hvac_eval_kwargs, **hvac_env},
        )
    plan_ = None
    if args.storage:
        from . import distributed

        beat = args.heartbeat or distributed.HEARTBEAT_S
        plan_ = distributed.open_plan(
            args.storage, distributed.study_name(protocol.name, args.tag), heartbeat_s=max(1, round(beat)),
            grace_s=max(3, round(3 * beat)),
        )  # fmt: skip
    backend = None if plan_ is None else distributed.OptunaRows(plan_)
    store = ResultStore(args.results, protocol.name, args.tag, allow_dirty=args.allow_dirty, backend=backend)
    tables = list(ALL_TABLES) if "all" in args.tables else args.tables
    unknown = [t for t in tables if t not in ALL_TABLES]
    if unknown:
        raise SystemExit(f"unknown table(s) {unknown}: expected {', '.join(ALL_TABLES)} or 'all'")
    if args.report:
        report, chosen = Report(store, include_dirty=args.include_dirty), tuple(tables) or ALL_TABLES
        path = report.build(chosen)
        print(f"wrote {path} and {store.folder / 'figures'}/")
        for doc in args.docs:
            try:
                print(f"wrote {report.splice(doc, chosen)}")
            except (OSError, ValueError) as exc:
                raise SystemExit(f"--docs: {exc}") from exc
        return 0
    if not tables:
        raise SystemExit("name the table(s) to run (or 'all'), or pass --report")
    seeds = tuple(protocol.seeds if args.seeds is None else args.seeds)
    if args.plan:
        print(plan(store, tables, protocol, seeds))
        return 0
    bad = [s for s in seeds if s not in protocol.seeds]
    if bad:
        LOGGER.warning("seeds %s are not the protocol's %s: their rows are extra", bad, list(protocol.seeds))
    th.set_num_threads(args.threads)
    try:
        store.check_clean()  # before any work: hours of training must not end in a refused row
    except DirtyTreeError as exc:
        raise SystemExit(str(exc)) from None
    if store.provenance()["dirty"]:
        LOGGER.warning("--allow-dirty: the rows of this run are marked dirty (%s)", store.provenance()["commit"])
    overrides = _overrides(args.dataset)
    if plan_ is not None:
        units = distributed.plan_units(store, tables, protocol, seeds, args.only)
        LOGGER.info("%s; plan and rows in study %s: %d new units", protocol.describe(), plan_.study.study_name,
                    distributed.enqueue(plan_, units))  # fmt: skip
        ran = distributed.work(
            plan_, store, protocol, overrides, device=args.device, heartbeat_s=beat, max_units=args.max_runs
        )
        LOGGER.info("this worker ran %d units", ran)
        for table in tables:
            print(f"\nTable {table} ({protocol.name}):\n{table_markdown(store, table)}\n", flush=True)
        return 0
    LOGGER.info("%s; rows -> %s", protocol.describe(), store.rows_path)
    for table in tables:
        if table in HVAC_TABLES:
            hvac.run_table(store, table, protocol, seeds, device=args.device, max_runs=args.max_runs, only=args.only)
        else:
            lunar.run_table(
                store, table, protocol, seeds, overrides, device=args.device, max_runs=args.max_runs, only=args.only
            )
        print(f"\nTable {table} ({protocol.name}):\n{table_markdown(store, table)}\n", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
