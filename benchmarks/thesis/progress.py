"""LunarLander runs that have started but not finished, read from their checkpoints (``--plan``, ``--report``).

A thesis-protocol run is 10^6 gradient steps (hours); its row, and so its table cell, exists only at the
end. Until then the checkpoints hold its evaluation curve: a ``train_many`` batch's
``batch_<step>_steps.pt`` (loaded with ``weights_only=True``: tensors and plain containers, no pickled
objects) or a single seed's ``state.json``. This module reads them so that a report can say how far each
run got and what it scores so far, kept apart from the table's scores.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch as th

from .lunar import latest_batch_checkpoint
from .store import LOGGER, ResultStore, read_state, safe_name
from .tables import THESIS_LUNAR, LunarRun, lunar_layout


@dataclass(frozen=True)
class InFlight:
    """One unfinished LunarLander run (a batch of seeds or one seed) at its last checkpoint.

    :param table: first table (of those asked for) that has this run
    :param label: its row label in that table
    :param run: the configuration
    :param seeds: the seeds it trains
    :param step: gradient steps reached (at the checkpoint)
    :param eval_steps: steps of its evaluations so far, shape (n_evals,)
    :param d4rl: D4RL score of each evaluation, shape (len(seeds), n_evals)
    :param saved_utc: when the checkpoint was written (UTC; from the checkpoint, or its file time for older ones)
    :param batched: a ``train_many`` batch (True) or one seed of ``train_resumable`` (False)
    """

    table: str
    label: str
    run: LunarRun
    seeds: tuple[int, ...]
    step: int
    eval_steps: np.ndarray
    d4rl: np.ndarray
    saved_utc: str
    batched: bool

    def so_far(self, final_evals: int) -> tuple[float, float]:
        """Mean ± std over seeds of each seed's mean D4RL score over its last ``final_evals`` evaluations so
        far: the run's score if it stopped now (nan when nothing was evaluated yet)."""
        if self.d4rl.shape[1] == 0:
            return float("nan"), float("nan")
        per_seed = self.d4rl[:, -final_evals:].mean(axis=1)
        return float(per_seed.mean()), float(per_seed.std())

    def thesis(self) -> tuple[float, float] | None:
        """The thesis's final score of this cell, ``(mean, std)``, when it prints one."""
        return THESIS_LUNAR.get(self.table, {}).get(self.label, {}).get(self.run.quality)


def _runs(tables: tuple[str, ...]) -> dict[str, tuple[str, str, LunarRun]]:
    """``safe_name(run_id) -> (table, label, run)`` for the LunarLander runs of ``tables`` (first table wins)."""
    found: dict[str, tuple[str, str, LunarRun]] = {}
    for table in tables:
        if table not in THESIS_LUNAR:
            continue
        for label, by_quality in lunar_layout(table):
            for run in by_quality.values():
                found.setdefault(safe_name(run.run_id), (table, label, run))
    return found


def _utc(path: Path) -> str:
    return dt.datetime.fromtimestamp(path.stat().st_mtime, dt.UTC).strftime("%Y-%m-%d %H:%M")


def _batch_seeds(folder: Path) -> tuple[int, ...] | None:
    """``batch-0-1-2`` -> ``(0, 1, 2)``; None for a name the runner does not write."""
    try:
        return tuple(int(s) for s in folder.name.removeprefix("batch-").split("-"))
    except ValueError:
        return None


def _read_batch(folder: Path, table: str, label: str, run: LunarRun) -> InFlight | None:
    (path, step), seeds = latest_batch_checkpoint(folder), _batch_seeds(folder)
    if path is None or seeds is None:
        return None
    try:
        ckpt = th.load(path, map_location="cpu", weights_only=True)
        evaluations = ckpt["evaluations"]
        steps = np.asarray(evaluations[0]["steps"], dtype=int)
        d4rl = np.asarray([ev["d4rl_score"] for ev in evaluations], dtype=float).reshape(len(seeds), len(steps))
    except (OSError, RuntimeError, KeyError, IndexError, ValueError) as exc:
        LOGGER.warning("%s: not a readable train_many checkpoint (%s): left out of the progress", path, exc)
        return None
    saved = ckpt.get("saved_utc")  # older checkpoints: the file's time (its checkout's, after a git clone)
    saved = saved.replace("T", " ")[:16] if isinstance(saved, str) else _utc(path)
    return InFlight(table, label, run, seeds, int(ckpt.get("step", step)), steps, d4rl, saved, True)


def _read_seed(folder: Path, seed: int, table: str, label: str, run: LunarRun) -> InFlight | None:
    state = read_state(folder)
    if state is None:
        return None
    evals = [e for e in state.get("evals", []) if "d4rl" in e]
    steps = np.asarray([e["step"] for e in evals], dtype=int)
    d4rl = np.asarray([[e["d4rl"] for e in evals]], dtype=float).reshape(1, len(evals))
    return InFlight(table, label, run, (seed,), int(state["step"]), steps, d4rl, _utc(folder / "state.json"), False)


def in_flight(store: ResultStore, tables: tuple[str, ...]) -> list[InFlight]:
    """The unfinished LunarLander runs of ``tables`` in ``store``, in table order; seeds that already have a
    row are left out (a batch's checkpoint goes only after all its rows are written)."""
    root = store.folder / "checkpoints"
    if not root.is_dir():
        return []
    done = store.done()
    runs = _runs(tables)
    found: list[InFlight] = []
    for name, (table, label, run) in runs.items():
        folder = root / name
        if not folder.is_dir():
            continue
        for batch in sorted(folder.glob("batch-*")):
            item = _read_batch(batch, table, label, run)
            if item is not None and any((run.run_id, s) not in done for s in item.seeds):
                found.append(item)
        for seed_dir in sorted(folder.glob("seed*")):
            try:
                seed = int(seed_dir.name.removeprefix("seed"))
            except ValueError:
                continue
            if (run.run_id, seed) in done:
                continue
            item = _read_seed(seed_dir, seed, table, label, run)
            if item is not None:
                found.append(item)
    order = {name: i for i, name in enumerate(runs)}
    return sorted(found, key=lambda f: (order[safe_name(f.run.run_id)], f.seeds))


def plan_lines(items: list[InFlight], total_steps: int) -> list[str]:
    """One ``--plan`` line per unfinished run."""
    return [
        f"  in progress: {f.run.run_id} seeds {list(f.seeds)} at step {f.step}/{total_steps} "
        f"({100 * f.step / max(total_steps, 1):.0f} %, checkpoint of {f.saved_utc} UTC)"
        for f in items
    ]


def done_fraction(items: list[InFlight], run_id: str, seed: int, total_steps: int) -> float:
    """Share of ``total_steps`` that (run_id, seed) has behind it in a checkpoint (0 when none)."""
    for f in items:
        if f.run.run_id == run_id and seed in f.seeds:
            return min(1.0, f.step / max(total_steps, 1))
    return 0.0
