"""Contracts of ``hvac_gym.schema`` that the env tests do not pin down: the season threshold of the masks, the
defaults of the step reward and the error messages of bad actions and observations (issue 14, mutation score)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hvac_gym.env import HVACSupermarketEnv
from hvac_gym.schema import (
    I_SEASON,
    I_STEPS_LEFT,
    I_TIMESTEP,
    N_ACTIONS,
    OBS_DIM,
    OBS_INDEX,
    TURN_OFF,
    InvalidActionError,
    action_mask,
    comfort_penalty,
    step_reward,
    validate_action,
)

#: thesis Table 5.7: winter setpoints 0-6 and summer setpoints 8-12 are feasible only in their season
WINTER_ONLY, SUMMER_ONLY = list(range(7)), list(range(8, 13))


def _obs(season: float, timestep: float = 10.0, steps_left: float = 20.0) -> np.ndarray:
    o = np.zeros(OBS_DIM, dtype=np.float32)
    o[I_SEASON], o[I_TIMESTEP], o[I_STEPS_LEFT] = season, timestep, steps_left
    return o


@pytest.mark.parametrize(("season", "winter"), [(0.0, False), (0.5, False), (0.5001, True), (1.0, True)])
def test_action_mask_reads_the_season_feature_with_a_threshold_strictly_above_one_half(season, winter):
    mask = action_mask(_obs(season))
    assert mask.dtype == np.bool_ and mask.shape == (N_ACTIONS,)
    assert (mask[WINTER_ONLY] == winter).all() and (mask[SUMMER_ONLY] == (not winter)).all()


@pytest.mark.parametrize("shape", [(OBS_DIM - 1,), (OBS_DIM + 1,), (2, 3, OBS_DIM)])
def test_action_mask_of_a_wrong_shape_names_the_expected_and_the_given_shape(shape):
    with pytest.raises(ValueError, match=rf"shape \({OBS_DIM},\), got \({', '.join(map(str, shape))},?\)"):
        action_mask(np.zeros(shape, dtype=np.float32))


@settings(max_examples=30, deadline=None)
@given(st.floats(0.0, 5.0), st.floats(-10.0, 40.0), st.floats(0.0, 4.0))
def test_step_reward_defaults_to_a_feasible_action_without_penalty(cost, t_in, lam):
    band = (20.0, 24.0)
    r_default, p, pen = step_reward(cost, t_in, band, lam)
    assert r_default == pytest.approx(-lam * cost - pen)
    # feasible is the default: a penalty given alone is not applied ...
    assert step_reward(cost, t_in, band, lam, infeasible_penalty=5.0)[0] == r_default
    # ... and an infeasible action costs nothing extra unless a penalty is configured
    assert step_reward(cost, t_in, band, lam, feasible=False)[0] == r_default
    assert step_reward(cost, t_in, band, lam, feasible=False, infeasible_penalty=5.0)[0] == pytest.approx(
        r_default - 5.0
    )
    assert math.isfinite(p)


@pytest.mark.parametrize(
    "action",
    [True, np.bool_(False), 3.0, "3", None, [3], np.array([1, 2]), np.array([3.0]), np.float32(2.0)],
    ids=repr,
)
def test_a_rejected_action_is_named_with_its_type_and_value_in_the_error(action):
    with pytest.raises(InvalidActionError) as err:
        validate_action(action)
    message = str(err.value)
    assert f"[0, {N_ACTIONS - 1}]" in message
    assert f"got {type(action).__name__} {action!r}" in message


@pytest.mark.parametrize("action", [-1, N_ACTIONS, 99, np.int64(-5), np.array([N_ACTIONS], dtype=np.int32)], ids=repr)
def test_an_out_of_range_action_names_the_valid_range_and_the_index(action):
    with pytest.raises(InvalidActionError) as err:
        validate_action(action)
    assert str(err.value) == f"action must be in [0, {N_ACTIONS - 1}], got {int(np.asarray(action).reshape(-1)[0])}"


@pytest.mark.parametrize("action", [0, 7, N_ACTIONS - 1])
def test_integral_actions_of_every_accepted_kind_give_the_same_python_int(action):
    kinds = [action, np.int8(action), np.uint64(action), np.array(action), np.array([action], dtype=np.int16)]
    for a in kinds:
        out = validate_action(a)
        assert type(out) is int and out == action


# ------------------------------------------------------------------------------------------------ the env's step
#: the info keys of ``step`` documented in docs/hvac.md (more may be added; none may go missing)
STEP_INFO_KEYS = {
    "action_requested", "action_applied", "action_feasible", "setpoint", "electric_kwh", "gas_kwh",
    "building_electric_kwh", "building_gas_kwh", "cost_eur", "sales_cost_eur", "building_cost_eur",
    "comfort_violation_kh", "comfort_penalty", "T_in", "T_send", "rh_sales", "T_out", "timestep", "winter", "date",
    "action_mask",
}  # fmt: skip
_WINTER_DAY, _SUMMER_DAY = "2017-01-10", "2017-07-17"


def _env(**kw) -> HVACSupermarketEnv:
    return HVACSupermarketEnv(zone="E", year=2017, start_date="2017-01-09", end_date="2017-07-20", **kw)


@pytest.mark.parametrize("scope", ["sales", "building"])
def test_step_info_accounts_energy_and_cost_of_sales_and_building(scope):
    env = _env(cost_scope=scope, lam=2.0)
    obs, _ = env.reset(options={"day": _WINTER_DAY})
    seen_other_gas = seen_other_el = False
    for action in (3, 3, 6, 7, 0, 3):
        pe, pg = float(obs[OBS_INDEX["elec_price"]]), float(obs[OBS_INDEX["gas_price"]])
        obs, reward, terminated, truncated, info = env.step(action)
        assert STEP_INFO_KEYS <= set(info) and terminated is False and truncated is False
        el, gas = info["electric_kwh"], info["gas_kwh"]
        el_o, gas_o = info["building_electric_kwh"] - el, info["building_gas_kwh"] - gas
        assert el_o >= 0.0 and gas_o >= 0.0  # the building's figures include the Sales unit's
        seen_other_el |= el_o > 0.0
        seen_other_gas |= gas_o > 0.0
        assert info["sales_cost_eur"] == pytest.approx(el * pe + gas * pg, rel=1e-5)
        assert info["building_cost_eur"] == pytest.approx(info["sales_cost_eur"] + el_o * pe + gas_o * pg, rel=1e-5)
        assert info["cost_eur"] == info[f"{scope}_cost_eur"]
        assert reward == pytest.approx(-2.0 * info["cost_eur"] - info["comfort_penalty"])
        t_sales = info["T_in"]["Sales"]
        p, pen = comfort_penalty(t_sales, env.unwrapped.params.reward.winter_band)
        assert info["comfort_penalty"] == pen and info["comfort_violation_kh"] == pytest.approx(0.25 * p)
        assert info["rh_sales"] == float(obs[OBS_INDEX["rh_sales"]]) and info["T_send"] == pytest.approx(
            float(obs[OBS_INDEX["t_send_sales"]]), abs=1e-4
        )
        assert info["T_out"] == pytest.approx(float(obs[OBS_INDEX["t_out"]]), abs=1e-4)  # the next step's
    assert seen_other_el and seen_other_gas and info["building_cost_eur"] > info["sales_cost_eur"]


def test_step_info_names_the_step_the_day_the_season_and_the_next_mask():
    env = _env()
    env.reset(options={"day": _WINTER_DAY})
    n_steps = env.unwrapped._n_steps
    for t in range(1, n_steps + 1):
        _, _, terminated, truncated, info = env.step(7)
        assert info["timestep"] == t and info["date"] == _WINTER_DAY and info["winter"] is True
        np.testing.assert_array_equal(info["action_mask"], env.unwrapped.action_masks())
        assert terminated is False and truncated == (t == n_steps)
        assert env.unwrapped._sim_slot == env.unwrapped._slot  # the model state refers to the next slot
    with pytest.raises(RuntimeError, match=r"^the episode is over \(truncated\); call reset\(\)$"):
        env.step(7)
    env.reset(options={"day": _SUMMER_DAY})
    assert env.step(13)[4]["winter"] is False


def test_step_before_reset_is_refused_with_a_clear_message():
    with pytest.raises(RuntimeError, match=r"^call reset\(\) before step\(\)$"):
        _env().step(7)


@pytest.mark.parametrize(
    ("day", "action", "applied", "setpoint"),
    [
        (_WINTER_DAY, 3, 3, 16.5),
        (_WINTER_DAY, 7, 7, None),
        (_WINTER_DAY, 10, 7, None),  # a summer setpoint in winter: replaced by winter ventilation
        (_SUMMER_DAY, 10, 10, 25.0),
        (_SUMMER_DAY, 13, 13, None),
        (_SUMMER_DAY, 2, 13, None),  # a winter setpoint in summer: replaced by summer ventilation
        (_SUMMER_DAY, 14, 13, None),  # turn off outside its windows
    ],
)
def test_step_reports_the_applied_action_and_its_setpoint(day, action, applied, setpoint):
    env = _env()
    env.reset(options={"day": day})
    for _ in range(4):  # past the morning turn-off window
        env.step(7 if day == _WINTER_DAY else 13)
    info = env.step(action)[4]
    assert (info["action_requested"], info["action_applied"], info["setpoint"]) == (action, applied, setpoint)
    assert info["action_feasible"] == (action == applied)


def test_turn_off_is_feasible_in_the_first_and_last_two_steps_only():
    env = _env()
    env.reset(options={"day": _SUMMER_DAY})
    n_steps = env.unwrapped._n_steps
    feasible = []
    for _ in range(n_steps):
        mask = env.unwrapped.action_masks()
        info = env.step(TURN_OFF)[4]
        assert info["action_feasible"] == bool(mask[TURN_OFF])
        feasible.append(info["action_feasible"])
    assert feasible == [True, True] + [False] * (n_steps - 4) + [True, True]
