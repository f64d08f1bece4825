"""The zoo options behind the Optuna studies of benchmarks/optuna: --datasets, --final-evals, --save-models."""

from __future__ import annotations

import importlib.util
import json
import logging
import re
import sys
from pathlib import Path

import numpy as np
import optuna
import pandas as pd
import pytest
import yaml
from scipy.stats import spearmanr

from sb3_offline import TD4BC
from sb3_offline.datasets import as_dataset
from sb3_offline.zoo.__main__ import main
from sb3_offline.zoo.multiseed import model_path
from sb3_offline.zoo.samplers import sample_offline_params
from sb3_offline.zoo.storage import make_storage
from sb3_offline.zoo.testing import write_random_dataset, write_tiny_config

REPO = Path(__file__).resolve().parents[1]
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


def _report_module():
    """benchmarks/optuna/report.py (a script folder, not a package)."""
    spec = importlib.util.spec_from_file_location("optuna_report", REPO / "benchmarks" / "optuna" / "report.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_report_from_a_journal_alone(tmp_path: Path) -> None:
    report = _report_module()
    storage = make_storage(str(tmp_path / "s.log"))
    study = optuna.create_study(storage=storage, study_name="s", direction="maximize")
    study.set_user_attr("datasets_sha256", {"a": "0123456789abcdef" * 4, "b": "f" * 64})
    dist = {
        "alpha": optuna.distributions.FloatDistribution(1, 10),
        "learning_rate": optuna.distributions.FloatDistribution(1e-6, 1e-3, log=True),
        "policy_delay": optuna.distributions.IntDistribution(1, 4),
    }
    # trial 0: the YAML values; per-seed scores summed over two datasets (value = mean over seeds of the sums)
    per_dataset = {"a": [1.0, 3.0], "b": [10.0, 14.0]}  # seed totals 11 and 17 -> value 14, std 4.24
    values = [14.0, 15.0, 30.0, 2.0]
    for number, value in enumerate(values):
        attrs = {f"{k}/mean_return_per_seed": [s + number for s in v] for k, v in per_dataset.items()}
        attrs["value_per_dataset"] = {k: float(np.mean(v)) + number for k, v in per_dataset.items()}
        if number == 0:
            attrs["enqueued"] = "YAML"
        params = {"alpha": 5.0 + number, "learning_rate": 3e-4 / (1 + number), "policy_delay": 1 + number % 3}
        study.add_trial(optuna.trial.create_trial(params=params, distributions=dist, value=value, user_attrs=attrs))
    # online returns (mean over seeds -6, -4, -9, -1): the best offline trial (2) is the worst online
    online = [(0, 0, -5.0), (0, 1, -7.0), (1, 2, -4.0), (2, 3, -9.0), (3, 4, -1.0)]
    (tmp_path / "s-online.csv").write_text(
        "trial,seed,mean_12m,mean_6m,seconds\n" + "".join(f"{t},{s},{r},nan,1\n" for t, s, r in online)
    )
    assert report.main(["--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "s-summary.json").read_text())
    assert summary["best_trial"] == 2 and summary["yaml_trial"] == 0
    assert summary["yaml_seed_std"] == pytest.approx(np.std([11.0, 17.0], ddof=1))
    assert summary["lead_over_yaml"] == pytest.approx(16.0) and summary["within_noise"] is False  # 16 > 4.24
    rho = summary["online"]["spearman_rho"]
    assert rho == pytest.approx(spearmanr(values, [-6.0, -4.0, -9.0, -1.0])[0])
    assert summary["online"]["offline_choice_online_rank"] == 4  # trial 2 (-9) is beaten by -6, -4 and -1: last
    assert (summary["online"]["yaml_online_2017"], summary["online"]["yaml_online_rank"]) == (-6.0, 3)
    frame = pd.read_csv(tmp_path / "s-trials.csv")
    assert list(frame["per_seed"])[0] == "11 17" and list(frame["online_2017"]) == [-6.0, -4.0, -9.0, -1.0]
    assert set(summary["importances"]) == {"alpha", "learning_rate", "policy_delay"}
    assert (tmp_path / "s-history.png").stat().st_size > 0 and (tmp_path / "s-importance.png").stat().st_size > 0
    assert summary["datasets_sha256"] == {"a": "0123456789abcdef" * 4, "b": "f" * 64}
    readme = (tmp_path / "README.md").read_text()
    assert "| s | " in readme and "Data (sha256 of the transitions): a `0123456789ab`, b `ffffffffffff`." in readme


def test_timeout_starts_no_trial_after_it(data: tuple[Path, Path], tmp_path: Path) -> None:
    extra = ["--objective", "offline", "--timeout", "0.001"]  # over once the first trial has run
    trials = _study(tmp_path, "timeout", *extra, n_trials=3, dataset=data[0])
    assert [t.state.name for t in trials] == ["COMPLETE"]  # the running trial finished, no second one started


#: a YAML line whose value an Optuna study decided: ``key: value  # ... [O] <study>: confirmed|tuned|kept ...``;
#: ``kept``: an offline-objective study whose best trial beat the thesis's values offline but not online
OPTUNA_TAG = re.compile(r"^\s+(alpha|learning_rate|policy_delay):.*#.*\[O\] ([\w.-]+): (confirmed|tuned|kept)\b")


def test_yaml_values_tagged_with_an_optuna_study_are_that_studys() -> None:
    results = REPO / "benchmarks" / "results" / "optuna"
    tagged = 0
    for name in ("td3bc.yml", "td4bc.yml"):
        for line in (REPO / "hyperparams" / name).read_text().splitlines():
            match = OPTUNA_TAG.match(line)
            if not match:
                continue
            key, study, verdict = match.groups()
            summary = json.loads((results / f"{study}-summary.json").read_text())
            (value,) = yaml.safe_load(line.strip()).values()
            if verdict == "kept":  # the offline choice does not beat the thesis's values in the online 2017 return
                online = summary["online"]
                assert online["yaml_online_2017"] >= online["offline_choice_online_2017"], f"{name}: {line.strip()}"
            else:  # confirmed: the thesis's value kept, the best trial's lead is within the seeds' spread
                assert summary["within_noise"] is (verdict == "confirmed"), f"{name}: {line.strip()}"
            expected = summary["best_params" if verdict == "tuned" else "yaml_params"][key]
            assert value == pytest.approx(expected, rel=5e-3), f"{name}: {line.strip()}"  # 3 significant digits
            tagged += 1
    assert tagged >= 3  # at least one study's three hyperparameters


def _driver_module():
    """benchmarks/optuna/run_studies.py (a script folder, not a package)."""
    spec = importlib.util.spec_from_file_location(
        "optuna_run_studies", REPO / "benchmarks" / "optuna" / "run_studies.py"
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_driver_enqueues_the_yaml_values_again_after_their_trial_failed(tmp_path):
    module = _driver_module()
    study = module.STUDIES["lunar-discrete-medium"]
    protocol = module.Protocol()
    data = {study.dataset: "a" * 64}
    handle = module.open_study(study, protocol, tmp_path, data)
    first = handle.ask()  # the enqueued YAML trial, then killed
    expected = module.yaml_params(study)
    assert {k: v for k, v in sample_offline_params(first, 0, 1, {}).items() if k in expected} == expected
    handle.tell(first, state=optuna.trial.TrialState.FAIL)
    handle = module.open_study(study, protocol, tmp_path, data)  # a rerun of the driver
    waiting = [t for t in handle.trials if t.state == optuna.trial.TrialState.WAITING]
    assert len(waiting) == 1
    again = sample_offline_params(handle.ask(), 0, 1, {})
    assert {k: v for k, v in again.items() if k in expected} == expected
    handle = module.open_study(study, protocol, tmp_path, data)  # the re-enqueued trial is running: not again
    assert not [t for t in handle.trials if t.state == optuna.trial.TrialState.WAITING]


def test_driver_refuses_a_study_run_on_other_transitions(data: tuple[Path, Path], tmp_path: Path, caplog) -> None:
    module = _driver_module()
    study = module.Study("s", "td4bc", "LunarLander-v3", "LunarLander-v3", n_trials=2, dataset=str(data[0]))
    protocol = module.Protocol()
    fingerprints = module.dataset_fingerprints(study)
    assert fingerprints == {str(data[0]): as_dataset(data[0]).fingerprint()}
    handle = module.open_study(study, protocol, tmp_path, fingerprints)
    assert handle.user_attrs["datasets_sha256"] == fingerprints
    handle.tell(handle.ask(), 1.0)
    assert module.open_study(study, protocol, tmp_path, fingerprints).user_attrs["datasets_sha256"] == fingerprints
    journal = study.journal(tmp_path).read_bytes()
    regenerated = {str(data[0]): "0" * 64}
    with pytest.raises(
        SystemExit, match=r"s\.log: study s was run on other transitions .*recorded [0-9a-f]{64}, now 0{64}"
    ):
        module.open_study(study, protocol, tmp_path, regenerated)
    assert study.journal(tmp_path).read_bytes() == journal  # nothing written
    # a journal from before the record: its trials' data cannot be checked, said once, and not recorded as these
    legacy = module.Study("old", "td4bc", "LunarLander-v3", "LunarLander-v3", n_trials=2, dataset=str(data[0]))
    old = optuna.create_study(storage=make_storage(str(legacy.journal(tmp_path))), study_name="old")
    old.tell(old.ask(), 1.0)
    with caplog.at_level(logging.WARNING, logger="benchmarks.optuna"):
        handle = module.open_study(legacy, protocol, tmp_path, fingerprints)
    assert "does not record which data its 1 trials were trained on" in caplog.text
    assert "datasets_sha256" not in handle.user_attrs


def test_recheck_trains_best_and_yaml_values_longer_on_the_same_seeds(tmp_path, monkeypatch):
    """benchmarks/optuna/recheck.py: one train_many batch per policy delay, both configs on the same seeds,
    each seed scored by its last 5 of 10 evaluations, the result written next to the study's summary."""
    path = REPO / "benchmarks" / "optuna" / "recheck.py"
    spec = importlib.util.spec_from_file_location("optuna_recheck", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    best = {"alpha": 6.0, "learning_rate": 1e-3, "policy_delay": 1}
    thesis = {"alpha": 2.5, "learning_rate": 3e-4, "policy_delay": 2}
    summary = {"best_params": best, "yaml_params": thesis, "best_value": 170.0, "yaml_value": 95.0}
    (tmp_path / "lunar-continuous-medium-td3bc-summary.json").write_text(json.dumps(summary))
    calls = []

    def fake_train_many(algo_class, dataset, seeds, total_steps, *, alpha, learning_rate, **kwargs):
        calls.append((algo_class.__name__, list(seeds), alpha, learning_rate, kwargs["policy_delay"]))
        assert kwargs["eval_freq"] == total_steps // 10 and kwargs["n_eval_episodes"] == 5
        assert kwargs["policy_kwargs"] == {"net_arch": [256, 256]} and "dataset" not in kwargs
        steps = list(range(kwargs["eval_freq"], total_steps + 1, kwargs["eval_freq"]))
        # run k's return: 10 * alpha + seed in the last half, 0 before
        evaluations = [
            {"steps": steps, "mean_return": [0.0] * 5 + [10 * a + s] * 5} for a, s in zip(alpha, seeds, strict=True)
        ]
        return type("Result", (), {"evaluations": evaluations})()

    class FakeData(str):  # stands for the dataset ``source`` names; its transitions hash to its name
        def fingerprint(self) -> str:
            return f"sha of {self}"

    monkeypatch.setattr(module, "train_many", fake_train_many)
    monkeypatch.setattr(module, "as_dataset", FakeData)
    result = module.recheck(module.STUDIES["lunar-continuous-medium-td3bc"], 1000, [0, 1], tmp_path)
    assert calls == [("TD3BC", [0, 1], [6.0, 6.0], [1e-3, 1e-3], 1), ("TD3BC", [0, 1], [2.5, 2.5], [3e-4, 3e-4], 2)]
    assert result["configs"]["best"]["per_seed"] == [60.0, 61.0]
    assert result["configs"]["yaml"]["per_seed"] == [25.0, 26.0]
    assert result["lead_of_best"] == pytest.approx(35.0) and result["best_still_ahead"] is True
    written = json.loads((tmp_path / "lunar-continuous-medium-td3bc-recheck-1000.json").read_text())
    assert written["configs"]["yaml"]["study_value"] == 95.0 and written["dataset"].endswith("thesis-v0")
    assert written["datasets_sha256"] == {written["dataset"]: f"sha of {written['dataset']}"}
    # a summed study: both configs on each of its datasets, a seed's score summed over them as its objective
    (tmp_path / "lunar-discrete-sum-summary.json").write_text(json.dumps(summary))
    calls.clear()
    seen = []
    monkeypatch.setattr(module, "as_dataset", lambda source: seen.append(source) or FakeData(source))
    result = module.recheck(module.STUDIES["lunar-discrete-sum"], 1000, [0, 1], tmp_path)
    sources = list(module.STUDIES["lunar-discrete-sum"].datasets)
    assert seen == sources and len(calls) == 2 * len(sources) and {c[0] for c in calls} == {"TD4BC"}
    assert result["configs"]["best"]["per_seed"] == [60.0 * 3, 61.0 * 3] and result["datasets"] == sources
    parts = result["configs"]["yaml"]["per_dataset"]
    assert list(parts) == sources and all(p["per_seed"] == [25.0, 26.0] for p in parts.values())
    assert "dataset" not in result and result["lead_of_best"] == pytest.approx(3 * 35.0)
    # a study that recorded other transitions than the datasets give now: refused before any training
    summary["datasets_sha256"] = {src: f"sha of {src}" for src in sources[:-1]} | {sources[-1]: "regenerated"}
    (tmp_path / "lunar-discrete-sum-summary.json").write_text(json.dumps(summary))
    calls.clear()
    with pytest.raises(ValueError, match=r"lunar-discrete-sum-summary\.json: the study ran on other transitions"):
        module.recheck(module.STUDIES["lunar-discrete-sum"], 1000, [0, 1], tmp_path)
    assert calls == []
    with pytest.raises(ValueError, match="only online LunarLander"):
        module.recheck(module.STUDIES["hvac-e-pi-const-offline"], 1000, [0], tmp_path)
