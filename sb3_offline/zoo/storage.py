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
"""

from __future__ import annotations

import random
import time
import warnings
from pathlib import Path
from typing import Any

import optuna
from optuna.storages import BaseStorage, JournalStorage, RDBStorage, RetryHeartbeatStaleTrialCallback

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
    """
    if storage is None:
        return None
    if is_journal_url(storage):
        path = Path(storage.removeprefix("journal:"))
        path.parent.mkdir(parents=True, exist_ok=True)
        return JournalStorage(optuna.storages.journal.JournalFileBackend(str(path)))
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
