"""Collecting an offline dataset by running a behaviour policy in an environment.

Masked envs (an ``action_masks()`` method, sb3-contrib style, or an ``action_mask_fn``) give both
``action_masks`` (the mask of each row's ``s``) and ``next_action_masks`` (the mask of its ``s'``),
each taken from the env itself: for a row that ends an episode the mask of the final observation,
read before the env resets (``DummyVecEnv``), from ``action_mask_fn(final_observation)`` when given,
or from ``info["action_mask"]``; it is never the first mask of the next episode.
"""

from __future__ import annotations

import sys
import time
import warnings
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv
from tqdm.auto import tqdm

from sb3_offline.common.masks import env_action_masks
from sb3_offline.common.progress import ProgressLog
from sb3_offline.datasets.core import DatasetError, OfflineDataset

Policy = BaseAlgorithm | Callable[[np.ndarray], Any] | str

#: info key under which :class:`_NextMaskRecorder` passes the mask of the step's observation
NEXT_MASK_KEY = "sb3_offline.next_action_mask"

#: time source of the progress lines (module-level so that tests can drive it)
PROGRESS_CLOCK = time.monotonic

#: seconds between two progress lines of a collection
PROGRESS_INTERVAL_S = 10.0


class _NextMaskRecorder(gym.Wrapper):
    """Puts ``env.action_masks()`` right after each step (before a VecEnv's auto-reset) into the info dict."""

    def step(self, action: Any) -> tuple:
        obs, reward, terminated, truncated, info = self.env.step(action)
        info = dict(info)
        masks = env_action_masks(self.env)
        if masks is not None:
            info[NEXT_MASK_KEY] = masks
        return obs, reward, terminated, truncated, info


def _random_actions(space: spaces.Space, n: int, rng: np.random.Generator, masks: np.ndarray | None) -> np.ndarray:
    if isinstance(space, spaces.Discrete):
        if masks is None:
            return rng.integers(0, int(space.n), size=n) + int(space.start)
        out = np.empty(n, dtype=np.int64)
        for i in range(n):
            allowed = np.flatnonzero(masks[i])
            out[i] = rng.choice(allowed) + int(space.start)
        return out
    if isinstance(space, spaces.Box):
        low = np.where(np.isfinite(space.low), space.low, -1.0)
        high = np.where(np.isfinite(space.high), space.high, 1.0)
        return rng.uniform(low, high, size=(n, *space.shape)).astype(space.dtype)
    raise TypeError(f"unsupported action space {space}")


def _final_mask(info: dict, final_obs: np.ndarray, action_mask_fn: Callable | None) -> np.ndarray | None:
    """The mask of an episode's final observation: ``action_mask_fn``'s, the recorder's, or ``info["action_mask"]``
    (None when nothing tells it)."""
    if action_mask_fn is not None:
        return np.asarray(action_mask_fn(final_obs), dtype=bool)
    for key in (NEXT_MASK_KEY, "action_mask"):
        if key in info:
            return np.asarray(info[key], dtype=bool)
    return None


def per_env_returns(rew_buf: np.ndarray, keep: np.ndarray) -> list[float]:
    """Sum of the kept rewards of each sub-env (used when no episode completed)."""
    return [float(rew_buf[: keep[i], i].sum()) for i in range(rew_buf.shape[1])]


def collect_dataset(
    env: gym.Env | VecEnv,
    policy: Policy,
    n_transitions: int,
    epsilon: float = 0.0,
    seed: int | None = 0,
    deterministic: bool = True,
    progress_bar: bool = True,
    metadata: dict | None = None,
    action_noise: float = 0.0,
    action_mask_fn: Callable[[np.ndarray], np.ndarray] | None = None,
) -> OfflineDataset:
    """Run ``policy`` in ``env`` and record exactly ``n_transitions`` transitions.

    :param env: a Gymnasium env or an SB3 ``VecEnv`` (transitions of each sub-env are stored
        contiguously, so episodes stay contiguous).
    :param policy: an SB3 model (``predict`` is called with ``deterministic``; maskable models get the
        masks), a callable mapping one observation to one action, or ``"random"`` (uniform over the
        action space, or over the allowed actions when the env provides masks).
    :param epsilon: probability of replacing the policy's action by a uniformly random (allowed) one.
    :param action_noise: for Box actions, std of Gaussian noise added to the policy's action, as a
        fraction of the half-range of each dimension (TD3-style exploration), then clipped to the bounds.
    :param seed: seeds the env's first reset, its action space and the exploration RNG.
    :param deterministic: passed to an SB3 model's ``predict``.
    :param progress_bar: also draw a tqdm bar when stderr is a terminal (plain progress lines with rate and
        ETA go to the ``sb3_offline.progress`` logger in any case).
    :param metadata: entries of the dataset's metadata.
    :param action_mask_fn: ``fn(observation) -> bool mask (n_actions,)`` for envs without ``action_masks()``;
        with one, it gives the mask of the final observation of an episode (that the env no longer has after
        its auto-reset).
    :returns: a dataset whose ``timeouts`` mark truncations (time limits) and ``terminals`` true
        terminations, with ``action_masks`` and ``next_action_masks`` when the env has an ``action_masks()``
        method or ``action_mask_fn`` is given, and ``metadata["behavior_score"]`` = mean return of the
        episodes completed during collection.
    """
    if n_transitions <= 0:
        raise ValueError("n_transitions must be positive")
    venv = env if isinstance(env, VecEnv) else DummyVecEnv([lambda: env])
    space = venv.action_space
    if isinstance(space, spaces.Discrete) and int(space.start) != 0:  # refused before any step, not after
        raise DatasetError(
            f"<collect {type(env).__name__}>",
            "action_space",
            "a Discrete space with start=0 (wrap the env to shift its actions)",
            f"Discrete({int(space.n)}, start={int(space.start)})",
        )
    recorders = isinstance(venv, DummyVecEnv)
    if recorders:  # read each env's mask after its step, before DummyVecEnv resets it
        originals = list(venv.envs)
        venv.envs = [_NextMaskRecorder(e) for e in originals]
    try:
        return _collect(
            venv,
            policy,
            n_transitions,
            epsilon,
            seed,
            deterministic,
            progress_bar,
            metadata,
            action_noise,
            action_mask_fn,
        )
    finally:
        if recorders:
            venv.envs = originals


def _masks_now(venv: VecEnv, obs: np.ndarray, action_mask_fn: Callable | None) -> np.ndarray | None:
    """Masks ``(n_envs, n)`` of the current observations: the env's own, else ``action_mask_fn``'s."""
    masks = env_action_masks(venv)
    if masks is None and action_mask_fn is not None:
        masks = np.stack([np.asarray(action_mask_fn(o), dtype=bool) for o in obs])
    return masks


def _collect(
    venv: VecEnv,
    policy: Policy,
    n_transitions: int,
    epsilon: float,
    seed: int | None,
    deterministic: bool,
    progress_bar: bool,
    metadata: dict | None,
    action_noise: float,
    action_mask_fn: Callable | None,
) -> OfflineDataset:
    n_envs = venv.num_envs
    act_space = venv.action_space
    rng = np.random.default_rng(seed)
    if seed is not None:
        venv.seed(seed)
        act_space.seed(seed)
    obs = venv.reset()
    masks = _masks_now(venv, obs, action_mask_fn)
    steps = -(-n_transitions // n_envs)
    keep = np.full(n_envs, n_transitions // n_envs)
    keep[: n_transitions % n_envs] += 1

    shape = (steps, n_envs)
    obs_buf = np.empty((*shape, *venv.observation_space.shape), dtype=np.float32)
    next_buf = np.empty_like(obs_buf)
    if isinstance(act_space, spaces.Discrete):
        act_buf = np.empty(shape, dtype=np.int64)
    else:
        act_buf = np.empty((*shape, *act_space.shape), dtype=np.float32)
    rew_buf = np.empty(shape, dtype=np.float32)
    term_buf = np.zeros(shape, dtype=bool)
    tout_buf = np.zeros(shape, dtype=bool)
    mask_buf = None if masks is None else np.empty((*shape, masks.shape[1]), dtype=bool)
    next_mask_buf = None if masks is None else np.ones((*shape, masks.shape[1]), dtype=bool)
    unknown_next = 0  # time-out rows whose next mask nothing could tell

    is_model = isinstance(policy, BaseAlgorithm)
    maskable = is_model and "action_masks" in type(policy).predict.__code__.co_varnames
    ep_ret = np.zeros(n_envs)
    completed: list[float] = []

    bar = None
    if progress_bar and sys.stderr.isatty():
        bar = tqdm(total=n_transitions, desc="collect", unit="tr", mininterval=2.0)
    name = policy if isinstance(policy, str) else type(policy).__name__
    log = ProgressLog(
        n_transitions,
        f"collecting {n_transitions} transitions ({name} policy, {n_envs} envs)",
        unit="transitions",
        interval_s=PROGRESS_INTERVAL_S,
        clock=PROGRESS_CLOCK,
    )
    for t in range(steps):
        if isinstance(policy, str):
            if policy != "random":
                raise ValueError(f"unknown policy string {policy!r} (only 'random')")
            actions = _random_actions(act_space, n_envs, rng, masks)
        elif is_model:
            kw = {"action_masks": masks} if maskable and masks is not None else {}
            actions, _ = policy.predict(obs, deterministic=deterministic, **kw)
        else:
            actions = np.stack([np.asarray(policy(o)) for o in obs])
        actions = np.asarray(actions)
        if isinstance(act_space, spaces.Discrete):
            actions = actions.reshape(n_envs).astype(np.int64)
        else:
            actions = actions.reshape(n_envs, *act_space.shape).astype(np.float32)
        if action_noise > 0.0 and isinstance(act_space, spaces.Box):
            half = np.where(np.isfinite(act_space.high - act_space.low), (act_space.high - act_space.low) / 2, 1.0)
            noisy = actions + rng.normal(size=actions.shape) * action_noise * half
            actions = np.clip(noisy, act_space.low, act_space.high).astype(np.float32)
        if epsilon > 0.0:
            explore = rng.random(n_envs) < epsilon
            if explore.any():
                actions = actions.copy()
                actions[explore] = _random_actions(act_space, n_envs, rng, masks)[explore]
        new_obs, rewards, dones, infos = venv.step(actions)
        new_masks = None if masks is None else _masks_now(venv, new_obs, action_mask_fn)

        obs_buf[t] = obs
        act_buf[t] = actions
        rew_buf[t] = rewards
        if mask_buf is not None:
            mask_buf[t] = masks
        nxt = np.array(new_obs, dtype=np.float32, copy=True)
        if next_mask_buf is not None:
            next_mask_buf[t] = new_masks
        for i, done in enumerate(dones):
            if done:
                truncated = bool(infos[i].get("TimeLimit.truncated", False))
                tout_buf[t, i] = truncated
                term_buf[t, i] = not truncated
                if "terminal_observation" in infos[i]:
                    nxt[i] = infos[i]["terminal_observation"]
                if next_mask_buf is not None:  # the mask of the final observation, not of the reset one
                    final = _final_mask(infos[i], nxt[i], action_mask_fn)
                    if final is None:
                        next_mask_buf[t, i] = True
                        unknown_next += int(truncated and t < keep[i])
                    else:
                        next_mask_buf[t, i] = final
        next_buf[t] = nxt
        ep_ret += rewards
        for i in np.flatnonzero(dones):
            if t < keep[i]:
                completed.append(float(ep_ret[i]))
            ep_ret[i] = 0.0
        obs = new_obs
        masks = new_masks
        done_now = min(n_envs, n_transitions - t * n_envs)
        log.update(done_now)
        if bar is not None:
            bar.update(done_now)
    log.close()
    if bar is not None:
        bar.close()
    if unknown_next:
        warnings.warn(
            f"the next-state masks of {unknown_next} time-out rows are unknown (the env was reset before they could be "
            "read): stored as all-True; pass action_mask_fn or put 'action_mask' in the step's info",
            UserWarning,
            stacklevel=3,
        )

    def per_env(buf: np.ndarray) -> np.ndarray:
        return np.concatenate([buf[: keep[i], i] for i in range(n_envs)])

    meta = dict(metadata or {})
    meta.setdefault("n_envs", int(n_envs))
    meta.setdefault("epsilon", float(epsilon))
    meta.setdefault("action_noise", float(action_noise))
    meta.setdefault("seed", seed)
    partial = not completed
    if partial:  # no episode finished: fall back to the returns of the unfinished ones
        completed = [float(buf_sum) for buf_sum in per_env_returns(rew_buf, keep)]
    meta.setdefault("behavior_score", float(np.mean(completed)))
    meta.setdefault("behavior_score_std", float(np.std(completed)))
    meta.setdefault("behavior_episodes", 0 if partial else len(completed))
    meta.setdefault("behavior_score_partial", partial)
    if isinstance(act_space, spaces.Box):
        meta.setdefault("action_low", [float(x) for x in np.ravel(act_space.low)])
        meta.setdefault("action_high", [float(x) for x in np.ravel(act_space.high)])
    obs_space = venv.observation_space
    return OfflineDataset(
        per_env(obs_buf),
        per_env(act_buf),
        per_env(rew_buf),
        per_env(next_buf),
        per_env(term_buf),
        per_env(tout_buf),
        action_masks=None if mask_buf is None else per_env(mask_buf),
        next_action_masks=None if next_mask_buf is None else per_env(next_mask_buf),
        metadata=meta,
        observation_space=spaces.Box(obs_space.low, obs_space.high, obs_space.shape, np.float32)
        if isinstance(obs_space, spaces.Box)
        else None,
        action_space=act_space,
        source=f"<collect {type(policy).__name__ if not isinstance(policy, str) else policy}>",
    )
