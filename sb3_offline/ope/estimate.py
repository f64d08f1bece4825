"""The public estimators: :func:`evaluate`, :func:`evaluate_many` and the deployment check :func:`compare`."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

from sb3_offline.datasets import OfflineDataset
from sb3_offline.ope import fqe, importance
from sb3_offline.ope.policy import coerce_dataset, complete_episodes, discounted_returns, policy_view, resolve_gamma
from sb3_offline.ope.result import (
    DEFAULT_N_BOOTSTRAP,
    OPEComparison,
    OPEResult,
    bootstrap_mean,
    bootstrap_ratio,
    describe_bootstrap,
    ratio_estimate,
    verdict,
)

METHODS = ("fqe", "wis", "dr")
#: the held-out share of episodes :func:`evaluate_many` and :func:`compare` fit on by default
DEFAULT_VAL_FRACTION = 0.2
#: relative float rounding of two fits: interval ends closer to 0 than this times the values' scale count as 0
ROUNDING = 1e-6


def episode_split(
    dataset: Any, val_fraction: float = DEFAULT_VAL_FRACTION, seed: int = 0
) -> tuple[OfflineDataset, OfflineDataset, dict[str, Any]]:
    """``OfflineDataset.split`` by whole episodes: ``(train, held_out, record)``; train the policies on ``train``.

    :param dataset: anything ``as_dataset`` accepts
    :param val_fraction: share of the episodes held out
    :param seed: seed of the split (``OfflineDataset.split``'s)
    :return: the two datasets and a JSON-able record of the split (stored in results as ``split``)
    """
    data = coerce_dataset(dataset)
    train, val = data.split(val_fraction, seed)
    record = {
        "val_fraction": float(val_fraction),
        "seed": int(seed),
        "n_train_episodes": int(train.n_episodes),
        "n_val_episodes": int(val.n_episodes),
        "n_val_transitions": len(val),
        "val_fingerprint": val.fingerprint(),
    }
    return train, val, record


def _held_out(data: OfflineDataset, val_fraction: float | None, seed: int) -> tuple[OfflineDataset, dict | None]:
    if val_fraction is None:
        return data, None
    _, val, record = episode_split(data, val_fraction, seed)
    return val, record


def _check_method(method: str, data: OfflineDataset) -> None:
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if method in ("wis", "dr") and not data.is_discrete:
        raise ValueError(
            f"method {method!r} needs discrete actions (importance ratios of a behaviour classifier); the dataset "
            f"has continuous actions {data.action_space}: use method='fqe'"
        )


def evaluate(
    model: Any,
    dataset: Any,
    method: str = "fqe",
    n_steps: int | None = None,
    gamma: float | None = None,
    seed: int = 0,
    *,
    stochastic: bool = False,
    val_fraction: float | None = None,
    split_seed: int = 0,
    n_bootstrap: int = DEFAULT_N_BOOTSTRAP,
    behaviour_probs: Any = None,
    behaviour_kwargs: dict[str, Any] | None = None,
    min_behaviour_prob: float = importance.DEFAULT_MIN_BEHAVIOUR_PROB,
    coverage_threshold: float = importance.DEFAULT_COVERAGE_THRESHOLD,
    coverage_warn: float = importance.DEFAULT_COVERAGE_WARN,
    **fqe_kwargs: Any,
) -> OPEResult:
    """Off-policy estimate of ``model``'s expected discounted return from the dataset's episode starts.

    :param model: TD3BC / TD4BC, or any object with SB3's ``predict``; evaluated as deployed
        (``predict(deterministic=True)``) unless ``stochastic``
    :param dataset: evaluation data (anything ``as_dataset`` accepts): held-out episodes, ideally
    :param method: ``"fqe"``, ``"wis"`` or ``"dr"`` (the last two: discrete actions only)
    :param n_steps: FQE gradient steps per fit (default :class:`~sb3_offline.ope.fqe.FQEConfig`'s)
    :param gamma: discount (default: the model's ``gamma``)
    :param seed: seed of the fits, the behaviour model and the bootstrap
    :param stochastic: evaluate the policy's action distribution (TD4BC: the masked softmax)
    :param val_fraction: if given, evaluate on that share of held-out episodes (``episode_split``)
    :param split_seed: seed of that split
    :param n_bootstrap: bootstrap replicates of the interval
    :param behaviour_probs: known ``beta`` (wis/dr): (N,) for the logged actions or (N, n); default: a BC fit
    :param behaviour_kwargs: settings of :func:`~sb3_offline.ope.importance.fit_behaviour`
    :param min_behaviour_prob: lower clip of ``beta(a|s)`` in the ratios
    :param coverage_threshold: ``beta(a|s)`` below it is "little probability" for the coverage warning
    :param coverage_warn: warn when the policy puts more than this share of its mass on such actions
    :param fqe_kwargs: other :class:`~sb3_offline.ope.fqe.FQEConfig` fields (``n_ensemble``, ``net_arch``, ...)
    """
    data = coerce_dataset(dataset, model)
    _check_method(method, data)
    data, split = _held_out(data, val_fraction, split_seed)
    gamma = resolve_gamma(model, gamma)
    bounds = complete_episodes(data)
    view = policy_view(model, data, stochastic)
    details: dict[str, Any] = {"stochastic": bool(stochastic)}
    critics, fd = None, None
    if method in ("fqe", "dr"):
        cfg = fqe.FQEConfig.from_kwargs(n_steps, **fqe_kwargs)
        fd = fqe.fit_data(model, data, view)
        critics = fqe.fit_single(fd, cfg, gamma, seed)
        details["fqe"] = cfg
    if method == "fqe":
        values = fqe.values_single(critics, fd, bounds[:, 0])
        return _mean_result(values, "fqe", gamma, n_bootstrap, seed, split, details)
    actions = data.actions.astype(np.int64).reshape(-1)
    beta = importance.behaviour_probabilities(data, behaviour_probs, view.masks, seed, **(behaviour_kwargs or {}))
    rows = np.concatenate([np.arange(a, b) for a, b in bounds])
    if beta.ndim == 2:
        share = importance.coverage_share(view.at_obs, beta, rows, coverage_threshold)
        details["coverage_share"] = share
        importance.warn_coverage(share, coverage_threshold, coverage_warn, method, min_behaviour_prob)
    rho = importance.ratios(view.at_obs, importance.behaviour_of_logged(beta, actions), actions, min_behaviour_prob)
    rewards = data.rewards.astype(np.float64)
    details["min_behaviour_prob"] = min_behaviour_prob
    details["ess"] = importance.effective_sample_size(importance.cumulative_weights(rho, bounds)[bounds[:, 1] - 1])
    if method == "wis":
        weights, weighted_rewards, discounts = importance.wis_arrays(rewards, rho, bounds, gamma)
        dead = np.flatnonzero(weights.sum(axis=0) <= 0)
        if dead.size:
            warnings.warn(
                f"wis: from step {int(dead[0])} on no episode's logged actions agree with the evaluated policy (every "
                "importance weight is 0): the rewards after it are ignored and the estimate is unreliable",
                importance.CoverageWarning,
                stacklevel=2,
            )
        low, high = bootstrap_ratio(weights, weighted_rewards, discounts, n_bootstrap, seed)
        value = ratio_estimate(weights, weighted_rewards, discounts)
        ci = describe_bootstrap(n_bootstrap, 1) + " (weights renormalised per resample)"
        return OPEResult(value, low, high, "wis", len(bounds), gamma, ci, split, (), details)
    tables = fqe.critic_tables(critics, fd)
    truncated = data.timeouts & ~data.terminals
    values = np.stack(
        [
            importance.dr_per_episode(rewards, rho, bounds, gamma, q, v, vn, truncated)
            for q, v, vn in zip(tables["q_sa"], tables["v"], tables["v_next"])
        ]
    )
    return _mean_result(values, "dr", gamma, n_bootstrap, seed, split, details)


def _mean_result(
    values: np.ndarray, method: str, gamma: float, n_bootstrap: int, seed: int, split: dict | None, details: dict
) -> OPEResult:
    """An :class:`OPEResult` from per-episode estimates (E, n) of E fits."""
    low, high = bootstrap_mean(values, n_bootstrap, seed)
    ci = describe_bootstrap(n_bootstrap, values.shape[0], "FQE")
    ensemble = tuple(float(v) for v in values.mean(axis=1))
    return OPEResult(float(values.mean()), low, high, method, values.shape[1], gamma, ci, split, ensemble, details)


def _stacked_values(
    models: Sequence[Any],
    data: OfflineDataset,
    gammas: Sequence[float],
    stochastic: bool,
    cfg: fqe.FQEConfig,
    seed: int,
) -> np.ndarray:
    """FQE start-state values of K policies fitted in one graph: (K, E, n_episodes)."""
    bounds = complete_episodes(data)
    fds = [fqe.fit_data(m, data, policy_view(m, data, stochastic)) for m in models]
    critics = fqe.fit_stacked(fds, cfg, gammas, seed)
    return fqe.values_stacked(critics, fds, bounds[:, 0])


def evaluate_many(
    models: Sequence[Any],
    dataset: Any,
    n_steps: int | None = None,
    gamma: float | None = None,
    seed: int = 0,
    *,
    stochastic: bool = False,
    val_fraction: float | None = DEFAULT_VAL_FRACTION,
    split_seed: int = 0,
    n_bootstrap: int = DEFAULT_N_BOOTSTRAP,
    **fqe_kwargs: Any,
) -> list[OPEResult]:
    """FQE of K policies, their K x ``n_ensemble`` critics trained as one graph (``sb3_offline.multi.batched``).

    Each result equals ``evaluate(models[k], held_out, "fqe", n_steps, gamma, seed, ...)`` up to float rounding.
    By default the critics are fitted on ``val_fraction`` held-out episodes of ``episode_split(dataset,
    val_fraction, split_seed)`` (train the policies on its ``train`` part); ``val_fraction=None`` uses the
    dataset as given. The split is recorded in each result's ``split``.
    """
    if len(models) == 0:
        raise ValueError("evaluate_many needs at least one model")
    data = coerce_dataset(dataset, models[0])
    for m in models[1:]:
        coerce_dataset(data, m)
    data, split = _held_out(data, val_fraction, split_seed)
    gammas = [resolve_gamma(m, gamma) for m in models]
    cfg = fqe.FQEConfig.from_kwargs(n_steps, **fqe_kwargs)
    values = _stacked_values(models, data, gammas, stochastic, cfg, seed)
    details = {"stochastic": bool(stochastic), "fqe": cfg, "batched": len(models)}
    return [
        _mean_result(values[k], "fqe", gammas[k], n_bootstrap, seed, split, dict(details)) for k in range(len(models))
    ]


def compare(
    model: Any,
    behaviour: Any,
    dataset: Any,
    n_steps: int | None = None,
    gamma: float | None = None,
    seed: int = 0,
    *,
    stochastic: bool = False,
    val_fraction: float | None = DEFAULT_VAL_FRACTION,
    split_seed: int = 0,
    n_bootstrap: int = DEFAULT_N_BOOTSTRAP,
    **fqe_kwargs: Any,
) -> OPEComparison:
    """Deployment check: ``V(pi) - V(beta)`` on the held-out episodes, paired per episode, with a verdict.

    :param model: the policy to deploy (evaluated by FQE from each episode's start)
    :param behaviour: ``"logged"`` (or None): the data's own policy, valued by each episode's discounted return;
        or a controller with ``predict``, valued by FQE with the same seeds (paired fits)
    :param dataset: the data; by default the ``val_fraction`` held-out episodes are used (see
        :func:`evaluate_many`), ``val_fraction=None`` uses it as given
    :return: an :class:`~sb3_offline.ope.result.OPEComparison`; verdict ``better`` when the 95 % interval lies
        above 0, ``worse`` below, else ``not shown``
    """
    data = coerce_dataset(dataset, model)
    data, split = _held_out(data, val_fraction, split_seed)
    gamma = resolve_gamma(model, gamma)
    bounds = complete_episodes(data)
    cfg = fqe.FQEConfig.from_kwargs(n_steps, **fqe_kwargs)
    if behaviour is None or (isinstance(behaviour, str) and behaviour == "logged"):
        view = policy_view(model, data, stochastic)
        fd = fqe.fit_data(model, data, view)
        v_pi = fqe.values_single(fqe.fit_single(fd, cfg, gamma, seed), fd, bounds[:, 0])
        v_beta = discounted_returns(data, bounds, gamma)[None, :]
        truncated = int((data.timeouts & ~data.terminals)[bounds[:, 1] - 1].sum())
        if truncated:
            warnings.warn(
                f"compare: {truncated} of {len(bounds)} held-out episodes end in a time-out; their logged returns stop "
                "there while FQE bootstraps beyond it, so V(pi) - V(beta) is biased for them",
                UserWarning,
                stacklevel=2,
            )
        name = "logged"
    elif isinstance(behaviour, str):
        raise ValueError(f"behaviour must be 'logged', None or a controller with predict, got {behaviour!r}")
    else:
        coerce_dataset(data, behaviour)
        both = _stacked_values([model, behaviour], data, [gamma, gamma], stochastic, cfg, seed)
        v_pi, v_beta = both[0], both[1]
        name = type(behaviour).__name__
    diffs = v_pi - v_beta
    low, high = bootstrap_mean(diffs, n_bootstrap, seed)
    ci = describe_bootstrap(n_bootstrap, diffs.shape[0], "FQE") + ", paired per episode"
    return OPEComparison(
        diff=float(diffs.mean()),
        ci_low=low,
        ci_high=high,
        verdict=verdict(low, high, ROUNDING * max(1.0, float(np.abs(v_pi).max()), float(np.abs(v_beta).max()))),
        value=float(v_pi.mean()),
        behaviour_value=float(v_beta.mean()),
        behaviour=name,
        n_episodes=len(bounds),
        gamma=gamma,
        ci_method=ci,
        split=split,
    )
