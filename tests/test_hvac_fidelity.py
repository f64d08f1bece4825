"""Reward fidelity of the RC model against EnergyPlus (``docs/hvac_validation.md``, "Opening hours"): the reward
terms, the TARP air-mass coupling and a shoulder-month opening day on both engines."""

from __future__ import annotations

import importlib.util
import math

import pytest

from hvac_gym.controllers import PIConstController
from hvac_gym.env import HVACSupermarketEnv
from hvac_gym.params import DEFAULT_PARAMS, zone_params
from hvac_gym.physics import OFF, SupermarketModel

HAS_ENERGYPLUS = importlib.util.find_spec("pyenergyplus") is not None


def _day(env, date: str) -> dict:
    """PI-CONST through one opening day from a jump; the per-step rewards and terms and the episode's KPIs."""
    obs, _ = env.reset(seed=0, options={"day": date})
    pol = PIConstController()
    out = {"reward": [], "energy": [], "comfort": [], "infeasible": []}
    done = False
    while not done:
        obs, r, term, trunc, info = env.step(pol(obs))
        out["reward"].append(r)
        out["energy"].append(info["reward_energy"])
        out["comfort"].append(info["reward_comfort"])
        out["infeasible"].append(info["reward_infeasible"])
        done = term or trunc
    out["kpis"] = info["kpis"]
    return out


@pytest.mark.parametrize("zone, date", [("E", "2017-04-19"), ("B", "2017-11-15")])
def test_reward_terms_sum_to_the_return(zone, date):
    d = _day(HVACSupermarketEnv(zone=zone, year=2017, infeasible_penalty=1.0), date)
    for r, e, c, i in zip(d["reward"], d["energy"], d["comfort"], d["infeasible"], strict=True):
        assert math.isclose(r, e + c + i, rel_tol=1e-12, abs_tol=1e-12)
    k = d["kpis"]
    assert math.isclose(k["return"], sum(d["reward"]), rel_tol=1e-12, abs_tol=1e-9)
    assert math.isclose(k["return_energy"], sum(d["energy"]), rel_tol=1e-12, abs_tol=1e-9)
    assert math.isclose(k["return_comfort"], sum(d["comfort"]), rel_tol=1e-12, abs_tol=1e-9)
    assert k["return_comfort"] < 0.0  # a shoulder morning: the comfort term is active on this day


def test_tarp_air_mass_coupling_matches_energyplus_night():
    """The TARP coupling of the IDF's surfaces reproduces EnergyPlus's night-time air-to-surface conductance of
    the shoulder months of 2017 in zone E (``opening_diagnosis.json``): 16.30 kW/K at an hA-weighted 1.95 K,
    of which 1.46 kW/K through the four interior walls (passive-zone couplings in the RC model) -> 14.84 kW/K."""
    m = SupermarketModel(zone_params("E", DEFAULT_PARAMS), 20.0)
    h = m.k_ms * 1.95 ** (1.0 / 3.0)
    assert abs(h / 14.84e3 - 1.0) < 0.05, h
    # the former fitted constant was twice as strong
    assert m.h_ms > 2.0 * h
    # and it grows with the temperature difference, never below EnergyPlus's lower limit
    assert m.k_ms * 8.0 ** (1.0 / 3.0) == pytest.approx(2.0 * m.k_ms)
    assert m.h_ms_min > 0.0


def test_infiltration_follows_the_schedule_not_the_fan():
    """From 07:30 (staffed) the IDF's INFIL_HALF_ON_SCH halves the infiltration even while the unit is off."""
    sp = zone_params("E", DEFAULT_PARAMS.replace(zones=(), refrigeration_sensible=0.0, lights=0.0, plugs=0.0))
    out = []
    for zones_open in (False, True):
        m = SupermarketModel(sp, 20.0)
        m.reset_state(20.0, 50.0)
        m.t_m = 20.0
        m.advance(900.0, 3, OFF, 0.0, 0.0, 0.003, 0.0, 0.0, 0.0, 0.0, zones_open)
        out.append(20.0 - m.t_a)
    assert out[1] < 0.75 * out[0]  # less cooling by the cold outdoor air while staffed


@pytest.mark.skipif(not HAS_ENERGYPLUS, reason="pyenergyplus (EnergyPlus backend) not installed")
@pytest.mark.parametrize("zone, date", [("E", "2017-10-10"), ("B", "2017-04-26")])
def test_shoulder_day_comfort_agrees_with_energyplus(zone, date):
    """On a shoulder-month opening day under PI-CONST, the RC model's comfort term is within 20 % of EnergyPlus's
    (the target of the reward-fidelity issue), and its energy term within 10 %."""
    from hvac_gym.energyplus import HVACSupermarketEplusEnv

    rc = _day(HVACSupermarketEnv(zone=zone, year=2017), date)
    env = HVACSupermarketEplusEnv(zone=zone, year=2017)
    try:
        ep = _day(env, date)
    finally:
        env.close()
    c_rc, c_ep = sum(rc["comfort"]), sum(ep["comfort"])
    e_rc, e_ep = sum(rc["energy"]), sum(ep["energy"])
    assert c_ep < -10.0, c_ep  # the day is one whose morning the comfort term scores
    assert abs(c_rc / c_ep - 1.0) < 0.20, (c_rc, c_ep)
    assert abs(e_rc / e_ep - 1.0) < 0.10, (e_rc, e_ep)
