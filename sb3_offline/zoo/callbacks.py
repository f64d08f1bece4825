"""Callbacks of the zoo's offline objective: the held-out TD error reported to Optuna while a trial trains."""

from __future__ import annotations

from typing import Any

import numpy as np
import optuna
from stable_baselines3.common.callbacks import BaseCallback


class ValidationTDErrorCallback(BaseCallback):
    """Reports ``-validation_td_error(val)`` to an Optuna trial every ``eval_freq`` gradient steps.

    The negative sign turns the error into a score to maximise (the study's direction). A trial whose
    error is not finite, or that the pruner stops, ends training early and is marked pruned.
    """

    def __init__(self, trial: optuna.Trial, val_dataset: Any, eval_freq: int, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.trial = trial
        self.val_dataset = val_dataset
        self.eval_freq = max(int(eval_freq), 1)
        self.eval_idx = 0
        self.last_score = -np.inf
        self.is_pruned = False

    def evaluate(self) -> float:
        error = float(self.model.validation_td_error(self.val_dataset))  # type: ignore[attr-defined]
        self.last_score = -error if np.isfinite(error) else -np.inf
        return self.last_score

    def _on_step(self) -> bool:
        if self.n_calls % self.eval_freq != 0:
            return True
        score = self.evaluate()
        self.eval_idx += 1
        if not np.isfinite(score):
            self.is_pruned = True
            return False
        self.trial.report(score, self.eval_idx)
        if self.trial.should_prune():
            self.is_pruned = True
            return False
        return True


class TrialId(int):
    """A trial id that is true even when 0: rl-zoo3 tests ``if ... and self.trial_id`` and so would
    silently ignore ``--trial-id 0``."""

    def __bool__(self) -> bool:
        return True
