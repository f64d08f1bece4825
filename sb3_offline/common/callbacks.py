"""Callbacks for offline training."""

from __future__ import annotations

from typing import Any

from stable_baselines3.common.callbacks import CallbackList, ProgressBarCallback
from tqdm.rich import tqdm


class GradientStepProgressBar(ProgressBarCallback):
    """SB3's progress bar counted in gradient steps: offline training has no env (SB3's bar reads
    ``training_env.num_envs``), and one callback step is one gradient step."""

    def _on_training_start(self) -> None:
        total = self.locals.get("total_timesteps", self.model._total_timesteps)
        self.pbar = tqdm(total=max(int(total) - self.model.num_timesteps, 0))

    def _on_step(self) -> bool:
        self.pbar.update(1)
        return True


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
