"""rl-zoo3 / Optuna integration: CLI training, YAMLs, samplers, sweeps with a journal storage."""

from __future__ import annotations

import inspect
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import optuna
import pandas as pd
import pytest
import yaml

from sb3_offline import TD3BC, TD4BC
from sb3_offline.zoo import THESIS_GRID, register, sample_offline_params
from sb3_offline.zoo.__main__ import main
from sb3_offline.zoo.samplers import ALPHA_RANGE, LEARNING_RATE_RANGE, POLICY_DELAY_RANGE, grid_sampler
from sb3_offline.zoo.storage import make_storage
from sb3_offline.zoo.testing import write_random_dataset, write_tiny_config

REPO = Path(__file__).resolve().parents[1]
HYPERPARAMS = REPO / "hyperparams"
# keys rl-zoo3's ExperimentManager consumes itself (never passed to the constructor)
ZOO_KEYS = {
    "n_timesteps",
    "env_kwargs",
    "n_envs",
    "frame_stack",
    "env_wrapper",
    "vec_env_wrapper",
    "callback",
}
ENV = "LunarLander-v3"
FAST = ["--eval-episodes", "1", "--seed", "0", "--num-threads", "1", "--verbose", "0"]

optuna.logging.set_verbosity(optuna.logging.WARNING)


@pytest.fixture(scope="module")
def lunar_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_random_dataset(tmp_path_factory.mktemp("data") / "lunar-random-2k.npz", ENV, n=2000, seed=0)


def _yaml_entries(name: str) -> dict[str, dict[str, Any]]:
    return yaml.safe_load((HYPERPARAMS / name).read_text())


def _constructor_kwargs(entry: dict[str, Any]) -> dict[str, Any]:
    kwargs = {k: v for k, v in entry.items() if k not in ZOO_KEYS}
    if isinstance(kwargs.get("policy_kwargs"), str):
        kwargs["policy_kwargs"] = eval(kwargs["policy_kwargs"])  # rl-zoo3 does the same
    return kwargs


def test_register_adds_offline_algorithms_to_rl_zoo_tables() -> None:
    from rl_zoo3 import ALGOS
    from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER

    assert register() == {"td3bc": TD3BC, "td4bc": TD4BC}
    assert register() == {"td3bc": TD3BC, "td4bc": TD4BC}  # idempotent
    assert ALGOS["td3bc"] is TD3BC and ALGOS["td4bc"] is TD4BC
    assert HYPERPARAMS_SAMPLER["td4bc"] is sample_offline_params
    assert HYPERPARAMS_CONVERTER["td3bc"]({"policy_delay": 3.0}) == {"policy_delay": 3}


@pytest.mark.parametrize(("name", "cls"), [("td3bc.yml", TD3BC), ("td4bc.yml", TD4BC)])
def test_yaml_keys_are_constructor_arguments(name: str, cls: type) -> None:
    accepted = set(inspect.signature(cls.__init__).parameters)
    for env_id, entry in _yaml_entries(name).items():
        unknown = set(_constructor_kwargs(entry)) - accepted
        assert not unknown, f"{name}:{env_id}: not {cls.__name__} arguments: {unknown}"
        assert "normalize" not in entry, f"{name}:{env_id} asks for VecNormalize"
        assert isinstance(entry["dataset"], str) and entry["n_timesteps"] > 0


def test_yaml_lunarlander_entries_construct_models(lunar_dataset: Path) -> None:
    import gymnasium as gym

    for name, cls, env_id in [("td3bc.yml", TD3BC, "LunarLanderContinuous-v3"), ("td4bc.yml", TD4BC, ENV)]:
        kwargs = _constructor_kwargs(_yaml_entries(name)[env_id])
        kwargs["policy_kwargs"] = {"net_arch": [16, 16]}
        if cls is TD3BC:  # a continuous dataset for the continuous entry
            kwargs["dataset"] = write_random_dataset(lunar_dataset.with_name("cont.npz"), env_id, n=300)
        else:
            kwargs["dataset"] = lunar_dataset
        model = cls(env=gym.make(env_id), seed=0, device="cpu", **kwargs)
        assert model.alpha == kwargs["alpha"] and model.policy_delay == kwargs["policy_delay"]


def test_yaml_hold_thesis_values_and_comment_every_key() -> None:
    td3_entries = _yaml_entries("td3bc.yml")
    # the quick entry holds the Optuna quick study's values (tests/test_optuna_studies.py checks them)
    assert set(td3_entries) == {"LunarLanderContinuous-v3", "LunarLanderContinuous-v3-quick"}
    td3 = td3_entries["LunarLanderContinuous-v3"]
    assert (td3["alpha"], td3["policy_delay"], td3["learning_rate"]) == (2.5, 2, 3e-4)
    td4 = _yaml_entries("td4bc.yml")
    assert set(td4) == {
        ENV,
        f"{ENV}-quick",  # the Optuna quick study's values (tests/test_optuna_studies.py checks them)
        *(f"HVACSupermarket-v0{s}" for s in ("", "-E-fqi", "-E-pi-const", "-B-fqi", "-B-pi-const")),
    }
    for entry in (v for k, v in td4.items() if k != f"{ENV}-quick"):
        assert (entry["alpha"], entry["learning_rate"], entry["policy_delay"]) == (5.0, 3e-4, 3)
    hvac = {k: v for k, v in td4.items() if k.startswith("HVAC")}
    assert {(e["env_kwargs"]["zone"], e["dataset"]) for e in hvac.values()} == {
        (z, f"hvac-{z}-{c}-2016-v0") for z in "EB" for c in ("fqi", "pi-const")
    }
    from sb3_offline.datasets import registry

    for entry in [*td3_entries.values(), *td4.values()]:
        assert entry["dataset"] in registry.list_datasets()
    for name in ("td3bc.yml", "td4bc.yml"):
        for line in (HYPERPARAMS / name).read_text().splitlines():
            if re.match(r"^\s+\w+:\s*\S", line):  # a "key: value" line inside an entry
                assert "#" in line, f"{name}: no source comment on {line!r}"


def test_hvac_yaml_env_kwargs_are_accepted_by_the_environment() -> None:
    import gymnasium as gym

    import hvac_gym  # noqa: F401 - registers HVACSupermarket-v0

    for key, entry in ((k, v) for k, v in _yaml_entries("td4bc.yml").items() if k.startswith("HVAC")):
        env = gym.make("HVACSupermarket-v0", **entry["env_kwargs"])
        # the entry's zone and year reach the simulator (a swallowed or misspelled kwarg would leave E/2017)
        assert (env.unwrapped.zone, env.unwrapped.year) == (entry["env_kwargs"]["zone"], entry["env_kwargs"]["year"])
        assert env.unwrapped.zone == ("B" if "-B-" in key else "E")  # the entry's name says which zone
        env.close()


def test_grid_sampler_enumerates_the_thesis_grid_once() -> None:
    study = optuna.create_study(sampler=grid_sampler(0), direction="maximize")
    seen = []

    def objective(trial: optuna.Trial) -> float:
        params = sample_offline_params(trial, 0, 1, {})
        seen.append((params["alpha"], params["learning_rate"], params["policy_delay"]))
        return 0.0

    study.optimize(objective, n_trials=30)  # the sampler stops the study after 18
    grid = {(a, lr, p) for a in THESIS_GRID["alpha"] for lr in THESIS_GRID["learning_rate"] for p in (2, 3)}
    assert len(seen) == 18 and set(seen) == grid


@pytest.mark.parametrize("sampler", [optuna.samplers.RandomSampler(seed=1), optuna.samplers.TPESampler(seed=2)])
def test_continuous_sampler_proposes_only_valid_values(sampler: optuna.samplers.BaseSampler) -> None:
    study = optuna.create_study(sampler=sampler, direction="maximize")
    proposals: list[dict[str, Any]] = []

    def objective(trial: optuna.Trial) -> float:
        params = sample_offline_params(trial, 0, 1, {})
        proposals.append(params)
        return -abs(np.log10(params["learning_rate"]) + 4) - abs(params["alpha"] - 5)

    study.optimize(objective, n_trials=40)
    for p in proposals:
        assert set(p) == {"alpha", "learning_rate", "policy_delay"}
        assert ALPHA_RANGE[0] <= p["alpha"] <= ALPHA_RANGE[1]
        assert LEARNING_RATE_RANGE[0] <= p["learning_rate"] <= LEARNING_RATE_RANGE[1]
        assert isinstance(p["policy_delay"], int) and POLICY_DELAY_RANGE[0] <= p["policy_delay"] <= 4
    # the proposals explore the ranges rather than sitting on one value: both ends of each range are reached
    alphas, rates = [p["alpha"] for p in proposals], [p["learning_rate"] for p in proposals]
    assert min(alphas) < 3.0 and max(alphas) > 8.0
    assert min(rates) < 1e-5 and max(rates) > 1e-4
    assert {p["policy_delay"] for p in proposals} == set(range(POLICY_DELAY_RANGE[0], POLICY_DELAY_RANGE[1] + 1))
    # the extremes are accepted by the constructor and reach the model unchanged
    for extreme in (min, max):
        kwargs = {k: extreme(p[k] for p in proposals) for k in proposals[0]}
        model = TD4BC(observation_space=_lunar_obs_space(), action_space=_lunar_act_space(), device="cpu", **kwargs)
        assert (model.alpha, model.learning_rate, model.policy_delay) == (
            kwargs["alpha"],
            kwargs["learning_rate"],
            kwargs["policy_delay"],
        )
        for optimizer in (model.actor.optimizer, model.critic.optimizer):
            assert optimizer.param_groups[0]["lr"] == pytest.approx(kwargs["learning_rate"])


def _lunar_obs_space():  # noqa: ANN202 - gymnasium space
    import gymnasium as gym

    return gym.make(ENV).observation_space


def _lunar_act_space():  # noqa: ANN202
    import gymnasium as gym

    return gym.make(ENV).action_space


def test_cli_train_writes_rl_zoo_run_directory_and_enjoy_loads_it(
    lunar_dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # the YAML's dataset does not exist: the command line's -params override must win
    conf = write_tiny_config(tmp_path / "tiny.yml", ENV, tmp_path / "missing.npz", alpha=5.0, policy_delay=3)
    logs = tmp_path / "logs"
    argv = ["train", "--algo", "td4bc", "--env", ENV, "--conf-file", str(conf), "-n", "200"]
    argv += ["--eval-freq", "100", *FAST, "-f", str(logs), "-P", "-params", f"dataset:'{lunar_dataset}'"]
    assert main(argv) == 0
    run = logs / "td4bc" / f"{ENV}_1"
    for name in (f"{ENV}.zip", "best_model.zip", "evaluations.npz", f"{ENV}/config.yml", f"{ENV}/args.yml"):
        assert (run / name).is_file(), name
    evaluations = np.load(run / "evaluations.npz")
    assert evaluations["timesteps"].tolist() == [100, 200]  # gradient steps, evaluated online
    assert evaluations["results"].shape == (2, 1)
    config = yaml.load((run / ENV / "config.yml").read_text(), Loader=yaml.UnsafeLoader)
    assert dict(config)["dataset"] == str(lunar_dataset)
    model = TD4BC.load(run / f"{ENV}.zip", device="cpu")
    assert model.num_timesteps == 200 and model.alpha == 5.0 and model.policy_delay == 3
    # trained from the -params dataset: its statistics normalise the observations, 200 critic updates were made
    observations = np.load(lunar_dataset)["observations"]
    mean, _ = model.observation_normalization
    np.testing.assert_allclose(mean, observations.mean(axis=0), rtol=1e-4, atol=1e-5)
    assert model._n_updates == 200
    capsys.readouterr()
    assert main(["enjoy", "--algo", "td4bc", "--env", ENV, "-f", str(logs), "--exp-id", "1"]
                + ["--no-render", "-n", "50", "--load-best", "--verbose", "0"]) == 0  # fmt: skip
    assert f"Loading {run / 'best_model.zip'}" in capsys.readouterr().out  # the file train wrote


def test_cli_train_td3bc_on_continuous_lunarlander(tmp_path: Path) -> None:
    env_id = "LunarLanderContinuous-v3"
    data = write_random_dataset(tmp_path / "cont.npz", env_id, n=500, seed=0)
    conf = write_tiny_config(tmp_path / "td3.yml", env_id, data, alpha=2.5, target_policy_noise=0.2)
    argv = ["train", "--algo", "td3bc", "--env", env_id, "--conf-file", str(conf), "-n", "40"]
    assert main([*argv, "--eval-freq", "20", *FAST, "-f", str(tmp_path / "logs")]) == 0
    run = tmp_path / "logs" / "td3bc" / f"{env_id}_1"
    assert (run / "best_model.zip").is_file()
    assert np.load(run / "evaluations.npz")["timesteps"].tolist() == [20, 40]
    assert TD3BC.load(run / f"{env_id}.zip", device="cpu").alpha == 2.5


def test_cli_refuses_vecnormalize_with_a_clear_message(lunar_dataset: Path, tmp_path: Path) -> None:
    conf = write_tiny_config(tmp_path / "norm.yml", ENV, lunar_dataset, normalize=True)
    argv = ["train", "--algo", "td4bc", "--env", ENV, "--conf-file", str(conf), "-n", "10", *FAST]
    with pytest.raises(ValueError, match=r"VecNormalize.*dataset's mean/std"):
        main([*argv, "-f", str(tmp_path / "logs")])
    conf = write_tiny_config(tmp_path / "norm.yml", ENV, lunar_dataset, normalize="dict(norm_obs=True)")
    with pytest.raises(ValueError, match="normalize"):
        main([*argv, "-f", str(tmp_path / "logs")])


def test_cli_requires_a_dataset(tmp_path: Path) -> None:
    conf = tmp_path / "nodata.yml"
    conf.write_text(yaml.safe_dump({ENV: {"n_timesteps": 10, "policy": "MlpPolicy"}}))
    with pytest.raises(ValueError, match="no 'dataset' key"):
        main(["train", "--algo", "td4bc", "--env", ENV, "--conf-file", str(conf), *FAST, "-f", str(tmp_path)])


def test_cli_hvac_entry_with_conf_key(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import hvac_gym  # noqa: F401
    from sb3_offline.zoo.exp_manager import OfflineExperimentManager

    made: list[tuple[bool, str]] = []
    create_envs = OfflineExperimentManager.create_envs

    def spy(self: OfflineExperimentManager, n_envs: int, eval_env: bool = False, no_log: bool = False) -> Any:
        env = create_envs(self, n_envs, eval_env=eval_env, no_log=no_log)
        made.append((eval_env, env.get_attr("zone")[0]))
        return env

    monkeypatch.setattr(OfflineExperimentManager, "create_envs", spy)

    data = write_random_dataset(tmp_path / "hvac.npz", "HVACSupermarket-v0", n=300, env_kwargs={"zone": "B"})
    logs = tmp_path / "logs"
    argv = ["train", "--algo", "td4bc", "--env", "HVACSupermarket-v0", "--gym-packages", "hvac_gym"]
    argv += ["--conf-file", str(HYPERPARAMS / "td4bc.yml"), "--conf-key", "HVACSupermarket-v0-B-pi-const"]
    argv += ["-n", "20", "--eval-freq", "10", *FAST, "-f", str(logs), "-params", f"dataset:'{data}'"]
    argv += ["batch_size:32", "policy_kwargs:dict(net_arch=[16])"]
    assert main(argv) == 0
    run = logs / "td4bc" / "HVACSupermarket-v0_1"
    config = dict(yaml.load((run / "HVACSupermarket-v0" / "config.yml").read_text(), Loader=yaml.UnsafeLoader))
    assert config["env_kwargs"] == {"zone": "B", "year": 2017} and config["alpha"] == 5.0
    assert np.load(run / "evaluations.npz")["ep_lengths"].tolist() == [[50], [50]]  # one opening day
    assert sorted(made) == [(False, "B"), (True, "B")]  # the YAML's zone reaches the evaluation env too


def _optimize(conf: Path, logs: Path, *extra: str) -> None:
    argv = ["train", "--algo", "td4bc", "--env", ENV, "--conf-file", str(conf), "-n", "100", *FAST]
    assert main([*argv, "-f", str(logs), "-optimize", "--n-evaluations", "2", "--no-optim-plots", *extra]) == 0


def test_optimize_with_journal_storage_completes_and_reports(lunar_dataset: Path, tmp_path: Path) -> None:
    conf = write_tiny_config(tmp_path / "tiny.yml", ENV, lunar_dataset)
    storage = tmp_path / "logs" / "study.log"
    _optimize(conf, tmp_path / "logs", "--n-trials", "2", "--storage", str(storage), "--study-name", "s")
    study = optuna.load_study(study_name="s", storage=make_storage(str(storage)))
    assert [t.state.name for t in study.trials] == ["COMPLETE", "COMPLETE"]
    assert all(set(t.params) == {"alpha", "learning_rate", "policy_delay"} for t in study.trials)
    assert all(len(t.intermediate_values) == 2 for t in study.trials)  # evaluations reported for pruning
    (report,) = (tmp_path / "logs" / "td4bc").glob("report_LunarLander-v3_2-trials-100-tpe-median_*.csv")
    frame = pd.read_csv(report)
    assert len(frame) == 2 and {"value", "params_alpha", "params_policy_delay"} <= set(frame.columns)
    assert report.with_suffix(".pkl").is_file()
    # a trial's values can be trained with rl-zoo3's --trial-id loading
    argv = ["train", "--algo", "td4bc", "--env", ENV, "--conf-file", str(conf), "-n", "20"]
    argv += ["--eval-freq", "-1", *FAST, "-f", str(tmp_path / "logs"), "--storage", str(storage), "--study-name", "s"]
    for run, trial in enumerate(study.trials, start=2):  # trial 0 too (rl-zoo3 alone ignores --trial-id 0)
        assert main([*argv, "--trial-id", str(trial.number)]) == 0
        config_file = tmp_path / "logs" / "td4bc" / f"{ENV}_{run}" / ENV / "config.yml"
        config = dict(yaml.load(config_file.read_text(), Loader=yaml.UnsafeLoader))
        assert (config["alpha"], config["policy_delay"]) == (trial.params["alpha"], trial.params["policy_delay"])


def test_optimize_grid_with_offline_objective(lunar_dataset: Path, tmp_path: Path) -> None:
    conf = write_tiny_config(tmp_path / "tiny.yml", ENV, lunar_dataset)
    storage = tmp_path / "grid.log"
    _optimize(conf, tmp_path / "logs", "--n-trials", "3", "--sampler", "grid", "--objective", "offline")
    _optimize(conf, tmp_path / "logs", "--n-trials", "2", "--sampler", "grid", "--objective", "offline",
              "--storage", str(storage), "--study-name", "g")  # fmt: skip
    trials = optuna.load_study(study_name="g", storage=make_storage(str(storage))).trials
    assert len(trials) == 2
    for t in trials:
        assert t.params["alpha"] in THESIS_GRID["alpha"] and t.params["policy_delay"] in (2, 3)
        assert t.value == pytest.approx(-t.user_attrs["validation_td_error"]) and np.isfinite(t.value)
    assert len({tuple(sorted(t.params.items())) for t in trials}) == 2
    assert list((tmp_path / "logs" / "td4bc").glob("report_*-grid-median_*.csv"))


class _UntouchablePlant(gym.Wrapper):
    """LunarLander whose reset/step raise: stands for a real plant a sweep must not act on."""

    def __init__(self) -> None:
        super().__init__(gym.make(ENV))

    def reset(self, **kwargs: Any) -> Any:
        raise RuntimeError("the offline objective touched the plant (reset)")

    def step(self, action: Any) -> Any:
        raise RuntimeError("the offline objective touched the plant (step)")


def test_offline_objective_never_steps_the_environment(lunar_dataset: Path, tmp_path: Path) -> None:
    env_id = "UntouchableLunarLander-v0"
    if env_id not in gym.registry:
        gym.register(env_id, entry_point=_UntouchablePlant)
    conf = write_tiny_config(tmp_path / "plant.yml", env_id, lunar_dataset)
    base = ["train", "--algo", "td4bc", "--env", env_id, "--conf-file", str(conf), "-n", "60", *FAST]
    base += ["-f", str(tmp_path / "logs"), "-optimize", "--n-trials", "2", "--n-evaluations", "2", "--no-optim-plots"]
    storage = tmp_path / "plant.log"
    assert main([*base, "--objective", "offline", "--storage", str(storage), "--study-name", "p"]) == 0
    trials = optuna.load_study(study_name="p", storage=make_storage(str(storage))).trials
    assert [t.state.name for t in trials] == ["COMPLETE", "COMPLETE"]
    assert all(len(t.intermediate_values) == 2 for t in trials)  # reported for pruning
    with pytest.raises(RuntimeError, match="touched the plant"):  # whereas the online objective does
        main([*base, "--objective", "online"])


def test_make_storage_kinds(tmp_path: Path) -> None:
    assert make_storage(None) is None
    journal = make_storage(str(tmp_path / "a" / "study.log"))
    assert isinstance(journal, optuna.storages.JournalStorage) and (tmp_path / "a").is_dir()
    assert isinstance(make_storage(f"journal:{tmp_path / 'b.journal'}"), optuna.storages.JournalStorage)
    rdb = make_storage(f"sqlite:///{tmp_path / 'c.db'}", heartbeat_interval=5, grace_period=11, max_retry=2)
    assert isinstance(rdb, optuna.storages.RDBStorage)
    assert rdb.get_heartbeat_interval() == 5 and rdb.grace_period == 11
    assert rdb.get_heartbeat_stale_trial_callback() is not None
    assert make_storage(f"sqlite:///{tmp_path / 'd.db'}", heartbeat_interval=0).get_heartbeat_interval() is None
    with pytest.raises(ValueError, match="neither a journal file"):
        make_storage("redis://localhost")


def test_main_usage_and_unknown_script(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--help"]) == 0 and "--objective" in capsys.readouterr().out
    assert main(["bogus"]) == 2 and "unknown script" in capsys.readouterr().err


def test_worker_launcher_script_is_valid_bash_and_prints_usage() -> None:
    import subprocess

    script = REPO / "benchmarks" / "sweeps" / "postgres_sweep.sh"
    assert subprocess.run(["bash", "-n", str(script)], check=False).returncode == 0
    usage = subprocess.run(["bash", str(script)], capture_output=True, text=True, check=False)
    assert usage.returncode == 2 and "STORAGE" in usage.stdout and "--sampler grid" in usage.stdout


# --- bad input: clear errors before anything is created ------------------------------------------------------


def _journal_with_trials(path: Path, n: int = 2) -> None:
    study = optuna.create_study(storage=make_storage(str(path)), study_name="j", direction="maximize")
    study.optimize(lambda t: t.suggest_float("x", 0, 1), n_trials=n)


def test_torn_journal_tail_is_cut_off_and_the_study_stays_usable(tmp_path: Path) -> None:
    path = tmp_path / "study.log"
    _journal_with_trials(path)
    intact = path.read_bytes()
    with open(path, "ab") as f:  # a worker killed in the middle of an append
        f.write(b'{"op_code": 5, "worker_id": "abc", "trial_id": 2, "par')
    with pytest.warns(UserWarning, match=r"cut off a torn last line of \d+ bytes"):
        storage = make_storage(str(path))
    assert path.read_bytes() == intact
    study = optuna.load_study(study_name="j", storage=storage)
    study.optimize(lambda t: t.suggest_float("x", 0, 1), n_trials=1)  # the next worker appends ...
    trials = optuna.load_study(study_name="j", storage=make_storage(str(path))).trials  # ... and it still loads
    assert [t.state.name for t in trials] == ["COMPLETE"] * 3


def test_journal_record_without_newline_is_completed(tmp_path: Path) -> None:
    path = tmp_path / "study.log"
    _journal_with_trials(path, n=1)
    path.write_bytes(path.read_bytes().rstrip(b"\n"))
    with pytest.warns(UserWarning, match="completed the last journal record"):
        storage = make_storage(str(path))
    assert len(optuna.load_study(study_name="j", storage=storage).trials) == 1


def test_garbage_journal_is_refused_with_file_and_line(tmp_path: Path) -> None:
    from sb3_offline.zoo.storage import JournalError, check_journal

    path = tmp_path / "study.log"
    _journal_with_trials(path, n=1)
    lines = path.read_bytes().split(b"\n")
    path.write_bytes(b"\n".join([lines[0], b"\x89PNG garbage", *lines[1:]]))
    with pytest.raises(JournalError, match=r"study\.log: line 2 of \d+ is not a JSON record"):
        make_storage(str(path))
    path.write_bytes(b"not a journal at all\n")
    with pytest.raises(JournalError, match="line 1 of 1"):
        make_storage(str(path))
    path.write_bytes(b'{"op_code": 0}\n{"op_')
    with pytest.raises(JournalError, match="no newline"):
        check_journal(path, repair=False)


def _train_argv(conf: Path | None, logs: Path, *extra: str) -> list[str]:
    argv = ["train", "--algo", "td4bc", "--env", ENV, "-n", "10", *FAST, "-f", str(logs), "--eval-freq", "-1"]
    return argv + ([] if conf is None else ["--conf-file", str(conf)]) + list(extra)


def test_yaml_entry_that_is_not_a_mapping_is_refused(tmp_path: Path) -> None:
    conf = tmp_path / "bad.yml"
    conf.write_text(f"{ENV}: [n_timesteps, 10]\n")
    with pytest.raises(
        ValueError, match=rf"bad\.yml, entry '{ENV}': expected a mapping of hyperparameters .*, got list"
    ):
        main(_train_argv(conf, tmp_path / "logs"))
    conf.write_text("- just a list\n")
    with pytest.raises(ValueError, match="expected a mapping of entries"):
        main(_train_argv(conf, tmp_path / "logs"))
    assert not (tmp_path / "logs").exists()


def test_missing_yaml_entry_lists_the_entries(tmp_path: Path) -> None:
    with pytest.raises(
        ValueError, match=r"no entry 'HVACSupermarket-v0-B-pi-cnst'; closest: HVACSupermarket-v0-B-pi-const"
    ):
        main(_train_argv(HYPERPARAMS / "td4bc.yml", tmp_path / "logs", "--conf-key", "HVACSupermarket-v0-B-pi-cnst"))
    with pytest.raises(FileNotFoundError, match=r"--conf-file .*nope\.yml: no such file.*package's own"):
        main(_train_argv(tmp_path / "nope.yml", tmp_path / "logs"))
    assert not (tmp_path / "logs").exists()


def test_mistyped_dataset_id_names_the_registered_ids_before_creating_the_run(tmp_path: Path) -> None:
    typo = "lunarlander-discrete-medum-v0"
    with pytest.raises(
        ValueError, match=rf"dataset '{typo}' .*unknown dataset id; closest: lunarlander-discrete-medium-v0"
    ):
        main(_train_argv(None, tmp_path / "logs", "-params", f"dataset:'{typo}'"))
    assert not (tmp_path / "logs").exists()


def test_missing_dataset_path_fails_before_creating_the_run(tmp_path: Path) -> None:
    missing = tmp_path / "data" / "missing.npz"
    conf = write_tiny_config(tmp_path / "tiny.yml", ENV, missing)
    with pytest.raises(
        FileNotFoundError, match=r"missing\.npz' \(hyperparameter 'dataset' of LunarLander-v3 in .*tiny\.yml"
    ):
        main(_train_argv(conf, tmp_path / "logs"))
    assert not (tmp_path / "logs").exists()


def test_without_conf_file_the_package_hyperparams_are_used(
    lunar_dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from sb3_offline.zoo.options import PACKAGE_HYPERPARAMS

    argv = _train_argv(None, tmp_path / "logs", "-params", f"dataset:'{lunar_dataset}'", "batch_size:32")
    assert main([*argv, "policy_kwargs:dict(net_arch=[16])"]) == 0
    assert f"Loading hyperparameters from: {PACKAGE_HYPERPARAMS / 'td4bc.yml'}" in capsys.readouterr().out
    config = yaml.load(
        (tmp_path / "logs" / "td4bc" / f"{ENV}_1" / ENV / "config.yml").read_text(), Loader=yaml.UnsafeLoader
    )
    assert dict(config)["alpha"] == _yaml_entries("td4bc.yml")[ENV]["alpha"]
    # the YAMLs ship inside the package; hyperparams/ at the top of the repository points to the same files
    assert (PACKAGE_HYPERPARAMS / "td4bc.yml").read_text() == (HYPERPARAMS / "td4bc.yml").read_text()


def test_zoo_entry_point_help_runs_after_a_plain_install(tmp_path: Path) -> None:
    import configparser
    import subprocess
    import sys

    cfg = configparser.ConfigParser()
    cfg.read(REPO / "setup.cfg")
    requires = [line.split(">")[0].split("=")[0].strip() for line in cfg["options"]["install_requires"].splitlines()]
    assert {"rl-zoo3", "optuna"} <= set(requires)  # not only in an extra: the plain install has them
    (script,) = [
        line for line in cfg["options.entry_points"]["console_scripts"].splitlines() if "sb3-offline-zoo" in line
    ]
    module, function = script.split("=")[1].strip().split(":")
    code = f"import sys; from {module} import {function}; sys.exit({function}(sys.argv[1:]))"
    env = {"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1"}
    for args, expected in ((["--help"], "--objective"), (["train", "--help"], "--conf-file")):
        done = subprocess.run(
            [sys.executable, "-c", code, *args],
            capture_output=True,
            text=True,
            env=env,
            timeout=120,
            cwd=tmp_path,
            check=False,
        )
        assert done.returncode == 0, done.stderr[-2000:]
        assert expected in done.stdout


def test_rl_zoo_save_replay_buffer_then_resume_with_i(lunar_dataset: Path, tmp_path: Path) -> None:
    # needs TensorReplayBuffer's save/load working with SB3's save_replay_buffer/load_replay_buffer (issue 14)
    conf = write_tiny_config(tmp_path / "tiny.yml", ENV, lunar_dataset)
    logs = tmp_path / "logs"
    assert main(_train_argv(conf, logs, "--save-replay-buffer")) == 0
    run = logs / "td4bc" / f"{ENV}_1"
    assert (run / "replay_buffer.pkl").is_file()
    assert main(_train_argv(conf, logs, "-i", str(run / f"{ENV}.zip"))) == 0
    resumed = TD4BC.load(logs / "td4bc" / f"{ENV}_2" / f"{ENV}.zip", device="cpu")
    assert resumed._n_updates == 20  # trained on: 10 + 10 gradient steps
    assert resumed.num_timesteps == 20  # -i continues the step count instead of restarting it (issue 8)
    before = TD4BC.load(run / f"{ENV}.zip", device="cpu")
    before.load_replay_buffer(run / "replay_buffer.pkl")
    assert len(before.replay_buffer) == 2000  # every dataset row came back


def test_the_packages_own_env_ids_need_no_gym_packages_flag():
    # a fresh interpreter: nothing has imported hvac_gym yet
    code = (
        "import sys, gymnasium as gym; from sb3_offline.zoo.__main__ import ensure_env_registered as e; "
        "assert 'hvac_gym' not in sys.modules and 'HVACSupermarket-v0' not in gym.registry; "
        "print(e('HVACSupermarket-v0'), 'HVACSupermarket-v0' in gym.registry, e('CartPole-v1'), e('NoSuchEnv-v9'))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["['hvac_gym']", "True", "[]", "['hvac_gym']"]
