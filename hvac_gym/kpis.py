"""The episode KPIs of HVACSupermarket-v0 (``info["kpis"]`` at the end of a day; BOPTEST-style) and the night
energy of the reset ``info``."""

from __future__ import annotations

from . import calendar as cal

#: KPIs of ``info["kpis"]`` at the end of an episode (units in the names; "building" = all six units, else the
#: Sales unit; ``night_*``: the closed hours before the day; ``return_*``: the reward split into its parts)
KPI_NAMES = (
    "discomfort_kh",
    "electric_kwh",
    "gas_kwh",
    "building_electric_kwh",
    "building_gas_kwh",
    "night_electric_kwh",
    "night_gas_kwh",
    "night_building_electric_kwh",
    "night_building_gas_kwh",
    "cost_eur",
    "night_cost_eur",
    "peak_electric_kw",
    "peak_gas_kw",
    "building_peak_electric_kw",
    "building_peak_gas_kw",
    "return",
    "return_energy",
    "return_comfort",
    "return_infeasible",
)
#: the columns of a step's row in the episode log
STEP_LOG_COLUMNS = 10


def night_info(night: tuple, building_cost: bool) -> dict:
    """The reset ``info``'s night energy from ``(el_s, gas_s, el_b, gas_b, cost_s, cost_b)``."""
    return {
        "night_electric_kwh": night[0],
        "night_gas_kwh": night[1],
        "night_building_electric_kwh": night[2],
        "night_building_gas_kwh": night[3],
        "night_cost_eur": night[5] if building_cost else night[4],
    }


def episode_kpis(steps_log: list, night: tuple) -> dict:
    """The KPIs (:data:`KPI_NAMES`) of the steps so far.

    :param steps_log: per step ``(p K, el_s, gas_s, el_b, gas_b, cost, night cost, r_energy, comfort, r_inf)``
    :param night: energy of the night before the day ``(el_s, gas_s, el_b, gas_b, cost_s, cost_b)``
    """
    cols = list(zip(*steps_log, strict=True)) if steps_log else [()] * STEP_LOG_COLUMNS
    pen, el_s, gas_s, el_b, gas_b, cost, night_cost, r_energy, comfort, r_inf = cols
    n = night
    h = cal.STEP_HOURS
    r_e, r_c, r_i = sum(r_energy), -sum(comfort), sum(r_inf)
    return {
        "discomfort_kh": sum(pen) * h,
        "electric_kwh": sum(el_s),
        "gas_kwh": sum(gas_s),
        "building_electric_kwh": sum(el_b),
        "building_gas_kwh": sum(gas_b),
        "night_electric_kwh": n[0],
        "night_gas_kwh": n[1],
        "night_building_electric_kwh": n[2],
        "night_building_gas_kwh": n[3],
        "cost_eur": sum(cost),
        "night_cost_eur": sum(night_cost),
        "peak_electric_kw": max(el_s, default=0.0) / h,
        "peak_gas_kw": max(gas_s, default=0.0) / h,
        "building_peak_electric_kw": max(el_b, default=0.0) / h,
        "building_peak_gas_kw": max(gas_b, default=0.0) / h,
        "return": r_e + r_c + r_i,
        "return_energy": r_e,
        "return_comfort": r_c,
        "return_infeasible": r_i,
    }
