"""The building engine behind HVACSupermarket-v0: what :class:`hvac_gym.env.HVACSupermarketEnv` drives.

The env owns the calendar, the observation, the reward and the KPIs; an engine simulates the building. Two
engines implement :class:`Engine`: :class:`hvac_gym.rc_engine.RCEngine` (the reduced-order model of
:mod:`hvac_gym.physics`) and :class:`hvac_gym.energyplus.engine.EnergyPlusEngine` (the DOE reference
supermarket on EnergyPlus). A *reading* is the sensors after a slot, the layout of the observation's
history: ``(T_in of the five passive zones, RH of Sales %, T_send of the Sales AHU C, T_in of Sales C)``.
"""

from __future__ import annotations

import collections
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

from . import calendar as cal
from .climate import SLOTS_PER_DAY
from .params import SimParams
from .physics import COOL, HEAT, OFF, VENT, VENT_ECO
from .schema import SUMMER_SETPOINTS, WINTER_SETPOINTS, pi_const_action

if TYPE_CHECKING:
    from .yeardata import _YearData

#: slots of lag of the lagged features (t-4 = one hour earlier); a history holds ``LAG + 1`` readings
LAG = 4
#: slot of the day of an episode's first step (07:30, 30 minutes before opening)
START_SLOT = int(round((cal.OPEN_HOUR - cal.START_BEFORE_OPEN) * 4))
#: action index -> the engine command ``(mode, set point C)`` (:mod:`hvac_gym.physics` modes)
ACTION_COMMANDS = (
    *((HEAT, s) for s in WINTER_SETPOINTS),
    (VENT, 0.0),
    *((COOL, s) for s in SUMMER_SETPOINTS),
    (VENT_ECO, 0.0),
    (OFF, 0.0),
)
#: the night energy of nothing simulated ``(el_s, gas_s, el_b, gas_b, cost_s, cost_b)``
NO_ENERGY = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def day_start_slot(day: int) -> int:
    """Absolute slot of the year of the first step of day-of-year ``day``."""
    return day * SLOTS_PER_DAY + START_SLOT


def pi_const_command(winter: bool) -> tuple:
    """The command ``(mode, set point)`` of the PI-CONST rule's set point in the season (no turn-off window)."""
    return ACTION_COMMANDS[pi_const_action(winter)]


def new_history() -> collections.deque:
    """An empty history of readings (the last ``LAG + 1``)."""
    return collections.deque(maxlen=LAG + 1)


def pad_history(hist: collections.deque) -> None:
    """Fill ``hist`` to ``LAG + 1`` readings by repeating its oldest one (a run shorter than the lag)."""
    while len(hist) < LAG + 1:
        hist.appendleft(hist[0])


@dataclass(frozen=True)
class EngineSetup:
    """What an engine is built from (the env's checked arguments).

    :param zone: ``"E"`` or ``"B"``
    :param year: the simulated year
    :param params: the simulator parameters (zone-resolved)
    :param data: the year's exogenous inputs (:mod:`hvac_gym.yeardata`)
    :param episode_days: day-of-year of the period's opening days
    """

    zone: str
    year: int
    params: SimParams
    data: _YearData
    episode_days: tuple


@dataclass(frozen=True)
class DayStart:
    """The building at the first step of a day.

    :param history: the readings of the last slots before it, oldest first (up to ``LAG + 1``; the env pads)
    :param night: energy of the closed hours before the day ``(el_s, gas_s, el_b, gas_b)`` kWh and their cost
        ``(cost_s, cost_b)`` EUR (Sales unit, whole building)
    """

    history: tuple
    night: tuple


@runtime_checkable
class Engine(Protocol):
    """A building simulator the env steps through opening days.

    :ivar label: suffix of the env's ``render()`` line (``""`` or ``" (EnergyPlus)"``)
    :ivar slot: absolute 15-minute slot of the year its state refers to (the next one to simulate), ``None``
        before a day was started or after :meth:`rewind` / :meth:`close`
    """

    label: str
    slot: int | None

    def start_day(self, day: int, cold: bool) -> DayStart:
        """Bring the building to 07:30 of opening day ``day`` (day-of-year): on from its state through the night
        when it can (``slot`` not ``None`` and not after the day), else (or with ``cold``) from the state of a
        continuous PI-CONST run. Afterwards ``slot`` is the day's first slot."""
        ...

    def advance(self, mode: int, setpoint: float, last: bool) -> tuple[tuple, tuple]:
        """Simulate slot ``slot`` with the Sales unit in ``mode`` at ``setpoint`` (``last``: the day's last step).

        :return: ``(reading, (el_sales, gas_sales, el_building, gas_building) kWh)``
        """
        ...

    def reading(self) -> tuple | None:
        """The sensors now (``None`` when nothing was simulated yet)."""
        ...

    def rewind(self) -> None:
        """Forget the state: the next :meth:`start_day` starts cold."""
        ...

    def close(self) -> None:
        """Free what the engine holds (it can start a day again afterwards)."""
        ...


#: builds an engine for an env (the env's :meth:`~hvac_gym.env.HVACSupermarketEnv.make_engine`)
EngineFactory = Callable[[EngineSetup], Engine]

__all__ = [
    "ACTION_COMMANDS",
    "LAG",
    "NO_ENERGY",
    "START_SLOT",
    "DayStart",
    "Engine",
    "EngineFactory",
    "EngineSetup",
    "day_start_slot",
    "new_history",
    "pad_history",
    "pi_const_command",
]
