"""HVACSupermarket-v0: API conformance, physics sanity, feasibility masks, determinism, bad input."""

from __future__ import annotations

import datetime as dt
import warnings

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hvac_gym
from hvac_gym import calendar as cal
from hvac_gym.climate import SLOTS_PER_DAY
from hvac_gym.constants import P_ATM
from hvac_gym.env import (
    ACTION_NAMES,
    ENV_ARGUMENTS,
    OBS_DIM,
    OBS_INDEX,
    OBSERVATION_NAMES,
    TURN_OFF,
    VENT_SUMMER,
    VENT_WINTER,
    HVACSupermarketEnv,
    InvalidActionError,
    action_mask,
)
from hvac_gym.params import DEFAULT_PARAMS
from hvac_gym.physics import OFF, SupermarketModel, p_sat
from hvac_gym.prices import PUN_MONTHLY, PriceTables, price_arrays
from hvac_gym.weather import MAX_GAP_HOURS, WeatherGapWarning, load_weather, synthetic_weather


def run_day(env, policy, **reset_kw):
    obs, info = env.reset(**reset_kw)
    infos, obs_l = [], [obs]
    done = False
    while not done:
        obs, r, term, trunc, info = env.step(policy(obs))
        assert not term
        done = trunc
        info["reward"] = r
        infos.append(info)
        obs_l.append(obs)
    return obs_l, infos


def test_registered_and_made_with_kwargs():
    env = gym.make("HVACSupermarket-v0", zone="E", year=2017)
    obs, info = env.reset(seed=0)
    assert obs.shape == (OBS_DIM,) == env.observation_space.shape and obs.dtype == np.float32
    assert env.action_space.n == 15 == len(ACTION_NAMES)
    assert env.unwrapped.observation_names == OBSERVATION_NAMES and len(OBSERVATION_NAMES) == 28
    assert info["date"] == "2017-01-02"  # 1 January is a closing day
    env.close()
    assert gym.spec("HVACSupermarket-v0").entry_point == "hvac_gym.env:HVACSupermarketEnv"


def test_gymnasium_check_env():
    from gymnasium.utils.env_checker import check_env

    check_env(HVACSupermarketEnv(zone="B", year=2016), skip_render_check=True)


def test_sb3_check_env():
    from stable_baselines3.common.env_checker import check_env

    check_env(HVACSupermarketEnv(zone="E", year=2017), warn=True)


def test_episode_shape_and_calendar():
    env = HVACSupermarketEnv(zone="E", year=2016)
    obs_l, infos = run_day(env, lambda o: 7, seed=0)
    assert len(infos) == 50 and infos[-1]["timestep"] == 50
    assert [o[OBS_INDEX["timestep"]] for o in obs_l[:3]] == [1, 2, 3]
    assert obs_l[0][OBS_INDEX["steps_left"]] == 50 and obs_l[-1][OBS_INDEX["steps_left"]] == 0
    # thesis dataset size: 362 opening days, 18,092 steps in 2016
    days = cal.opening_days(2016)
    assert len(days) == 362
    assert sum(cal.episode_steps(cal.day_dates(2016)[d]) for d in days) == 18092
    # early closing on 24 December: 46 steps
    _, infos = run_day(env, lambda o: 7, options={"day": "2016-12-24"})
    assert len(infos) == 46
    # info["action_mask"] is the mask of the next step: turning off allowed at steps 45 and 46
    assert [bool(i["action_mask"][TURN_OFF]) for i in infos[42:45]] == [False, True, True]
    with pytest.raises(ValueError, match="not an opening day"):
        env.reset(options={"day": "2016-12-25"})


def test_reset_walks_through_the_year_day_by_day():
    env = HVACSupermarketEnv(zone="B", year=2017, start_date="2017-04-14", end_date="2017-04-20")
    dates = []
    for i in range(7):
        obs, info = env.reset(seed=0 if i == 0 else None)
        dates.append(info["date"])
        done = False
        while not done:
            *_, done, _ = env.step(env.action_space.sample(mask=env.action_masks().astype(np.int8)))
    # Easter Sunday 2017 (16 April) is closed; after the last day the period wraps around
    assert dates == ["2017-04-14", "2017-04-15", "2017-04-17", "2017-04-18", "2017-04-19", "2017-04-20", "2017-04-14"]


def _pi_like(setpoint_action):
    def policy(obs):
        m = action_mask(obs)
        return setpoint_action if m[setpoint_action] else (VENT_WINTER if obs[0] > 0.5 else VENT_SUMMER)

    return policy


def test_higher_winter_setpoint_costs_more_gas_and_warms_sales():
    env = HVACSupermarketEnv(zone="E", year=2017)
    res = []
    for a in (0, 3, 6):
        _, infos = run_day(env, lambda o, a=a: a, options={"day": "2017-01-16"})
        res.append((sum(i["gas_kwh"] for i in infos), np.mean([i["T_in"]["Sales"] for i in infos])))
    assert res[0][0] < res[1][0] < res[2][0]
    assert res[0][1] < res[1][1] < res[2][1]
    assert abs(res[2][1] - 18.0) < 0.6  # the PI loop tracks the setpoint


def test_lower_summer_setpoint_costs_more_electricity():
    env = HVACSupermarketEnv(zone="B", year=2017)
    el, temp, gas = [], [], []
    for a in (8, 10, 12):
        # a hot day: on milder July days simulator 6 keeps Sales below 25 C (no cooling at 25 or 26 C)
        _, infos = run_day(env, lambda o, a=a: a, options={"day": "2017-07-24"})
        el.append(sum(i["electric_kwh"] for i in infos))
        temp.append(max(i["T_in"]["Sales"] for i in infos[8:]))
        gas.append([i["gas_kwh"] for i in infos])
    assert el[0] > el[1] > el[2]
    assert temp[0] < temp[2]
    # summer setpoints run the DX coil only: the Sales gas coil never fires, for any of the three days
    assert all(g == 0.0 for day in gas for g in day)
    # ... while a winter setpoint on a winter day does burn gas (the check above could fail)
    _, winter = run_day(env, lambda o: 6, options={"day": "2017-01-16"})
    assert sum(i["gas_kwh"] for i in winter) > 1.0


def test_turning_off_drifts_toward_outdoor():
    params = DEFAULT_PARAMS.replace(
        refrigeration_sensible=0.0, lights=0.0, plugs=0.0, people_density=0.0, refrigeration_dehum=0.0, zones=()
    )
    for t_out in (0.0, 35.0):
        m = SupermarketModel(params, t_ground=t_out)
        m.reset_state(20.0, 50.0)
        gaps = []
        for _ in range(96 * 3):
            gas_s, el_s, _, _ = m.advance(900.0, 1, OFF, 0.0, t_out, 0.005, 0.0, 0.0, 0.0, 0.0, False)
            assert gas_s == 0.0 and el_s == 0.0  # the unit is stopped: no energy
            gaps.append(abs(m.t_a - t_out))
        assert all(b <= a + 1e-9 for a, b in zip(gaps, gaps[1:], strict=False))
        assert gaps[-1] < 0.6 * gaps[0]


def test_energy_cost_never_negative_and_humidity_bounded():
    env = HVACSupermarketEnv(zone="B", year=2017)
    rng = np.random.default_rng(1)
    for day in ("2017-01-10", "2017-04-03", "2017-08-01", "2017-11-20"):
        obs, _ = env.reset(options={"day": day})
        lo, hi = env._band
        done = False
        while not done:
            obs, r, _, done, i = env.step(int(rng.choice(np.flatnonzero(action_mask(obs)))))
            for k in ("electric_kwh", "gas_kwh", "building_electric_kwh", "building_gas_kwh", "cost_eur"):
                assert i[k] >= 0.0, k
            # the moisture balance itself stays physical: the RH of the model's humidity ratio, computed
            # here without the clipping of ``relative_humidity``, is in (0, 100] (no supersaturated air)
            t, w = i["T_in"]["Sales"], env.model.w
            assert 0.0 < 100.0 * (w * P_ATM / (0.622 + w)) / p_sat(t) <= 100.0
            # the comfort violation is the distance to the band (both edges), zero exactly inside it
            dist = max(lo - t, 0.0) + max(t - hi, 0.0)
            assert i["comfort_violation_kh"] == pytest.approx(0.25 * dist, abs=1e-12)
            assert (i["comfort_penalty"] > 0.0) == (not lo <= t <= hi)
            assert set(i["T_in"]) == set(hvac_gym.params.ZONES)
            assert r <= 0.0


def test_reward_formula():
    env = HVACSupermarketEnv(zone="E", year=2017)
    _, infos = run_day(env, lambda o: 7, options={"day": "2017-02-01"})
    lo, hi = env.params.reward.winter_band
    for i in infos:
        t = i["T_in"]["Sales"]
        p = max(lo - t, 0) + max(t - hi, 0)
        pen = 0.0 if lo <= t <= hi else np.exp(p)
        assert i["reward"] == pytest.approx(-2.0 * i["cost_eur"] - pen)
        assert i["comfort_violation_kh"] == pytest.approx(0.25 * p)


def test_masks_follow_table_5_7():
    env = HVACSupermarketEnv(zone="E", year=2017)
    winter_set, summer_set = set(range(7)), set(range(8, 13))
    for day, winter in (("2017-01-10", True), ("2017-04-15", True), ("2017-04-18", False), ("2017-10-16", True)):
        obs, info = env.reset(options={"day": day})
        for t in range(1, 51):
            m = env.action_masks()
            assert (obs[0] > 0.5) == winter
            allowed = set(np.flatnonzero(m))
            expect = (winter_set if winter else summer_set) | {7, 13}
            if t <= 2 or t >= 49:
                expect |= {TURN_OFF}
            assert allowed == expect, (day, t)
            np.testing.assert_array_equal(action_mask(obs), m)
            obs, *_ = env.step(7)
    b = HVACSupermarketEnv(zone="B", year=2017)
    obs, _ = b.reset(options={"day": "2017-03-31"})
    assert obs[0] == 1.0
    obs, _ = b.reset(options={"day": "2017-04-01"})
    assert obs[0] == 0.0


def test_action_mask_of_obs_equals_env_mask_along_a_year():
    env = HVACSupermarketEnv(zone="B", year=2016)
    obs, info = env.reset(seed=3)
    n = 0
    for ep in range(len(env.episode_days)):
        if ep:
            obs, info = env.reset()
        np.testing.assert_array_equal(info["action_mask"], action_mask(obs))
        done = False
        while not done:
            m = env.action_masks()
            np.testing.assert_array_equal(m, action_mask(obs))
            a = 14 if m[14] else (4 if m[4] else 10)
            obs, _, _, done, info = env.step(a)
            n += 1
    assert n == 18092
    batch = np.stack([obs, obs])
    assert action_mask(batch).shape == (2, 15)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.integers(0, 14), min_size=1, max_size=60), st.sampled_from(["E", "B"]), st.integers(0, 360))
def test_random_actions_never_crash_and_report_feasibility(actions, zone, day_index):
    env = _ENVS[zone]
    day = env.episode_days[day_index % len(env.episode_days)]
    obs, info = env.reset(options={"day": day})
    for a in actions:
        mask = env.action_masks()
        obs, r, term, trunc, info = env.step(a)
        assert info["action_feasible"] == bool(mask[a])
        if mask[a]:
            assert info["action_applied"] == a
        else:
            assert info["action_applied"] in (VENT_WINTER, VENT_SUMMER) and mask[info["action_applied"]]
        # no clipping: the observation is the simulated state itself, inside the bounds
        assert np.isfinite(r) and env.observation_space.contains(obs)
        assert obs[OBS_INDEX["t_in_sales"]] == np.float32(info["T_in"]["Sales"])
        assert obs[OBS_INDEX["t_in_bakery"]] == np.float32(info["T_in"]["Bakery"])
        assert obs[OBS_INDEX["t_send_sales"]] == np.float32(info["T_send"])
        if trunc:
            obs, info = env.reset()


_ENVS = {"E": HVACSupermarketEnv(zone="E", year=2017), "B": HVACSupermarketEnv(zone="B", year=2016)}


def test_bad_actions_raise_clearly():
    env = HVACSupermarketEnv()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be in"):
        env.step(15)
    with pytest.raises(ValueError, match="action must be an int"):
        env.step("heat")
    # issue 8: non-integral actions used to be truncated by int() and run
    for bad in (3.7, "3", True, np.float64(3.0), np.array([3.0]), np.array([3, 4]), None):
        with pytest.raises(InvalidActionError, match="action must be an int"):
            env.step(bad)
        with pytest.raises((ValueError, TypeError)):
            env.step(bad)
    for good in (3, np.int64(3), np.uint8(3), np.array(3), np.array([3]), np.array([[3]], dtype=np.int32)):
        _, _, _, _, info = env.step(good)
        assert info["action_requested"] == 3 and type(info["action_requested"]) is int


def test_deterministic_for_a_seed():
    def trace(seed):
        env = HVACSupermarketEnv(zone="E", year=2017, start_date="2017-03-01")
        out = []
        obs, _ = env.reset(seed=seed)
        for _ in range(120):
            a = int(np.flatnonzero(env.action_masks())[len(out) % 3])
            obs, r, _, trunc, _ = env.step(a)
            out.append(np.append(obs, r))
            if trunc:
                env.reset()
        return np.array(out)

    np.testing.assert_array_equal(trace(5), trace(5))
    a, b = trace(5), trace(6)
    f = OBS_INDEX["t_out_forecast4"]
    assert not np.array_equal(a[:, f], b[:, f])  # only the forecast error depends on the seed
    np.testing.assert_array_equal(np.delete(a, [f, OBS_DIM], axis=1), np.delete(b, [f, OBS_DIM], axis=1))


def test_weather_is_deterministic_and_plausible():
    w1 = synthetic_weather("E", 2017)
    synthetic_weather.cache_clear()
    w2 = synthetic_weather("E", 2017)
    np.testing.assert_array_equal(w1.t_out, w2.t_out)
    np.testing.assert_array_equal(w1.ghi, w2.ghi)
    assert len(w1.t_out) == 365 * SLOTS_PER_DAY and len(synthetic_weather("B", 2016).t_out) == 366 * SLOTS_PER_DAY
    t = w1.t_out.reshape(365, SLOTS_PER_DAY)
    jan, jul = t[:31], t[181:212]
    assert jan.max(axis=1).mean() == pytest.approx(6.1, abs=1.0) and jul.min(axis=1).mean() == pytest.approx(
        17.3, abs=1.0
    )
    h = w1.ghi.reshape(365, SLOTS_PER_DAY).sum(axis=1) * 900 / 1e6
    assert h[:31].mean() == pytest.approx(4.0, rel=0.05) and h[181:212].mean() == pytest.approx(23.5, rel=0.05)
    assert (w1.ghi[::SLOTS_PER_DAY] == 0).all()  # midnight is dark
    assert ((w1.rh_out >= 0) & (w1.rh_out <= 100)).all()
    assert not np.array_equal(synthetic_weather("B", 2017).t_out, w1.t_out)


def test_prices_match_the_spec():
    tables = PriceTables()
    assert np.mean(PUN_MONTHLY[2016]) == pytest.approx(42.78, abs=0.05)
    assert np.mean(PUN_MONTHLY[2017]) == pytest.approx(53.95, abs=0.05)
    elec, gas = price_arrays(tables, 2017)
    assert 0.15 <= elec.mean() <= 0.18 and 0.030 <= gas.mean() <= 0.040
    monday = dt.date(2017, 1, 9).timetuple().tm_yday - 1
    assert elec[monday * 96 + 12 * 4] > elec[monday * 96 + 3 * 4]  # F1 noon > F3 night
    cheap = PriceTables.from_user({"electricity_adder": 0.0, "gas": {2017: [0.01] * 12}})
    e2, g2 = price_arrays(cheap, 2017)
    assert (e2 < elec).all() and (g2 == 0.01).all()
    env = HVACSupermarketEnv(zone="E", prices={"gas": {2017: [0.0] * 12}, "electricity_adder": 0.0})
    env.reset(options={"day": "2017-01-16"})
    _, _, _, _, info = env.step(6)
    assert info["cost_eur"] == pytest.approx(info["electric_kwh"] * env.data.elec[15 * 96 + 30])


def _weather_frame(zone="E", year=2017):
    w = synthetic_weather(zone, year)
    idx = pd.date_range(f"{year}-01-01", periods=len(w.t_out), freq="15min")
    return pd.DataFrame({"temp_air": w.t_out, "relative_humidity": w.rh_out, "ghi": w.ghi}, index=idx)


def test_user_weather_dataframe_csv_and_epw(tmp_path):
    df = _weather_frame()
    env_df = HVACSupermarketEnv(zone="E", year=2017, weather=df)
    env_syn = HVACSupermarketEnv(zone="E", year=2017)
    o1, _ = env_df.reset(seed=0)
    o2, _ = env_syn.reset(seed=0)
    # the same 15-minute data as a DataFrame gives the same year, bit for bit
    np.testing.assert_array_equal(env_df.data.t_out, env_syn.data.t_out)
    np.testing.assert_array_equal(env_df.data.ghi, env_syn.data.ghi)
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(env_df.step(4)[0], env_syn.step(4)[0])
    hourly = df.iloc[::4].copy()
    path = tmp_path / "w.csv"
    hourly.rename_axis("time").reset_index().to_csv(path, index=False)
    env_csv = HVACSupermarketEnv(zone="E", year=2017, weather=str(path))
    assert abs(np.mean(env_csv.data.t_out) - np.mean(env_syn.data.t_out)) < 0.1
    # a typical-year EPW (any year) is mapped onto the requested year
    epw = tmp_path / "w.epw"
    head = ["LOCATION,Bergamo,-,ITA,synthetic,160760,45.7,9.7,1.0,249.0"] + ["X"] * 7
    rows = []
    for i, (ts, r) in enumerate(hourly.iterrows()):
        ts = ts + pd.Timedelta(hours=1)
        f = [1999, ts.month, ts.day, ts.hour if ts.hour else 24, 0, "?", r.temp_air, 0, r.relative_humidity]
        f += [101325, 0, 0, 0, r.ghi, 0, 0] + [0] * 19
        if ts.hour == 0:
            prev = ts - pd.Timedelta(days=1)
            f[1], f[2] = prev.month, prev.day
        rows.append(",".join(str(x) for x in f))
        if i >= 8759:
            break
    epw.write_text("\n".join(head + rows) + "\n")
    env_epw = HVACSupermarketEnv(zone="E", year=2016, weather=str(epw))
    assert len(env_epw.data.t_out) == 366 * SLOTS_PER_DAY
    assert abs(np.mean(env_epw.data.t_out) - np.mean(env_syn.data.t_out)) < 0.5


def test_bad_kwargs_give_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="unknown climate zone 'Z'"):
        gym.make("HVACSupermarket-v0", zone="Z")
    with pytest.raises(ValueError, match="year 2018 is outside"):
        HVACSupermarketEnv(year=2018)
    with pytest.raises(TypeError, match="year must be an int"):
        HVACSupermarketEnv(year="2017")
    with pytest.raises(ValueError, match="unknown argument 'supply_flw'; did you mean 'supply_flow'"):
        HVACSupermarketEnv(supply_flw=3.0)
    with pytest.raises(ValueError, match="unknown simulator parameter 'supply_flw'; did you mean 'supply_flow'"):
        HVACSupermarketEnv(params={"supply_flw": 3.0})
    with pytest.raises(ValueError, match="'supply_flow' must be a finite number > 0"):
        HVACSupermarketEnv(params={"supply_flow": -1.0})
    with pytest.raises(ValueError, match="winter_band"):
        HVACSupermarketEnv(winter_band=(22.0, 16.0))
    with pytest.raises(ValueError, match="cost_scope"):
        HVACSupermarketEnv(cost_scope="everything")
    bad = tmp_path / "bad.csv"
    bad.write_text("time,temp_air,ghi\n2017-01-01 00:00,1.0,0\n")
    with pytest.raises(ValueError, match=r"bad\.csv.*relative_humidity"):
        HVACSupermarketEnv(weather=str(bad))
    nonnum = tmp_path / "nonnum.csv"
    df = _weather_frame().iloc[::4].rename_axis("time").reset_index()
    df["ghi"] = df["ghi"].astype(object)
    df.loc[5, "ghi"] = "cloudy"
    df.to_csv(nonnum, index=False)
    with pytest.raises(ValueError, match=r"nonnum\.csv.*'ghi'.*non-numeric"):
        HVACSupermarketEnv(weather=str(nonnum))
    short = tmp_path / "short.csv"
    _weather_frame().iloc[:400].rename_axis("time").reset_index().to_csv(short, index=False)
    with pytest.raises(ValueError, match="does not cover year 2017"):
        HVACSupermarketEnv(weather=str(short))
    with pytest.raises(FileNotFoundError, match="missing.epw"):
        HVACSupermarketEnv(weather=str(tmp_path / "missing.epw"))
    with pytest.raises(ValueError, match="not a readable EPW"):
        (tmp_path / "junk.epw").write_text("hello\n")
        HVACSupermarketEnv(weather=str(tmp_path / "junk.epw"))
    with pytest.raises(ValueError, match="unknown key"):
        HVACSupermarketEnv(prices={"petrol": 1})
    with pytest.raises(ValueError, match="start_date"):
        HVACSupermarketEnv(start_date="2016-05-01")
    env = HVACSupermarketEnv()
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"dya": 3})


def test_param_overrides_reach_the_physics():
    env = HVACSupermarketEnv(zone="E", supply_flow=8.0, lam=1.0, winter_band=(15.0, 23.0))
    assert env.params.ahu.supply_flow == 8.0 and env.params.reward.lam == 1.0
    assert env.model.fan_w == pytest.approx(8.0 / 1.2 * 1017.592 / 0.6006)  # IDF Fan:ConstantVolume PSZ-AC:4_Fan
    # one comfort rule for both zones (EN ISO 7730 Table A.5, department store, category C)
    assert HVACSupermarketEnv(zone="E").params.reward.summer_band == (20.0, 26.0)
    assert HVACSupermarketEnv(zone="B").params.reward.summer_band == (20.0, 26.0)
    assert HVACSupermarketEnv(zone="B", summer_band=(21.0, 25.0)).params.reward.summer_band == (21.0, 25.0)


def test_maskable_ppo_sees_the_masks():
    from sb3_contrib.common.maskable.utils import get_action_masks
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = DummyVecEnv([lambda: HVACSupermarketEnv(zone="B")])
    venv.reset()
    m = get_action_masks(venv)
    assert m.shape == (1, 15) and m[0, 14]  # 2 January: first step of the day, turning off allowed
    np.testing.assert_array_equal(m[0], venv.envs[0].unwrapped.action_masks())


def test_render_ansi():
    env = HVACSupermarketEnv(render_mode="ansi")
    env.reset(seed=0)
    assert "T_sales" in env.render()


def _hourly_frame(year=2017):
    return _weather_frame("E", year).iloc[::4].copy()


def test_user_weather_out_of_physical_range_is_an_error(tmp_path):
    # issue 8: 5000 C crashed mid-step, -300 C gave a reward of -1.9e88; now both fail at construction
    for col, value in (("temp_air", 5000.0), ("temp_air", -300.0), ("relative_humidity", 150.0), ("ghi", -50.0)):
        df = _hourly_frame()
        df.iloc[100, df.columns.get_loc(col)] = value
        with pytest.raises(
            ValueError, match=rf"'{col}' has 1 value\(s\) outside the physical range.*2017-01-05 04:00:00: {value}"
        ):
            HVACSupermarketEnv(zone="E", year=2017, weather=df)
    df = _hourly_frame()
    df.iloc[7, 0] = np.inf
    with pytest.raises(ValueError, match="'temp_air'.*outside the physical range"):
        load_weather(df, "E", 2017)


def test_user_weather_duplicated_timestamps_are_named(tmp_path):
    df = _hourly_frame()
    dup = pd.concat([df, df.iloc[[10, 20]].assign(temp_air=99.0)])
    with pytest.raises(ValueError, match=r"2 duplicated timestamp\(s\) \(2017-01-01 10:00:00, 2017-01-01 20:00:00\)"):
        load_weather(dup, "E", 2017)
    path = tmp_path / "dup.csv"
    dup.rename_axis("time").reset_index().to_csv(path, index=False)
    with pytest.raises(ValueError, match=r"dup\.csv.*duplicated timestamp"):
        HVACSupermarketEnv(zone="E", year=2017, weather=str(path))


def test_user_weather_short_gaps_are_interpolated_with_a_warning_long_gaps_fail():
    df = _hourly_frame()
    full = load_weather(df, "E", 2017)
    # 3 missing hourly rows (one 4-hour spacing) and 2 empty GHI cells: 3 + 2 = 5 hours interpolated
    gappy = df.drop(df.index[[500, 501, 502]])
    gappy.iloc[3000:3002, gappy.columns.get_loc("ghi")] = np.nan
    with pytest.warns(WeatherGapWarning, match=r"interpolated 5\.00 h of missing data in year 2017 \(2 gap"):
        w = load_weather(gappy, "E", 2017)
    # the filled hours are the straight line between the neighbours
    i0, i1 = 499 * 4, 503 * 4
    np.testing.assert_allclose(w.t_out[i0 : i1 + 1], np.linspace(full.t_out[i0], full.t_out[i1], i1 - i0 + 1))
    # no gap: no warning
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_weather(df, "E", 2017)
    # a 7-hour hole is longer than MAX_GAP_HOURS (6 h): an error naming the column and the times
    assert MAX_GAP_HOURS == 6.0
    long = df.drop(df.index[1000:1007])
    with pytest.raises(
        ValueError,
        match=r"does not cover year 2017: 1 gap.*misses 7\.00 h of \['temp_air', 'relative_humidity', 'ghi'\] "
        r"between 2017-02-11 15:00",
    ):
        load_weather(long, "E", 2017)
    holes = df.copy()
    holes.iloc[2000:2010, holes.columns.get_loc("relative_humidity")] = np.nan
    with pytest.raises(ValueError, match=r"misses 10\.00 h of \['relative_humidity'\]"):
        load_weather(holes, "E", 2017)
    # the limit is a parameter: allowing 12 h interpolates the 7-hour hole (warning gives the hours)
    with pytest.warns(WeatherGapWarning, match=r"interpolated 7\.00 h"):
        load_weather(long, "E", 2017, max_gap_hours=12)


def test_user_weather_must_cover_the_requested_year():
    df = _hourly_frame()
    # the last 10 days of December missing: not interpolated
    with pytest.raises(
        ValueError, match=r"does not cover year 2017.*between 2017-12-20 23:00:00 and 2017-12-31 23:45:00"
    ):
        load_weather(df[df.index < "2017-12-21"], "E", 2017)
    with pytest.raises(ValueError, match=r"does not cover year 2017.*between 2017-01-01 00:00:00 and 2017-01-04"):
        load_weather(df[df.index >= "2017-01-04"], "E", 2017)
    # two years, neither the requested one: not a typical year either
    two = pd.concat([df.set_axis(df.index - pd.DateOffset(years=2)), df.set_axis(df.index - pd.DateOffset(years=1))])
    with pytest.raises(ValueError, match=r"not a single typical year.*\[2015, 2016\]"):
        load_weather(two, "E", 2017)
    three_hourly = df.iloc[::3]
    with pytest.raises(ValueError, match="coarser than 1 h"):
        load_weather(three_hourly, "E", 2017)


def test_typical_year_with_months_from_different_years_and_epw_missing_codes(tmp_path):
    # a TMY takes each month from another year: it is mapped onto the requested year month by month
    df = _hourly_frame()
    shifted = df.index.map(lambda t: t.replace(year=2000 + t.month))
    tmy = df.set_axis(pd.DatetimeIndex(shifted))
    w = load_weather(tmy, "E", 2017)
    np.testing.assert_array_equal(w.t_out, load_weather(df, "E", 2017).t_out)
    # EPW missing codes (99.9 C, 999 %, 9999 W/m2) are missing data, not values
    epw = tmp_path / "codes.epw"
    head = ["LOCATION,Bergamo,-,ITA,synthetic,160760,45.7,9.7,1.0,249.0"] + ["X"] * 7
    rows = []
    for k, (ts, r) in enumerate(df.iterrows()):
        temp = 99.9 if k in (40, 41) else r.temp_air
        f = [1999, ts.month, ts.day, ts.hour + 1, 0, "?", temp, 0, r.relative_humidity, 101325, 0, 0, 0]
        f += [9999 if k == 300 else r.ghi, 0, 0] + [0] * 19
        rows.append(",".join(str(x) for x in f))
    epw.write_text("\n".join(head + rows) + "\n")
    with pytest.warns(WeatherGapWarning, match=r"interpolated 3\.00 h.*\['ghi', 'temp_air'\]"):
        w = load_weather(str(epw), "E", 2017)
    assert np.isfinite(w.t_out).all() and w.t_out.max() < 40.0


def test_misspelled_argument_suggests_the_closest_name_and_lists_env_arguments_first():
    # issue 9: gym.make(..., zon="E") listed 54 physics names but neither zone nor year
    with pytest.raises(ValueError) as err:
        gym.make("HVACSupermarket-v0", zon="E")
    msg = str(err.value)
    assert "unknown argument 'zon'; did you mean 'zone'" in msg
    env_part = msg.index("environment arguments: zone, year, weather")
    assert env_part < msg.index("simulator parameters:") < msg.index("supply_flow")
    with pytest.raises(ValueError, match="did you mean 'year'"):
        HVACSupermarketEnv(yaer=2017)
    with pytest.raises(ValueError, match="did you mean 'start_date'"):
        HVACSupermarketEnv(start_dat="2017-02-01")
    with pytest.raises(ValueError, match="did you mean 'lam'"):
        gym.make("HVACSupermarket-v0", lamb=1.0)
    with pytest.raises(ValueError) as err:
        HVACSupermarketEnv(qwertyuiop=1)
    assert "did you mean" not in str(err.value) and "environment arguments: zone" in str(err.value)
    # the listed environment arguments are exactly the constructor's own
    import inspect

    sig = [p for p in inspect.signature(HVACSupermarketEnv.__init__).parameters if p not in ("self", "param_overrides")]
    assert list(ENV_ARGUMENTS) == sig


def test_a_ready_weather_object_is_accepted_and_checked():
    import dataclasses

    df = _hourly_frame()
    long = df.drop(df.index[1000:1007])
    with pytest.warns(WeatherGapWarning):
        w = load_weather(long, "E", 2017, max_gap_hours=12)
    env = HVACSupermarketEnv(zone="E", year=2017, weather=w)
    np.testing.assert_array_equal(env.data.t_out, w.t_out)
    with pytest.raises(ValueError, match="is for year 2017, the environment simulates 2016"):
        HVACSupermarketEnv(zone="E", year=2016, weather=w)
    hot = dataclasses.replace(w, t_out=np.where(np.arange(len(w.t_out)) == 9, 5000.0, w.t_out))
    with pytest.raises(ValueError, match=r"temp_air has 1 value\(s\) outside \[-50, 60\] \(first at slot 9: 5000.0\)"):
        HVACSupermarketEnv(zone="E", year=2017, weather=hot)
