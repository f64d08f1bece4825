"""Files of datasets on disk: atomic writes, clean-up of interrupted saves, checksums and locks.

Every dataset writer goes through :func:`dataset_write` (a temporary file in the target's folder,
fsynced and renamed over the target, from :mod:`sb3_offline.common.atomic`). Temporaries left by a
killed save are removed by the next save or load of the same file (:func:`clean_interrupted`):
those whose writing process no longer exists at once, any other after
:data:`~sb3_offline.common.atomic.STALE_AFTER_S`.

The registry cache uses :func:`write_checksum` / :func:`verify_checksum` (``<file>.sha256``
sidecars) and :func:`cache_lock` (a :mod:`filelock` lock file ``<file>.lock``; filelock >= 3.13
for ``is_singleton``) so that concurrent processes generate a dataset once.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import time
from collections.abc import Iterator
from pathlib import Path

from filelock import FileLock

from sb3_offline.common.atomic import STALE_AFTER_S, TMP_MARKER, atomic_write, atomic_write_text

CACHE_ENV = "SB3_OFFLINE_CACHE"

#: the writer's process id inside a temporary name ``.<stem>.tmp-<pid>-<token><suffix>``
_PID_RE = re.compile(re.escape(TMP_MARKER) + r"(\d+)-")


def cache_root() -> Path:
    """The dataset cache directory: ``$SB3_OFFLINE_CACHE`` or ``~/.cache/sb3_offline``."""
    return Path(os.environ.get(CACHE_ENV) or Path.home() / ".cache" / "sb3_offline").expanduser()


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    except OSError:
        return True
    return True


def writer_alive(tmp: str | os.PathLike) -> bool:
    """True when the process named in a temporary's name (``...tmp-<pid>-...``) still runs (or the name
    carries no pid).

    :param tmp: a temporary file name from :func:`sb3_offline.common.atomic.temporary_path`
    """
    m = _PID_RE.search(Path(tmp).name)
    return m is None or _pid_alive(int(m.group(1)))


def temporaries(target: str | os.PathLike) -> list[Path]:
    """The temporary files of saves of ``target`` (finished or not) present in its folder.

    :param target: the final file name
    :return: paths named ``.<stem>.tmp-<pid>-<token><suffix>`` next to ``target``
    """
    target = Path(target)
    if not target.parent.is_dir():
        return []
    return sorted(target.parent.glob(f".{target.stem}{TMP_MARKER}*{target.suffix}"))


def clean_interrupted(target: str | os.PathLike, older_than_s: float = STALE_AFTER_S) -> list[Path]:
    """Remove temporaries of interrupted saves of ``target``: those whose writer process is gone, and
    any older than ``older_than_s`` seconds. Never raises (a read-only folder is left as it is).

    :param target: the final file name
    :param older_than_s: age (seconds) after which a temporary is stale even if its pid is in use
    :return: the removed paths
    """
    removed = []
    now = time.time()
    for p in temporaries(target):
        with contextlib.suppress(OSError):
            if not writer_alive(p) or now - p.stat().st_mtime >= older_than_s:
                p.unlink()
                removed.append(p)
    return removed


@contextlib.contextmanager
def dataset_write(target: str | os.PathLike) -> Iterator[Path]:
    """Atomic write of one dataset file: cleans interrupted saves of ``target``, then yields a
    temporary path in the same folder that is fsynced and renamed onto ``target`` on success.

    :param target: the final file name
    """
    clean_interrupted(target)
    with atomic_write(target) as tmp:
        yield tmp


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    """Hex sha256 of a file.

    :param path: the file
    :param chunk: bytes read at a time
    """
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def checksum_path(path: str | os.PathLike) -> Path:
    """``<path>.sha256``."""
    path = Path(path)
    return path.with_name(path.name + ".sha256")


def write_checksum(path: str | os.PathLike) -> str:
    """Write ``<path>.sha256`` (``"<hex>  <name>"``) atomically, under a unique temporary name (safe
    when several processes write it at once), and return the digest.

    :param path: the file to checksum
    """
    path = Path(path)
    digest = sha256_file(path)
    atomic_write_text(checksum_path(path), f"{digest}  {path.name}\n")
    return digest


def verify_checksum(path: str | os.PathLike) -> bool:
    """True when ``path`` and its ``.sha256`` sidecar exist and the digest matches.

    :param path: the file to check
    """
    path = Path(path)
    side = checksum_path(path)
    if not path.is_file() or not side.is_file():
        return False
    try:
        expected = side.read_text().split()[0]
    except (OSError, IndexError, UnicodeDecodeError):
        return False
    return sha256_file(path) == expected


def cache_lock(path: str | os.PathLike, timeout_s: float = -1) -> FileLock:
    """An inter-process lock for generating ``path`` (lock file ``<path>.lock``). Re-entrant inside
    one process (the same lock object is returned for the same path).

    :param path: the cached file the lock protects
    :param timeout_s: seconds to wait for it (``-1``: forever)
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return FileLock(str(path.with_name(path.name + ".lock")), timeout=timeout_s, is_singleton=True)
