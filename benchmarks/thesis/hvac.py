"""Tables 6.4-6.7: TD4-BC on the HVAC supermarket, trained on 2016 data, tested through 2017.

Per (dataset, zone, seed) one offline run is trained to the largest of ``protocol.hvac_steps`` and a copy is
kept at each of them (the thesis: "we evaluate our algorithm at different points in the training
procedure", §6.2); each copy is run greedily through 2017 (Tables 6.4 / 6.6). The copy at
``protocol.finetune_base`` is then fine-tuned online while it runs through 2017 (TD4-BC-FT / -FTC,
Tables 6.5 / 6.7), and "TD4 online" trains the unregularised discrete TD3 through 2017 from scratch
(Table 6.7). The behaviour policies run through 2017 as the baselines (FQI keeps learning, epsilon 0.02).
A fine-tuning year is not checkpointed: a run killed in it restarts from the offline copy.
"""

from __future__ import annotations

import functools
import json
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

import hvac_gym
from hvac_gym.controllers import PIConstController
from hvac_gym.evaluation import YearResult, evaluate_year
from hvac_gym.offline.datasets import DATASET_VERSION, cache_path, generate_dataset, load_fqi_agent
from sb3_offline import TD4BC
from sb3_offline.common.progress import ProgressLog
from sb3_offline.datasets import OfflineDataset

from . import engine
from .protocols import FinetuneConfig, Protocol
from .store import LOGGER, ResultStore
from .tables import (
    HVAC_TABLES,
    HVAC_YEAR_TEST,
    HVAC_YEAR_TRAIN,
    TD4BC_BEST,
    ZONES,
    baseline_run_id,
    finetune_run_id,
    hvac_dataset_name,
    offline_run_id,
    online_run_id,
    selected,
)

DATASET_SEED = 0  # the datasets of the thesis are one year each: one dataset per zone and controller
HVAC_DATA = ("fqi", "pi-const")  # the two behaviour policies whose 2016 data the tables train on
FT_EPS_END = 0.02  # §6.2.1: epsilon decayed linearly to 0.02, then kept
TD4_ONLINE_EPS_START = 1.0  # Table 6.7 "TD4 Online eps-start=1.0"
#: minutes to train FQI online through 2016 for one zone (hvac_gym/README.md: "~6 min")
FQI_MINUTES = "6"


@functools.lru_cache(maxsize=8)
def _dataset(zone: str, data: str, kwargs_json: str) -> OfflineDataset:
    kwargs = json.loads(kwargs_json)
    if data == "fqi" and not cache_path(zone, data, HVAC_YEAR_TRAIN, DATASET_SEED, None, **kwargs).exists():
        LOGGER.warning(
            "FQI dataset of zone %s is not in the cache: training FQI online through %d (about %s min per zone "
            "for the full year)",
            zone,
            HVAC_YEAR_TRAIN,
            FQI_MINUTES,
        )
    return generate_dataset(zone, data, HVAC_YEAR_TRAIN, DATASET_SEED, None, **kwargs)


def hvac_dataset(zone: str, data: str, protocol: Protocol) -> OfflineDataset:
    """The 2016 dataset of ``data`` ("fqi" / "pi-const") for ``zone`` (generated and cached on first use)."""
    return _dataset(zone, data, json.dumps(protocol.hvac_dataset_kwargs, sort_keys=True))


@functools.lru_cache(maxsize=8)
def _fingerprint(zone: str, data: str, kwargs_json: str) -> str:
    return _dataset(zone, data, kwargs_json).fingerprint()


def dataset_sha256(zone: str, data: str, protocol: Protocol) -> str | None:
    """sha256 of the transitions of the 2016 dataset a row's policy was trained on or made (``None`` for the
    rows that use no dataset, "TD4 online")."""
    if data not in HVAC_DATA:
        return None
    return _fingerprint(zone, data, json.dumps(protocol.hvac_dataset_kwargs, sort_keys=True))


def _year(policy: Any, zone: str, seed: int, protocol: Protocol, finetune: dict | None = None) -> YearResult:
    return evaluate_year(
        policy,
        zone,
        year=HVAC_YEAR_TEST,
        finetune=finetune,
        seed=seed,
        n_episodes=protocol.hvac_eval_episodes,
        **protocol.hvac_eval_kwargs,
    )


def year_row(result: YearResult) -> dict[str, Any]:
    """Metrics and curves of one run through the test year, as plain JSON."""
    return {
        "metrics": {"12m": result.mean_12m, "6m": result.mean_6m, "episodes": len(result.returns)},
        "kpis": {k: float(v) for k, v in result.kpis.items()},
        "curves": {
            "returns": [float(r) for r in result.returns],
            "dates": [d.isoformat() for d in result.episode_dates],
            "action_counts": {s: np.asarray(c).tolist() for s, c in result.action_counts.items()},
        },
    }


def _base_row(table: str, run_id: str, seed: int, data: str, zone: str, protocol: Protocol) -> dict[str, Any]:
    return {
        "table": table,
        "kind": "hvac",
        "run_id": run_id,
        "seed": int(seed),
        "config": {"data": data, "zone": zone, **TD4BC_BEST},
        "dataset": {
            "name": hvac_dataset_name(zone, data),
            "kwargs": protocol.hvac_dataset_kwargs,
            "sha256": dataset_sha256(zone, data, protocol),  # which transitions exactly
            "cache_version": DATASET_VERSION,
        },
        "sizes": {
            "hvac_steps": list(protocol.hvac_steps),
            "finetune_base": protocol.finetune_base,
            "eval_kwargs": protocol.hvac_eval_kwargs,
            "eval_episodes": protocol.hvac_eval_episodes,
            "net_arch": list(protocol.net_arch),
            "batch_size": protocol.batch_size,
        },
    }


def _offline_key(data: str, zone: str) -> str:
    return f"TD4BC|{hvac_dataset_name(zone, data)}|offline"


def _build(dataset: OfflineDataset, seed: int, protocol: Protocol, device: str) -> TD4BC:
    return TD4BC.load_dataset(
        dataset,
        action_mask_fn=hvac_gym.action_mask,
        seed=seed,
        device=device,
        batch_size=protocol.batch_size,
        policy_kwargs=protocol.policy_kwargs,
        **TD4BC_BEST,
    )


# ---------------------------------------------------------------------------- the units of work
def run_baseline(store: ResultStore, table: str, data: str, zone: str, seed: int, protocol: Protocol) -> None:
    """The behaviour policy through 2017 (FQI: the agent that made the dataset, learning on)."""
    t0 = time.perf_counter()
    if data == "pi-const":
        policy: Any = PIConstController()
    else:
        hvac_dataset(zone, data, protocol)  # makes (and caches) the agent with its data
        policy = load_fqi_agent(zone, HVAC_YEAR_TRAIN, DATASET_SEED, None, **protocol.hvac_dataset_kwargs)
    row = _base_row(table, baseline_run_id(data, zone), seed, data, zone, protocol)
    row["config"] = {"data": data, "zone": zone, "policy": data}
    row.update(year_row(_year(policy, zone, seed, protocol)))
    row["wall_seconds"] = round(time.perf_counter() - t0, 2)
    store.append(row)


def run_offline(
    store: ResultStore, data: str, zone: str, seed: int, protocol: Protocol, device: str, wait: bool = False
) -> bool:
    """Trains (or resumes) the offline run of (data, zone, seed), keeps a copy at every milestone and appends
    a 2017 row for each milestone that has none, as soon as training passes it (a kill loses no finished
    milestone); False when another process holds the run (with ``wait``: waits for that process, then finds
    the work done)."""
    table = "6.4" if data == "fqi" else "6.6"
    key = _offline_key(data, zone)
    dataset = hvac_dataset(zone, data, protocol)
    folder = store.checkpoint_dir(key, seed)
    with store.claim(key, seed, wait=wait) as mine:
        if not mine:
            LOGGER.info("%s seed %d is being run by another process: skipped", key, seed)
            return False
        milestones = tuple(sorted(set(protocol.hvac_steps) | {protocol.finetune_base}))

        def write_row(steps: int, state: dict[str, Any]) -> None:
            """The 2017 row of the copy at ``steps`` (once: a rerun or a resumed run skips it)."""
            run_id = offline_run_id(data, zone, steps)
            if steps not in protocol.hvac_steps or (run_id, seed) in store.done():
                return
            t0 = time.perf_counter()
            model = TD4BC.load(folder / f"snap-{steps}.zip", device=device)
            row = _base_row(table, run_id, seed, data, zone, protocol)
            row["config"]["steps"] = steps
            row.update(year_row(_year(model, zone, seed, protocol)))
            row["curves"]["train"] = [r for r in state["train"] if r["step"] <= steps]
            # seconds at the milestone; a copy made before they were recorded: pro rata of the state's
            seconds = state.get("milestone_seconds", {}).get(str(steps))
            if seconds is None:
                seconds = round(float(state["train_seconds"]) * steps / max(int(state["step"]), 1), 2)
            row["train_seconds"] = seconds
            row["resumed_from_step"] = state["resumed_from"]
            row["wall_seconds"] = round(time.perf_counter() - t0, 2)
            store.append(row)

        _, state = engine.train_resumable(
            folder,
            key,
            seed,
            max(milestones),
            build=lambda: _build(dataset, seed, protocol, device),
            load=lambda path: TD4BC.load(path, dataset=dataset, device=device),
            checkpoint_freq=protocol.checkpoint_freq,
            log_freq=protocol.log_freq,
            milestones=milestones,
            on_milestone=write_row,  # each milestone's row as soon as it is passed (or on resume)
        )
    return True


def run_finetune(
    store: ResultStore, table: str, data: str, zone: str, seed: int, protocol: Protocol, ft: FinetuneConfig, device: str
) -> None:
    """TD4-BC-FT / -FTC: the offline copy at ``finetune_base`` fine-tuned online while it runs through 2017."""
    key = _offline_key(data, zone)
    snapshot = store.checkpoint_dir(key, seed) / f"snap-{protocol.finetune_base}.zip"
    if not snapshot.exists():
        run_offline(store, data, zone, seed, protocol, device, wait=True)  # a process running it: wait for it
    dataset = hvac_dataset(zone, data, protocol)
    t0 = time.perf_counter()
    model = TD4BC.load(snapshot, dataset=dataset, device=device)  # online rows join the offline data
    finetune = {"conservative": ft.conservative, "eps_start": ft.eps_start, "eps_end": FT_EPS_END}
    run_id = finetune_run_id(data, zone, protocol.finetune_base, ft.method, ft.eps_start)
    row = _base_row(table, run_id, seed, data, zone, protocol)
    row["config"].update(method=ft.method, eps_start=ft.eps_start, eps_end=FT_EPS_END, base=protocol.finetune_base)
    row.update(year_row(_year(model, zone, seed, protocol, finetune=finetune)))
    row["wall_seconds"] = round(time.perf_counter() - t0, 2)
    store.append(row)


def run_td4_online(store: ResultStore, table: str, zone: str, seed: int, protocol: Protocol, device: str) -> None:
    """ "TD4 online": the discrete TD3 without BC, trained from scratch while it runs through 2017."""
    env = hvac_gym.HVACSupermarketEnv(zone=zone, year=HVAC_YEAR_TEST)
    model = TD4BC(
        "MlpPolicy",
        None,
        observation_space=env.observation_space,
        action_space=env.action_space,
        use_bc=False,
        action_mask_fn=hvac_gym.action_mask,
        seed=seed,
        device=device,
        batch_size=protocol.batch_size,
        policy_kwargs=protocol.policy_kwargs,
        **TD4BC_BEST,
    )
    t0 = time.perf_counter()
    finetune = {"conservative": False, "eps_start": TD4_ONLINE_EPS_START, "eps_end": FT_EPS_END}
    row = _base_row(table, online_run_id(zone), seed, "none", zone, protocol)
    row["config"] = {"zone": zone, "method": "TD4-online", "eps_start": TD4_ONLINE_EPS_START, **TD4BC_BEST}
    row.update(year_row(_year(model, zone, seed, protocol, finetune=finetune)))
    row["wall_seconds"] = round(time.perf_counter() - t0, 2)
    store.append(row)


# ---------------------------------------------------------------------------- a table
def table_units(table: str, protocol: Protocol, seeds: tuple[int, ...]) -> list[tuple[str, str, int, Any]]:
    """``(run_id, zone, seed, what)`` of every row the table needs; ``what`` is ``"baseline"``, ``"offline"``,
    ``"online"`` or a :class:`FinetuneConfig`."""
    data, part = HVAC_TABLES[table]
    units: list[tuple[str, str, int, Any]] = []
    for zone in ZONES:
        base_seeds = seeds if data == "pi-const" else tuple(s for s in protocol.fqi_baseline_seeds)
        units += [(baseline_run_id(data, zone), zone, s, "baseline") for s in base_seeds]
        for seed in seeds:
            if part == "offline":
                units += [(offline_run_id(data, zone, n), zone, seed, "offline") for n in protocol.hvac_steps]
            else:
                if protocol.finetune_base in protocol.hvac_steps:  # the "TD4-BC" starting-point row
                    units.append((offline_run_id(data, zone, protocol.finetune_base), zone, seed, "offline"))
                for ft in protocol.finetunes:
                    units.append(
                        (finetune_run_id(data, zone, protocol.finetune_base, ft.method, ft.eps_start), zone, seed, ft)
                    )
                if table == "6.7" and protocol.td4_online:
                    units.append((online_run_id(zone), zone, seed, "online"))
    return units


def work_units(
    store: ResultStore,
    table: str,
    protocol: Protocol,
    seeds: tuple[int, ...],
    only: Sequence[str] | None = None,
) -> list[tuple[str, str, int, Any]]:
    """The table's units of work that still lack rows, as :func:`table_units` gives them, with the milestone rows
    of one offline run folded into one unit (``run_id`` then names its first missing milestone)."""
    done = store.done()
    todo = [u for u in table_units(table, protocol, seeds) if (u[0], u[2]) not in done and selected(u[0], only)]
    out, offline = [], set()
    for run_id, zone, seed, what in todo:
        if what == "offline":
            if (zone, seed) in offline:
                continue
            offline.add((zone, seed))
        out.append((run_id, zone, seed, what))
    return out


def unit_key(table: str, unit: tuple[str, str, int, Any]) -> str:
    """A unit's name in a shared plan: its run id, or for an offline run the run of all its milestones."""
    run_id, zone, seed, what = unit
    data, _ = HVAC_TABLES[table]
    name = _offline_key(data, zone) if what == "offline" else run_id
    return f"{name}|seed={seed}"


def run_unit(store: ResultStore, table: str, unit: tuple[str, str, int, Any], protocol: Protocol, device: str) -> None:
    """Runs one unit of :func:`work_units` (its rows are appended as they are made)."""
    data, _ = HVAC_TABLES[table]
    _, zone, seed, what = unit
    if what == "baseline":
        run_baseline(store, table, data, zone, seed, protocol)
    elif what == "offline":
        run_offline(store, data, zone, seed, protocol, device)
    elif what == "online":
        run_td4_online(store, table, zone, seed, protocol, device)
    else:
        run_finetune(store, table, data, zone, seed, protocol, what, device)


def run_table(
    store: ResultStore,
    table: str,
    protocol: Protocol,
    seeds: tuple[int, ...],
    device: str = "cpu",
    max_runs: int | None = None,
    only: Sequence[str] | None = None,
) -> int:
    """Runs every row of an HVAC table that is not in the results yet (whose run id matches a pattern of ``only``,
    when given; an offline run writes all its milestones' rows); returns how many units ran."""
    todo = work_units(store, table, protocol, seeds, only)
    if max_runs is not None:
        todo = todo[:max_runs]
    LOGGER.info("Table %s (%s): %d runs to do", table, protocol.name, len(todo))
    with ProgressLog(total=len(todo), desc=f"Table {table} ({protocol.name})", unit="runs") as progress:
        for unit in todo:
            if (unit[0], unit[2]) not in store.done():  # not written meanwhile, e.g. by another process
                run_unit(store, table, unit, protocol, device)
            progress.update()
    return len(todo)
