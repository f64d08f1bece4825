"""D4RL-style random / medium / expert datasets for ``LunarLander-v3`` (thesis §5.1.3, Tables 5.4-5.5).

Behaviour agents: a double DQN (:class:`DDQN`, discrete) or SB3's TD3 (continuous) trained until the
mean return of its last 10 training episodes reaches >= 100 ("medium": saved, training continues) and
then >= 200 ("expert": saved, training stops). Each dataset is then collected with the agent frozen
and acting as it did when it reached the threshold, i.e. with its training-time exploration
(epsilon-greedy with epsilon 0.1 for DDQN, Gaussian action noise 0.1 for TD3), because the thresholds
are measured on those exploring training episodes; ``epsilon=0`` collects greedily instead.
"random" uses uniform random actions.
Reference scores for the D4RL normalisation: random = mean return of the random dataset's episodes,
expert = mean return of the expert dataset's episodes.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3 import DQN, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.noise import NormalActionNoise

from sb3_offline.common.atomic import atomic_write_text
from sb3_offline.common.progress import ProgressLog
from sb3_offline.datasets.cache import write_checksum
from sb3_offline.datasets.collect import collect_dataset
from sb3_offline.datasets.core import OfflineDataset, d4rl_score
from sb3_offline.datasets.registry import Generator, register_dataset

ENV_ID = "LunarLander-v3"
VARIANTS = ("discrete", "continuous")
QUALITIES = ("random", "medium", "expert")
THRESHOLDS = {"medium": 100.0, "expert": 200.0}
WINDOW = 10
DEFAULT_N_TRANSITIONS = 1_000_000
TRAIN_EPSILON = 0.1  # DDQN's exploration_final_eps
TRAIN_ACTION_NOISE = 0.1  # TD3's Gaussian action-noise std


class DDQN(DQN):
    """DQN with the double-Q target ``y = r + gamma (1 - d) Q_target(s', argmax_a Q_online(s', a))``."""

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        losses = []
        for _ in range(gradient_steps):
            batch = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            discounts = batch.discounts if batch.discounts is not None else self.gamma
            with th.no_grad():
                best = self.q_net(batch.next_observations).argmax(dim=1, keepdim=True)
                next_q = th.gather(self.q_net_target(batch.next_observations), dim=1, index=best)
                target = batch.rewards + (1 - batch.dones) * discounts * next_q
            current = th.gather(self.q_net(batch.observations), dim=1, index=batch.actions.long())
            loss = F.smooth_l1_loss(current, target)
            losses.append(loss.item())
            self.policy.optimizer.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
            self.policy.optimizer.step()
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", float(np.mean(losses)))


class QualityCheckpoint(BaseCallback):
    """Saves the agent when the mean of its last ``window`` training-episode returns first reaches each
    threshold (``{"medium": 100, "expert": 200}``) and stops training after the last one."""

    def __init__(
        self,
        thresholds: dict[str, float],
        save_dir: str | Path,
        prefix: str,
        window: int = WINDOW,
        max_seconds: float | None = None,
        total_timesteps: int | None = None,
    ):
        """
        :param thresholds: quality -> mean return to reach
        :param save_dir: where the agents are saved
        :param prefix: file name prefix (``lunarlander-<variant>``)
        :param window: episodes averaged
        :param max_seconds: wall-clock training limit
        :param total_timesteps: the step budget (for the progress lines' percentage and ETA)
        """
        super().__init__()
        self.total_timesteps = total_timesteps
        self.progress: ProgressLog | None = None
        self._logged_steps = 0
        self.max_seconds = max_seconds
        self.timed_out = False
        self.thresholds = dict(sorted(thresholds.items(), key=lambda kv: kv[1]))
        self.save_dir = Path(save_dir)
        self.prefix = prefix
        self.window = window
        self.returns: list[float] = []
        self.reached: dict[str, dict[str, float]] = {}
        self.t0 = time.time()

    def path(self, quality: str) -> Path:
        return self.save_dir / f"{self.prefix}-{quality}.zip"

    def _on_training_start(self) -> None:
        self.progress = ProgressLog(
            self.total_timesteps, f"training the {self.prefix} behaviour agent (until expert level)", unit="steps"
        )

    def _on_training_end(self) -> None:
        if self.progress is not None:
            self.progress.close()

    def _on_step(self) -> bool:
        if self.progress is not None:
            self.progress.update(self.num_timesteps - self._logged_steps)
            self._logged_steps = self.num_timesteps
        for info in self.locals.get("infos", []):
            if "episode" in info:
                self.returns.append(float(info["episode"]["r"]))
                if self.verbose and len(self.returns) % 50 == 0:
                    el = time.time() - self.t0
                    print(
                        f"[{self.prefix}] ep {len(self.returns)} steps {self.num_timesteps} "
                        f"mean10 {np.mean(self.returns[-self.window :]):.1f} "
                        f"({self.num_timesteps / max(el, 1e-9):.0f} steps/s, {el:.0f} s)",
                        flush=True,
                    )
        if self.max_seconds is not None and time.time() - self.t0 > self.max_seconds:
            self.timed_out = True
            return False
        if len(self.returns) < self.window:
            return True
        mean = float(np.mean(self.returns[-self.window :]))
        for quality, thr in self.thresholds.items():
            if quality not in self.reached and mean >= thr:
                self.model.save(self.path(quality))
                self.reached[quality] = {
                    "timesteps": int(self.num_timesteps),
                    "episodes": len(self.returns),
                    "mean_last_10": mean,
                    "seconds": time.time() - self.t0,
                }
                if self.verbose:
                    print(
                        f"[{self.prefix}] {quality}: mean {mean:.1f} at {self.num_timesteps} steps",
                        flush=True,
                    )
        return len(self.reached) < len(self.thresholds)


def make_agent(variant: str, env: Any, seed: int, quick: bool = False) -> BaseAlgorithm:
    """Behaviour agent with RL-Zoo LunarLander hyperparameters (tiny networks in ``quick`` mode)."""
    if variant == "discrete":
        return DDQN(
            "MlpPolicy",
            env,
            learning_rate=6.3e-4,
            batch_size=128,
            buffer_size=50_000,
            learning_starts=0 if not quick else 100,
            gamma=0.99,
            target_update_interval=250,
            train_freq=4,
            gradient_steps=-1,
            exploration_fraction=0.12,
            exploration_final_eps=TRAIN_EPSILON,
            policy_kwargs={"net_arch": [64, 64] if quick else [256, 256]},
            seed=seed,
            verbose=0,
        )
    if variant == "continuous":
        n_act = env.action_space.shape[0]
        return TD3(
            "MlpPolicy",
            env,
            learning_rate=1e-3,
            buffer_size=200_000,
            learning_starts=10_000 if not quick else 100,
            gamma=0.98,
            train_freq=1,
            gradient_steps=1,
            action_noise=NormalActionNoise(np.zeros(n_act), TRAIN_ACTION_NOISE * np.ones(n_act)),
            batch_size=128,
            policy_kwargs={"net_arch": [64, 64] if quick else [256, 256]},
            seed=seed,
            verbose=0,
        )
    raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")


def _env_kwargs(variant: str) -> dict[str, Any]:
    # SB3's make_vec_env defaults to render_mode="rgb_array"; LunarLander then spawns exhaust particles
    # that only render() ages and removes, so long episodes get slower and slower. No rendering here.
    return {"continuous": variant == "continuous", "render_mode": None}


def _algo(variant: str) -> type[BaseAlgorithm]:
    return DDQN if variant == "discrete" else TD3


def dataset_id(variant: str, quality: str) -> str:
    """Registry id, e.g. ``lunarlander-discrete-medium-v0``."""
    return f"lunarlander-{variant}-{quality}-v0"


def train_behaviour_agents(
    variant: str,
    agent_dir: str | Path,
    seed: int = 0,
    max_timesteps: int = 1_500_000,
    quick: bool = False,
    verbose: int = 1,
    max_train_seconds: float | None = None,
) -> dict[str, Any]:
    """Train until the medium and expert thresholds are reached, saving
    ``<agent_dir>/lunarlander-<variant>-{medium,expert}.zip``.

    If ``max_timesteps`` or ``max_train_seconds`` (wall clock) runs out first, the missing qualities
    are saved from the final agent and
    flagged ``"reached": False`` in the returned record.
    """
    agent_dir = Path(agent_dir)
    agent_dir.mkdir(parents=True, exist_ok=True)
    prefix = f"lunarlander-{variant}"
    env = make_vec_env(ENV_ID, n_envs=1, seed=seed, env_kwargs=_env_kwargs(variant))
    model = make_agent(variant, env, seed, quick=quick)
    cb = QualityCheckpoint(THRESHOLDS, agent_dir, prefix, max_seconds=max_train_seconds, total_timesteps=max_timesteps)
    cb.verbose = verbose
    t0 = time.time()
    model.learn(total_timesteps=max_timesteps, callback=cb, progress_bar=False)
    record: dict[str, Any] = {
        "train_seconds": time.time() - t0,
        "train_timesteps": int(model.num_timesteps),
        "stopped_by_time_limit": cb.timed_out,
        "max_timesteps": int(max_timesteps),
        "max_train_seconds": max_train_seconds,
    }
    for quality in ("medium", "expert"):
        if quality in cb.reached:
            record[quality] = {"reached": True, **cb.reached[quality], "path": str(cb.path(quality))}
        else:
            model.save(cb.path(quality))
            last = float(np.mean(cb.returns[-WINDOW:])) if cb.returns else float("nan")
            record[quality] = {
                "reached": False,
                "timesteps": int(model.num_timesteps),
                "mean_last_10": last,
                "path": str(cb.path(quality)),
            }
    env.close()
    return record


def make_datasets(
    variant: str,
    out_dir: str | Path,
    n_transitions: int = DEFAULT_N_TRANSITIONS,
    seed: int = 0,
    quick: bool = False,
    epsilon: float | None = None,
    n_envs: int = 16,
    max_timesteps: int = 1_500_000,
    progress_bar: bool = True,
    verbose: int = 1,
    retrain: bool = False,
    max_train_seconds: float | None = None,
) -> dict[str, OfflineDataset]:
    """Train (or reuse) the behaviour agents and write ``<out_dir>/lunarlander-<variant>-<quality>-v0.npz``.

    ``quick`` shrinks everything for smoke tests (a few thousand training steps; thresholds are then
    usually not reached and the metadata says so). Returns the three datasets by quality, each with
    metadata ``behavior_score``, ``ref_min_score`` (random), ``ref_max_score`` (expert), ``d4rl_score``,
    and the agent's training record. A ``<variant>-summary.json`` with timings is written too.
    ``epsilon``: exploration while collecting medium/expert (epsilon-greedy for discrete, Gaussian
    action-noise std for continuous); None = the agent's training-time exploration (0.1), 0 = greedy.
    ``n_envs`` parallel envs collect (each env's transitions are stored contiguously).
    """
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    threads = th.get_num_threads()
    if quick:  # tiny networks: extra threads only add overhead
        th.set_num_threads(1)
    try:
        return _make_datasets(
            variant,
            out_dir,
            n_transitions,
            seed,
            quick,
            epsilon,
            n_envs,
            max_timesteps,
            progress_bar,
            verbose,
            retrain,
            max_train_seconds,
        )
    finally:
        th.set_num_threads(threads)


def _make_datasets(
    variant: str,
    out_dir: str | Path,
    n_transitions: int,
    seed: int,
    quick: bool,
    epsilon: float | None,
    n_envs: int,
    max_timesteps: int,
    progress_bar: bool,
    verbose: int,
    retrain: bool,
    max_train_seconds: float | None,
) -> dict[str, OfflineDataset]:
    out_dir = Path(out_dir)
    agent_dir = out_dir / "agents"
    t_start = time.time()
    if quick:
        max_timesteps = min(max_timesteps, 1000)
    prefix = f"lunarlander-{variant}"
    record_path = agent_dir / f"{prefix}-training.json"
    have_agents = all((agent_dir / f"{prefix}-{q}.zip").exists() for q in ("medium", "expert"))
    if have_agents and record_path.exists() and not retrain:
        record = json.loads(record_path.read_text())
    else:
        record = train_behaviour_agents(
            variant,
            agent_dir,
            seed,
            max_timesteps,
            quick=quick,
            verbose=verbose,
            max_train_seconds=max_train_seconds,
        )
        record["seed"] = seed
        record_path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(record_path, json.dumps(record, indent=2))
    t_trained = time.time()

    env_kwargs = _env_kwargs(variant)
    datasets: dict[str, OfflineDataset] = {}
    timings: dict[str, float] = {}
    for i, quality in enumerate(QUALITIES):
        t0 = time.time()
        venv = make_vec_env(ENV_ID, n_envs=n_envs, seed=seed + 1000 * (i + 1), env_kwargs=env_kwargs)
        if quality == "random":
            policy: Any = "random"
        else:
            policy = _algo(variant).load(agent_dir / f"{prefix}-{quality}.zip", device="cpu")
        meta = {
            "env_id": ENV_ID,
            "env_kwargs": env_kwargs,
            "dataset_id": dataset_id(variant, quality),
            "quality": quality,
            "behavior_policy": "uniform random"
            if quality == "random"
            else f"{'DDQN' if variant == 'discrete' else 'TD3'} trained until mean return of last {WINDOW} "
            f"episodes >= {THRESHOLDS[quality]:g}",
            "quick": bool(quick),
        }
        if quality != "random":
            meta["training"] = record[quality]
        if quality == "random":
            eps, noise = 0.0, 0.0
        elif epsilon is None:  # the agent's own training-time exploration
            eps, noise = (TRAIN_EPSILON, 0.0) if variant == "discrete" else (0.0, TRAIN_ACTION_NOISE)
        else:
            eps, noise = (epsilon, 0.0) if variant == "discrete" else (0.0, epsilon)
        ds = collect_dataset(
            venv,
            policy,
            n_transitions,
            epsilon=eps,
            action_noise=noise,
            seed=seed + 1000 * (i + 1),
            deterministic=True,
            progress_bar=progress_bar,
            metadata=meta,
        )
        venv.close()
        datasets[quality] = ds
        timings[quality] = time.time() - t0

    ref_min = datasets["random"].metadata["behavior_score"]
    ref_max = datasets["expert"].metadata["behavior_score"]
    out_dir.mkdir(parents=True, exist_ok=True)
    summary: dict[str, Any] = {
        "variant": variant,
        "n_transitions": n_transitions,
        "seed": seed,
        "quick": quick,
        "epsilon": epsilon,
        "training": record,
        "datasets": {},
    }
    for quality, ds in datasets.items():
        ds.metadata["ref_min_score"] = float(ref_min)
        ds.metadata["ref_max_score"] = float(ref_max)
        ds.metadata["d4rl_score"] = float(d4rl_score(ds.metadata["behavior_score"], ref_min, ref_max))
        path = out_dir / f"{dataset_id(variant, quality)}.npz"
        ds.save(path)
        write_checksum(path)
        summary["datasets"][quality] = {
            "path": str(path),
            "size": len(ds),
            "episodes": int(ds.n_episodes),
            "behavior_score": ds.metadata["behavior_score"],
            "behavior_score_std": ds.metadata["behavior_score_std"],
            "completed_episodes": ds.metadata["behavior_episodes"],
            "d4rl_score": ds.metadata["d4rl_score"],
            "collect_seconds": timings[quality],
            "collect_epsilon": ds.metadata["epsilon"],
            "collect_action_noise": ds.metadata["action_noise"],
        }
    summary["seconds"] = {
        "training": t_trained - t_start,
        "total": time.time() - t_start,
        "training_recorded": record.get("train_seconds"),
    }
    atomic_write_text(out_dir / f"lunarlander-{variant}-summary.json", json.dumps(summary, indent=2))
    return datasets


#: environment variable overriding the transitions per dataset of a registry generation (smoke tests)
N_ENV = "SB3_OFFLINE_LUNAR_N"
#: transitions per dataset of the quick (smoke-test) versions
QUICK_N_TRANSITIONS = 2_000


def registry_generator(variant: str) -> Generator:
    """``generator(cache_dir, quick)`` writing the three datasets of ``variant`` (one registry group).

    :param variant: "discrete" or "continuous"
    """

    def gen(directory: Path, quick: bool) -> None:
        n = int(os.environ.get(N_ENV, 0)) or (QUICK_N_TRANSITIONS if quick else DEFAULT_N_TRANSITIONS)
        verbose = 0 if quick else 1
        make_datasets(variant, directory, n_transitions=n, quick=quick, progress_bar=not quick, verbose=verbose)

    return gen


def register() -> None:
    """Register the ``lunarlander-<variant>-<quality>-v0`` ids (the ``sb3_offline.datasets`` entry point
    ``lunarlander`` of ``setup.cfg``); calling it again is harmless."""
    for variant in VARIANTS:
        for quality in QUALITIES:
            register_dataset(
                dataset_id(variant, quality),
                registry_generator(variant),
                f"{ENV_ID} ({variant}) {quality} dataset, thesis §5.1.3",
                overwrite=True,
                group=f"lunarlander-{variant}",
            )
