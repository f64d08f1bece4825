#!/usr/bin/env bash
# Runs the whole test suite (installing what it needs): bash scripts/test.sh [pytest args]
set -euo pipefail
source "$(dirname "$0")/_env.sh" tests
ruff check sb3_offline sb3_offline_lunarlander hvac_gym tests benchmarks scripts
ruff format --check sb3_offline sb3_offline_lunarlander hvac_gym tests benchmarks scripts
python -m pytest -n 2 "$@"
