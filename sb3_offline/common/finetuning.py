"""Online fine-tuning of an offline model (thesis §4.4.1): the settings it swaps in and out, the exploration
schedule, and the env step a checkpoint saved mid-step completes on resumption (mixed into
:class:`~sb3_offline.common.offline_algorithm.OfflineAlgorithm`)."""

from __future__ import annotations

from typing import Any, TypeVar

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback

from sb3_offline.common.callbacks import GradientStepProgressBar
from sb3_offline.common.policies import (
    describe_space,
)

SelfModel = TypeVar("SelfModel", bound="FinetuneMixin")

#: the ``infos`` entries SB3's ``_store_transition`` / ``_update_info_buffer`` and the buffer read
_STORED_INFO_KEYS = ("terminal_observation", "TimeLimit.truncated", "episode", "is_success")


class FinetuneMixin:
    """``finetune``: online training of an offline model with its online transitions appended to the offline data in
    the same buffer; naive (no BC term) or conservative (BC kept), with a decaying exploration."""

    def finetune(
        self: SelfModel,
        env: GymEnv,
        total_timesteps: int | None = None,
        conservative: bool = True,
        eps_start: float = 0.2,
        eps_end: float = 0.02,
        eps_decay_steps: int | None = None,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "finetune",
        reset_num_timesteps: bool = False,
        progress_bar: bool = False,
        resume: bool = False,
    ) -> SelfModel:
        """Online fine-tuning (thesis §4.4.1): act in ``env`` with exploration decayed linearly from
        ``eps_start`` to ``eps_end`` over ``eps_decay_steps`` env steps (default: 10 % of
        ``total_timesteps``), then held; every new transition is appended to the buffer that holds the
        offline data, and one update is made per transition.

        :param conservative: True (TD4-BC-FTC) keeps the offline update unchanged; False (TD4-BC-FT)
            drops the BC term and alpha (``lambda = 1 / mean |Q|``)
        :param resume: continue the fine-tuning a checkpoint was saved in (``load(..., force_reset=False)``,
            then ``load_replay_buffer`` and the env restored by the caller, see ``docs/saving.md``): the
            schedule, ``conservative`` and the end step come from the checkpoint, ``total_timesteps`` (if
            given) must equal the interrupted call's
        """
        if resume:
            session = self._finetune_session
            if session is None:
                raise ValueError("finetune(resume=True) needs a model loaded from a checkpoint saved during finetune")
            if total_timesteps is not None and total_timesteps != session["total"]:
                raise ValueError(
                    f"the interrupted finetune ran total_timesteps={session['total']}, got {total_timesteps}"
                )
            if self._last_obs is None:
                raise ValueError(
                    "finetune(resume=True) continues from the saved last observation: load the checkpoint with "
                    "force_reset=False and an env restored to the state it had at the checkpoint"
                )
            conservative, reset_num_timesteps = session["conservative"], False
        else:
            if total_timesteps is None:
                raise ValueError("finetune needs total_timesteps (or resume=True)")
            decay = max(1, int(0.1 * total_timesteps) if eps_decay_steps is None else int(eps_decay_steps))
            start = self.num_timesteps if not reset_num_timesteps else 0
            session = dict(
                total=int(total_timesteps),
                start=start,
                end=start + int(total_timesteps),
                eps=(float(eps_start), float(eps_end), decay),
                conservative=bool(conservative),
            )
            self._pending_step = None
        if self.env is None or self.env is not env:
            self._adopt_env_spaces(env)
            self.set_env(env, force_reset=not resume)
        self._finetune_overrides = dict(
            use_bc=self.use_bc,
            learning_starts=self.learning_starts,
            train_freq=self.train_freq,
            gradient_steps=self.gradient_steps,
            action_noise=self.action_noise,
            _exploration_eps=None,
        )
        self._finetune_session = session
        self._exploration_eps = session["eps"]
        self._finetune_start = session["start"]
        self.use_bc = session["conservative"]
        self.learning_starts = 0
        self.train_freq, self.gradient_steps = 1, 1  # one update per new transition
        self._convert_train_freq()
        self.action_noise = self._finetune_noise()
        callbacks = [_StepRecorder(complete_pending=resume)]
        for item in callback if isinstance(callback, list) else [] if callback is None else [callback]:
            callbacks.append(item if isinstance(item, BaseCallback) else ConvertCallback(item))
        if progress_bar:  # SB3's rich bar is silent when stdout is not a terminal; this one logs lines then
            callbacks.append(GradientStepProgressBar())
        try:
            OffPolicyAlgorithm.learn(
                self,
                session["end"] - (self.num_timesteps if not reset_num_timesteps else 0),
                callback=CallbackList(callbacks),
                log_interval=log_interval,
                tb_log_name=tb_log_name,
                reset_num_timesteps=reset_num_timesteps,
                progress_bar=False,
            )
        finally:
            overrides, self._finetune_overrides = self._finetune_overrides, None
            self.__dict__.update(overrides)
            self._finetune_session = self._pending_step = None
        return self

    def _finetune_noise(self) -> Any:
        """The action noise while fine-tuning (TD3BC: Gaussian, decaying); epsilon-greedy algorithms: None."""
        return None

    def _store_transition(
        self,
        replay_buffer: Any,
        buffer_action: np.ndarray,
        new_obs: Any,
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)  # type: ignore[arg-type]
        self._pending_step = None  # the step is now part of the buffer

    def _acting_state(self) -> dict[str, Any]:
        """What the algorithm computed when it chose the pending step's action and needs to store it (kept with
        a pending step across a checkpoint); none by default."""
        return {}

    def _set_acting_state(self, state: dict[str, Any]) -> None:
        """Restores :meth:`_acting_state` before a pending step is finished.

        :param state: what :meth:`_acting_state` returned
        """

    def _complete_pending_step(self) -> None:
        """Finishes the env step a checkpoint was saved in the middle of (SB3 runs the callbacks, and so
        ``CheckpointCallback``, after ``env.step`` and before storing the transition and training on it):
        what ``collect_rollouts`` and ``learn`` would have done next in the interrupted run."""
        step, self._pending_step = self._pending_step, None
        if step is None:
            return
        self._set_acting_state(step.get("acting_state", step))  # (older checkpoints kept it in the step itself)
        dones, infos = step["dones"], step["infos"]
        self._update_info_buffer(infos, dones)
        self._store_transition(
            self.replay_buffer, step["buffer_actions"], step["new_obs"], step["rewards"], dones, infos
        )
        self._update_current_progress_remaining(self.num_timesteps, self._total_timesteps)
        self._on_step()
        for idx, done in enumerate(dones):
            if done:
                self._episode_num += 1
                if self.action_noise is not None:
                    self.action_noise.reset(**(dict(indices=[idx]) if len(dones) > 1 else {}))
        if self.num_timesteps > self.learning_starts:
            self.train(batch_size=self.batch_size, gradient_steps=self.gradient_steps)

    def _adopt_env_spaces(self, env: GymEnv) -> None:
        """A model built from data alone has spaces inferred from the data (e.g. observation bounds from
        its min/max); an env whose spaces differ only in bounds replaces them, anything else is an error."""
        env_obs, env_act = env.observation_space, env.action_space
        if self.env is not None or (env_obs == self.observation_space and env_act == self.action_space):
            return
        same_obs = env_obs.shape == self.observation_space.shape and type(env_obs) is type(self.observation_space)
        same_act = env_act == self.action_space or (
            isinstance(env_act, spaces.Box)
            and isinstance(self.action_space, spaces.Box)
            and env_act.shape == self.action_space.shape
            and np.array_equal(env_act.low, self.action_space.low)
            and np.array_equal(env_act.high, self.action_space.high)
        )
        if not (same_obs and same_act):
            diffs = []
            if not same_obs:
                diffs.append(f"observations {describe_space(env_obs)} vs {describe_space(self.observation_space)}")
            if not same_act:
                bounds = " (same shape, different bounds)" if env_act.shape == self.action_space.shape else ""
                diffs.append(f"actions {describe_space(env_act)} vs {describe_space(self.action_space)}{bounds}")
            raise ValueError(f"env spaces do not match the model's (env vs model): {'; '.join(diffs)}")
        self.observation_space, self.action_space = env_obs, env_act
        for module in (self.policy, self.actor, self.critic, self.actor_target, self.critic_target):
            module.observation_space = env_obs

    @property
    def exploration_rate(self) -> float:
        """Current epsilon (TD4BC) / Gaussian noise std (TD3BC) during ``finetune``."""
        if self._exploration_eps is None:
            return 0.0
        start, end, decay = self._exploration_eps
        frac = min(1.0, (self.num_timesteps - self._finetune_start) / decay)
        return start + frac * (end - start)


class _StepRecorder(BaseCallback):
    """First callback of ``finetune``: keeps the env step SB3 has taken but not yet stored while the other
    callbacks run, so that a checkpoint saved by them can finish it on resumption; with ``complete_pending``
    it finishes such a step of a loaded checkpoint before the first new one."""

    def __init__(self, complete_pending: bool = False) -> None:
        super().__init__()
        self.complete_pending = complete_pending

    def _on_training_start(self) -> None:
        if self.complete_pending:
            self.model._complete_pending_step()  # type: ignore[attr-defined]

    def _on_step(self) -> bool:
        step = {key: self.locals[key] for key in ("buffer_actions", "new_obs", "rewards", "dones")}
        # only what storing the transition reads from infos: the rest may not pickle (env objects, handles)
        step["infos"] = [{k: v for k, v in info.items() if k in _STORED_INFO_KEYS} for info in self.locals["infos"]]
        step["acting_state"] = self.model._acting_state()  # type: ignore[attr-defined]
        self.model._pending_step = step  # type: ignore[attr-defined]
        return True
