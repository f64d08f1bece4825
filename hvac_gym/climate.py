"""The two climate zones and their solar geometry, on the 15-minute time grid of the simulator.

:data:`SITES` (Bergamo, zone E, and Catania, zone B: location and the monthly climate normals of SPEC
section 4), the time grid (:data:`SLOTS_PER_DAY`, :data:`TZ`) and the solar position, clear-sky and
south-facade irradiance from ``pvlib`` that the synthetic weather and the user weather files of
:mod:`hvac_gym.weather` share. All times are local standard time (CET, UTC+1, no daylight saving).
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pvlib

SLOTS_PER_DAY = 96  # 15-minute resolution
STEP_SECONDS = 900.0
TZ = "Etc/GMT-1"  # CET without daylight saving (POSIX sign convention)
YEARS = (2016, 2017)


@dataclass(frozen=True)
class Site:
    name: str
    latitude: float
    longitude: float
    altitude: float  # m
    tx: tuple[float, ...]  # C, mean daily maximum per month (SPEC section 4)
    tn: tuple[float, ...]  # C, mean daily minimum per month (SPEC section 4)
    h: tuple[float, ...]  # MJ/m2, mean daily global horizontal irradiation per month (SPEC)
    rh_winter: float  # %, mean relative humidity in mid-winter (SPEC: range of monthly means)
    rh_summer: float  # %, mean relative humidity in mid-summer
    heating_season: tuple[tuple[int, int], tuple[int, int]]  # ((month, day) start, end), DPR 412/93


SITES = {
    "E": Site(
        "Bergamo",
        45.7,
        9.7,
        249.0,
        (6.1, 8.6, 13.2, 16.9, 21.6, 25.6, 28.6, 27.9, 23.7, 17.8, 10.9, 6.6),
        (-2.0, -0.7, 2.7, 6.4, 10.9, 14.6, 17.3, 17.0, 13.4, 8.6, 3.4, -1.1),
        (4.0, 6.8, 11.5, 15.5, 19.5, 21.8, 23.5, 19.3, 14.2, 8.8, 4.6, 3.4),
        82.0,
        70.0,
        ((10, 15), (4, 15)),
    ),
    "B": Site(
        "Catania",
        37.5,
        15.1,
        10.0,
        (15.6, 16.0, 18.1, 20.8, 25.3, 29.9, 32.9, 32.8, 29.6, 25.0, 20.2, 16.7),
        (5.0, 5.2, 6.3, 8.3, 12.2, 16.1, 19.1, 19.7, 17.4, 13.9, 9.7, 6.6),
        (8.0, 11.0, 15.3, 19.5, 23.3, 25.6, 26.0, 23.1, 17.8, 12.8, 8.8, 7.1),
        76.0,
        61.0,
        ((12, 1), (3, 31)),
    ),
}


def check_zone_year(zone, year) -> None:
    if zone not in SITES:
        raise ValueError(f"unknown climate zone {zone!r}: expected one of {sorted(SITES)} (E=Bergamo, B=Catania)")
    if not isinstance(year, int | np.integer) or isinstance(year, bool):
        raise TypeError(f"year must be an int, got {type(year).__name__} {year!r}")


def _times(year: int) -> pd.DatetimeIndex:
    n_days = 366 if (year % 4 == 0 and year % 100 != 0) or year % 400 == 0 else 365
    return pd.date_range(f"{year}-01-01", periods=n_days * SLOTS_PER_DAY, freq="15min", tz=TZ)


def _south_poa(times, solpos, ghi, site: Site) -> np.ndarray:
    zen = solpos["apparent_zenith"].to_numpy()
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*dayofyear.*")
        erbs = pvlib.irradiance.erbs(ghi, zen, times)
    poa = pvlib.irradiance.get_total_irradiance(
        surface_tilt=90.0,
        surface_azimuth=180.0,
        solar_zenith=zen,
        solar_azimuth=solpos["azimuth"].to_numpy(),
        dni=erbs["dni"].to_numpy() if hasattr(erbs["dni"], "to_numpy") else erbs["dni"],
        ghi=ghi,
        dhi=erbs["dhi"].to_numpy() if hasattr(erbs["dhi"], "to_numpy") else erbs["dhi"],
        albedo=0.2,
    )
    out = np.asarray(poa["poa_global"], dtype=float)
    return np.nan_to_num(np.clip(out, 0.0, None))


@functools.lru_cache(maxsize=4)
def _solar(zone: str, year: int):
    with warnings.catch_warnings():  # pvlib uses pandas' deprecated ``dayofyear`` internally
        warnings.filterwarnings("ignore", message=".*dayofyear.*")
        return _solar_uncached(zone, year)


def _solar_uncached(zone: str, year: int):
    site = SITES[zone]
    times = _times(year)
    loc = pvlib.location.Location(site.latitude, site.longitude, tz=TZ, altitude=site.altitude)
    # Solar position at the middle of each 15-minute interval.
    solpos = loc.get_solarposition(times + pd.Timedelta(minutes=7.5))
    solpos.index = times
    cs = pvlib.clearsky.haurwitz(solpos["apparent_zenith"]).to_numpy()[:, 0]
    return times, solpos, np.nan_to_num(cs)
