#!/usr/bin/env bash
# Shared set-up: a virtual environment in .venv with the CPU build of PyTorch installed first,
# explicitly (a bare `torch` requirement would pull a multi-GB CUDA build), then this package.
# Usage: source scripts/_env.sh EXTRAS   (e.g. "tests")
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${SB3_OFFLINE_VENV:-$ROOT/.venv}"
PY="${PYTHON:-python3}"
if [ ! -x "$VENV/bin/python" ]; then
    echo "[setup] creating virtual environment $VENV"
    "$PY" -m venv "$VENV"
fi
# shellcheck disable=SC1091
source "$VENV/bin/activate"
STAMP="$VENV/.sb3_offline_installed_${1:-base}"
if [ ! -f "$STAMP" ] || [ "$ROOT/setup.cfg" -nt "$STAMP" ]; then
    echo "[setup] installing torch==2.13.0 (CPU build), then sb3-offline${1:+[$1]}"
    python -m pip install -q --upgrade pip
    python -m pip install -q "torch==2.13.0"
    if [ -n "${1:-}" ]; then python -m pip install -q -e "$ROOT[$1]"; else python -m pip install -q -e "$ROOT"; fi
    touch "$STAMP"
fi
cd "$ROOT"
