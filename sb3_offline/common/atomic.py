"""Crash-safe file writes: write a temporary file in the target's folder, fsync it, rename it over the target.

A reader (or a process killed half-way through a save) sees either the old file or the new one, never a
torn one. Temporary names are unique per call (``.<name>.tmp-<pid>-<random>``), so concurrent writers of
the same target do not collide, and :func:`clean_stale_temporaries` removes those left by a killed save.

    with atomic_write("model.zip") as tmp:   # tmp: a Path in the same folder
        write_something(tmp)
    # model.zip is now the new file; on an exception the old one is untouched and tmp is removed
"""

from __future__ import annotations

import contextlib
import os
import secrets
import time
from collections.abc import Iterator
from pathlib import Path

#: marker between the target's name and the unique suffix of its temporary files
TMP_MARKER = ".tmp-"

#: temporary files younger than this (seconds) may belong to a save still running in another process
STALE_AFTER_S = 3600.0


def temporary_path(target: str | os.PathLike[str]) -> Path:
    """A unique, not yet existing temporary path next to ``target`` (same folder, so the rename is atomic).
    The temporary keeps the target's suffix, so libraries that look at it (``.zip``, ``.npz``, ``.csv``) are
    not confused."""
    target = Path(target)
    token = f"{os.getpid()}-{secrets.token_hex(4)}"
    return target.with_name(f".{target.stem}{TMP_MARKER}{token}{target.suffix}")


def _fsync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError):  # not supported on every platform/file system
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def fsync_file(path: str | os.PathLike[str]) -> None:
    """Flushes ``path``'s content to disk."""
    with open(path, "rb") as f:
        os.fsync(f.fileno())


def clean_stale_temporaries(target: str | os.PathLike[str], older_than_s: float = STALE_AFTER_S) -> list[Path]:
    """Removes the temporary files of earlier interrupted saves of ``target`` (older than ``older_than_s``
    seconds, so that a save still running in another process is left alone). Returns the removed paths."""
    target = Path(target)
    removed = []
    if not target.parent.is_dir():
        return removed
    now = time.time()
    for p in target.parent.glob(f".{target.stem}{TMP_MARKER}*{target.suffix}"):
        with contextlib.suppress(OSError):
            if now - p.stat().st_mtime >= older_than_s:
                p.unlink()
                removed.append(p)
    return removed


@contextlib.contextmanager
def atomic_write(target: str | os.PathLike[str], older_than_s: float = STALE_AFTER_S) -> Iterator[Path]:
    """Context manager yielding a temporary path to write; on success the file is fsynced and renamed over
    ``target`` (then the folder is fsynced); on an exception the temporary is removed and ``target`` is left
    as it was. Stale temporaries of ``target`` older than ``older_than_s`` are cleaned first."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    clean_stale_temporaries(target, older_than_s)
    tmp = temporary_path(target)
    try:
        yield tmp
        fsync_file(tmp)
        os.replace(tmp, target)
        _fsync_dir(target.parent)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def atomic_write_text(target: str | os.PathLike[str], text: str, encoding: str = "utf-8") -> None:
    """Writes ``text`` to ``target`` atomically."""
    with atomic_write(target) as tmp:
        tmp.write_text(text, encoding=encoding)


def _temporary_owner(path: Path, target: Path) -> int | None:
    """The pid in a temporary's name ``.<stem>.tmp-<pid>-<hex><suffix>``, None if the name holds none."""
    token = path.name[len(f".{target.stem}{TMP_MARKER}") :].split("-", 1)[0]
    return int(token) if token.isdigit() else None


def _process_running(pid: int) -> bool:
    """Whether process ``pid`` runs on this machine (True when it cannot be told, e.g. on Windows)."""
    if pid == os.getpid() or os.name == "nt":  # os.kill(pid, 0) is not a probe on Windows
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # e.g. PermissionError: it exists, owned by someone else
        return True
    return True


def clean_orphaned_temporaries(target: str | os.PathLike[str], older_than_s: float = STALE_AFTER_S) -> list[Path]:
    """Removes the temporaries of ``target`` left by a killed save: those whose writing process (the pid in
    the name) no longer runs on this machine, whatever their age, and those older than ``older_than_s``.
    A save still running in another process keeps its temporary. Returns the removed paths."""
    target = Path(target)
    removed = clean_stale_temporaries(target, older_than_s)
    if not target.parent.is_dir():
        return removed
    for p in target.parent.glob(f".{target.stem}{TMP_MARKER}*{target.suffix}"):
        pid = _temporary_owner(p, target)
        if pid is not None and not _process_running(pid):
            with contextlib.suppress(OSError):
                p.unlink()
                removed.append(p)
    return removed
