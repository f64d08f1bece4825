"""A real distributed Optuna sweep of TD4BC on a real PostgreSQL server, with a worker killed mid-trial.

    python benchmarks/sweeps/distributed_sweep.py [--trials-per-worker 3] [--json out.json]

What it does (and checks, exiting non-zero on any failure):

1. finds PostgreSQL's ``initdb``/``pg_ctl`` (``PATH``, then ``/usr/lib/postgresql/<ver>/bin``); when they
   are missing and it runs as root, installs Debian's ``postgresql`` package with ``apt-get``;
2. creates a throw-away cluster in a temporary directory (owned by the ``postgres`` user when run as
   root, since ``initdb`` refuses root), starts it on ``127.0.0.1:<free port>`` and creates a database;
3. **concurrency**: starts two ``sb3-offline-zoo train -optimize`` workers at the same time on one study
   (thesis grid sampler, ``--n-trials K`` each) and checks the study then holds exactly ``2K`` finished
   trials, trial numbers ``0..2K-1`` once each, no parameter set evaluated twice, both workers used;
4. **fault tolerance**: starts a worker with a long trial, ``SIGKILL``s it while the trial is ``RUNNING``,
   waits out the heartbeat grace period and starts another worker, then checks the killed trial was
   marked ``FAIL``, re-queued (``RetryHeartbeatStaleTrialCallback``) and completed with the same
   parameters by the new worker, and the study went on with new trials.

The same functions back ``tests/test_zoo_postgres.py``.
"""

from __future__ import annotations

import argparse
import contextlib
import glob
import json
import os
import pwd
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
ALGO = "td4bc"
ENV_ID = "LunarLander-v3"


class PostgresUnavailable(RuntimeError):
    """PostgreSQL's server binaries are missing and could not be installed."""


# --- the server ------------------------------------------------------------------------------------------


def _find_pg_bin() -> Path | None:
    initdb = shutil.which("initdb")
    if initdb and shutil.which("pg_ctl"):
        return Path(initdb).resolve().parent
    candidates = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"), key=lambda p: int(p.split("/")[4]))
    return Path(candidates[-1]).parent if candidates else None


def ensure_postgres(install: bool = True) -> Path:
    """Directory holding ``initdb``/``pg_ctl``; installs Debian's ``postgresql`` (root only) if missing."""
    found = _find_pg_bin()
    if found is not None:
        return found
    if not install or os.geteuid() != 0 or shutil.which("apt-get") is None:
        raise PostgresUnavailable(
            "PostgreSQL server binaries (initdb, pg_ctl) not found; install them, e.g. "
            "`apt-get update && apt-get install -y postgresql` (Debian/Ubuntu)"
        )
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    print("[postgres] installing Debian's postgresql package", flush=True)
    for cmd in (
        ["apt-get", "update", "-qq"],
        ["apt-get", "install", "-y", "-qq", "--no-install-recommends", "postgresql"],
    ):
        result = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if result.returncode != 0:
            raise PostgresUnavailable(f"`{' '.join(cmd)}` failed ({result.returncode}): {result.stderr[-2000:]}")
    found = _find_pg_bin()
    if found is None:
        raise PostgresUnavailable("postgresql was installed but initdb/pg_ctl are still not found")
    return found


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _server_user() -> str | None:
    """The unprivileged account that runs the server when we are root (``None``: run as ourselves)."""
    if os.geteuid() != 0:
        return None
    for name in ("postgres", "sb3offline-pg"):
        with contextlib.suppress(KeyError):
            pwd.getpwnam(name)
            return name
    subprocess.run(["useradd", "--system", "--no-create-home", "sb3offline-pg"], check=True)
    return "sb3offline-pg"


@dataclass
class PostgresServer:
    """A throw-away PostgreSQL cluster on 127.0.0.1; use as a context manager."""

    database: str = "sweeps"
    port: int = 0
    root: Path | None = None
    user: str | None = None
    pg_bin: Path | None = None

    @property
    def url(self) -> str:
        return f"postgresql+psycopg2://postgres@127.0.0.1:{self.port}/{self.database}"

    def _run(self, *cmd: str) -> subprocess.CompletedProcess:
        assert self.pg_bin is not None
        full = [str(self.pg_bin / cmd[0]), *cmd[1:]]
        if self.user is not None:
            full = ["runuser", "-u", self.user, "--", *full]
        result = subprocess.run(full, capture_output=True, text=True, timeout=120)
        if result.returncode != 0:
            raise RuntimeError(f"{' '.join(full)} failed ({result.returncode}):\n{result.stdout}\n{result.stderr}")
        return result

    def start(self) -> PostgresServer:
        self.pg_bin = ensure_postgres()
        self.user = _server_user()
        self.root = Path(tempfile.mkdtemp(prefix="sb3offline-pg-"))
        if self.user is not None:
            entry = pwd.getpwnam(self.user)
            os.chown(self.root, entry.pw_uid, entry.pw_gid)
        data, log = self.root / "data", self.root / "server.log"
        self._run("initdb", "-D", str(data), "-U", "postgres", "--auth=trust", "-E", "UTF8", "--no-sync")
        self.port = self.port or _free_port()
        options = f"-p {self.port} -k {self.root} -c listen_addresses=127.0.0.1 -c fsync=off -c max_connections=100"
        self._run("pg_ctl", "-D", str(data), "-l", str(log), "-o", options, "-w", "-t", "60", "start")
        self._run("createdb", "-h", "127.0.0.1", "-p", str(self.port), "-U", "postgres", self.database)
        return self

    def stop(self) -> None:
        if self.root is None:
            return
        with contextlib.suppress(Exception):
            self._run("pg_ctl", "-D", str(self.root / "data"), "-m", "immediate", "-w", "stop")
        shutil.rmtree(self.root, ignore_errors=True)
        self.root = None

    def __enter__(self) -> PostgresServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


# --- workers ---------------------------------------------------------------------------------------------


@dataclass
class SweepSetup:
    """Files and flags shared by every worker of one study."""

    workdir: Path
    storage: str
    study_name: str = "td4bc-lunarlander-distributed"
    n_timesteps: int = 200
    heartbeat_interval: int = 1
    grace_period: int = 3
    config: Path = field(init=False)

    def __post_init__(self) -> None:
        from sb3_offline.zoo.testing import write_random_dataset, write_tiny_config

        dataset = write_random_dataset(self.workdir / "lunarlander-random-2k.npz", ENV_ID, n=2000, seed=0)
        self.config = write_tiny_config(self.workdir / "td4bc-tiny.yml", ENV_ID, dataset, self.n_timesteps)

    def worker_command(self, n_trials: int, seed: int, n_timesteps: int | None = None) -> list[str]:
        return [
            sys.executable, "-m", "sb3_offline.zoo", "train",
            "--algo", ALGO, "--env", ENV_ID, "--conf-file", str(self.config),
            "-n", str(n_timesteps or self.n_timesteps), "--eval-episodes", "1", "--n-evaluations", "2",
            "-optimize", "--storage", self.storage, "--study-name", self.study_name,
            "--n-trials", str(n_trials), "--sampler", "grid", "--pruner", "none", "--no-optim-plots",
            "--heartbeat-interval", str(self.heartbeat_interval), "--grace-period", str(self.grace_period),
            "--seed", str(seed), "--num-threads", "1", "--verbose", "0", "-f", str(self.workdir / "logs"),
        ]  # fmt: skip

    def launch(self, n_trials: int, seed: int, n_timesteps: int | None = None, tag: str = "") -> subprocess.Popen:
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
        env.update(OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
        log = open(self.workdir / f"worker-{tag or seed}.log", "w")  # noqa: SIM115 - closed with the process
        return subprocess.Popen(
            self.worker_command(n_trials, seed, n_timesteps),
            cwd=REPO,
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )

    def storage_object(self):  # noqa: ANN201 - optuna type
        from sb3_offline.zoo.storage import make_storage

        return make_storage(self.storage, self.heartbeat_interval, self.grace_period)

    def load_study(self):  # noqa: ANN201 - optuna type
        import optuna

        return optuna.load_study(study_name=self.study_name, storage=self.storage_object())


def _wait(procs: Sequence[subprocess.Popen], setup: SweepSetup, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    for proc in procs:
        try:
            proc.wait(timeout=max(deadline - time.monotonic(), 1))
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            raise
    failed = [p for p in procs if p.returncode != 0]
    if failed:
        logs = "\n".join(
            f"--- {log.name}\n{log.read_text()[-3000:]}" for log in sorted(setup.workdir.glob("worker-*.log"))
        )
        raise RuntimeError(f"{len(failed)} worker(s) failed: {[p.returncode for p in failed]}\n{logs}")


def _param_key(trial) -> tuple:  # noqa: ANN001 - optuna FrozenTrial
    return tuple(sorted(trial.params.items()))


# --- the two experiments ---------------------------------------------------------------------------------


@dataclass
class ConcurrencyResult:
    workers: int
    trials_per_worker: int
    finished: int
    complete: int
    trial_numbers_unique: bool
    duplicate_param_sets: int
    workers_seen: int
    seconds: float


def run_concurrent(
    setup: SweepSetup, trials_per_worker: int = 3, n_workers: int = 2, precreate: bool = True
) -> ConcurrencyResult:
    """Step 3: ``n_workers`` simultaneous workers on a fresh study; returns what the study holds.

    ``precreate=False`` lets the workers create the tables and the study themselves, all at once
    (they retry the loser of the ``CREATE TABLE`` race), instead of an operator doing it first.
    """
    import optuna
    from optuna.trial import TrialState

    if precreate:  # as an operator (or postgres_sweep.sh) would: `optuna create-study`
        optuna.create_study(storage=setup.storage_object(), study_name=setup.study_name, direction="maximize")
    start = time.monotonic()
    procs = [setup.launch(trials_per_worker, seed=i, tag=f"c{i}") for i in range(n_workers)]
    _wait(procs, setup, timeout=300)
    seconds = time.monotonic() - start
    trials = setup.load_study().get_trials(deepcopy=False)
    finished = [t for t in trials if t.state in (TrialState.COMPLETE, TrialState.PRUNED)]
    keys = [_param_key(t) for t in finished]
    numbers = sorted(t.number for t in trials)
    return ConcurrencyResult(
        workers=n_workers,
        trials_per_worker=trials_per_worker,
        finished=len(finished),
        complete=sum(t.state == TrialState.COMPLETE for t in trials),
        trial_numbers_unique=numbers == list(range(len(trials))),
        duplicate_param_sets=len(keys) - len(set(keys)),
        workers_seen=len({t.user_attrs.get("worker") for t in finished}),
        seconds=round(seconds, 1),
    )


@dataclass
class KillResult:
    killed_trial: int
    killed_state: str
    retried_by: int | None
    retry_state: str | None
    same_params: bool
    new_trials_after_kill: int
    finished_total: int
    duplicate_param_sets: int
    seconds_to_recover: float


def run_kill_and_recover(setup: SweepSetup, long_timesteps: int = 200_000, timeout: float = 120) -> KillResult:
    """Step 4: SIGKILL a worker inside a trial, then let another worker detect, fail and retry it."""
    from optuna.trial import TrialState

    before = {t.number for t in setup.load_study().get_trials(deepcopy=False)}
    victim = setup.launch(1, seed=100, n_timesteps=long_timesteps, tag="victim")
    deadline = time.monotonic() + timeout
    running = None
    while running is None:
        if victim.poll() is not None:
            raise RuntimeError(f"the victim worker exited ({victim.returncode}) before its trial started")
        if time.monotonic() > deadline:
            os.killpg(victim.pid, signal.SIGKILL)
            raise TimeoutError("the victim worker never started a trial")
        trials = setup.load_study().get_trials(deepcopy=False, states=(TrialState.RUNNING,))
        running = next((t for t in trials if t.number not in before), None)
        time.sleep(0.5)
    time.sleep(setup.heartbeat_interval * 2)  # let it heartbeat and train a little: really mid-trial
    os.killpg(victim.pid, signal.SIGKILL)
    victim.wait()
    killed_at = time.monotonic()
    time.sleep(setup.grace_period + 1)  # the heartbeat is now stale
    rescuer = setup.launch(2, seed=101, tag="rescuer")
    _wait([rescuer], setup, timeout=timeout)
    recovered = time.monotonic() - killed_at

    trials = setup.load_study().get_trials(deepcopy=False)
    killed = next(t for t in trials if t.number == running.number)
    retry = next((t for t in trials if t.system_attrs.get("failed_trial") == running.number), None)
    finished = [t for t in trials if t.state in (TrialState.COMPLETE, TrialState.PRUNED)]
    keys = [_param_key(t) for t in finished]
    return KillResult(
        killed_trial=running.number,
        killed_state=killed.state.name,
        retried_by=None if retry is None else retry.number,
        retry_state=None if retry is None else retry.state.name,
        same_params=retry is not None and retry.params == killed.params,
        new_trials_after_kill=len([t for t in finished if t.number not in before]),
        finished_total=len(finished),
        duplicate_param_sets=len(keys) - len(set(keys)),
        seconds_to_recover=round(recovered, 1),
    )


def check(concurrent: ConcurrencyResult, kill: KillResult | None) -> list[str]:
    """The problems found (empty = the sweep really is distributed and fault tolerant)."""
    problems = []
    expected = concurrent.workers * concurrent.trials_per_worker
    if concurrent.finished != expected:
        problems.append(f"{concurrent.finished} finished trials, expected {expected}")
    if not concurrent.trial_numbers_unique:
        problems.append("trial numbers are not 0..n-1 exactly once")
    if concurrent.duplicate_param_sets:
        problems.append(f"{concurrent.duplicate_param_sets} parameter set(s) evaluated twice")
    if concurrent.workers_seen != concurrent.workers:
        problems.append(f"only {concurrent.workers_seen} of {concurrent.workers} workers finished trials")
    if kill is not None:
        if kill.killed_state != "FAIL":
            problems.append(f"the killed trial is {kill.killed_state}, expected FAIL")
        if kill.retry_state != "COMPLETE" or not kill.same_params:
            problems.append(f"the killed trial was not retried with its parameters ({kill})")
        if kill.new_trials_after_kill != 2:
            problems.append(f"{kill.new_trials_after_kill} trials finished after the kill, expected 2")
        if kill.duplicate_param_sets:
            problems.append(f"{kill.duplicate_param_sets} duplicated parameter set(s) after the retry")
    return problems


@contextlib.contextmanager
def sweep_environment(workdir: Path | None = None, backend: str = "postgres") -> Iterator[SweepSetup]:
    """A :class:`SweepSetup` on a running PostgreSQL server (``backend="postgres"``) or on a journal
    file (``"journal"``, one machine, no server); everything is removed afterwards."""
    with contextlib.ExitStack() as stack:
        if workdir is None:
            workdir = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="sb3offline-sweep-")))
        if backend == "journal":
            yield SweepSetup(Path(workdir), storage=str(Path(workdir) / "study.log"))
        elif backend == "postgres":
            server = stack.enter_context(PostgresServer())
            yield SweepSetup(Path(workdir), storage=server.url)
        else:
            raise ValueError(f"backend must be 'postgres' or 'journal', not {backend!r}")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials-per-worker", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--no-kill", action="store_true", help="skip the kill-and-recover experiment")
    parser.add_argument(
        "--no-precreate", action="store_true", help="let the workers create the tables and the study, racing"
    )
    parser.add_argument(
        "--backend",
        choices=("postgres", "journal"),
        default="postgres",
        help="journal: the same concurrency check on one machine with a journal file (no heartbeat, no kill)",
    )
    parser.add_argument("--json", type=Path, default=None, help="write the measurements here")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(REPO))
    start = time.monotonic()
    with sweep_environment(backend=args.backend) as setup:
        concurrent = run_concurrent(setup, args.trials_per_worker, args.workers, not args.no_precreate)
        print(f"[concurrency] {concurrent}", flush=True)
        kill = None if args.no_kill or args.backend == "journal" else run_kill_and_recover(setup)
        if kill is not None:
            print(f"[kill]        {kill}", flush=True)
    problems = check(concurrent, kill)
    report = {
        "backend": args.backend,
        "concurrency": asdict(concurrent),
        "kill": None if kill is None else asdict(kill),
        "problems": problems,
        "total_seconds": round(time.monotonic() - start, 1),
    }
    print(json.dumps(report, indent=2))
    if args.json is not None:
        args.json.write_text(json.dumps(report, indent=2))
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
