"""Batched evaluation: K policies in lockstep on K x n_eval_episodes environments.

Run ``k``'s episode ``j`` is played on environment ``k * n + j``, reset with seed ``seed + j`` at every
evaluation: all runs face the same ``n`` start states (common random numbers, so differences between runs
are not start-state noise), and an evaluation does not depend on earlier ones (checkpoints resume exactly).
Each environment step is one batched forward pass of all active actors.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_offline.common.masks import apply_mask, env_action_masks, masks_from_fn
from sb3_offline.common.offline_algorithm import OfflineAlgorithm
from sb3_offline.datasets import d4rl_score

EnvSource = str | Callable[[], gym.Env] | Sequence[gym.Env] | DummyVecEnv


def make_envs(eval_env: EnvSource, n: int) -> list[gym.Env]:
    """``n`` environments from an env id, a factory (called ``n`` times), or a list / ``DummyVecEnv`` of exactly
    ``n`` environments."""
    if isinstance(eval_env, str):
        return [gym.make(eval_env) for _ in range(n)]
    if isinstance(eval_env, DummyVecEnv):
        envs = list(eval_env.envs)
    elif isinstance(eval_env, list | tuple):
        envs = list(eval_env)
    elif isinstance(eval_env, gym.Env) or not callable(eval_env):
        raise TypeError(
            "eval_env must be an env id, a function returning a new env, or a list/DummyVecEnv of "
            f"K * n_eval_episodes = {n} envs; got {type(eval_env).__name__} (one env cannot play K x n episodes "
            "in lockstep)"
        )
    else:
        envs = [eval_env() for _ in range(n)]
    if len(envs) != n:
        raise ValueError(f"eval_env holds {len(envs)} envs; K * n_eval_episodes = {n} are needed")
    return envs


def policy_actions(
    model: OfflineAlgorithm, outputs: th.Tensor, masks: np.ndarray | th.Tensor | None = None
) -> np.ndarray:
    """Deterministic env actions from the stacked actors' outputs, as ``model.predict(deterministic=True)``
    would give them.

    :param model: any member (gives the algorithm and the action space)
    :param outputs: logits (K, N, n) for TD4-BC, scaled actions (K, N, act_dim) for TD3-BC
    :param masks: feasible actions (K, N, n) or None (TD4-BC)
    :return: actions (K, N) int64, or (K, N, act_dim) in the env's bounds
    """
    if isinstance(model.action_space, spaces.Discrete):
        mask = None
        if masks is not None:
            mask = th.as_tensor(np.array(masks, dtype=bool), device=outputs.device).reshape(outputs.shape)
        return apply_mask(outputs, mask).argmax(dim=2).cpu().numpy()
    return model.policy.unscale_action(outputs.cpu().numpy())


class BatchedEvaluator:
    """Plays ``n_eval_episodes`` deterministic episodes of every active run at once.

    :param eval_env: see :func:`make_envs`
    :param n_runs: K
    :param n_eval_episodes: episodes per run
    :param model: a member (for the action space and ``action_mask_fn``)
    :param seed: episode ``j`` starts from ``reset(seed=seed + j)``
    :param reference: ``(ref_min_score, ref_max_score)`` of the dataset for the D4RL score, or None
    """

    def __init__(
        self,
        eval_env: EnvSource,
        n_runs: int,
        n_eval_episodes: int,
        model: OfflineAlgorithm,
        seed: int = 0,
        reference: tuple[float, float] | None = None,
    ) -> None:
        if n_eval_episodes < 1:
            raise ValueError(f"n_eval_episodes must be >= 1, got {n_eval_episodes}")
        self.n = int(n_eval_episodes)
        self.envs = make_envs(eval_env, n_runs * self.n)
        self.model = model
        self.seed = int(seed)
        self.reference = reference
        self.discrete = isinstance(model.action_space, spaces.Discrete)
        if not isinstance(model.observation_space, spaces.Box):
            raise ValueError(f"batched evaluation needs Box observations, got {model.observation_space}")
        obs_space = self.envs[0].observation_space
        if spaces.flatdim(obs_space) != spaces.flatdim(model.observation_space):
            raise ValueError(f"eval_env observations {obs_space} do not match the dataset's {model.observation_space}")

    def _masks(self, envs: list[gym.Env], obs: np.ndarray, done: np.ndarray) -> np.ndarray | None:
        """Masks (N, n) of the current observations: ``action_mask_fn``'s, else the envs' own (all True for an
        env whose episode is over); None for continuous actions or when nothing tells them."""
        if not self.discrete:
            return None
        n_actions = int(self.model.action_space.n)
        if self.model.action_mask_fn is not None:
            return masks_from_fn(self.model.action_mask_fn, obs.reshape(len(obs), -1), n_actions)
        asked = [None if d else env_action_masks(env) for env, d in zip(envs, done)]
        if any(m is None for m, d in zip(asked, done) if not d):
            return None
        return np.stack([np.ones(n_actions, bool) if m is None else m for m in asked])

    def evaluate(self, actor: Callable[[th.Tensor], th.Tensor], runs: Sequence[int]) -> dict[int, dict[str, Any]]:
        """Episodes of runs ``runs`` (in the actor's member order).

        :param actor: raw observations (K, N, obs_dim) -> actor outputs (see :func:`policy_actions`)
        :return: ``{run: {"returns": (n,), "lengths": (n,), "mean_return", "std_return"[, "d4rl_score"]}}``
        """
        envs = [self.envs[k * self.n + j] for k in runs for j in range(self.n)]
        obs = np.stack([env.reset(seed=self.seed + i % self.n)[0] for i, env in enumerate(envs)])
        done = np.zeros(len(envs), dtype=bool)
        returns = np.zeros(len(envs))
        lengths = np.zeros(len(envs), dtype=np.int64)
        device = self.model.device
        while not done.all():
            x = th.as_tensor(np.asarray(obs, dtype=np.float32), device=device).reshape(len(runs), self.n, -1)
            masks = self._masks(envs, obs, done)
            if masks is not None:
                masks = masks.reshape(len(runs), self.n, -1)
            actions = policy_actions(self.model, actor(x), masks)
            actions = actions.reshape((len(envs),) + actions.shape[2:])
            for i in np.flatnonzero(~done):
                next_obs, reward, terminated, truncated, _ = envs[i].step(actions[i])
                obs[i] = next_obs
                returns[i] += float(reward)
                lengths[i] += 1
                done[i] = terminated or truncated
        out = {}
        for position, k in enumerate(runs):
            rows = slice(position * self.n, (position + 1) * self.n)
            record: dict[str, Any] = {
                "returns": returns[rows].tolist(),
                "lengths": lengths[rows].tolist(),
                "mean_return": float(np.mean(returns[rows])),
                "std_return": float(np.std(returns[rows])),
            }
            if self.reference is not None:
                record["d4rl_score"] = float(d4rl_score(record["mean_return"], *self.reference))
            out[k] = record
        return out

    def close(self) -> None:
        for env in self.envs:
            env.close()
