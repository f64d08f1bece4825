"""The zoo options behind the Optuna studies of benchmarks/optuna: --datasets, --final-evals, --save-models."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import optuna
import pytest

from sb3_offline import TD4BC
from sb3_offline.datasets import as_dataset
from sb3_offline.zoo.__main__ import main
from sb3_offline.zoo.multiseed import model_path
from sb3_offline.zoo.storage import make_storage
from sb3_offline.zoo.testing import write_random_dataset, write_tiny_config

ENV = "CartPole-v1"
SEED = 3

optuna.logging.set_verbosity(optuna.logging.WARNING)


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("data")
    return (
        write_random_dataset(folder / "cart-a.npz", ENV, n=400, seed=0),
        write_random_dataset(folder / "cart-b.npz", ENV, n=400, seed=1),
    )


def _study(
    tmp_path: Path, name: str, *extra: str, n_trials: int = 1, steps: int = 30, dataset: Path
) -> list[optuna.trial.FrozenTrial]:
    """Run ``-optimize`` on the grid sampler (trial k = the same grid point in every study) and return the trials;
    ``dataset`` is the YAML's (``-params dataset:...`` and ``--datasets`` override it)."""
    conf = write_tiny_config(tmp_path / "tiny.yml", ENV, dataset)
    storage = tmp_path / f"{name}.log"
    argv = ["train", "--algo", "td4bc", "--env", ENV, "--conf-file", str(conf), "-n", str(steps), "--seed", str(SEED)]
    argv += ["--eval-episodes", "2", "--num-threads", "1", "--verbose", "0", "-f", str(tmp_path / "logs")]
    argv += ["-optimize", "--sampler", "grid", "--n-trials", str(n_trials), "--no-optim-plots", "--pruner", "none"]
    assert main([*argv, *extra, "--storage", str(storage), "--study-name", name]) == 0
    return optuna.load_study(study_name=name, storage=make_storage(str(storage))).trials


@pytest.mark.parametrize("objective", ["offline", "online"])
def test_multi_dataset_objective_is_the_sum_of_the_per_dataset_objectives(
    data: tuple[Path, Path], tmp_path: Path, objective: str
) -> None:
    common = ["--objective", objective, "--n-seeds", "2", "--n-evaluations", "2"]
    (both,) = _study(tmp_path, "both", *common, "--datasets", f"{data[0]},{data[1]}", dataset=data[1])
    (one_a,) = _study(tmp_path, "a", *common, "--datasets", str(data[0]), dataset=data[1])
    (one_b,) = _study(tmp_path, "b", *common, dataset=data[1])
    assert both.params == one_a.params == one_b.params  # grid point 0 of the same grid order
    assert both.user_attrs["seeds"] == one_a.user_attrs["seeds"] == one_b.user_attrs["seeds"] == [SEED, SEED + 1]
    assert both.value == pytest.approx(one_a.value + one_b.value, rel=1e-6)
    assert both.user_attrs["value_per_dataset"] == pytest.approx({"cart-a": one_a.value, "cart-b": one_b.value})
    assert one_a.value != pytest.approx(one_b.value)  # the two datasets do give different objectives
    key = "validation_td_error_per_seed" if objective == "offline" else "mean_return_per_seed"
    assert both.user_attrs[f"cart-b/{key}"] == pytest.approx(one_b.user_attrs[key])
    assert list(both.intermediate_values.values()) == [both.value]  # only the sum is reported


def test_final_evals_scores_the_mean_of_the_last_evaluations(data: tuple[Path, Path], tmp_path: Path) -> None:
    params = ["-params", f"dataset:'{data[0]}'"]  # the YAML's is data[1]
    (trial,) = _study(
        tmp_path,
        "last3",
        "--n-seeds",
        "2",
        "--n-evaluations",
        "4",
        "--final-evals",
        "3",
        *params,
        steps=40,
        dataset=data[1],
    )
    curve = [trial.intermediate_values[step] for step in sorted(trial.intermediate_values)]  # mean over seeds
    assert len(curve) == 4
    assert trial.value == pytest.approx(np.mean(curve[-3:]))  # linear: mean over seeds of the last-3 means
    assert trial.value != pytest.approx(curve[-1])  # ... which is not rl-zoo3's last evaluation
    with pytest.raises(ValueError, match="--final-evals 5 needs as many evaluations"):
        _study(tmp_path, "too-many", "--n-evaluations", "4", "--final-evals", "5", *params, dataset=data[1])


def test_saved_models_are_the_trained_ones(data: tuple[Path, Path], tmp_path: Path) -> None:
    folder = tmp_path / "models"
    extra = ["--objective", "offline", "--n-seeds", "2", "--save-models", str(folder)]
    extra += ["-params", "target_policy:'expectation'"]  # a deterministic TD target ("sample" draws a')
    trials = _study(tmp_path, "saved", *extra, n_trials=2, dataset=data[0])
    _, val_set = as_dataset(data[0]).split(0.1, seed=SEED)  # the held-out episodes of --objective offline
    for trial in trials:
        assert trial.user_attrs["model_folder"] == str(folder / f"trial_{trial.number}")
        for seed, error in zip(
            trial.user_attrs["seeds"], trial.user_attrs["validation_td_error_per_seed"], strict=True
        ):
            model = TD4BC.load(model_path(folder, trial.number, seed))
            assert model.alpha == pytest.approx(trial.params["alpha"])
            assert float(model.validation_td_error(val_set)) == pytest.approx(error, rel=1e-5)


def test_bad_datasets_option_fails_before_training(data: tuple[Path, Path], tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"--datasets, item 1"):
        _study(tmp_path, "missing", "--datasets", f"{data[0]},{tmp_path / 'nope.npz'}", dataset=data[0])
    with pytest.raises(ValueError, match="names a dataset twice"):
        _study(tmp_path, "twice", "--datasets", f"{data[0]},{data[0]}", dataset=data[0])
