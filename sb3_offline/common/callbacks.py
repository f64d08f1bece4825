"""Callbacks for offline training."""

from __future__ import annotations

import sys
from typing import Any, TextIO

from stable_baselines3.common.callbacks import CallbackList, ProgressBarCallback
from tqdm.rich import tqdm

from sb3_offline.common.progress import DEFAULT_INTERVAL_S, ProgressLog


class GradientStepProgressBar(ProgressBarCallback):
    """SB3's progress bar counted in the model's timesteps: gradient steps offline (SB3's bar reads
    ``training_env.num_envs``, and offline training has no env), env steps in ``finetune``.

    On a terminal it is SB3's rich bar. When the stream is not a terminal (a file, a pipe, CI), a rich bar
    would print nothing until the end, so it logs plain lines instead (:class:`~sb3_offline.common.progress.
    ProgressLog`: ``done/total steps (pct), rate steps/s, elapsed, ETA`` every ``interval_s`` seconds, through
    the ``sb3_offline.progress`` logger).

    :param interval_s: seconds between two log lines when not on a terminal
    :param stream: the stream whose ``isatty()`` decides (default: ``sys.stdout`` at training start)
    """

    def __init__(self, interval_s: float = DEFAULT_INTERVAL_S, stream: TextIO | None = None) -> None:
        super().__init__()
        self.interval_s = interval_s
        self.stream = stream

    def _on_training_start(self) -> None:
        total = self.locals.get("total_timesteps", self.model._total_timesteps)
        remaining = max(int(total) - self.model.num_timesteps, 0)
        self._last_timesteps = self.model.num_timesteps
        stream = getattr(self, "stream", None) or sys.stdout  # instances converted in place have no attributes
        isatty = getattr(stream, "isatty", None)
        self.progress_log: ProgressLog | None = None
        if callable(isatty) and isatty():
            self.pbar = tqdm(total=remaining)
        else:
            self.pbar = None
            self.progress_log = ProgressLog(
                total=remaining,
                desc=f"{type(self.model).__name__} training",
                unit="steps",
                interval_s=getattr(self, "interval_s", DEFAULT_INTERVAL_S),
            )

    def _on_step(self) -> bool:
        done = self.model.num_timesteps - self._last_timesteps
        self._last_timesteps = self.model.num_timesteps
        if self.progress_log is not None:
            self.progress_log.update(done)
        else:
            self.pbar.update(done)
        return True

    def _on_training_end(self) -> None:
        if self.progress_log is not None:
            self.progress_log.close()
        elif self.pbar is not None:
            self.pbar.refresh()
            self.pbar.close()


def offline_progress_bars(callback: Any) -> Any:
    """Turns every plain SB3 ``ProgressBarCallback`` in ``callback`` (lists and ``CallbackList``s too) into a
    :class:`GradientStepProgressBar` in place, e.g. the one rl-zoo3's ``-P`` adds. In place, because the
    caller may keep the object (rl-zoo3 calls ``on_training_end`` on its own list after ``learn``); the
    subclass adds no state, so changing the instance's class is safe."""
    if type(callback) is ProgressBarCallback:
        callback.__class__ = GradientStepProgressBar
    elif isinstance(callback, list | tuple):
        for cb in callback:
            offline_progress_bars(cb)
    elif isinstance(callback, CallbackList):
        offline_progress_bars(callback.callbacks)
    return callback
