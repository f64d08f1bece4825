"""Tabular logs (CSV, parquet, pandas DataFrame) <-> :class:`OfflineDataset`.

Two ways in:

* :func:`from_table` with an explicit column mapping, for logs as they arrive from a building
  management system: one row per time step ``(s_t, a_t, r_t)``, an episode column (e.g. the day)
  and a time column (e.g. the step of the day). Rows are sorted by (episode, time);
  ``next_observations`` are the next row's observation in the same episode.
* the default layout written by :func:`save_table` (``obs_0..``, ``next_obs_0..``, ``action`` or
  ``action_0..``, ``reward``, ``terminal``, ``timeout``, ``mask_0..``, ``next_mask_0..``,
  ``info.<name>``), which round-trips exactly (CSV floats are written with 17 significant digits;
  spaces and metadata go to a ``<file>.meta.json`` sidecar for CSV and to the schema metadata for
  parquet).

The CSV + ``.meta.json`` pair is saved crash-safely: both are written to temporary files first, the
sidecar records the CSV's sha256 and row count, and it is renamed into place before the CSV. A
loader that finds a sidecar whose checksum does not match the CSV completes an interrupted save
from its temporary CSV when that is still there, and otherwise refuses the pair
(:class:`DatasetError`): new rows are never read with old metadata, nor old rows with new metadata.
Only numeric and boolean columns are read as numbers: strings (even ``"1.5"``) and datetimes raise.
"""

from __future__ import annotations

import contextlib
import difflib
import json
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from gymnasium import spaces

from sb3_offline.common.atomic import fsync_file, temporary_path
from sb3_offline.datasets.cache import clean_interrupted, dataset_write, sha256_file, temporaries, writer_alive
from sb3_offline.datasets.core import OfflineDataset
from sb3_offline.datasets.errors import DatasetError, check_keys
from sb3_offline.datasets.headers import decode_header, from_parts

PARQUET_META_KEY = b"sb3_offline"
#: the un-numbered columns of the default layout (besides ``obs_<i>``, ``mask_<i>``, ``info.<name>``, ...)
DEFAULT_COLUMNS = ("action", "reward", "terminal", "timeout", "episode", "step")


def _sorted_prefix(columns: Sequence[str], prefix: str) -> list[str]:
    pat = re.compile(rf"^{re.escape(prefix)}(\d+)$")
    found = [(int(m.group(1)), c) for c in columns if (m := pat.match(str(c)))]
    return [c for _, c in sorted(found)]


def to_dataframe(ds: OfflineDataset) -> Any:
    """The default column layout as a pandas DataFrame (observations flattened to ``obs_<i>``)."""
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
    if ds.next_action_masks is not None:
        for i in range(ds.next_action_masks.shape[1]):
            cols[f"next_mask_{i}"] = ds.next_action_masks[:, i]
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
        with dataset_write(path) as tmp:
            pq.write_table(table, tmp)
    else:
        # float32 -> float64 is exact, and pandas writes float64 with round-trip precision.
        for c in df.columns:
            if df[c].dtype == np.float32:
                df[c] = df[c].astype(np.float64)
        _save_csv_pair(df, header, Path(path))


def meta_path(path: str | os.PathLike) -> Path:
    """The ``<file>.meta.json`` sidecar of a CSV file."""
    return Path(str(path) + ".meta.json")


def _save_csv_pair(df: Any, header: dict, path: Path) -> None:
    """Write ``path`` and its sidecar so that a crash at any point leaves a consistent pair (or one that
    the next load completes): temporaries first, sidecar (with the CSV's sha256) renamed before the CSV."""
    side = meta_path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if side.is_file():  # first complete an earlier save killed between its renames (keeps the pair consistent)
        with contextlib.suppress(DatasetError, OSError, ValueError):
            _csv_for_header(path, json.loads(side.read_text()))
    clean_interrupted(path)
    clean_interrupted(side)
    csv_tmp, side_tmp = temporary_path(path), temporary_path(side)
    side_done = False
    try:
        df.to_csv(csv_tmp, index=False)
        fsync_file(csv_tmp)
        header = {**header, "csv_sha256": sha256_file(csv_tmp), "n_rows": len(df)}
        side_tmp.write_text(json.dumps(header))
        fsync_file(side_tmp)
        os.replace(side_tmp, side)
        side_done = True
        os.replace(csv_tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            side_tmp.unlink()
        if not side_done:  # after the sidecar is in place its CSV temporary completes the save on load
            with contextlib.suppress(OSError):
                csv_tmp.unlink()
        raise
    with contextlib.suppress(OSError):  # the renames reach the disk
        fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _csv_for_header(path: Path, header: dict | None) -> Path:
    """The CSV file that belongs to ``header`` (its sha256 is recorded by :func:`save_table`): ``path``
    itself, or the temporary CSV of an interrupted save (moved into place when its writer is gone)."""
    expected = None if header is None else header.get("csv_sha256")
    if expected is None:  # written before checksums were recorded: nothing to compare
        return path
    if path.is_file() and sha256_file(path) == expected:
        return path
    for tmp in temporaries(path):
        with contextlib.suppress(OSError):
            if sha256_file(tmp) == expected:
                if not writer_alive(tmp):
                    os.replace(tmp, path)  # complete the interrupted save
                    return path
                return tmp  # a save still running: read its finished CSV
    raise DatasetError(
        str(meta_path(path)),
        "csv_sha256",
        f"the sha256 of {path.name} ({str(expected)[:16]}...): the CSV and its .meta.json must come from the same save",
        f"{sha256_file(path)[:16]}... (the pair comes from different saves, e.g. an interrupted save or a "
        "CSV edited without its sidecar; delete the .meta.json to read the CSV alone)"
        if path.is_file()
        else "no CSV file",
    )


def _read_table(path: str | os.PathLike) -> tuple[Any, dict | None]:
    source = str(path)
    header = None
    try:
        if source.lower().endswith(".parquet"):
            import pyarrow.parquet as pq

            clean_interrupted(source)
            table = pq.read_table(source)
            meta = table.schema.metadata or {}
            if PARQUET_META_KEY in meta:
                header = decode_header(meta[PARQUET_META_KEY], source)
            df = table.to_pandas()
        else:
            side = meta_path(source)
            if side.is_file():
                header = decode_header(side.read_text(), str(side))
            csv = _csv_for_header(Path(source), header)
            clean_interrupted(source)
            clean_interrupted(side)
            df = pd.read_csv(csv)
            n_rows = None if header is None else header.get("n_rows")
            if n_rows is not None and n_rows != len(df):
                raise DatasetError(str(side), "n_rows", f"{n_rows} rows in {Path(source).name}", f"{len(df)} rows")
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


def _missing_columns(df: Any, names: Sequence[str], source: str, field: str) -> None:
    """Raise one :class:`DatasetError` listing every column of ``names`` that ``df`` lacks (with the
    closest existing column names)."""
    cols = [str(c) for c in df.columns]
    missing = [c for c in names if c not in cols]
    if missing:
        hints = {c: difflib.get_close_matches(c, cols, n=1, cutoff=0.6) for c in missing}
        hint = "; ".join(f"'{c}' -> did you mean '{h[0]}'?" for c, h in hints.items() if h)
        raise DatasetError(
            source,
            field,
            f"columns {list(names)[:20]} to be present",
            f"missing {missing}" + (f" ({hint})" if hint else "") + f"; the table has {cols[:20]}",
        )


def _col(df: Any, name: str, source: str) -> np.ndarray:
    """Column ``name`` as a numeric/bool array. Strings (even numeric-looking ones), datetimes and other
    objects raise :class:`DatasetError` instead of being parsed as floats."""
    if name not in df.columns:
        _missing_columns(df, [name], source, name)
    col = df[name]
    dtype = col.dtype
    if getattr(dtype, "kind", "O") in "biuf":
        return col.to_numpy()
    if getattr(dtype, "kind", "O") in "Mm" or "datetime" in str(dtype) or "timedelta" in str(dtype):
        raise DatasetError(source, name, "numeric values", f"dtype {dtype} (dates/times are not numbers)")
    try:  # pandas nullable types (Int64, Float64, boolean): missing values become NaN
        if isinstance(dtype, pd.api.extensions.ExtensionDtype) and pd.api.types.is_numeric_dtype(dtype):
            return col.to_numpy(dtype=np.float64, na_value=np.nan)
    except (TypeError, ValueError) as exc:
        raise DatasetError(source, name, "numeric values", f"dtype {dtype}") from exc
    values = col.to_numpy()
    for i, v in enumerate(values):
        if isinstance(v, bool | np.bool_) or (isinstance(v, int | float | np.number) and not isinstance(v, str)):
            continue
        if v is None:
            continue
        raise DatasetError(source, name, "numeric values", f"{type(v).__name__} {v!r:.40}", index=i)
    try:
        return values.astype(np.float64)
    except (TypeError, ValueError) as exc:
        raise DatasetError(source, name, "numeric values", f"dtype {dtype}") from exc


def from_dataframe(
    df: Any,
    observation_space: spaces.Space | None = None,
    action_space: spaces.Space | None = None,
    source: str = "<DataFrame>",
    header: dict | None = None,
) -> OfflineDataset:
    """Build from a DataFrame in the default layout (see the module docstring).

    :param df: the table
    :param observation_space: overrides the header's / inferred observation space
    :param action_space: overrides the header's / inferred action space
    :param source: name used in errors
    :param header: the decoded ``.meta.json`` / parquet header
    """
    cols = [str(c) for c in df.columns]
    numbered = ("obs_", "next_obs_", "action_", "mask_", "next_mask_")
    plain = [c for c in cols if not c.startswith("info.") and not any(_sorted_prefix([c], p) for p in numbered)]
    check_keys(source, plain, DEFAULT_COLUMNS, "column")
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
    next_mask_cols = _sorted_prefix(cols, "next_mask_")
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
    if next_mask_cols:
        arrays["next_action_masks"] = np.stack([_col(df, c, source) for c in next_mask_cols], axis=1)
    infos = {c[len("info.") :]: _col(df, c, source) for c in cols if c.startswith("info.")}
    return from_parts(arrays, infos or None, header, source, observation_space, action_space)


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
            if found and found[0] != spec:  # numbered columns: no gap allowed (obs_0, obs_2 lacks obs_1)
                numbers = [int(c[len(spec) :]) for c in found]
                gaps = sorted(set(range(max(numbers) + 1)) - set(numbers))
                if gaps:
                    raise DatasetError(
                        src, field, f"columns {spec}0..{spec}{max(numbers)}", f"missing {[spec + str(g) for g in gaps]}"
                    )
            if not found:
                found = [c for c in cols if c.startswith(spec)]
            if not found:
                close = difflib.get_close_matches(spec, cols, n=3, cutoff=0.6)
                raise DatasetError(
                    src,
                    field,
                    f"column(s) named or prefixed {spec!r}" + (f" (did you mean {close}?)" if close else ""),
                    f"columns {cols[:20]}",
                )
            return found
        spec = [str(s) for s in spec]
        _missing_columns(df, spec, src, field)
        return spec

    if len(df) == 0:
        raise DatasetError(src, "<rows>", "at least one row", "an empty table")
    order_keys = [k for k in (episode, time) if k is not None]
    named = [c for c in (rewards, episode, time, terminals, timeouts, *(infos or [])) if c is not None]
    _missing_columns(df, [str(c) for c in named], src, "<mapping>")
    if episode is not None:  # without an episode column the row order defines the episodes
        df = df.sort_values(order_keys, kind="stable").reset_index(drop=True)
    n = len(df)

    # Episode ids per row.
    if episode is not None:
        ep_codes = pd.factorize(df[episode], sort=False)[0]
    elif time is not None:
        t = df[time].to_numpy()
        if t.dtype.kind in "Mm":  # a timestamp column orders rows too
            steps_back = np.diff(t) <= np.timedelta64(0, "ns")
        else:
            steps_back = np.diff(_col(df, time, src)) <= 0
        ep_codes = np.concatenate([[0], np.cumsum(steps_back)])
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
    return from_parts(arrays, infos_d, {"metadata": metadata or {}}, src, observation_space, action_space)
