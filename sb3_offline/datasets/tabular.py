"""Tabular logs (CSV, parquet, pandas DataFrame) <-> :class:`OfflineDataset`.

Two ways in:

* :func:`from_table` with an explicit column mapping, for logs as they arrive from a building
  management system: one row per time step ``(s_t, a_t, r_t)``, an episode column (e.g. the day)
  and a time column (e.g. the step of the day). Rows are sorted by (episode, time);
  ``next_observations`` are the next row's observation in the same episode.
* the default layout written by :func:`save_table` (``obs_0..``, ``next_obs_0..``, ``action`` or
  ``action_0..``, ``reward``, ``terminal``, ``timeout``, ``mask_0..``, ``info.<name>``), which
  round-trips exactly (CSV floats are written with 17 significant digits; spaces and metadata go
  to a ``<file>.meta.json`` sidecar for CSV and to the schema metadata for parquet).
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_offline.datasets.core import DatasetError, OfflineDataset
from sb3_offline.datasets.io import _from_parts, _header_decode, atomic_path

PARQUET_META_KEY = b"sb3_offline"


def _sorted_prefix(columns: Sequence[str], prefix: str) -> list[str]:
    pat = re.compile(rf"^{re.escape(prefix)}(\d+)$")
    found = [(int(m.group(1)), c) for c in columns if (m := pat.match(str(c)))]
    return [c for _, c in sorted(found)]


def to_dataframe(ds: OfflineDataset) -> Any:
    """The default column layout as a pandas DataFrame (observations flattened to ``obs_<i>``)."""
    import pandas as pd

    n = len(ds)
    cols: dict[str, np.ndarray] = {}
    flat = ds.observations.reshape(n, -1)
    nflat = ds.next_observations.reshape(n, -1)
    for i in range(flat.shape[1]):
        cols[f"obs_{i}"] = flat[:, i]
    for i in range(nflat.shape[1]):
        cols[f"next_obs_{i}"] = nflat[:, i]
    if ds.actions.ndim == 1:
        cols["action"] = ds.actions
    else:
        for i in range(ds.actions.shape[1]):
            cols[f"action_{i}"] = ds.actions[:, i]
    cols["reward"] = ds.rewards
    cols["terminal"] = ds.terminals
    cols["timeout"] = ds.timeouts
    if ds.action_masks is not None:
        for i in range(ds.action_masks.shape[1]):
            cols[f"mask_{i}"] = ds.action_masks[:, i]
    for k, v in (ds.infos or {}).items():
        if v.ndim != 1:
            raise ValueError(f"only 1-D infos can be written to a table (infos/{k} has shape {v.shape})")
        cols[f"info.{k}"] = v
    bounds = ds.episode_bounds()
    cols["episode"] = np.repeat(np.arange(len(bounds)), bounds[:, 1] - bounds[:, 0])
    cols["step"] = np.concatenate([np.arange(b - a) for a, b in bounds])
    return pd.DataFrame(cols)


def save_table(ds: OfflineDataset, path: str | os.PathLike) -> None:
    """Write the default layout to ``.csv`` (+ ``.meta.json`` sidecar) or ``.parquet``, atomically."""
    df = to_dataframe(ds)
    header = ds.header()
    header["obs_shape"] = list(ds.observations.shape[1:])
    ext = str(path).lower()
    if ext.endswith(".parquet"):
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.Table.from_pandas(df, preserve_index=False)
        meta = dict(table.schema.metadata or {})
        meta[PARQUET_META_KEY] = json.dumps(header).encode()
        table = table.replace_schema_metadata(meta)
        with atomic_path(path, ".parquet") as tmp:
            pq.write_table(table, tmp)
    else:
        # float32 -> float64 is exact, and pandas writes float64 with round-trip precision.
        for c in df.columns:
            if df[c].dtype == np.float32:
                df[c] = df[c].astype(np.float64)
        with atomic_path(path, ".csv") as tmp:
            df.to_csv(tmp, index=False)
        with atomic_path(str(path) + ".meta.json", ".json") as tmp:
            Path(tmp).write_text(json.dumps(header))


def _read_table(path: str | os.PathLike) -> tuple[Any, dict | None]:
    import pandas as pd

    source = str(path)
    header = None
    try:
        if source.lower().endswith(".parquet"):
            import pyarrow.parquet as pq

            table = pq.read_table(source)
            meta = table.schema.metadata or {}
            if PARQUET_META_KEY in meta:
                header = _header_decode(meta[PARQUET_META_KEY], source)
            df = table.to_pandas()
        else:
            df = pd.read_csv(source)
            side = Path(source + ".meta.json")
            if side.is_file():
                header = _header_decode(side.read_text(), source + ".meta.json")
    except DatasetError:
        raise
    except Exception as exc:  # noqa: BLE001 - unreadable/corrupt table
        raise DatasetError(source, "<file>", "a readable CSV/parquet table", f"{type(exc).__name__}: {exc}") from exc
    return df, header


def load_table(
    path: str | os.PathLike,
    observation_space: spaces.Space | None = None,
    action_space: spaces.Space | None = None,
    **mapping: Any,
) -> OfflineDataset:
    """Read a CSV/parquet file: the default layout, or any log when a column ``mapping`` is given
    (keywords of :func:`from_table`)."""
    df, header = _read_table(path)
    if mapping:
        return from_table(
            df, source=str(path), observation_space=observation_space, action_space=action_space, **mapping
        )
    return from_dataframe(df, observation_space, action_space, source=str(path), header=header)


def _col(df: Any, name: str, source: str) -> np.ndarray:
    if name not in df.columns:
        raise DatasetError(source, name, "the column to be present", f"columns {list(map(str, df.columns))[:20]}")
    values = df[name].to_numpy()
    if values.dtype.kind not in "biuf":
        try:
            values = values.astype(np.float64)
        except (TypeError, ValueError) as exc:
            raise DatasetError(source, name, "numeric values", f"dtype {df[name].dtype}") from exc
    return values


def from_dataframe(
    df: Any,
    observation_space: spaces.Space | None = None,
    action_space: spaces.Space | None = None,
    source: str = "<DataFrame>",
    header: dict | None = None,
) -> OfflineDataset:
    """Build from a DataFrame in the default layout (see the module docstring)."""
    cols = [str(c) for c in df.columns]
    obs_cols = _sorted_prefix(cols, "obs_")
    nobs_cols = _sorted_prefix(cols, "next_obs_")
    if not obs_cols:
        raise DatasetError(source, "obs_0", "observation columns obs_0, obs_1, ...", f"columns {cols[:20]}")
    if len(nobs_cols) != len(obs_cols):
        raise DatasetError(source, "next_obs_0", f"{len(obs_cols)} next_obs_<i> columns", f"{len(nobs_cols)}")
    if "action" in cols:
        actions = _col(df, "action", source)
    else:
        act_cols = _sorted_prefix(cols, "action_")
        if not act_cols:
            raise DatasetError(source, "action", "an 'action' or 'action_<i>' columns", f"columns {cols[:20]}")
        actions = np.stack([_col(df, c, source) for c in act_cols], axis=1)
    obs = np.stack([_col(df, c, source) for c in obs_cols], axis=1)
    nobs = np.stack([_col(df, c, source) for c in nobs_cols], axis=1)
    header = header or {}
    shape = header.get("obs_shape")
    if shape is not None:
        try:
            obs = obs.reshape((len(obs), *[int(s) for s in shape]))
            nobs = nobs.reshape((len(nobs), *[int(s) for s in shape]))
        except (TypeError, ValueError) as exc:
            raise DatasetError(source, "obs_shape", f"a shape matching {obs.shape[1]} columns", f"{shape!r}") from exc
    mask_cols = _sorted_prefix(cols, "mask_")
    arrays = {
        "observations": obs,
        "actions": actions,
        "rewards": _col(df, "reward", source),
        "next_observations": nobs,
        "terminals": _col(df, "terminal", source),
    }
    if "timeout" in cols:
        arrays["timeouts"] = _col(df, "timeout", source)
    if mask_cols:
        arrays["action_masks"] = np.stack([_col(df, c, source) for c in mask_cols], axis=1)
    infos = {c[len("info.") :]: _col(df, c, source) for c in cols if c.startswith("info.")}
    return _from_parts(arrays, infos or None, header, source, observation_space, action_space)


def from_table(
    table: Any,
    observations: Sequence[str] | str,
    actions: Sequence[str] | str,
    rewards: str,
    episode: str | None = None,
    time: str | None = None,
    terminals: str | None = None,
    timeouts: str | None = None,
    next_observations: Sequence[str] | str | None = None,
    action_masks: Sequence[str] | str | None = None,
    infos: Sequence[str] | None = None,
    episode_end: str = "timeout",
    source: str | None = None,
    observation_space: spaces.Space | None = None,
    action_space: spaces.Space | None = None,
    metadata: dict | None = None,
) -> OfflineDataset:
    """Build a dataset from a logged table with a column mapping.

    :param table: a DataFrame or a path to a CSV/parquet file.
    :param observations: observation columns, in order (a string = every column with that prefix,
        in numeric order of the suffix, e.g. ``"obs_"``). Likewise ``actions`` (one column = discrete
        or 1-D action), ``next_observations`` and ``action_masks``.
    :param rewards: reward column (reward received after the row's action).
    :param episode: column identifying the episode (e.g. the date); without it a new episode starts
        where ``time`` does not increase, or the whole table is one episode.
    :param time: column giving the order inside an episode (e.g. the step of the day); rows are
        sorted by (episode, time) when an episode column is given, else kept in their order.
    :param terminals, timeouts: optional boolean columns flagging the row's transition as terminal /
        truncated.
    :param episode_end: how the last row of an episode is treated when no ``next_observations``
        columns are given: ``"timeout"`` (default; its next state is unknown, so the row is dropped
        and the previous row becomes a timeout) or ``"terminal"`` (the row is kept as a terminal
        transition; its ``next_observations`` is a copy of its observation and is never bootstrapped).
    :returns: the dataset; ``infos`` columns are copied as ``infos[name]``.
    """
    import pandas as pd

    if isinstance(table, str | os.PathLike):
        src = source or str(table)
        df, _ = _read_table(table)
    elif isinstance(table, pd.DataFrame):
        src = source or "<DataFrame>"
        df = table
    else:
        raise DatasetError(source or "<table>", "<root>", "a DataFrame or a CSV/parquet path", type(table).__name__)
    if episode_end not in ("timeout", "terminal"):
        raise ValueError("episode_end must be 'timeout' or 'terminal'")
    cols = [str(c) for c in df.columns]

    def names(spec: Sequence[str] | str, field: str) -> list[str]:
        if isinstance(spec, str):
            found = [spec] if spec in cols else _sorted_prefix(cols, spec)
            if not found:
                found = [c for c in cols if c.startswith(spec)]
            if not found:
                raise DatasetError(src, field, f"column(s) named or prefixed {spec!r}", f"columns {cols[:20]}")
            return found
        return [str(s) for s in spec]

    if len(df) == 0:
        raise DatasetError(src, "<rows>", "at least one row", "an empty table")
    order_keys = [k for k in (episode, time) if k is not None]
    for k in order_keys:
        if k not in df.columns:
            raise DatasetError(src, k, "the column to be present", f"columns {cols[:20]}")
    if episode is not None:  # without an episode column the row order defines the episodes
        df = df.sort_values(order_keys, kind="stable").reset_index(drop=True)
    n = len(df)

    # Episode ids per row.
    if episode is not None:
        ep_codes = pd.factorize(df[episode], sort=False)[0]
    elif time is not None:
        t = _col(df, time, src)
        ep_codes = np.concatenate([[0], np.cumsum(np.diff(t) <= 0)])
    else:
        ep_codes = np.zeros(n, dtype=np.int64)
    term_col = _col(df, terminals, src) if terminals is not None else np.zeros(n)
    tout_col = _col(df, timeouts, src) if timeouts is not None else np.zeros(n)
    if episode is None and (terminals is not None or timeouts is not None):
        # A terminal/timeout row also closes its episode.
        ends = (term_col != 0) | (tout_col != 0)
        ep_codes = ep_codes + np.concatenate([[0], np.cumsum(ends[:-1])])
    ep_codes = np.asarray(ep_codes)
    last = np.append(ep_codes[1:] != ep_codes[:-1], True)  # last row of its episode

    obs = np.stack([_col(df, c, src) for c in names(observations, "observations")], axis=1)
    act_names = names(actions, "actions")
    act = _col(df, act_names[0], src) if len(act_names) == 1 else np.stack([_col(df, c, src) for c in act_names], 1)
    rew = _col(df, rewards, src)
    masks = None
    if action_masks is not None:
        masks = np.stack([_col(df, c, src) for c in names(action_masks, "action_masks")], axis=1)

    nobs = np.empty_like(obs)
    nobs[:-1] = obs[1:]
    nobs[-1] = obs[-1]
    term = term_col.astype(np.float64).copy()
    tout = tout_col.astype(np.float64).copy()
    keep = np.ones(n, dtype=bool)
    if next_observations is not None:
        nobs = np.stack([_col(df, c, src) for c in names(next_observations, "next_observations")], axis=1)
        tout = np.where(last & (term == 0), 1.0, tout) if timeouts is None else tout
    else:
        nobs[last] = obs[last]  # placeholder for the last row of each episode (never bootstrapped)
        if episode_end == "terminal":
            term = np.where(last, 1.0, term)
        else:
            # the last row's next state is unknown unless it is terminal: drop it, its predecessor times out
            drop = last & (term == 0)
            keep &= ~drop
            prev = np.flatnonzero(drop) - 1
            prev = prev[(prev >= 0) & ~last[np.clip(prev, 0, None)]]
            tout[prev] = np.where(term[prev] == 0, 1.0, tout[prev])
    infos_d = None
    if infos:
        infos_d = {c: _col(df, c, src)[keep] for c in infos}
    if not keep.any():
        raise DatasetError(
            src,
            "<rows>",
            "episodes of two or more rows (the last row has no next state)",
            "only one-row episodes",
        )
    arrays = {
        "observations": obs[keep],
        "actions": act[keep],
        "rewards": rew[keep],
        "next_observations": nobs[keep],
        "terminals": term[keep],
        "timeouts": tout[keep],
    }
    if masks is not None:
        arrays["action_masks"] = masks[keep]
    return _from_parts(arrays, infos_d, {"metadata": metadata or {}}, src, observation_space, action_space)
