"""Reading a user weather source (EPW, CSV or :class:`pandas.DataFrame`) for :func:`hvac_gym.weather.load_weather`.

The source's weather columns as numbers indexed by naive local standard time (checked for the columns,
numeric values and duplicated timestamps), a typical year re-labelled onto the simulated year, and the runs
of missing data over that year.
"""

from __future__ import annotations

import os

import numpy as np
import pandas as pd
import pvlib

from .climate import TZ

REQUIRED_COLUMNS = ("temp_air", "relative_humidity", "ghi")
OPTIONAL_COLUMNS = ("poa_south",)


def _read_source(source) -> tuple[pd.DataFrame, str, bool]:
    """(frame, name for messages, is_epw) of a weather source."""
    if isinstance(source, pd.DataFrame):
        return source.copy(), "DataFrame", False
    if not isinstance(source, str | os.PathLike):
        raise TypeError(f"weather must be None, a path (EPW/CSV) or a pandas DataFrame, got {type(source).__name__}")
    path = os.fspath(source)
    if not os.path.exists(path):
        raise FileNotFoundError(f"weather file {path!r} does not exist")
    if path.lower().endswith(".epw"):
        try:
            df, _meta = pvlib.iotools.read_epw(path)
        except Exception as exc:  # noqa: BLE001 - re-raised with the file name
            raise ValueError(f"weather file {path!r} is not a readable EPW file: {exc}") from exc
        return df, path, True
    try:
        df = pd.read_csv(path)
    except Exception as exc:  # noqa: BLE001
        raise ValueError(f"weather file {path!r} is not a readable CSV file: {exc}") from exc
    return df, path, False


def _frame_with_time_index(df: pd.DataFrame, name: str) -> pd.DataFrame:
    """The weather columns, numeric, indexed by naive local standard time (validated, unsorted)."""
    missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    if missing:
        raise ValueError(
            f"weather source {name!r} lacks column(s) {missing}; required columns are "
            f"{list(REQUIRED_COLUMNS)} (optional 'poa_south'), found {list(df.columns)}"
        )
    if isinstance(df.index, pd.DatetimeIndex):
        idx = df.index
    else:
        tcol = next((c for c in ("time", "timestamp", "datetime", "date") if c in df.columns), None)
        if tcol is None:
            raise ValueError(f"weather source {name!r} needs a DatetimeIndex or a 'time' column")
        try:
            idx = pd.DatetimeIndex(pd.to_datetime(df[tcol]))
        except Exception as exc:  # noqa: BLE001
            raise ValueError(f"weather source {name!r}: column {tcol!r} is not parseable as dates: {exc}") from exc
    if idx.tz is not None:
        idx = idx.tz_convert(TZ).tz_localize(None)
    if idx.hasnans:
        raise ValueError(f"weather source {name!r}: missing timestamp in row {int(np.flatnonzero(idx.isna())[0])}")
    cols = [c for c in (*REQUIRED_COLUMNS, *OPTIONAL_COLUMNS) if c in df.columns]
    data = pd.DataFrame(index=idx)
    for c in cols:
        raw = pd.Series(df[c].to_numpy(), index=idx)
        vals = pd.to_numeric(raw, errors="coerce")
        bad = vals.isna() & raw.notna()
        if bad.any():
            raise ValueError(f"weather source {name!r}: column {c!r} has non-numeric values (first at {bad.idxmax()})")
        data[c] = vals.astype(float)
    dup = data.index.duplicated(keep=False)
    if dup.any():
        times = sorted(set(data.index[dup]))
        shown = ", ".join(str(t) for t in times[:5]) + (", ..." if len(times) > 5 else "")
        raise ValueError(
            f"weather source {name!r}: {len(times)} duplicated timestamp(s) ({shown}); give one row per time "
            "(local standard time, no daylight saving)"
        )
    return data


def _map_onto_year(data: pd.DataFrame, year: int, name: str) -> pd.DataFrame:
    """A typical year (TMY/EPW, any source years) re-labelled onto ``year`` by month, day and time.

    February 29 is dropped for a common year and copied from February 28 for a leap year.
    """
    src = data[~((data.index.month == 2) & (data.index.day == 29))]
    new_idx = pd.DatetimeIndex(
        pd.to_datetime(
            {
                "year": year,
                "month": src.index.month,
                "day": src.index.day,
                "hour": src.index.hour,
                "minute": src.index.minute,
            }
        )
    )
    if new_idx.duplicated().any():
        years = sorted(set(data.index.year))
        raise ValueError(
            f"weather source {name!r} does not cover year {year} and is not a single typical year: it holds "
            f"{len(data)} rows over the years {years}, several rows fall on the same time of year (first "
            f"{new_idx[new_idx.duplicated()][0]:%m-%d %H:%M}); pass data of {year} or one typical year"
        )
    out = src.set_axis(new_idx).sort_index()
    leap = (year % 4 == 0 and year % 100 != 0) or year % 400 == 0
    if leap:
        feb28 = out[(out.index.month == 2) & (out.index.day == 28)]
        out = pd.concat([out, feb28.set_axis(feb28.index + pd.Timedelta(days=1))]).sort_index()
    return out


def _gaps(valid: pd.DatetimeIndex, start: pd.Timestamp, end: pd.Timestamp, step: pd.Timedelta) -> list:
    """Runs of missing data, ``[(from, to, hours missing)]``, of the valid times over ``[start, end]``.

    A run counts when consecutive valid times are more than 1.5 native steps apart; its missing time is
    the spacing minus one step. Before the first and after the last valid time, the uncovered part of
    ``[start, end]`` minus one step counts the same way.
    """
    if len(valid) == 0:
        return [(start, end, (end - start) / pd.Timedelta(hours=1))]
    pts = valid.to_numpy()
    out = []
    edges = [(start, pd.Timestamp(pts[0])), (pd.Timestamp(pts[-1]), end)]
    inner = np.diff(pts)
    for k in np.flatnonzero(inner > 1.5 * step.to_timedelta64()):
        edges.append((pd.Timestamp(pts[k]), pd.Timestamp(pts[k + 1])))
    for a, b in edges:
        missing = (b - a - step) / pd.Timedelta(hours=1)
        if (b - a) > 1.5 * step and missing > 0:
            out.append((a, b, missing))
    return sorted(out)
