"""Base class of the offline algorithms: an SB3 ``OffPolicyAlgorithm`` that can hold a frozen dataset.

What it adds to SB3:

* construction from a dataset (``load_dataset``) with or without an env; the spaces then come from the
  dataset or are given explicitly;
* ``learn_offline``: gradient steps on the frozen buffer, one callback step per gradient step, so SB3
  callbacks (``EvalCallback``, ``CheckpointCallback``, ...) work unchanged; ``learn`` trains offline too
  whenever the model holds a dataset, which is how rl-zoo3 drives it;
* ``finetune``: online fine-tuning (thesis §4.4.1) with the online transitions appended to the offline
  data in the same buffer;
* state normalisation from the dataset statistics, stored in the policy (see ``common.policies``).
"""

from __future__ import annotations

import sys
import time
from collections import deque
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common import utils
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EvalCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import safe_mean

from sb3_offline.common.buffers import TensorReplayBuffer
from sb3_offline.common.callbacks import GradientStepProgressBar, offline_progress_bars
from sb3_offline.common.finetuning import FinetuneMixin
from sb3_offline.common.offline_data import OfflineDataMixin
from sb3_offline.common.policies import (
    NormalizedFlattenExtractor,
    describe_space,
)
from sb3_offline.common.saving import SavingMixin
from sb3_offline.common.threads import ThreadsArg, set_num_threads
from sb3_offline.datasets.loading import as_dataset

SelfOffline = TypeVar("SelfOffline", bound="OfflineAlgorithm")


#: gradient steps between two dumps of the logger in offline training, unless told otherwise
DEFAULT_OFFLINE_LOG_INTERVAL = 1000


class OfflineAlgorithm(SavingMixin, OfflineDataMixin, FinetuneMixin, OffPolicyAlgorithm):
    """Common machinery of :class:`~sb3_offline.TD3BC` and :class:`~sb3_offline.TD4BC`.

    :param dataset: logged transitions: a path, a dict of arrays with D4RL keys, an
        ``sb3_offline.datasets.OfflineDataset`` or a registered dataset id. ``None`` trains online.
    :param observation_space: spaces to use when there is neither an env nor space information in the data
    :param normalize_observations: normalise states with the dataset mean/std (thesis eq. 4.7)
    :param normalization_eps: the ``eps`` of ``(s - mu) / (sigma + eps)``
    :param evict_offline: once ``buffer_size`` is reached, let online transitions overwrite offline ones
        (by default only the oldest online transitions are overwritten)
    :param buffer_size: cap on the number of stored transitions (``None``: grow without limit)
    :param compile_train: run the networks through ``torch.compile`` in training (opt-in; on CUDA the
        default mode is ``"reduce-overhead"``, i.e. CUDA graphs, which removes the per-step launch overhead)
    :param compile_kwargs: arguments for ``torch.compile`` (e.g. ``{"backend": "aot_eager"}``)
    """

    replay_buffer: TensorReplayBuffer  # type: ignore[assignment]
    #: hook: the algorithm's buffer stores action masks (of s and s'), a discrete algorithm's
    uses_action_masks: ClassVar[bool] = False
    #: the behaviour-cloning term is on: set by each subclass (its own ``use_bc`` argument); ``finetune``
    #: switches it off while it runs in naive mode (``conservative=False``)
    use_bc: bool

    def __init__(
        self,
        policy: str | type,
        env: GymEnv | str | None,
        learning_rate: float | Schedule,
        dataset: Any = None,
        buffer_size: int | None = None,
        learning_starts: int = 0,
        batch_size: int = 256,
        tau: float = 0.005,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        action_noise: Any = None,
        normalize_observations: bool = True,
        normalization_eps: float = 1e-3,
        evict_offline: bool = False,
        compile_train: bool = False,
        compile_kwargs: dict[str, Any] | None = None,
        observation_space: spaces.Space | None = None,
        action_space: spaces.Space | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        supported_action_spaces: tuple[type[spaces.Space], ...] | None = None,
        _init_setup_model: bool = True,
    ) -> None:
        super().__init__(
            policy,
            env,  # type: ignore[arg-type]
            learning_rate,
            buffer_size=buffer_size,  # type: ignore[arg-type]  # None: no cap (our _setup_model reads it)
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            action_noise=action_noise,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            seed=seed,
            sde_support=False,
            supported_action_spaces=supported_action_spaces,
        )
        self.normalize_observations = normalize_observations
        self.normalization_eps = normalization_eps
        self.evict_offline = evict_offline
        self.compile_train = compile_train
        self.compile_kwargs = compile_kwargs
        self.dataset_source = dataset if isinstance(dataset, str) else None
        self._dataset = None
        self._finetune_start = 0
        self._exploration_eps: tuple[float, float, int] | None = None  # (start, end, decay steps)
        self._finetune_overrides: dict[str, Any] | None = None  # own values of what finetune changes meanwhile
        self._finetune_session: dict[str, Any] | None = None  # schedule and end step of a running finetune
        self._pending_step: dict[str, Any] | None = None  # env step taken, not yet stored (see _StepRecorder)
        self._stat_sums: dict[str, th.Tensor] = {}
        self._stat_counts: dict[str, int] = {}

        self._check_action_space(self.action_space if env is not None else action_space)
        if dataset is not None:
            self._dataset = as_dataset(
                dataset,
                observation_space=self.observation_space if env is not None else observation_space,
                action_space=self.action_space if env is not None else action_space,
            )
        if env is None:
            if observation_space is None or action_space is None:
                if self._dataset is None:
                    if not _init_setup_model:  # SB3's load() fills the spaces afterwards
                        return
                    raise ValueError(
                        f"{type(self).__name__} needs an env, a dataset or explicit observation_space and "
                        "action_space to know its spaces."
                    )
                observation_space = observation_space or self._dataset.observation_space
                action_space = action_space or self._dataset.action_space
            if supported_action_spaces is not None and not isinstance(action_space, supported_action_spaces):
                raise ValueError(
                    f"{type(self).__name__} supports action spaces {supported_action_spaces}, got {action_space}"
                )
            self._check_action_space(action_space)
            self.observation_space = observation_space
            self.action_space = action_space
            self.n_envs = 1
        if _init_setup_model:
            self._setup_model()

    # ------------------------------------------------------------------ construction
    @classmethod
    def load_dataset(
        cls: type[SelfOffline], dataset: Any, env: GymEnv | str | None = None, **kwargs: Any
    ) -> SelfOffline:
        """Builds a model on a frozen buffer of logged transitions.

        :param dataset: a path, dict of arrays with D4RL keys, ``OfflineDataset`` or registered dataset id
        :param env: optional env (gives the spaces and is used by ``finetune``/evaluation)
        :param kwargs: any constructor argument (``alpha``, ``policy_delay``, ``learning_rate``, ...)
        """
        policy = kwargs.pop("policy", "MlpPolicy")
        return cls(policy, env, dataset=dataset, **kwargs)

    def _check_action_space(self, action_space: spaces.Space | None) -> None:
        """Hook: refuse an action space the algorithm cannot train on (beyond ``supported_action_spaces``)."""

    def _check_features_extractor(self) -> None:
        """Training runs the networks' MLP heads on states normalised once per batch (see ``_create_aliases``),
        so the features extractor is bypassed there: anything but :class:`NormalizedFlattenExtractor` would act
        in ``predict`` but not in training, and is refused."""
        for name in ("actor", "actor_target", "critic", "critic_target"):
            extractor = getattr(self.policy, name).features_extractor
            if type(extractor) is not NormalizedFlattenExtractor:
                raise ValueError(
                    f"{type(self).__name__}: features extractor {type(extractor).__name__} (policy.{name}) is not "
                    "supported: training bypasses the features extractor (it runs the MLP heads on states "
                    "normalised with the dataset statistics), so a custom one would only act in predict. Leave "
                    "features_extractor_class at its default (NormalizedFlattenExtractor) and preprocess "
                    "observations in the env/dataset instead."
                )

    def _setup_model(self) -> None:
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        self.policy = self.policy_class(
            self.observation_space, self.action_space, self.lr_schedule, **self.policy_kwargs
        ).to(self.device)
        self._check_features_extractor()
        self._convert_train_freq()
        self._create_aliases()
        capacity = 1024 if self._dataset is None else 1  # a dataset's rows are adopted as they are (add_dataset)
        self.replay_buffer = TensorReplayBuffer(
            self.observation_space,
            self.action_space,
            device=self.device,
            capacity=capacity if self.buffer_size is None else min(capacity, self.buffer_size),
            max_size=self.buffer_size,
            evict_offline=self.evict_offline,
            with_masks=self.uses_action_masks,
        )
        if self._dataset is not None:
            self._load_into_buffer(self._dataset)
        self._online_params = [*self.actor.parameters(), *self.critic.parameters()]
        self._target_params = [*self.actor_target.parameters(), *self.critic_target.parameters()]
        self._np_random = np.random.default_rng(self.seed)  # exploration draws (epsilon-greedy / noise)

    @staticmethod
    def _gradient_step(optimizer: th.optim.Optimizer, loss: th.Tensor) -> None:
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    def _soft_update_targets(self) -> None:
        """Polyak update of every target network: ``target <- tau * online + (1 - tau) * target``."""
        with th.no_grad():
            th._foreach_lerp_(self._target_params, self._online_params, self.tau)

    def _create_aliases(self) -> None:
        """``self.actor`` etc. are the policy's networks. Training runs their MLP heads directly on states
        normalised once per batch (``_normalize``), instead of normalising again inside every network's
        features extractor; ``_create_heads`` names them, wrapped by ``torch.compile`` with
        ``compile_train`` (same parameters: the policy, which is what is saved, stays plain)."""
        self.actor, self.actor_target = self.policy.actor, self.policy.actor_target
        self.critic, self.critic_target = self.policy.critic, self.policy.critic_target
        extractor = self.policy.actor.features_extractor  # its buffers are updated in place on load
        self._obs_mean, self._obs_std = extractor.mean, extractor.std
        self._create_heads()

    def _create_heads(self) -> None:
        raise NotImplementedError

    def _maybe_compile(self, module: th.nn.Module) -> th.nn.Module:
        if not self.compile_train:
            return module
        kwargs = dict(self.compile_kwargs or {})
        if not kwargs:  # CUDA graphs remove the per-kernel launch cost that dominates small nets
            kwargs["mode"] = "reduce-overhead" if self.device.type == "cuda" else "default"
        return th.compile(module, **kwargs)

    # ------------------------------------------------------------------ saving

    def _set_training_mode(self) -> None:
        """``policy.set_training_mode(True)`` only when it is not already on: walking the module tree costs
        more than a small network's whole update, and ``predict`` switches it off again when needed."""
        if not self.policy.training:
            self.policy.set_training_mode(True)

    # ------------------------------------------------------------------ acting
    def _check_observation(self, observation: Any) -> None:
        """A clear error for an observation that is neither one observation (``obs_shape``) nor a batch
        (``(n, *obs_shape)``) of the model's Box observation space (instead of a raw numpy reshape error)."""
        if not isinstance(self.observation_space, spaces.Box) or isinstance(observation, dict):
            return
        shape, expected = tuple(np.shape(observation)), tuple(self.observation_space.shape)
        if shape != expected and shape[1:] != expected:
            batch = f"(n_envs, {', '.join(map(str, expected))})"
            raise ValueError(
                f"{type(self).__name__}.predict: observation of shape {shape} does not fit the observation space "
                f"{describe_space(self.observation_space)}: expected {expected} or {batch}"
            )

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """SB3's ``predict``, with a clear error for a wrong-shaped observation."""
        self._check_observation(observation)
        return super().predict(observation, state, episode_start, deterministic)

    # ------------------------------------------------------------------ statistics

    def _accumulate(self, **values: th.Tensor) -> None:
        """Adds one step's training statistics (0-d tensors) to running sums that stay on the device until a
        log dump (no sync per step); the values of one call are summed as one stacked vector."""
        names = tuple(values)
        step = th.stack([value.detach().float() for value in values.values()])
        self._stat_sums[names] = self._stat_sums[names] + step if names in self._stat_sums else step
        self._stat_counts[names] = self._stat_counts.get(names, 0) + 1

    def _record_train_stats(self) -> None:
        for names, total in self._stat_sums.items():
            for name, mean in zip(names, (total / self._stat_counts[names]).tolist()):
                self.logger.record(f"train/{name}", mean)
        self._stat_sums, self._stat_counts = {}, {}
        self.logger.record("train/bc_coef", float(self.use_bc))  # 0 in naive fine-tuning / "TD4 online"
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")

    def dump_logs(self) -> None:
        self._record_train_stats()
        super().dump_logs()

    # ------------------------------------------------------------------ learning
    def learn(
        self: SelfOffline,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int | None = None,
        tb_log_name: str | None = None,
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
        num_threads: ThreadsArg = "auto",
    ) -> SelfOffline:
        """Offline training (``total_timesteps`` gradient steps) when the model holds a dataset, otherwise
        SB3's online off-policy training. ``log_interval`` counts gradient steps offline, episodes online.
        ``num_threads``: torch CPU threads, see :func:`sb3_offline.common.threads.set_num_threads`."""
        set_num_threads(num_threads, self.policy, self.batch_size)
        if self.has_offline_data:
            return self.learn_offline(
                total_timesteps,
                callback=callback,
                log_interval=DEFAULT_OFFLINE_LOG_INTERVAL if log_interval is None else log_interval,
                tb_log_name=tb_log_name or type(self).__name__,
                reset_num_timesteps=reset_num_timesteps,
                progress_bar=progress_bar,
                num_threads=None,
            )
        if self.env is None:
            raise ValueError(f"{type(self).__name__}.learn() needs an env when the model holds no dataset.")
        return super().learn(
            total_timesteps,
            callback=callback,
            log_interval=4 if log_interval is None else log_interval,
            tb_log_name=tb_log_name or type(self).__name__,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )

    def _setup_offline_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback,
        reset_num_timesteps: bool,
        tb_log_name: str,
        progress_bar: bool,
    ) -> tuple[int, BaseCallback]:
        """``BaseAlgorithm._setup_learn`` without touching an env (there may be none)."""
        self.start_time = time.time_ns()
        if self.ep_info_buffer is None or reset_num_timesteps:
            self.ep_info_buffer = deque(maxlen=self._stats_window_size)
            self.ep_success_buffer = deque(maxlen=self._stats_window_size)
        if reset_num_timesteps:
            self.num_timesteps = 0
            self._episode_num = 0
        else:
            total_timesteps += self.num_timesteps
        self._total_timesteps = total_timesteps
        self._num_timesteps_at_start = self.num_timesteps
        if not self._custom_logger:
            self._logger = utils.configure_logger(self.verbose, self.tensorboard_log, tb_log_name, reset_num_timesteps)
        callback = self._init_callback(offline_progress_bars(callback), progress_bar=False)
        if progress_bar:
            callback = CallbackList([callback, GradientStepProgressBar()])
            callback.init_callback(self)
        return total_timesteps, callback

    def learn_offline(
        self: SelfOffline,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = DEFAULT_OFFLINE_LOG_INTERVAL,
        progress_bar: bool = False,
        eval_env: GymEnv | None = None,
        eval_freq: int = 5000,
        n_eval_episodes: int = 10,
        tb_log_name: str | None = None,
        reset_num_timesteps: bool = True,
        num_threads: ThreadsArg = "auto",
    ) -> SelfOffline:
        """Gradient steps on the frozen buffer only, no environment interaction.

        :param total_timesteps: number of gradient steps (``num_timesteps`` counts them; the name of SB3's
            ``learn``)
        :param callback: SB3 callback(s); ``on_step`` is called once per gradient step
        :param log_interval: gradient steps between logger dumps (0 or None: never)
        :param eval_env: if given, an ``EvalCallback`` on it every ``eval_freq`` steps (deterministic policy)
        :param num_threads: torch CPU threads: ``"auto"`` (at most the idle cores; ``OMP_NUM_THREADS`` or a
            user's ``torch.set_num_threads`` wins), a number, or ``None`` (leave torch alone); see
            :func:`sb3_offline.common.threads.set_num_threads`
        :return: self
        """
        set_num_threads(num_threads, self.policy, self.batch_size)
        if not self.has_offline_data:
            raise ValueError(f"{type(self).__name__}.learn_offline() needs a model built with a dataset.")
        if eval_env is not None:
            evaluation = EvalCallback(
                eval_env, n_eval_episodes=n_eval_episodes, eval_freq=eval_freq, verbose=self.verbose
            )
            callback = CallbackList([evaluation] + ([] if callback is None else [callback]))  # type: ignore[list-item]
        total_timesteps, callback = self._setup_offline_learn(  # SB3 callbacks read total_timesteps from locals()
            total_timesteps, callback, reset_num_timesteps, tb_log_name or type(self).__name__, progress_bar
        )
        callback.on_training_start(locals(), globals())
        while self.num_timesteps < total_timesteps:
            self.train(gradient_steps=1, batch_size=self.batch_size)
            self.num_timesteps += 1
            self._update_current_progress_remaining(self.num_timesteps, self._total_timesteps)
            callback.update_locals(locals())
            if not callback.on_step():
                break
            if log_interval and self.num_timesteps % log_interval == 0:
                self._dump_offline_logs()
        callback.on_training_end()
        return self

    def _dump_offline_logs(self) -> None:
        elapsed = max((time.time_ns() - self.start_time) / 1e9, sys.float_info.epsilon)
        self._record_train_stats()
        self.logger.record(
            "time/gradient_steps_per_s", int((self.num_timesteps - self._num_timesteps_at_start) / elapsed)
        )
        self.logger.record("time/time_elapsed", int(elapsed), exclude="tensorboard")
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        if self.ep_info_buffer:
            self.logger.record("rollout/ep_rew_mean", safe_mean([info["r"] for info in self.ep_info_buffer]))
        self.logger.dump(step=self.num_timesteps)

    # ------------------------------------------------------------------ fine-tuning

    # ------------------------------------------------------------------ offline diagnostics
