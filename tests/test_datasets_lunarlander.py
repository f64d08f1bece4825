"""The LunarLander benchmark package (``sb3_offline_lunarlander``): its ids, the thesis-matched medium dataset
and the deprecated ``sb3_offline.datasets.lunarlander`` alias."""

import importlib
import importlib.util
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import sb3_offline_lunarlander as lunar
from sb3_offline.datasets import as_dataset, registry
from sb3_offline_lunarlander import generate

REPO = Path(__file__).resolve().parents[1]


def test_deprecated_alias_warns_and_is_the_new_package():
    sys.modules.pop("sb3_offline.datasets.lunarlander", None)
    with pytest.warns(DeprecationWarning, match="sb3_offline_lunarlander"):
        old = importlib.import_module("sb3_offline.datasets.lunarlander")
    assert old.DDQN is lunar.DDQN and old.QualityCheckpoint is lunar.QualityCheckpoint
    assert old.make_datasets is lunar.make_datasets and old.register is lunar.register
    assert old.dataset_id("discrete", "medium") == "lunarlander-discrete-medium-v0"


def test_library_registry_does_not_import_the_benchmark_package():
    # the entry point is loaded on first use of the registry: importing the library alone loads no benchmark code
    code = "import sb3_offline, sb3_offline.datasets, sys; print('sb3_offline_lunarlander' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_thesis_ids_registered_and_sharing_the_default_files_where_the_data_is_the_same():
    ids = registry.list_datasets()
    for variant in lunar.VARIANTS:
        for quality in lunar.QUALITIES:
            assert lunar.dataset_id(variant, quality, thesis=True) in ids
    same = [("discrete", "random"), ("discrete", "expert"), ("continuous", "random"), ("continuous", "expert")]
    same.append(("continuous", "medium"))  # its default already matches the thesis (73.7 vs 70.83)
    for variant, quality in same:
        thesis = registry.dataset_path(lunar.dataset_id(variant, quality, thesis=True), quick=False)
        assert thesis == registry.dataset_path(lunar.dataset_id(variant, quality), quick=False)
    own = registry.dataset_path("lunarlander-discrete-medium-thesis-v0", quick=False)
    assert own.name == "lunarlander-discrete-medium-thesis-v0.npz"
    assert generate.THESIS_MEDIUM_EXPLORATION["discrete"] is None  # calibrated for the agent at hand


def test_thesis_medium_needs_the_default_family_first(tmp_path):
    with pytest.raises(FileNotFoundError, match="make_datasets\\('discrete'\\) first.*lunarlander-discrete-medium.zip"):
        generate.make_thesis_medium("discrete", tmp_path, n_transitions=10)
    with pytest.raises(ValueError, match="variant"):
        generate.make_thesis_medium("hovering", tmp_path)


@pytest.mark.slow
def test_thesis_medium_via_registry_uses_its_exploration_and_the_default_reference_scores(tmp_path, monkeypatch):
    monkeypatch.setenv("SB3_OFFLINE_CACHE", str(tmp_path))
    monkeypatch.setenv("SB3_OFFLINE_QUICK", "1")
    monkeypatch.setenv("SB3_OFFLINE_LUNAR_N", "400")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # a quick agent is far from the thesis's score: warned
        ds = as_dataset("lunarlander-discrete-medium-thesis-v0")
    random, expert = as_dataset("lunarlander-discrete-random-v0"), as_dataset("lunarlander-discrete-expert-v0")
    default = as_dataset("lunarlander-discrete-medium-v0")
    m = ds.metadata
    assert len(ds) == 400 and m["dataset_id"] == "lunarlander-discrete-medium-thesis-v0"
    calib = m["calibration"]  # a bisection over epsilon towards the thesis's score, on the same reference scores
    assert len(calib["trials"]) == generate.QUICK_CALIBRATION_STEPS and calib["target_d4rl"] == 72.2
    first, second = (t["exploration"] for t in calib["trials"][:2])  # halves of (0.1, 1.0)
    assert first == pytest.approx(0.55) and second == pytest.approx(
        0.775 if calib["trials"][0]["d4rl_score"] > 72.2 else 0.325
    )
    for before, after in zip(calib["trials"], calib["trials"][1:]):  # moves towards more or less exploration
        assert (after["exploration"] > before["exploration"]) == (before["d4rl_score"] > 72.2)
    assert m["epsilon"] == calib["exploration"] and 0.1 < m["epsilon"] < 1.0 and default.metadata["epsilon"] == 0.1
    assert m["ref_min_score"] == random.metadata["behavior_score"] == calib["ref_min_score"]
    assert m["ref_max_score"] == expert.metadata["behavior_score"]
    want = 100 * (m["behavior_score"] - m["ref_min_score"]) / (m["ref_max_score"] - m["ref_min_score"])
    assert m["d4rl_score"] == pytest.approx(want)
    assert not np.array_equal(ds.actions, default.actions)  # collected afresh, not a copy
    assert (tmp_path / "quick" / "lunarlander-discrete-medium-thesis-v0.npz.sha256").exists()
    assert (tmp_path / "quick" / "lunarlander-discrete-medium-thesis-summary.json").exists()
    spec = importlib.util.spec_from_file_location("lunar_report", REPO / "benchmarks" / "lunarlander" / "report.py")
    report = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(report)
    text = report.table(tmp_path / "quick")  # the summaries of the family and of the thesis-matched medium
    row = next(line for line in text.splitlines() if "medium-thesis" in line)
    assert f"exploration {m['epsilon']:.3f}" in row and f"| {m['d4rl_score']:.2f} | 72.20 |" in row
