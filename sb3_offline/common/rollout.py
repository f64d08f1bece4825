"""Rolling a policy out in a VecEnv: the one episode loop of the library.

:func:`rollout` steps every sub-env of an SB3 ``VecEnv`` with ``act(observations, masks)`` and yields one
:class:`VecStep` per step, with what a stored transition needs and SB3's auto-reset hides:

* ``next_observations``: the final observation of an episode that ended (``info["terminal_observation"]``),
  not the first observation of the next one;
* ``masks`` / ``next_masks``: the action masks of ``s`` and of ``s'``, asked through
  :func:`sb3_offline.common.masks.env_action_masks` (else a user's ``action_mask_fn``). For an episode that
  ended, the mask of its final observation is read before the env resets (``DummyVecEnv``: a wrapper records
  it after the step), from ``action_mask_fn(final observation)`` when given, or from ``info["action_mask"]``;
* ``returns``: the running undiscounted return of each sub-env's episode, which is the episode's return where
  ``dones`` is True.

Users: :func:`sb3_offline.datasets.collect.collect_dataset` (datasets from a behaviour policy) and
:func:`sb3_offline.zoo.testing.write_random_dataset` (smoke-test datasets).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from sb3_offline.common.masks import env_action_masks

__all__ = ["NEXT_MASK_KEY", "ActFn", "VecStep", "rollout"]

#: ``act(observations (n_envs, *obs_shape), masks (n_envs, n) or None) -> actions`` (one per sub-env)
ActFn = Callable[[np.ndarray, "np.ndarray | None"], np.ndarray]

#: info key under which the recorder wrapper passes the mask of the step's observation (before a reset)
NEXT_MASK_KEY = "sb3_offline.next_action_mask"


class _NextMaskRecorder(gym.Wrapper):
    """Puts ``env.action_masks()`` right after each step (before a VecEnv's auto-reset) into the info dict."""

    def step(self, action: Any) -> tuple:
        obs, reward, terminated, truncated, info = self.env.step(action)
        info = dict(info)
        masks = env_action_masks(self.env)
        if masks is not None:
            info[NEXT_MASK_KEY] = masks
        return obs, reward, terminated, truncated, info


@dataclass(slots=True)
class VecStep:
    """One step of every sub-env (``n_envs`` rows).

    :param t: the step index, from 0
    :param observations: ``s`` (n_envs, *obs_shape), as the VecEnv returned them
    :param actions: the actions taken, as ``act`` returned them
    :param rewards: (n_envs,) float32
    :param next_observations: ``s'`` (n_envs, *obs_shape) float32: the final observation where an episode ended
    :param dones: (n_envs,) bool, the episode ended (terminated or truncated)
    :param truncated: (n_envs,) bool, it ended by a time limit (``info["TimeLimit.truncated"]``), not by a
        termination
    :param returns: (n_envs,) float64, the return of each sub-env's episode so far, this step's reward included
    :param infos: the step's info dicts
    :param masks: bool (n_envs, n) masks of ``s``, or None (the env tells none)
    :param next_masks: bool (n_envs, n) masks of ``s'`` (all True where unknown), or None
    :param next_mask_unknown: (n_envs,) bool, rows of an ended episode whose final mask nothing could tell
    """

    t: int
    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_observations: np.ndarray
    dones: np.ndarray
    truncated: np.ndarray
    returns: np.ndarray
    infos: list[dict]
    masks: np.ndarray | None
    next_masks: np.ndarray | None
    next_mask_unknown: np.ndarray


def _masks_now(
    venv: VecEnv, observations: np.ndarray, action_mask_fn: Callable[[np.ndarray], np.ndarray] | None
) -> np.ndarray | None:
    """Masks ``(n_envs, n)`` of the current observations: the env's own, else ``action_mask_fn``'s."""
    masks = env_action_masks(venv)
    if masks is None and action_mask_fn is not None:
        masks = np.stack([np.asarray(action_mask_fn(o), dtype=bool) for o in observations])
    return masks


def _final_mask(
    info: dict, final_obs: np.ndarray, action_mask_fn: Callable[[np.ndarray], np.ndarray] | None
) -> np.ndarray | None:
    """The mask of an episode's final observation: ``action_mask_fn``'s, the recorder's, or ``info["action_mask"]``
    (None when nothing tells it)."""
    if action_mask_fn is not None:
        return np.asarray(action_mask_fn(final_obs), dtype=bool)
    for key in (NEXT_MASK_KEY, "action_mask"):
        if key in info:
            return np.asarray(info[key], dtype=bool)
    return None


def rollout(
    venv: VecEnv,
    act: ActFn,
    n_steps: int,
    seed: int | None = None,
    action_mask_fn: Callable[[np.ndarray], np.ndarray] | None = None,
) -> Iterator[VecStep]:
    """Reset ``venv`` and step it ``n_steps`` times with ``act``, yielding one :class:`VecStep` per step.

    Iterate it to the end or inside ``contextlib.closing``: the sub-envs of a ``DummyVecEnv`` are wrapped (to read
    each final mask before the auto-reset) while it runs and unwrapped when it finishes or is closed.

    :param venv: an SB3 ``VecEnv`` (auto-resetting)
    :param act: ``act(observations, masks) -> actions``, one action per sub-env
    :param n_steps: steps of every sub-env (``n_steps * n_envs`` transitions)
    :param seed: seeds the first reset (``venv.seed``) and the action space; None leaves both as they are
    :param action_mask_fn: ``fn(observation) -> bool (n,)`` for envs without ``action_masks()``; with one, it gives
        the mask of the final observation of an episode
    """
    recorders = isinstance(venv, DummyVecEnv)
    if recorders:
        originals = list(venv.envs)
        venv.envs = [_NextMaskRecorder(e) for e in originals]
    try:
        if seed is not None:
            venv.seed(seed)
            venv.action_space.seed(seed)
        obs = venv.reset()
        masks = _masks_now(venv, obs, action_mask_fn)
        returns = np.zeros(venv.num_envs)
        for t in range(n_steps):
            actions = act(obs, masks)
            new_obs, rewards, dones, infos = venv.step(actions)
            new_masks = None if masks is None else _masks_now(venv, new_obs, action_mask_fn)
            dones = np.asarray(dones, dtype=bool)
            nxt = np.array(new_obs, dtype=np.float32, copy=True)
            truncated = np.zeros(venv.num_envs, dtype=bool)
            unknown = np.zeros(venv.num_envs, dtype=bool)
            next_masks = None if new_masks is None else np.array(new_masks, dtype=bool, copy=True)
            ended = np.flatnonzero(dones) if dones.any() else ()
            for i in ended:
                truncated[i] = bool(infos[i].get("TimeLimit.truncated", False))
                if "terminal_observation" in infos[i]:
                    nxt[i] = infos[i]["terminal_observation"]
                if next_masks is not None:  # the mask of the final observation, not of the reset one
                    final = _final_mask(infos[i], nxt[i], action_mask_fn)
                    unknown[i] = final is None
                    next_masks[i] = True if final is None else final
            returns += rewards
            yield VecStep(
                t=t,
                observations=obs,
                actions=actions,
                rewards=rewards,
                next_observations=nxt,
                dones=dones,
                truncated=truncated,
                returns=returns.copy(),
                infos=infos,
                masks=masks,
                next_masks=next_masks,
                next_mask_unknown=unknown,
            )
            if len(ended):
                returns[ended] = 0.0
            obs, masks = new_obs, new_masks
    finally:
        if recorders:
            venv.envs = originals
