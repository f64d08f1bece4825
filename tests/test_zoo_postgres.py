"""A real PostgreSQL server, two concurrent sweep workers on one study, and a worker killed mid-trial.

Runs ``benchmarks/sweeps/distributed_sweep.py``'s experiments (which install PostgreSQL from Debian's
packages when it is missing and the test runs as root). Under ``CI=true`` a missing server is a
failure, never a skip.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests._postgres import require_postgres, sweep_module


@pytest.mark.slow
def test_distributed_sweep_on_real_postgres(tmp_path: Path) -> None:
    sweep = sweep_module()
    require_postgres(sweep, "the PostgreSQL sweep test")
    with sweep.sweep_environment(tmp_path) as setup:
        concurrent = sweep.run_concurrent(setup, trials_per_worker=3, n_workers=2)
        killed = sweep.run_kill_and_recover(setup)
    assert sweep.check(concurrent, killed) == []
    assert concurrent.finished == 6 and concurrent.duplicate_param_sets == 0 and concurrent.workers_seen == 2
    assert killed.killed_state == "FAIL" and killed.retry_state == "COMPLETE" and killed.same_params
    assert killed.finished_total == 8
