"""The engine behind HVACSupermarket-v0 (hvac_gym.engine): the RC engine and the env built on it, a fake engine
driving the env, PI-CONST written once, and the day list of vector envs from the calendar."""

import numpy as np
import pytest

import hvac_gym.rc_engine
from hvac_gym import backends, evaluation
from hvac_gym.calendar import OFF_WINDOW_STEPS, period_days
from hvac_gym.controllers import PIConstController
from hvac_gym.energyplus import HVACSupermarketEplusEnv
from hvac_gym.energyplus.engine import EnergyPlusEngine
from hvac_gym.engine import ACTION_COMMANDS, LAG, DayStart, Engine, EngineSetup, day_start_slot, pi_const_command
from hvac_gym.env import OBS_INDEX, HVACSupermarketEnv
from hvac_gym.physics import HEAT, OFF
from hvac_gym.rc_engine import RCEngine
from hvac_gym.schema import (
    PI_CONST_SUMMER_ACTION,
    PI_CONST_WINTER_ACTION,
    TURN_OFF,
    pi_const_action,
    pi_const_policy,
)

PI = PIConstController()
SHORT = {"zone": "E", "year": 2017, "start_date": "2017-12-27", "end_date": "2017-12-31"}


def _day(env, obs):
    rows, done = [], False
    while not done:
        obs, r, _, done, info = env.step(PI(obs))
        rows.append((obs, r, info))
    return rows


def test_rc_env_gives_the_recorded_short_day():
    # recorded before the engine split (hvac_gym/env.py of one class): 31 December, early closing, PI-CONST
    env = HVACSupermarketEnv(**SHORT)
    obs, info = env.reset(seed=0, options={"day": "2017-12-31"})
    assert isinstance(env.engine, RCEngine) and isinstance(env.engine, Engine)
    assert env.model is env.engine.model
    assert info["night_building_gas_kwh"] == pytest.approx(3.2521967902994238, rel=1e-12)
    assert info["T_in"]["Sales"] == pytest.approx(15.570752841960608, rel=1e-12)
    rows = _day(env, obs)
    assert len(rows) == 46
    assert sum(r for _, r, _ in rows) == pytest.approx(-90.55395376759581, rel=1e-12)
    last = rows[-1][2]
    assert last["T_in"]["Sales"] == pytest.approx(17.167033808321197, rel=1e-12)
    assert last["kpis"]["building_gas_kwh"] == pytest.approx(979.9330348754386, rel=1e-12)


def test_rc_engine_alone_gives_the_env_trajectory():
    env = HVACSupermarketEnv(**SHORT)
    obs, info = env.reset(seed=0, options={"day": "2017-12-31"})
    rows = _day(env, obs)
    day = 364  # 31 December
    assert day in env.episode_days
    engine = RCEngine(EngineSetup("E", 2017, env.params, env.data, env.episode_days))
    start = engine.start_day(day, cold=True)
    assert isinstance(start, DayStart) and engine.slot == day_start_slot(day)
    assert 1 <= len(start.history) <= LAG + 1 and start.night[3] == info["night_building_gas_kwh"]
    t_passive, rh, t_send, t_sales = start.history[-1]
    assert t_sales == info["T_in"]["Sales"] and t_passive[0] == info["T_in"]["Bakery"]
    n = len(rows)
    for t, (_, _, i) in enumerate(rows):
        mode, sp = ACTION_COMMANDS[pi_const_action(True, t + 1, n - t)]
        reading, energy = engine.advance(mode, sp, last=t == n - 1)
        assert reading[3] == i["T_in"]["Sales"] and reading[2] == i["T_send"]
        assert energy == (i["electric_kwh"], i["gas_kwh"], i["building_electric_kwh"], i["building_gas_kwh"])
    assert engine.slot == day_start_slot(day) + n
    engine.rewind()
    assert engine.slot is None


class FakeEngine:
    """A building whose Sales temperature is the set point (or 10 C with the unit off) and whose energy is 1 kWh
    of electricity a step: the smallest engine of the protocol."""

    label = " (fake)"

    def __init__(self, setup: EngineSetup):
        self.data = setup.data
        self.slot = None
        self.calls: list = []
        self.t_sales = 12.0

    def _reading(self):
        return (15.0, 16.0, 17.0, 18.0, 19.0), 40.0, 20.0, self.t_sales

    def start_day(self, day, cold):
        self.calls.append(("start", day, cold))
        self.slot = day_start_slot(day)
        return DayStart((self._reading(),), (1.0, 2.0, 3.0, 4.0, 5.0, 6.0))

    def advance(self, mode, setpoint, last):
        self.calls.append(("advance", mode, setpoint, last))
        self.slot += 1
        self.t_sales = 10.0 if mode == OFF else (setpoint or 21.0)
        return self._reading(), (1.0, 0.0, 2.0, 0.0)

    def reading(self):
        return self._reading() if self.slot is not None else None

    def rewind(self):
        self.calls.append(("rewind",))
        self.slot = None

    def close(self):
        self.calls.append(("close",))


class FakeEnv(HVACSupermarketEnv):
    def make_engine(self, setup):
        return FakeEngine(setup)


def test_a_fake_engine_drives_the_env():
    env = FakeEnv(render_mode="ansi", **SHORT)
    fake = env.engine
    assert isinstance(fake, Engine) and env.model is None and env.render() is None
    obs, info = env.reset(seed=0)
    assert fake.calls == [("start", env.episode_days[0], True)]
    assert info["night_building_gas_kwh"] == 4.0 and info["night_cost_eur"] == 5.0
    assert info["T_in"] == {
        "Sales": 12.0,
        "Bakery": 15.0,
        "Deli": 16.0,
        "DryStorage": 17.0,
        "Office": 18.0,
        "Produce": 19.0,
    }
    assert obs[OBS_INDEX["t_in_sales"]] == obs[OBS_INDEX["t_in_sales_lag4"]] == 12.0  # padded history
    assert obs[OBS_INDEX["rh_sales"]] == 40.0 and obs[OBS_INDEX["t_send_sales"]] == 20.0
    assert env.render().endswith(" T_sales=12.00C T_send=20.0C RH=40% (fake)")
    rows = _day(env, obs)
    n = len(rows)
    advances = [c for c in fake.calls if c[0] == "advance"]
    assert len(advances) == n and [c[3] for c in advances] == [False] * (n - 1) + [True]
    assert advances[0][1] == OFF and advances[OFF_WINDOW_STEPS][1:3] == (HEAT, 17.0)  # PI-CONST in winter
    _, r, info = rows[OFF_WINDOW_STEPS]
    assert info["T_in"]["Sales"] == 17.0 and info["electric_kwh"] == 1.0 and info["building_electric_kwh"] == 2.0
    pe = env.data.elec[day_start_slot(env.episode_days[0]) + OFF_WINDOW_STEPS]
    assert r == pytest.approx(-env.params.reward.lam * pe - info["comfort_penalty"])  # 1 kWh
    assert rows[-1][2]["kpis"]["electric_kwh"] == n
    env.reset()  # the next day goes on from the engine's state
    assert fake.calls[-1] == ("start", env.episode_days[1], False)
    env.rewind()
    env.reset()
    assert fake.calls[-2:] == [("rewind",), ("start", env.episode_days[0], True)]
    env.close()
    assert fake.calls[-1] == ("close",)


def test_pi_const_rule_is_written_once():
    assert (PI.winter_action, PI.summer_action) == (PI_CONST_WINTER_ACTION, PI_CONST_SUMMER_ACTION)
    assert pi_const_command(True) == ACTION_COMMANDS[PI_CONST_WINTER_ACTION] == (HEAT, 17.0)
    assert pi_const_command(False) == ACTION_COMMANDS[PI_CONST_SUMMER_ACTION]
    custom = PIConstController(winter_action=2, summer_action=12)
    for zone, day in (("E", "2017-01-10"), ("B", "2017-07-14"), ("E", "2017-12-24")):
        env = HVACSupermarketEnv(zone=zone, year=2017)
        obs, _ = env.reset(options={"day": day})
        done = False
        while not done:
            a = pi_const_action(obs[0] > 0.5, obs[2], obs[-1])
            assert PI(obs) == evaluation.pi_const(obs) == pi_const_policy(obs) == a
            assert custom(obs) == pi_const_policy(obs, 2, 12)
            assert (a == TURN_OFF) == (obs[2] <= OFF_WINDOW_STEPS or obs[-1] <= OFF_WINDOW_STEPS)
            obs, _, _, done, _ = env.step(a)
        assert PI.predict(np.stack([obs, obs]))[0].tolist() == [PI(obs)] * 2


def test_vec_env_fns_counts_days_from_the_calendar(monkeypatch):
    def no_env(*args, **kwargs):
        raise AssertionError("vec_env_fns built an env")

    monkeypatch.setattr(HVACSupermarketEnv, "__init__", no_env)
    kw = dict(zone="E", year=2017, start_date="2017-03-01", end_date="2017-03-31")
    n_days = len(period_days(2017, "2017-03-01", "2017-03-31"))
    fns = backends.vec_env_fns(3, **kw)
    assert [f.keywords["start_day_offset"] for f in fns] == backends.day_offsets(3, n_days)
    fns = backends.vec_env_fns(2, backend="energyplus", tmp_dir="/tmp", zone="B")
    assert [f.keywords["start_day_offset"] for f in fns] == [0, len(period_days(2017)) // 2]
    with pytest.raises(ValueError, match="no opening day"):
        period_days(2017, "2017-12-25", "2017-12-25")


def test_the_energyplus_env_builds_no_rc_model(monkeypatch):
    def no_rc(*args, **kwargs):
        raise AssertionError("an RC engine was built")

    monkeypatch.setattr(hvac_gym.rc_engine.RCEngine, "__init__", no_rc)
    env = HVACSupermarketEplusEnv(zone="E", year=2017, start_date="2017-01-09", end_date="2017-01-10")
    try:
        assert isinstance(env.engine, EnergyPlusEngine) and isinstance(env.engine, Engine)
        assert env.model is None and env.engine.slot is None and env.extra_trace == []
        assert env.render() is None
    finally:
        env.close()


@pytest.mark.parametrize("scope", ["sales", "building"])
@pytest.mark.parametrize("night_cost", [False, True])
def test_the_reward_terms_sum_to_the_reward_and_the_night_is_charged_once(scope, night_cost):
    """On the fake engine's known energy: reward = energy + comfort + infeasible terms at every step, the energy
    term is -lambda x the step's cost in the chosen scope, and with ``night_cost`` the first step (only) carries
    the night's cost of that scope (the fake night: 5 EUR for Sales, 6 EUR for the building)."""
    env = FakeEnv(night_cost=night_cost, params={"cost_scope": scope}, **SHORT)
    obs, _ = env.reset(seed=0)
    rows = _day(env, obs)
    lam = env.params.reward.lam
    for t, (_, r, info) in enumerate(rows):
        assert r == pytest.approx(info["reward_energy"] + info["reward_comfort"] + info["reward_infeasible"])
        assert info["reward_comfort"] == -info["comfort_penalty"] <= 0.0
        step_cost = info["building_cost_eur"] if scope == "building" else info["sales_cost_eur"]
        night = (6.0 if scope == "building" else 5.0) if night_cost and t == 0 else 0.0
        assert info["night_cost_eur"] == night
        assert info["cost_eur"] == pytest.approx(step_cost + night)
        assert info["reward_energy"] == pytest.approx(-lam * (step_cost + night))
    kpis = rows[-1][2]["kpis"]
    assert kpis["return"] == pytest.approx(sum(r for _, r, _ in rows))


def test_policy_labels_come_from_the_policies_not_from_their_class_names():
    from hvac_gym.controllers import FQIController

    class Renamed(PIConstController):  # a subclass keeps its parent's label
        pass

    assert evaluation.policy_label(PI) == evaluation.policy_label(Renamed()) == "PI-CONST"
    assert evaluation.policy_label(evaluation.pi_const) == "PI-CONST"
    assert evaluation.policy_label(FQIController.__new__(FQIController)) == "FQI"

    class Wrapper:
        def __init__(self, controller):
            self.controller = controller

    assert evaluation.policy_label(Wrapper(PI)) == "PI-CONST"
    assert evaluation.policy_label(lambda obs: 0) == "<lambda>"
