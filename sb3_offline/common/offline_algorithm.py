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
from typing import Any, TypeVar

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
from sb3_offline.common.policies import get_normalization, set_normalization
from sb3_offline.common.threads import ThreadsArg, set_num_threads

SelfOffline = TypeVar("SelfOffline", bound="OfflineAlgorithm")

#: gradient steps between two dumps of the logger in offline training, unless told otherwise
DEFAULT_OFFLINE_LOG_INTERVAL = 1000


class OfflineAlgorithm(OffPolicyAlgorithm):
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
        policy_delay: int = 2,
        alpha: float = 2.5,
        use_bc: bool = True,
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
            buffer_size=0,  # replaced: see self.buffer_size below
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
        self.buffer_size = buffer_size  # type: ignore[assignment]
        self.policy_delay = policy_delay
        self.alpha = alpha
        self.use_bc = use_bc
        self.normalize_observations = normalize_observations
        self.normalization_eps = normalization_eps
        self.evict_offline = evict_offline
        self.compile_train = compile_train
        self.compile_kwargs = compile_kwargs
        self.dataset_source = dataset if isinstance(dataset, str) else None
        self._dataset = None
        self._finetune_start = 0
        self._finetune_steps = 0
        self._exploration_eps: tuple[float, float, int] | None = None  # (start, end, decay steps)
        self._stat_sums: dict[str, th.Tensor] = {}
        self._stat_counts: dict[str, int] = {}

        if dataset is not None:
            from sb3_offline.datasets import as_dataset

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

    def _setup_model(self) -> None:
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        self.policy = self.policy_class(
            self.observation_space, self.action_space, self.lr_schedule, **self.policy_kwargs
        ).to(self.device)
        self._convert_train_freq()
        self._create_aliases()
        discrete = isinstance(self.action_space, spaces.Discrete)
        n_rows = 0 if self._dataset is None else len(self._dataset)
        self.replay_buffer = TensorReplayBuffer(
            self.observation_space,
            self.action_space,
            device=self.device,
            capacity=max(n_rows, 1024) if self.buffer_size is None else min(max(n_rows, 1024), self.buffer_size),
            max_size=self.buffer_size,
            evict_offline=self.evict_offline,
            with_masks=discrete,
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

    def _normalize(self, obs: th.Tensor) -> th.Tensor:
        """``(s - mu) / (sigma + eps)`` with the model's statistics, (B, obs_dim) -> (B, obs_dim)."""
        return (obs.reshape(len(obs), -1) - self._obs_mean) / self._obs_std

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfOffline],
        path: Any,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        dataset: Any = None,
        **kwargs: Any,
    ) -> SelfOffline:
        """SB3's ``load``; with ``dataset`` the frozen buffer is refilled (the saved normalisation is kept),
        so that offline training can continue."""
        model = super().load(path, env, device, custom_objects, print_system_info, force_reset, **kwargs)
        if dataset is not None:
            model.attach_dataset(dataset)
        return model

    def attach_dataset(self, dataset: Any, update_normalization: bool = False) -> None:
        """Puts ``dataset`` in the (empty) buffer as offline data, e.g. after ``load``. The normalisation
        statistics are recomputed from it only with ``update_normalization``."""
        from sb3_offline.datasets import as_dataset

        if len(self.replay_buffer) > 0:
            raise ValueError("attach_dataset needs an empty buffer; this model's buffer already holds data.")
        self._dataset = as_dataset(dataset, observation_space=self.observation_space, action_space=self.action_space)
        self.dataset_source = dataset if isinstance(dataset, str) else self.dataset_source
        self._load_into_buffer(self._dataset, update_normalization=update_normalization)

    def _load_into_buffer(self, dataset: Any, update_normalization: bool = True) -> None:
        """Copies the dataset to the device and (by default) sets the normalisation statistics from it."""
        if update_normalization:
            self._set_normalization_from(dataset)
        self.replay_buffer.extend(**self._buffer_rows(dataset), offline=True)

    def _set_normalization_from(self, dataset: Any) -> None:
        obs = np.asarray(dataset.observations, dtype=np.float32).reshape(len(dataset), -1)
        if self.normalize_observations:
            mean = obs.mean(axis=0, dtype=np.float64)
            std = obs.std(axis=0, dtype=np.float64) + self.normalization_eps
        else:
            mean, std = np.zeros(obs.shape[1]), np.ones(obs.shape[1])
        set_normalization(self.policy, mean, std)

    def _buffer_rows(self, dataset: Any) -> dict[str, Any]:
        """The dataset as ``TensorReplayBuffer.extend`` arguments: Box actions scaled to [-1, 1], masks of
        ``s`` and ``s'``, and ``dones`` = terminals (time-outs are not terminals: they bootstrap)."""
        actions = np.asarray(dataset.actions)
        if isinstance(self.action_space, spaces.Box):
            actions = self.policy.scale_action(actions.reshape(len(dataset), -1).astype(np.float32))
        masks, next_masks = self._dataset_masks(dataset)
        return dict(
            observations=dataset.observations,
            actions=actions,
            rewards=dataset.rewards,
            next_observations=dataset.next_observations,
            dones=np.asarray(dataset.terminals, dtype=bool),
            action_masks=masks,
            next_action_masks=next_masks,
        )

    def _dataset_masks(self, dataset: Any) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Masks of ``s`` and ``s'`` for every transition (discrete actions only).

        From ``action_mask_fn`` when given (applied to ``observations`` and ``next_observations``); else
        from the dataset's ``action_masks``, where the mask of ``s'`` is that of the next row of the same
        episode (all-True after an episode end, where it is not needed or not known).
        """
        if not isinstance(self.action_space, spaces.Discrete):
            return None, None
        from_fn = self._masks_from_fn(dataset.observations)
        if from_fn is not None:
            return from_fn, self._masks_from_fn(dataset.next_observations)
        masks = getattr(dataset, "action_masks", None)
        if masks is None:
            return None, None
        masks = np.asarray(masks, dtype=bool)
        ends = np.asarray(dataset.terminals, dtype=bool) | np.asarray(dataset.timeouts, dtype=bool)
        next_masks = np.ones_like(masks)
        same_episode = ~ends[:-1]
        next_masks[:-1][same_episode] = masks[1:][same_episode]
        return masks, next_masks

    def _set_training_mode(self) -> None:
        """``policy.set_training_mode(True)`` only when it is not already on: walking the module tree costs
        more than a small network's whole update, and ``predict`` switches it off again when needed."""
        if not self.policy.training:
            self.policy.set_training_mode(True)

    # ------------------------------------------------------------------ masks (overridden by TD4BC)
    def _masks_from_fn(self, observations: np.ndarray) -> np.ndarray | None:
        """Masks (N, n) from the model's ``action_mask_fn`` for raw observations (N, obs_dim); None without one."""
        return None

    # ------------------------------------------------------------------ statistics
    @property
    def has_offline_data(self) -> bool:
        """True while the buffer holds a dataset (offline rows)."""
        return self.replay_buffer is not None and self.replay_buffer.n_offline > 0

    @property
    def observation_normalization(self) -> tuple[np.ndarray, np.ndarray]:
        """(mean, std) applied to raw observations, std including ``normalization_eps``."""
        return get_normalization(self.policy)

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
        total_steps: int,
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
            total_steps += self.num_timesteps
        self._total_timesteps = total_steps
        self._num_timesteps_at_start = self.num_timesteps
        if not self._custom_logger:
            self._logger = utils.configure_logger(self.verbose, self.tensorboard_log, tb_log_name, reset_num_timesteps)
        callback = self._init_callback(offline_progress_bars(callback), progress_bar=False)
        if progress_bar:
            callback = CallbackList([callback, GradientStepProgressBar()])
            callback.init_callback(self)
        return total_steps, callback

    def learn_offline(
        self: SelfOffline,
        total_steps: int,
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

        :param total_steps: number of gradient steps (``num_timesteps`` counts them)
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
        total_steps, callback = self._setup_offline_learn(
            total_steps, callback, reset_num_timesteps, tb_log_name or type(self).__name__, progress_bar
        )
        total_timesteps = total_steps  # the name SB3 callbacks read from locals()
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
    def finetune(
        self: SelfOffline,
        env: GymEnv,
        total_timesteps: int,
        conservative: bool = True,
        eps_start: float = 0.2,
        eps_end: float = 0.02,
        eps_decay_steps: int | None = None,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "finetune",
        reset_num_timesteps: bool = False,
        progress_bar: bool = False,
    ) -> SelfOffline:
        """Online fine-tuning (thesis §4.4.1): act in ``env`` with exploration decayed linearly from
        ``eps_start`` to ``eps_end`` over ``eps_decay_steps`` env steps (default: 10 % of
        ``total_timesteps``), then held; every new transition is appended to the buffer that holds the
        offline data, and one update is made per transition.

        :param conservative: True (TD4-BC-FTC) keeps the offline update unchanged; False (TD4-BC-FT)
            drops the BC term and alpha (``lambda = 1 / mean |Q|``)
        """
        if self.env is None or self.env is not env:
            self._adopt_env_spaces(env)
            self.set_env(env)
        decay = max(1, int(0.1 * total_timesteps) if eps_decay_steps is None else int(eps_decay_steps))
        self._exploration_eps = (float(eps_start), float(eps_end), decay)
        self._finetune_start = self.num_timesteps if not reset_num_timesteps else 0
        previous = (self.use_bc, self.learning_starts, self.train_freq, self.gradient_steps)
        self.use_bc = conservative
        self.learning_starts = 0
        self.train_freq, self.gradient_steps = 1, 1  # one update per new transition
        self._convert_train_freq()
        try:
            OffPolicyAlgorithm.learn(
                self,
                total_timesteps,
                callback=callback,
                log_interval=log_interval,
                tb_log_name=tb_log_name,
                reset_num_timesteps=reset_num_timesteps,
                progress_bar=progress_bar,
            )
        finally:
            self.use_bc, self.learning_starts, self.train_freq, self.gradient_steps = previous
            self._exploration_eps = None
        return self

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
            raise ValueError(
                f"env spaces {env_obs} / {env_act} do not match the model's {self.observation_space} / "
                f"{self.action_space}"
            )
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

    def _excluded_save_params(self) -> list[str]:
        aliases = ["actor", "actor_target", "critic", "critic_target", "_obs_mean", "_obs_std"]
        aliases += ["pi_net", "pi_target_net", "q_nets", "q_target_nets"]  # re-created from the policy
        internal = ["_dataset", "_stat_sums", "_stat_counts", "_online_params", "_target_params", "_np_random"]
        return super()._excluded_save_params() + aliases + internal + ["_last_action_masks"]

    # ------------------------------------------------------------------ offline diagnostics
    def _target_q(self, next_obs: th.Tensor, rewards: th.Tensor, dones: th.Tensor, next_masks: Any) -> th.Tensor:
        """Critic target ``y`` (B,) from *normalised* next states."""
        raise NotImplementedError

    def _q1(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """``Q_1(s, a)`` (B,) from *normalised* states."""
        raise NotImplementedError

    def validation_td_error(self, dataset: Any, batch_size: int = 4096) -> float:
        """Mean squared TD error ``(Q_1(s, a) - y)^2`` of the critic on held-out transitions (an offline
        model-selection signal that needs no environment). ``dataset``: anything ``load_dataset`` accepts."""
        from sb3_offline.datasets import as_dataset

        data = as_dataset(dataset, observation_space=self.observation_space, action_space=self.action_space)
        held_out = TensorReplayBuffer(
            self.observation_space,
            self.action_space,
            device=self.device,
            capacity=len(data),
            with_masks=self.replay_buffer.with_masks,
        )
        held_out.extend(**self._buffer_rows(data), offline=True)
        total = 0.0
        with th.no_grad():
            for start in range(0, len(held_out), batch_size):
                rows = slice(start, start + batch_size)
                f = {name: values[rows] for name, values in held_out.fields().items()}
                next_masks = f.get("next_action_masks")
                obs, next_obs = self._normalize(f["observations"]), self._normalize(f["next_observations"])
                y = self._target_q(next_obs, f["rewards"], f["dones"], next_masks)
                total += float(((self._q1(obs, f["actions"]) - y) ** 2).sum())
        return total / max(len(held_out), 1)
