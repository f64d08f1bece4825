"""Per-year exogenous inputs of the simulator (weather, prices, ground temperature, schedules, calendar),
cached per (zone, year, prices, ground parameters). The env (:mod:`hvac_gym.env`) re-exports every name.
"""

from __future__ import annotations

import math

import numpy as np

from . import calendar as cal
from .climate import SLOTS_PER_DAY
from .constants import CHICAGO_HALF_SWING, DOE_SLAB_GROUND_TEMPERATURES
from .params import SimParams
from .physics import (
    humidity_ratio,
    slab_ground_temperature,
)
from .prices import PriceTables, price_arrays
from .schema import _OBS_HIGH
from .weather import (
    Weather,
    check_weather,
    load_weather,
    synthetic_weather,
)

# Occupancy of Sales while open, fraction of the peak per opening hour 08..19 (shape of the DOE
# reference supermarket occupancy schedule: morning rise, lunchtime and evening peaks).
OCCUPANCY_BY_HOUR = (0.3, 0.5, 0.7, 0.8, 0.7, 0.6, 0.6, 0.7, 0.8, 0.9, 0.8, 0.5)
#: EUR/kWh, accepted energy prices (the observation bounds of the price features).
PRICE_RANGE = (0.0, float(_OBS_HIGH[3]))


def _schedules(close_hour: float):
    """Per-slot (occupancy, lights, zones_open) lists for a day closing at ``close_hour``."""
    occ, lights, zopen = [], [], []
    for s in range(SLOTS_PER_DAY):
        h = s / 4.0
        is_open = cal.OPEN_HOUR <= h < close_hour
        occ.append(OCCUPANCY_BY_HOUR[min(int(h - cal.OPEN_HOUR), len(OCCUPANCY_BY_HOUR) - 1)] if is_open else 0.0)
        staffed = cal.OPEN_HOUR - cal.START_BEFORE_OPEN <= h < close_hour
        lights.append(1.0 if staffed else None)
        zopen.append(staffed)
    return occ, lights, zopen


class _YearData:
    """Per-year exogenous inputs as Python lists (fast scalar indexing in the step)."""

    def __init__(self, zone: str, year: int, weather, prices: PriceTables, params: SimParams):
        if weather is None:
            w = synthetic_weather(zone, year)
        elif isinstance(weather, Weather):
            w = check_weather(weather, year)
        else:
            w = load_weather(weather, zone, year)
        self.weather = w
        self.t_out = w.t_out.tolist()
        self.rh_out = w.rh_out.tolist()
        self.ghi = w.ghi.tolist()
        self.poa = w.poa_south.tolist()
        self.w_out = [humidity_ratio(t, rh) for t, rh in zip(self.t_out, self.rh_out, strict=True)]
        elec, gas = price_arrays(prices, year)
        for what, arr in (("electricity", elec), ("gas", gas)):
            if not (np.isfinite(arr).all() and PRICE_RANGE[0] <= arr.min() and arr.max() <= PRICE_RANGE[1]):
                raise ValueError(
                    f"prices: the {what} price of {year} must stay in [{PRICE_RANGE[0]:g}, {PRICE_RANGE[1]:g}] "
                    f"EUR/kWh, got values in [{np.nanmin(arr):g}, {np.nanmax(arr):g}]"
                )
        self.elec = elec.tolist()
        self.gas = gas.tolist()
        self.t_ground = _ground_temperature(w.t_out, params, year)
        self.dates = cal.day_dates(year)
        self.n_days = len(self.dates)
        if w.n_days != self.n_days:
            raise ValueError(f"weather for {year} has {w.n_days} days, expected {self.n_days}")
        self.opening = cal.opening_days(year)
        self.winter = [cal.is_winter(zone, d) for d in self.dates]
        #: SimParams -> :class:`hvac_gym.rc_engine.ReferenceRun` (the building state of a continuous PI-CONST run
        #: at the start of each opening day), filled by the envs that use this year's data
        self.reference_runs: dict = {}


_YEAR_CACHE: dict = {}


def _ground_temperature(t_out: np.ndarray, params: SimParams, year: int) -> list:
    """Daily ground temperature under the slab, C, one value per day: the EnergyPlus backend's rule
    (``ground_model="slab"``) or the Kusuda-Achenbach wave (``"kusuda"``)."""
    b = params.building
    if b.ground_model == "slab":
        g = DOE_SLAB_GROUND_TEMPERATURES
        damping = 0.5 * (max(g) - min(g)) / CHICAGO_HALF_SWING
        return slab_ground_temperature(t_out, year, sum(g) / len(g), damping)
    daily = t_out.reshape(-1, SLOTS_PER_DAY).mean(axis=1)
    n = len(daily)
    w = 2.0 * np.pi / n
    t = np.arange(n)
    mean = daily.mean()
    c, s = (daily * np.cos(w * t)).mean() * 2.0, (daily * np.sin(w * t)).mean() * 2.0
    damp_len = math.sqrt(b.soil_diffusivity * n / math.pi)  # m, damping depth
    damp = math.exp(-b.ground_depth / damp_len)
    lag = b.ground_depth / damp_len  # rad
    ground = mean + b.ground_temp_offset + damp * (c * np.cos(w * t - lag) + s * np.sin(w * t - lag))
    return ground.tolist()


def _year_data(zone, year, weather, prices: PriceTables, params: SimParams) -> _YearData:
    if weather is not None:
        return _YearData(zone, year, weather, prices, params)
    b = params.building
    key = (zone, year, prices.key(), b.ground_model, b.ground_depth, b.soil_diffusivity, b.ground_temp_offset)
    yd = _YEAR_CACHE.get(key)
    if yd is None:
        if len(_YEAR_CACHE) > 8:
            _YEAR_CACHE.clear()
        yd = _YEAR_CACHE[key] = _YearData(zone, year, None, prices, params)
    return yd
