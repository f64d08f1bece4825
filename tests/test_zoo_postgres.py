"""A real PostgreSQL server, two concurrent sweep workers on one study, and a worker killed mid-trial.

Runs ``benchmarks/sweeps/distributed_sweep.py``'s experiments (which install PostgreSQL from Debian's
packages when it is missing and the test runs as root). Under ``CI=true`` a missing server is a
failure, never a skip.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path
from types import ModuleType

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "sweeps" / "distributed_sweep.py"


def _load_script() -> ModuleType:
    spec = importlib.util.spec_from_file_location("distributed_sweep", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses resolve annotations through sys.modules
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_distributed_sweep_on_real_postgres(tmp_path: Path) -> None:
    sweep = _load_script()
    try:
        sweep.ensure_postgres()
    except sweep.PostgresUnavailable as error:
        if os.environ.get("CI", "").lower() in ("true", "1"):
            pytest.fail(f"CI must run the PostgreSQL sweep test: {error}")
        pytest.skip(str(error))
    with sweep.sweep_environment(tmp_path) as setup:
        concurrent = sweep.run_concurrent(setup, trials_per_worker=3, n_workers=2)
        killed = sweep.run_kill_and_recover(setup)
    assert sweep.check(concurrent, killed) == []
    assert concurrent.finished == 6 and concurrent.duplicate_param_sets == 0 and concurrent.workers_seen == 2
    assert killed.killed_state == "FAIL" and killed.retry_state == "COMPLETE" and killed.same_params
    assert killed.finished_total == 8
