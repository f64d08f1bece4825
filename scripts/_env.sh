#!/usr/bin/env bash
# Shared set-up: a virtual environment in .venv, then `pip install torch==2.13.0` pinned and first, then this
# package. Which torch build that is depends on the package index: a CPU-only build where the index serves
# one (e.g. PyTorch's CPU index, or a local mirror of it, configured through pip's index-url), otherwise
# whatever the index gives for that version (on PyPI for Linux: the CUDA build, several GB).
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
    echo "[setup] installing torch==2.13.0 (a CPU build only if your package index serves one: see scripts/_env.sh), then sb3-offline${1:+[$1]}"
    python -m pip install -q --upgrade pip
    python -m pip install -q "torch==2.13.0"
    if [ -n "${1:-}" ]; then python -m pip install -q -e "$ROOT[$1]"; else python -m pip install -q -e "$ROOT"; fi
    touch "$STAMP"
fi
cd "$ROOT"
