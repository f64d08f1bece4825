#!/usr/bin/env bash
# Start N Optuna sweep workers on this machine against one shared study; run it on every machine.
#
#   benchmarks/sweeps/postgres_sweep.sh STORAGE STUDY N_WORKERS [sb3-offline-zoo train flags...]
#
#   STORAGE    postgresql://USER:PASSWORD@DBHOST:5432/DB  (many machines; heartbeat + retry of dead trials)
#              or logs/study.log                          (one machine; journal file, no server)
#   STUDY      study name, identical on every machine
#   N_WORKERS  worker processes on this machine (one per core is a good start: they use 1 thread each)
#
# Example (the thesis grid, 18 trials in all, shared by every worker of every machine):
#   benchmarks/sweeps/postgres_sweep.sh postgresql://optuna:secret@db:5432/optuna td4bc-lunar-grid 4 \
#       --algo td4bc --env LunarLander-v3 --conf-file hyperparams/td4bc.yml -n 100000 \
#       --sampler grid --n-trials 18 --n-evaluations 10 --eval-episodes 10
#
# Worker logs: logs/sweep-workers/<host>-<i>.log. Each worker gets its own --seed (host hash + index) so
# random/TPE samplers of different workers do not propose the same points; the grid sampler is seeded
# identically on purpose (trial number k -> grid point k). Extra flags go to `sb3-offline-zoo train`.
set -euo pipefail
if [ "$#" -lt 3 ]; then
    sed -n '2,21p' "$0" | sed 's/^# \{0,1\}//'
    exit 2
fi
STORAGE="$1"; STUDY="$2"; N_WORKERS="$3"; shift 3
cd "$(dirname "$0")/../.."
PYTHON="${PYTHON:-python}"
HOST="$(hostname)"
BASE_SEED=$(( $(printf '%s' "$HOST" | cksum | cut -d' ' -f1) % 100000 * 100 ))
LOGDIR="${SWEEP_LOG_DIR:-logs/sweep-workers}"
mkdir -p "$LOGDIR"

# Create the schema and the study once (idempotent) so that workers do not race on CREATE TABLE.
for attempt in 1 2 3; do
    if "$PYTHON" - "$STORAGE" "$STUDY" <<'PY'
import sys

import optuna

from sb3_offline.zoo.storage import make_storage

optuna.create_study(storage=make_storage(sys.argv[1]), study_name=sys.argv[2], direction="maximize",
                    load_if_exists=True)
PY
    then break; fi
    [ "$attempt" = 3 ] && { echo "could not create study $STUDY in $STORAGE" >&2; exit 1; }
    sleep $(( attempt * 2 ))
done

pids=()
for i in $(seq 0 $(( N_WORKERS - 1 ))); do
    OMP_NUM_THREADS=1 "$PYTHON" -m sb3_offline.zoo train -optimize --storage "$STORAGE" --study-name "$STUDY" \
        --seed $(( BASE_SEED + i )) --num-threads 1 --no-optim-plots "$@" > "$LOGDIR/$HOST-$i.log" 2>&1 &
    pids+=("$!")
    echo "worker $i: pid ${pids[-1]}, log $LOGDIR/$HOST-$i.log"
done
status=0
for pid in "${pids[@]}"; do wait "$pid" || status=1; done
exit "$status"
