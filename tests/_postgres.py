"""A real PostgreSQL server for the tests that need one (benchmarks/sweeps/distributed_sweep.py starts it).

Under ``CI=true`` a missing server is a failure, never a skip: CI installs and runs it.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path
from types import ModuleType

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "sweeps" / "distributed_sweep.py"


def sweep_module() -> ModuleType:
    """``benchmarks/sweeps/distributed_sweep.py`` as a module (its ``PostgresServer``, ``ensure_postgres``)."""
    spec = importlib.util.spec_from_file_location("distributed_sweep", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses resolve annotations through sys.modules
    spec.loader.exec_module(module)
    return module


def require_postgres(sweep: ModuleType, what: str) -> None:
    """Installs / finds PostgreSQL's server binaries, or fails (CI) / skips (elsewhere) naming ``what``."""
    try:
        sweep.ensure_postgres()
    except sweep.PostgresUnavailable as error:
        if os.environ.get("CI", "").lower() in ("true", "1"):
            pytest.fail(f"CI must run {what}: {error}")
        pytest.skip(str(error))
