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

from sb3_offline.common.masks import env_action_masks
from sb3_offline.datasets.core import ARRAY_KEYS

COLUMNS: tuple[str, ...] = ARRAY_KEYS[:6]  # every array but action_masks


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
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    masked = env_action_masks(env) is not None
    columns: dict[str, list[Any]] = {k: [] for k in COLUMNS}
    masks: list[np.ndarray] = []
    for i in range(n):
        if masked:
            mask = env_action_masks(env)
            masks.append(mask)
            action = env.action_space.sample(mask=mask.astype(np.int8))
        else:
            action = env.action_space.sample()
        next_obs, reward, terminated, truncated, _ = env.step(action)
        truncated = truncated or (i == n - 1 and not terminated)
        for key, value in zip(COLUMNS, (obs, action, reward, next_obs, terminated, truncated)):
            columns[key].append(value)
        obs = next_obs
        if terminated or truncated:
            obs, _ = env.reset()
    env.close()
    discrete = isinstance(env.action_space, gym.spaces.Discrete)
    extra = {"action_masks": np.asarray(masks, dtype=bool)} if masked else {}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(
        path,
        observations=np.asarray(columns["observations"], dtype=np.float32),
        actions=np.asarray(columns["actions"], dtype=np.int64 if discrete else np.float32),
        rewards=np.asarray(columns["rewards"], dtype=np.float32),
        next_observations=np.asarray(columns["next_observations"], dtype=np.float32),
        terminals=np.asarray(columns["terminals"], dtype=bool),
        timeouts=np.asarray(columns["timeouts"], dtype=bool),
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
