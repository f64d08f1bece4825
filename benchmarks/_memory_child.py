"""The measuring side of ``benchmarks/memory.py`` (run by it in a fresh process; not meant to be run by hand).

    python benchmarks/_memory_child.py DATA.npz ALGO STEPS BATCH_SIZE

Prints one JSON line: the peak RSS after importing torch and sb3_offline (the baseline), after
``load_dataset`` and after ``learn_offline(STEPS)``, from ``resource.getrusage`` and, on Linux, from
``/proc/self/status`` (``VmHWM``) as a cross-check.
"""

from __future__ import annotations

import json
import resource
import sys
import time

import torch as th

from sb3_offline import TD3BC, TD4BC


def peak_rss_bytes() -> int:
    """Peak resident set size of this process so far (``ru_maxrss`` is in KiB on Linux, bytes on macOS)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(peak) if sys.platform == "darwin" else int(peak) * 1024


def vm_hwm_bytes() -> int | None:
    """``VmHWM`` of ``/proc/self/status`` in bytes (Linux), else None."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def measure(path: str, algo_name: str, steps: int, batch_size: int) -> dict:
    th.set_num_threads(1)  # a memory measurement: one thread keeps it cheap on a shared machine
    baseline, baseline_hwm = peak_rss_bytes(), vm_hwm_bytes()
    algo = {"TD3BC": TD3BC, "TD4BC": TD4BC}[algo_name]
    t0 = time.perf_counter()
    model = algo.load_dataset(path, batch_size=batch_size, seed=0, device="cpu")
    loaded = peak_rss_bytes()
    t1 = time.perf_counter()
    model.learn_offline(steps)
    t2 = time.perf_counter()
    return {
        "baseline_bytes": baseline,
        "peak_after_load_bytes": loaded,
        "peak_bytes": peak_rss_bytes(),
        "baseline_vm_hwm_bytes": baseline_hwm,
        "peak_vm_hwm_bytes": vm_hwm_bytes(),
        "load_s": round(t1 - t0, 2),
        "train_s": round(t2 - t1, 2),
        "n_rows": len(model.replay_buffer),
    }


if __name__ == "__main__":
    data, algo_name, steps, batch = sys.argv[1:5]
    print(json.dumps(measure(data, algo_name, int(steps), int(batch))))
