#!/usr/bin/env bash
# The peers' own virtual environment: d3rlpy 2.8 pins its own Gymnasium (1.0.0), so it never shares the project's.
# Usage: bash benchmarks/peers/setup_venv.sh   (creates benchmarks/peers/.venv, git-ignored; ~2 min with a pip cache)
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
VENV="${PEERS_VENV:-$HERE/.venv}"
PY="${PYTHON:-python3}"
if [ ! -x "$VENV/bin/python" ]; then
    "$PY" -m venv "$VENV"
fi
# torch first and pinned (a bare `torch` would resolve to a multi-GB CUDA build), then d3rlpy and its pins
"$VENV/bin/python" -m pip install -q "torch==2.13.0"
"$VENV/bin/python" -m pip install -q "d3rlpy==2.8.1"
# LunarLander needs Box2D: the prebuilt box2d wheel (gymnasium 1.0's [box2d] extra would build box2d-py with swig) and pygame
"$VENV/bin/python" -m pip install -q "box2d==2.3.10" pygame
"$VENV/bin/python" -c "import d3rlpy, gymnasium; print('d3rlpy', d3rlpy.__version__, 'gymnasium', gymnasium.__version__)"
