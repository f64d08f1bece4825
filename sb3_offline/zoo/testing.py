"""Tiny datasets and configurations for smoke tests of the zoo integration (seconds, not hours).

``write_random_dataset`` rolls a uniformly random policy in a Gymnasium environment and saves the
transitions in the D4RL layout; ``write_tiny_config`` writes a one-entry rl-zoo3 YAML with small nets.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_offline.common.rollout import rollout


def write_random_dataset(
    path: str | Path,
    env_id: str = "LunarLander-v3",
    n: int = 2000,
    seed: int = 0,
    env_kwargs: dict[str, Any] | None = None,
) -> Path:
    """Save ``n`` transitions of a random policy as ``.npz`` (observations, actions, rewards,
    next_observations, terminals, timeouts); the last transition is a timeout unless terminal.

    An environment with ``action_masks()`` (HVACSupermarket-v0) gets uniformly random *feasible*
    actions, and the masks are saved as ``action_masks``.
    """
    env = gym.make(env_id, **(env_kwargs or {}))
    space = env.action_space

    def act(obs: np.ndarray, masks: np.ndarray | None) -> np.ndarray:
        return np.array([space.sample() if masks is None else space.sample(mask=masks[0].astype(np.int8))])

    steps = list(rollout(DummyVecEnv([lambda: env]), act, n, seed=seed))
    env.close()
    terminals = np.array([s.dones[0] and not s.truncated[0] for s in steps], dtype=bool)
    timeouts = np.array([s.dones[0] and s.truncated[0] for s in steps], dtype=bool)
    timeouts[-1] = not terminals[-1]  # the dataset ends with its last episode
    extra = {"action_masks": np.stack([s.masks[0] for s in steps])} if steps[0].masks is not None else {}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    discrete = isinstance(space, gym.spaces.Discrete)
    np.savez(
        path,
        observations=np.stack([s.observations[0] for s in steps]).astype(np.float32),
        actions=np.stack([s.actions[0] for s in steps]).astype(np.int64 if discrete else np.float32),
        rewards=np.array([s.rewards[0] for s in steps], dtype=np.float32),
        next_observations=np.stack([s.next_observations[0] for s in steps]),
        terminals=terminals,
        timeouts=timeouts,
        **extra,
    )
    return path


def write_tiny_config(
    path: str | Path, env_id: str, dataset: str | Path, n_timesteps: int = 200, **overrides: Any
) -> Path:
    """Write a YAML with one entry for ``env_id``: tiny nets (16-16), batch 32, ``dataset`` as given."""
    entry: dict[str, Any] = {
        "n_timesteps": n_timesteps,
        "policy": "MlpPolicy",
        "dataset": str(dataset),
        "batch_size": 32,
        "policy_kwargs": "dict(net_arch=[16, 16])",
    }
    entry.update(overrides)
    path = Path(path)
    path.write_text(yaml.safe_dump({env_id: entry}, sort_keys=False))
    return path
