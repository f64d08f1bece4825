"""Gradient steps per second: TD3BC / TD4BC ``learn_offline`` vs SB3 TD3.train() vs a bare PyTorch loop.

All four run the same problem size: obs dim 8, 256-256 ReLU MLPs, batch 256, policy_delay 2, a buffer
of 100k transitions already filled. The bare loops are the TD4-BC and TD3-BC math written directly against
torch (no SB3, no callbacks, no logger): the floors that the framework overhead is measured against.

    python benchmarks/speed.py                      # CPU, threads as torch chooses
    python benchmarks/speed.py --threads 1 --clock cpu   # CPU time: robust when the machine is busy
    python benchmarks/speed.py --device cuda --compile   # adds the compiled TD4BC path
    python benchmarks/speed.py --many --threads 1 --clock cpu   # train_many: K seeds in one batch

Runs are interleaved (every implementation once per repeat) and the median is reported. Writes
speed_<device>.json (``--many``: many_seeds_<device>.json and .md) to a new run folder
benchmarks/results/runs/<UTC timestamp>/ unless ``--out`` names the file, and prints a table with ratios.

``--many`` times seed-steps/s (K x gradient steps / s) of ``sb3_offline.train_many`` for K = 1, 5, 10, 20
(``--ks``) against K sequential ``load_dataset`` + ``learn_offline`` runs and the bare one-model loop, both
algorithms, end to end (model construction included on both sides; one warm-up of each first).
"""

from __future__ import annotations

import argparse
import copy
import datetime
import functools
import json
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3 import TD3
from stable_baselines3.common.logger import configure

from sb3_offline import TD3BC, TD4BC, train_many
from sb3_offline.datasets import as_dataset

OBS_DIM, N_ACTIONS, ACT_DIM, N_ROWS, HIDDEN, BATCH, DELAY = 8, 4, 2, 100_000, 256, 256, 2


def _data(discrete: bool, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    actions = (
        rng.integers(0, N_ACTIONS, N_ROWS) if discrete else rng.uniform(-1, 1, (N_ROWS, ACT_DIM)).astype(np.float32)
    )
    return dict(
        observations=rng.normal(size=(N_ROWS, OBS_DIM)).astype(np.float32),
        actions=actions,
        rewards=rng.normal(size=N_ROWS).astype(np.float32),
        next_observations=rng.normal(size=(N_ROWS, OBS_DIM)).astype(np.float32),
        terminals=rng.random(N_ROWS) < 0.01,
    )


CLOCK = {"wall": time.perf_counter, "cpu": time.process_time}
_clock = time.perf_counter


def _seconds(run: Callable[[], None]) -> float:
    """Seconds (of the chosen clock) one call of ``run()`` takes, CUDA work included."""
    if th.cuda.is_available():
        th.cuda.synchronize()
    start = _clock()
    run()
    if th.cuda.is_available():
        th.cuda.synchronize()
    return _clock() - start


def interleaved_rates(runs: dict[str, tuple[Callable[[], None], float]], repeats: int) -> dict[str, list[float]]:
    """Work per second of every run, repeats interleaved: each repeat times every run once, in order, so that a
    slow spell of a shared machine hits all alike.

    :param runs: ``{name: (run, work)}``: ``run()`` does ``work`` units (gradient steps, seed-steps)
    :param repeats: timed calls of every run
    :return: ``{name: [work / seconds of each repeat]}``
    """
    rates: dict[str, list[float]] = {name: [] for name in runs}
    for i in range(repeats):
        for name, (run, work) in runs.items():
            rates[name].append(work / _seconds(run))
        print(f"  repeat {i + 1}/{repeats}: " + ", ".join(f"{n} {r[-1]:.0f}" for n, r in rates.items()), flush=True)
    return rates


def _write_record(out: Path, args: argparse.Namespace, argv: list[str] | None, **fields: object) -> dict:
    """Writes (and returns) the result JSON: the settings, ``fields`` and the command line that made it."""
    out.parent.mkdir(parents=True, exist_ok=True)
    record = dict(
        device=args.device,
        threads=th.get_num_threads(),
        clock=args.clock,
        torch=th.__version__,
        cpu=platform.processor(),
        steps=args.steps,
        repeats=args.repeats,
        **fields,
        command=" ".join(["python benchmarks/speed.py", *(sys.argv[1:] if argv is None else argv)]),
    )
    out.write_text(json.dumps(record, indent=2) + "\n")
    return record


def bench_ours(algo, device: str, **kwargs):
    model = algo.load_dataset(
        _data(algo is TD4BC),
        policy_kwargs=dict(net_arch=[HIDDEN, HIDDEN]),
        batch_size=BATCH,
        policy_delay=DELAY,
        device=device,
        seed=0,
        **kwargs,
    )
    model.set_logger(configure(None, []))
    return lambda n: model.learn_offline(n, log_interval=0, reset_num_timesteps=False)


def bench_sb3_td3(device: str):
    class Dummy(gym.Env):
        observation_space = spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
        action_space = spaces.Box(-1, 1, (ACT_DIM,), np.float32)

        def reset(self, *, seed=None, options=None):
            return np.zeros(OBS_DIM, np.float32), {}

        def step(self, action):
            return np.zeros(OBS_DIM, np.float32), 0.0, False, False, {}

    model = TD3(
        "MlpPolicy",
        Dummy(),
        policy_kwargs=dict(net_arch=[HIDDEN, HIDDEN]),
        batch_size=BATCH,
        policy_delay=DELAY,
        buffer_size=N_ROWS,
        device=device,
        seed=0,
    )
    data = _data(False)
    rb = model.replay_buffer
    rb.observations[:, 0] = data["observations"]
    rb.next_observations[:, 0] = data["next_observations"]
    rb.actions[:, 0] = data["actions"]
    rb.rewards[:, 0] = data["rewards"]
    rb.dones[:, 0] = data["terminals"]
    rb.full, rb.pos = True, 0
    model.set_logger(configure(None, []))
    return lambda n: model.train(gradient_steps=n, batch_size=BATCH)


def _bare_tensors(discrete: bool, dev: th.device) -> tuple[th.Tensor, ...]:
    """The benchmark data on ``dev``, states normalised once up front: (s, a, r, s', done)."""
    data = {k: th.as_tensor(v, device=dev) for k, v in _data(discrete).items()}
    obs = data["observations"]
    mean, std = obs.mean(0), obs.std(0) + 1e-3
    actions = data["actions"].long() if discrete else data["actions"].float()
    normalise = lambda x: (x - mean) / std  # noqa: E731
    return normalise(obs), actions, data["rewards"], normalise(data["next_observations"]), data["terminals"].float()


def _bare_loop(
    nets: tuple[th.nn.Module, th.nn.Module, th.nn.Module], data: tuple[th.Tensor, ...], critic_loss, actor_loss
):
    """The loop both bare algorithms share: ``run(n)`` does n critic steps, an actor step and a Polyak update
    every ``DELAY``-th.

    :param nets: (actor, critic 1, critic 2); their targets are copies
    :param data: (s, a, r, s', done) of all rows
    :param critic_loss: ``critic_loss(batch, targets)``, targets = (actor', critic 1', critic 2')
    :param actor_loss: ``actor_loss(batch)``
    """
    actor, q1, q2 = nets
    targets = tuple(copy.deepcopy(net) for net in nets)
    actor_opt = th.optim.Adam(actor.parameters(), lr=3e-4)
    critic_opt = th.optim.Adam(list(q1.parameters()) + list(q2.parameters()), lr=3e-4)
    online_params = [p for net in nets for p in net.parameters()]
    target_params = [p for net in targets for p in net.parameters()]
    counter = [0]

    def descend(optimizer: th.optim.Optimizer, loss: th.Tensor) -> None:
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    def run(n: int) -> None:
        for _ in range(n):
            counter[0] += 1
            idx = th.randint(0, N_ROWS, (BATCH,), device=data[0].device)
            batch = tuple(t[idx] for t in data)
            descend(critic_opt, critic_loss(batch, targets))
            if counter[0] % DELAY == 0:
                descend(actor_opt, actor_loss(batch))
                with th.no_grad():
                    th._foreach_lerp_(target_params, online_params, 0.005)

    return run


def bench_bare_td4bc(device: str):
    """TD4-BC (Algorithm 7) in plain PyTorch: tensors on the device, no framework."""
    th.manual_seed(0)
    dev = th.device(device)

    def mlp() -> th.nn.Module:
        layers = [th.nn.Linear(OBS_DIM, HIDDEN), th.nn.ReLU(), th.nn.Linear(HIDDEN, HIDDEN), th.nn.ReLU()]
        return th.nn.Sequential(*layers, th.nn.Linear(HIDDEN, N_ACTIONS)).to(dev)

    actor, q1, q2 = mlp(), mlp(), mlp()

    def critic_loss(batch, targets):
        s, a, r, s2, d = batch
        actor_t, q1_t, q2_t = targets
        with th.no_grad():
            logits2 = actor_t(s2)
            a2 = (logits2 - th.log(-th.log(th.rand_like(logits2).clamp_min(1e-20)))).argmax(1, keepdim=True)
            v2 = th.minimum(q1_t(s2), q2_t(s2)).gather(1, a2).squeeze(1)
            y = r + 0.99 * (1 - d) * v2
        return sum(F.mse_loss(q(s).gather(1, a[:, None]).squeeze(1), y) for q in (q1, q2))

    def actor_loss(batch):
        s, a = batch[:2]
        logits = actor(s)
        with th.no_grad():
            qa = q1(s)
        q_pi = (th.softmax(logits, 1) * qa).sum(1)
        return -2.5 / q_pi.abs().mean().detach() * q_pi.mean() + F.cross_entropy(logits, a)

    return _bare_loop((actor, q1, q2), _bare_tensors(True, dev), critic_loss, actor_loss)


def bench_bare_td3bc(device: str):
    """TD3+BC (Algorithm 6) in plain PyTorch: the floor for TD3BC, whose actor update differentiates
    through Q_1(s, pi(s)) and so costs more than TD4-BC's."""
    th.manual_seed(0)
    dev = th.device(device)

    def mlp(n_in: int, n_out: int, tanh: bool = False) -> th.nn.Module:
        layers = [th.nn.Linear(n_in, HIDDEN), th.nn.ReLU(), th.nn.Linear(HIDDEN, HIDDEN), th.nn.ReLU()]
        return th.nn.Sequential(*layers, th.nn.Linear(HIDDEN, n_out), *([th.nn.Tanh()] if tanh else [])).to(dev)

    actor, q1, q2 = mlp(OBS_DIM, ACT_DIM, True), mlp(OBS_DIM + ACT_DIM, 1), mlp(OBS_DIM + ACT_DIM, 1)

    def critic_loss(batch, targets):
        s, a, r, s2, d = batch
        actor_t, q1_t, q2_t = targets
        with th.no_grad():
            a2 = (actor_t(s2) + (th.randn_like(a) * 0.2).clamp(-0.5, 0.5)).clamp(-1, 1)
            sa2 = th.cat([s2, a2], 1)
            y = r + 0.99 * (1 - d) * th.minimum(q1_t(sa2), q2_t(sa2)).squeeze(1)
        sa = th.cat([s, a], 1)
        return F.mse_loss(q1(sa).squeeze(1), y) + F.mse_loss(q2(sa).squeeze(1), y)

    def actor_loss(batch):
        s, a = batch[:2]
        pi = actor(s)
        q = q1(th.cat([s, pi], 1))
        return -2.5 / q.abs().mean().detach() * q.mean() + F.mse_loss(pi, a)

    return _bare_loop((actor, q1, q2), _bare_tensors(False, dev), critic_loss, actor_loss)


MANY_KWARGS = dict(policy_kwargs=dict(net_arch=[HIDDEN, HIDDEN]), batch_size=BATCH, policy_delay=DELAY)


def bench_sequential(algo, dataset, device: str):
    """K sequential single runs, each ``load_dataset`` + ``learn_offline(steps)``: ``run(k, steps)``."""

    def run(k: int, steps: int) -> None:
        for seed in range(k):
            model = algo.load_dataset(dataset, seed=seed, device=device, **MANY_KWARGS)
            model.set_logger(configure(None, []))
            model.learn_offline(steps, log_interval=0)

    return run


def bench_train_many(algo, dataset, device: str):
    """``train_many`` over K seeds: ``run(k, steps)``."""

    def run(k: int, steps: int) -> None:
        train_many(algo, dataset, list(range(k)), steps, device=device, log_interval=0, **MANY_KWARGS)

    return run


def many_markdown(header: str, ks: list[int], rates: dict[str, dict[str, list[float]]]) -> str:
    """The --many table from the per-repeat seed-steps/s ``rates[algorithm][run]``: medians, their ratios, and
    the ratio train_many / K sequential within each repeat (those two ran back to back) with its median."""
    lines = [
        header + " (medians)",
        f"obs_dim={OBS_DIM} net={HIDDEN}-{HIDDEN} batch={BATCH} policy_delay={DELAY} rows={N_ROWS}",
        "",
        "| algorithm | K | train_many seed-steps/s | K sequential learn_offline | bare one-model loop "
        "| vs sequential | vs bare loop | vs sequential per repeat (median) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, r in rates.items():
        m = {n: statistics.median(v) for n, v in r.items()}
        for k in ks:
            many, seq = m[f"train_many K={k}"], m[f"sequential K={k}"]
            per_repeat = [x / y for x, y in zip(r[f"train_many K={k}"], r[f"sequential K={k}"])]
            lines.append(
                f"| {name} | {k} | {many:.1f} | {seq:.1f} | {m['bare']:.1f} | {many / seq:.2f}x "
                f"| {many / m['bare']:.2f}x | {'/'.join(f'{x:.2f}' for x in per_repeat)} "
                f"({statistics.median(per_repeat):.2f}x) |"
            )
    return "\n".join(lines)


def many_table(args: argparse.Namespace) -> dict:
    """The train_many table: seed-steps/s for every K and algorithm, repeats interleaved."""
    ks = [int(k) for k in args.ks.split(",")]
    algos = {"TD4-BC": (TD4BC, bench_bare_td4bc), "TD3-BC": (TD3BC, bench_bare_td3bc)}
    runs: dict[str, tuple[Callable[[], None], float]] = {}
    for name, (algo, bare) in algos.items():
        dataset = as_dataset(_data(algo is TD4BC))  # parsed once: both sides pay only the model construction
        sequential = bench_sequential(algo, dataset, args.device)
        many = bench_train_many(algo, dataset, args.device)
        bare_run = bare(args.device)
        warm = max(args.steps // 10, 10)
        bare_run(warm)
        sequential(1, warm)
        many(2, warm)
        runs[f"{name} bare"] = (functools.partial(bare_run, args.steps), args.steps)
        for k in ks:
            runs[f"{name} sequential K={k}"] = (functools.partial(sequential, k, args.steps), k * args.steps)
            runs[f"{name} train_many K={k}"] = (functools.partial(many, k, args.steps), k * args.steps)
    flat = interleaved_rates(runs, args.repeats)
    rates = {name: {n[len(name) + 1 :]: r for n, r in flat.items() if n.startswith(name + " ")} for name in algos}
    medians = {name: {n: statistics.median(v) for n, v in r.items()} for name, r in rates.items()}
    ratios = {
        name: {f"K={k}": [many / seq for many, seq in zip(r[f"train_many K={k}"], r[f"sequential K={k}"])] for k in ks}
        for name, r in rates.items()
    }
    table = many_markdown(
        f"device={args.device} torch={th.__version__} threads={th.get_num_threads()} clock={args.clock} "
        f"steps={args.steps} repeats={args.repeats}",
        ks,
        rates,
    )
    print("\n" + table)
    out = Path(args.out) if args.out else _run_folder() / f"many_seeds_{args.device}.json"
    fields = dict(ks=ks, seed_steps_per_s=medians, seed_steps_per_s_all_repeats=rates, ratio_per_repeat=ratios)
    record = _write_record(out, args, args.argv, **fields)
    out.with_suffix(".md").write_text(table + "\n")
    print(f"\nwritten: {out} and {out.with_suffix('.md')}")
    return record


def _run_folder() -> Path:
    """A new folder benchmarks/results/runs/<UTC timestamp>/ for this run's results."""
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y%m%dT%H%M%SZ")
    return Path(__file__).parent / "results" / "runs" / stamp


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=0, help="torch intra-op threads (0: torch's default)")
    parser.add_argument("--steps", type=int, default=2000, help="gradient steps per timed run")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--compile", action="store_true", help="also time TD4BC with compile_train=True")
    parser.add_argument("--out", default=None, help="result JSON path (default: a new run folder)")
    parser.add_argument("--many", action="store_true", help="the train_many table (K seeds in one batch) instead")
    parser.add_argument("--ks", default="1,5,10,20", help="--many: the numbers of seeds K, comma-separated")
    parser.add_argument(
        "--clock",
        choices=sorted(CLOCK),
        default="wall",
        help="wall: elapsed time; cpu: this process's CPU time (with --threads 1, robust to other load)",
    )
    args = parser.parse_args(argv)
    global _clock
    _clock = CLOCK[args.clock]
    if args.threads:
        th.set_num_threads(args.threads)
    if args.many:
        args.argv = argv
        return many_table(args)
    runners = {
        "bare PyTorch TD4-BC loop": bench_bare_td4bc(args.device),
        "bare PyTorch TD3-BC loop": bench_bare_td3bc(args.device),
        "SB3 TD3.train()": bench_sb3_td3(args.device),
        "TD4BC.learn_offline": bench_ours(TD4BC, args.device),
        "TD3BC.learn_offline": bench_ours(TD3BC, args.device),
    }
    if args.compile:
        runners["TD4BC.learn_offline (compiled)"] = bench_ours(TD4BC, args.device, compile_train=True)
    for run in runners.values():  # warm-up (and compilation)
        run(max(args.steps // 10, 20))
    rates = interleaved_rates(
        {name: (functools.partial(run, args.steps), args.steps) for name, run in runners.items()}, args.repeats
    )
    results = {name: statistics.median(r) for name, r in rates.items()}
    td3 = results["SB3 TD3.train()"]
    print(f"\ndevice={args.device} torch={th.__version__} threads={th.get_num_threads()} cpu={platform.processor()}")
    print(f"obs_dim={OBS_DIM} net={HIDDEN}-{HIDDEN} batch={BATCH} policy_delay={DELAY} steps={args.steps}")
    print(f"clock={args.clock}")
    print(f"| {'implementation':34s} | steps/s | vs its bare loop | vs SB3 TD3 |")
    print(f"|{'-' * 36}|---------|------------------|------------|")
    for name, rate in results.items():
        # TD4BC is measured against the bare TD4-BC loop, TD3BC and SB3's TD3 against the bare TD3-BC loop
        bare = results["bare PyTorch TD4-BC loop" if "TD4" in name else "bare PyTorch TD3-BC loop"]
        print(f"| {name:34s} | {rate:7.1f} | {rate / bare:15.2f}x | {rate / td3:9.2f}x |")
    out = Path(args.out) if args.out else _run_folder() / f"speed_{args.device}.json"
    return _write_record(out, args, argv, steps_per_s=results, steps_per_s_all_repeats=rates)


if __name__ == "__main__":
    main()
