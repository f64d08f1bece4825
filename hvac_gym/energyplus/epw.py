"""Write an EnergyPlus weather file (EPW, 15-minute records) from :class:`hvac_gym.weather.Weather`.

The EPW carries the same 15-minute series as the RC backend: the synthetic weather of
:func:`hvac_gym.weather.synthetic_weather` or a user EPW / CSV read with :func:`hvac_gym.weather.load_weather`
(mapped onto the requested year), so both backends see the same outdoor air and sun. Record ``i`` of a day
is the interval starting at ``i * 15`` minutes (EPW stamps it with its end, ``hour = i // 4 + 1``,
``minute = (i % 4 + 1) * 15``). Beam and diffuse irradiance come from the Erbs decomposition of the global
horizontal irradiance (pvlib); the opaque sky cover, from which EnergyPlus computes the sky's infrared
radiation, is derived from the daily clearness (1 - measured / clear-sky irradiation).
"""

from __future__ import annotations

import calendar
import warnings

import numpy as np
import pvlib

from ..climate import SITES, SLOTS_PER_DAY, TZ, _solar
from ..weather import Weather
from .idf import TIME_ZONE, design_conditions, monthly_means

MISSING = 9999  # EPW "missing" marker for the radiation / illuminance fields E+ recomputes
WIND_SPEED = 3.0  # m/s, constant wind (the weather generator has no wind), an open-site annual mean order
WIND_DIR = 0.0  # deg
RECORDS_PER_HOUR = SLOTS_PER_DAY // 24


def _dew_point(t, rh) -> np.ndarray:
    """C, dew point from dry bulb (C) and relative humidity (%) (Magnus, Alduchov & Eskridge 1996)."""
    a, b = 17.625, 243.04
    g = np.log(np.clip(rh, 1.0, 100.0) / 100.0) + a * t / (b + t)
    return b * g / (a - g)


def write_epw(weather: Weather, path: str, ground_monthly: list[float] | None = None) -> None:
    """Write ``weather`` as a 15-minute EPW file.

    :param weather: one year of 15-minute weather (``t_out`` C, ``rh_out`` %, ``ghi`` W/m2).
    :param path: output file (overwritten).
    :param ground_monthly: C, optional 12 monthly ground temperatures for the header.
    """
    site = SITES[weather.zone]
    year = weather.year
    n = len(weather.t_out)
    times, solpos, clear = _solar(weather.zone, year)
    if len(times) != n:
        raise ValueError(f"weather for {year} has {n} values, expected {len(times)} (15-minute slots)")
    t = np.asarray(weather.t_out, dtype=float)
    rh = np.clip(np.asarray(weather.rh_out, dtype=float), 1.0, 100.0)
    ghi = np.clip(np.asarray(weather.ghi, dtype=float), 0.0, None)
    zen = solpos["apparent_zenith"].to_numpy()
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*dayofyear.*")
        erbs = pvlib.irradiance.erbs(ghi, zen, times)
    dni = np.nan_to_num(np.clip(np.asarray(erbs["dni"], dtype=float), 0.0, None))
    dhi = np.nan_to_num(np.clip(np.asarray(erbs["dhi"], dtype=float), 0.0, None))
    dhi = np.where(ghi > 0, dhi, 0.0)
    daily_meas = ghi.reshape(-1, SLOTS_PER_DAY).sum(axis=1)
    daily_clear = np.maximum(np.asarray(clear).reshape(-1, SLOTS_PER_DAY).sum(axis=1), 1e-6)
    cover = np.clip(np.round(10.0 * (1.0 - daily_meas / daily_clear)), 0, 10).astype(int)
    cover = np.repeat(cover, SLOTS_PER_DAY)
    dew = _dew_point(t, rh)
    p_atm = 101325.0 * (1.0 - 2.25577e-5 * site.altitude) ** 5.25588  # Pa, ASHRAE Fundamentals ch. 1 eq. 3
    local = times.tz_convert(TZ)
    dc = design_conditions(t, rh)
    ground = ground_monthly if ground_monthly is not None else monthly_means(t, year)
    lines = [
        f"LOCATION,{site.name},-,ITA,hvac_gym {weather.source},-,{site.latitude:.2f},{site.longitude:.2f},"
        f"{TIME_ZONE:.1f},{site.altitude:.1f}",
        f"DESIGN CONDITIONS,1,hvac_gym,,Heating,{dc['heat_db']:.1f},Cooling,{dc['cool_db']:.1f},{dc['cool_wb']:.1f}",
        "TYPICAL/EXTREME PERIODS,0",
        "GROUND TEMPERATURES,1,0.5,,,," + ",".join(f"{g:.2f}" for g in ground),
        # the leap-year flag: with "No", EnergyPlus skips the file's February 29 and numbers a leap year's days
        # from March on one short, so it ran a day ahead of the env (the next day's weather and dated holidays)
        f"HOLIDAYS/DAYLIGHT SAVINGS,{'Yes' if calendar.isleap(year) else 'No'},0,0,0",
        f"COMMENTS 1,hvac_gym weather for zone {weather.zone} year {year} ({weather.source})",
        "COMMENTS 2,15-minute records; radiation from Erbs decomposition; constant wind",
        f"DATA PERIODS,1,{RECORDS_PER_HOUR},Data,{local[0].strftime('%A')},1/1/{year},12/31/{year}",
    ]
    slot = np.arange(n) % SLOTS_PER_DAY
    hours = slot // RECORDS_PER_HOUR + 1
    minutes = (slot % RECORDS_PER_HOUR + 1) * (60 // RECORDS_PER_HOUR)
    months = local.month.to_numpy()
    days = local.day.to_numpy()
    rows = []
    for i in range(n):
        rows.append(
            f"{year},{months[i]},{days[i]},{hours[i]},{minutes[i]},?9?9?9?9E0?9?9?9?9?9?9?9?9?9?9?9?9?9?9?9*9*9?9*9*9,"
            f"{t[i]:.2f},{dew[i]:.2f},{rh[i]:.0f},{p_atm:.0f},{MISSING},{MISSING},{MISSING},"
            f"{ghi[i]:.1f},{dni[i]:.1f},{dhi[i]:.1f},999999,999999,999999,9999,"
            f"{WIND_DIR:.0f},{WIND_SPEED:.1f},{cover[i]},{cover[i]},9999,99999,9,999999999,999,0.999,0,88,999,0,0"
        )
    with open(path, "w", encoding="ascii") as f:
        f.write("\n".join(lines + rows) + "\n")
