"""``OffPolicyEvalCallback``: SB3's ``EvalCallback`` with an off-policy estimate on held-out data instead of an env."""

from __future__ import annotations

import math
import os
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback, EventCallback

from sb3_offline.datasets import as_dataset
from sb3_offline.ope.estimate import evaluate
from sb3_offline.ope.result import OPEResult


class OffPolicyEvalCallback(EventCallback):
    """Every ``eval_freq`` calls (gradient steps in ``learn_offline``), estimates the model's value on
    ``val_dataset`` with :func:`sb3_offline.ope.evaluate` and logs ``ope/value``, ``ope/ci_low``, ``ope/ci_high``.

    The model is selected by the *lower* bound of the 95 % interval: a new best lower bound saves
    ``best_model_save_path/best_model.zip`` and runs ``callback_on_new_best``. As in ``EvalCallback``,
    ``best_mean_reward`` / ``last_mean_reward`` hold the best and last lower bounds, so SB3's
    ``StopTrainingOnNoModelImprovement`` and ``StopTrainingOnRewardThreshold`` work as ``callback_after_eval``
    / ``callback_on_new_best``. The evaluation leaves the global random-number state untouched (its fits use
    their own generators), so training continues as it would without the callback.

    :param val_dataset: held-out episodes (anything ``as_dataset`` accepts), not trained on
    :param eval_freq: calls between evaluations (0: never)
    :param method: ``"fqe"``, ``"wis"`` or ``"dr"``
    :param best_model_save_path: folder for ``best_model.zip`` (None: not saved)
    :param callback_on_new_best: run when the lower bound improves
    :param callback_after_eval: run after every evaluation (e.g. ``StopTrainingOnNoModelImprovement``)
    :param verbose: 1 prints each estimate
    :param evaluate_kwargs: arguments of :func:`~sb3_offline.ope.evaluate` (``n_steps``, ``n_ensemble``, ``seed``, ...)
    """

    def __init__(
        self,
        val_dataset: Any,
        eval_freq: int = 10_000,
        method: str = "fqe",
        best_model_save_path: str | None = None,
        callback_on_new_best: BaseCallback | None = None,
        callback_after_eval: BaseCallback | None = None,
        verbose: int = 1,
        **evaluate_kwargs: Any,
    ) -> None:
        super().__init__(callback_after_eval, verbose=verbose)
        self.val_dataset = as_dataset(val_dataset)
        self.eval_freq = int(eval_freq)
        self.method = method
        self.best_model_save_path = best_model_save_path
        self.callback_on_new_best = callback_on_new_best
        if callback_on_new_best is not None:
            callback_on_new_best.parent = self
        self.evaluate_kwargs = evaluate_kwargs
        self.best_mean_reward = -math.inf  #: best lower bound so far (EvalCallback's name)
        self.last_mean_reward = -math.inf  #: last lower bound
        self.results: list[tuple[int, OPEResult]] = []  #: (num_timesteps, result) of every evaluation

    def _init_callback(self) -> None:
        if self.best_model_save_path is not None:
            os.makedirs(self.best_model_save_path, exist_ok=True)
        if self.callback_on_new_best is not None:
            self.callback_on_new_best.init_callback(self.model)

    def _on_step(self) -> bool:
        if self.eval_freq <= 0 or self.n_calls % self.eval_freq != 0:
            return True
        continue_training = True
        result = evaluate(self.model, self.val_dataset, self.method, **self.evaluate_kwargs)
        self.results.append((self.num_timesteps, result))
        self.last_mean_reward = result.ci_low
        self.logger.record("ope/value", result.value)
        self.logger.record("ope/ci_low", result.ci_low)
        self.logger.record("ope/ci_high", result.ci_high)
        if self.verbose >= 1:
            print(f"OPE num_timesteps={self.num_timesteps}: {result}")
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.dump(self.num_timesteps)
        if result.ci_low > self.best_mean_reward:
            if self.verbose >= 1:
                print("New best lower bound!")
            if self.best_model_save_path is not None:
                self.model.save(os.path.join(self.best_model_save_path, "best_model"))
            self.best_mean_reward = result.ci_low
            if self.callback_on_new_best is not None:
                continue_training = self.callback_on_new_best.on_step()
        if self.callback is not None:
            continue_training = continue_training and self._on_event()
        return continue_training

    def update_child_locals(self, locals_: dict[str, Any]) -> None:
        if self.callback is not None:
            self.callback.update_locals(locals_)
