"""Contracts of ``hvac_gym.schema`` that the env tests do not pin down: the season threshold of the masks, the
defaults of the step reward and the error messages of bad actions and observations (issue 14, mutation score)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hvac_gym.schema import (
    I_SEASON,
    I_STEPS_LEFT,
    I_TIMESTEP,
    N_ACTIONS,
    OBS_DIM,
    InvalidActionError,
    action_mask,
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
