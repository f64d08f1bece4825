"""Small datasets and environments shared by the algorithm tests."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pandas as pd
import torch as th
from gymnasium import spaces
from stable_baselines3.common.logger import configure


def random_discrete_data(n: int = 512, obs_dim: int = 4, n_actions: int = 3, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    terminals = rng.random(n) < 0.05
    return dict(
        observations=rng.normal(size=(n, obs_dim)).astype(np.float32),
        actions=rng.integers(0, n_actions, n).astype(np.int64),
        rewards=rng.normal(size=n).astype(np.float32),
        next_observations=rng.normal(size=(n, obs_dim)).astype(np.float32),
        terminals=terminals,
        timeouts=np.zeros(n, dtype=bool),
    )


def random_continuous_data(n: int = 512, obs_dim: int = 4, act_dim: int = 2, seed: int = 0) -> dict:
    data = random_discrete_data(n, obs_dim, 2, seed)
    rng = np.random.default_rng(seed + 1)
    data["actions"] = rng.uniform(-1, 1, (n, act_dim)).astype(np.float32)
    return data


def bandit_data(n: int = 3000, seed: int = 0) -> dict:
    """One-step episodes over 3 one-hot states and 3 actions; action 2 pays 1, the others 0.

    The behaviour policy picks action 0 most often (60 %), 1 25 %, the optimal action 2 only 15 %."""
    rng = np.random.default_rng(seed)
    states = rng.integers(0, 3, n)
    obs = np.eye(3, dtype=np.float32)[states]
    actions = rng.choice(3, size=n, p=[0.6, 0.25, 0.15]).astype(np.int64)
    return dict(
        observations=obs,
        actions=actions,
        rewards=(actions == 2).astype(np.float32),
        next_observations=obs.copy(),
        terminals=np.ones(n, dtype=bool),
    )


def chain_data(length: int = 5, repeats: int = 200) -> dict:
    """Deterministic chain s_0 -> ... -> s_{L-1} (terminal), action 0 moves right, reward 1 on the last step.

    With discount gamma the analytic value is Q(s_i, 0) = gamma ** (L - 1 - i)."""
    eye = np.eye(length, dtype=np.float32)
    obs, nxt, rew, term = [], [], [], []
    for i in range(length):
        obs.append(eye[i])
        nxt.append(eye[min(i + 1, length - 1)])
        rew.append(1.0 if i == length - 1 else 0.0)
        term.append(i == length - 1)
    reps = lambda x, dt: np.repeat(np.asarray(x, dtype=dt)[None], repeats, axis=0).reshape(  # noqa: E731
        (repeats * length,) + np.asarray(x[0]).shape
    )
    return dict(
        observations=reps(obs, np.float32),
        actions=np.zeros(repeats * length, dtype=np.int64),
        rewards=reps(rew, np.float32),
        next_observations=reps(nxt, np.float32),
        terminals=reps(term, bool),
        action_masks=None,
    )


def parity_mask(obs: np.ndarray) -> np.ndarray:
    """Feasibility used by :class:`MaskedEnv`: actions 0-1 when obs[0] >= 0, actions 2-3 otherwise.
    Works on one observation (obs_dim,) -> (4,) or a batch (B, obs_dim) -> (B, 4)."""
    obs = np.asarray(obs)
    positive = obs[..., 0] >= 0
    return np.stack([positive, positive, ~positive, ~positive], axis=-1)


class MaskedEnv(gym.Env):
    """A 2-D random-walk env with 4 actions, half of them infeasible at each state (see :func:`parity_mask`).
    It counts the infeasible actions it receives in ``infeasible_taken``."""

    def __init__(self, episode_length: int = 20) -> None:
        self.observation_space = spaces.Box(-5.0, 5.0, (2,), np.float32)
        self.action_space = spaces.Discrete(4)
        self.episode_length = episode_length
        self.infeasible_taken = 0
        self.steps_taken = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._t = 0
        self._obs = self.np_random.uniform(-1, 1, 2).astype(np.float32)
        return self._obs.copy(), {}

    def action_masks(self) -> np.ndarray:
        return parity_mask(self._obs)

    def step(self, action):
        action = int(action)
        feasible = bool(self.action_masks()[action])
        self.infeasible_taken += int(not feasible)
        self.steps_taken += 1
        self._t += 1
        step = np.array([[0.3, 0.0], [0.0, 0.3], [-0.3, 0.0], [0.0, -0.3]], dtype=np.float32)[action]
        noise = self.np_random.normal(0, 0.3, 2).astype(np.float32)
        self._obs = np.clip(self._obs + step + noise, -5, 5).astype(np.float32)
        reward = float(-np.abs(self._obs).sum())
        truncated = self._t >= self.episode_length
        return self._obs.copy(), reward, False, truncated, {"action_feasible": feasible}


def masked_env_data(n: int = 400, seed: int = 0) -> dict:
    """Transitions of :class:`MaskedEnv` under a random feasible policy, with ``action_masks``."""
    env = MaskedEnv()
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    rows = {k: [] for k in ("observations", "actions", "rewards", "next_observations", "terminals", "timeouts")}
    masks = []
    for _ in range(n):
        mask = env.action_masks()
        action = int(rng.choice(np.flatnonzero(mask)))
        nxt, r, term, trunc, _ = env.step(action)
        for key, value in zip(rows, (obs, action, r, nxt, term, trunc)):
            rows[key].append(value)
        masks.append(mask)
        obs = nxt
        if term or trunc:
            obs, _ = env.reset()
    data = {k: np.asarray(v) for k, v in rows.items()}
    data["observations"] = data["observations"].astype(np.float32)
    data["next_observations"] = data["next_observations"].astype(np.float32)
    data["rewards"] = data["rewards"].astype(np.float32)
    data["actions"] = data["actions"].astype(np.int64)
    data["action_masks"] = np.asarray(masks, dtype=bool)
    return data


def fix_critics(model, q1: float, q2: float) -> None:
    """Both critics of a TD3BC / TD4BC model (and their targets) constant: Q_1 = q1, Q_2 = q2 everywhere
    (zero last-layer weights, the value as bias)."""
    with th.no_grad():
        for nets in (model.critic.q_networks, model.critic_target.q_networks):
            for q, value in zip(nets, (q1, q2)):
                q[-1].weight.zero_()
                q[-1].bias.fill_(value)


def train_log(model, folder, steps: int):
    """Train ``steps`` offline steps logging every one to CSV in ``folder``; returns the log (pandas)."""
    model.set_logger(configure(str(folder), ["csv"]))
    model.learn_offline(steps, log_interval=steps)
    return pd.read_csv(Path(folder) / "progress.csv")
