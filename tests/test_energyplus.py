"""EnergyPlus backend of HVACSupermarket-v0 (runs EnergyPlus for a few days; skipped without pyenergyplus)."""

import gc
import os
import threading

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("pyenergyplus")

import hvac_gym  # noqa: E402,F401 - registers the env ids
from hvac_gym import action_mask  # noqa: E402
from hvac_gym.energyplus import ENV_ID, HVACSupermarketEplusEnv  # noqa: E402
from hvac_gym.energyplus.epw import write_epw  # noqa: E402
from hvac_gym.energyplus.idf import IDF, build_idf, design_conditions, sales_air_loop  # noqa: E402
from hvac_gym.env import OBS_DIM, OBS_INDEX, OCCUPANCY_BY_HOUR, HVACSupermarketEnv  # noqa: E402
from hvac_gym.weather import synthetic_weather  # noqa: E402

DAYS = {"start_date": "2017-01-09", "end_date": "2017-01-10"}  # Monday, Tuesday: winter in zone E
SUMMER_DAYS = {"start_date": "2017-07-27", "end_date": "2017-07-27"}  # hottest day of B 2017


def _workers() -> int:
    return sum(t.name == "energyplus-worker" for t in threading.enumerate())


def _run_day(env, action):
    rows = []
    done = False
    while not done:
        obs, r, term, trunc, info = env.step(action)
        rows.append((obs, r, info))
        done = term or trunc
    return rows


def test_idf_built_in_code_for_site_year_and_calendar():
    import datetime as dt

    w = synthetic_weather("B", 2016)
    idf = build_idf("B", 2016, w.t_out, w.rh_out, dt.date(2016, 3, 1), dt.date(2016, 3, 31), OCCUPANCY_BY_HOUR, 0.05)
    loc = idf.get("Site:Location")
    assert loc[1] == "Catania" and float(loc[2]) == 37.5 and float(loc[3]) == 15.1 and float(loc[4]) == 1.0
    rp = idf.get("RunPeriod")
    assert rp[2:9] == ["3", "1", "2016", "3", "31", "2016", "Tuesday"]  # 1 March 2016 was a Tuesday
    assert not idf.find("RunPeriodControl:DaylightSavingTime")
    special = {(o[2], o[4]) for o in idf.find("RunPeriodControl:SpecialDays")}
    assert ("3/27", "Holiday") in special  # Easter Sunday 2016: closed
    assert ("12/24", "CustomDay1") in special and ("7/4", "Holiday") not in special
    dd = idf.find("SizingPeriod:DesignDay")
    dc = design_conditions(w.t_out, w.rh_out)
    assert len(dd) == 2 and float(dd[0][5]) == pytest.approx(dc["heat_db"], abs=1e-3)
    assert dc["heat_db"] < 5.0 < 30.0 < dc["cool_db"]  # Catania: mild winters, hot summers
    assert sales_air_loop(idf) == "PSZ-AC:4"  # the DOE file's Sales unit (PSZ-AC:6 serves the Bakery)
    assert idf.get("Fan:ConstantVolume", "PSZ-AC:4_Fan")[2] == "Sales_HVACOperationSchd"
    assert idf.get("Fan:ConstantVolume", "PSZ-AC:6_Fan")[2] == "HVACOperationSchd"
    assert idf.get("Controller:OutdoorAir", "PSZ-AC:4_OA_Controller")[8] == "DifferentialDryBulb"
    hv = idf.get("Schedule:Compact", "HVACOperationSchd")
    assert "Until: 07:30" in hv and "Until: 20:00" in hv and "Until: 19:00" in hv  # staff, closing, early closing
    assert not idf.find("Output:SQLite") and not idf.find("UtilityCost:Tariff")
    again = IDF.parse(idf.text())
    assert [o[:2] for o in again.objects] == [o[:2] for o in idf.objects]


def test_epw_carries_the_15_minute_weather(tmp_path):
    w = synthetic_weather("E", 2017)
    path = tmp_path / "w.epw"
    write_epw(w, str(path))
    lines = path.read_text().splitlines()
    assert lines[0].startswith("LOCATION,Bergamo") and lines[7].startswith("DATA PERIODS,1,4,")
    rows = [ln.split(",") for ln in lines[8:]]
    assert len(rows) == len(w.t_out) == 365 * 96
    assert rows[0][1:5] == ["1", "1", "1", "15"] and rows[-1][1:5] == ["12", "31", "24", "60"]
    assert all(len(r) == 35 for r in rows[:: 96 * 30])
    db = np.array([float(r[6]) for r in rows])
    ghi = np.array([float(r[13]) for r in rows])
    np.testing.assert_allclose(db, w.t_out, atol=0.006)
    np.testing.assert_allclose(ghi, w.ghi, atol=0.06)


def test_same_observation_layout_and_info_as_rc_backend():
    env = gym.make(ENV_ID, zone="E", year=2017, **DAYS)
    rc = HVACSupermarketEnv(zone="E", year=2017, **DAYS)
    try:
        obs, info = env.reset(seed=3)
        obs_rc, _ = rc.reset(seed=3)
        assert obs.shape == (OBS_DIM,) and env.observation_space.contains(obs)
        exo = slice(0, OBS_INDEX["t_out_forecast4"] + 1)  # season .. forecast: the same inputs on both engines
        np.testing.assert_array_equal(obs[exo], obs_rc[exo])
        np.testing.assert_array_equal(env.unwrapped.action_masks(), action_mask(obs))
        assert info["night_building_gas_kwh"] > 0.0  # the warm-up and night run by EnergyPlus
        _, _, _, _, info_e = env.step(4)
        _, _, _, _, info_rc = rc.step(4)
        assert set(info_rc) <= set(info_e)
        assert set(info_e["T_in"]) == set(info_rc["T_in"])
    finally:
        env.close()
        rc.close()


def test_heating_setpoint_is_tracked_and_reward_matches_its_terms():
    env = HVACSupermarketEplusEnv(zone="E", year=2017, **DAYS)
    try:
        env.reset(seed=0)
        rows = _run_day(env, 6)  # winter set point 18.0 C all day
        t_sales = np.array([i["T_in"]["Sales"] for _, _, i in rows])
        assert len(rows) == 50
        assert np.all(np.abs(t_sales[8:] - 18.0) < 0.5)
        gas = sum(i["gas_kwh"] for _, _, i in rows)
        assert gas > 0.0
        for _, r, i in rows:
            assert r == pytest.approx(-2.0 * i["cost_eur"] - i["comfort_penalty"])
            assert i["building_gas_kwh"] >= i["gas_kwh"] >= 0.0
        # the next day starts after the night: the building's own schedules, night energy reported
        _, info = env.reset()
        assert info["date"] == "2017-01-10" and info["night_building_electric_kwh"] > 0.0
        # turn off (allowed in the first two steps): no fan, no gas
        _, _, _, _, i0 = env.step(14)
        _, _, _, _, i1 = env.step(14)
        assert (
            i1["action_applied"] == 14 and i1["gas_kwh"] == 0.0 and i1["electric_kwh"] == pytest.approx(0.0, abs=1e-9)
        )
        # an infeasible action (summer set point in winter) falls back to ventilation
        _, _, _, _, i2 = env.step(10)
        assert not i2["action_feasible"] and i2["action_applied"] == 7
        # only ventilation: fan on, no coil (supply air = mixed air, below Sales in January)
        _, _, _, _, i3 = env.step(7)
        assert i3["gas_kwh"] == 0.0 and i3["electric_kwh"] > 0.0 and i3["T_send"] < i3["T_in"]["Sales"] - 2.0
    finally:
        env.close()


def test_cooling_setpoint_uses_electricity_in_summer():
    env = HVACSupermarketEplusEnv(zone="B", year=2017, **SUMMER_DAYS)
    try:
        env.reset(seed=0)
        cool = _run_day(env, 8)  # summer set point 24.0 C
        env.reset(seed=0)
        vent = _run_day(env, 13)  # only ventilation
        el_cool = sum(i["electric_kwh"] for _, _, i in cool)
        el_vent = sum(i["electric_kwh"] for _, _, i in vent)
        assert el_cool > el_vent > 0.0
        assert cool[-1][2]["T_in"]["Sales"] < vent[-1][2]["T_in"]["Sales"]
    finally:
        env.close()


def test_check_env_passes():
    from gymnasium.utils.env_checker import check_env

    env = HVACSupermarketEplusEnv(zone="E", year=2017, **DAYS)
    try:
        check_env(env, skip_render_check=True)
    finally:
        env.close()


def test_two_envs_in_one_process_are_independent_and_deterministic():
    a = HVACSupermarketEplusEnv(zone="E", year=2017, **DAYS)
    b = HVACSupermarketEplusEnv(zone="E", year=2017, **DAYS)
    try:
        oa, _ = a.reset(seed=0)
        ob, _ = b.reset(seed=0)
        for k in range(12):
            act = (0, 6)[k % 2]
            oa, ra, *_ = a.step(act)
            ob, rb, *_ = b.step(act)
            assert ra == rb
            np.testing.assert_array_equal(oa, ob)
        oa, ra, *_ = a.step(7)
        ob, rb, *_ = b.step(6)
        assert oa[OBS_INDEX["t_in_sales"]] != ob[OBS_INDEX["t_in_sales"]]
    finally:
        a.close()
        b.close()


def test_close_and_garbage_collection_leave_no_thread_or_folder(tmp_path):
    from pyenergyplus import runtime

    before = _workers()
    n_callbacks = len(runtime.all_callbacks)
    env = HVACSupermarketEplusEnv(zone="E", year=2017, tmp_dir=str(tmp_path), **DAYS)
    env.reset(seed=0)
    env.step(4)
    assert _workers() == before + 1 and len(os.listdir(tmp_path)) == 1
    env.close()
    assert _workers() == before and os.listdir(tmp_path) == []
    env.reset(seed=0)  # usable again after close
    env.step(4)
    del env
    gc.collect()
    assert _workers() == before and os.listdir(tmp_path) == []
    assert len(runtime.all_callbacks) == n_callbacks  # the runs' callbacks left pyenergyplus's registry


def test_failed_run_raises_with_the_err_file(tmp_path):
    from hvac_gym.energyplus.runner import EnergyPlusError, EnergyPlusRunner

    idf = tmp_path / "bad.idf"
    idf.write_text("Version,25.2;\nZone,OnlyAZone,notanumber;\n")
    work = tmp_path / "run"
    work.mkdir()
    epw = tmp_path / "w.epw"
    write_epw(synthetic_weather("E", 2017), str(epw))
    r = EnergyPlusRunner(str(idf), str(epw), str(work), lambda s: False, lambda s: None, "PSZ-AC:4")
    try:
        with pytest.raises(EnergyPlusError, match="exited with code 1.*Severe.*notanumber"):
            while True:
                r.receive()
    finally:
        r.close()
    assert not work.exists() and _workers() == 0


def test_subproc_vec_env():
    from stable_baselines3.common.vec_env import SubprocVecEnv

    def make():
        return gym.make(ENV_ID, zone="E", year=2017, **DAYS)

    venv = SubprocVecEnv([make, make], start_method="fork")  # workers inherit the registered ids
    try:
        obs = venv.reset()
        assert obs.shape == (2, OBS_DIM)
        for _ in range(3):
            obs, rew, done, infos = venv.step(np.array([4, 6]))
        assert np.all(np.isfinite(rew)) and not done.any()
        assert infos[0]["setpoint"] == 17.0 and infos[1]["setpoint"] == 18.0
    finally:
        venv.close()


def test_reset_mid_day_jump_and_random_day():
    env = HVACSupermarketEplusEnv(zone="E", year=2017, start_date="2017-01-09", end_date="2017-01-12")
    try:
        env.reset(seed=0)
        for _ in range(3):
            env.step(4)
        _, info = env.reset()  # mid-day: the rest of the day runs under PI-CONST
        assert info["date"] == "2017-01-10"
        _, _, _, _, i = env.step(14)
        assert i["timestep"] == 1 and i["date"] == "2017-01-10"
        obs, info = env.reset(options={"day": "2017-01-12"})  # a jump starts a new run
        assert info["date"] == "2017-01-12" and obs[OBS_INDEX["weekday"]] == 4
        _, info = env.reset(options={"random_day": True})
        assert info["date"] in {f"2017-01-{d}" for d in (9, 10, 11, 12)}
        env.step(4)
    finally:
        env.close()


def test_user_weather_table():
    import pvlib
    import pyenergyplus

    epw = os.path.join(
        os.path.dirname(pyenergyplus.__file__), "data", "weather", "USA_IL_Chicago-OHare.Intl.AP.725300_TMY3.epw"
    )
    df, _ = pvlib.iotools.read_epw(epw, coerce_year=2017)
    table = df[["temp_air", "relative_humidity", "ghi"]].tz_localize(None)
    env = HVACSupermarketEplusEnv(zone="E", year=2017, weather=table, start_date="2017-01-09", end_date="2017-01-09")
    try:
        env.reset(seed=0)
        assert env.data.weather.source == "file:DataFrame"
        np.testing.assert_allclose(env.data.weather.t_out[::4][:48], table["temp_air"].to_numpy()[:48], atol=1.0)
        _, _, _, _, info = env.step(4)
        assert np.isfinite(info["T_in"]["Sales"]) and info["gas_kwh"] > 0.0  # Chicago in January: heating
    finally:
        env.close()
