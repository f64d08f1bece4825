"""Importance sampling estimators for discrete actions: per-decision WIS and per-decision doubly robust.

Behaviour probabilities ``beta(a|s)`` come from a behaviour-cloning classifier fitted on the data
(:func:`fit_behaviour`: a small softmax MLP, masked like the policy) unless the caller knows them. They are
clipped from below at ``min_behaviour_prob`` in every ratio ``rho = pi(a|s) / max(beta(a|s), clip)``, which
bounds each step's ratio by ``1 / clip`` (a bias towards smaller weights where the classifier gives the logged
action almost no probability).

Per-decision weighted IS (Precup, Sutton & Singh 2000; the weighted form as in Voloshin et al. 2019):
``V = sum_t gamma^t (sum_i w_it r_it) / (sum_i w_it)`` with ``w_it = prod_{k<=t} rho_ik`` over the complete
episodes; after an episode ends its weight stays at its last value and its rewards are 0 (an absorbing state).
It estimates the return over the logged horizon (a time-out ends the sum).

Per-decision doubly robust (Jiang & Li 2016), per episode with an FQE critic ``Q`` and ``V(s) = E_pi Q(s, .)``:
``DR = sum_t gamma^t (w_t r_t - w_t Q(s_t, a_t) + w_{t-1} V(s_t))`` (``w_{-1} = 1``), plus
``gamma^T w_{T-1} V(s_T)`` after a time-out, so it bootstraps like FQE; the value is the mean over episodes.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3.common.torch_layers import create_mlp

from sb3_offline.common.masks import apply_mask
from sb3_offline.datasets import OfflineDataset

DEFAULT_MIN_BEHAVIOUR_PROB = 1e-3  #: lower clip of beta(a|s) in the ratios
DEFAULT_COVERAGE_THRESHOLD = 0.05  #: beta(a|s) below this counts as "little probability"
DEFAULT_COVERAGE_WARN = 0.05  #: warn when the policy puts more than this share of its mass there


class CoverageWarning(UserWarning):
    """The evaluated policy chooses actions the behaviour policy rarely took: importance weights are unreliable."""


def fit_behaviour(
    data: OfflineDataset,
    masks: np.ndarray | None = None,
    n_steps: int = 2000,
    net_arch: tuple[int, ...] = (64, 64),
    learning_rate: float = 1e-3,
    batch_size: int = 256,
    weight_decay: float = 1e-4,
    seed: int = 0,
) -> np.ndarray:
    """Behaviour cloning: a softmax MLP ``s -> beta(.|s)`` fitted by cross-entropy on the logged actions.

    :param data: discrete-action data
    :param masks: bool (N, n) masks of ``s`` (infeasible actions get probability 0), or None
    :return: ``beta(a|s)`` for every row and action, float64 (N, n)
    """
    if not data.is_discrete:
        raise ValueError("a behaviour-cloning classifier needs discrete actions")
    n, n_actions = len(data), int(data.action_space.n)
    flat = data.observations.reshape(n, -1).astype(np.float64)
    mean, std = flat.mean(axis=0), flat.std(axis=0) + 1e-3
    obs = th.as_tensor(((flat - mean) / std).astype(np.float32))
    actions = th.as_tensor(data.actions.astype(np.int64).reshape(-1))
    mask_t = None if masks is None else th.as_tensor(np.asarray(masks, dtype=bool))
    with th.random.fork_rng(devices=[]):
        th.manual_seed(seed)
        net = th.nn.Sequential(*create_mlp(obs.shape[1], n_actions, list(net_arch)))
    optimizer = th.optim.Adam(net.parameters(), lr=learning_rate, weight_decay=weight_decay)
    generator = th.Generator().manual_seed(seed)
    for _ in range(n_steps):
        idx = th.randint(n, (min(batch_size, n),), generator=generator)
        logits = apply_mask(net(obs[idx]), None if mask_t is None else mask_t[idx])
        loss = F.cross_entropy(logits, actions[idx])
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
    with th.no_grad():
        probs = th.softmax(apply_mask(net(obs), mask_t), dim=1)
    return probs.double().numpy()


def behaviour_of_logged(probs: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """``beta(a_i|s_i)`` (N,) from probabilities (N, n) of every action or (N,) of the logged ones."""
    probs = np.asarray(probs, dtype=np.float64)
    if probs.ndim == 1:
        return probs
    return probs[np.arange(len(actions)), actions]


def coverage_share(pi: np.ndarray, beta: np.ndarray, rows: np.ndarray, threshold: float) -> float:
    """Mean over ``rows`` of the policy's probability on actions with ``beta(a|s) < threshold``."""
    return float((pi[rows] * (beta[rows] < threshold)).sum(axis=1).mean())


def warn_coverage(share: float, threshold: float, warn_share: float, method: str, min_prob: float) -> None:
    """A :class:`CoverageWarning` naming the share when it exceeds ``warn_share``."""
    if share > warn_share:
        warnings.warn(
            f"{method}: the evaluated policy puts {100.0 * share:.1f} % of its probability mass (mean over the "
            f"episodes' states) on actions the behaviour model gives probability < {threshold:g}; importance "
            f"ratios there are large or clipped (beta >= {min_prob:g}) and the estimate is unreliable",
            CoverageWarning,
            stacklevel=3,
        )


def ratios(pi: np.ndarray, beta_logged: np.ndarray, actions: np.ndarray, min_prob: float) -> np.ndarray:
    """Per-step ratios ``pi(a_i|s_i) / max(beta(a_i|s_i), min_prob)`` (N,)."""
    return pi[np.arange(len(actions)), actions] / np.maximum(beta_logged, min_prob)


def padded(values: np.ndarray, bounds: np.ndarray, fill: float, hold: bool = False) -> np.ndarray:
    """Per-episode rows of ``values`` (N,) as (n_ep, T_max); after an episode's end: ``fill``, or its last value
    when ``hold``."""
    lengths = bounds[:, 1] - bounds[:, 0]
    out = np.full((len(bounds), int(lengths.max())), fill, dtype=np.float64)
    for i, (a, b) in enumerate(bounds):
        out[i, : b - a] = values[a:b]
        if hold:
            out[i, b - a :] = values[b - 1]
    return out


def cumulative_weights(rho: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """``w_it = prod_{k<=t} rho_ik`` per episode, flat (N,)."""
    out = np.empty_like(rho, dtype=np.float64)
    for a, b in bounds:
        out[a:b] = np.cumprod(rho[a:b])
    return out


def wis_arrays(
    rewards: np.ndarray, rho: np.ndarray, bounds: np.ndarray, gamma: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The padded (n_ep, T) weights and weighted rewards and the discounts (T,) of per-decision WIS."""
    w_flat = cumulative_weights(rho, bounds)
    weights = padded(w_flat, bounds, 0.0, hold=True)
    weighted_rewards = padded(w_flat * rewards, bounds, 0.0)
    return weights, weighted_rewards, gamma ** np.arange(weights.shape[1], dtype=np.float64)


def dr_per_episode(
    rewards: np.ndarray,
    rho: np.ndarray,
    bounds: np.ndarray,
    gamma: float,
    q_sa: np.ndarray,
    v: np.ndarray,
    v_next: np.ndarray,
    timeouts: np.ndarray,
) -> np.ndarray:
    """Per-decision DR of each episode in ``bounds`` (n_ep,), from flat (N,) arrays of one critic;
    ``timeouts`` (N,): time-outs that are not terminals (their tail is bootstrapped)."""
    out = np.empty(len(bounds))
    for i, (a, b) in enumerate(bounds):
        w = np.cumprod(rho[a:b])
        w_prev = np.concatenate([[1.0], w[:-1]])
        disc = gamma ** np.arange(b - a, dtype=np.float64)
        total = float((disc * (w * rewards[a:b] - w * q_sa[a:b] + w_prev * v[a:b])).sum())
        if timeouts[b - 1]:  # truncated: the critic's value of the state the episode was cut in
            total += gamma ** (b - a) * w[-1] * v_next[b - 1]
        out[i] = total
    return out


def effective_sample_size(final_weights: np.ndarray) -> float:
    """``(sum w)^2 / sum w^2`` of the episodes' final weights (n_ep,)."""
    total, squares = float(final_weights.sum()), float((final_weights**2).sum())
    return total * total / squares if squares > 0 else 0.0


def behaviour_probabilities(
    data: OfflineDataset, behaviour_probs: Any, masks: np.ndarray | None, seed: int, **bc_kwargs: Any
) -> np.ndarray:
    """Given probabilities checked for shape ((N,) or (N, n)), or a behaviour-cloning fit (N, n)."""
    n, n_actions = len(data), int(data.action_space.n)
    if behaviour_probs is None:
        return fit_behaviour(data, masks, seed=seed, **bc_kwargs)
    probs = np.asarray(behaviour_probs, dtype=np.float64)
    if probs.shape not in ((n,), (n, n_actions)):
        raise ValueError(
            f"behaviour_probs must have shape ({n},) (the logged actions' probabilities) or ({n}, {n_actions}), "
            f"got {probs.shape}"
        )
    if not np.isfinite(probs).all() or probs.min() < 0 or probs.max() > 1:
        raise ValueError("behaviour_probs must be probabilities in [0, 1]")
    return probs
