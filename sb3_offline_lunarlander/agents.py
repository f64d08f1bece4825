"""Behaviour agents of the LunarLander datasets (thesis §5.1.3): a double DQN and SB3's TD3, trained until the
mean return of their last 10 training episodes reaches the quality thresholds.

This is benchmark code, not library code: ``sb3_offline`` itself knows no environment; this package registers
its dataset ids through the ``sb3_offline.datasets`` entry point (``setup.cfg``).
"""

from __future__ import annotations

import json
import shutil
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

from sb3_offline.common.atomic import atomic_write, atomic_write_text
from sb3_offline.common.progress import ProgressLog

ENV_ID = "LunarLander-v3"
VARIANTS = ("discrete", "continuous")
#: thesis §5.1.3: mean return of the last 10 training episodes at which the agent is saved ("medium") and
#: at which training stops ("expert")
THRESHOLDS = {"medium": 100.0, "expert": 200.0}
WINDOW = 10
TRAIN_EPSILON = 0.1  # DDQN's exploration_final_eps (DDQN_HYPERPARAMS)
TRAIN_ACTION_NOISE = 0.1  # TD3's Gaussian action-noise std (RL-Zoo's LunarLanderContinuous TD3 noise_std)

#: RL-Zoo's ``hyperparams/dqn.yml`` LunarLander-v2 entry (exploration_final_eps 0.1, train_freq 4, ...)
DDQN_HYPERPARAMS: dict[str, Any] = {
    "learning_rate": 6.3e-4,
    "batch_size": 128,
    "buffer_size": 50_000,
    "learning_starts": 0,
    "gamma": 0.99,
    "target_update_interval": 250,
    "train_freq": 4,
    "gradient_steps": -1,
    "exploration_final_eps": TRAIN_EPSILON,
}
#: default env-step cap of behaviour-agent training (training stops earlier, at the expert threshold)
DEFAULT_MAX_TIMESTEPS = 1_500_000
#: env steps over which DDQN's epsilon falls linearly from 1 to TRAIN_EPSILON. RL-Zoo gives it as
#: ``exploration_fraction: 0.12`` of a fixed-length run; ours stop at a threshold and ``learn()`` only gets a
#: cap, so a fraction made the agent depend on the cap (the 2026-12-12 agent, cap 10^6, decayed over 120,000
#: steps; the 2026-12-14 rerun, cap 1.5 x 10^6, over 180,000: their first 50 episodes took 4,836 and 4,675
#: steps). Fixed in steps at 0.12 x DEFAULT_MAX_TIMESTEPS: the agents of the cached datasets, any cap.
DDQN_EXPLORATION_STEPS = 180_000
QUICK_EXPLORATION_STEPS = 120  # smoke tests: 0.12 x their 1,000-step cap
#: RL-Zoo's ``hyperparams/td3.yml`` LunarLanderContinuous-v2 entry, with a 256-256 net instead of 400-300
#: (400-300 ran at ~30 steps/s on the shared 2-core CPU; benchmarks/lunarlander/README.md)
TD3_HYPERPARAMS: dict[str, Any] = {
    "learning_rate": 1e-3,
    "buffer_size": 200_000,
    "learning_starts": 10_000,
    "gamma": 0.98,
    "train_freq": 1,
    "gradient_steps": 1,
    "batch_size": 128,
}
NET_ARCH = [256, 256]
QUICK_NET_ARCH = [64, 64]  # smoke tests
QUICK_LEARNING_STARTS = 100  # smoke tests: learn within their ~1000 steps

#: the behaviour-agent file (``lunarlander-<variant>-<quality>.pt``): the acting network's weights, read with
#: ``torch.load(weights_only=True)`` (no pickled code), and what is needed to rebuild the agent around them
AGENT_FORMAT = "sb3_offline_lunarlander.behaviour_agent"
AGENT_VERSION = 1
AGENT_SUFFIX = ".pt"
#: the behaviour agents of the published datasets (seed 0, full size), shipped with the package so that a bare
#: machine collects the datasets (minutes) instead of training the agents again (~25 min continuous, ~45 min
#: discrete on the 2-core CPU). Training is deterministic for a seed: a restarted generation of 2026-12-23 repeated
#: the killed one's training log line for line (DDQN to episode 950, TD3 to 150), and ``--retrain`` gives them again
SHIPPED_AGENTS = Path(__file__).with_name("behaviour_agents")
SHIPPED_SEED = 0


class DDQN(DQN):
    """DQN with the double-Q target ``y = r + gamma (1 - d) Q_target(s', argmax_a Q_online(s', a))``."""

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        """SB3's DQN update with the double-Q target.

        :param gradient_steps: updates to do
        :param batch_size: transitions per update
        """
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
        """The saved agent of ``quality``.

        :param quality: a key of the thresholds
        """
        return self.save_dir / f"{self.prefix}-{quality}{AGENT_SUFFIX}"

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
                save_agent(self.model, self.path(quality))
                self.reached[quality] = {
                    "timesteps": int(self.num_timesteps),
                    "episodes": len(self.returns),
                    "mean_last_10": mean,
                    "seconds": time.time() - self.t0,
                }
                if self.verbose:
                    print(f"[{self.prefix}] {quality}: mean {mean:.1f} at {self.num_timesteps} steps", flush=True)
        return len(self.reached) < len(self.thresholds)


def make_agent(
    variant: str,
    env: Any,
    seed: int,
    quick: bool = False,
    total_timesteps: int = DEFAULT_MAX_TIMESTEPS,
    net_arch: list[int] | None = None,
) -> BaseAlgorithm:
    """Behaviour agent with RL-Zoo LunarLander hyperparameters (tiny networks in ``quick`` mode).

    :param variant: "discrete" (DDQN) or "continuous" (TD3)
    :param env: the training env
    :param seed: the agent's seed
    :param quick: tiny networks, learning from step 100 (smoke tests)
    :param total_timesteps: the ``total_timesteps`` its ``learn()`` will get: DDQN's epsilon decays over a
        fixed number of env steps (:data:`DDQN_EXPLORATION_STEPS`), whatever this cap
    :param net_arch: hidden layers instead of the default of ``quick`` (a saved agent's, :func:`load_agent`)
    """
    if total_timesteps <= 0:
        raise ValueError(f"total_timesteps must be > 0, got {total_timesteps}")
    if net_arch is None:
        net_arch = QUICK_NET_ARCH if quick else NET_ARCH
    policy_kwargs = {"net_arch": list(net_arch)}
    if variant == "discrete":
        decay = QUICK_EXPLORATION_STEPS if quick else DDQN_EXPLORATION_STEPS
        kwargs = dict(
            DDQN_HYPERPARAMS,
            learning_starts=QUICK_LEARNING_STARTS if quick else 0,
            exploration_fraction=decay / total_timesteps,  # SB3 counts it as a share of learn()'s total
        )
        return DDQN("MlpPolicy", env, policy_kwargs=policy_kwargs, seed=seed, verbose=0, **kwargs)
    if variant == "continuous":
        n_act = env.action_space.shape[0]
        noise = NormalActionNoise(np.zeros(n_act), TRAIN_ACTION_NOISE * np.ones(n_act))
        kwargs = dict(TD3_HYPERPARAMS, learning_starts=QUICK_LEARNING_STARTS if quick else 10_000)
        return TD3("MlpPolicy", env, action_noise=noise, policy_kwargs=policy_kwargs, seed=seed, verbose=0, **kwargs)
    raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")


def env_kwargs(variant: str) -> dict[str, Any]:
    """``gym.make`` arguments of ``variant``.

    :param variant: "discrete" or "continuous"
    """
    # SB3's make_vec_env defaults to render_mode="rgb_array"; LunarLander then spawns exhaust particles
    # that only render() ages and removes, so long episodes get slower and slower. No rendering here.
    return {"continuous": variant == "continuous", "render_mode": None}


def agent_path(agent_dir: str | Path, variant: str, quality: str) -> Path:
    """``<agent_dir>/lunarlander-<variant>-<quality>.pt`` (:func:`save_agent`'s format).

    :param agent_dir: the agents' folder
    :param variant: "discrete" or "continuous"
    :param quality: "medium" or "expert"
    """
    return Path(agent_dir) / f"lunarlander-{variant}-{quality}{AGENT_SUFFIX}"


def _variant_of(model: BaseAlgorithm) -> str:
    if isinstance(model, DDQN):
        return "discrete"
    if isinstance(model, TD3):
        return "continuous"
    raise TypeError(f"a behaviour agent is a DDQN or a TD3, got {type(model).__name__}")


def _acting_networks(model: BaseAlgorithm) -> tuple[th.nn.Module, th.nn.Module]:
    """``(online, target)`` copies of the network that chooses the actions: DDQN's Q-network, TD3's actor."""
    if isinstance(model, DDQN):
        return model.policy.q_net, model.policy.q_net_target
    return model.policy.actor, model.policy.actor_target


def save_agent(model: BaseAlgorithm, path: str | Path) -> None:
    """Write a behaviour agent's acting network (DDQN's Q-network, TD3's actor) and hidden layers to ``path``,
    atomically. Enough to collect with it (:func:`load_agent`); not to continue its training.

    :param model: a :class:`DDQN` or SB3 ``TD3`` made by :func:`make_agent`
    :param path: the ``.pt`` file
    """
    variant = _variant_of(model)
    online, _ = _acting_networks(model)
    state = {
        "format": AGENT_FORMAT,
        "version": AGENT_VERSION,
        "variant": variant,
        "net_arch": [int(n) for n in model.policy_kwargs["net_arch"]],
        "num_timesteps": int(model.num_timesteps),
        "weights": {name: t.detach().cpu().clone() for name, t in online.state_dict().items()},
    }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path) as tmp:
        th.save(state, tmp)


def load_agent(path: str | Path, variant: str) -> BaseAlgorithm:
    """The behaviour agent saved by :func:`save_agent`, rebuilt by :func:`make_agent` (on the CPU) around its
    weights; ``predict(obs, deterministic=True)`` acts as the saved agent did greedily.

    :param path: the ``.pt`` file
    :param variant: "discrete" or "continuous": the agent the caller expects
    :raises FileNotFoundError: no file at ``path``
    :raises ValueError: a file that is not a behaviour agent of ``variant`` (torn, another format or version,
        other variant, weights that do not fit the network), naming the file and what is wrong
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no behaviour agent at {path}")
    try:
        state = th.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # a torn or foreign file: torch raises several types
        raise ValueError(f"{path}: not a readable behaviour-agent file ({type(exc).__name__}: {exc})") from exc
    if not isinstance(state, dict) or state.get("format") != AGENT_FORMAT:
        got = state.get("format") if isinstance(state, dict) else type(state).__name__
        raise ValueError(f"{path}: format {got!r}, expected {AGENT_FORMAT!r}")
    if state.get("version") != AGENT_VERSION:
        raise ValueError(f"{path}: version {state.get('version')!r}, expected {AGENT_VERSION}")
    if state.get("variant") != variant:
        raise ValueError(f"{path}: a {state.get('variant')!r} agent, expected {variant!r}")
    arch = state.get("net_arch")
    if not isinstance(arch, list) or not arch or not all(isinstance(n, int) and n > 0 for n in arch):
        raise ValueError(f"{path}: net_arch {arch!r}, expected a list of positive layer widths")
    env = make_vec_env(ENV_ID, n_envs=1, seed=0, env_kwargs=env_kwargs(variant))
    try:
        model = make_agent(variant, env, seed=0, net_arch=arch)
    finally:
        env.close()
    for net in _acting_networks(model):
        try:
            net.load_state_dict(state.get("weights", {}))
        except (RuntimeError, TypeError, AttributeError) as exc:
            raise ValueError(f"{path}: weights do not fit a {variant} agent with net_arch {arch}: {exc}") from exc
    model.num_timesteps = int(state.get("num_timesteps", 0))
    model.policy.set_training_mode(False)
    return model


def training_record_path(agent_dir: str | Path, variant: str) -> Path:
    """``<agent_dir>/lunarlander-<variant>-training.json``: how the agents were trained (steps and time to each
    threshold, seed)."""
    return Path(agent_dir) / f"lunarlander-{variant}-training.json"


def ship_agents(variant: str, agent_dir: str | Path) -> list[Path]:
    """Copy the medium and expert agents of ``variant`` and their training record from a generation's
    ``agent_dir`` into :data:`SHIPPED_AGENTS` (``make_datasets.py --ship``); returns the files written.

    :param variant: "discrete" or "continuous"
    :param agent_dir: the agents' folder of a full-size generation with :data:`SHIPPED_SEED`
    :raises ValueError: when the record is of another seed or of a quick (tiny) training
    """
    agent_dir = Path(agent_dir)
    record = json.loads(training_record_path(agent_dir, variant).read_text())
    if record.get("seed") != SHIPPED_SEED:
        raise ValueError(f"{agent_dir}: agents of seed {record.get('seed')}; only seed {SHIPPED_SEED} is shipped")
    written = []
    for quality in ("medium", "expert"):
        source = agent_path(agent_dir, variant, quality)
        if load_agent(source, variant).policy_kwargs["net_arch"] != NET_ARCH:
            raise ValueError(f"{source}: not a full-size agent (net_arch {NET_ARCH} expected)")
        target = agent_path(SHIPPED_AGENTS, variant, quality)
        with atomic_write(target) as tmp:
            shutil.copyfile(source, tmp)
        written.append(target)
    for quality in ("medium", "expert"):  # the generating machine's paths mean nothing elsewhere
        record[quality]["path"] = agent_path(SHIPPED_AGENTS, variant, quality).name
    target = training_record_path(SHIPPED_AGENTS, variant)
    atomic_write_text(target, json.dumps(record, indent=2))
    return [*written, target]


def install_shipped_agents(variant: str, agent_dir: str | Path, seed: int) -> bool:
    """Copy the shipped medium and expert agents of ``variant`` (:data:`SHIPPED_AGENTS`) and their training
    record into ``agent_dir`` when they were trained with ``seed``; False (nothing copied) otherwise.

    :param variant: "discrete" or "continuous"
    :param agent_dir: the agents' folder of a generation
    :param seed: the generation's agent-training seed
    """
    record = training_record_path(SHIPPED_AGENTS, variant)
    files = [agent_path(SHIPPED_AGENTS, variant, q) for q in ("medium", "expert")]
    if seed != SHIPPED_SEED or not record.is_file() or not all(f.is_file() for f in files):
        return False
    agent_dir = Path(agent_dir)
    agent_dir.mkdir(parents=True, exist_ok=True)
    for f in files:
        with atomic_write(agent_dir / f.name) as tmp:
            shutil.copyfile(f, tmp)
    shipped = json.loads(record.read_text())
    shipped["source"] = f"shipped with sb3_offline_lunarlander ({SHIPPED_AGENTS.name}/), not retrained"
    atomic_write_text(training_record_path(agent_dir, variant), json.dumps(shipped, indent=2))
    return True


def train_behaviour_agents(
    variant: str,
    agent_dir: str | Path,
    seed: int = 0,
    max_timesteps: int = DEFAULT_MAX_TIMESTEPS,
    quick: bool = False,
    verbose: int = 1,
    max_train_seconds: float | None = None,
) -> dict[str, Any]:
    """Train until the medium and expert thresholds are reached, saving
    ``<agent_dir>/lunarlander-<variant>-{medium,expert}.zip``.

    If ``max_timesteps`` or ``max_train_seconds`` (wall clock) runs out first, the missing qualities are saved
    from the final agent and flagged ``"reached": False`` in the returned record.

    :param variant: "discrete" or "continuous"
    :param agent_dir: where the agents are saved
    :param seed: env and agent seed
    :param max_timesteps: env-step budget
    :param quick: tiny networks (smoke tests)
    :param verbose: print a line every 50 episodes and at each threshold
    :param max_train_seconds: wall-clock budget
    """
    agent_dir = Path(agent_dir)
    agent_dir.mkdir(parents=True, exist_ok=True)
    prefix = f"lunarlander-{variant}"
    env = make_vec_env(ENV_ID, n_envs=1, seed=seed, env_kwargs=env_kwargs(variant))
    model = make_agent(variant, env, seed, quick=quick, total_timesteps=max_timesteps)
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
            save_agent(model, cb.path(quality))
            last = float(np.mean(cb.returns[-WINDOW:])) if cb.returns else float("nan")
            record[quality] = {
                "reached": False,
                "timesteps": int(model.num_timesteps),
                "mean_last_10": last,
                "path": str(cb.path(quality)),
            }
    env.close()
    return record
