"""Comparisons over seeds: paired per-seed t intervals, Welch against published numbers, verdicts."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from sb3_offline.common.compare import paired, welch


def test_paired_interval_is_the_t_interval_of_the_per_seed_differences():
    a = {0: 10.0, 1: 12.0, 2: 11.0, 3: 13.0, 4: 9.0}
    b = {0: 9.0, 1: 10.5, 2: 10.0, 3: 12.5, 4: 8.0, 7: 100.0}  # seed 7 has no partner: not used
    c = paired(a, b)
    d = np.array([1.0, 1.5, 1.0, 0.5, 1.0])
    half = stats.t.ppf(0.975, 4) * d.std(ddof=1) / np.sqrt(5)
    assert (c.n, c.method) == (5, "paired t")
    assert c.diff == pytest.approx(d.mean()) and c.low == pytest.approx(d.mean() - half)
    assert c.high == pytest.approx(d.mean() + half) and c.verdict == "beats"
    assert paired(b, a).verdict == "loses"


def test_a_difference_inside_the_seeds_spread_is_a_tie_even_when_its_mean_is_positive():
    # the claims issue's case: +1.48 on average, 3 of 5 seeds above the baseline
    ours = {0: 4.0, 1: -1.0, 2: 5.0, 3: -2.5, 4: 1.9}
    c = paired(ours, {s: 0.0 for s in ours})
    assert c.diff == pytest.approx(1.48) and c.verdict == "ties" and c.low < 0 < c.high
    assert "ties" in c.sentence("FTC", "PI-CONST") and "n = 5" in c.sentence("FTC", "PI-CONST")


def test_one_seed_has_no_interval_and_no_verdict():
    c = paired({0: 3.0}, {0: 1.0})
    assert c.n == 1 and c.verdict == "–" and "no interval" in c.cell()
    assert paired({0: 1.0}, {1: 2.0}) is None  # nothing to pair


def test_a_baseline_of_one_seed_is_a_constant():
    c = paired({0: 1.0, 1: 2.0, 2: 3.0}, {0: 1.0})
    assert c.method == "t vs constant" and c.n == 3 and c.diff == pytest.approx(1.0)


def test_welch_against_published_mean_and_std():
    ours = [20.0, 22.0, 24.0, 26.0, 28.0]
    c = welch(ours, 34.72, 1.33, n_b=5)
    va, vb = np.var(ours, ddof=1) / 5, 1.33**2 / 5
    df = (va + vb) ** 2 / (va**2 / 4 + vb**2 / 4)
    half = stats.t.ppf(0.975, df) * np.sqrt(va + vb)
    assert c.diff == pytest.approx(24.0 - 34.72) and c.high == pytest.approx(c.diff + half)
    assert c.verdict == "loses" and c.sample == "n = 5 vs 5"
    assert welch([30.0, 40.0, 35.0], 34.72, 1.33).verdict == "ties"


def test_welch_of_two_samples_uses_the_second_samples_own_spread():
    from sb3_offline.common.compare import welch_samples

    a, b = [10.0, 11.0, 12.0, 13.0, 14.0], [1.0, 2.0, 3.0]
    c = welch_samples(a, b)
    assert c.diff == pytest.approx(10.0) and c.n_b == 3 and c.verdict == "beats"
    assert c.high - c.low == pytest.approx(welch(a, 2.0, 1.0, n_b=3).high - welch(a, 2.0, 1.0, n_b=3).low)
    assert welch_samples(a, [1.0]).verdict == "–"
