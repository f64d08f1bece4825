"""How many CPU threads torch should use: never more than the cores that are idle.

Torch's default (one intra-op thread per physical core) is the fastest choice on an idle machine, but on a
busy one its OpenMP threads spin in barriers waiting for each other on cores that other processes hold: on
a 2-core machine with a competing 2-thread job, the thesis-sized TD4-BC update ran at 2.5 gradient steps/s
with 2 threads against 33.5 with one (issue 9). ``"auto"`` therefore asks the operating system how many
cores are free (``os.sched_getaffinity``/``os.cpu_count`` minus the 1-minute load average, not counting
this process's own work) and uses at most that many, and at least one.

An explicit choice always wins: ``OMP_NUM_THREADS`` in the environment, or a ``torch.set_num_threads``
call made by the user before training, leaves torch's setting alone; an integer is applied as given.

    from sb3_offline.common.threads import set_num_threads
    set_num_threads("auto")   # returns the number of threads now in use
"""

from __future__ import annotations

import math
import numbers
import os
import time
from collections.abc import Mapping

import torch as th

#: what ``num_threads`` may be: ``"auto"``, a positive number of threads, or ``None`` (leave torch alone)
ThreadsArg = int | str | None

#: environment variables by which a user fixes the number of OpenMP / MKL threads explicitly
THREAD_ENV_VARS: tuple[str, ...] = ("OMP_NUM_THREADS", "MKL_NUM_THREADS")

#: torch's thread count when this module was imported (sb3_offline's import): torch's own default unless the
#: user changed it before importing the package
_TORCH_DEFAULT: int = th.get_num_threads()
#: the last count :func:`set_num_threads` applied (``None``: never); a different current count means the user
#: called ``torch.set_num_threads`` since, which is then respected
_last_applied: int | None = None
#: wall and CPU clocks at import, to estimate this process's own share of the load average
_IMPORT_WALL_S: float = time.monotonic()
_IMPORT_CPU_S: float = time.process_time()
#: the load average is an exponentially damped mean over one minute (Linux ``loadavg``: 60 s window)
LOAD_WINDOW_S = 60.0
#: multiply-adds of the largest matrix product of one update (batch x fan-in x fan-out) up to which one thread
#: is as fast as two: measured with ``benchmarks/threads.py --mode small`` on an idle-ish 2-core CPU (TD4BC,
#: batch 256): 128-128 nets 328 vs 333 steps/s (1 vs 2 threads, -1.5 %), 64-64 -3.8 %, 32-32 -2.0 %, while
#: 256-256 nets ran 172 vs 229 steps/s (-25 %)
SMALL_MATMUL_MACS = 256 * 128 * 128


def available_cores() -> int:
    """CPU cores this process may run on (``sched_getaffinity`` where it exists, else ``os.cpu_count``)."""
    if hasattr(os, "sched_getaffinity"):
        return max(len(os.sched_getaffinity(0)), 1)
    return max(os.cpu_count() or 1, 1)


def load_average() -> float | None:
    """The 1-minute load average (runnable processes), ``None`` where the OS does not report one (Windows)."""
    try:
        return float(os.getloadavg()[0])
    except (AttributeError, OSError):
        return None


def own_load() -> float:
    """Estimate of this process's own contribution to the 1-minute load average: its CPU time divided by its
    lifetime, the lifetime counted as at least :data:`LOAD_WINDOW_S` (a process that has run for 5 s at 100 %
    adds about 5/60 to the load average). The time before this module's import is counted as busy (the
    interpreter start and the import of torch are CPU bound)."""
    lifetime = time.monotonic() - _IMPORT_WALL_S + _IMPORT_CPU_S
    return time.process_time() / max(lifetime, LOAD_WINDOW_S)


def idle_cores(cores: int | None = None, load: float | None = None, own: float | None = None) -> float:
    """Cores not used by other processes: ``cores - (load - own)``, clipped to ``[0, cores]``.

    :param cores: cores available to this process (default :func:`available_cores`)
    :param load: the 1-minute load average (default :func:`load_average`; unknown counts as idle)
    :param own: this process's share of ``load`` (default :func:`own_load`)
    :return: idle cores (a real number: load averages are fractional)
    """
    cores = available_cores() if cores is None else int(cores)
    load = load_average() if load is None else float(load)
    if load is None or not math.isfinite(load):
        return float(cores)
    own = own_load() if own is None else float(own)
    others = max(load - min(max(own, 0.0), load), 0.0)
    return min(max(cores - others, 0.0), float(cores))


def largest_matmul_macs(module: th.nn.Module, batch_size: int) -> int:
    """Multiply-adds of the largest matrix product in one forward pass of ``module`` on ``batch_size`` rows:
    ``batch_size`` x the element count of its largest 2-D weight (``out x in``).

    :param module: the policy (actor and critics)
    :param batch_size: rows per update
    """
    sizes = [p.numel() for p in module.parameters() if p.dim() == 2]
    return int(batch_size) * max(sizes, default=0)


def choose_num_threads(
    requested: ThreadsArg = "auto",
    matmul_macs: int | None = None,
    cores: int | None = None,
    load: float | None = None,
    own: float | None = None,
    environ: Mapping[str, str] | None = None,
    current: int | None = None,
) -> int | None:
    """The number of torch threads to use, or ``None`` to leave torch's setting as it is.

    * an ``int`` (or a digit string such as ``"2"``): that number (must be >= 1);
    * ``None``: ``None``;
    * ``"auto"``: ``None`` if ``OMP_NUM_THREADS``/``MKL_NUM_THREADS`` is set or torch's thread count was
      changed by someone else since the import (an explicit user choice); otherwise the idle cores
      (:func:`idle_cores`, rounded to the nearest integer), at least 1 and at most torch's default; and 1
      when ``matmul_macs`` is at most :data:`SMALL_MATMUL_MACS` (a small network gains nothing from more).

    :param requested: ``"auto"``, a positive integer or ``None``
    :param matmul_macs: the update's largest matrix product (:func:`largest_matmul_macs`); ``None``: unknown
    :param cores: cores available (default :func:`available_cores`), for tests
    :param load: 1-minute load average (default :func:`load_average`), for tests
    :param own: this process's share of the load (default :func:`own_load`), for tests
    :param environ: environment variables (default ``os.environ``), for tests
    :param current: torch's current thread count (default ``torch.get_num_threads()``), for tests
    :raises ValueError: for anything else
    """
    if requested is None:
        return None
    if isinstance(requested, str) and requested.strip().isdigit():
        requested = int(requested)
    if isinstance(requested, bool) or not isinstance(requested, numbers.Integral | str):
        raise ValueError(f"num_threads must be 'auto', a positive integer or None, got {requested!r}")
    if isinstance(requested, numbers.Integral):
        requested = int(requested)
        if requested < 1:
            raise ValueError(f"num_threads must be >= 1, got {requested}")
        return requested
    if requested.strip().lower() != "auto":
        raise ValueError(f"num_threads must be 'auto', a positive integer or None, got {requested!r}")
    environ = os.environ if environ is None else environ
    if any(environ.get(name, "").strip() for name in THREAD_ENV_VARS):
        return None
    current = th.get_num_threads() if current is None else int(current)
    if current not in (_TORCH_DEFAULT, _last_applied):
        return None  # torch.set_num_threads was called by the user: their choice
    if matmul_macs is not None and matmul_macs <= SMALL_MATMUL_MACS:
        return 1
    cores = available_cores() if cores is None else int(cores)
    idle = idle_cores(cores, load, own)
    return int(min(max(math.floor(idle + 0.5), 1), max(_TORCH_DEFAULT, 1), cores))


def set_num_threads(
    requested: ThreadsArg = "auto", module: th.nn.Module | None = None, batch_size: int = 256, **kwargs: object
) -> int:
    """Apply :func:`choose_num_threads` to torch (``torch.set_num_threads``); returns the count now in use.

    :param requested: ``"auto"`` (never more threads than idle cores; an explicit user choice is kept),
        a positive integer, or ``None`` (leave torch alone)
    :param module: the networks to train, if known: small ones get one thread (see :data:`SMALL_MATMUL_MACS`)
    :param batch_size: rows per update, with ``module``
    :param kwargs: passed to :func:`choose_num_threads` (for tests)
    """
    global _last_applied
    macs = None if module is None else largest_matmul_macs(module, batch_size)
    chosen = choose_num_threads(requested, macs, **kwargs)  # type: ignore[arg-type]
    if chosen is not None and chosen != th.get_num_threads():
        th.set_num_threads(chosen)
    if chosen is not None:
        _last_applied = chosen
    return th.get_num_threads()


def add_threads_argument(parser: object, default: str = "auto") -> None:
    """Add ``--threads {auto,N}`` to an ``argparse`` parser (the scripts' and benchmarks' common option).

    :param parser: an :class:`argparse.ArgumentParser`
    :param default: the default value (``"auto"``)
    """
    parser.add_argument(  # type: ignore[attr-defined]
        "--threads",
        default=default,
        help=f"torch CPU threads (default {default}): 'auto' = at most the idle cores (see "
        "sb3_offline.common.threads; OMP_NUM_THREADS wins if set), or a number",
    )
