"""Weather for the two Italian climate zones, at 15-minute resolution.

Two sources:

* :func:`synthetic_weather` generates one year deterministically from monthly climate normals
  (SPEC section 4): a day-to-day AR(1) temperature anomaly, an AR(1) cloudiness index that drives
  both the daily irradiation and the daily temperature range, a two-piece cosine diurnal cycle
  (minimum at sunrise, maximum at 15:00) and a constant-vapour-pressure humidity cycle. Clear-sky
  irradiance, solar position and the south-facade plane-of-array irradiance come from ``pvlib``.
  The same ``(zone, year)`` always gives the same arrays.
* :func:`load_weather` reads a user file: an EnergyPlus EPW, or a CSV / :class:`pandas.DataFrame`
  with a time column or index and the columns

  ==================== ======= ============================================
  column               unit    meaning
  ==================== ======= ============================================
  ``temp_air``         C       outdoor dry-bulb temperature
  ``relative_humidity`` %      outdoor relative humidity
  ``ghi``              W/m2    global horizontal irradiance
  ``poa_south``        W/m2    (optional) irradiance on a south vertical wall
  ==================== ======= ============================================

  If the file covers the requested calendar year it is used as is; a one-year typical file (TMY /
  EPW of any year) is mapped onto the requested year by month, day and time.

All times are local standard time (CET, UTC+1, no daylight saving), 96 slots per day. The sites, the time
grid and the solar geometry are in :mod:`hvac_gym.climate`; the reading of a user source (columns,
timestamps, typical-year mapping, gap runs) is in :mod:`hvac_gym.weather_io`.
"""

from __future__ import annotations

import functools
import logging
import math
import warnings
import zlib
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .climate import SITES, SLOTS_PER_DAY, STEP_SECONDS, _solar, _south_poa, _times, check_zone_year
from .constants import MAGNUS_A, MAGNUS_B, MAGNUS_C
from .weather_io import REQUIRED_COLUMNS, _frame_with_time_index, _gaps, _map_onto_year, _read_source

logger = logging.getLogger("hvac_gym.weather")

# Statistical parameters of the generator (typical values for Italian stations, e.g. Brunetti et
# al. 2006 on Italian temperature series; Aguiar & Collares-Pereira 1988 for daily clearness).
# K, standard deviation of the daily-mean temperature anomaly in mid-winter / mid-summer (day-to-day
# variability is larger in winter; ~2.5-3 K in January, ~1.5-2 K in July at Italian stations).
TEMP_ANOMALY_STD = (2.8, 1.6)
TEMP_PERSISTENCE = 0.75  # -, lag-1 autocorrelation of the daily-mean anomaly
CLOUD_PERSISTENCE = 0.55  # -, lag-1 autocorrelation of the daily clearness index
CLOUD_STD = 0.18  # -, standard deviation of the daily clearness ratio
RANGE_CLOUD_SENS = 0.6  # -, relative change of the daily range per unit clearness change
T_MAX_HOUR = 15.0  # h, time of the daily maximum temperature


@dataclass(frozen=True)
class Weather:
    """One year of weather, arrays of length ``n_days * 96`` (float64)."""

    zone: str
    year: int
    t_out: np.ndarray  # C
    rh_out: np.ndarray  # %
    ghi: np.ndarray  # W/m2
    poa_south: np.ndarray  # W/m2, irradiance on a south vertical facade
    source: str

    @property
    def n_days(self) -> int:
        return len(self.t_out) // SLOTS_PER_DAY


def _monthly_interp(values, doy: np.ndarray, n_days: int) -> np.ndarray:
    """Periodic linear interpolation of 12 monthly values placed at mid-month."""
    mids = (np.arange(12) + 0.5) * n_days / 12.0
    x = np.concatenate([mids - n_days, mids, mids + n_days])
    y = np.tile(np.asarray(values, dtype=float), 3)
    return np.interp(doy, x, y)


def _seed(zone: str, year: int) -> int:
    return zlib.crc32(f"hvac_gym-weather-{zone}-{year}".encode())


@functools.lru_cache(maxsize=8)
def synthetic_weather(zone: str, year: int) -> Weather:
    """Deterministic synthetic weather of ``zone`` ("E" or "B") for ``year``."""
    check_zone_year(zone, year)
    year = int(year)
    site = SITES[zone]
    times, solpos, cs = _solar(zone, year)
    n_days = len(times) // SLOTS_PER_DAY
    rng = np.random.default_rng(_seed(zone, year))
    doy = np.arange(n_days) + 0.5
    tx = _monthly_interp(site.tx, doy, n_days)
    tn = _monthly_interp(site.tn, doy, n_days)
    months = times.month.to_numpy()[::SLOTS_PER_DAY]

    # Daily clearness ratio: monthly target so the mean daily irradiation equals the normal.
    h_cs_day = cs.reshape(n_days, SLOTS_PER_DAY).sum(axis=1) * STEP_SECONDS / 1e6  # MJ/m2
    ratio = np.empty(n_days)
    z = 0.0
    for d in range(n_days):
        z = CLOUD_PERSISTENCE * z + np.sqrt(1 - CLOUD_PERSISTENCE**2) * rng.standard_normal()
        ratio[d] = z
    k = np.empty(n_days)
    for m in range(1, 13):
        sel = months == m
        target = site.h[m - 1] / h_cs_day[sel].mean()
        kk = np.clip(target + CLOUD_STD * ratio[sel], 0.08, 1.0)
        for _ in range(5):  # rescale to keep the monthly mean after clipping
            kk = np.clip(kk * target / kk.mean(), 0.08, 1.0)
        k[sel] = kk
    k_month = np.array([site.h[m - 1] for m in months]) / np.array([h_cs_day[months == m].mean() for m in months])
    ghi = cs * np.repeat(k, SLOTS_PER_DAY)

    # Daily temperatures: AR(1) anomaly of the mean; daily range scaled by clearness.
    anom = np.empty(n_days)
    winterness = 0.5 * (1 + np.cos(2 * np.pi * (doy - 15.0) / n_days))  # 1 mid-January, 0 mid-July
    std = TEMP_ANOMALY_STD[1] + (TEMP_ANOMALY_STD[0] - TEMP_ANOMALY_STD[1]) * winterness
    a = 0.0
    for d in range(n_days):
        a = TEMP_PERSISTENCE * a + np.sqrt(1 - TEMP_PERSISTENCE**2) * rng.standard_normal()
        anom[d] = a * std[d]
    for m in range(1, 13):  # monthly means of Tx/Tn equal the normals exactly, like the irradiation
        sel = months == m
        anom[sel] -= anom[sel].mean()
    mean = 0.5 * (tx + tn) + anom
    rng_day = (tx - tn) * np.clip(1.0 + RANGE_CLOUD_SENS * (k - k_month) / np.maximum(k_month, 0.1), 0.3, 1.6)
    tmax = mean + 0.5 * rng_day
    tmin = mean - 0.5 * rng_day

    # Diurnal cycle: minimum at sunrise, maximum at 15:00, cosine pieces joining consecutive days.
    hours = (np.arange(SLOTS_PER_DAY) + 0.5) * 0.25
    zen = solpos["apparent_zenith"].to_numpy().reshape(n_days, SLOTS_PER_DAY)
    t_out = np.empty((n_days, SLOTS_PER_DAY))
    for d in range(n_days):
        up = np.nonzero(zen[d] < 90.0)[0]
        sunrise = hours[up[0]] if len(up) else 7.0
        prev_max = tmax[d - 1] if d > 0 else tmax[d]
        next_min = tmin[d + 1] if d + 1 < n_days else tmin[d]
        h = hours
        rise = (h >= sunrise) & (h <= T_MAX_HOUR)
        before = h < sunrise
        after = h > T_MAX_HOUR
        t = np.empty(SLOTS_PER_DAY)
        t[rise] = tmin[d] + (tmax[d] - tmin[d]) * 0.5 * (
            1 - np.cos(np.pi * (h[rise] - sunrise) / (T_MAX_HOUR - sunrise))
        )
        span = 24.0 - T_MAX_HOUR + sunrise
        # before sunrise: fall from yesterday's max (at 15:00 yesterday) to today's min
        xb = (h[before] + 24.0 - T_MAX_HOUR) / span
        t[before] = tmin[d] + (prev_max - tmin[d]) * 0.5 * (1 + np.cos(np.pi * xb))
        xa = (h[after] - T_MAX_HOUR) / span
        t[after] = next_min + (tmax[d] - next_min) * 0.5 * (1 + np.cos(np.pi * xa))
        t_out[d] = t
    t_out = t_out.ravel()

    # Humidity: daily vapour pressure from the seasonal mean RH at the daily mean temperature.
    rh_mean = site.rh_summer + (site.rh_winter - site.rh_summer) * winterness
    rh_mean = np.clip(rh_mean + 6.0 * (k_month - k) / np.maximum(k_month, 0.1), 30.0, 98.0)
    e_day = rh_mean / 100.0 * saturation_pressure_np(mean)
    rh = np.clip(100.0 * np.repeat(e_day, SLOTS_PER_DAY) / saturation_pressure_np(t_out), 5.0, 100.0)

    poa = _south_poa(times, solpos, ghi, site)
    return Weather(zone, year, _ro(t_out), _ro(rh), _ro(ghi), _ro(poa), f"synthetic:{site.name}")


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float64)
    a.setflags(write=False)
    return a


def saturation_pressure_np(t):
    """Saturation vapour pressure over water, Pa (Magnus form, Alduchov & Eskridge 1996)."""
    t = np.asarray(t)
    return MAGNUS_A * np.exp(MAGNUS_B * t / (t + MAGNUS_C))


#: Accepted range of each user weather column, (low, high) in the column's unit. Values outside are an
#: error naming the column, the first offending timestamp and the value.
WEATHER_RANGES = {
    # C: the world's recorded extremes are -89.2 / +56.7 C (WMO); a supermarket climate stays inside
    # [-50, 60] C, which keeps the t+4 forecast (+- a few K of error) inside the observation bounds.
    "temp_air": (-50.0, 60.0),
    # %: the EPW format allows 0-110 (EnergyPlus Auxiliary Programs, field "relative humidity");
    # values above 100 (supersaturated sensor readings) are set to 100.
    "relative_humidity": (0.0, 110.0),
    # W/m2: the solar constant is 1361 W/m2; ground-level irradiance stays below ~1400 (1500 with
    # cloud enhancement). Small negative night readings (thermopile offset, down to about -10 W/m2)
    # are set to 0.
    "ghi": (-10.0, 1500.0),
    "poa_south": (-10.0, 1500.0),
}
#: Range of each variable after loading (RH above 100 and small negative irradiance set to the limit).
PROCESSED_RANGES = {
    "temp_air": WEATHER_RANGES["temp_air"],
    "relative_humidity": (0.0, 100.0),
    "ghi": (0.0, WEATHER_RANGES["ghi"][1]),
    "poa_south": (0.0, WEATHER_RANGES["poa_south"][1]),
}
#: EPW "missing value" codes (EnergyPlus Auxiliary Programs, EPW data fields): read as missing data.
EPW_MISSING = {"temp_air": 99.9, "relative_humidity": 999.0, "ghi": 9999.0}
#: h, longest run of missing data that is filled by (time-linear) interpolation, with a warning; longer
#: gaps are an error. Six hours keeps the diurnal cycle of temperature and irradiance recognisable.
MAX_GAP_HOURS = 6.0
#: h, coarsest time resolution accepted (hourly, like EPW / TMY files); finer data are fine.
MAX_RESOLUTION_HOURS = 1.0


class WeatherGapWarning(UserWarning):
    """Short gaps in a user weather source were filled by interpolation."""


def _check_ranges(data: pd.DataFrame, name: str) -> None:
    for c in data.columns:
        lo, hi = WEATHER_RANGES[c]
        v = data[c]
        bad = v.notna() & ~((v >= lo) & (v <= hi))  # NaN is missing data; +-inf is out of range
        if bad.any():
            first = bad.idxmax()
            raise ValueError(
                f"weather source {name!r}: column {c!r} has {int(bad.sum())} value(s) outside the physical "
                f"range [{lo:g}, {hi:g}] (first at {first}: {float(v[first])!r})"
            )


def load_weather(source, zone: str, year: int, max_gap_hours: float = MAX_GAP_HOURS) -> Weather:
    """Weather for ``year`` from an EPW path, a CSV path or a DataFrame (see module docstring).

    Validation (each failure is a ``ValueError`` naming the source and the column / timestamp):
    required columns, numeric values, no duplicated timestamp, values inside :data:`WEATHER_RANGES`,
    a resolution of at most one hour, and the whole requested year covered -- runs of missing data
    (absent rows, empty cells, EPW missing codes) up to ``max_gap_hours`` are interpolated with a
    :class:`WeatherGapWarning` giving the number of hours filled; longer runs are an error.

    :param source: EPW path, CSV path or :class:`pandas.DataFrame`
    :param zone: climate zone ("E" or "B"): the site used for the facade irradiance
    :param year: the calendar year to simulate
    :param max_gap_hours: h, longest run of missing data that is interpolated
    :return: the year's weather on the 15-minute grid
    """
    check_zone_year(zone, year)
    year = int(year)
    if not (isinstance(max_gap_hours, int | float) and math.isfinite(max_gap_hours) and max_gap_hours >= 0):
        raise ValueError(f"max_gap_hours must be a finite number >= 0, got {max_gap_hours!r}")
    site = SITES[zone]
    df, name, is_epw = _read_source(source)
    data = _frame_with_time_index(df, name)
    if is_epw:
        for c, code in EPW_MISSING.items():
            data.loc[data[c] == code, c] = np.nan
    _check_ranges(data, name)
    data = data.sort_index()
    if len(data) < 2:
        raise ValueError(f"weather source {name!r} does not cover year {year}: {len(data)} row(s)")
    step = pd.Timedelta(np.median(np.diff(data.index.to_numpy())))
    if step > pd.Timedelta(hours=MAX_RESOLUTION_HOURS):
        raise ValueError(
            f"weather source {name!r}: time resolution {step} is coarser than {MAX_RESOLUTION_HOURS:g} h "
            "(hourly or finer data are needed)"
        )
    target = _times(year).tz_localize(None)
    start, end = target[0], target[-1]
    margin = pd.Timedelta(hours=max_gap_hours) + step
    near = data[(data.index >= start - step) & (data.index <= end + step)]
    if len(near) and near.index[0] - start <= margin and end - near.index[-1] <= margin:
        src = near  # the requested year itself (its neighbours help the interpolation at the edges)
    elif len(near) > 0.5 * len(target) * (pd.Timedelta(minutes=15) / step):
        src = near  # most of the year is there: report its gaps rather than re-label the data
    else:
        src = _map_onto_year(data, year, name)
        logger.info(
            "weather source %r: typical year (source years %s) mapped onto %d by month, day and time",
            name,
            sorted(set(data.index.year)),
            year,
        )
    cols = [c for c in src.columns if c in REQUIRED_COLUMNS or not src[c].isna().all()]
    gaps = []  # (hours missing, from, to, columns missing) over the rows where every column is valid
    for a, b, hours in _gaps(src.dropna(subset=cols).index, start, end, step):
        inside = src[(src.index > a) & (src.index < b)]
        missing_cols = [c for c in cols if len(inside) == 0 or inside[c].isna().any()]
        gaps.append((hours, a, b, missing_cols))
    long = [g for g in gaps if g[0] > max_gap_hours]
    if long:
        hours, a, b, missing_cols = max(long, key=lambda g: g[0])
        raise ValueError(
            f"weather source {name!r} does not cover year {year}: {len(long)} gap(s) longer than "
            f"{max_gap_hours:g} h; the longest misses {hours:.2f} h of {missing_cols} between {a} and {b} "
            f"(gaps up to {max_gap_hours:g} h are interpolated)"
        )
    if gaps:
        total = sum(g[0] for g in gaps)
        warnings.warn(
            f"weather source {name!r}: interpolated {total:.2f} h of missing data in year {year} "
            f"({len(gaps)} gap(s), longest {max(g[0] for g in gaps):.2f} h, column(s) "
            f"{sorted({c for g in gaps for c in g[3]})})",
            WeatherGapWarning,
            stacklevel=3,
        )
    full = src.reindex(src.index.union(target)).interpolate(method="time", limit_direction="both").reindex(target)
    if full[list(REQUIRED_COLUMNS)].isna().any().any():
        raise ValueError(f"weather source {name!r}: could not fill year {year} from the data")
    t_out = full["temp_air"].to_numpy(float)
    rh = np.clip(full["relative_humidity"].to_numpy(float), 0.0, 100.0)
    ghi = np.clip(full["ghi"].to_numpy(float), 0.0, None)
    if "poa_south" in full and not full["poa_south"].isna().any():
        poa = np.clip(full["poa_south"].to_numpy(float), 0.0, None)
    else:
        times, solpos, _ = _solar(zone, int(year))
        poa = _south_poa(times, solpos, ghi, site)
    return Weather(zone, int(year), _ro(t_out), _ro(rh), _ro(ghi), _ro(poa), f"file:{name}")


def check_weather(w: Weather, year: int) -> Weather:
    """Check a ready :class:`Weather` (e.g. from :func:`load_weather` with another ``max_gap_hours``).

    :param w: the weather to check
    :param year: the simulated year it must cover
    :return: ``w``
    :raises ValueError: wrong year or length, non-finite values or values outside :data:`WEATHER_RANGES`
    """
    n = len(_times(year))
    if w.year != year:
        raise ValueError(f"weather {w.source!r} is for year {w.year}, the environment simulates {year}")
    arrays = {"temp_air": w.t_out, "relative_humidity": w.rh_out, "ghi": w.ghi, "poa_south": w.poa_south}
    for col, arr in arrays.items():
        arr = np.asarray(arr, dtype=float)
        if arr.shape != (n,):
            raise ValueError(f"weather {w.source!r}: {col} has shape {arr.shape}, expected ({n},) (15-minute slots)")
        lo, hi = PROCESSED_RANGES[col]
        bad = ~((arr >= lo) & (arr <= hi))
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"weather {w.source!r}: {col} has {int(bad.sum())} value(s) outside [{lo:g}, {hi:g}] "
                f"(first at slot {k}: {float(arr[k])!r})"
            )
    return w
