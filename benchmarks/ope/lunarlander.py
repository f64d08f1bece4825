"""Does off-policy evaluation pick the good policies? FQE, WIS, DR, the TD-error objective and the policy's own
critic, scored against the true returns of the policies they rank, on the thesis-matched LunarLander data.

For each dataset (``lunarlander-<variant>-<quality>-thesis-v0``):

1. ``ope.episode_split(data, 0.2, seed=0)``: the policies train on 80 % of the episodes, every estimator sees
   only the other 20 %;
2. TD4-BC (discrete) or TD3-BC (continuous) over ``--alphas`` x ``--seeds``, each batch saved at every
   ``--milestones`` step (``train_many`` resumed stage by stage, so a stage equals the uninterrupted run):
   ``len(alphas) x len(seeds) x len(milestones)`` policies;
3. each policy's truth: ``--episodes`` greedy episodes in the simulator (``reset(seed=1000 + j)``), their mean
   return and mean discounted return (the policy's gamma);
4. each estimator's score of each policy, on the held-out episodes only:
   ``fqe`` (``ope.evaluate_many``, all policies' critics in one graph), ``wis`` (discrete; one behaviour-cloning
   fit per dataset shared by all policies) and ``dr`` (the same, on the last milestone's policies only: it fits
   one FQE critic per policy), ``td_error`` (minus the critics' held-out TD error,
   the zoo's ``--objective offline``) and ``critic`` (the policy's own ``Q_1(s_0, pi(s_0))`` at the held-out
   episode starts); and, for the last milestone's policies, the deployment check ``ope.compare(model,
   "logged", ...)``.

One JSON line per policy goes to ``<out>/policies.jsonl`` (appended as each dataset finishes, so a killed run
resumes at the first unfinished dataset); ``python -m benchmarks.ope.report`` turns it into the tables.

    python -m benchmarks.ope.lunarlander --variant discrete --qualities medium expert random
    python -m benchmarks.ope.lunarlander --variant continuous --qualities medium
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th

from benchmarks.thesis.pinned import PINNED_ENV, check_pinned_imports, ensure_worktree, strip_options
from benchmarks.thesis.store import tree_state
from sb3_offline import TD3BC, TD4BC, ope, train_many
from sb3_offline.datasets import as_dataset

LOG = logging.getLogger("benchmarks.ope")
RESULTS = Path(__file__).resolve().parents[1] / "results" / "ope" / "lunarlander"
#: the truth's episodes start from reset(seed=TRUTH_SEED + j): other seeds than the training runs' evaluations
TRUTH_SEED = 1000


def true_returns(model: Any, env_id: str, continuous: bool, n_episodes: int, gamma: float) -> dict[str, Any]:
    """``n_episodes`` greedy episodes played in lockstep: mean return, mean discounted return, and each episode's."""
    envs = [gym.make(env_id, continuous=continuous) for _ in range(n_episodes)]
    obs = np.stack([env.reset(seed=TRUTH_SEED + j)[0] for j, env in enumerate(envs)])
    returns, discounted = np.zeros(n_episodes), np.zeros(n_episodes)
    running = np.ones(n_episodes, dtype=bool)
    discount = 1.0
    while running.any():
        live = np.flatnonzero(running)
        actions, _ = model.predict(obs[live], deterministic=True)
        for i, action in zip(live, actions):
            obs[i], reward, terminated, truncated, _ = envs[i].step(action)
            returns[i] += reward
            discounted[i] += discount * reward
            running[i] = not (terminated or truncated)
        discount *= gamma
    for env in envs:
        env.close()
    return {
        "return": float(returns.mean()),
        "return_std": float(returns.std()),
        "discounted": float(discounted.mean()),
        "episode_returns": returns.round(4).tolist(),
    }


def own_critic(model: Any, held_out: Any) -> float:
    """Mean ``Q_1(s_0, pi(s_0))`` of the policy's own first critic over the held-out episode starts."""
    starts = np.flatnonzero(np.r_[True, (held_out.terminals | held_out.timeouts)[:-1]])
    obs = held_out.observations[starts]
    actions, _ = model.predict(obs, deterministic=True)
    with th.no_grad():
        norm = model._normalize(th.as_tensor(obs, dtype=th.float32, device=model.device))
        act = th.as_tensor(actions, device=model.device)
        if isinstance(model, TD3BC):
            act = th.as_tensor(model.policy.scale_action(np.asarray(actions)), dtype=th.float32, device=model.device)
        return float(model._q1(norm, act).mean())


def train_policies(
    algo: type, train: Any, alphas: list[float], seeds: list[int], milestones: list[int], folder: Path, threads: int
) -> list[tuple[dict[str, Any], Any]]:
    """Every (alpha, seed, milestone) policy: ``[(label, model)]``, batches resumed stage by stage from
    ``folder/<alpha>/batch_<step>_steps.pt``."""
    out = []
    for alpha in alphas:
        sub = folder / f"alpha-{alpha:g}"
        previous = None
        for end in milestones:
            ckpt = sub / f"batch_{end}_steps.pt"
            t0 = time.perf_counter()
            result = train_many(
                algo,
                train,
                seeds,
                end,
                alpha=alpha,
                checkpoint_freq=end,
                checkpoint_path=sub,
                resume_from=ckpt if ckpt.exists() else previous,
                log_interval=0,
            )
            LOG.info(
                "%s alpha=%g seeds %s: step %d in %.0f s", algo.__name__, alpha, seeds, end, time.perf_counter() - t0
            )
            previous = ckpt
            for seed, model in zip(seeds, result.models):
                out.append(({"alpha": alpha, "seed": seed, "steps": end}, model))
    return out


def run_dataset(variant: str, quality: str, args: argparse.Namespace, out: Path) -> list[dict[str, Any]]:
    dataset_id = f"lunarlander-{variant}-{quality}-thesis-v0"
    continuous = variant == "continuous"
    algo = TD3BC if continuous else TD4BC
    data = as_dataset(dataset_id)
    train, held_out, split = ope.episode_split(data, args.val_fraction, seed=0)
    LOG.info("%s: %d train / %d held-out episodes", dataset_id, split["n_train_episodes"], split["n_val_episodes"])
    folder = args.work / dataset_id
    policies = train_policies(algo, train, args.alphas, args.seeds, args.milestones, folder, args.threads)
    models = [m for _, m in policies]

    t0 = time.perf_counter()
    truths = [true_returns(m, "LunarLander-v3", continuous, args.episodes, m.gamma) for m in models]
    LOG.info("%s: truth of %d policies in %.0f s", dataset_id, len(models), time.perf_counter() - t0)

    estimates: list[dict[str, Any]] = [{} for _ in models]
    t0 = time.perf_counter()
    fqe_kw = dict(n_steps=args.fqe_steps, n_ensemble=args.fqe_ensemble, seed=0)
    fqe = ope.evaluate_many(models, held_out, val_fraction=None, **fqe_kw)
    for est, res in zip(estimates, fqe):
        est["fqe"] = {"value": res.value, "ci_low": res.ci_low, "ci_high": res.ci_high}
    LOG.info("%s: FQE of %d policies in %.0f s", dataset_id, len(models), time.perf_counter() - t0)
    if not continuous:
        t0 = time.perf_counter()
        beta = ope.fit_behaviour(held_out, seed=0)
        last = max(args.milestones)
        for est, (label, model) in zip(estimates, policies):
            # DR fits its own FQE critic per policy: the last milestone's policies only, to bound the cost
            for method in ("wis", "dr") if label["steps"] == last else ("wis",):
                res = ope.evaluate(model, held_out, method, behaviour_probs=beta, **fqe_kw)
                est[method] = {"value": res.value, "ci_low": res.ci_low, "ci_high": res.ci_high}
                if "coverage_share" in res.details:
                    est[method]["coverage_share"] = res.details["coverage_share"]
        LOG.info("%s: WIS and DR in %.0f s", dataset_id, time.perf_counter() - t0)
    for est, model in zip(estimates, models):
        est["td_error"] = {"value": -model.validation_td_error(held_out)}
        est["critic"] = {"value": own_critic(model, held_out)}

    last = max(args.milestones)
    checks: dict[int, dict[str, Any]] = {}
    for i, (label, model) in enumerate(policies):
        if label["steps"] == last:
            c = ope.compare(model, "logged", held_out, val_fraction=None, **fqe_kw)
            checks[i] = {"verdict": c.verdict, "diff": c.diff, "ci_low": c.ci_low, "ci_high": c.ci_high,
                         "behaviour_value": c.behaviour_value}  # fmt: skip

    commit, dirty = tree_state()
    rows = []
    for i, ((label, _), truth, est) in enumerate(zip(policies, truths, estimates)):
        rows.append(
            {
                "dataset": dataset_id,
                "sha256": data.fingerprint(),
                "algo": algo.__name__,
                **label,
                "truth": truth,
                "estimates": est,
                "check": checks.get(i),
                "split": split,
                "fqe_steps": args.fqe_steps,
                "fqe_ensemble": args.fqe_ensemble,
                "episodes": args.episodes,
                "commit": commit,
                "dirty": bool(dirty),
            }
        )
    with open(out, "a", encoding="utf-8") as f:
        for row in rows:
            f.write(json.dumps(row) + "\n")
    return rows


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--variant", choices=("discrete", "continuous"), default="discrete")
    p.add_argument("--qualities", nargs="+", default=["medium", "expert", "random"])
    p.add_argument("--alphas", nargs="+", type=float, default=[0.5, 2.5, 10.0])
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p.add_argument("--milestones", nargs="+", type=int, default=[2000, 5000, 10000, 20000])
    p.add_argument("--episodes", type=int, default=20, help="greedy simulator episodes per policy (the truth)")
    p.add_argument("--fqe-steps", type=int, default=40_000,
                   help="FQE fitting steps per policy (10,000 left the LunarLander fits unconverged)")  # fmt: skip
    p.add_argument("--fqe-ensemble", type=int, default=1,
                   help="FQE fits per policy (the library's default is 5; 1 keeps 36 policies x 3 datasets within "
                        "hours on one core: the intervals are then bootstrap only)")  # fmt: skip
    p.add_argument("--val-fraction", type=float, default=0.2)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", type=Path, default=RESULTS, help="folder of policies.jsonl")
    p.add_argument("--work", type=Path, default=Path.home() / ".cache" / "sb3_offline" / "ope", help="checkpoints")
    p.add_argument("--allow-dirty", action="store_true", help="run from a tree with uncommitted changes")
    p.add_argument("--pin", default=None, metavar="COMMIT", help="run from a clean worktree of COMMIT (as the thesis "
                   "runner's --pin), the rows written to this tree's --out")  # fmt: skip
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="[%(asctime)s] %(message)s", datefmt="%H:%M:%S")
    if args.pin is not None:
        tree = ensure_worktree(args.pin)
        child = [
            *strip_options(sys.argv[1:] if argv is None else argv, ("--pin", "--out")),
            "--out",
            str(args.out.resolve()),
        ]
        path = os.pathsep.join(p for p in (str(tree), os.environ.get("PYTHONPATH", "")) if p)
        env = {**os.environ, PINNED_ENV: str(tree), "PYTHONPATH": path}
        LOG.info("running from the pinned worktree %s", tree)
        raise SystemExit(
            subprocess.call([sys.executable, "-m", "benchmarks.ope.lunarlander", *child], cwd=tree, env=env)
        )
    check_pinned_imports()
    th.set_num_threads(args.threads)
    commit, dirty = tree_state()
    if dirty and not args.allow_dirty:
        raise SystemExit(f"the tree differs from {commit}: commit first, or pass --allow-dirty (rows are marked)")
    args.out.mkdir(parents=True, exist_ok=True)
    out = args.out / "policies.jsonl"
    done = set()
    if out.exists():
        rows = [json.loads(line) for line in out.read_text().splitlines() if line.strip()]
        done = {(r["dataset"], r["fqe_steps"], r.get("fqe_ensemble", 1)) for r in rows}
    for quality in args.qualities:
        dataset_id = f"lunarlander-{args.variant}-{quality}-thesis-v0"
        if (dataset_id, args.fqe_steps, args.fqe_ensemble) in done:
            LOG.info("%s: already in %s with these FQE settings", dataset_id, out)
            continue
        run_dataset(args.variant, quality, args, out)


if __name__ == "__main__":
    main()
