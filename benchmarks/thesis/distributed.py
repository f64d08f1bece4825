"""``--storage URL``: many runner processes on many machines take runs from one plan and write rows into one store.

The store is an Optuna study on an RDB server (PostgreSQL, the server the sweeps already use), named
``thesis-<protocol>[-<tag>]``:

* **the plan**: each unit of work (a LunarLander config's batch of seeds, an HVAC offline run with all its
  milestones, a baseline, a fine-tuning year) is one trial, enqueued ``WAITING`` with the unit in its user
  attributes. A worker claims one by moving it to ``RUNNING`` with the storage's row-locked state update (a
  trial that another worker claimed first is refused, so no unit runs twice), records a heartbeat every
  ``heartbeat_s`` while it works, and completes it. ``optuna.storages.fail_stale_trials`` fails the trial of a
  worker whose heartbeat stopped (killed, machine lost) and ``RetryHeartbeatStaleTrialCallback`` enqueues it again; the
  next worker resumes the unit from its checkpoint (checkpoints live in the results folder, which the machines
  must share, e.g. over NFS) and skips the rows already written.
* **the rows**: the study's user attributes ``row/<run id>/seed<k>``, one per (run, seed): a row can be written
  once and never twice. ``--report --storage URL`` reads them; the JSON-lines file stays the default.

The plan is made under a PostgreSQL advisory lock, so workers started together enqueue each unit once. Optuna's
``GridSampler`` would not do here: its docs warn that parallel workers can evaluate a grid point twice.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import threading
import time
import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import optuna
from optuna.storages import RDBStorage, RetryHeartbeatStaleTrialCallback, fail_stale_trials
from optuna.trial import TrialState

from . import hvac, lunar
from .protocols import Protocol
from .store import LOGGER, ResultStore
from .tables import HVAC_TABLES, lunar_runs

#: seconds between two heartbeats of a working unit, and after how long without one it counts as dead
HEARTBEAT_S, GRACE_S = 30, 90
MAX_RETRY = 3  # a unit whose worker died this many times stays failed (something else is wrong)
ROW_PREFIX = "row/"
UNIT_ATTR = "unit"


def study_name(protocol: str, tag: str | None = None) -> str:
    return f"thesis-{protocol}" + (f"-{tag}" if tag else "")


@dataclass
class SharedPlan:
    """The plan-and-rows study on an RDB server.

    :param url: the storage URL
    :param storage: its ``RDBStorage`` (with heartbeats and the retry of stale trials)
    :param study: the study, on that storage
    """

    url: str
    storage: RDBStorage
    study: optuna.Study

    @property
    def study_id(self) -> int:
        return self.storage.get_study_id_from_name(self.study.study_name)

    def trials(self, *states: TrialState) -> list[optuna.trial.FrozenTrial]:
        return self.storage.get_all_trials(self.study_id, deepcopy=False, states=states or None)


def open_plan(url: str, name: str, heartbeat_s: int = HEARTBEAT_S, grace_s: int = GRACE_S) -> SharedPlan:
    """The plan-and-rows study ``name`` on ``url`` (created if missing), with heartbeats and retries."""
    storage = RDBStorage(
        url,
        heartbeat_interval=heartbeat_s,
        grace_period=grace_s,
        heartbeat_stale_trial_callback=RetryHeartbeatStaleTrialCallback(max_retry=MAX_RETRY),
    )
    study = optuna.create_study(storage=storage, study_name=name, load_if_exists=True)
    return SharedPlan(url, storage, study)


class OptunaRows:
    """A :class:`~benchmarks.thesis.store.ResultStore` backend: rows as the study's user attributes.

    :param plan: the study of :func:`open_plan`
    """

    def __init__(self, plan: SharedPlan) -> None:
        self.plan = plan

    def _attrs(self) -> dict[str, Any]:
        return self.plan.storage.get_study_user_attrs(self.plan.study_id)

    def read(self) -> list[dict[str, Any]]:
        """Every row, ordered by the time it was written (then by key)."""
        rows = [json.loads(v) for k, v in self._attrs().items() if k.startswith(ROW_PREFIX)]
        return sorted(rows, key=lambda r: (r.get("finished_utc", ""), r["run_id"], int(r["seed"])))

    def write(self, row: dict[str, Any]) -> bool:
        """Writes ``row`` unless its (run, seed) has one; returns whether it was written."""
        key = f"{ROW_PREFIX}{row['run_id']}/seed{int(row['seed'])}"
        if key in self._attrs():
            LOGGER.info("row %s seed %s is already in the study: not written twice", row["run_id"], row["seed"])
            return False
        self.plan.storage.set_study_user_attr(self.plan.study_id, key, json.dumps(row, allow_nan=True))
        return True


# ---------------------------------------------------------------------------- the plan
def plan_units(
    store: ResultStore, tables: Sequence[str], protocol: Protocol, seeds: tuple[int, ...], only: Sequence[str]
) -> list[dict[str, Any]]:
    """Every unit of work the tables still need, as JSON-able dicts with a unique ``key``."""
    units: list[dict[str, Any]] = []
    for table in tables:
        if table in HVAC_TABLES:
            for unit in hvac.work_units(store, table, protocol, seeds, only):
                run_id, zone, seed, what = unit
                spec = what if isinstance(what, str) else {"method": what.method, "eps_start": what.eps_start}
                units.append(
                    {"key": f"{table}|{hvac.unit_key(table, unit)}", "table": table, "kind": "hvac",
                     "run_id": run_id, "zone": zone, "seed": seed, "what": spec}
                )  # fmt: skip
        else:
            for run, run_seeds in lunar.table_units(store, table, protocol, seeds, only):
                key = f"{table}|{run.run_id}|seeds={','.join(map(str, run_seeds))}"
                units.append({"key": key, "table": table, "kind": "lunar", "run_id": run.run_id, "seeds": run_seeds})
    return units


@contextlib.contextmanager
def plan_lock(plan: SharedPlan) -> Iterator[None]:
    """PostgreSQL's advisory lock while the plan is made (other engines: none; one process makes their plan)."""
    engine = plan.storage.engine
    if engine.dialect.name != "postgresql":
        yield
        return
    import sqlalchemy

    key = zlib.crc32(plan.study.study_name.encode()) & 0x7FFFFFFF  # the same in every process
    with engine.connect() as conn:
        conn.execute(sqlalchemy.text("SELECT pg_advisory_lock(:k)"), {"k": key})
        try:
            yield
        finally:
            conn.execute(sqlalchemy.text("SELECT pg_advisory_unlock(:k)"), {"k": key})
            conn.commit()


def enqueue(plan: SharedPlan, units: Sequence[dict[str, Any]]) -> int:
    """Enqueues the units that no trial of the study holds yet (a failed one that was retried counts through
    its retry); returns how many were enqueued."""
    with plan_lock(plan):
        known = {t.user_attrs.get(UNIT_ATTR, {}).get("key") for t in plan.trials()}
        new = [u for u in units if u["key"] not in known]
        for unit in new:
            plan.study.enqueue_trial({}, user_attrs={UNIT_ATTR: unit})
    return len(new)


def claim(plan: SharedPlan) -> optuna.trial.FrozenTrial | None:
    """Takes one waiting unit (WAITING -> RUNNING, refused when another worker took it first); None when none
    is waiting."""
    for trial in plan.trials(TrialState.WAITING):
        with contextlib.suppress(RuntimeError):  # finished meanwhile
            if plan.storage.set_trial_state_values(trial._trial_id, TrialState.RUNNING):
                return trial
    return None


@contextlib.contextmanager
def heartbeat(plan: SharedPlan, trial_id: int, every_s: float) -> Iterator[None]:
    """Records the trial's heartbeat every ``every_s`` seconds while the body runs."""
    stop = threading.Event()

    def beat() -> None:
        while not stop.is_set():
            plan.storage.record_heartbeat(trial_id)
            stop.wait(every_s)

    thread = threading.Thread(target=beat, daemon=True, name=f"heartbeat-{trial_id}")
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(timeout=every_s + 5)


def run_unit(store: ResultStore, unit: dict[str, Any], protocol: Protocol, overrides: dict, device: str) -> None:
    """Runs one planned unit (resuming it from its checkpoint, skipping rows that exist)."""
    table = unit["table"]
    if unit["kind"] == "lunar":
        run = next(r for r in lunar_runs(table, protocol.lunar_learning_rates) if r.run_id == unit["run_id"])
        done = store.done()
        seeds = [s for s in unit["seeds"] if (run.run_id, s) not in done]
        if seeds:
            lunar.run_unit(store, table, run, seeds, protocol, overrides, device)
        return
    what = unit["what"]
    if isinstance(what, dict):
        what = next(f for f in protocol.finetunes if (f.method, f.eps_start) == (what["method"], what["eps_start"]))
    hvac.run_unit(store, table, (unit["run_id"], unit["zone"], int(unit["seed"]), what), protocol, device)


def work(
    plan: SharedPlan,
    store: ResultStore,
    protocol: Protocol,
    overrides: dict | None = None,
    device: str = "cpu",
    heartbeat_s: float = HEARTBEAT_S,
    max_units: int | None = None,
) -> int:
    """Takes and runs units until none is waiting and none is running elsewhere; returns how many ran here."""
    ran = 0
    while max_units is None or ran < max_units:
        fail_stale_trials(plan.study)  # a dead worker's unit goes back to the queue (its retry callback)
        trial = claim(plan)
        if trial is None:
            if not plan.trials(TrialState.RUNNING):
                break
            time.sleep(min(heartbeat_s, 5.0))  # wait for them to finish, or to be found dead
            continue
        unit = trial.user_attrs[UNIT_ATTR]
        plan.storage.set_trial_user_attr(trial._trial_id, "worker", f"{platform.node()}:{os.getpid()}")
        LOGGER.info("unit %s (trial %d): started", unit["key"], trial.number)
        try:
            with heartbeat(plan, trial._trial_id, heartbeat_s):
                run_unit(store, unit, protocol, overrides or {}, device)
        except BaseException:
            plan.storage.set_trial_state_values(trial._trial_id, TrialState.FAIL)
            raise
        plan.storage.set_trial_state_values(trial._trial_id, TrialState.COMPLETE, values=[0.0])
        LOGGER.info("unit %s (trial %d): done", unit["key"], trial.number)
        ran += 1
    return ran
