"""Optuna storages for single-machine and many-machine sweeps.

* ``None``: in memory (one process, lost at exit).
* ``*.log`` (or ``journal:PATH``): a journal file, :class:`optuna.storages.JournalStorage`. Safe for
  several processes on one machine (file locks), needs no server. This is the embedded default.
* ``postgresql://``, ``mysql://``, ``sqlite:///``: :class:`optuna.storages.RDBStorage` with a
  heartbeat. Every running trial refreshes its heartbeat every ``heartbeat_interval`` seconds; a
  trial whose heartbeat is older than ``grace_period`` (its worker was killed, its machine
  lost power) is marked ``FAIL`` by the next worker that starts a trial, and
  :class:`optuna.storages.RetryHeartbeatStaleTrialCallback` puts a copy of it (same parameters) back in
  the queue, which the next free worker picks up.

A journal file is one JSON record per line. A worker killed while appending leaves a torn last line; Optuna
reads past it, but the next worker's append glues its record onto the fragment and the study can no longer be
read at all. :func:`check_journal` (run by :func:`make_storage`, under the journal's own lock) therefore
repairs a torn tail before anyone appends (the fragment is cut off, with a warning) and refuses a journal
whose complete lines are not JSON records, naming the file and the line.
"""

from __future__ import annotations

import json
import os
import random
import time
import warnings
from pathlib import Path
from typing import Any

import optuna
from optuna.storages import BaseStorage, JournalStorage, RDBStorage, RetryHeartbeatStaleTrialCallback
from optuna.storages.journal import JournalFileBackend, JournalFileSymlinkLock

RDB_PREFIXES: tuple[str, ...] = ("postgresql", "mysql", "sqlite", "oracle", "mssql")


def is_journal_url(storage: str) -> bool:
    """True for the journal-file spellings: ``path/study.log`` or ``journal:path``."""
    return storage.startswith("journal:") or storage.endswith(".log")


def is_rdb_url(storage: str) -> bool:
    """True for an SQLAlchemy URL such as ``postgresql://user@host:5432/db``."""
    scheme = storage.split("://", 1)[0] if "://" in storage else ""
    return scheme.split("+", 1)[0] in RDB_PREFIXES


def _connect_rdb(url: str, kwargs: dict[str, Any], attempts: int = 5) -> RDBStorage:
    """``RDBStorage(url, **kwargs)``, retried: workers started together on an empty database race on
    ``CREATE TABLE`` (PostgreSQL reports the loser as a unique violation), the retry then finds the tables."""
    from sqlalchemy.exc import SQLAlchemyError

    for attempt in range(attempts):
        try:
            with warnings.catch_warnings():  # heartbeats are "experimental" in Optuna since 2.9
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                return RDBStorage(url, **kwargs)
        except SQLAlchemyError:
            if attempt == attempts - 1:
                raise
            time.sleep(0.5 * (attempt + 1) + random.random())
    raise AssertionError("unreachable")


class JournalError(ValueError):
    """A journal file that is not an Optuna journal (garbage or corrupted lines)."""


def _journal_record(line: bytes) -> bool:
    """True when ``line`` (without its newline) is one JSON object, as Optuna writes them."""
    try:
        return isinstance(json.loads(line), dict)
    except (UnicodeDecodeError, json.JSONDecodeError):
        return False


def check_journal(path: str | os.PathLike, repair: bool = True) -> int:
    """Check an Optuna journal file before it is used; returns the number of bytes cut off (0: intact).

    * a missing or empty file is fine (a new study);
    * every complete line (ending in a newline) must be one JSON object, otherwise :class:`JournalError`
      names the file and the first bad line;
    * a last line without newline is the torn write of a killed worker: a complete JSON object gets its
      newline, anything else is cut off (a :class:`UserWarning` says how many bytes), so that the next
      append starts on a fresh line. With ``repair=False`` a torn tail raises :class:`JournalError` instead.

    The check holds the journal's own lock (``JournalFileSymlinkLock``, the one Optuna's
    :class:`~optuna.storages.journal.JournalFileBackend` takes for every append), so a worker that is
    writing at that moment is never mistaken for a torn line.

    :param path: the journal file
    :param repair: fix a torn last line (default) instead of raising
    :raises JournalError: for garbage lines, or a torn tail with ``repair=False``
    """
    path = Path(path)
    if not path.is_file() or path.stat().st_size == 0:
        return 0
    lock = JournalFileSymlinkLock(str(path))
    lock.acquire()
    try:
        data = path.read_bytes()
        *lines, tail = data.split(b"\n")
        for number, line in enumerate(lines, start=1):
            if not _journal_record(line.rstrip(b"\r")):
                shown = line[:60].decode("utf-8", errors="replace")
                raise JournalError(
                    f"{path}: line {number} of {len(lines) + bool(tail)} is not a JSON record of an Optuna journal "
                    f"(starts with {shown!r}); this file is not a valid journal. Restore it from a copy, or start "
                    "a new study in another file (--storage other.log)"
                )
        if not tail:
            return 0
        if not repair:
            raise JournalError(
                f"{path}: the last line ({len(tail)} bytes) has no newline: a worker was killed while writing it"
            )
        if _journal_record(tail):
            with open(path, "ab") as f:
                f.write(b"\n")
                f.flush()
                os.fsync(f.fileno())
            warnings.warn(f"{path}: completed the last journal record (its newline was missing)", stacklevel=2)
            return 0
        with open(path, "r+b") as f:
            f.truncate(len(data) - len(tail))
            f.flush()
            os.fsync(f.fileno())
        warnings.warn(
            f"{path}: cut off a torn last line of {len(tail)} bytes (a worker was killed while writing it; the "
            "record it was writing is lost, e.g. that trial stays RUNNING), so that the next append cannot "
            "corrupt the journal",
            stacklevel=2,
        )
        return len(tail)
    finally:
        lock.release()


def make_storage(
    storage: str | None,
    heartbeat_interval: int | None = 60,
    grace_period: int | None = None,
    max_retry: int | None = 3,
) -> BaseStorage | None:
    """Build the Optuna storage an ``--storage`` argument names.

    :param storage: ``None``, a journal file path (``.log``) or an RDB URL.
    :param heartbeat_interval: seconds between heartbeats of a running trial (RDB only); ``None``
        or ``0`` disables heartbeats, stale-trial detection and retries.
    :param grace_period: seconds without heartbeat after which a running trial is declared dead;
        defaults to ``2 * heartbeat_interval`` (Optuna's default).
    :param max_retry: how many times a failed (dead) trial is re-queued; ``None`` = unlimited.
    :raises ValueError: for a string that is neither a journal path nor a known database URL.
    :raises JournalError: for a journal file that is not one (see :func:`check_journal`; a torn last line is
        repaired with a warning).
    """
    if storage is None:
        return None
    if is_journal_url(storage):
        path = Path(storage.removeprefix("journal:"))
        path.parent.mkdir(parents=True, exist_ok=True)
        check_journal(path)
        return JournalStorage(JournalFileBackend(str(path)))
    if is_rdb_url(storage):
        kwargs: dict[str, Any] = {}
        if heartbeat_interval:
            kwargs = {
                "heartbeat_interval": int(heartbeat_interval),
                "grace_period": None if grace_period is None else int(grace_period),
                "heartbeat_stale_trial_callback": RetryHeartbeatStaleTrialCallback(max_retry=max_retry),
            }
        return _connect_rdb(storage, kwargs)
    raise ValueError(
        f"--storage {storage!r} is neither a journal file (a path ending in '.log', or 'journal:PATH') "
        f"nor a database URL ({', '.join(p + '://...' for p in RDB_PREFIXES)})"
    )
