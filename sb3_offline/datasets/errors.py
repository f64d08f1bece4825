"""The one exception every loading and validation path raises for bad offline data, and the check of a file's or
a table's keys against the ones understood (a misspelled key is an error naming the intended one)."""

from __future__ import annotations

import difflib
import warnings
from typing import Any

#: prefixes of flattened D4RL keys (``infos/qpos``, ``metadata/algorithm``) that are understood
KNOWN_PREFIXES = ("infos/", "metadata/")


def check_keys(source: str, keys: Any, known: tuple[str, ...], what: str = "key") -> None:
    """Refuse misspelled keys, warn about other unknown ones.

    A key close to a known one (``timeout`` for ``timeouts``) raises :class:`DatasetError` naming the
    intended key; any other unknown key (not under ``infos/`` or ``metadata/``) is ignored with a
    ``UserWarning`` that lists them all.

    :param source: file or object name used in messages
    :param keys: the keys found
    :param known: the keys that are understood
    :param what: "key", "HDF5 group/dataset", ... for messages
    """
    unknown = [str(k) for k in keys if str(k) not in known and not str(k).startswith(KNOWN_PREFIXES)]
    for k in unknown:
        close = difflib.get_close_matches(k, known, n=1, cutoff=0.8)
        if close:
            raise DatasetError(source, k, f"a known {what} (did you mean '{close[0]}'?)", f"unknown {what} '{k}'")
    if unknown:
        warnings.warn(
            f"{source}: ignoring unknown {what}s {sorted(unknown)} (understood: {list(known)})",
            UserWarning,
            stacklevel=3,
        )


class DatasetError(ValueError):
    """The one exception raised for bad offline data, on every loading and validation path.

    The message names the source (a file path, ``"<dict>"`` or ``"<memory>"``), the field, the
    first bad index (``-`` when not applicable), what was expected and what was found. The same
    pieces are available as attributes ``source``, ``field``, ``index``, ``expected``, ``got``.
    """

    def __init__(
        self,
        source: str,
        field: str,
        expected: str,
        got: str,
        index: int | tuple | None = None,
    ) -> None:
        self.source = str(source)
        self.field = str(field)
        self.index = index
        self.expected = str(expected)
        self.got = str(got)
        idx = "-" if index is None else str(index)
        super().__init__(f"{self.source}: field '{self.field}', index {idx}: expected {self.expected}, got {self.got}")
