"""Property tests of HVACSupermarket-v0: action and parameter validation, reward edges, physical invariants."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from hvac_gym.constants import CP_AIR, RHO_AIR, TARP_H_MIN, TARP_STABLE, TARP_UNSTABLE, TARP_VERTICAL
from hvac_gym.controllers import PIConstController
from hvac_gym.env import (
    N_ACTIONS,
    OBS_INDEX,
    VENT_SUMMER,
    HVACSupermarketEnv,
    InvalidActionError,
    SimulationError,
    action_mask,
    comfort_penalty,
    step_reward,
    validate_action,
)
from hvac_gym.param_ranges import PARAM_RANGES, ZONE_PARAM_RANGES
from hvac_gym.params import DEFAULT_PARAMS
from hvac_gym.physics import COOL, HEAT, NIGHT, OFF, VENT, VENT_ECO, SupermarketModel, humidity_ratio
from hvac_gym.weather import WEATHER_RANGES, load_weather, synthetic_weather

FAST = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
SLOW = settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])

_ENV = HVACSupermarketEnv(zone="E", year=2017)


# ---------------------------------------------------------------------------------------------- actions
def _expected_action(x):
    """The oracle of issue 8: the action index if ``x`` is an integral action in range, else None."""
    if isinstance(x, bool | np.bool_):
        return None
    if isinstance(x, int | np.integer):
        v = int(x)
    elif isinstance(x, np.ndarray) and x.size == 1 and x.dtype.kind in "iu":
        v = int(x.reshape(-1)[0])
    else:
        return None
    return v if 0 <= v < N_ACTIONS else None


_int_dtypes = st.sampled_from([np.int8, np.int16, np.int32, np.int64, np.uint8, np.uint16, np.uint64])
_actions = st.one_of(
    st.integers(-(2**70), 2**70),
    st.integers(-3, 18),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(0, 14).map(lambda f: float(round(f))),  # integral floats (3.0) are not actions either
    st.booleans(),
    st.text(max_size=3),
    st.integers(0, 14).map(str),
    st.none(),
    st.lists(st.integers(0, 14), max_size=2),
    st.integers(0, 14).flatmap(lambda v: _int_dtypes.map(lambda d: d(v))),
    st.floats(0, 14).map(np.float32),
    hnp.arrays(_int_dtypes, hnp.array_shapes(min_dims=0, max_dims=3, max_side=2), elements=st.integers(0, 20)),
    hnp.arrays(st.sampled_from([np.float64, np.bool_, np.complex128]), st.sampled_from([(), (1,)])),
)


@FAST
@given(_actions)
def test_only_integral_actions_in_range_are_accepted(action):
    env = _ENV
    if env._day is None or env._t >= env._n_steps - 1:
        env.reset(options={"day": "2017-01-10"})
    expected = _expected_action(action)
    t_before = env._t
    if expected is None:
        with pytest.raises(InvalidActionError, match=r"action must be"):
            env.step(action)
        assert env._t == t_before  # a rejected action does not advance the simulation
        with pytest.raises((ValueError, TypeError)):
            validate_action(action)
    else:
        _, _, _, _, info = env.step(action)
        assert info["action_requested"] == expected and env._t == t_before + 1


# ---------------------------------------------------------------------------------------------- parameters
_NUMERIC = sorted(PARAM_RANGES)


def _outside(name: str, draw_value: float):
    rng = PARAM_RANGES[name]
    if draw_value >= 0:
        return rng.high + 1.0 + draw_value if rng.high != math.inf else None
    return rng.low - 1.0 + draw_value if not rng.low_open else rng.low + draw_value


@FAST
@given(
    st.sampled_from(_NUMERIC),
    st.one_of(
        st.sampled_from([math.nan, math.inf, -math.inf, "1.0", True, None]),
        st.floats(-1e6, 1e6, allow_nan=False).map(lambda v: ("outside", v)),
    ),
)
def test_non_finite_or_unphysical_parameter_raises_naming_it(name, bad):
    if isinstance(bad, tuple):
        bad = _outside(name, bad[1])
        assume(bad is not None)
    with pytest.raises(ValueError, match=rf"'{name}' must be a finite number"):
        HVACSupermarketEnv(**{name: bad})
    with pytest.raises(ValueError, match=rf"'{name}'"):
        DEFAULT_PARAMS.replace(**{name: bad})


@FAST
@given(st.sampled_from(_NUMERIC), st.floats(0.0, 1.0))
def test_parameters_inside_their_range_are_accepted(name, u):
    rng = PARAM_RANGES[name]
    default = getattr(
        next(g for g in (DEFAULT_PARAMS.building, DEFAULT_PARAMS.ahu, DEFAULT_PARAMS.reward) if hasattr(g, name)), name
    )
    hi = rng.high if rng.high != math.inf else max(2.0 * default, 1.0)
    lo = rng.low if not rng.low_open else rng.low + 1e-6 * (hi - rng.low)
    value = lo + u * (hi - lo)
    if name in ("t_send_min", "t_send_max", "cop_min", "cop_max"):
        return  # constrained by their pair (checked below)
    assert getattr(_group(DEFAULT_PARAMS.replace(**{name: value}), name), name) == value


def _group(sp, name):
    return next(g for g in (sp.building, sp.ahu, sp.reward) if hasattr(g, name))


def test_paired_and_zone_parameters_are_checked():
    with pytest.raises(ValueError, match="'t_send_min' < 't_send_max'"):
        DEFAULT_PARAMS.replace(t_send_min=30.0, t_send_max=20.0)
    with pytest.raises(ValueError, match="'cop_min' <= 'cop_max'"):
        DEFAULT_PARAMS.replace(cop_min=4.0, cop_max=2.0)
    with pytest.raises(ValueError, match=r"winter_band\[low\]' must be a finite number"):
        HVACSupermarketEnv(winter_band=(math.nan, 22.0))
    with pytest.raises(ValueError, match="forecast_error_std"):
        HVACSupermarketEnv(forecast_error_std=math.inf)
    with pytest.raises(ValueError, match="'substeps' must be an int"):
        HVACSupermarketEnv(substeps=2.5)
    import dataclasses

    z = DEFAULT_PARAMS.building.zones
    bad = (dataclasses.replace(z[0], capacity=math.nan), *z[1:])
    with pytest.raises(ValueError, match=r"zones\['Bakery'\]\.capacity"):
        HVACSupermarketEnv(zones=bad)
    assert set(ZONE_PARAM_RANGES) == {f.name for f in dataclasses.fields(z[0]) if f.name != "name"}
    # every numeric field of the parameter dataclasses has a range
    numeric = {
        f.name
        for g in (DEFAULT_PARAMS.building, DEFAULT_PARAMS.ahu, DEFAULT_PARAMS.reward)
        for f in dataclasses.fields(g)
        if isinstance(getattr(g, f.name), float)
    }
    assert numeric <= set(PARAM_RANGES)


# ---------------------------------------------------------------------------------------------- weather
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(sorted(set(WEATHER_RANGES) - {"poa_south"})), st.floats(-1e4, 1e4), st.integers(0, 8000))
def test_weather_values_are_accepted_exactly_inside_their_range(column, value, row):
    w = synthetic_weather("B", 2017)
    idx = pd.date_range("2017-01-01", periods=len(w.t_out) // 4, freq="1h")
    df = pd.DataFrame({"temp_air": w.t_out[::4], "relative_humidity": w.rh_out[::4], "ghi": w.ghi[::4]}, index=idx)
    df.iloc[row, df.columns.get_loc(column)] = value
    lo, hi = WEATHER_RANGES[column]
    if lo <= value <= hi:
        out = load_weather(df, "B", 2017)
        assert np.isfinite(out.t_out).all() and (out.rh_out <= 100).all() and (out.ghi >= 0).all()
    else:
        with pytest.raises(ValueError, match=rf"column '{column}' has 1 value\(s\) outside the physical range"):
            load_weather(df, "B", 2017)


# ---------------------------------------------------------------------------------------------- reward
_temps = st.floats(-40.0, 60.0)
_bands = st.tuples(st.floats(5.0, 30.0), st.floats(0.1, 15.0)).map(lambda t: (t[0], t[0] + t[1]))


@FAST
@given(_temps, _bands, st.floats(0.0, 5.0))
def test_comfort_violation_zero_inside_the_band_and_growing_outside(t, band, d):
    lo, hi = band
    p, pen = comfort_penalty(t, band)
    if lo <= t <= hi:
        assert p == 0.0 and pen == 0.0
    else:
        dist = lo - t if t < lo else t - hi
        assert p == pytest.approx(dist) and pen == pytest.approx(math.exp(dist)) and pen >= 1.0
    # both edges: moving further out, by d > 0, always costs more (never less)
    for edge_t, outward in ((hi, +1.0), (lo, -1.0)):
        p1, pen1 = comfort_penalty(edge_t + outward * (0.01 + d), band)
        p2, pen2 = comfort_penalty(edge_t + outward * (0.02 + 2 * d), band)
        assert 0.0 < p1 < p2 and 1.0 < pen1 < pen2
    assert comfort_penalty(lo, band) == (0.0, 0.0) == comfort_penalty(hi, band)


@FAST
@given(st.floats(0.0, 5.0), st.floats(-10.0, 10.0), _bands, st.floats(0.0, 4.0), st.floats(0.001, 100.0))
def test_step_reward_terms(cost, offset, band, lam, penalty):
    t = band[0] + offset
    r, p, pen = step_reward(cost, t, band, lam, True, penalty)
    assert r == pytest.approx(-lam * cost - pen)
    r_inf, p2, pen2 = step_reward(cost, t, band, lam, False, penalty)
    assert (p2, pen2) == (p, pen)
    assert r_inf == pytest.approx(r - penalty) and r_inf < r  # the infeasible penalty lowers the reward


def _step_on(env, day, action):
    env.reset(options={"day": day})
    for _ in range(10):  # past the turn-off window, mid-morning
        env.step(VENT_SUMMER if not env._winter else 7)
    return env.step(action)


def test_both_comfort_edges_are_penalised_by_the_env():
    # Zone B, 17 July: Sales around 24-26 C under summer setpoint 25 C (action 10)
    above = HVACSupermarketEnv(zone="B", year=2017, summer_band=(15.0, 20.0))
    _, r, _, _, info = _step_on(above, "2017-07-17", 10)
    t = info["T_in"]["Sales"]
    assert t > 20.0
    assert info["comfort_penalty"] == pytest.approx(math.exp(t - 20.0))
    assert info["comfort_violation_kh"] == pytest.approx(0.25 * (t - 20.0))
    assert r == pytest.approx(-2.0 * info["cost_eur"] - math.exp(t - 20.0))
    below = HVACSupermarketEnv(zone="B", year=2017, summer_band=(28.0, 35.0))
    _, r, _, _, info = _step_on(below, "2017-07-17", 10)
    t = info["T_in"]["Sales"]
    assert t < 28.0
    assert info["comfort_penalty"] == pytest.approx(math.exp(28.0 - t))
    assert r == pytest.approx(-2.0 * info["cost_eur"] - math.exp(28.0 - t))
    inside = HVACSupermarketEnv(zone="B", year=2017, summer_band=(15.0, 35.0))
    _, r, _, _, info = _step_on(inside, "2017-07-17", 10)
    assert info["comfort_penalty"] == 0.0 and r == pytest.approx(-2.0 * info["cost_eur"])


def test_infeasible_penalty_lowers_the_reward():
    kw = dict(zone="B", year=2017, infeasible_penalty=5.0)
    # a winter setpoint (0) in summer is infeasible and is replaced by action 13: same physics, 5 less reward
    _, r_bad, _, _, info_bad = _step_on(HVACSupermarketEnv(**kw), "2017-07-17", 0)
    _, r_ok, _, _, info_ok = _step_on(HVACSupermarketEnv(**kw), "2017-07-17", VENT_SUMMER)
    assert not info_bad["action_feasible"] and info_bad["action_applied"] == VENT_SUMMER and info_ok["action_feasible"]
    assert info_bad["cost_eur"] == info_ok["cost_eur"] and info_bad["T_in"] == info_ok["T_in"]
    assert r_bad == pytest.approx(r_ok - 5.0) and r_bad < r_ok
    # default 0: no difference; a negative "penalty" would be a bonus: rejected
    _, r0, _, _, _ = _step_on(HVACSupermarketEnv(zone="B", year=2017), "2017-07-17", 0)
    assert r0 == pytest.approx(r_ok)
    with pytest.raises(ValueError, match="'infeasible_penalty' must be a finite number >= 0"):
        HVACSupermarketEnv(infeasible_penalty=-1.0)


# ---------------------------------------------------------------------------------------------- physics
@FAST
@given(
    st.sampled_from([HEAT, COOL, VENT, VENT_ECO, OFF, NIGHT]),
    st.floats(10.0, 30.0),  # setpoint, C
    st.floats(-50.0, 60.0),  # outdoor temperature, C
    st.floats(1.0, 100.0),  # outdoor RH, %
    st.floats(0.0, 1400.0),  # GHI, W/m2
    st.floats(0.0, 1.0),  # occupancy
    st.booleans(),  # zones open
    st.floats(0.0, 40.0),  # initial temperatures, C
    st.integers(1, 4),  # steps
)
def test_energy_is_never_negative(mode, setpoint, t_out, rh, ghi, occ, zopen, t0, n):
    m = SupermarketModel(DEFAULT_PARAMS, t_ground=12.0)
    m.reset_state(t0, 50.0)
    w_out = humidity_ratio(t_out, rh)
    for _ in range(n):
        energies = m.advance(900.0, 3, mode, setpoint, t_out, w_out, ghi, 0.5 * ghi, occ, 1.0 if zopen else 0.05, zopen)
        assert all(math.isfinite(e) and e >= 0.0 for e in energies), energies
        if mode == OFF:
            assert energies[0] == 0.0 and energies[1] == 0.0  # stopped unit: no gas, no fan, no coil


@SLOW
@given(
    st.sampled_from(["E", "B"]), st.integers(0, 360), st.lists(st.integers(0, N_ACTIONS - 1), min_size=50, max_size=50)
)
def test_sales_air_node_energy_balance_closes_over_a_day(zone, day_index, actions):
    """Over one opening day, sum of the Sales air-node heat flows x time = C_air x (T_end - T_start).

    The flows are computed here from their definitions (supply air, windows, infiltration, mass coupling,
    passive zones, convective gains, window solar, display cases) and the parameters, at the end-of-sub-step
    air temperature of the implicit scheme; one physics sub-step per 15-minute step (``substeps=1``) so each
    sub-step is visible. Tolerance: 1e-9 of the gross heat exchanged (float rounding only).
    """
    env = HVACSupermarketEnv(zone=zone, year=2017, substeps=1)
    b, a = env.params.building, env.params.ahu
    vol = b.sales_area * b.ceiling_height
    c_air = b.air_capacity_factor * RHO_AIR * CP_AIR * vol
    h_win = b.window_area * b.window_u * b.window_convective_fraction  # the window film's convective share
    m = env.model
    records = []
    orig = m.advance

    def recording_advance(dt, n_sub, mode, sp, t_out, w_out, ghi, poa, occ, lights, zopen):
        before = (m.t_a, m.t_m, list(m.t_z))
        out = orig(dt, n_sub, mode, sp, t_out, w_out, ghi, poa, occ, lights, zopen)
        records.append((dt, mode, t_out, poa, occ, lights, zopen, before, (m.t_a, list(m.t_z)), m.t_send))
        return out

    day = env.episode_days[day_index % len(env.episode_days)]
    obs, _ = env.reset(options={"day": day})
    m.advance = recording_advance
    t_start = m.t_a
    done = False
    k = 0
    while not done:
        act = actions[k % len(actions)]
        mask = action_mask(obs)
        obs, _, _, done, _ = env.step(act if mask[act] else int(np.flatnonzero(mask)[0]))
        k += 1
    net, gross = 0.0, 0.0
    for dt, mode, t_out, poa, occ, lights, zopen, (ta0, tm0, tz0), (ta1, tz1), t_send in records:
        fan = mode != OFF
        ach = b.infiltration_ach_fan_on if zopen else b.infiltration_ach  # the IDF schedule: reduced while staffed
        # TARP air-mass convection at the sub-step's start: k |T_m - T_a|^(1/3), at least the lower limit
        k_ms = b.convection_area_vertical * TARP_VERTICAL + b.convection_area_horizontal * (TARP_UNSTABLE + TARP_STABLE)
        h_min = TARP_H_MIN * (b.convection_area_vertical + 2.0 * b.convection_area_horizontal)
        h_ms = max(k_ms * abs(tm0 - ta0) ** (1.0 / 3.0), h_min)
        flows = [
            (a.supply_flow * CP_AIR * (t_send - ta1)) if fan else 0.0,  # supply air
            h_win * (t_out - ta1),  # windows
            ach * vol / 3600.0 * RHO_AIR * CP_AIR * (t_out - ta1),  # infiltration
            h_ms * (tm0 - ta1),  # building mass
            sum(z.g_sales * (0.5 * (x0 + x1) - ta1) for z, x0, x1 in zip(b.zones, tz0, tz1, strict=True)),
            (b.lights * b.lights_convective_fraction + b.plugs * b.plugs_convective_fraction) * b.sales_area * lights
            + b.people_convective_fraction * b.people_density * b.people_sensible * b.sales_area * occ,
            b.solar_to_air * b.window_area * b.window_shgc * poa,  # window solar share on air
            -b.refrigeration_sensible * b.sales_area * (1.0 if zopen else b.refrigeration_night_factor),
        ]
        net += sum(flows) * dt
        gross += sum(abs(f) for f in flows) * dt
    stored = c_air * (m.t_a - t_start)
    assert len(records) == k
    assert abs(net - stored) <= 1e-9 * gross, (net, stored, gross)


@settings(max_examples=2, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**32 - 1), st.sampled_from(["E", "B"]))
def test_the_same_seed_gives_the_same_year(seed, zone):
    def year_trace(detour: bool):
        env = HVACSupermarketEnv(zone=zone, year=2017)
        pi = PIConstController()
        if detour:  # whatever ran before, reset(seed) restarts the same year
            env.reset(seed=seed + 1, options={"random_day": True})
            for _ in range(7):
                env.step(7)
        obs, _ = env.reset(seed=seed)
        rewards, first_obs = [], []
        for ep in range(len(env.episode_days)):
            if ep:
                obs, _ = env.reset()
            first_obs.append(obs)
            done = False
            while not done:
                obs, r, _, done, _ = env.step(pi(obs))
                rewards.append(r)
        jump, _ = env.reset(seed=seed, options={"random_day": True})
        return np.array(rewards), np.array(first_obs), jump

    r1, o1, j1 = year_trace(False)
    r2, o2, j2 = year_trace(True)
    assert len(r1) == 18042  # 2017: 361 opening days
    np.testing.assert_array_equal(r1, r2)
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(j1, j2)


def test_a_physics_blow_up_raises_instead_of_being_clipped():
    env = HVACSupermarketEnv(zone="E", year=2017)
    env.reset(options={"day": "2017-01-10"})
    # a blown-up Sales temperature (2000 C: the TARP air-mass coupling, growing as |dT|^(1/3), pulls 500 C back
    # inside the bounds within a step)
    env.model.t_a = 2000.0
    with pytest.raises(SimulationError, match=r"2017-01-10 at step 2: .*t_in_sales=217\.\d+ \(bounds \[-60, 80\]\)"):
        env.step(7)
    env.reset(options={"day": "2017-01-10"})
    env.model.t_z[0] = math.nan
    with pytest.raises(SimulationError, match=r"t_in_bakery=nan"):
        env.step(7)
    # an in-range day: the observation is exactly the state, nothing clipped
    obs, _ = env.reset(options={"day": "2017-01-10"})
    assert obs[OBS_INDEX["t_in_sales"]] == np.float32(env.model.t_a)


@pytest.mark.parametrize(
    "prices, match",
    [
        ({"electricity_adder": math.nan}, r"prices\['electricity_adder'\] must be a finite number >= 0, got nan"),
        ({"gas": {2017: [math.nan] * 12}}, r"prices\['gas'\]\[2017\] must be 12 finite non-negative"),
        ({"pun": {2017: [math.inf] * 12}}, r"prices\['pun'\]\[2017\] must be 12 finite"),
        ({"band_factors": (1.0, -1.0, 1.0)}, "band_factors"),
        ({"pun": {2017: [1e6] * 12}}, r"electricity price of 2017 must stay in \[0, 10\] EUR/kWh"),
    ],
)
def test_bad_prices_raise(prices, match):
    with pytest.raises(ValueError, match=match):
        HVACSupermarketEnv(zone="E", year=2017, prices=prices)
