"""Resumable offline training with periodic evaluation and the training statistics the thesis plots.

:func:`train_resumable` trains a model in segments that end at every checkpoint and milestone; after each
segment the model is saved (atomically, ``ckpt-<step>.zip``) and then ``state.json`` is rewritten to name it,
together with the evaluation curve and the logged ``train/*`` statistics so far. A killed run therefore
restarts from its last checkpoint with its curves intact: ``Algo.load(path, dataset=...)`` refills the
frozen buffer and training continues with ``reset_num_timesteps=False``. How exact the continuation is
(RNG and optimiser states) is decided by the library's ``save``/``load``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import KVWriter, Logger

from sb3_offline.common.atomic import atomic_write

from .store import LOGGER, read_state, write_state

#: training statistics kept in the curves (``train/<name>`` as the algorithms log them)
TRAIN_KEYS = ("q_pi_mean", "critic_loss", "actor_loss", "bc_loss", "lambda", "q_mean")

#: called as ``FAULT_HOOK(run_key, seed, step)`` after every checkpoint; tests use it to interrupt a run
FAULT_HOOK: Callable[[str, int, int], None] | None = None


class _CaptureWriter(KVWriter):
    """An SB3 logger output that keeps the ``train/*`` values of every dump as ``{"step": n, name: value}``."""

    def __init__(self, records: list[dict[str, float]]) -> None:
        self.records = records

    def write(self, key_values: dict[str, Any], key_excluded: dict[str, Any], step: int = 0) -> None:
        record: dict[str, float] = {"step": int(step)}
        for name in TRAIN_KEYS:
            value = key_values.get(f"train/{name}")
            if value is not None:
                record[name] = float(value)
        if len(record) > 1 and (not self.records or self.records[-1]["step"] < record["step"]):
            self.records.append(record)

    def close(self) -> None:
        pass


def capture_train_stats(model: BaseAlgorithm, records: list[dict[str, float]]) -> None:
    """Routes the model's logger dumps into ``records`` (no files, no stdout)."""
    model.set_logger(Logger(folder=None, output_formats=[_CaptureWriter(records)]))


class EveryNSteps(BaseCallback):
    """Calls ``fn(num_timesteps)`` whenever the model's step count is a multiple of ``every`` (counted on
    ``num_timesteps``, not on calls, so that it keeps its rhythm across resumed segments)."""

    def __init__(self, every: int, fn: Callable[[int], None]) -> None:
        super().__init__()
        self.every = int(every)
        self.fn = fn

    def _on_step(self) -> bool:
        if self.every > 0 and self.model.num_timesteps % self.every == 0:
            self.fn(int(self.model.num_timesteps))
        return True


def save_model(model: BaseAlgorithm, path: Path) -> None:
    """``model.save`` through a temporary file renamed over ``path`` (never a half-written zip)."""
    with atomic_write(path) as tmp:
        model.save(tmp)


def segment_ends(start: int, total: int, checkpoint_freq: int, milestones: tuple[int, ...] = ()) -> list[int]:
    """Steps after ``start`` at which training pauses to checkpoint: multiples of ``checkpoint_freq``,
    the milestones and ``total``, sorted."""
    ends = set(range(checkpoint_freq, total, checkpoint_freq)) if checkpoint_freq > 0 else set()
    ends |= {m for m in milestones if 0 < m <= total}
    ends.add(total)
    return sorted(e for e in ends if e > start)


def keep_final_only(folder: Path) -> None:
    """After a run's row is written: its last checkpoint becomes ``final.zip`` and the resume state goes (a
    LunarLander checkpoint is ~3 MB with 256-256 nets; 195 of them add up)."""
    state = read_state(folder)
    if state is None:
        return
    os.replace(folder / state["model"], folder / "final.zip")
    (folder / "state.json").unlink(missing_ok=True)


def train_resumable(
    folder: Path,
    run_key: str,
    seed: int,
    total_steps: int,
    build: Callable[[], BaseAlgorithm],
    load: Callable[[Path], BaseAlgorithm],
    checkpoint_freq: int,
    log_freq: int,
    evaluate: Callable[[BaseAlgorithm, int], dict[str, float]] | None = None,
    eval_freq: int = 0,
    milestones: tuple[int, ...] = (),
    on_milestone: Callable[[int, dict[str, Any]], None] | None = None,
) -> tuple[BaseAlgorithm, dict[str, Any]]:
    """Trains ``build()`` (or the checkpoint in ``folder``) offline to ``total_steps`` gradient steps.

    :param folder: the run's checkpoint folder (``state.json``, ``ckpt-<step>.zip``, ``snap-<m>.zip``)
    :param run_key: name of the run, for logs and :data:`FAULT_HOOK`
    :param seed: the run's seed, for logs and :data:`FAULT_HOOK`
    :param total_steps: gradient steps in all
    :param build: makes the fresh model (with its dataset)
    :param load: loads a checkpoint path with the dataset attached
    :param checkpoint_freq: gradient steps between two checkpoints
    :param log_freq: gradient steps between two records of the training statistics
    :param evaluate: ``evaluate(model, step) -> dict`` run every ``eval_freq`` steps; the dicts (with
        ``step``) form ``state["evals"]``
    :param eval_freq: gradient steps between two evaluations
    :param milestones: steps at which a copy of the model is kept as ``snap-<step>.zip``
    :param on_milestone: ``on_milestone(step, state)`` once that milestone's copy and ``state.json`` are on disk
        (e.g. to write the milestone's row while training goes on); a resumed run first calls it again for the
        milestones its checkpoint had passed (with the checkpoint's state), so it must do nothing twice. The
        random-number states training draws from are put back after it: the run continues as without it
    :return: the trained model and its state (``step``, ``evals``, ``train``, ``resumed_from``,
        ``train_seconds``)
    """
    folder.mkdir(parents=True, exist_ok=True)

    def _milestone(step: int) -> None:
        if on_milestone is not None:
            rng = model._get_resume_state()  # what a load or an evaluation in the callback may reseed
            try:
                on_milestone(step, state)
            finally:
                model._set_resume_state(rng)

    state = read_state(folder)
    if state is not None:
        model = load(folder / state["model"])
        if int(model.num_timesteps) != int(state["step"]):
            raise RuntimeError(
                f"{folder / state['model']}: model at step {model.num_timesteps}, state.json says {state['step']}"
            )
        for passed in (m for m in milestones if m <= int(state["step"])):  # killed before its callback ran
            _milestone(passed)
        state["resumed_from"] = int(state["step"])
        LOGGER.info("%s seed %d: resuming from its checkpoint at step %d", run_key, seed, state["step"])
    else:
        model = build()
        state = {"step": 0, "model": None, "evals": [], "train": [], "resumed_from": 0, "train_seconds": 0.0}
    capture_train_stats(model, state["train"])

    def _evaluate(step: int) -> None:
        if evaluate is not None and (not state["evals"] or state["evals"][-1]["step"] < step):
            state["evals"].append({"step": step, **evaluate(model, step)})

    callback = EveryNSteps(eval_freq, _evaluate) if evaluate is not None and eval_freq > 0 else None
    for end in segment_ends(int(model.num_timesteps), total_steps, checkpoint_freq, milestones):
        t0 = time.perf_counter()
        model.learn_offline(
            end - int(model.num_timesteps), callback=callback, log_interval=log_freq, reset_num_timesteps=False
        )
        state["train_seconds"] = float(state["train_seconds"]) + time.perf_counter() - t0
        name = f"ckpt-{end}.zip"
        save_model(model, folder / name)
        if end in milestones:
            save_model(model, folder / f"snap-{end}.zip")
            state.setdefault("milestone_seconds", {})[str(end)] = round(float(state["train_seconds"]), 2)
        state["step"], state["model"] = end, name
        write_state(folder, state)
        if end in milestones:
            _milestone(end)
        if FAULT_HOOK is not None:
            FAULT_HOOK(run_key, seed, end)
    return model, state
