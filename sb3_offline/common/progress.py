"""Progress that reaches logs: plain lines at a steady interval, with rate and ETA.

Rich/tqdm bars draw nothing useful when stdout is a file, a pipe or CI. :class:`ProgressLog` writes one
plain line every ``interval_s`` seconds (and one at the end) through the stdlib logger
``sb3_offline.progress``, so the caller's logging configuration decides where it goes. When no handler is
configured anywhere, lines go to ``stderr`` so that a plain ``python script.py > log`` still shows them.

    with ProgressLog(total=50_000, desc="offline TD4-BC", unit="steps") as p:
        for _ in range(50_000):
            ...
            p.update()
"""

from __future__ import annotations

import logging
import math
import sys
import time
from typing import Any

LOGGER_NAME = "sb3_offline.progress"

#: seconds between two progress lines unless told otherwise (steady, not per item)
DEFAULT_INTERVAL_S = 10.0


def get_progress_logger() -> logging.Logger:
    """The ``sb3_offline.progress`` logger; gets a ``stderr`` handler at INFO level if nothing is configured
    (neither on it nor on the root logger), so progress is never silently dropped."""
    logger = logging.getLogger(LOGGER_NAME)
    if not logger.handlers and not logging.getLogger().handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("[%(asctime)s] %(message)s", "%H:%M:%S"))
        logger.addHandler(handler)
        logger.setLevel(logging.INFO)
        logger.propagate = False
    return logger


def format_duration(seconds: float) -> str:
    """``3725.4`` -> ``"1h02m05s"``; ``"?"`` for an unknown (inf/nan) duration."""
    if not math.isfinite(seconds):
        return "?"
    seconds = int(round(max(seconds, 0.0)))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    if h:
        return f"{h}h{m:02d}m{s:02d}s"
    if m:
        return f"{m}m{s:02d}s"
    return f"{s}s"


class ProgressLog:
    """Counts work done out of ``total`` and logs ``desc: done/total unit (pct), rate unit/s, ETA`` lines.

    :param total: amount of work (items, steps, days, ...); ``None`` when unknown (no percentage, no ETA)
    :param desc: what is being done, e.g. ``"generating hvac-E-fqi-2016-v0"``
    :param unit: name of one item of work
    :param interval_s: seconds between two lines (the first line comes after ``interval_s`` too; a
        ``start`` line is logged at once)
    :param logger: where lines go (default :func:`get_progress_logger`)
    :param clock: time source in seconds (for tests)
    """

    def __init__(
        self,
        total: int | None,
        desc: str,
        unit: str = "it",
        interval_s: float = DEFAULT_INTERVAL_S,
        logger: logging.Logger | None = None,
        clock: Any = time.monotonic,
    ) -> None:
        if interval_s < 0 or not math.isfinite(interval_s):
            raise ValueError(f"interval_s must be a finite number >= 0, got {interval_s!r}")
        self.total = None if total is None else int(total)
        self.desc = desc
        self.unit = unit
        self.interval_s = float(interval_s)
        self.logger = logger if logger is not None else get_progress_logger()
        self._clock = clock
        self.n = 0
        self._t0 = self._clock()
        self._last = self._t0
        self._closed = False
        self.logger.info("%s: started%s", self.desc, f" ({self.total} {self.unit})" if self.total else "")

    def line(self) -> str:
        """The current progress line (without logging it)."""
        elapsed = max(self._clock() - self._t0, 1e-9)
        rate = self.n / elapsed
        if self.total:
            eta = (self.total - self.n) / rate if rate > 0 else math.inf
            return (
                f"{self.desc}: {self.n}/{self.total} {self.unit} ({100.0 * self.n / self.total:.1f}%), "
                f"{rate:.1f} {self.unit}/s, elapsed {format_duration(elapsed)}, ETA {format_duration(eta)}"
            )
        return f"{self.desc}: {self.n} {self.unit}, {rate:.1f} {self.unit}/s, elapsed {format_duration(elapsed)}"

    def update(self, n: int = 1) -> None:
        """Adds ``n`` items of work; logs a line when ``interval_s`` has passed since the last one."""
        self.n += int(n)
        now = self._clock()
        if now - self._last >= self.interval_s:
            self._last = now
            self.logger.info("%s", self.line())

    def close(self) -> None:
        """Logs the final line (once)."""
        if not self._closed:
            self._closed = True
            elapsed = self._clock() - self._t0
            self.logger.info("%s: done, %s in %s", self.desc, f"{self.n} {self.unit}", format_duration(elapsed))

    def __enter__(self) -> ProgressLog:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
