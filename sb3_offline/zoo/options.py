"""What the zoo wrapper adds to rl-zoo3's options (``ZooOptions``), the objectives it knows, and the checks of a
``dataset`` hyperparameter (an existing file, a registered id or a local Minari dataset) before a run starts."""

from __future__ import annotations

import difflib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sb3_offline.datasets import as_dataset, registry

#: rl-zoo3 names of the algorithms this package registers.
OFFLINE_ALGOS: tuple[str, ...] = ("td3bc", "td4bc")

OBJECTIVES: tuple[str, ...] = ("online", "offline", "fqe")

#: the YAMLs shipped with the package (package data), read when ``--conf-file`` is not given
PACKAGE_HYPERPARAMS = Path(__file__).resolve().parent / "hyperparams"

#: file suffixes that mark a ``dataset`` value as a path to a data file (see ``sb3_offline.datasets.io``)
DATA_SUFFIXES: tuple[str, ...] = (".npz", ".h5", ".hdf5", ".csv", ".parquet", ".pkl", ".pickle")

NORMALIZE_ERROR = (
    "hyperparameter 'normalize: {value!r}' asks rl-zoo3 to wrap the environment in VecNormalize, which is "
    "wrong for {algo}: the policy is trained from a frozen dataset and the algorithm already normalises "
    "observations with the dataset's mean/std (normalize_observations=True, the same statistics are "
    "applied at prediction time). VecNormalize would add running statistics of the evaluation "
    "environment on top and silently shift every observation. Remove 'normalize' from the YAML entry "
    "(or set it to false); use 'normalize_observations: false' to turn the dataset normalisation off."
)


@dataclass
class ZooOptions:
    """Options of ``sb3-offline-zoo train`` that rl-zoo3's own parser does not know."""

    #: ``"grid"`` to enumerate :data:`~sb3_offline.zoo.samplers.THESIS_GRID`; ``None`` keeps rl-zoo3's.
    sampler: str | None = None
    #: ``"online"``: mean evaluation return (rl-zoo3's); ``"offline"``: minus the validation TD error; ``"fqe"``:
    #: the mean over seeds of the lower end of the 95 % FQE interval of each policy's value on held-out episodes.
    objective: str = "online"
    #: ``--objective fqe``: gradient steps of each FQE fit, and fits per policy
    fqe_steps: int = 5_000
    fqe_ensemble: int = 3
    #: share of the dataset's episodes held out for the offline objective.
    val_fraction: float = 0.1
    #: RDB storages: seconds between heartbeats (0 disables heartbeat and retries).
    heartbeat_interval: int = 60
    #: RDB storages: seconds without heartbeat before a running trial is declared dead.
    grace_period: int | None = None
    #: how many times a dead trial is re-queued.
    max_retry: int | None = 3
    #: seed of the grid order; identical for all workers of a study (see ``grid_sampler``).
    grid_seed: int = 0
    #: YAML entry to read instead of the one named after ``--env`` (e.g. ``HVACSupermarket-v0-B-fqi``).
    conf_key: str | None = None
    #: seeds per trial, trained in one batch; the trial's value is the mean over them (see ``multiseed``).
    n_seeds: int = 1
    #: datasets whose objectives are summed (``--datasets a,b,c``); empty: the ``dataset`` hyperparameter.
    datasets: tuple[str, ...] = ()
    #: online objective: each seed's score is the mean of its last ``final_evals`` evaluations.
    final_evals: int = 1
    #: folder where every seed's final model of every trial is saved (``--save-models``); None: not saved.
    save_models: str | None = None
    #: seconds after which no new trial is started (Optuna's ``timeout``; a running trial finishes); None: no limit.
    timeout: float | None = None

    @property
    def batched(self) -> bool:
        """Whether trials run through :func:`~sb3_offline.zoo.multiseed.multiseed_objective` (rl-zoo3's and
        the single-model offline objective know none of these options)."""
        return (
            self.n_seeds > 1
            or bool(self.datasets)
            or self.final_evals != 1
            or self.save_models is not None
            or self.objective == "fqe"  # FQE's critics of a trial's seeds are fitted in one graph
        )


def closest_names(name: str, choices: list[str], n: int = 3) -> str:
    """``"; closest: a, b"`` for the ``n`` choices most similar to ``name`` (empty when none is close)."""
    close = difflib.get_close_matches(name, choices, n=n, cutoff=0.5)
    return f"; closest: {', '.join(close)}" if close else ""


def _minari_root() -> Path:
    """Minari's local dataset folder (``MINARI_DATASETS_PATH`` or ``~/.minari/datasets``), not created."""
    root = os.environ.get("MINARI_DATASETS_PATH")
    return Path(root) if root else Path.home() / ".minari" / "datasets"


def check_dataset_reference(value: Any, where: str) -> None:
    """Fail early (before rl-zoo3 creates a run folder) on a ``dataset`` hyperparameter that cannot be found.

    Accepted without loading anything: an existing file or folder, a registered dataset id
    (``sb3_offline.datasets.registry``, generated on first use), a Minari dataset already downloaded, and
    values that are not strings (a dict of arrays, an ``OfflineDataset``).

    :param value: the hyperparameter's value
    :param where: where it comes from, for the message (e.g. ``"hyperparams/td4bc.yml, entry LunarLander-v3"``)
    :raises FileNotFoundError: for a path to a data file that does not exist
    :raises ValueError: for a string that is none of the above (the closest registered ids are suggested)
    """
    if not isinstance(value, str | os.PathLike):
        return
    name = os.fspath(value)
    if Path(name).expanduser().exists():
        return
    registered = registry.list_datasets()
    if name in registered:
        return
    if Path(name).suffix.lower() in DATA_SUFFIXES or name.startswith((".", "/", "~")):  # a path, not an id
        raise FileNotFoundError(
            f"dataset {name!r} ({where}): no such file (relative paths start from {os.getcwd()}). "
            "Give an existing file, or -params dataset:\"'path/to/data.npz'\" on the command line."
        )
    if (_minari_root() / name).is_dir():
        return
    raise ValueError(
        f"dataset {name!r} ({where}): unknown dataset id{closest_names(name, registered)}. It is not a file, not a "
        f"registered id (registered: {', '.join(registered)}) and not a Minari dataset in {_minari_root()} "
        f"(download one first: minari download {name})."
    )


def load_dataset(value: Any) -> Any:
    """Resolve a ``dataset`` hyperparameter once (path, registry id, ...) with ``sb3_offline.datasets``."""
    return as_dataset(value)
