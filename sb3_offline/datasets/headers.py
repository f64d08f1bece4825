"""Pieces shared by the file formats: the JSON header and the assembly of a dataset from loaded parts.

Kept apart from :mod:`.io` so that :mod:`.tabular` and :mod:`.formats` do not import ``io``'s
private helpers.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_offline.datasets.core import OfflineDataset
from sb3_offline.datasets.errors import DatasetError
from sb3_offline.datasets.space_json import space_from_json

#: key of the JSON header in ``.npz`` files and HDF5 attributes
HEADER_KEY = "__sb3_offline__"


def decode_header(raw: Any, source: str) -> dict:
    """Parse a JSON header stored as a string, bytes or a 0-d string array.

    :param raw: the stored value
    :param source: file name used in errors
    :return: the header dict
    """
    try:
        if isinstance(raw, np.ndarray):
            if raw.dtype.kind not in "US" or raw.size != 1:
                raise ValueError(f"dtype {raw.dtype}, shape {raw.shape}")
            raw = raw.reshape(()).item()
        if isinstance(raw, bytes):
            raw = raw.decode("utf-8")
        header = json.loads(raw)
        if not isinstance(header, dict):
            raise ValueError("not a JSON object")
        return header
    except Exception as exc:  # noqa: BLE001
        raise DatasetError(source, HEADER_KEY, "a JSON header string", f"{exc}") from exc


def from_parts(
    arrays: Mapping[str, Any],
    infos: Mapping[str, Any] | None,
    header: Mapping | None,
    source: str,
    observation_space: spaces.Space | None = None,
    action_space: spaces.Space | None = None,
    metadata: Mapping | None = None,
) -> OfflineDataset:
    """Build a dataset from loaded arrays, infos and a header (spaces and metadata).

    :param arrays: per-transition arrays by D4RL key
    :param infos: info arrays by name, or None
    :param header: the decoded header, or None
    :param source: file name used in errors
    :param observation_space: overrides the header's observation space
    :param action_space: overrides the header's action space
    :param metadata: entries added to the header's metadata
    """
    header = header or {}
    meta = header.get("metadata", {}) or {}
    if not isinstance(meta, Mapping):
        raise DatasetError(source, "metadata", "a JSON object", type(meta).__name__)
    meta = dict(meta)
    if metadata:
        meta.update(metadata)
    obs_space = observation_space or space_from_json(header.get("observation_space"), source, "observation_space")
    act_space = action_space or space_from_json(header.get("action_space"), source, "action_space")
    data = dict(arrays)
    if infos:
        data["infos"] = dict(infos)
    data["metadata"] = meta
    return OfflineDataset.from_dict(data, observation_space=obs_space, action_space=act_space, source=source)
