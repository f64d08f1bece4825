"""Energy prices: electricity per 15 minutes and natural gas per month, in EUR/kWh.

Electricity = PUN monthly mean (Italian wholesale price, GME) x time-band factor (F1/F2/F3)
+ a network / system-charges / excise component (``electricity_adder``), all-in for a medium
business (SPEC section 4: 0.15-0.18 EUR/kWh). Gas = a monthly all-in price for non-household users
(SPEC: 0.030-0.040 EUR/kWh).

Both are overridable: pass ``prices={"pun": {2016: [12 values EUR/MWh], ...}, "gas": {...},
"band_factors": (f1, f2, f3), "electricity_adder": 0.11}`` to ``gym.make`` or build a
:class:`PriceTables` yourself.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from .calendar import day_dates, italian_holidays
from .climate import SLOTS_PER_DAY

# PUN monthly means, EUR/MWh (GME monthly reports, rounded); rescaled below so the yearly means
# equal SPEC section 4 exactly (42.78 EUR/MWh in 2016, 53.95 in 2017).
_PUN_RAW = {
    2016: (46.0, 37.9, 35.7, 32.0, 32.2, 36.8, 46.0, 40.9, 44.6, 53.6, 58.4, 54.6),
    2017: (72.2, 53.5, 43.9, 43.4, 42.9, 48.6, 53.5, 55.4, 50.0, 57.6, 65.8, 67.9),
}
_PUN_YEARLY = {2016: 42.78, 2017: 53.95}  # EUR/MWh, SPEC section 4
PUN_MONTHLY = {
    y: tuple(round(v * _PUN_YEARLY[y] / (sum(vals) / 12.0), 2) for v in vals) for y, vals in _PUN_RAW.items()
}

# Ratio of the band price to the monthly PUN (GME 2016-2017 averages: F1 ~1.15, F2 ~1.05, F3 ~0.85).
BAND_FACTORS = (1.15, 1.05, 0.85)
# Network charges, system charges (A3/ASOS), excise and supplier margin, EUR/kWh, medium business
# in 2016-2017 (ARERA tables; brings the all-in price into SPEC's 0.15-0.18 EUR/kWh).
ELECTRICITY_ADDER = 0.115

# Gas, all-in non-household price per month, EUR/kWh (PSV wholesale + network + excise; Eurostat
# band I2 ~0.030-0.040 EUR/kWh in 2016-2017, higher in winter).
GAS_MONTHLY = {
    2016: (0.036, 0.034, 0.033, 0.031, 0.030, 0.030, 0.030, 0.030, 0.031, 0.033, 0.035, 0.037),
    2017: (0.039, 0.038, 0.035, 0.033, 0.032, 0.031, 0.031, 0.031, 0.032, 0.034, 0.036, 0.038),
}


@dataclass(frozen=True)
class PriceTables:
    pun: dict = field(default_factory=lambda: dict(PUN_MONTHLY))  # year -> 12 values EUR/MWh
    gas: dict = field(default_factory=lambda: dict(GAS_MONTHLY))  # year -> 12 values EUR/kWh
    band_factors: tuple[float, float, float] = BAND_FACTORS
    electricity_adder: float = ELECTRICITY_ADDER  # EUR/kWh

    @classmethod
    def from_user(cls, spec) -> PriceTables:
        if spec is None:
            return cls()
        if isinstance(spec, PriceTables):
            return spec
        if not isinstance(spec, dict):
            raise TypeError(f"prices must be None, a dict or a PriceTables, got {type(spec).__name__}")
        known = {"pun", "gas", "band_factors", "electricity_adder"}
        unknown = set(spec) - known
        if unknown:
            raise ValueError(f"unknown key(s) {sorted(unknown)} in prices; expected a subset of {sorted(known)}")
        base = cls()
        kw = {}
        for key in ("pun", "gas"):
            if key in spec:
                table = dict(getattr(base, key))
                for y, vals in spec[key].items():
                    vals = tuple(float(v) for v in vals)
                    if len(vals) != 12 or not all(math.isfinite(v) and v >= 0 for v in vals):
                        raise ValueError(
                            f"prices[{key!r}][{y}] must be 12 finite non-negative monthly values, got {vals}"
                        )
                    table[int(y)] = vals
                kw[key] = table
        if "band_factors" in spec:
            bf = tuple(float(v) for v in spec["band_factors"])
            if len(bf) != 3 or not all(math.isfinite(v) and v >= 0 for v in bf):
                raise ValueError(f"prices['band_factors'] must be 3 finite non-negative factors (F1, F2, F3), got {bf}")
            kw["band_factors"] = bf
        if "electricity_adder" in spec:
            kw["electricity_adder"] = float(spec["electricity_adder"])
            if not (math.isfinite(kw["electricity_adder"]) and kw["electricity_adder"] >= 0):
                raise ValueError(
                    f"prices['electricity_adder'] must be a finite number >= 0, got {kw['electricity_adder']!r}"
                )
        return cls(**{**base.__dict__, **kw})

    def key(self):
        return (
            tuple(sorted((y, tuple(v)) for y, v in self.pun.items())),
            tuple(sorted((y, tuple(v)) for y, v in self.gas.items())),
            tuple(self.band_factors),
            self.electricity_adder,
        )


def time_band(weekday: int, hour: float, holiday: bool) -> int:
    """ARERA time band (0=F1, 1=F2, 2=F3). ``weekday`` 0=Monday; national holidays are F3."""
    if holiday or weekday == 6:
        return 2
    if weekday == 5:
        return 1 if 7.0 <= hour < 23.0 else 2
    if 8.0 <= hour < 19.0:
        return 0
    if 7.0 <= hour < 8.0 or 19.0 <= hour < 23.0:
        return 1
    return 2


@functools.lru_cache(maxsize=16)
def _price_arrays(key, year: int):
    pun = dict(key[0])
    gas = dict(key[1])
    bands = key[2]
    adder = key[3]
    if year not in pun or year not in gas:
        raise ValueError(f"no price table for year {year}: PUN years {sorted(pun)}, gas years {sorted(gas)}")
    dates = day_dates(year)
    n = len(dates)
    elec = np.empty(n * SLOTS_PER_DAY)
    gas_arr = np.empty(n * SLOTS_PER_DAY)
    hol = italian_holidays(year)
    hours = np.arange(SLOTS_PER_DAY) * 0.25
    for d, date in enumerate(dates):
        base = pun[year][date.month - 1] / 1000.0  # EUR/MWh -> EUR/kWh
        wd = date.weekday()
        h = date in hol
        for s in range(SLOTS_PER_DAY):
            elec[d * SLOTS_PER_DAY + s] = base * bands[time_band(wd, hours[s], h)] + adder
        gas_arr[d * SLOTS_PER_DAY : (d + 1) * SLOTS_PER_DAY] = gas[year][date.month - 1]
    elec.setflags(write=False)
    gas_arr.setflags(write=False)
    return elec, gas_arr


def price_arrays(tables: PriceTables, year: int) -> tuple[np.ndarray, np.ndarray]:
    """(electricity, gas) EUR/kWh arrays of length ``n_days * 96`` for ``year``."""
    return _price_arrays(tables.key(), int(year))
