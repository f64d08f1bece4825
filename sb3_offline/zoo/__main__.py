"""``python -m sb3_offline.zoo {train,enjoy,plot_train,...} [rl-zoo3 flags]`` (= ``sb3-offline-zoo``).

``train`` accepts every flag of rl-zoo3's ``train`` plus the sweep options below; ``enjoy`` and the
plotting scripts are rl-zoo3's, with ``td3bc`` / ``td4bc`` registered.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import sys
from collections.abc import Sequence
from importlib.metadata import entry_points
from unittest import mock

import gymnasium as gym
import rl_zoo3.train
import torch as th

from sb3_offline.common.threads import set_num_threads
from sb3_offline.zoo import register
from sb3_offline.zoo.exp_manager import OfflineExperimentManager
from sb3_offline.zoo.options import ZooOptions

SCRIPTS: tuple[str, ...] = ("train", "enjoy", "plot_train", "plot_from_file", "all_plots")
SAMPLERS: tuple[str, ...] = ("random", "tpe", "auto", "grid")

USAGE = f"""usage: sb3-offline-zoo {{{",".join(SCRIPTS)}}} [options]

  train   rl-zoo3's train (see `sb3-offline-zoo train --help`) with td3bc/td4bc, plus:
            --sampler {{{",".join(SAMPLERS)}}}   grid = the thesis grid alpha x lr x policy_delay (18 points)
            --objective {{online,offline,fqe}}  online: mean evaluation return (default);
                                          offline: minus the critics' TD error on held-out episodes;
                                          fqe: mean over seeds of the FQE value's 95 % lower bound on
                                          held-out episodes (sb3_offline.ope; never steps an env)
            --fqe-steps N, --fqe-ensemble M   --objective fqe: steps per FQE fit (5000), fits per policy (3)
            --val-fraction F              episodes held out by --objective offline (default 0.1)
            --heartbeat-interval S        database storages: heartbeat period in s (default 60, 0 = off)
            --grace-period S              seconds without heartbeat before a trial is failed (default 2*S)
            --max-retry N                 times a failed trial is re-queued (default 3, -1 = unlimited)
            --conf-key KEY                read the YAML entry KEY instead of the --env one
                                          (e.g. HVACSupermarket-v0-B-pi-const in hyperparams/td4bc.yml)
            --n-seeds N                   -optimize: score each trial by the mean over N seeds trained
                                          in one batch (sb3_offline.train_many; default 1)
            --datasets A,B,C              -optimize: score each trial by the sum over these datasets
                                          (ids or paths) of the objective, each a batch of --n-seeds
            --final-evals K               -optimize, online objective: a seed's score is the mean of its
                                          last K evaluations (default 1, rl-zoo3's)
            --save-models DIR             -optimize: save every seed's final model of every trial to
                                          DIR/trial_<n>/[<dataset>/]seed_<s>.zip
            --timeout S                   -optimize: start no new trial after S seconds (a running one
                                          finishes; Optuna's timeout)
            --threads {{auto,N}}            torch CPU threads (default auto: at most the idle cores;
                                          rl-zoo3's --num-threads or OMP_NUM_THREADS win when given)
          without --conf-file, td3bc/td4bc read the package's own hyperparams/<algo>.yml
  enjoy   rl-zoo3's enjoy
"""


def _extra_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    parser.add_argument("--sampler", choices=SAMPLERS, default=None)
    parser.add_argument("--objective", choices=("online", "offline", "fqe"), default="online")
    parser.add_argument("--fqe-steps", type=int, default=5_000)
    parser.add_argument("--fqe-ensemble", type=int, default=3)
    parser.add_argument("--val-fraction", type=float, default=0.1)
    parser.add_argument("--heartbeat-interval", type=int, default=60)
    parser.add_argument("--grace-period", type=int, default=None)
    parser.add_argument("--max-retry", type=int, default=3)
    parser.add_argument("--conf-key", default=None)
    parser.add_argument("--n-seeds", type=int, default=1)
    parser.add_argument("--threads", default="auto")
    parser.add_argument("--datasets", default="")
    parser.add_argument("--final-evals", type=int, default=1)
    parser.add_argument("--save-models", default=None)
    parser.add_argument("--timeout", type=float, default=None)
    return parser


ENV_PLUGINS = "sb3_offline.envs"  # entry-point group: packages whose import registers Gymnasium ids


def ensure_env_registered(env_id: str | None) -> list[str]:
    """Imports the packages of the ``sb3_offline.envs`` entry points when ``env_id`` is not a registered id yet
    (``HVACSupermarket-v0`` then needs no ``--gym-packages hvac_gym``); returns the packages imported. An id that
    stays unknown is left to rl-zoo3, which names the closest ones."""
    if not env_id or env_id in gym.registry:
        return []
    imported = []
    for point in entry_points(group=ENV_PLUGINS):
        importlib.import_module(point.value)
        imported.append(point.value)
        if env_id in gym.registry:
            break
    return imported


def _env_flag(argv: Sequence[str]) -> str | None:
    """The value of ``--env`` / ``--env=X`` in ``argv`` (rl-zoo3's default ``CartPole-v1`` needs no plugin)."""
    for i, item in enumerate(argv):
        if item == "--env" and i + 1 < len(argv):
            return argv[i + 1]
        if item.startswith("--env="):
            return item.split("=", 1)[1]
    return None


def train(argv: Sequence[str]) -> None:
    """rl-zoo3's ``train`` on ``argv``, with the offline algorithms and :class:`OfflineExperimentManager`."""
    ensure_env_registered(_env_flag(argv))
    if "-h" in argv or "--help" in argv:
        print(USAGE.split("  enjoy")[0] + "\nrl-zoo3's train options:\n")
    extra, rest = _extra_parser().parse_known_args(list(argv))
    if not 0.0 < extra.val_fraction < 1.0:
        raise SystemExit(f"--val-fraction must lie in (0, 1), got {extra.val_fraction}")
    options = ZooOptions(
        sampler=extra.sampler,
        objective=extra.objective,
        val_fraction=extra.val_fraction,
        heartbeat_interval=extra.heartbeat_interval,
        grace_period=extra.grace_period,
        max_retry=None if extra.max_retry is not None and extra.max_retry < 0 else extra.max_retry,
        conf_key=extra.conf_key,
        n_seeds=extra.n_seeds,
        datasets=tuple(name.strip() for name in extra.datasets.split(",") if name.strip()),
        final_evals=extra.final_evals,
        save_models=extra.save_models,
        timeout=extra.timeout,
        fqe_steps=extra.fqe_steps,
        fqe_ensemble=extra.fqe_ensemble,
    )
    if extra.n_seeds < 1:
        raise SystemExit(f"--n-seeds must be >= 1, got {extra.n_seeds}")
    if extra.final_evals < 1:
        raise SystemExit(f"--final-evals must be >= 1, got {extra.final_evals}")
    if extra.sampler is not None and extra.sampler != "grid":
        rest += ["--sampler", extra.sampler]
    manager = functools.partial(OfflineExperimentManager, zoo_options=options)
    threads = th.get_num_threads()  # --num-threads changes a process-wide setting; restored afterwards
    try:
        set_num_threads(extra.threads)
        with (
            mock.patch.object(sys, "argv", ["sb3-offline-zoo train", *rest]),
            mock.patch.object(rl_zoo3.train, "ExperimentManager", manager),
        ):
            rl_zoo3.train.train()
    finally:
        th.set_num_threads(threads)


def _run_rl_zoo_script(name: str, argv: Sequence[str]) -> None:
    # imported when run: rl_zoo3.plots needs seaborn and pytablewriter, which a plain install lacks
    if name == "enjoy":
        from rl_zoo3.enjoy import enjoy as script

        ensure_env_registered(_env_flag(argv))
    else:
        import rl_zoo3.plots

        script = getattr(rl_zoo3.plots, name)
    with mock.patch.object(sys, "argv", [f"sb3-offline-zoo {name}", *argv]):
        script()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; ``argv`` defaults to ``sys.argv[1:]``. Returns the exit status."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print(USAGE)
        return 0 if args else 2
    script, rest = (args[0], args[1:]) if not args[0].startswith("-") else ("train", args)
    if script not in SCRIPTS:
        print(f"unknown script {script!r}; expected one of {SCRIPTS}\n\n{USAGE}", file=sys.stderr)
        return 2
    register()
    if script == "train":
        train(rest)
    else:
        _run_rl_zoo_script(script, rest)
    return 0


if __name__ == "__main__":
    sys.exit(main())
