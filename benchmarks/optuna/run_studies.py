"""The Optuna studies of issue 13, through ``sb3-offline-zoo train -optimize`` (TPE, journal storage, seeded).

::

    python benchmarks/optuna/run_studies.py                       # every study, in priority order
    python benchmarks/optuna/run_studies.py hvac-e-pi-const-offline --trials hvac-e-pi-const-offline=10
    python benchmarks/optuna/run_studies.py --list

Studies (each trial: 3 seeds trained in one batch with ``sb3_offline.train_many``, scored by their mean):

* ``hvac-e-pi-const-offline``: TD4-BC on HVAC zone E, PI-CONST dataset ``hvac-E-pi-const-2016-v0``, scored
  by the offline objective (minus the critics' TD error on 10 % held-out episodes); every seed's model is kept
  and afterwards run greedily through 2017 (:func:`hvac_gym.evaluation.evaluate_year`), so that the report
  can say how the offline choice ranks online (``<study>-online.csv``);
* ``lunar-discrete-medium``: TD4-BC on ``lunarlander-discrete-medium-thesis-v0``, online objective;
* ``lunar-continuous-medium-td3bc``: TD3-BC on ``lunarlander-continuous-medium-thesis-v0``, online;
* ``lunar-discrete-sum``: TD4-BC scored by the sum over the random / medium / expert thesis datasets of the
  online objective (``--datasets``), each dataset a batch of the same 3 seeds.

The protocol is the thesis runner's ``quick`` one (``benchmarks/thesis/protocols.py``): 5,000 gradient
steps, an evaluation every 500 steps of 5 episodes, 256-256 nets, a seed's score = the mean of its last 5
evaluations (``--final-evals 5``) -- not the thesis's 10^6 steps. The other hyperparameters are the YAML
entry's (``hyperparams/td4bc.yml`` / ``td3bc.yml``), and the first trial of every study is the YAML's (=
the thesis's) alpha / learning rate / policy_delay, enqueued, so that the tuned values can be compared with
them under the same protocol and seeds.

Resumable: the journal ``benchmarks/results/optuna/<study>.log`` is the study. Rerunning the driver marks the
trials left ``RUNNING`` by a killed run as ``FAIL`` and continues up to the study's trial count
(``--max-total-trials``: complete + pruned trials); the online 2017 runs append to ``<study>-online.csv``
and skip what is there. ``<out>/cpu.csv`` gets one row per call of the zoo / the online evaluation: CPU
seconds (user + system, of the child processes) and wall seconds.
"""

from __future__ import annotations

import argparse
import csv
import datetime as dt
import logging
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import optuna
import yaml
from filelock import FileLock
from optuna.trial import TrialState

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:  # run as a script from anywhere
    sys.path.insert(0, str(REPO))

from hvac_gym.evaluation import evaluate_year  # noqa: E402
from sb3_offline import TD4BC, as_dataset  # noqa: E402
from sb3_offline.datasets import registry  # noqa: E402
from sb3_offline.datasets.cache import verify_checksum  # noqa: E402
from sb3_offline.zoo.multiseed import model_path, trial_seeds  # noqa: E402
from sb3_offline.zoo.storage import make_storage  # noqa: E402

LOGGER = logging.getLogger("benchmarks.optuna")
RESULTS = REPO / "benchmarks" / "results" / "optuna"
MODELS = REPO / "logs" / "optuna-models"  # not committed (logs/ is ignored): ~0.6 MB per model
HYPERPARAMS = REPO / "hyperparams"
#: the three hyperparameters the zoo's sampler tunes (sb3_offline/zoo/samplers.py)
TUNED = ("alpha", "learning_rate", "policy_delay")
#: CPU-time log columns
CPU_FIELDS = ("date", "study", "phase", "trials_before", "trials_after", "cpu_s", "wall_s")
ONLINE_FIELDS = ("trial", "seed", "mean_12m", "mean_6m", "seconds")
#: study user attribute: ``{dataset: sha256 of its transitions}`` (:func:`dataset_fingerprints`)
DATA_ATTR = "datasets_sha256"
#: seconds between two looks at the dataset cache while waiting for a dataset
DATASET_POLL_S = 60


@dataclass(frozen=True)
class Protocol:
    """Sizes of one trial (the thesis runner's ``quick`` protocol by default).

    :param steps: gradient steps per seed
    :param n_evaluations: online evaluations during training (every ``steps / n_evaluations`` steps)
    :param eval_episodes: episodes per evaluation and seed
    :param final_evals: a seed's score is the mean of its last ``final_evals`` evaluations
    :param n_seeds: seeds per trial, trained in one batch
    :param n_startup_trials: TPE's random trials before it models the results (the enqueued YAML trial counts)
    :param seed: seed of the TPE sampler and base of the trials' seeds (trial t: seed + 3t + i)
    :param online_episodes: cap on the 2017 days of the HVAC online ranking (None: every opening day)
    :param no_new_trials_after: UTC time after which the zoo starts no new trial (a running one finishes)
    """

    steps: int = 5000  # benchmarks/thesis/protocols.py QUICK.lunar_steps
    n_evaluations: int = 10  # QUICK.eval_freq = 500
    eval_episodes: int = 5  # QUICK.n_eval_episodes
    final_evals: int = 5  # QUICK.final_evals
    n_seeds: int = 3  # issue 13: "each trial scored over 3 seeds trained in one batch"
    n_startup_trials: int = 3
    seed: int = 0
    online_episodes: int | None = None
    no_new_trials_after: dt.datetime | None = None


@dataclass(frozen=True)
class Study:
    """One study: what the zoo is called with.

    :param name: study name, also the journal's file name
    :param algo: ``td4bc`` or ``td3bc``
    :param env: env id
    :param conf_key: the YAML entry read (its non-tuned hyperparameters are used)
    :param n_trials: default trial count (complete + pruned)
    :param datasets: ``--datasets`` (summed objective), or empty
    :param dataset: ``-params dataset:...`` override of the YAML's dataset, or None
    :param objective: ``online`` or ``offline``
    :param zoo_args: further zoo arguments
    :param hvac_zone: zone of the online 2017 ranking (HVAC studies only)
    """

    name: str
    algo: str
    env: str
    conf_key: str
    n_trials: int
    datasets: tuple[str, ...] = ()
    dataset: str | None = None
    objective: str = "online"
    zoo_args: tuple[str, ...] = field(default_factory=tuple)
    hvac_zone: str | None = None

    def journal(self, out: Path) -> Path:
        """The study's journal file in the results folder ``out``."""
        return out / f"{self.name}.log"


#: the studies, in the issue's priority order (HVAC first: cheap, no dataset wait)
STUDIES: dict[str, Study] = {
    s.name: s
    for s in (
        Study(
            "hvac-e-pi-const-offline",
            "td4bc",
            "HVACSupermarket-v0",
            "HVACSupermarket-v0-E-pi-const",
            n_trials=16,
            objective="offline",
            zoo_args=("--gym-packages", "hvac_gym"),
            hvac_zone="E",
        ),
        Study(
            "lunar-discrete-medium",
            "td4bc",
            "LunarLander-v3",
            "LunarLander-v3",
            n_trials=20,
            dataset="lunarlander-discrete-medium-thesis-v0",
        ),
        Study(
            "lunar-continuous-medium-td3bc",
            "td3bc",
            "LunarLanderContinuous-v3",
            "LunarLanderContinuous-v3",
            n_trials=14,
            dataset="lunarlander-continuous-medium-thesis-v0",
        ),
        Study(
            "lunar-discrete-sum",
            "td4bc",
            "LunarLander-v3",
            "LunarLander-v3",
            n_trials=12,
            datasets=tuple(f"lunarlander-discrete-{q}-thesis-v0" for q in ("random", "medium", "expert")),
        ),
    )
}


def dataset_ids(study: Study) -> list[str]:
    """The registered dataset ids among the study's datasets (:func:`dataset_sources`)."""
    return [name for name in dataset_sources(study) if name in registry.list_datasets()]


def dataset_sources(study: Study) -> list[str]:
    """Every dataset the study trains on (ids or paths): its ``datasets``, its ``dataset`` or the YAML entry's."""
    return list(study.datasets) or [
        study.dataset or yaml.safe_load((HYPERPARAMS / f"{study.algo}.yml").read_text())[study.conf_key]["dataset"]
    ]


def dataset_fingerprints(study: Study) -> dict[str, str]:
    """``{dataset: OfflineDataset.fingerprint()}`` of the study's data, the transitions' sha256 (the thesis
    runner's rows record the same hash as ``dataset.sha256``). Loads each dataset once (~1 s per 10^6
    transitions); called only once :func:`missing_datasets` is empty, so nothing is generated."""
    return {name: as_dataset(name).fingerprint() for name in dataset_sources(study)}


def missing_datasets(study: Study) -> list[str]:
    """The study's registered datasets that are not final in the cache yet (no matching ``.sha256``): the
    driver never generates one (that is the dataset scripts' job, and can take an hour)."""
    quick = registry.quick_mode()
    return [name for name in dataset_ids(study) if not verify_checksum(registry.dataset_path(name, quick))]


def yaml_params(study: Study) -> dict[str, Any]:
    """The YAML entry's values of the tuned hyperparameters (the thesis's), as the sampler names them."""
    entries = yaml.safe_load((HYPERPARAMS / f"{study.algo}.yml").read_text())
    entry = entries[study.conf_key]
    return {
        "alpha": float(entry["alpha"]),
        "learning_rate": float(entry["learning_rate"]),
        "policy_delay": int(entry["policy_delay"]),
    }


def zoo_command(study: Study, protocol: Protocol, n_trials: int, out: Path, extra: Sequence[str] = ()) -> list[str]:
    """The ``sb3-offline-zoo train -optimize`` command line of ``study`` (without the interpreter)."""
    argv = ["-m", "sb3_offline.zoo", "train", "--algo", study.algo, "--env", study.env]
    argv += ["--conf-file", str(HYPERPARAMS / f"{study.algo}.yml"), "--conf-key", study.conf_key, *study.zoo_args]
    argv += ["-n", str(protocol.steps), "--n-evaluations", str(protocol.n_evaluations)]
    argv += ["--eval-episodes", str(protocol.eval_episodes), "--seed", str(protocol.seed), "--threads", "1"]
    argv += ["-optimize", "--sampler", "tpe", "--pruner", "none", "--n-startup-trials", str(protocol.n_startup_trials)]
    argv += ["--max-total-trials", str(n_trials), "--storage", str(study.journal(out)), "--study-name", study.name]
    argv += ["--objective", study.objective, "--n-seeds", str(protocol.n_seeds), "--no-optim-plots"]
    argv += ["-f", str(REPO / "logs" / "optuna"), "--verbose", "1"]
    if study.objective == "online":
        argv += ["--final-evals", str(protocol.final_evals)]
    if study.datasets:
        argv += ["--datasets", ",".join(study.datasets)]
    if study.hvac_zone is not None:
        argv += ["--save-models", str(models_folder(study, out))]
    if protocol.no_new_trials_after is not None:
        seconds = (protocol.no_new_trials_after - dt.datetime.now(dt.UTC)).total_seconds()
        argv += ["--timeout", str(max(round(seconds), 1))]
    params = [f"dataset:'{study.dataset}'"] if study.dataset else []
    rest = list(extra)
    if "-params" in rest:  # merge with the driver's: rl-zoo3 keeps only the last -params
        i = rest.index("-params")
        j = next((k for k in range(i + 1, len(rest)) if rest[k].startswith("-")), len(rest))
        params += rest[i + 1 : j]
        rest = rest[:i] + rest[j:]
    return argv + rest + (["-params", *params] if params else [])


def models_folder(study: Study, out: Path) -> Path:
    """Where the HVAC study keeps its models: ``logs/optuna-models/<study>`` for the committed results folder,
    ``<out>/models/<study>`` for any other."""
    return MODELS / study.name if out.resolve() == RESULTS.resolve() else out / "models" / study.name


def open_study(study: Study, protocol: Protocol, out: Path, fingerprints: dict[str, str]) -> optuna.Study:
    """Create (or load) the journal's study; a new one gets the YAML's values enqueued as its first trial.

    :param fingerprints: the study's data as :func:`dataset_fingerprints` gives it. A new study records it
        (user attribute ``datasets_sha256``); a study that recorded other transitions is refused (its trials
        and new ones would rank hyperparameters on different data), before anything is written.
    """
    out.mkdir(parents=True, exist_ok=True)
    journal = study.journal(out)
    storage = make_storage(str(journal))
    if study.name in optuna.get_all_study_names(storage):  # load, not create: a journal's create op is appended
        handle = optuna.load_study(study_name=study.name, storage=storage)  # even for an existing study
    else:
        handle = optuna.create_study(storage=storage, study_name=study.name, direction="maximize")
    recorded = handle.user_attrs.get(DATA_ATTR)
    if recorded is None and handle.trials:
        LOGGER.warning(
            "%s: %s does not record which data its %d trials were trained on (a journal from before the "
            "record); new trials use %s, which cannot be checked against them",
            study.name,
            journal,
            len(handle.trials),
            fingerprints,
        )
    elif recorded is None:
        handle.set_user_attr(DATA_ATTR, fingerprints)
    elif recorded != fingerprints:
        changed = {
            name: f"recorded {recorded.get(name, 'none')}, now {fingerprints.get(name, 'none')}"
            for name in sorted(set(recorded) | set(fingerprints))
            if recorded.get(name) != fingerprints.get(name)
        }
        raise SystemExit(
            f"{journal}: study {study.name} was run on other transitions (dataset sha256 {changed}); the data were "
            "regenerated or the study's datasets changed. Move the journal (and its -trials/-summary files) away "
            "to start the study again on the current data."
        )
    live = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.WAITING, optuna.trial.TrialState.RUNNING)
    if not any(t.user_attrs.get("enqueued") and t.state in live for t in handle.trials):
        # also after the YAML trial failed (e.g. killed): the comparison with the thesis values needs it
        handle.enqueue_trial(yaml_params(study), user_attrs={"enqueued": "YAML / thesis values"})
    handle.set_user_attr("protocol", protocol_line(protocol, study))  # that of the latest run of the driver
    return handle


def protocol_line(protocol: Protocol, study: Study | None = None) -> str:
    """The protocol in words (a study user attribute, read by report.py)."""
    if study is not None and study.objective == "offline":
        score = "score = minus the critics' TD error on 10 % held-out episodes"
    else:
        score = (
            f"{protocol.n_evaluations} evaluations x {protocol.eval_episodes} episodes, score = mean return of the "
            f"last {protocol.final_evals}"
        )
    if study is not None and study.datasets:
        score += f", summed over {', '.join(study.datasets)}"
    return (
        f"{protocol.steps} gradient steps, {score}, {protocol.n_seeds} seeds per trial in one batch, "
        f"TPE ({protocol.n_startup_trials} startup trials) seeded {protocol.seed}"
    )


def fail_stale_trials(handle: optuna.Study) -> int:
    """Mark the trials a killed run left ``RUNNING`` as ``FAIL`` (the driver holds the study's lock, so no
    other worker runs them); returns how many."""
    stale = handle.get_trials(deepcopy=False, states=(TrialState.RUNNING,))
    for trial in stale:
        handle._storage.set_trial_state_values(trial._trial_id, TrialState.FAIL)
        LOGGER.warning("%s: trial %d was left RUNNING by a killed run; marked FAIL", handle.study_name, trial.number)
    return len(stale)


def counted(handle: optuna.Study) -> int:
    """Trials the zoo's ``--max-total-trials`` counts as done (complete and pruned; running ones are failed)."""
    return len(handle.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.PRUNED)))


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def log_cpu(out: Path, row: dict[str, Any]) -> None:
    """Append one row to ``out/cpu.csv`` (header on creation)."""
    path = out / "cpu.csv"
    new = not path.exists()
    with path.open("a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=CPU_FIELDS)
        if new:
            writer.writeheader()
        writer.writerow(row)


def run_study(study: Study, protocol: Protocol, n_trials: int, extra: Sequence[str], out: Path) -> None:
    """Continue ``study`` up to ``n_trials`` trials with the zoo, then (HVAC) rank them online."""
    with FileLock(str(Path(tempfile.gettempdir()) / f"sb3_offline-optuna-{study.name}.lock")):
        handle = open_study(study, protocol, out, dataset_fingerprints(study))
        fail_stale_trials(handle)
        before = counted(handle)
        if before < n_trials:
            command = [sys.executable, *zoo_command(study, protocol, n_trials, out, extra)]
            LOGGER.info("%s: %d/%d trials done; running %s", study.name, before, n_trials, " ".join(command))
            cpu, wall = _children_cpu(), time.time()
            env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
            subprocess.run(command, check=True, cwd=REPO, env=env)
            after = counted(optuna.load_study(study_name=study.name, storage=make_storage(str(study.journal(out)))))
            log_cpu(
                out,
                dict(
                    date=_now(),
                    study=study.name,
                    phase="optimize",
                    trials_before=before,
                    trials_after=after,
                    cpu_s=round(_children_cpu() - cpu, 1),
                    wall_s=round(time.time() - wall, 1),
                ),
            )
        else:
            LOGGER.info("%s: %d/%d trials done, nothing to run", study.name, before, n_trials)
        if study.hvac_zone is not None:
            rank_online(study, protocol, out)


def rank_online(study: Study, protocol: Protocol, out: Path) -> None:
    """Run every seed's model of every complete trial greedily through 2017 (``<study>-online.csv``).

    Runs in a child process (:func:`_online_child`) so that its CPU time is counted like the zoo's.
    """
    cpu, wall = _children_cpu(), time.time()
    command = [sys.executable, str(Path(__file__).resolve()), "--online-child", study.name, "--out", str(out)]
    if protocol.online_episodes is not None:
        command += ["--online-episodes", str(protocol.online_episodes)]
    subprocess.run(command + ["--seed", str(protocol.seed), "--n-seeds", str(protocol.n_seeds)], check=True, cwd=REPO)
    log_cpu(
        out,
        dict(
            date=_now(),
            study=study.name,
            phase="online-2017",
            trials_before="",
            trials_after="",
            cpu_s=round(_children_cpu() - cpu, 1),
            wall_s=round(time.time() - wall, 1),
        ),
    )


def online_csv(study: Study, out: Path) -> Path:
    """The HVAC study's online 2017 returns, one row per trial and seed."""
    return out / f"{study.name}-online.csv"


def _online_child(study: Study, protocol: Protocol, out: Path) -> None:
    path = online_csv(study, out)
    done = set()
    if path.exists():
        with path.open() as f:
            done = {(int(r["trial"]), int(r["seed"])) for r in csv.DictReader(f)}
    handle = optuna.load_study(study_name=study.name, storage=make_storage(str(study.journal(out))))
    new = not path.exists()
    with path.open("a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=ONLINE_FIELDS)
        if new:
            writer.writeheader()
        for trial in handle.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
            for seed in trial.user_attrs.get("seeds", trial_seeds(protocol.seed, trial.number, protocol.n_seeds)):
                if (trial.number, seed) in done:
                    continue
                file = model_path(models_folder(study, out), trial.number, seed)
                if not file.is_file():
                    LOGGER.warning(
                        "%s: no model %s (trained elsewhere?); trial %d seed %d not ranked",
                        study.name,
                        file,
                        trial.number,
                        seed,
                    )
                    continue
                start = time.time()
                result = evaluate_year(
                    TD4BC.load(file, device="cpu"),
                    study.hvac_zone,
                    year=2017,
                    seed=0,
                    n_episodes=protocol.online_episodes,
                    controllable=False,
                )
                writer.writerow(
                    dict(
                        trial=trial.number,
                        seed=seed,
                        mean_12m=result.mean_12m,
                        mean_6m=result.mean_6m,
                        seconds=round(time.time() - start, 2),
                    )
                )
                f.flush()
                LOGGER.info(
                    "%s: trial %d seed %d: 2017 12-month mean return %.2f",
                    study.name,
                    trial.number,
                    seed,
                    result.mean_12m,
                )


def _utc_time(value: str | None) -> dt.datetime | None:
    """The next UTC moment at ``HH:MM`` (later today, else tomorrow); None for None."""
    if value is None:
        return None
    hour, minute = (int(v) for v in value.split(":"))
    now = dt.datetime.now(dt.UTC)
    moment = now.replace(hour=hour, minute=minute, second=0, microsecond=0)
    return moment if moment > now else moment + dt.timedelta(days=1)


def _now() -> str:
    return dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M:%S")


def parse_args(argv: Sequence[str] | None = None) -> tuple[argparse.Namespace, list[str]]:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "studies", nargs="*", help=f"studies to run (default: all, in this order: {', '.join(STUDIES)})"
    )
    parser.add_argument("--trials", action="append", default=[], metavar="STUDY=N", help="trial count of a study")
    parser.add_argument("--list", action="store_true", help="print the studies and their trial counts")
    parser.add_argument("--steps", type=int, default=Protocol.steps)
    parser.add_argument("--n-evaluations", type=int, default=Protocol.n_evaluations)
    parser.add_argument("--eval-episodes", type=int, default=Protocol.eval_episodes)
    parser.add_argument("--final-evals", type=int, default=Protocol.final_evals)
    parser.add_argument("--n-seeds", type=int, default=Protocol.n_seeds)
    parser.add_argument("--n-startup-trials", type=int, default=Protocol.n_startup_trials)
    parser.add_argument("--seed", type=int, default=Protocol.seed)
    parser.add_argument("--online-episodes", type=int, default=None, help="cap on 2017 days (smoke runs)")
    parser.add_argument(
        "--no-new-trials-after",
        default=None,
        metavar="HH:MM",
        help="UTC time after which no trial starts (today or tomorrow)",
    )
    parser.add_argument("--wait", type=float, default=0.0, help="seconds to wait for datasets being generated")
    parser.add_argument("--out", type=Path, default=RESULTS, help="results folder (journals, CSVs)")
    parser.add_argument("--online-child", default=None, help=argparse.SUPPRESS)
    return parser.parse_known_args(argv)  # the rest goes to the zoo (e.g. -params policy_kwargs:...)


def main(argv: Sequence[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    args, extra = parse_args(argv)
    protocol = Protocol(
        args.steps,
        args.n_evaluations,
        args.eval_episodes,
        args.final_evals,
        args.n_seeds,
        args.n_startup_trials,
        args.seed,
        args.online_episodes,
        _utc_time(args.no_new_trials_after),
    )
    if args.online_child:
        _online_child(STUDIES[args.online_child], protocol, args.out)
        return 0
    counts = {name: s.n_trials for name, s in STUDIES.items()}
    for item in args.trials:
        name, _, value = item.partition("=")
        if name not in STUDIES or not value.isdigit():
            raise SystemExit(f"--trials {item!r}: expected STUDY=N with STUDY one of {', '.join(STUDIES)}")
        counts[name] = int(value)
    if args.list:
        for name, study in STUDIES.items():
            print(f"{name}: {counts[name]} trials, {study.algo} on {study.datasets or study.dataset or study.conf_key}")
        return 0
    unknown = [name for name in args.studies if name not in STUDIES]
    if unknown:
        raise SystemExit(f"unknown studies {unknown}; expected some of {', '.join(STUDIES)}")
    args.out.mkdir(parents=True, exist_ok=True)
    LOGGER.info("protocol: %s", protocol_line(protocol))
    pending = list(args.studies or STUDIES)
    give_up = time.time() + args.wait
    while pending:  # priority order, but a study whose datasets are not ready yet lets the next one go first
        ready = [name for name in pending if not missing_datasets(STUDIES[name])]
        if ready:
            run_study(STUDIES[ready[0]], protocol, counts[ready[0]], extra, args.out)
            pending.remove(ready[0])
            continue
        waiting = {name: missing_datasets(STUDIES[name]) for name in pending}
        if time.time() >= give_up:
            LOGGER.warning("datasets not ready, studies not run: %s", waiting)
            return 1
        LOGGER.info("waiting for datasets: %s", waiting)
        time.sleep(DATASET_POLL_S)
    return 0


if __name__ == "__main__":
    sys.exit(main())
