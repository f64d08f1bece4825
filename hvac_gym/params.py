"""Named parameters of the HVACSupermarket-v0 simulator, with units and sources.

Every number the simulator uses lives here. Values come from the US DOE commercial reference
building "Supermarket" (EnergyPlus ``RefBldgSuperMarketNew2004``, ASHRAE 90.1-2004 constructions),
from ISO 13790:2008 (5R1C heat-capacity classes and coupling coefficients), from the product brief
(``SPEC.md`` section 4) or, where marked ``CALIBRATED``, were tuned within a physically plausible
range so that the PI-CONST baseline reproduces the thesis's returns (see ``hvac_gym/README.md``).

A user overrides any field through ``gym.make("HVACSupermarket-v0", params={...})`` (flat names of
:class:`BuildingParams`, :class:`AHUParams` or :class:`RewardParams` fields) or by passing a full
:class:`SimParams` instance.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import numbers
from dataclasses import dataclass, field

# --- physical constants --------------------------------------------------------------------------
CP_AIR = 1005.0  # J/(kg K), specific heat of dry air at 20 C (ASHRAE Fundamentals ch. 1)
RHO_AIR = 1.2  # kg/m3, air density at 20 C, sea level (ASHRAE Fundamentals ch. 1)
H_FG = 2.45e6  # J/kg, latent heat of vaporisation of water at ~20 C (ASHRAE Fundamentals ch. 1)
P_ATM = 101325.0  # Pa, standard atmosphere
#: Magnus form of the saturation vapour pressure over water, ``A exp(B t / (t + C))`` in Pa with t in C
#: (Alduchov & Eskridge 1996): one set of coefficients for the simulator (physics) and the weather checks
MAGNUS_A, MAGNUS_B, MAGNUS_C = 610.94, 17.625, 243.04

ZONES = ("Sales", "Bakery", "Deli", "DryStorage", "Office", "Produce")
"""The six thermal zones of the DOE reference supermarket; index 0 (Sales) is agent-controlled."""


@dataclass(frozen=True)
class ZoneParams:
    """A passive (thermostat-controlled) zone: one-node RC model coupled to outdoor and to Sales."""

    name: str
    floor_area: float  # m2, DOE RefBldgSuperMarketNew2004 zone areas (SPEC section 4)
    ua_out: float  # W/K, envelope + infiltration conductance to outdoor
    g_sales: float  # W/K, conductance to the Sales zone (interior partitions + open doorways)
    capacity: float  # J/K, effective heat capacity (air + furnishings + internal mass)
    gain_peak: float  # W/m2 internal gains at full occupancy (lights + plugs + people + process)
    gain_closed: float  # W/m2 internal gains when the shop is closed (plugs, process standby)
    heat_sp: float  # C, heating setpoint of the zone's own thermostat while open
    cool_sp: float  # C, cooling setpoint of the zone's own thermostat while open
    heat_sp_closed: float  # C, night set-back heating setpoint (frost/ goods protection)
    heat_capacity: float  # W, maximum heating power of the zone's packaged unit
    cool_capacity: float  # W, maximum cooling power of the zone's packaged unit


def _passive_zones() -> tuple[ZoneParams, ...]:
    # Areas: DOE reference supermarket (SPEC section 4). Conductances: ASHRAE 90.1-2004 envelope
    # (mass wall U ~0.6, roof U ~0.36 W/m2K) over the zone's share of roof + exterior wall, plus
    # 0.2 ACH infiltration at 6.1 m ceiling height. Capacities: ISO 13790 "medium" class
    # 165 kJ/(m2 K) of floor area. Setpoints: DOE schedules (heating 21 / cooling 24 C for
    # offices, wider bands for storage). Process gains: bakery ovens and deli cooking lines.
    def z(name, area, u_env, g, gain_peak, gain_closed, hsp, csp, hsp_n):
        height = 6.1  # m, ceiling height (SPEC section 4)
        infil = 0.2 * area * height / 3600.0 * RHO_AIR * CP_AIR  # W/K, 0.2 ACH (DOE default)
        return ZoneParams(
            name=name,
            floor_area=area,
            ua_out=u_env * area + infil,
            g_sales=g,
            capacity=165e3 * area,
            gain_peak=gain_peak,
            gain_closed=gain_closed,
            heat_sp=hsp,
            cool_sp=csp,
            heat_sp_closed=hsp_n,
            heat_capacity=200.0 * area,  # W, autosized-like 200 W/m2
            cool_capacity=200.0 * area,
        )

    return (
        z("Bakery", 209.0, 0.9, 400.0, 80.0, 8.0, 19.0, 25.0, 14.0),
        z("Deli", 225.0, 0.9, 450.0, 70.0, 8.0, 19.0, 25.0, 14.0),
        z("DryStorage", 622.0, 0.7, 600.0, 8.0, 2.0, 12.0, 30.0, 10.0),
        z("Office", 89.0, 1.0, 150.0, 25.0, 3.0, 21.0, 24.0, 15.0),
        z("Produce", 711.0, 0.8, 1500.0, 30.0, 5.0, 18.0, 25.0, 13.0),
    )


@dataclass(frozen=True)
class BuildingParams:
    """Sales zone (agent-controlled): a two-node (air + mass) reduced-order model, ISO 13790 style."""

    sales_area: float = 2325.0  # m2, DOE reference supermarket Sales zone (SPEC section 4)
    ceiling_height: float = 6.1  # m, DOE reference supermarket (SPEC section 4)
    # Fast node: room air plus shelving and goods exchanging heat quickly with it. Air alone is
    # rho*cp*V = 17 MJ/K; shelves/goods/furniture add ~3x (ISO 13790 treats them as part of the
    # air node when they are "light"). CALIBRATED within [2x, 5x] of the air capacity.
    air_capacity_factor: float = 3.0  # -, multiple of the pure air capacity
    # Slow node: building mass. ISO 13790 "heavy" class 260 kJ/(m2 K) (mass walls, slab).
    mass_capacity_per_area: float = 260e3  # J/(m2 K)
    # Air-mass coupling, ISO 13790 H_ms = 9.1 W/(m2 K) x A_m, A_m = 3.0 x A_f for heavy class.
    h_ms_per_area: float = 9.1 * 3.0  # W/(m2 K) of floor area
    # Opaque envelope (roof U 0.36 + mass walls U 0.6 W/m2K, ASHRAE 90.1-2004) attached to mass.
    ua_opaque: float = 0.36 * 2325.0 + 0.6 * 800.0  # W/K (roof area + ~800 m2 exterior wall)
    # Slab on grade to the ground: ISO 13370 for a 2,325 m2 uninsulated slab (characteristic
    # dimension B' = A / (P/2) ~ 23 m) gives U ~0.25-0.3 W/(m2 K). CALIBRATED within that range.
    ua_ground: float = 0.3 * 2325.0  # W/K
    # Ground temperature below the slab: Kusuda-Achenbach annual wave at ``ground_depth`` (damped
    # and delayed first harmonic of the outdoor temperature; soil diffusivity 0.05 m2/day).
    ground_depth: float = 2.0  # m
    soil_diffusivity: float = 0.05  # m2/day (moist loam, ASHRAE Fundamentals ch. 25 order)
    ground_temp_offset: float = 1.0  # K, mean ground above mean air (snow/vegetation, Kusuda)
    # Windows: 10.9 % of wall on the south facade, U 3.24 W/m2K, SHGC 0.39 (SPEC section 4).
    window_area: float = 0.109 * 800.0  # m2
    window_u: float = 3.24  # W/(m2 K)
    window_shgc: float = 0.39  # -
    # Absorbed solar on the roof reaching the mass node (alpha 0.7 x U/h_out 0.36/25 ~ 1 %).
    roof_solar_factor: float = 0.01  # -, fraction of GHI x roof area entering as heat
    infiltration_ach: float = 0.2  # 1/h, DOE reference buildings default when the fan is off
    infiltration_ach_fan_on: float = 0.05  # 1/h, residual when the AHU pressurises the zone
    # Internal gains while open (SPEC section 4): lights 18.3, plugs 5.4 W/m2, people ~10 W/m2
    # peak (120 W/person of which 45 % latent, 11.6 m2/person).
    lights: float = 18.3  # W/m2
    plugs: float = 5.4  # W/m2
    people_density: float = 1.0 / 11.6  # person/m2 at peak
    people_sensible: float = 70.0  # W/person (ASHRAE Fundamentals, light work: 70 sens + 50 lat)
    people_latent: float = 50.0  # W/person
    lights_closed: float = 0.05  # -, fraction of lighting left on at night (security lighting)
    # Refrigerated display cases remove sensible and latent heat from Sales (SPEC: 20-40 W/m2).
    # CALIBRATED within the SPEC range.
    refrigeration_sensible: float = 25.0  # W/m2 of Sales floor, always on
    refrigeration_dehum: float = 0.4e-3  # kg/s of moisture condensed on the cases (latent credit)
    # Night curtains on open cases cut their load (and the sink) by ~40 % when the shop is closed
    # (ASHRAE Handbook - Refrigeration, ch. 15 "Retail food store refrigeration").
    refrigeration_night_factor: float = 0.6  # -
    # Outside the episodes (night, closing days) the Sales unit holds a set-back heating setpoint
    # (DOE reference supermarket heating set-back 15.6 C / 60 F); its energy is not part of rewards.
    night_setback_heat: float = 15.6  # C
    # Fraction of Sales window solar gain falling on the air node (rest on mass), ISO 13790 style.
    solar_to_air: float = 0.3  # -
    zones: tuple[ZoneParams, ...] = field(default_factory=_passive_zones)


@dataclass(frozen=True)
class AHUParams:
    """Sales packaged air-handling unit (DOE PSZ-AC with gas furnace) and its PI loop."""

    supply_flow: float = 12.0  # kg/s, ~4.3 L/(s m2): autosized for ~120 W/m2 peak load at dT 12 K
    oa_per_area: float = 1.5e-3  # m3/(s m2), Sales outdoor air 1.5 L/(s m2) (SPEC section 4)
    fan_pressure: float = 1018.0  # Pa, DOE reference supermarket fan (SPEC section 4)
    fan_efficiency: float = 0.60  # -, total fan efficiency (SPEC section 4)
    heating_efficiency: float = 0.78  # -, gas coil efficiency (SPEC section 4)
    heating_capacity: float = 350e3  # W, burner size (~150 W/m2, autosized order)
    cooling_capacity: float = 400e3  # W, DX coil (~170 W/m2 total, autosized order)
    cop_rated: float = 3.1  # -, DX COP at the rating point (SPEC section 4)
    cop_rated_tout: float = 35.0  # C, AHRI 340/360 rating outdoor temperature
    cop_slope: float = 0.025  # 1/K, relative COP change per K of outdoor temperature (DOE-2 curve)
    cop_min: float = 1.5  # -, lower clip of the COP curve
    cop_max: float = 5.5  # -, upper clip of the COP curve
    t_send_min: float = 10.0  # C, supply-air low limit (SPEC section 4)
    t_send_max: float = 50.0  # C, supply-air high limit (SPEC section 4)
    coil_bypass: float = 1.0  # K, DX coil leaving air ~1 K above the saturation temperature
    # PI loop on the supply-air temperature (5-minute control interval). Kp in K of supply air per
    # K of zone error, Ti integral time. Tuned (SIMC rule on the air-node time constant ~30 min).
    kp: float = 4.0  # K/K
    ti: float = 1800.0  # s
    substeps: int = 3  # physics sub-steps per 15-minute step (5-minute PI control interval)
    # Economizer of "only ventilation summer": full outdoor air when outdoor is cooler than Sales.
    economizer_max_oa: float = 1.0  # -, maximum outdoor-air fraction


@dataclass(frozen=True)
class RewardParams:
    """Reward of thesis section 5.2.1: r = -lambda * c - (0 inside the band else exp(p))."""

    lam: float = 2.0  # -, thesis section 5.2.1 (lambda = 2)
    # Comfort bands of the Sales zone, C, (low, high). Winter (heating season): DPR 412/93 caps
    # heating at 20 C + 2 K tolerance for commercial buildings; the lower edge 16 C is the
    # EN 16798-1 category IV winter minimum for light activity. CALIBRATED.
    winter_band: tuple[float, float] = (16.0, 22.0)
    # Summer (outside the heating season): upper edge 27 C (EN 16798-1 category III); the lower
    # edge depends on the climate zone (ZONE_DEFAULTS below) and is CALIBRATED. ``None`` = the
    # zone's default.
    summer_band: tuple[float, float] | None = None
    # Cost counted in the reward: "sales" (the agent's AHU only) or "building" (all six zones).
    # CALIBRATED: "sales" (the agent is only charged for the unit it controls).
    cost_scope: str = "sales"
    infeasible_penalty: float = 0.0  # -, extra negative reward for an infeasible action


@dataclass(frozen=True)
class SimParams:
    building: BuildingParams = field(default_factory=BuildingParams)
    ahu: AHUParams = field(default_factory=AHUParams)
    reward: RewardParams = field(default_factory=RewardParams)

    def replace(self, **overrides) -> SimParams:
        """Return a copy with flat field overrides (``supply_flow=10.0``, ``lam=1.0``, ...).

        :param overrides: flat names of :class:`BuildingParams`, :class:`AHUParams` or :class:`RewardParams`
            fields and their new values
        :return: the validated new parameters
        :raises ValueError: an unknown name (with the closest known names) or an invalid value
        """
        groups = {"building": {}, "ahu": {}, "reward": {}}
        names = {g: {f.name for f in dataclasses.fields(getattr(self, g))} for g in groups}
        for key, value in overrides.items():
            owners = [g for g in groups if key in names[g]]
            if not owners:
                raise ValueError(unknown_name_message(key, (), "simulator parameter"))
            groups[owners[0]][key] = value
        new = {g: dataclasses.replace(getattr(self, g), **groups[g]) for g in groups}
        out = SimParams(**new)
        out.validate()
        return out

    def validate(self) -> None:
        """Check every numeric parameter against its physical range (:data:`PARAM_RANGES`).

        :raises ValueError: naming the first invalid parameter, its allowed range and the value got
        """
        b, a, r = self.building, self.ahu, self.reward
        for group in (b, a, r):
            for f in dataclasses.fields(group):
                if f.name in PARAM_RANGES:
                    check_range(f.name, getattr(group, f.name), PARAM_RANGES[f.name])
        if not (isinstance(a.substeps, int) and not isinstance(a.substeps, bool) and 1 <= a.substeps <= 900):
            raise ValueError(f"simulator parameter 'substeps' must be an int in [1, 900], got {a.substeps!r}")
        if not a.t_send_min < a.t_send_max:
            raise ValueError(
                f"simulator parameters 't_send_min' < 't_send_max' required, got {a.t_send_min!r} >= {a.t_send_max!r}"
            )
        if not a.cop_min <= a.cop_max:
            raise ValueError(f"simulator parameters 'cop_min' <= 'cop_max' required, got {a.cop_min!r} > {a.cop_max!r}")
        for nm, band in (("winter_band", r.winter_band), ("summer_band", r.summer_band)):
            if band is None:
                continue
            if isinstance(band, str | bytes) or not hasattr(band, "__len__") or len(band) != 2:
                raise ValueError(f"simulator parameter {nm!r} must be (low, high), got {band!r}")
            for edge, v in zip(("low", "high"), band, strict=True):
                check_range(f"{nm}[{edge}]", v, COMFORT_BAND_RANGE)
            if not band[0] < band[1]:
                raise ValueError(f"simulator parameter {nm!r} must be (low, high) with low < high, got {band!r}")
        if r.cost_scope not in ("sales", "building"):
            raise ValueError(f"simulator parameter 'cost_scope' must be 'sales' or 'building', got {r.cost_scope!r}")
        if not isinstance(b.zones, tuple | list) or not all(isinstance(z, ZoneParams) for z in b.zones):
            raise ValueError(f"simulator parameter 'zones' must be a tuple of ZoneParams, got {b.zones!r}")
        for z in b.zones:
            for f in dataclasses.fields(z):
                if f.name in ZONE_PARAM_RANGES:
                    check_range(f"zones[{z.name!r}].{f.name}", getattr(z, f.name), ZONE_PARAM_RANGES[f.name])
            if not z.heat_sp <= z.cool_sp:
                raise ValueError(
                    f"simulator parameter zones[{z.name!r}]: heat_sp <= cool_sp required, got {z.heat_sp} > {z.cool_sp}"
                )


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
#: construction of the environment and by :meth:`SimParams.replace`).
PARAM_RANGES: dict[str, Range] = {
    # building
    "sales_area": POSITIVE,
    "ceiling_height": POSITIVE,
    "air_capacity_factor": Range(1.0),  # the air node holds at least the air itself
    "mass_capacity_per_area": POSITIVE,
    "h_ms_per_area": POSITIVE,
    "ua_opaque": NON_NEGATIVE,
    "ua_ground": NON_NEGATIVE,
    "ground_depth": NON_NEGATIVE,
    "soil_diffusivity": POSITIVE,
    "ground_temp_offset": Range(-20.0, 20.0),  # K
    "window_area": NON_NEGATIVE,
    "window_u": NON_NEGATIVE,
    "window_shgc": FRACTION,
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

#: Physical range of the numeric fields of each passive zone (:class:`ZoneParams`).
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


def parameter_names() -> list[str]:
    """Flat names accepted as simulator parameter overrides (sorted)."""
    return sorted(f.name for cls in (BuildingParams, AHUParams, RewardParams) for f in dataclasses.fields(cls))


def unknown_name_message(name: str, env_arguments, what: str = "argument") -> str:
    """Message for an unknown keyword: the closest valid names (difflib) first, then the environment's
    own arguments, then the simulator parameters.

    :param name: the unknown keyword
    :param env_arguments: names of the environment's own arguments (listed before the physics names)
    :param what: how to call the keyword in the message
    """
    env_arguments = list(env_arguments)
    physics = parameter_names()
    close = difflib.get_close_matches(name, env_arguments + physics, n=3, cutoff=0.6)
    hint = f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
    env_part = f" environment arguments: {', '.join(env_arguments)};" if env_arguments else ""
    return f"unknown {what} {name!r}{hint}{env_part} simulator parameters: {', '.join(physics)}"


DEFAULT_PARAMS = SimParams()

# Zone-specific defaults (CALIBRATED, see hvac_gym/README.md): the lower edge of the summer comfort
# band. With the cooling-only actions of the summer season (thesis Table 5.7), cold shoulder-season
# mornings are the comfort risk; the edges reproduce the thesis's PI-CONST returns in each zone.
ZONE_DEFAULTS = {
    "E": {"summer_band": (19.7, 27.0)},
    "B": {"summer_band": (18.0, 27.0)},
}


def zone_params(zone: str, base: SimParams | None = None) -> SimParams:
    """``base`` (default :data:`DEFAULT_PARAMS`) with the zone's defaults filled where unset."""
    base = DEFAULT_PARAMS if base is None else base
    if base.reward.summer_band is None:
        base = dataclasses.replace(
            base, reward=dataclasses.replace(base.reward, summer_band=ZONE_DEFAULTS[zone]["summer_band"])
        )
    return base
