"""Results of off-policy evaluation and the episode bootstrap behind their 95 % intervals.

Every estimator reduces the data to per-episode quantities, so one resampling scheme serves all of them:

* ``bootstrap_mean``: a matrix ``values`` (E, n) of per-episode estimates from E fits (E = 1 when there is
  no ensemble). One replicate draws n episodes with replacement *and* one of the E fits uniformly at random
  and takes the mean of that fit's values over the drawn episodes. The interval is the 2.5 / 97.5 percentile
  of the replicates: it holds the sampling noise of the episodes (start states, returns) and the spread
  between fits.
* ``bootstrap_ratio``: the same episode resampling for per-decision weighted importance sampling, whose
  estimate is a sum over time of ratios of episode sums (the normalisation is recomputed per replicate).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

LEVEL = 0.95  #: two-sided level of every interval
DEFAULT_N_BOOTSTRAP = 2000  #: bootstrap replicates unless told otherwise
_CHUNK = 256  #: replicates computed at once (bounds the (chunk, n) temporaries)

VERDICTS = ("better", "not shown", "worse")


@dataclass(frozen=True)
class OPEResult:
    """An off-policy estimate of a policy's value.

    :param value: expected discounted return from the dataset's episode starts (reward units)
    :param ci_low: lower end of the 95 % interval
    :param ci_high: upper end of the 95 % interval
    :param method: ``"fqe"``, ``"wis"`` or ``"dr"``
    :param n_episodes: complete episodes whose starts (and, for IS/DR, whose trajectories) were used
    :param gamma: the discount
    :param ci_method: how the interval was computed, in words
    :param split: the episode split the estimate was fitted on (None: the whole dataset as given)
    :param ensemble_values: the value of each FQE ensemble member (empty for WIS)
    :param details: estimator diagnostics (``coverage_share``, ``ess``, ``min_behaviour_prob``, ...)
    """

    value: float
    ci_low: float
    ci_high: float
    method: str
    n_episodes: int
    gamma: float
    ci_method: str
    split: dict[str, Any] | None = None
    ensemble_values: tuple[float, ...] = ()
    details: dict[str, Any] = field(default_factory=dict, repr=False)

    def __str__(self) -> str:
        return (
            f"{self.method}: {self.value:.4g} [{self.ci_low:.4g}, {self.ci_high:.4g}] "
            f"(95 %, {self.n_episodes} episodes, gamma={self.gamma:g})"
        )


@dataclass(frozen=True)
class OPEComparison:
    """``V(pi) - V(beta)`` with its 95 % interval and a verdict (higher = better).

    :param diff: the estimated difference (reward units)
    :param ci_low: lower end of the 95 % interval
    :param ci_high: upper end
    :param verdict: ``better`` (interval above 0), ``worse`` (below 0) or ``not shown`` (holds 0)
    :param value: the policy's estimate ``V(pi)``
    :param behaviour_value: ``V(beta)``: the logged returns' mean or the controller's FQE estimate
    :param behaviour: ``"logged"`` or the controller's type name
    :param n_episodes: paired episodes
    :param gamma: the discount
    :param ci_method: how the interval was computed
    :param split: the episode split (None: the whole dataset)
    """

    diff: float
    ci_low: float
    ci_high: float
    verdict: str
    value: float
    behaviour_value: float
    behaviour: str
    n_episodes: int
    gamma: float
    ci_method: str
    split: dict[str, Any] | None = None

    def __str__(self) -> str:
        return (
            f"{self.verdict}: V(pi) - V(beta) = {self.diff:+.4g} [{self.ci_low:+.4g}, {self.ci_high:+.4g}] "
            f"(95 %, {self.n_episodes} paired episodes, beta = {self.behaviour})"
        )


def verdict(low: float, high: float, atol: float = 0.0) -> str:
    """``better`` when the interval lies above 0, ``worse`` when below, else ``not shown``; ends within ``atol``
    of 0 (float rounding of the fits) count as 0."""
    if not (math.isfinite(low) and math.isfinite(high)):
        return "not shown"
    if low > atol:
        return "better"
    if high < -atol:
        return "worse"
    return "not shown"


def _percentiles(replicates: np.ndarray) -> tuple[float, float]:
    tail = 100.0 * (1.0 - LEVEL) / 2.0
    low, high = np.percentile(replicates, [tail, 100.0 - tail])
    return float(low), float(high)


def episode_counts(rng: np.random.Generator, n_episodes: int, n_bootstrap: int) -> np.ndarray:
    """How often each episode is drawn in each replicate: int (n_bootstrap, n_episodes), rows summing to n."""
    return rng.multinomial(n_episodes, np.full(n_episodes, 1.0 / n_episodes), size=n_bootstrap)


def bootstrap_mean(values: np.ndarray, n_bootstrap: int = DEFAULT_N_BOOTSTRAP, seed: int = 0) -> tuple[float, float]:
    """95 % percentile interval of the mean of ``values`` (E, n): episodes resampled, one fit drawn per replicate.

    :param values: per-episode estimates of E fits (E, n) (a 1-D array is one fit)
    :param n_bootstrap: replicates
    :param seed: seed of the resampling
    """
    values = np.atleast_2d(np.asarray(values, dtype=np.float64))
    n_fits, n = values.shape
    if n == 0:
        raise ValueError("no episodes to bootstrap")
    rng = np.random.default_rng(seed)
    replicates = np.empty(n_bootstrap)
    for start in range(0, n_bootstrap, _CHUNK):
        size = min(_CHUNK, n_bootstrap - start)
        counts = episode_counts(rng, n, size)
        members = rng.integers(n_fits, size=size)
        replicates[start : start + size] = (counts * values[members]).sum(axis=1) / n
    return _percentiles(replicates)


def ratio_estimate(weights: np.ndarray, weighted_rewards: np.ndarray, discounts: np.ndarray) -> float:
    """``sum_t gamma^t (sum_i w_it r_it) / (sum_i w_it)`` from padded (n, T) arrays; steps whose weights are all
    zero contribute 0."""
    den = weights.sum(axis=0)
    num = weighted_rewards.sum(axis=0)
    safe = np.where(den > 0, den, 1.0)
    return float((discounts * np.where(den > 0, num / safe, 0.0)).sum())


def bootstrap_ratio(
    weights: np.ndarray,
    weighted_rewards: np.ndarray,
    discounts: np.ndarray,
    n_bootstrap: int = DEFAULT_N_BOOTSTRAP,
    seed: int = 0,
) -> tuple[float, float]:
    """95 % percentile interval of :func:`ratio_estimate` with episodes (rows) resampled.

    :param weights: cumulative importance weights (n, T), held at their last value after an episode ends
    :param weighted_rewards: ``weights * rewards`` (n, T), 0 after an episode ends
    :param discounts: ``gamma ** t`` (T,)
    """
    n = weights.shape[0]
    rng = np.random.default_rng(seed)
    replicates = np.empty(n_bootstrap)
    for start in range(0, n_bootstrap, _CHUNK):
        size = min(_CHUNK, n_bootstrap - start)
        counts = episode_counts(rng, n, size).astype(np.float64)
        den = counts @ weights
        num = counts @ weighted_rewards
        safe = np.where(den > 0, den, 1.0)
        replicates[start : start + size] = (np.where(den > 0, num / safe, 0.0) * discounts).sum(axis=1)
    return _percentiles(replicates)


def describe_bootstrap(n_bootstrap: int, n_fits: int, what: str = "FQE") -> str:
    """The interval method in words, for :attr:`OPEResult.ci_method`."""
    text = f"95 % percentile bootstrap over episodes ({n_bootstrap} resamples)"
    if n_fits > 1:
        text += f", each resample drawing one of {n_fits} {what} fits at random"
    return text
