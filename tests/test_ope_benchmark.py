"""benchmarks/ope/report.py: the validation metrics on constructed cases (not the benchmark's results)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # benchmarks/ is not an installed package
    sys.path.insert(0, str(REPO))

from benchmarks.ope import report  # noqa: E402


def test_regret_at_1_is_zero_for_the_best_pick_and_one_for_a_median_pick():
    truth = np.array([10.0, 20.0, 30.0, 40.0, 50.0])  # best 50, median 30
    assert report.regret_at_1(truth, truth) == 0.0
    assert report.regret_at_1(np.array([0, 0, 9, 0, 0.0]), truth) == pytest.approx(1.0)
    assert report.regret_at_1(-truth, truth) == pytest.approx(2.0)  # picks the worst


def test_spearman_interval_brackets_rho_and_is_degenerate_for_a_perfect_ranking():
    truth = np.arange(12.0)
    rho, low, high = report.spearman_ci(truth + 0.0, truth)
    assert rho == pytest.approx(1.0) and low == pytest.approx(1.0) and high == pytest.approx(1.0)
    rng = np.random.default_rng(0)
    noisy = truth + rng.normal(0, 4, truth.size)
    rho, low, high = report.spearman_ci(noisy, truth)
    assert low <= rho <= high and high - low > 0.1


def _row(steps, seed, true_disc, verdict, behaviour=0.0, value=0.0):
    return {
        "dataset": "lunarlander-discrete-medium-thesis-v0", "alpha": 1.0, "seed": seed, "steps": steps,
        "truth": {"return": true_disc, "discounted": true_disc},
        "estimates": {"fqe": {"value": value}, "td_error": {"value": -value}},
        "check": {"verdict": verdict, "behaviour_value": behaviour, "diff": 0.0, "ci_low": 0.0, "ci_high": 0.0},
        "commit": "abc", "dirty": False, "episodes": 20, "fqe_steps": 10, "fqe_ensemble": 1,
    }  # fmt: skip


def test_the_check_counts_a_false_better_only_beyond_the_seeds_std():
    # the configuration's seeds: truths -10, -12, -11 (std ~0.8) against a logged value of 0: truly worse
    rows = [_row(5, 0, -10.0, "better"), _row(5, 1, -12.0, "not shown"), _row(5, 2, -11.0, "worse")]
    (c,) = report.check_rows(rows)
    assert c["n"] == 3 and c["false_better"] == 1
    assert c["counts"] == {"better": {"worse": 1}, "not shown": {"worse": 1}, "worse": {"worse": 1}}
    # within the std of its seeds a `better` is no false one
    rows = [_row(5, 0, -0.5, "better"), _row(5, 1, 1.0, "worse"), _row(5, 2, -1.0, "worse")]
    assert report.check_rows(rows)[0]["false_better"] == 0


def test_markdown_and_summary_read_the_rows_file(tmp_path):
    rows = [_row(s, seed, float(s + seed), "worse", value=float(s + seed)) for s in (1, 2, 3) for seed in (0, 1)]
    path = tmp_path / "policies.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    text = report.markdown(path)
    assert "6 policies" in text and "| discrete-medium, FQE 0k | FQE | 6 | 1.00 [1.00, 1.00] | 0.00 |" in text
    assert "**discrete-medium, FQE 0k** (6 policies): FQE ρ 1.00" in report.summary(path)
    # a rerun with other FQE settings is scored as its own family, not mixed with the first
    rerun = [{**r, "fqe_steps": 40_000, "estimates": {"fqe": {"value": -r["estimates"]["fqe"]["value"]}}} for r in rows]
    path.write_text("".join(json.dumps(r) + "\n" for r in rows + rerun))
    text = report.markdown(path)
    assert (
        "| discrete-medium, FQE 0k | FQE | 6 | 1.00" in text and "| discrete-medium, FQE 40k | FQE | 6 | -1.00" in text
    )
    assert report.markdown(tmp_path / "none.jsonl").startswith("No OPE benchmark rows yet")
