"""Saving and loading of offline models: crash-safe zips, the random-number and update state that make a resume
exact, exported policies and replay buffers (mixed into
:class:`~sb3_offline.common.offline_algorithm.OfflineAlgorithm`)."""

from __future__ import annotations

import io
import pathlib
import random
import warnings
from typing import Any, TypeVar

import numpy as np
import torch as th
from stable_baselines3.common.save_util import load_from_zip_file, recursive_getattr, save_to_zip_file
from stable_baselines3.common.type_aliases import GymEnv

from sb3_offline.common.atomic import atomic_write, clean_orphaned_temporaries
from sb3_offline.common.export import export_policy

SelfModel = TypeVar("SelfModel", bound="SavingMixin")

#: name under which a saved model keeps its random-number states and training mode (see ``save``)
RESUME_STATE_KEY = "_resume_state"
#: the training networks ``_create_heads`` names (views of the policy's modules, maybe compiled): never saved, they
#: are re-created from the policy on load
HEADS = ("pi_net", "pi_target_net", "q_nets", "q_target_nets")


def _with_suffix(path: str | pathlib.Path, suffix: str) -> pathlib.Path:
    """``path`` with ``.suffix`` appended when it has none (SB3's rule for ``save``)."""
    path = pathlib.Path(path)
    return path if path.suffix else pathlib.Path(f"{path}.{suffix}")


def _zip_path(path: str | pathlib.Path) -> pathlib.Path:
    """The file SB3 reads or writes for ``path``: itself if it exists or has a suffix, else ``path.zip``."""
    path = pathlib.Path(path)
    return path if path.exists() else _with_suffix(path, "zip")


class SavingMixin:
    """``save`` / ``load`` of an offline model: the zip is written atomically (a crash leaves the previous file), and
    the random-number states, update counter and training mode travel with it so that training resumes exactly."""

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfModel],
        path: Any,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        dataset: Any = None,
        **kwargs: Any,
    ) -> SelfModel:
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

    def _excluded_save_params(self) -> list[str]:
        aliases = ["actor", "actor_target", "critic", "critic_target", "_obs_mean", "_obs_std", *HEADS]
        internal = ["_dataset", "_stat_sums", "_stat_counts", "_online_params", "_target_params", "_np_random"]
        internal += ["_finetune_overrides"]  # replaced by the values it holds (see save)
        return super()._excluded_save_params() + aliases + internal
