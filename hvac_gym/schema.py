"""The observation / action schema of HVACSupermarket-v0: names, indices and bounds of the 28 observation
features, the 15 actions and their feasibility masks, action validation, the step reward and the observation
range check (thesis section 5.2). The env (:mod:`hvac_gym.env`) re-exports every name.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from . import calendar as cal
from .params import (
    ZONES,
)

N_ACTIONS = 15
WINTER_SETPOINTS = (15.0, 15.5, 16.0, 16.5, 17.0, 17.5, 18.0)
SUMMER_SETPOINTS = (24.0, 24.5, 25.0, 25.5, 26.0)
ACTION_NAMES = (
    *(f"winter setpoint {t:.1f} C" for t in WINTER_SETPOINTS),
    "only ventilation (winter)",
    *(f"summer setpoint {t:.1f} C" for t in SUMMER_SETPOINTS),
    "only ventilation (summer)",
    "turn off",
)
VENT_WINTER, VENT_SUMMER, TURN_OFF = 7, 13, 14
PASSIVE_ZONES = ZONES[1:]
OBSERVATION_NAMES = (
    "season",
    "weekday",
    "timestep",
    "elec_price",
    "elec_price_lag4",
    "solar",
    "solar_lag4",
    "gas_price",
    "gas_price_lag4",
    "t_out",
    "t_out_forecast4",
    *(n for z in PASSIVE_ZONES for n in (f"t_in_{z.lower()}", f"t_in_{z.lower()}_lag4")),
    "rh_sales",
    "rh_sales_lag4",
    "t_send_sales",
    "t_send_sales_lag4",
    "t_in_sales",
    "t_in_sales_lag4",
    "steps_left",
)
OBS_INDEX = {n: i for i, n in enumerate(OBSERVATION_NAMES)}
OBS_DIM = len(OBSERVATION_NAMES)
I_SEASON, I_TIMESTEP, I_STEPS_LEFT = OBS_INDEX["season"], OBS_INDEX["timestep"], OBS_INDEX["steps_left"]
_OBS_LOW = np.array([0, 1, 1, 0, 0, 0, 0, 0, 0, -60, -60, *([-60] * 10), 0, 0, -60, -60, -60, -60, 0], dtype=np.float32)
_OBS_HIGH = np.array(
    [1, 7, 51, 10, 10, 1500, 1500, 10, 10, 70, 70, *([80] * 10), 100, 100, 80, 80, 80, 80, 50],
    dtype=np.float32,
)


def action_mask(obs) -> np.ndarray:
    """Feasibility mask (bool, shape ``(15,)``) of thesis Table 5.7 computed from an observation.

    Accepts one observation (shape ``(28,)``) or a batch (``(N, 28)``, returns ``(N, 15)``).
    """
    o = np.asarray(obs)
    if o.ndim == 2:
        return np.stack([action_mask(x) for x in o])
    if o.shape != (OBS_DIM,):
        raise ValueError(f"action_mask expects an observation of shape ({OBS_DIM},), got {o.shape}")
    return np.array(_mask_list(o[I_SEASON] > 0.5, float(o[I_TIMESTEP]), float(o[I_STEPS_LEFT])), dtype=bool)


_MASKS = {
    (w, off): tuple([w] * 7 + [True] + [not w] * 5 + [True] + [off]) for w in (False, True) for off in (False, True)
}
_MASK_ARRAYS = {k: np.array(v, dtype=bool) for k, v in _MASKS.items()}


def _mask_key(winter: bool, timestep: float, steps_left: float) -> tuple:
    return bool(winter), timestep <= cal.OFF_WINDOW_STEPS or steps_left <= cal.OFF_WINDOW_STEPS


def _mask_list(winter: bool, timestep: float, steps_left: float) -> tuple:
    return _MASKS[_mask_key(winter, timestep, steps_left)]


class InvalidActionError(ValueError, TypeError):
    """An action that is not an integral action index in ``[0, 15)`` (both a ``ValueError`` and a
    ``TypeError``, so either ``except`` catches it)."""


def _action_error(action) -> InvalidActionError:
    return InvalidActionError(
        f"action must be an int in [0, {N_ACTIONS - 1}] (a Python int, a numpy integer or a 1-element integer "
        f"array), got {type(action).__name__} {action!r}"
    )


def validate_action(action) -> int:
    """The action index of ``action``, checked: only integral actions in ``[0, 15)`` are accepted.

    Accepted: Python ``int`` (not ``bool``), numpy integer scalars, 0-d or 1-element numpy arrays of an
    integer dtype. Rejected with :class:`InvalidActionError`: floats (even ``3.0``), strings, bools,
    arrays of another dtype or size, anything else, and out-of-range indices.

    :param action: the action given to ``step``
    :return: the action index as a Python ``int``
    """
    if type(action) is int:  # fast path of the common case
        a = action
    elif isinstance(action, bool | np.bool_):
        raise _action_error(action)
    elif isinstance(action, numbers.Integral):
        a = int(action)
    elif isinstance(action, np.ndarray) and action.size == 1 and np.issubdtype(action.dtype, np.integer):
        a = int(action.reshape(-1)[0])
    else:
        raise _action_error(action)
    if not 0 <= a < N_ACTIONS:
        raise InvalidActionError(f"action must be in [0, {N_ACTIONS - 1}], got {a}")
    return a


#: the PI-CONST rule's constant seasonal set points (thesis section 5.2.3): one heating and one cooling set point of
#: the action set, tracked by the AHU's PI loop
PI_CONST_WINTER_ACTION = 4  # winter setpoint 17.0 C
PI_CONST_SUMMER_ACTION = 10  # summer setpoint 25.0 C


def pi_const_action(
    winter: bool,
    timestep: float | None = None,
    steps_left: float | None = None,
    winter_action: int = PI_CONST_WINTER_ACTION,
    summer_action: int = PI_CONST_SUMMER_ACTION,
) -> int:
    """The PI-CONST rule, the one place it is written: the unit off in the 30-minute windows at the start and the
    end of the day, else the season's constant set point. Used by :class:`hvac_gym.controllers.PIConstController`,
    :func:`hvac_gym.evaluation.pi_const` and the engines' warm-ups and reference runs.

    :param winter: the day is in the heating season
    :param timestep: time-step of the day (1 = 07:30); ``None`` (with ``steps_left``): the season's set point
        action without the turn-off windows (warm-ups, the occupied hours of a free-running day)
    :param steps_left: steps until closing including the current one
    :param winter_action: the winter set point action (0-6)
    :param summer_action: the summer set point action (8-12)
    """
    if timestep is not None and (timestep <= cal.OFF_WINDOW_STEPS or steps_left <= cal.OFF_WINDOW_STEPS):
        return TURN_OFF
    return winter_action if winter else summer_action


def pi_const_policy(
    obs, winter_action: int = PI_CONST_WINTER_ACTION, summer_action: int = PI_CONST_SUMMER_ACTION
) -> int:
    """:func:`pi_const_action` of an observation (its season, time-step and steps left)."""
    return pi_const_action(obs[I_SEASON] > 0.5, obs[I_TIMESTEP], obs[I_STEPS_LEFT], winter_action, summer_action)


def comfort_penalty(t_in: float, band: tuple[float, float]) -> tuple[float, float]:
    """Comfort term of the reward (thesis section 5.2.1) for the Sales temperature ``t_in``.

    :param t_in: C, Sales air temperature at the end of the step
    :param band: C, (low, high) comfort band of the season
    :return: ``(p, penalty)``: ``p = max(low - t_in, 0) + max(t_in - high, 0)`` in K and the penalty
        ``0`` inside the band (edges included), ``exp(p)`` outside
    """
    lo, hi = band
    pen_k = (lo - t_in if t_in < lo else 0.0) + (t_in - hi if t_in > hi else 0.0)
    comfort = math.exp(pen_k) if (t_in < lo or t_in > hi) else 0.0
    return pen_k, comfort


def step_reward(
    cost: float,
    t_in: float,
    band: tuple[float, float],
    lam: float,
    feasible: bool = True,
    infeasible_penalty: float = 0.0,
) -> tuple[float, float, float]:
    """Reward of one step: ``-lam * cost - comfort_penalty(t_in, band) - (infeasible_penalty if not feasible)``.

    :param cost: EUR, energy cost of the step counted in the reward
    :param t_in: C, Sales temperature at the end of the step
    :param band: C, (low, high) comfort band of the season
    :param lam: -, weight of the cost (thesis lambda = 2)
    :param feasible: whether the requested action was feasible
    :param infeasible_penalty: >= 0, subtracted when the action was infeasible
    :return: ``(reward, p, comfort_penalty)``, ``p`` in K outside the band
    """
    pen_k, comfort = comfort_penalty(t_in, band)
    reward = -lam * cost - comfort
    if not feasible:
        reward -= infeasible_penalty
    return reward, pen_k, comfort


_T_LO, _T_HI = float(_OBS_LOW[OBS_INDEX["t_in_sales"]]), float(_OBS_HIGH[OBS_INDEX["t_in_sales"]])
_RH_LO, _RH_HI = float(_OBS_LOW[OBS_INDEX["rh_sales"]]), float(_OBS_HIGH[OBS_INDEX["rh_sales"]])
I_FORECAST = OBS_INDEX["t_out_forecast4"]
_FC_LO, _FC_HI = float(_OBS_LOW[I_FORECAST]), float(_OBS_HIGH[I_FORECAST])


def _state_in_bounds(h: tuple) -> bool:
    """Fast check of one history entry ``(T passive zones, RH Sales, T_send, T_Sales)`` (False for NaN)."""
    tz, rh, t_send, t_a = h
    for t in tz:
        if not _T_LO <= t <= _T_HI:
            return False
    return _RH_LO <= rh <= _RH_HI and _T_LO <= t_send <= _T_HI and _T_LO <= t_a <= _T_HI


class SimulationError(RuntimeError):
    """The simulation left its physical range (an observation outside ``observation_space``)."""


def check_observation(obs: np.ndarray, where: str = "") -> None:
    """Raise :class:`SimulationError` naming the feature(s) if ``obs`` leaves the observation bounds
    (or is NaN): a physics blow-up or an input outside its validated range must never pass unnoticed.

    :param obs: observation, shape ``(28,)``
    :param where: context for the message (date and step)
    """
    ok = (obs >= _OBS_LOW) & (obs <= _OBS_HIGH)
    if not ok.all():
        bad = np.flatnonzero(~ok)
        items = ", ".join(
            f"{OBSERVATION_NAMES[k]}={float(obs[k])!r} (bounds [{_OBS_LOW[k]:g}, {_OBS_HIGH[k]:g}])" for k in bad[:5]
        )
        raise SimulationError(f"observation out of its physical range{' ' + where if where else ''}: {items}")
