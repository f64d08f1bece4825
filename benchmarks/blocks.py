"""Generated blocks in markdown files: the text between a begin and an end marker line is written by a
command from committed results, and a test checks that it still is what the command would write.

A README or a doc quotes results only inside such blocks (or quotes a block), so that every number and every
comparison it states can be rebuilt from the rows it came from.
"""

from __future__ import annotations

import os
from pathlib import Path

from sb3_offline.common.atomic import atomic_write_text


def _locate(text: str, begin: str, end: str, where: str) -> tuple[str, str, str]:
    if text.count(begin) != 1 or text.count(end) != 1 or text.index(begin) > text.index(end):
        raise ValueError(f"{where}: expected one {begin!r} line followed by one {end!r} line")
    head, rest = text.split(begin, 1)
    body, tail = rest.split(end, 1)
    return head, body, tail


def read_block(path: str | os.PathLike[str], begin: str, end: str) -> str:
    """The text between ``begin`` and ``end`` in the file (ValueError naming the file when they are not there
    once each, in order)."""
    return _locate(Path(path).read_text(), begin, end, str(path))[1]


def write_block(path: str | os.PathLike[str], begin: str, end: str, body: str) -> Path:
    """Replaces the text between ``begin`` and ``end`` with ``body`` (atomically; the rest of the file is kept)."""
    path = Path(path)
    head, _, tail = _locate(path.read_text(), begin, end, str(path))
    atomic_write_text(path, head + begin + "\n\n" + body.strip("\n") + "\n\n" + end + tail)
    return path


def same_block(path: str | os.PathLike[str], begin: str, end: str, body: str) -> bool:
    """Whether the file's block is ``body`` (surrounding blank lines aside)."""
    return read_block(path, begin, end).strip("\n") == body.strip("\n")
