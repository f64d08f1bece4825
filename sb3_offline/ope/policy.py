"""The evaluated policy as arrays over a dataset: its action (or action distribution) in every ``s`` and ``s'``.

The policy is fixed during evaluation, so it is queried once per dataset, in batches:

* :class:`~sb3_offline.TD4BC`: the actor's logits with the masks applied; deterministic = one-hot on their
  argmax (what ``predict(deterministic=True)`` returns), stochastic = the masked softmax;
* :class:`~sb3_offline.TD3BC`: the deterministic actor's output in its scaled action space [-1, 1];
* any other object with SB3's ``predict``: ``predict(obs, deterministic=True)`` on chunks of observations
  (with ``action_masks=`` when its ``predict`` takes them); ``stochastic=True`` needs either an SB3 policy with
  ``get_distribution`` or an ``action_probabilities(obs) -> (B, n)`` method.

Masks are those the training used (:func:`sb3_offline.common.dataset_masks.dataset_masks`): the dataset's, else the
model's ``action_mask_fn``, and for ``s'`` the next row's mask of the same episode.
"""

from __future__ import annotations

import inspect
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces

from sb3_offline.common.dataset_masks import dataset_masks
from sb3_offline.common.masks import apply_mask
from sb3_offline.common.offline_algorithm import OfflineAlgorithm
from sb3_offline.common.policies import describe_space, get_normalization
from sb3_offline.datasets import OfflineDataset, as_dataset
from sb3_offline.td3bc import TD3BC
from sb3_offline.td4bc import TD4BC

CHUNK = 4096  #: observations per policy query
NORMALIZATION_EPS = 1e-3  #: added to the data's std when the policy brings no statistics (as the models do)


@dataclass
class PolicyView:
    """One policy over one dataset's N rows.

    :param discrete: Discrete action space
    :param at_obs: discrete: probabilities (N, n) at ``s``; continuous: actions (N, act_dim) at ``s``, scaled
    :param at_next: the same at ``s'``
    :param obs_mean: observation mean used to normalise the critic's input (obs_dim,)
    :param obs_std: the std (obs_dim,)
    :param masks: bool masks of ``s`` (N, n) or None
    """

    discrete: bool
    at_obs: np.ndarray
    at_next: np.ndarray
    obs_mean: np.ndarray
    obs_std: np.ndarray
    masks: np.ndarray | None


def coerce_dataset(dataset: Any, model: Any = None) -> OfflineDataset:
    """``dataset`` as an :class:`OfflineDataset`, checked against ``model``'s spaces (clear errors otherwise)."""
    data = dataset if isinstance(dataset, OfflineDataset) else as_dataset(dataset)
    if len(data) == 0:
        raise ValueError("off-policy evaluation needs a dataset with at least one transition")
    obs_space = getattr(model, "observation_space", None)
    if isinstance(obs_space, spaces.Box):
        have, want = tuple(data.observations.shape[1:]), tuple(obs_space.shape)
        if have != want:
            raise ValueError(
                f"observation shape mismatch: the dataset {data.source} has observations of shape {have}, the "
                f"policy {type(model).__name__} expects {want} ({describe_space(obs_space)})"
            )
    act_space = getattr(model, "action_space", None)
    if act_space is not None and type(act_space) is not type(data.action_space):
        raise ValueError(
            f"action space mismatch: dataset {describe_space(data.action_space)}, policy {describe_space(act_space)}"
        )
    if isinstance(act_space, spaces.Discrete) and int(act_space.n) != int(data.action_space.n):
        raise ValueError(f"action space mismatch: dataset has {data.action_space.n} actions, policy {act_space.n}")
    return data


def complete_episodes(data: OfflineDataset) -> np.ndarray:
    """``[start, stop)`` (n, 2) of the episodes that end in a terminal or a time-out; a clear error when none does."""
    bounds = data.episode_bounds()
    complete = bounds[data.dones[bounds[:, 1] - 1]]
    if len(complete) == 0:
        raise ValueError(
            f"the dataset {data.source} has no complete episode (no row ends in a terminal or a time-out among "
            f"its {len(data)} transitions): the value from the episode starts is undefined. Mark episode ends with "
            "terminals/timeouts."
        )
    return complete


def discounted_returns(data: OfflineDataset, bounds: np.ndarray, gamma: float) -> np.ndarray:
    """``sum_t gamma^t r_t`` of each episode in ``bounds`` (n,), float64."""
    out = np.empty(len(bounds))
    for i, (a, b) in enumerate(bounds):
        out[i] = float(np.dot(gamma ** np.arange(b - a), data.rewards[a:b].astype(np.float64)))
    return out


def resolve_gamma(model: Any, gamma: float | None) -> float:
    """``gamma`` if given, else the model's ``gamma``; an error for a policy that has none."""
    if gamma is None:
        gamma = getattr(model, "gamma", None)
        if gamma is None:
            raise ValueError(f"{type(model).__name__} has no gamma: pass gamma= to the evaluation")
    gamma = float(gamma)
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must be in [0, 1], got {gamma}")
    return gamma


def _masks(model: Any, data: OfflineDataset) -> tuple[np.ndarray | None, np.ndarray | None]:
    if not data.is_discrete:
        return None, None
    fn = model._masks_from_fn if isinstance(model, TD4BC) and model.action_mask_fn is not None else None
    with warnings.catch_warnings():  # unknown next masks at time-outs are all-True, as in training
        warnings.simplefilter("ignore", UserWarning)
        return dataset_masks(data, int(data.action_space.n), fn)


def scale_actions(space: spaces.Space, actions: np.ndarray) -> np.ndarray:
    """Box actions mapped to [-1, 1] where the bounds are finite (the critic's input), float32 (N, act_dim)."""
    actions = np.asarray(actions, dtype=np.float32).reshape(len(actions), -1)
    if isinstance(space, spaces.Box) and space.is_bounded():
        low, high = space.low.reshape(-1), space.high.reshape(-1)
        return (2.0 * (actions - low) / (high - low) - 1.0).astype(np.float32)
    return actions


def _chunks(n: int) -> list[slice]:
    return [slice(i, min(i + CHUNK, n)) for i in range(0, n, CHUNK)]


def _td4bc(model: TD4BC, obs: np.ndarray, masks: np.ndarray | None, stochastic: bool) -> np.ndarray:
    n = int(model.action_space.n)
    out = np.empty((len(obs), n), dtype=np.float32)
    with th.no_grad():
        for rows in _chunks(len(obs)):
            x = th.as_tensor(obs[rows], device=model.device)
            logits = model.policy.actor(x)
            if masks is not None:
                logits = apply_mask(logits, th.as_tensor(masks[rows], device=model.device))
            if stochastic:
                probs = th.softmax(logits, dim=1)
            else:
                probs = th.nn.functional.one_hot(logits.argmax(dim=1), n).float()
            out[rows] = probs.cpu().numpy()
    return out


def _td3bc(model: TD3BC, obs: np.ndarray) -> np.ndarray:
    out = []
    with th.no_grad():
        for rows in _chunks(len(obs)):
            out.append(model.policy.actor(th.as_tensor(obs[rows], device=model.device)).cpu().numpy())
    return np.concatenate(out).astype(np.float32).reshape(len(obs), -1)


def _takes_masks(model: Any) -> bool:
    try:
        return "action_masks" in inspect.signature(model.predict).parameters
    except (TypeError, ValueError):
        return False


def _generic_discrete(model: Any, obs: np.ndarray, masks: np.ndarray | None, n: int, stochastic: bool) -> np.ndarray:
    out = np.empty((len(obs), n), dtype=np.float32)
    for rows in _chunks(len(obs)):
        m = None if masks is None else masks[rows]
        if stochastic:
            out[rows] = _generic_probs(model, obs[rows], m, n)
            continue
        kwargs = {"action_masks": m} if m is not None and _takes_masks(model) else {}
        actions = np.asarray(model.predict(obs[rows], deterministic=True, **kwargs)[0]).reshape(-1).astype(np.int64)
        if actions.shape[0] != obs[rows].shape[0]:
            raise ValueError(
                f"{type(model).__name__}.predict returned {actions.shape[0]} actions for a batch of "
                f"{obs[rows].shape[0]} observations: it must accept a batch (B, *obs_shape)"
            )
        if actions.min() < 0 or actions.max() >= n:
            raise ValueError(f"{type(model).__name__}.predict returned actions outside 0..{n - 1}")
        out[rows] = np.eye(n, dtype=np.float32)[actions]
    if masks is not None and (out * ~masks).sum() > 0:
        warnings.warn(
            f"{type(model).__name__}.predict chose actions the action masks forbid (it does not take "
            "action_masks=): they are evaluated as chosen",
            UserWarning,
            stacklevel=4,
        )
    return out


def _generic_probs(model: Any, obs: np.ndarray, masks: np.ndarray | None, n: int) -> np.ndarray:
    if hasattr(model, "action_probabilities"):
        probs = np.asarray(model.action_probabilities(obs), dtype=np.float64)
    elif hasattr(getattr(model, "policy", None), "get_distribution"):
        policy = model.policy
        x, _ = policy.obs_to_tensor(obs)
        with th.no_grad():
            params = inspect.signature(policy.get_distribution).parameters
            kwargs = {"action_masks": masks} if masks is not None and "action_masks" in params else {}
            probs = policy.get_distribution(x, **kwargs).distribution.probs.cpu().numpy().astype(np.float64)
    else:
        raise TypeError(
            f"stochastic=True needs the policy's action distribution: {type(model).__name__} is neither a TD4BC, "
            "an SB3 model whose policy has get_distribution, nor an object with action_probabilities(obs)"
        )
    probs = probs.reshape(len(obs), n)
    if masks is not None:
        probs = np.where(masks, probs, 0.0)
    total = probs.sum(axis=1, keepdims=True)
    if not (total > 0).all():
        raise ValueError(f"{type(model).__name__}: the action probabilities put no mass on an allowed action")
    return (probs / total).astype(np.float32)


def _generic_continuous(model: Any, obs: np.ndarray, space: spaces.Space) -> np.ndarray:
    out = [np.asarray(model.predict(obs[rows], deterministic=True)[0]) for rows in _chunks(len(obs))]
    return scale_actions(space, np.concatenate(out).reshape(len(obs), -1))


def policy_view(model: Any, data: OfflineDataset, stochastic: bool = False) -> PolicyView:
    """``model`` queried on every ``s`` and ``s'`` of ``data``, with its normalisation statistics.

    :param model: TD3BC / TD4BC or any object with SB3's ``predict``
    :param data: the evaluation data
    :param stochastic: evaluate the action distribution instead of the deployed (greedy) action
    """
    if not hasattr(model, "predict"):
        raise TypeError(f"the policy to evaluate must have SB3's predict(obs, deterministic=...); got {type(model)}")
    n_rows = len(data)
    obs = data.observations.reshape(n_rows, *data.observations.shape[1:])
    nxt = data.next_observations
    if isinstance(model, OfflineAlgorithm):
        mean, std = get_normalization(model.policy)
    else:
        flat = obs.reshape(n_rows, -1).astype(np.float64)
        mean, std = flat.mean(axis=0), flat.std(axis=0) + NORMALIZATION_EPS
    masks, next_masks = _masks(model, data)
    if data.is_discrete:
        n = int(data.action_space.n)
        if isinstance(model, TD4BC):
            at_obs, at_next = _td4bc(model, obs, masks, stochastic), _td4bc(model, nxt, next_masks, stochastic)
        else:
            at_obs = _generic_discrete(model, obs, masks, n, stochastic)
            at_next = _generic_discrete(model, nxt, next_masks, n, stochastic)
    else:
        if stochastic:
            raise ValueError(
                "stochastic=True is implemented for discrete actions only (TD3BC's actor is deterministic)"
            )
        if isinstance(model, TD3BC):
            at_obs, at_next = _td3bc(model, obs), _td3bc(model, nxt)
        else:
            at_obs, at_next = (
                _generic_continuous(model, obs, data.action_space),
                _generic_continuous(model, nxt, data.action_space),
            )
    return PolicyView(
        discrete=data.is_discrete,
        at_obs=at_obs,
        at_next=at_next,
        obs_mean=np.asarray(mean, dtype=np.float32).reshape(-1),
        obs_std=np.asarray(std, dtype=np.float32).reshape(-1),
        masks=masks,
    )


def dataset_actions(model: Any, data: OfflineDataset) -> np.ndarray:
    """The logged actions as the critic sees them: int64 (N,) or scaled float32 (N, act_dim)."""
    if data.is_discrete:
        return data.actions.astype(np.int64).reshape(-1)
    if isinstance(model, TD3BC):
        return np.asarray(model.policy.scale_action(data.actions), dtype=np.float32).reshape(len(data), -1)
    return scale_actions(data.action_space, data.actions)
