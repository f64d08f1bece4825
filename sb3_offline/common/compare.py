"""Comparisons over seeds, as the reports state them: a difference, its 95 % interval, and a verdict.

Two runs trained with the same seeds are compared by their paired per-seed differences ``d_s = a_s - b_s`` (the
same data order, the same evaluation episodes): the interval is Student's t, ``mean(d) ± t_{0.975, n-1} sd(d) /
sqrt(n)`` with ``sd`` the sample standard deviation (ddof 1). A baseline with fewer seeds than the runs (the
quick protocol's single FQI seed) is compared as a constant, its mean. The thesis publishes only a mean and a
std of 5 seeds, so ours vs the thesis is Welch's t interval on the two means (the thesis's std read as a sample
std). The verdict reads the interval with higher = better: ``beats`` when it lies above 0, ``loses`` when below,
``ties`` when it holds 0; with fewer than 2 pairs there is no interval and no verdict.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

LEVEL = 0.95  # two-sided confidence level of every interval


@dataclass(frozen=True)
class Comparison:
    """``a - b`` over ``n`` pairs (or ``n`` vs ``n_b`` runs for Welch), with its interval.

    :param diff: mean difference (a's units: D4RL points, or return per episode)
    :param low: lower end of the 95 % interval (nan when ``n < 2``)
    :param high: upper end
    :param n: pairs (paired t, against a constant) or a's runs (Welch)
    :param method: ``paired t``, ``t vs constant`` or ``Welch t``
    :param n_b: b's runs (Welch only)
    """

    diff: float
    low: float
    high: float
    n: int
    method: str
    n_b: int | None = None

    @property
    def verdict(self) -> str:
        """``beats`` / ``ties`` / ``loses`` (higher is better), or ``–`` without an interval."""
        if not (math.isfinite(self.low) and math.isfinite(self.high)):
            return "–"
        if self.low > 0:
            return "beats"
        if self.high < 0:
            return "loses"
        return "ties"

    @property
    def sample(self) -> str:
        """``n = 5`` or ``n = 5 vs 5``."""
        return f"n = {self.n}" if self.n_b is None else f"n = {self.n} vs {self.n_b}"

    def interval(self, digits: int = 2) -> str:
        """``+1.48 [-2.1, +5.0]`` (no bracket without an interval)."""
        if self.verdict == "–":
            return f"{self.diff:+.{digits}f}"
        return f"{self.diff:+.{digits}f} [{self.low:+.{digits}f}, {self.high:+.{digits}f}]"

    def cell(self, digits: int = 2) -> str:
        """A table cell: ``ties: +1.48 [-2.10, +5.06], n = 5``."""
        if self.verdict == "–":
            return f"{self.interval(digits)}, {self.sample} (no interval)"
        return f"{self.verdict}: {self.interval(digits)}, {self.sample}"

    def sentence(self, a: str, b: str, digits: int = 2) -> str:
        """``A ties B (a - b = +1.48 [-2.10, +5.06], 95 % paired t, n = 5)``."""
        if self.verdict == "–":
            return f"{a} vs {b}: {self.interval(digits)} ({self.sample}: too few seeds for an interval)"
        return f"{a} {self.verdict} {b} (difference {self.interval(digits)}, 95 % {self.method}, {self.sample})"


def _t_interval(diffs: np.ndarray, method: str) -> Comparison:
    n = int(diffs.size)
    mean = float(diffs.mean()) if n else float("nan")
    if n < 2:
        return Comparison(mean, float("nan"), float("nan"), n, method)
    half = float(stats.t.ppf(0.5 + LEVEL / 2, n - 1) * diffs.std(ddof=1) / math.sqrt(n))
    return Comparison(mean, mean - half, mean + half, n, method)


def paired(a: Mapping[int, float], b: Mapping[int, float]) -> Comparison | None:
    """``a - b`` over the seeds both have (``{seed: value}``); a ``b`` with a single seed while ``a`` has more is
    taken as a constant (its value). None when they share no seed and ``b`` is not a single value."""
    a = {s: float(v) for s, v in a.items() if v is not None and math.isfinite(v)}
    b = {s: float(v) for s, v in b.items() if v is not None and math.isfinite(v)}
    common = sorted(set(a) & set(b))
    if len(b) == 1 and len(a) > 1:
        (value,) = b.values()
        return _t_interval(np.asarray([a[s] - value for s in sorted(a)]), "t vs constant")
    if not common:
        return None
    return _t_interval(np.asarray([a[s] - b[s] for s in common]), "paired t")


def welch(a: Sequence[float], mean_b: float, std_b: float, n_b: int = 5) -> Comparison:
    """``mean(a) - mean_b`` with Welch's interval, b known by its mean and (sample) std over ``n_b`` runs."""
    values = np.asarray([v for v in a if v is not None and math.isfinite(v)], dtype=float)
    n = int(values.size)
    diff = float(values.mean() - mean_b) if n else float("nan")
    if n < 2:
        return Comparison(diff, float("nan"), float("nan"), n, "Welch t", n_b)
    va, vb = values.var(ddof=1) / n, std_b**2 / n_b
    se = math.sqrt(va + vb)
    if se == 0:
        return Comparison(diff, diff, diff, n, "Welch t", n_b)
    df = (va + vb) ** 2 / (va**2 / (n - 1) + vb**2 / (n_b - 1))
    half = float(stats.t.ppf(0.5 + LEVEL / 2, df) * se)
    return Comparison(diff, diff - half, diff + half, n, "Welch t", n_b)


def welch_samples(a: Sequence[float], b: Sequence[float]) -> Comparison:
    """``mean(a) - mean(b)`` of two independent samples (other algorithms: no seed pairs), Welch's interval."""
    values = np.asarray([v for v in b if v is not None and math.isfinite(v)], dtype=float)
    if values.size < 2:
        return Comparison(float(np.mean(a) - values.mean()) if values.size else float("nan"), float("nan"),
                          float("nan"), len(a), "Welch t", int(values.size))  # fmt: skip
    return welch(a, float(values.mean()), float(values.std(ddof=1)), n_b=int(values.size))
