"""Collecting an offline dataset by running a behaviour policy in an environment.

Masked envs (an ``action_masks()`` method, sb3-contrib style, or an ``action_mask_fn``) give both
``action_masks`` (the mask of each row's ``s``) and ``next_action_masks`` (the mask of its ``s'``),
each taken from the env itself: for a row that ends an episode the mask of the final observation,
read before the env resets (``DummyVecEnv``), from ``action_mask_fn(final_observation)`` when given,
or from ``info["action_mask"]``; it is never the first mask of the next episode. The stepping itself is
:func:`sb3_offline.common.rollout.rollout`, the library's one episode loop.
"""

from __future__ import annotations

import sys
import time
import warnings
from collections.abc import Callable
from contextlib import closing
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv
from tqdm.auto import tqdm

from sb3_offline.common.progress import ProgressLog
from sb3_offline.common.rollout import ActFn, rollout
from sb3_offline.datasets.core import OfflineDataset
from sb3_offline.datasets.errors import DatasetError

Policy = BaseAlgorithm | Callable[[np.ndarray], Any] | str

#: names that moved to :mod:`sb3_offline.common.rollout`; ``collect.NAME`` still works, with a ``DeprecationWarning``

#: time source of the progress lines (module-level so that tests can drive it)
PROGRESS_CLOCK = time.monotonic

#: seconds between two progress lines of a collection
PROGRESS_INTERVAL_S = 10.0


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


def per_env_returns(rew_buf: np.ndarray, keep: np.ndarray) -> list[float]:
    """Sum of the kept rewards of each sub-env (used when no episode completed)."""
    return [float(rew_buf[: keep[i], i].sum()) for i in range(rew_buf.shape[1])]


#: the stored columns, in the order :func:`collect_dataset` reads them from a step
_COLUMNS = (
    "observations",
    "actions",
    "rewards",
    "next_observations",
    "terminals",
    "timeouts",
    "action_masks",
    "next_action_masks",
)

#: dtypes of the stored columns (actions keep the behaviour's: int64 for Discrete, float32 for Box)
_DTYPES: dict[str, type] = {
    "observations": np.float32,
    "next_observations": np.float32,
    "rewards": np.float32,
    "terminals": bool,
    "timeouts": bool,
    "action_masks": bool,
    "next_action_masks": bool,
}


def _behaviour(
    policy: Policy,
    space: spaces.Space,
    n_envs: int,
    rng: np.random.Generator,
    epsilon: float,
    action_noise: float,
    deterministic: bool,
) -> ActFn:
    """``act(observations, masks) -> actions`` of the behaviour policy with its exploration (see
    :func:`collect_dataset`): int64 (n_envs,) for Discrete, float32 (n_envs, *shape) for Box."""
    is_model = isinstance(policy, BaseAlgorithm)
    maskable = is_model and "action_masks" in type(policy).predict.__code__.co_varnames

    def act(obs: np.ndarray, masks: np.ndarray | None) -> np.ndarray:
        if isinstance(policy, str):  # "random"
            actions = _random_actions(space, n_envs, rng, masks)
        elif is_model:
            kw = {"action_masks": masks} if maskable and masks is not None else {}
            actions, _ = policy.predict(obs, deterministic=deterministic, **kw)
        else:
            actions = np.stack([np.asarray(policy(o)) for o in obs])
        actions = np.asarray(actions)
        if isinstance(space, spaces.Discrete):
            actions = actions.reshape(n_envs).astype(np.int64)
        else:
            actions = actions.reshape(n_envs, *space.shape).astype(np.float32)
        if action_noise > 0.0 and isinstance(space, spaces.Box):
            half = np.where(np.isfinite(space.high - space.low), (space.high - space.low) / 2, 1.0)
            noisy = actions + rng.normal(size=actions.shape) * action_noise * half
            actions = np.clip(noisy, space.low, space.high).astype(np.float32)
        if epsilon > 0.0:
            explore = rng.random(n_envs) < epsilon
            if explore.any():
                actions = actions.copy()
                actions[explore] = _random_actions(space, n_envs, rng, masks)[explore]
        return actions

    return act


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
    if isinstance(policy, str) and policy != "random":
        raise ValueError(f"unknown policy string {policy!r} (only 'random')")
    rng = np.random.default_rng(seed)
    act = _behaviour(policy, space, venv.num_envs, rng, epsilon, action_noise, deterministic)
    n_envs = venv.num_envs
    steps = -(-n_transitions // n_envs)
    keep = np.full(n_envs, n_transitions // n_envs)  # transitions kept of each sub-env
    keep[: n_transitions % n_envs] += 1

    bufs: dict[str, np.ndarray] = {}
    unknown_next = 0  # time-out rows whose next mask nothing could tell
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
    with closing(rollout(venv, act, steps, seed=seed, action_mask_fn=action_mask_fn)) as run:
        for step in run:
            t = step.t
            rows = (
                step.observations,
                step.actions,
                step.rewards,
                step.next_observations,
                step.dones & ~step.truncated,
                step.truncated,  # only ever True where an episode ended
                step.masks,
                step.next_masks,
            )
            if t == 0:  # the masks are there from the first step or never
                bufs = {
                    k: np.empty((steps, *np.shape(r)), _DTYPES.get(k, np.asarray(r).dtype))
                    for k, r in zip(_COLUMNS, rows)
                    if r is not None
                }
            for key, row in zip(_COLUMNS, rows):
                if row is not None:
                    bufs[key][t] = row
            if step.dones.any():
                ended = np.flatnonzero(step.dones & (t < keep))
                unknown_next += int(np.sum(step.next_mask_unknown[ended] & step.truncated[ended]))
                completed += [float(step.returns[i]) for i in ended]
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
            stacklevel=2,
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
        completed = per_env_returns(bufs["rewards"], keep)
    meta.setdefault("behavior_score", float(np.mean(completed)))
    meta.setdefault("behavior_score_std", float(np.std(completed)))
    meta.setdefault("behavior_episodes", 0 if partial else len(completed))
    meta.setdefault("behavior_score_partial", partial)
    if isinstance(space, spaces.Box):
        meta.setdefault("action_low", [float(x) for x in np.ravel(space.low)])
        meta.setdefault("action_high", [float(x) for x in np.ravel(space.high)])
    obs_space = venv.observation_space
    return OfflineDataset(
        **{key: per_env(buf) for key, buf in bufs.items()},
        metadata=meta,
        observation_space=spaces.Box(obs_space.low, obs_space.high, obs_space.shape, np.float32)
        if isinstance(obs_space, spaces.Box)
        else None,
        action_space=space,
        source=f"<collect {name}>",
    )
