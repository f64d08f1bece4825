"""JSON descriptions of gymnasium spaces (``Box``, ``Discrete``, ``MultiBinary``, ``MultiDiscrete``), stored in
every dataset file's header so that a file carries its own spaces.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_offline.datasets.errors import DatasetError


def _float_list(a: np.ndarray) -> list:
    """Nested list of floats with +-inf encoded as strings so the JSON is strict."""

    def enc(x: float) -> float | str:
        x = float(x)
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        if math.isnan(x):
            return "nan"
        return x

    flat = [enc(x) for x in np.asarray(a, dtype=np.float64).ravel()]
    return flat


def _float_array(v: Any, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.array([float(x) for x in v], dtype=np.float64)
    return arr.reshape(shape)


def space_to_json(space: spaces.Space | None) -> dict | None:
    """A JSON-serialisable description of a Discrete or Box space (``None`` passes through)."""
    if space is None:
        return None
    if isinstance(space, spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start)}
    if isinstance(space, spaces.Box):
        return {
            "type": "Box",
            "shape": [int(s) for s in space.shape],
            "dtype": np.dtype(space.dtype).name,
            "low": _float_list(space.low),
            "high": _float_list(space.high),
        }
    raise TypeError(f"unsupported space for serialisation: {space!r} (Discrete and Box are supported)")


def space_from_json(desc: Mapping | None, source: str = "<memory>", field: str = "space") -> spaces.Space | None:
    """Inverse of :func:`space_to_json`; raises :class:`DatasetError` for a malformed description."""
    if desc is None:
        return None
    try:
        kind = desc["type"]
        if kind == "Discrete":
            n = int(desc["n"])
            if n <= 0:
                raise ValueError("n must be positive")
            return spaces.Discrete(n, start=int(desc.get("start", 0)))
        if kind == "Box":
            shape = tuple(int(s) for s in desc["shape"])
            low = _float_array(desc["low"], shape)
            high = _float_array(desc["high"], shape)
            dtype = np.dtype(desc.get("dtype", "float32"))
            if dtype.kind not in "fiu":
                raise ValueError(f"dtype {dtype}")
            if dtype.kind in "iu":
                return spaces.Box(low=low.astype(dtype), high=high.astype(dtype), shape=shape, dtype=dtype)
            return spaces.Box(low=low.astype(dtype), high=high.astype(dtype), shape=shape, dtype=dtype)
        raise ValueError(f"unknown space type {kind!r}")
    except DatasetError:
        raise
    except Exception as exc:  # noqa: BLE001 - any malformed description is a data error
        raise DatasetError(source, field, "a Discrete/Box space description", f"{desc!r:.200} ({exc})") from exc


# --------------------------------------------------------------------------------------------
# Helpers for checks
# --------------------------------------------------------------------------------------------
