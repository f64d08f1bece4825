"""Peak memory of ``load_dataset`` + a few gradient steps, against the size of the raw arrays.

The target (issue 8): peak RSS <= 1.3 x the raw arrays + the baseline of importing torch and the package.

1. This process (numpy only, so that it stays small) writes a D4RL-layout ``.npz`` of ``--rows`` transitions
   chunk by chunk (``--obs-dim`` float32 observations; ``--act-dim`` float32 actions in [-1, 1] for TD3BC,
   or int64 actions out of ``--act-dim`` for TD4BC), unless ``--data`` names one.
2. ``benchmarks/_memory_child.py`` runs in a fresh process: it imports torch and sb3_offline, records its
   peak RSS (``resource.getrusage``: the *baseline*), runs ``load_dataset(path)`` + ``learn_offline(--steps)``
   and records the peak again. Linux carries ``ru_maxrss`` across ``exec`` from the parent, which is why the
   parent never holds the data nor torch; ``VmHWM`` (which is not carried) is reported as a cross-check.

    python benchmarks/memory.py                              # 5M x 17 (HalfCheetah-sized, 830 MB raw), TD3BC
    python benchmarks/memory.py --rows 500000 --algo TD4BC   # quick: well under a minute on a 2-core CPU

Prints one JSON line and writes it to ``benchmarks/results/runs/<UTC timestamp>/memory.json`` (untracked),
or to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np

#: issue 8's target: peak RSS <= TARGET_RATIO x raw arrays + the import baseline
TARGET_RATIO = 1.3
#: rows generated and written per chunk (keeps this process small: ~70 MB for 17-dim observations)
GEN_CHUNK = 1_000_000
HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
MB = 1e6  # decimal megabytes, as the issue quotes them
FIELDS = ("observations", "next_observations", "actions", "rewards", "terminals", "timeouts")


def _chunk(field: str, chunk: int, n: int, obs_dim: int, act_dim: int, discrete: bool, seed: int) -> np.ndarray:
    """Rows of one field for one chunk, from an RNG seeded by (seed, field, chunk): each field can be written on
    its own. 1 % terminals; 0.1 % time-outs (never on a terminal)."""
    rng = np.random.default_rng([seed, FIELDS.index(field), chunk])
    if field in ("observations", "next_observations"):
        return rng.standard_normal((n, obs_dim), dtype=np.float32)
    if field == "actions":
        return rng.integers(0, act_dim, n) if discrete else rng.uniform(-1.0, 1.0, (n, act_dim)).astype(np.float32)
    if field == "rewards":
        return rng.standard_normal(n, dtype=np.float32)
    if field == "terminals":
        return rng.random(n) < 0.01
    terminals = _chunk("terminals", chunk, n, obs_dim, act_dim, discrete, seed)
    return ~terminals & (rng.random(n) < 0.001)


def write_dataset(path: Path, rows: int, obs_dim: int, act_dim: int, discrete: bool, seed: int = 0) -> int:
    """Writes a random D4RL-layout ``.npz`` (uncompressed, one member per field, streamed chunk by chunk) and
    returns the size of its arrays in bytes."""
    total = 0
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as archive:
        for field in FIELDS:
            first = _chunk(field, 0, 1, obs_dim, act_dim, discrete, seed)
            shape = (rows, *first.shape[1:])
            header = {"descr": np.lib.format.dtype_to_descr(first.dtype), "fortran_order": False, "shape": shape}
            with archive.open(f"{field}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array_header_1_0(member, header)
                for chunk, start in enumerate(range(0, rows, GEN_CHUNK)):
                    values = _chunk(field, chunk, min(GEN_CHUNK, rows - start), obs_dim, act_dim, discrete, seed)
                    member.write(values.tobytes())
                    total += values.nbytes
    return total


def _mb(value: int | None) -> float | None:
    return None if value is None else round(value / MB, 1)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rows", type=int, default=5_000_000, help="transitions (default 5M)")
    parser.add_argument("--obs-dim", type=int, default=17, help="observation size (default 17, HalfCheetah)")
    parser.add_argument("--act-dim", type=int, default=6, help="action size (TD3BC) or number of actions (TD4BC)")
    parser.add_argument("--algo", choices=("TD3BC", "TD4BC"), default="TD3BC")
    parser.add_argument("--steps", type=int, default=100, help="gradient steps after loading (default 100)")
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--data", type=Path, default=None, help="an existing .npz to load instead of generating one")
    parser.add_argument("--out", type=Path, default=None, help="where to write the JSON (default: a run folder)")
    args = parser.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="sb3_offline_memory_") as tmp:
        if args.data is None:
            path = Path(tmp) / "data.npz"
            raw = write_dataset(path, args.rows, args.obs_dim, args.act_dim, discrete=args.algo == "TD4BC")
        else:
            path = args.data
            with np.load(path, allow_pickle=False) as z:
                raw = int(sum(z[k].nbytes for k in z.files if k in FIELDS))
        command = [sys.executable, str(HERE / "_memory_child.py"), str(path), args.algo, str(args.steps)]
        command.append(str(args.batch_size))
        done = subprocess.run(command, check=True, capture_output=True, text=True, env=dict(os.environ))
        measured = json.loads(done.stdout.strip().splitlines()[-1])

    extra = measured["peak_bytes"] - measured["baseline_bytes"]
    result = {
        "benchmark": "memory",
        "algo": args.algo,
        "rows": measured["n_rows"],
        "obs_dim": args.obs_dim,
        "act_dim": args.act_dim,
        "steps": args.steps,
        "raw_arrays_mb": round(raw / MB, 1),
        "baseline_mb": round(measured["baseline_bytes"] / MB, 1),
        "peak_after_load_mb": round(measured["peak_after_load_bytes"] / MB, 1),
        "peak_mb": round(measured["peak_bytes"] / MB, 1),
        "peak_minus_baseline_over_raw": round(extra / raw, 3),
        "vm_hwm_baseline_mb": _mb(measured["baseline_vm_hwm_bytes"]),
        "vm_hwm_peak_mb": _mb(measured["peak_vm_hwm_bytes"]),
        "target_ratio": TARGET_RATIO,
        "meets_target": extra <= TARGET_RATIO * raw,
        "load_s": measured["load_s"],
        "train_s": measured["train_s"],
        "python": platform.python_version(),
        "machine": platform.machine(),
        "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    out = args.out or RESULTS / "runs" / time.strftime("%Y%m%dT%H%M%SZ", time.gmtime()) / "memory.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result))
    print(f"wrote {out}", file=sys.stderr)
    return result


if __name__ == "__main__":
    main()
