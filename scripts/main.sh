#!/usr/bin/env bash
# The main job (installing what it needs): offline TD4-BC on the HVAC benchmark, both climate zones.
# bash scripts/main.sh [--zones E B] [--steps N]
set -euo pipefail
source "$(dirname "$0")/_env.sh" ""
python scripts/main.py "$@"
