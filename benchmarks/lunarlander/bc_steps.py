"""How many gradient steps TD4-BC and plain behaviour cloning need on a LunarLander dataset.

A diagnostic for the ``quick`` thesis protocol (5,000 steps): its TD4-BC expert runs score far below the
thesis's. This trains TD4-BC with the given alphas (``alpha 0`` makes the actor loss the cross-entropy alone:
plain BC on the logged actions) on one dataset and records, at every ``--eval-every`` steps, the D4RL score of
``--episodes`` greedy episodes (env seeds 0..episodes-1, the same at every evaluation) and the share of the
first ``--agree-rows`` dataset states where the greedy action is the logged one.

    python benchmarks/lunarlander/bc_steps.py --dataset lunarlander-discrete-expert-thesis-v0 \\
        --alphas 0 5 --steps 20000 --out benchmarks/results/thesis/bc_steps_expert.json

Each (alpha, step) point is appended to ``--out`` as soon as it is measured (a rerun skips the alphas whose
points are all there).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th

from sb3_offline import TD4BC
from sb3_offline.common.atomic import atomic_write_text
from sb3_offline.datasets import load_registered


def evaluate(model: TD4BC, dataset, episodes: int, agree_rows: int) -> dict[str, float]:
    """D4RL score of ``episodes`` greedy episodes (env seed j for episode j) and the action agreement."""
    env = gym.make(dataset.metadata.get("env_id", "LunarLander-v3"))
    returns = []
    for j in range(episodes):
        obs, _ = env.reset(seed=j)
        done, total = False, 0.0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(int(action))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    env.close()
    actions, _ = model.predict(np.asarray(dataset.observations[:agree_rows]), deterministic=True)
    agree = float((np.asarray(actions).reshape(-1) == np.asarray(dataset.actions[:agree_rows]).reshape(-1)).mean())
    return {
        "d4rl": float(np.mean(dataset.normalized_score(np.asarray(returns)))),
        "return_mean": float(np.mean(returns)),
        "agreement": agree,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dataset", default="lunarlander-discrete-expert-thesis-v0")
    p.add_argument("--alphas", type=float, nargs="+", default=[0.0, 5.0])
    p.add_argument("--steps", type=int, default=20_000, help="gradient steps per alpha")
    p.add_argument("--eval-every", type=int, default=5_000)
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--agree-rows", type=int, default=20_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--learning-rate", type=float, default=3e-4)
    p.add_argument("--policy-delay", type=int, default=3)
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/thesis/bc_steps_expert.json"))
    args = p.parse_args(argv)
    th.set_num_threads(1)
    results = json.loads(args.out.read_text()) if args.out.exists() else {"points": []}
    dataset = load_registered(args.dataset, quick=False)
    for alpha in args.alphas:
        key = {"dataset": args.dataset, "alpha": alpha, "seed": args.seed, "lr": args.learning_rate}
        key["policy_delay"] = args.policy_delay
        done = {pt["step"] for pt in results["points"] if all(pt.get(k) == v for k, v in key.items())}
        wanted = list(range(args.eval_every, args.steps + 1, args.eval_every))
        if set(wanted) <= done:
            print(f"alpha {alpha}: all points in {args.out}", flush=True)
            continue
        model = TD4BC.load_dataset(
            dataset,
            seed=args.seed,
            alpha=alpha,
            learning_rate=args.learning_rate,
            policy_delay=args.policy_delay,
            batch_size=256,
            policy_kwargs={"net_arch": [256, 256]},
        )
        t0 = time.perf_counter()
        for step in wanted:
            model.learn_offline(args.eval_every)
            point = {**key, "step": step, **evaluate(model, dataset, args.episodes, args.agree_rows)}
            point["seconds"] = round(time.perf_counter() - t0, 1)
            print(json.dumps(point), flush=True)
            if step not in done:
                results["points"].append(point)
                args.out.parent.mkdir(parents=True, exist_ok=True)
                atomic_write_text(args.out, json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
