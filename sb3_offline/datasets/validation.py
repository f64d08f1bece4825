"""Validation and coercion of dataset fields: the one exception type loaders raise (:class:`DatasetError`),
key checks, and the numeric / bool / mask / metadata coercions :class:`~.core.OfflineDataset` applies.
"""

from __future__ import annotations

import difflib
import json
import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np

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


# --------------------------------------------------------------------------------------------
# Spaces <-> JSON (never pickles)
# --------------------------------------------------------------------------------------------


def _first_bad(mask: np.ndarray) -> int | tuple:
    """Index (int for 1-D, tuple otherwise) of the first True entry of ``mask``."""
    idx = np.argwhere(mask)[0]
    return int(idx[0]) if idx.size == 1 else tuple(int(i) for i in idx)


def _as_numeric(source: str, field: str, value: Any) -> np.ndarray:
    try:
        arr = np.asarray(value)
    except Exception as exc:  # noqa: BLE001
        raise DatasetError(source, field, "an array", f"{type(value).__name__} ({exc})") from exc
    if arr.dtype.kind not in "biuf":
        raise DatasetError(source, field, "a numeric or boolean array", f"dtype {arr.dtype}")
    return arr


def _f32(arr: np.ndarray) -> np.ndarray:
    """Contiguous float32 copy; values beyond float32 range become inf (caught by the finite check)."""
    with np.errstate(over="ignore", invalid="ignore"):
        return np.ascontiguousarray(arr, dtype=np.float32)


#: rows per chunk of the finite check: its boolean temporaries stay small next to millions of rows
_FINITE_CHUNK_ROWS = 65_536


def _check_finite(source: str, field: str, arr: np.ndarray) -> None:
    if arr.dtype.kind == "f":
        for start in range(0, max(len(arr), 1) if arr.ndim else 1, _FINITE_CHUNK_ROWS):
            part = arr[start : start + _FINITE_CHUNK_ROWS] if arr.ndim else arr
            bad = ~np.isfinite(part)
            if bad.any():
                i = _first_bad(bad)
                # a 0-d array's index is () (no row to offset)
                i = (i + start) if isinstance(i, int) else (i[0] + start, *i[1:]) if i else i
                raise DatasetError(source, field, "finite values", f"{arr[i].item()!r}", index=i)


def _to_bool(source: str, field: str, value: Any, n: int) -> np.ndarray:
    arr = _as_numeric(source, field, value)
    if arr.ndim == 2 and arr.shape[1] == 1:
        arr = arr[:, 0]
    if arr.shape != (n,):
        raise DatasetError(source, field, f"shape ({n},)", f"shape {arr.shape}")
    if arr.dtype.kind != "b":
        bad = ~((arr == 0) | (arr == 1))
        if bad.any():
            i = _first_bad(bad)
            raise DatasetError(source, field, "boolean values (bool, or 0/1)", f"{arr[i]!r}", index=i)
        arr = arr != 0
    return np.ascontiguousarray(arr, dtype=bool)


def _to_masks(source: str, field: str, value: Any, n: int) -> np.ndarray:
    """Bool ``(n, n_actions)`` masks from bool or 0/1 values."""
    masks = _as_numeric(source, field, value)
    if masks.ndim != 2 or masks.shape[0] != n or masks.shape[1] == 0:
        raise DatasetError(source, field, f"shape ({n}, n_actions)", f"shape {masks.shape}")
    if masks.dtype.kind != "b":
        bad = ~((masks == 0) | (masks == 1))
        if bad.any():
            i = _first_bad(bad)
            raise DatasetError(source, field, "boolean values", f"{masks[i]!r}", index=i)
        masks = masks != 0
    return np.ascontiguousarray(masks, dtype=bool)


def _json_check(source: str, metadata: Any) -> dict:
    if metadata is None:
        return {}
    if not isinstance(metadata, Mapping):
        raise DatasetError(source, "metadata", "a dict", type(metadata).__name__)
    try:
        return json.loads(json.dumps(dict(metadata), allow_nan=False))
    except (TypeError, ValueError) as exc:
        raise DatasetError(source, "metadata", "a JSON-serialisable dict", str(exc)) from exc


# --------------------------------------------------------------------------------------------
# The dataset
# --------------------------------------------------------------------------------------------
