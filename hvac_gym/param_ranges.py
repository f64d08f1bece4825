"""Allowed ranges of the simulator's numeric parameters: :class:`Range`, :func:`check_range` and the tables
:data:`PARAM_RANGES` / :data:`ZONE_PARAM_RANGES` that :meth:`hvac_gym.params.SimParams.validate` checks.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass


@dataclass(frozen=True)
class Range:
    """Allowed values of a numeric parameter: finite, ``low <= v <= high`` (``low < v`` if ``low_open``)."""

    low: float
    high: float = math.inf
    low_open: bool = False

    def describe(self) -> str:
        if self.high == math.inf:
            return f"> {self.low:g}" if self.low_open else f">= {self.low:g}"
        return f"in {'(' if self.low_open else '['}{self.low:g}, {self.high:g}]"

    def contains(self, v: float) -> bool:
        if not math.isfinite(v) or v > self.high:
            return False
        return v > self.low if self.low_open else v >= self.low


def check_range(name: str, value, rng: Range, what: str = "simulator parameter") -> None:
    """Raise ``ValueError`` naming ``name`` unless ``value`` is a finite real number inside ``rng``.

    :param name: parameter name used in the message
    :param value: the value to check (bools and strings are rejected)
    :param rng: allowed range
    :param what: how to call the parameter in the message
    """
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
    if ok:
        try:
            ok = rng.contains(float(value))
        except (TypeError, ValueError, OverflowError):
            ok = False
    if not ok:
        raise ValueError(f"{what} {name!r} must be a finite number {rng.describe()}, got {value!r}")


POSITIVE = Range(0.0, low_open=True)
NON_NEGATIVE = Range(0.0)
FRACTION = Range(0.0, 1.0)
# Temperatures a building simulator can meet: world records of outdoor air are -89.2 C / +56.7 C
# (WMO); indoor set-points, supply air and the ground stay well inside [-60, 80] C, the bounds of the
# observation space of ``env.py``.
TEMPERATURE = Range(-60.0, 80.0)
# Comfort band edges of an occupied room, C (EN 16798-1 categories span roughly 16-28 C; a wide margin).
COMFORT_BAND_RANGE = Range(0.0, 50.0)

#: Physical range of every numeric field of BuildingParams, AHUParams and RewardParams (validated on
#: construction of the environment and by :meth:`hvac_gym.params.SimParams.replace`).
PARAM_RANGES: dict[str, Range] = {
    # building
    "sales_area": POSITIVE,
    "ceiling_height": POSITIVE,
    "air_capacity_factor": Range(1.0),  # the air node holds at least the air itself
    "mass_capacity_per_area": POSITIVE,
    "h_ms_per_area": POSITIVE,
    "convection_area_vertical": NON_NEGATIVE,
    "convection_area_horizontal": NON_NEGATIVE,
    "lights_convective_fraction": FRACTION,
    "plugs_convective_fraction": FRACTION,
    "people_convective_fraction": FRACTION,
    "ua_opaque": NON_NEGATIVE,
    "ua_ground": NON_NEGATIVE,
    "ground_depth": NON_NEGATIVE,
    "soil_diffusivity": POSITIVE,
    "ground_temp_offset": Range(-20.0, 20.0),  # K
    "window_area": NON_NEGATIVE,
    "window_u": NON_NEGATIVE,
    "window_shgc": FRACTION,
    "window_convective_fraction": FRACTION,
    "roof_solar_factor": FRACTION,
    "infiltration_ach": NON_NEGATIVE,
    "infiltration_ach_fan_on": NON_NEGATIVE,
    "lights": NON_NEGATIVE,
    "plugs": NON_NEGATIVE,
    "people_density": NON_NEGATIVE,
    "people_sensible": NON_NEGATIVE,
    "people_latent": NON_NEGATIVE,
    "lights_closed": FRACTION,
    "refrigeration_sensible": NON_NEGATIVE,
    "refrigeration_dehum": NON_NEGATIVE,
    "refrigeration_night_factor": FRACTION,
    "night_setback_heat": TEMPERATURE,
    "solar_to_air": FRACTION,
    # AHU
    "supply_flow": POSITIVE,
    "oa_per_area": NON_NEGATIVE,
    "fan_pressure": NON_NEGATIVE,
    "fan_efficiency": Range(0.0, 1.0, low_open=True),
    "fan_heat_fraction": FRACTION,
    "heating_efficiency": Range(0.0, 1.0, low_open=True),
    "heating_capacity": NON_NEGATIVE,
    "cooling_capacity": NON_NEGATIVE,
    "cop_rated": POSITIVE,
    "cop_rated_tout": TEMPERATURE,
    "cop_slope": Range(-1.0, 1.0),  # 1/K, relative COP change per K
    "cop_min": POSITIVE,
    "cop_max": POSITIVE,
    "t_send_min": TEMPERATURE,
    "t_send_max": TEMPERATURE,
    "coil_bypass": Range(0.0, 20.0),  # K
    "kp": NON_NEGATIVE,
    "ti": POSITIVE,
    "economizer_max_oa": FRACTION,
    # reward
    "lam": NON_NEGATIVE,
    "infeasible_penalty": NON_NEGATIVE,  # a penalty: it can only lower the reward
}

#: Physical range of the numeric fields of each passive zone (:class:`hvac_gym.params.ZoneParams`).
ZONE_PARAM_RANGES: dict[str, Range] = {
    "floor_area": POSITIVE,
    "ua_out": NON_NEGATIVE,
    "g_sales": NON_NEGATIVE,
    "capacity": POSITIVE,
    "gain_peak": NON_NEGATIVE,
    "gain_closed": NON_NEGATIVE,
    "heat_sp": TEMPERATURE,
    "cool_sp": TEMPERATURE,
    "heat_sp_closed": TEMPERATURE,
    "heat_capacity": NON_NEGATIVE,
    "cool_capacity": NON_NEGATIVE,
}
