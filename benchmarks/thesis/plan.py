"""``--plan``: what each table still lacks and about how much CPU time it needs, before running anything.

The rates are those measured on the 2-core machine with one torch thread (benchmarks/thesis/README.md,
"Expected run times"); they exclude making datasets.
"""

from __future__ import annotations

import numpy as np

from .hvac import table_units
from .lunar import lunar_runs
from .progress import done_fraction, in_flight, plan_lines
from .protocols import FinetuneConfig, Protocol
from .store import ResultStore
from .tables import HVAC_TABLES

#: TD4-BC / TD3-BC gradient steps/s per run, 256-256 nets, batch 256, as the runner trains them: 5 seeds in one
#: train_many batch, two runner processes on the 2 cores. Measured 2026-12-23: the thesis protocol's batches
#: ran 21-26 batch steps/s (105-130 per run; run logs in benchmarks/results/thesis/thesis/). One process alone
#: on the idle machine does more (K = 10: 187 per run, docs/many_seeds.md).
LUNAR_STEPS_PER_S = 120.0
#: TD4-BC on HVAC, with masks, one run per process: the thesis protocol's Table 6.6 ran 61-63 steps/s per run with
#: two runner processes (2026-12-24, rows' train_seconds); 107-131 in the quick runs of 2026-12-15
HVAC_STEPS_PER_S = 62.0
LUNAR_EVAL_ENV_STEPS_PER_S = 4000.0  # greedy LunarLander evaluation
LUNAR_MEAN_EPISODE_STEPS = 500  # between a landing (~250) and a hovering untrained lander (1,000)
HVAC_GREEDY_YEAR_S = 9.0  # 8.7-9.3 s next to a training process (2026-12-24 run logs); 4.6 s on 2026-12-15
HVAC_FINETUNE_YEAR_S = 150.0
FQI_BASELINE_YEAR_S = 600.0  # FQI keeps learning (refits) through 2017
OPENING_DAYS_2017 = 361  # episodes of the test year


def measured_lunar_rate(store: ResultStore) -> tuple[float, int] | None:
    """``(run-steps/s, rows)``: the median all-in rate (training and evaluation) of this protocol's finished
    LunarLander batches, ``gradient_steps x seeds / wall seconds`` per runner process; None without such rows."""
    rates = []
    for row in store.rows():
        if row.get("kind") == "lunar" and row.get("batched") and row.get("wall_seconds"):
            n = len(row.get("batch_seeds") or [row["seed"]])
            rates.append(row["sizes"]["gradient_steps"] * n / float(row["wall_seconds"]))
    return (float(np.median(rates)), len(rates)) if rates else None


def lunar_run_seconds(protocol: Protocol, measured: float | None = None) -> float:
    """CPU seconds of one LunarLander run: ``lunar_steps / measured`` (a measured all-in run-steps/s), else the
    estimate from the default training and evaluation rates."""
    if measured:
        return protocol.lunar_steps / measured
    n_evals = protocol.lunar_steps // protocol.eval_freq
    episode = min(LUNAR_MEAN_EPISODE_STEPS, protocol.eval_max_episode_steps or LUNAR_MEAN_EPISODE_STEPS)
    evaluation = n_evals * protocol.n_eval_episodes * episode / LUNAR_EVAL_ENV_STEPS_PER_S
    return protocol.lunar_steps / LUNAR_STEPS_PER_S + evaluation


def year_fraction(protocol: Protocol) -> float:
    """Share of the 2017 opening days a test run covers."""
    n = protocol.hvac_eval_episodes
    return 1.0 if n is None else min(1.0, n / OPENING_DAYS_2017)


def plan(store: ResultStore, tables: list[str], protocol: Protocol, seeds: tuple[int, ...]) -> str:
    """One line per table: runs left and estimated CPU time (tables run in this order share their runs; a
    LunarLander run with a checkpoint counts for the steps it has left), then the runs in progress."""
    done = set(store.done())
    started = in_flight(store, tuple(tables))
    lines, total = [], 0.0
    measured = measured_lunar_rate(store)
    if measured is not None:
        lines.append(f"LunarLander rate: {measured[0]:.0f} run-steps/s per process, training and evaluation, the "
                     f"median of this protocol's {measured[1]} batched rows")  # fmt: skip
    else:
        lines.append(f"LunarLander rate: the default estimate ({LUNAR_STEPS_PER_S:.0f} run-steps/s training, "
                     "evaluation extra): no batched row of this protocol yet")  # fmt: skip
    for table in tables:
        if table in HVAC_TABLES:
            units = [u for u in table_units(table, protocol, seeds) if (u[0], u[2]) not in done]
            pipelines = {(u[1], u[2]) for u in units if u[3] == "offline"}
            seconds = len(pipelines) * max(protocol.hvac_steps) / HVAC_STEPS_PER_S
            year = year_fraction(protocol)
            seconds += sum(HVAC_GREEDY_YEAR_S * year for u in units if u[3] == "offline")
            online = [u for u in units if isinstance(u[3], FinetuneConfig) or u[3] == "online"]
            seconds += len(online) * HVAC_FINETUNE_YEAR_S * year
            base_s = FQI_BASELINE_YEAR_S if HVAC_TABLES[table][0] == "fqi" else HVAC_GREEDY_YEAR_S
            seconds += sum(base_s * year for u in units if u[3] == "baseline")
            left = len(units)
            done |= {(u[0], u[2]) for u in units}
        else:
            todo = [
                (r.run_id, s)
                for r in lunar_runs(table, protocol.lunar_learning_rates)
                for s in seeds
                if (r.run_id, s) not in done
            ]
            todo = list(dict.fromkeys(todo))
            run_s = lunar_run_seconds(protocol, measured[0] if measured else None)
            seconds = sum(run_s * (1 - done_fraction(started, r, s, protocol.lunar_steps)) for r, s in todo)
            left = len(todo)
            done |= set(todo)
        total += seconds
        lines.append(f"Table {table}: {left} rows to do, ~{seconds / 3600:.2f} CPU-hours")
    lines.append(f"all: ~{total / 3600:.2f} CPU-hours (one torch thread per process; datasets not included)")
    lines += plan_lines(started, protocol.lunar_steps)
    return "\n".join(lines)
