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

import io
import pathlib
import random
import sys
import time
import warnings
from collections import deque
from typing import Any, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common import utils
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback, EvalCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.save_util import load_from_zip_file, recursive_getattr, save_to_zip_file
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import safe_mean

from sb3_offline.common.atomic import atomic_write, clean_orphaned_temporaries
from sb3_offline.common.buffers import TensorReplayBuffer
from sb3_offline.common.callbacks import GradientStepProgressBar, offline_progress_bars
from sb3_offline.common.export import export_policy
from sb3_offline.common.policies import (
    NormalizedFlattenExtractor,
    chunked_mean_std,
    describe_space,
    get_normalization,
    set_normalization,
)
from sb3_offline.common.threads import ThreadsArg, set_num_threads
from sb3_offline.datasets.loading import as_dataset

SelfOffline = TypeVar("SelfOffline", bound="OfflineAlgorithm")

#: name under which a saved model keeps its random-number states and training mode (see ``save``)
RESUME_STATE_KEY = "_resume_state"


def _with_suffix(path: str | pathlib.Path, suffix: str) -> pathlib.Path:
    """``path`` with ``.suffix`` appended when it has none (SB3's rule for ``save``)."""
    path = pathlib.Path(path)
    return path if path.suffix else pathlib.Path(f"{path}.{suffix}")


def _zip_path(path: str | pathlib.Path) -> pathlib.Path:
    """The file SB3 reads or writes for ``path``: itself if it exists or has a suffix, else ``path.zip``."""
    path = pathlib.Path(path)
    return path if path.exists() else _with_suffix(path, "zip")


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
        """Discrete actions are network output indices ``0 .. n-1``: a ``Discrete`` space with ``start != 0``
        would train on shifted actions, so it is refused."""
        if isinstance(action_space, spaces.Discrete) and int(action_space.start) != 0:
            raise ValueError(
                f"{type(self).__name__} needs a Discrete action space that starts at 0, got {action_space} "
                f"(start={int(action_space.start)}): shift the actions to 0..n-1 (e.g. with a gymnasium "
                "ActionWrapper and `a - start` in the dataset)."
            )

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
        discrete = isinstance(self.action_space, spaces.Discrete)
        capacity = 1024 if self._dataset is None else 1  # a dataset's rows are adopted as they are (add_dataset)
        self.replay_buffer = TensorReplayBuffer(
            self.observation_space,
            self.action_space,
            device=self.device,
            capacity=capacity if self.buffer_size is None else min(capacity, self.buffer_size),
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
        so that offline training can continue.

        .. warning:: A model zip is a pickle: ``load`` runs whatever code the file contains. Only load files
            you trust. To ship a trained policy without pickle, use :meth:`export` (TorchScript / ONNX).

        The file's random-number states (torch, numpy, Python ``random``, the exploration generator), update
        counter and training mode are restored, so that training continues exactly as it would have without
        the interruption (see ``docs/saving.md``); a ``seed`` different from the saved one re-seeds instead.
        Temporary files left by an interrupted save of ``path`` are removed.

        :param dataset: data to refill the frozen buffer with (anything ``load_dataset`` accepts)
        Other parameters as in SB3's ``BaseAlgorithm.load``.
        """
        if isinstance(path, (str, pathlib.Path)):
            clean_orphaned_temporaries(_zip_path(path))
        model = super().load(path, env, device, custom_objects, print_system_info, force_reset, **kwargs)
        resume_state = model.__dict__.pop(RESUME_STATE_KEY, None)
        if dataset is not None:
            model.attach_dataset(dataset)
        if resume_state is not None:
            reseed = kwargs.get("seed") is not None and kwargs["seed"] != resume_state.get("seed")
            model._set_resume_state(resume_state, restore_rng=not reseed)
        return model

    # ------------------------------------------------------------------ saving
    def save(
        self,
        path: str | pathlib.Path | io.BufferedIOBase,
        exclude: Any = None,
        include: Any = None,
    ) -> None:
        """SB3's ``save``, crash-safe: the zip is written to a temporary file in the same folder, fsynced and
        renamed over ``path``, so a kill during the save leaves the previous file intact (temporaries of killed
        saves are removed by the next save or load). Besides SB3's content the file holds both optimizers'
        states, the random-number states, and during ``finetune`` the fine-tuning progress, so that a
        checkpoint resumes exactly. Settings that ``finetune`` changes only while it runs (``use_bc``,
        ``learning_starts``, ``train_freq``, the exploration noise) are saved with their own values.

        :param path: file (``.zip`` is appended when it has no suffix) or a writable binary file object
        :param exclude: names of attributes to leave out, in addition to the default ones
        :param include: names of attributes to save even though they are excluded by default
        """
        data = self.__dict__.copy()
        excluded = set(exclude or []).union(self._excluded_save_params())
        if include is not None:
            excluded = excluded.difference(include)
        state_dicts, torch_variables = self._get_torch_save_params()
        excluded.update(name.split(".")[0] for name in state_dicts + torch_variables)
        for name in excluded:
            data.pop(name, None)
        if self._finetune_overrides is not None:  # saved during finetune: the model's own settings
            data.update(self._finetune_overrides)
        data[RESUME_STATE_KEY] = self._get_resume_state()
        pytorch_variables = {name: recursive_getattr(self, name) for name in torch_variables}
        params = self.get_parameters()
        if isinstance(path, (str, pathlib.Path)):
            target = _with_suffix(path, "zip")
            clean_orphaned_temporaries(target)
            with atomic_write(target) as tmp:
                save_to_zip_file(tmp, data=data, params=params, pytorch_variables=pytorch_variables)
        else:
            save_to_zip_file(path, data=data, params=params, pytorch_variables=pytorch_variables)

    def set_parameters(
        self, load_path_or_dict: str | dict[str, Any], exact_match: bool = True, device: th.device | str = "auto"
    ) -> None:
        """SB3's ``set_parameters``; a file saved without optimizer states (by sb3-offline before they were
        saved) is accepted with a warning, and those optimizers start afresh."""
        params = load_path_or_dict
        if not isinstance(params, dict):
            _, params, _ = load_from_zip_file(params, device=device)
        names = self._get_torch_save_params()[0]
        missing = [name for name in names if name.endswith(".optimizer") and name not in params]
        if missing and "policy" in params:
            warnings.warn(
                f"{', '.join(missing)} not in the saved parameters (a file saved by an older sb3-offline): "
                "those optimizers start afresh, so training does not continue exactly",
                stacklevel=2,
            )
            params = {**params, **{name: recursive_getattr(self, name).state_dict() for name in missing}}
        super().set_parameters(params, exact_match=exact_match, device=device)

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        """The policy (networks, targets, normalisation) and both optimizers, as SB3's TD3 saves them."""
        return ["policy", "actor.optimizer", "critic.optimizer"], []

    def _get_resume_state(self) -> dict[str, Any]:
        """What exact resumption needs beyond the saved attributes: every random-number state the training
        and acting draw from, and the policy's training mode."""
        state: dict[str, Any] = {
            "seed": self.seed,
            "torch": th.get_rng_state(),
            "numpy": np.random.get_state(),
            "python": random.getstate(),
            "np_random": self._np_random.bit_generator.state,
            "training": bool(self.policy.training),
        }
        if self.device.type == "cuda":
            state["cuda"] = th.cuda.get_rng_state(self.device)
        generator = getattr(self.replay_buffer, "generator", None)  # a buffer that samples with its own generator
        if isinstance(generator, th.Generator):
            state["buffer_generator"] = generator.get_state()
        return state

    def _set_resume_state(self, state: dict[str, Any], restore_rng: bool = True) -> None:
        """Puts back what :meth:`_get_resume_state` saved (the random-number states only with ``restore_rng``)."""
        self.policy.set_training_mode(bool(state.get("training", False)))
        if not restore_rng:
            return
        th.set_rng_state(state["torch"])
        np.random.set_state(state["numpy"])
        random.setstate(state["python"])
        self._np_random.bit_generator.state = state["np_random"]
        if "cuda" in state and self.device.type == "cuda":
            th.cuda.set_rng_state(state["cuda"], self.device)
        generator = getattr(self.replay_buffer, "generator", None)
        if "buffer_generator" in state and isinstance(generator, th.Generator):
            generator.set_state(state["buffer_generator"])

    def export(self, path: str | pathlib.Path, format: str = "torchscript") -> pathlib.Path:
        """Writes the deterministic policy, with the observation normalisation inside, as a pickle-free
        TorchScript or ONNX file that needs neither this package nor SB3 to run (crash-safe, like ``save``).
        TD4BC's graph takes an ``action_mask`` input (bool (B, n)); TD3BC's returns actions in the env's
        bounds. Its output equals ``predict(obs, deterministic=True)``; see ``sb3_offline.common.export``.

        :param path: output file; ``.pt`` (TorchScript) or ``.onnx`` is appended when it has no suffix
        :param format: ``"torchscript"`` or ``"onnx"`` (``pip install sb3-offline[export]``)
        :return: the written path
        """
        return export_policy(self, path, format=format)

    def save_replay_buffer(self, path: str | pathlib.Path | io.BufferedIOBase, include_offline: bool = True) -> None:
        """Saves the replay buffer (rows and offline/online bookkeeping), crash-safe, as tensors that
        :meth:`load_replay_buffer` reads with ``torch.load(weights_only=True)`` (no pickled code).

        :param path: file (``.pkl`` is appended when it has no suffix, as SB3 does) or a writable file object
        :param include_offline: also save the offline rows (the dataset); False saves only the online rows of
            ``finetune``, to be loaded after the same dataset is attached again (``load(..., dataset=...)``)
        """
        state = self.replay_buffer.state_dict(include_offline=include_offline)
        if isinstance(path, (str, pathlib.Path)):
            target = _with_suffix(path, "pkl")
            clean_orphaned_temporaries(target)
            with atomic_write(target) as tmp:
                th.save(state, tmp)
        else:
            th.save(state, path)

    def load_replay_buffer(self, path: str | pathlib.Path | io.BufferedIOBase, truncate_last_traj: bool = True) -> None:
        """Loads a buffer saved by :meth:`save_replay_buffer`. A file with the offline rows replaces the
        buffer; one with only the online rows is appended after the attached dataset.

        :param path: file (tried with ``.pkl`` appended when not found) or a readable file object
        :param truncate_last_traj: SB3's ``HerReplayBuffer`` option, without effect here
        """
        if isinstance(path, (str, pathlib.Path)):
            path = pathlib.Path(path)
            if not path.exists() and path.suffix == "":
                path = _with_suffix(path, "pkl")
            clean_orphaned_temporaries(path)
        try:
            state = th.load(path, map_location=self.device, weights_only=True)
        except Exception as error:  # a pickle with code, a torn file, ...: say which file
            raise ValueError(
                f"{path} is not a replay buffer saved by {type(self).__name__}.save_replay_buffer: {error}"
            ) from error
        self.replay_buffer.load_state_dict(state)

    def attach_dataset(self, dataset: Any, update_normalization: bool = False) -> None:
        """Puts ``dataset`` in the (empty) buffer as offline data, e.g. after ``load``. The normalisation
        statistics are recomputed from it only with ``update_normalization``."""
        if len(self.replay_buffer) > 0:
            raise ValueError("attach_dataset needs an empty buffer; this model's buffer already holds data.")
        self._dataset = as_dataset(dataset, observation_space=self.observation_space, action_space=self.action_space)
        self.dataset_source = dataset if isinstance(dataset, str) else self.dataset_source
        self._load_into_buffer(self._dataset, update_normalization=update_normalization)

    def _load_into_buffer(self, dataset: Any, update_normalization: bool = True) -> None:
        """Puts the dataset in the buffer as offline rows (``TensorReplayBuffer.add_dataset``: shared with the
        dataset's arrays on the CPU, not copied) and (by default) sets the normalisation statistics from it."""
        if self.buffer_size is not None and len(dataset) > self.buffer_size:
            raise ValueError(
                f"{type(self).__name__}: buffer_size={self.buffer_size} is smaller than the dataset "
                f"({len(dataset)} transitions from {getattr(dataset, 'source', 'the dataset')}): "
                f"{len(dataset) - self.buffer_size} rows would be dropped. Use buffer_size=None (no cap) or >= "
                f"{len(dataset)}."
            )
        if update_normalization:
            self._set_normalization_from(dataset)
        self.replay_buffer.add_dataset(dataset, action_mask_fn=self._dataset_mask_fn())

    def _dataset_mask_fn(self) -> Any:
        """``fn(observations (N, obs_dim)) -> bool masks (N, n)`` for dataset rows without stored masks; None
        (the default) when the algorithm has no action masks."""
        return None

    def _set_normalization_from(self, dataset: Any) -> None:
        obs = np.asarray(dataset.observations).reshape(len(dataset), -1)
        if self.normalize_observations:
            mean, std = chunked_mean_std(obs)
            std = std + self.normalization_eps
        else:
            mean, std = np.zeros(obs.shape[1]), np.ones(obs.shape[1])
        set_normalization(self.policy, mean, std)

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
    def finetune(
        self: SelfOffline,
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
    ) -> SelfOffline:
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

    def _excluded_save_params(self) -> list[str]:
        aliases = ["actor", "actor_target", "critic", "critic_target", "_obs_mean", "_obs_std"]
        internal = ["_dataset", "_stat_sums", "_stat_counts", "_online_params", "_target_params", "_np_random"]
        internal += ["_finetune_overrides"]  # replaced by the values it holds (see save)
        return super()._excluded_save_params() + aliases + internal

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
        data = as_dataset(dataset, observation_space=self.observation_space, action_space=self.action_space)
        held_out = TensorReplayBuffer.from_dataset(
            data, self.observation_space, self.action_space, device=self.device, action_mask_fn=self._dataset_mask_fn()
        )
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


#: the ``infos`` entries SB3's ``_store_transition`` / ``_update_info_buffer`` and the buffer read
_STORED_INFO_KEYS = ("terminal_observation", "TimeLimit.truncated", "episode", "is_success")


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
