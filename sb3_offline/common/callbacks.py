"""Callbacks for offline training."""

from __future__ import annotations

from stable_baselines3.common.callbacks import ProgressBarCallback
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
