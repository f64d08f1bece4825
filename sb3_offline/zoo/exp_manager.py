"""rl-zoo3's :class:`~rl_zoo3.exp_manager.ExperimentManager`, taught about offline algorithms.

What changes with respect to rl-zoo3, for ``td3bc`` and ``td4bc`` only:

* the ``dataset`` hyperparameter is required and goes to the constructor; the model trains from it
  offline (``learn`` runs gradient steps) while rl-zoo3's ``EvalCallback`` evaluates it online;
* ``normalize`` (VecNormalize) is refused with an explanation: the algorithms normalise
  observations with the frozen dataset's statistics themselves, and a VecNormalize wrapper would
  apply running statistics of the *evaluation* environment on top of them;
* ``--sampler grid`` enumerates the thesis grid; ``--objective offline`` scores a trial by the
  critics' TD error on held-out transitions instead of an online evaluation;
* RDB storages (PostgreSQL, ...) get a heartbeat and retry of trials whose worker died;
* without ``--conf-file`` the package's own ``sb3_offline/zoo/hyperparams/<algo>.yml`` is read;
* bad input fails before the run folder is created, with a message naming the file and entry: a missing
  configuration file or entry (the entries that exist are listed), an entry that is not a mapping, a
  ``dataset`` that is neither an existing path nor a registered id nor a local Minari dataset.
"""

from __future__ import annotations

import os
import pickle as pkl
import socket
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import optuna
import yaml
from huggingface_sb3 import EnvironmentName
from optuna.study import MaxTrialsCallback
from optuna.trial import TrialState
from rl_zoo3.exp_manager import ExperimentManager
from rl_zoo3.hyperparams_opt import HYPERPARAMS_SAMPLER
from rl_zoo3.utils import ALGOS

from sb3_offline.zoo.callbacks import TrialId, ValidationTDErrorCallback
from sb3_offline.zoo.multiseed import dataset_label, multiseed_objective
from sb3_offline.zoo.options import (
    NORMALIZE_ERROR,
    OBJECTIVES,
    OFFLINE_ALGOS,
    PACKAGE_HYPERPARAMS,
    ZooOptions,
    check_dataset_reference,
    closest_names,
    load_dataset,
)
from sb3_offline.zoo.samplers import grid_sampler
from sb3_offline.zoo.storage import make_storage


class OfflineExperimentManager(ExperimentManager):
    """:class:`rl_zoo3.exp_manager.ExperimentManager` for ``td3bc`` / ``td4bc`` (and every other algo).

    Constructed by ``rl_zoo3.train.train()`` with its usual arguments, plus ``zoo_options``.
    """

    def __init__(self, *args: Any, zoo_options: ZooOptions | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if self.is_offline and not kwargs.get("config"):
            # rl-zoo3's default would be its own hyperparams/ folder in site-packages, which has no offline entries
            self.config = str(PACKAGE_HYPERPARAMS / f"{self.algo}.yml")
        self.zoo_options = zoo_options or ZooOptions()
        if self.zoo_options.objective not in OBJECTIVES:
            raise ValueError(f"--objective must be one of {OBJECTIVES}, not {self.zoo_options.objective!r}")
        if self.zoo_options.sampler is not None:
            self.sampler = self.zoo_options.sampler
        if self.trial_id is not None:
            self.trial_id = TrialId(self.trial_id)
        if self.zoo_options.objective in ("offline", "fqe") and self.algo not in OFFLINE_ALGOS:
            raise ValueError(
                f"--objective {self.zoo_options.objective} needs an offline algorithm ({OFFLINE_ALGOS}), "
                f"not {self.algo!r}"
            )
        if self.zoo_options.batched and not self.is_offline:
            raise ValueError(
                f"--n-seeds, --datasets, --final-evals and --save-models need an offline algorithm "
                f"({OFFLINE_ALGOS}), not {self.algo!r}"
            )
        #: ``[(label, dataset)]`` of ``--datasets``, resolved once by :meth:`hyperparameters_optimization`
        self.trial_datasets: list[tuple[str, Any]] = []

    @property
    def is_offline(self) -> bool:
        return self.algo in OFFLINE_ALGOS

    # --- hyperparameters ---------------------------------------------------------------------------------

    def check_config(self) -> None:
        """Clear errors for a YAML configuration rl-zoo3 would choke on: the file is missing, is not a
        mapping of entries, has no entry for the key looked up (the existing ones are listed), or the entry
        is not a mapping of hyperparameters. Python configurations (``.py``, modules) are left to rl-zoo3.

        :raises FileNotFoundError: no such configuration file
        :raises ValueError: a malformed file or entry
        """
        config = str(self.config)
        if not config.endswith((".yml", ".yaml")):
            return
        path = Path(config)
        if not path.is_file():
            shipped = ", ".join(str(p) for p in sorted(PACKAGE_HYPERPARAMS.glob("*.yml")))
            raise FileNotFoundError(
                f"--conf-file {config}: no such file (relative paths start from {os.getcwd()}). Without "
                f"--conf-file, {self.algo} reads the package's own {PACKAGE_HYPERPARAMS / (self.algo + '.yml')}"
                f"{' (shipped: ' + shipped + ')' if shipped else ''}."
            )
        try:
            entries = yaml.safe_load(path.read_text())
        except yaml.YAMLError as error:
            raise ValueError(f"--conf-file {config}: not valid YAML ({error})") from error
        if not isinstance(entries, dict):
            raise ValueError(
                f"--conf-file {config}: expected a mapping of entries (env id -> hyperparameters), "
                f"got {type(entries).__name__}"
            )
        key = self.zoo_options.conf_key or self.env_name.gym_id
        if key not in entries and "default" not in entries and not self._is_atari:
            names = [str(k) for k in entries]
            raise ValueError(
                f"--conf-file {config}: no entry {key!r}{closest_names(key, names)}. Entries: {', '.join(names)}"
                + ("" if self.zoo_options.conf_key else " (pick one with --conf-key KEY)")
            )
        entry = entries.get(key, entries.get("default"))
        if entry is not None and not isinstance(entry, dict):
            raise ValueError(
                f"--conf-file {config}, entry {key!r}: expected a mapping of hyperparameters (key: value lines), "
                f"got {type(entry).__name__} {entry!r:.80}"
            )

    def read_hyperparameters(self) -> tuple[dict[str, Any], dict[str, Any]]:
        """rl-zoo3's reader after :meth:`check_config`; with ``--conf-key KEY`` the YAML entry ``KEY`` is read
        instead of ``--env``'s."""
        self.check_config()
        key = self.zoo_options.conf_key
        if key is None:
            return super().read_hyperparameters()
        env_name = self.env_name
        self.env_name = EnvironmentName(key)  # only the lookup uses it; restored below
        try:
            return super().read_hyperparameters()
        finally:
            self.env_name = env_name

    def _preprocess_normalization(self, hyperparams: dict[str, Any]) -> dict[str, Any]:
        if self.is_offline and "normalize" in hyperparams:
            value = hyperparams["normalize"]
            if value not in (False, None, "False", "false"):
                raise ValueError(NORMALIZE_ERROR.format(value=value, algo=self.algo))
            del hyperparams["normalize"]
        return super()._preprocess_normalization(hyperparams)

    def _preprocess_hyperparams(self, hyperparams: dict[str, Any]) -> Any:
        if (
            self.is_offline
            and hyperparams.get("dataset") is None
            and not self.continue_training
            and not self.zoo_options.datasets
        ):
            raise ValueError(
                f"{self.algo} trains from a dataset, but the hyperparameters for {self.env_name.gym_id} in "
                f"{self.config} have no 'dataset' key. Add one to the YAML entry or pass it on the command "
                "line: -params dataset:\"'path/to/data.npz'\" (a path or a registered dataset id)."
            )
        for index, name in enumerate(self.zoo_options.datasets):
            check_dataset_reference(name, f"--datasets, item {index}")
        if self.is_offline and hyperparams.get("dataset") is not None:
            where = f"hyperparameter 'dataset' of {self.zoo_options.conf_key or self.env_name.gym_id} in {self.config}"
            check_dataset_reference(hyperparams["dataset"], where + " or -params")
        processed = super()._preprocess_hyperparams(hyperparams)
        if self._eval_env_kwargs_args is None:
            # rl-zoo3 binds eval_env_kwargs to the *command-line* env_kwargs before the YAML's are read, so a
            # YAML `env_kwargs` (HVAC zone B) would reach the training env only and the evaluation env would
            # run the defaults (zone E). Without --eval-env-kwargs, evaluate on the training env's kwargs.
            self.eval_env_kwargs = self.env_kwargs
        return processed

    # --- training ----------------------------------------------------------------------------------------

    def learn(self, model: Any) -> None:
        """rl-zoo3's ``learn``; an offline model continued with ``-i`` keeps counting: rl-zoo3 calls
        ``model.learn(n)`` with SB3's default ``reset_num_timesteps=True``, which would restart
        ``num_timesteps`` (and, offline, ``_n_updates``) at 0; here they go on from the loaded model's, so that
        ``-i`` continues the run it loads (the same weights as one uninterrupted run, see docs/saving.md)."""
        if not (self.continue_training and self.is_offline):
            super().learn(model)
            return
        kwargs: dict[str, Any] = {}
        if self.log_interval > -1:  # rl-zoo3's convention: -1 default, < -1 no logging
            kwargs["log_interval"] = self.log_interval
        elif self.log_interval < -1:
            kwargs["log_interval"] = None
        if self.callbacks:
            kwargs["callback"] = self.callbacks
        try:
            model.learn(self.n_timesteps, reset_num_timesteps=False, **kwargs)
        except KeyboardInterrupt:  # as rl-zoo3: the model is still saved
            pass
        finally:
            if self.callbacks:
                self.callbacks[0].on_training_end()
            if model.env is not None:
                try:
                    model.env.close()
                except EOFError:
                    pass

    # --- sweeps ------------------------------------------------------------------------------------------

    def _create_sampler(self, sampler_method: str) -> optuna.samplers.BaseSampler:
        if sampler_method == "grid":
            return grid_sampler(self.zoo_options.grid_seed)
        return super()._create_sampler(sampler_method)

    def objective(self, trial: optuna.Trial) -> float:
        # which worker ran the trial: shows the distribution over machines in the report
        trial.set_user_attr("worker", f"{socket.gethostname()}:{os.getpid()}")
        if self.zoo_options.batched and self.is_offline:
            return multiseed_objective(self, trial, self.zoo_options.n_seeds)
        if self.zoo_options.objective == "offline":
            return self.offline_objective(trial)
        return super().objective(trial)

    def offline_objective(self, trial: optuna.Trial) -> float:
        """Train on the dataset minus held-out episodes; score = minus the critics' TD error on them.

        The environment is created only to read its spaces; it is never reset or stepped.
        """
        kwargs = self._hyperparams.copy()
        kwargs.update(HYPERPARAMS_SAMPLER[self.algo](trial, self.n_actions, 1, {}))
        dataset = load_dataset(kwargs.pop("dataset"))
        if not hasattr(dataset, "split"):
            raise TypeError(f"--objective offline needs a dataset with .split(), got {type(dataset).__name__}")
        train_set, val_set = dataset.split(self.zoo_options.val_fraction, seed=self.seed)
        env = self.create_envs(1, no_log=True)
        observation_space, action_space = env.observation_space, env.action_space
        env.close()
        model = ALGOS[self.algo](
            env=None,
            dataset=train_set,
            observation_space=observation_space,
            action_space=action_space,
            tensorboard_log=None,
            seed=None,
            verbose=self.verbose if self.verbose >= 2 else 0,
            device=self.device,
            **kwargs,
        )
        eval_freq = max(int(self.n_timesteps / max(self.n_evaluations or 1, 1)), 1)
        callback = ValidationTDErrorCallback(trial, val_set, eval_freq)
        try:
            model.learn(self.n_timesteps, callback=callback)
        except (AssertionError, ValueError) as error:
            print(f"trial {trial.number} failed ({error}); pruned")
            raise optuna.exceptions.TrialPruned() from error
        if callback.is_pruned:
            raise optuna.exceptions.TrialPruned()
        score = callback.evaluate() if callback.n_calls % callback.eval_freq else callback.last_score
        trial.set_user_attr("validation_td_error", -score)
        return score

    def hyperparameters_optimization(self) -> None:
        """rl-zoo3's optimisation loop, with this package's storages, samplers and objective."""
        if self.verbose > 0:
            print(f"Optimizing hyperparameters (objective: {self.zoo_options.objective})")
        if self.storage is not None and self.study_name is None:
            warnings.warn(
                f"--storage {self.storage} without --study-name: Optuna generates a name, so other workers "
                "cannot join this study. Pass the same --study-name to every worker.",
                stacklevel=2,
            )
        self.tensorboard_log = None
        if self.is_offline and "dataset" in self._hyperparams and not self.zoo_options.datasets:
            # resolve (generate, download, read) the dataset once, not once per trial
            self._hyperparams["dataset"] = load_dataset(self._hyperparams["dataset"])
        self.trial_datasets = [
            (dataset_label(name, i), load_dataset(name)) for i, name in enumerate(self.zoo_options.datasets)
        ]
        if len({label for label, _ in self.trial_datasets}) != len(self.trial_datasets):
            raise ValueError(f"--datasets names a dataset twice: {', '.join(self.zoo_options.datasets)}")

        sampler = self._create_sampler(self.sampler)
        pruner = self._create_pruner(self.pruner)
        storage = make_storage(
            self.storage,
            heartbeat_interval=self.zoo_options.heartbeat_interval,
            grace_period=self.zoo_options.grace_period,
            max_retry=self.zoo_options.max_retry,
        )
        if self.verbose > 0:
            print(f"Sampler: {self.sampler} - Pruner: {self.pruner} - Storage: {self.storage or 'in memory'}")
        study = optuna.create_study(
            sampler=sampler,
            pruner=pruner,
            storage=storage,
            study_name=self.study_name,
            load_if_exists=True,
            direction="maximize",
        )
        if "command" not in study.user_attrs:
            study.set_user_attr("command", " ".join(sys.orig_argv))
            study.set_user_attr("objective", self.zoo_options.objective)
            if self.zoo_options.datasets:
                study.set_user_attr("datasets", list(self.zoo_options.datasets))
            for key in sorted(self._hyperparams):
                study.set_user_attr(key, str(self._hyperparams[key]))

        try:
            if self.max_total_trials is not None:
                counted = [TrialState.COMPLETE, TrialState.RUNNING, TrialState.PRUNED]
                if len(study.get_trials(states=counted)) < self.max_total_trials:
                    study.optimize(
                        self.objective,
                        n_jobs=self.n_jobs,
                        timeout=self.zoo_options.timeout,
                        callbacks=[MaxTrialsCallback(self.max_total_trials, states=counted)],
                        gc_after_trial=True,
                    )
            else:
                study.optimize(
                    self.objective,
                    n_jobs=self.n_jobs,
                    n_trials=self.n_trials,
                    timeout=self.zoo_options.timeout,
                    gc_after_trial=True,
                )
        except KeyboardInterrupt:
            pass
        self.write_report(study)

    def write_report(self, study: optuna.Study) -> str:
        """Print the best trial, write rl-zoo3's report (``report_*.csv``, ``.pkl``); returns its stem."""
        print("Number of finished trials: ", len(study.trials))
        try:
            best = study.best_trial
        except ValueError:
            best = None
            print("No trial completed.")
        if best is not None:
            print("Best trial:")
            print("Value: ", best.value)
            print("Params: ")
            for key, value in best.params.items():
                print(f"    {key}: {value}")
            print("User Attributes: ")
            for key, value in best.user_attrs.items():
                print(f"    {key}: {value}")
        report_name = (
            f"report_{self.env_name}_{self.n_trials}-trials-{self.n_timesteps}"
            f"-{self.sampler}-{self.pruner}_{int(time.time())}"
        )
        log_path = os.path.join(self.log_folder, self.algo, report_name)
        if self.verbose:
            print(f"Writing report to {log_path}")
        os.makedirs(os.path.dirname(log_path), exist_ok=True)
        study.trials_dataframe().to_csv(f"{log_path}.csv")
        try:
            with open(f"{log_path}.pkl", "wb+") as f:
                pkl.dump(study, f)
        except (TypeError, AttributeError, pkl.PicklingError) as error:
            print(f"study not pickled ({error}); the CSV report is complete")
        if not self.no_optim_plots and best is not None:
            try:
                from optuna.visualization import plot_optimization_history, plot_param_importances

                plot_optimization_history(study).show()
                plot_param_importances(study).show()
            except (ValueError, ImportError, RuntimeError):
                pass
        return log_path
