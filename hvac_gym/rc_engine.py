"""The RC engine of HVACSupermarket-v0: :class:`hvac_gym.physics.SupermarketModel` behind the
:class:`hvac_gym.engine.Engine` protocol, with the nights, closed days and warm-ups it simulates on its own and the
year's :class:`ReferenceRun` that a jump to a day starts from.
"""

from __future__ import annotations

from . import calendar as cal
from .climate import SLOTS_PER_DAY, STEP_SECONDS
from .engine import (
    ACTION_COMMANDS,
    LAG,
    DayStart,
    EngineSetup,
    day_start_slot,
    new_history,
    pi_const_command,
)
from .params import SimParams
from .physics import NIGHT, OFF, SupermarketModel, relative_humidity
from .schema import pi_const_action
from .yeardata import _schedules


def _snapshot(model: SupermarketModel) -> dict:
    """The model's attributes, mutable ones copied (its state: temperatures, humidity, PI integrator ...);
    the parameters and the cached decay tables are left out (identical for models of the same params)."""
    return {k: (v.copy() if hasattr(v, "copy") else v) for k, v in vars(model).items() if k not in ("p", "_decay")}


def _reading(m: SupermarketModel) -> tuple:
    return tuple(m.t_z), relative_humidity(m.t_a, m.w), m.t_send, m.t_a


class ReferenceRun:
    """A continuous run of the whole year under the PI-CONST rule: the building state at 07:30 of every
    opening day, computed lazily (up to the day asked for) and shared by the engines of one process with the
    same year data and parameters.

    The run starts on the first opening day of the year as a cold start does (two days of warm-up from a
    uniform 18 C / 24 C), then runs every opening day under the PI-CONST rule through the engine's own step
    physics and every night and closed day as a sequential run does. A jump to a day therefore starts from
    exactly the state a sequential run of ``PIConstController`` would reach.

    :param params: the simulator parameters (zone-resolved)
    :param t_ground: C, ground temperature of the first day
    """

    def __init__(self, params: SimParams, t_ground: float):
        self.model = SupermarketModel(params, t_ground)
        self.hist = new_history()
        #: day-of-year -> (model snapshot, history of the last LAG + 1 slots, energy of the night before)
        self.states: dict = {}
        self.next_index = 0  # index in the year's opening days of the next state to compute


class RCEngine:
    """The reduced-order model as an :class:`hvac_gym.engine.Engine` (``HVACSupermarket-v0``).

    :param setup: the env's zone, year, parameters and year data
    :ivar model: the :class:`~hvac_gym.physics.SupermarketModel` (its state is the building's)
    """

    label = ""

    def __init__(self, setup: EngineSetup):
        sp = setup.params
        self.params = sp
        self.data = setup.data
        self.model = SupermarketModel(sp, self.data.t_ground[0])
        self.slot: int | None = None
        self._sched = {h: _schedules(h) for h in (cal.CLOSE_HOUR, cal.EARLY_CLOSE_HOUR)}
        self._sched_today = None
        self._lights_closed = sp.building.lights_closed
        self._night_setback = sp.building.night_setback_heat
        self._n_sub = sp.ahu.substeps
        self._opening_set = frozenset(self.data.opening)

    # ------------------------------------------------------------------ protocol
    def start_day(self, day: int, cold: bool) -> DayStart:
        target = day_start_slot(day)
        if cold or self.slot is None or self.slot > target:
            snap, hist, night = self._reference_state(day)
            m = vars(self.model)
            for k, v in snap.items():
                m[k] = v.copy() if hasattr(v, "copy") else v
        else:
            buf = new_history()
            night = self._simulate_free(self.model, buf, self.slot, target, warm_control=False)
            hist = tuple(buf)
        self.model.t_ground = self.data.t_ground[day]
        self.slot = target
        self._sched_today = self._sched[cal.closing_hour(self.data.dates[day])]
        return DayStart(hist, night)

    def advance(self, mode: int, setpoint: float, last: bool = False) -> tuple[tuple, tuple]:
        gas_s, el_s, gas_o, el_o = self._advance_open(self.model, self.slot, self._sched_today, mode, setpoint)
        self.slot += 1
        return _reading(self.model), (el_s, gas_s, el_s + el_o, gas_s + gas_o)

    def reading(self) -> tuple:
        return _reading(self.model)

    def rewind(self) -> None:
        self.slot = None

    def close(self) -> None:
        """Nothing to free (the state is kept: the next day goes on from it)."""

    # ------------------------------------------------------------------ simulation
    def _slot_inputs(self, i: int):
        day = i // SLOTS_PER_DAY
        date = self.data.dates[day]
        s = i % SLOTS_PER_DAY
        if day in self._opening_set:
            occ, lights, zopen = self._sched[cal.closing_hour(date)]
            o, lt, zo = occ[s], lights[s], zopen[s]
            if lt is None:
                lt = self._lights_closed
        else:
            o, lt, zo = 0.0, self._lights_closed, False
        return o, lt, zo

    def _simulate_free(self, m: SupermarketModel, hist, i0: int, i1: int, warm_control: bool) -> tuple:
        """Simulate slots [i0, i1) outside the agent's control (night, closed days, warm-up) on model ``m``,
        recording the last LAG + 1 slots in ``hist``.

        :return: energy of the slots ``(el_sales, gas_sales, el_building, gas_building)`` kWh and their cost
            ``(cost_sales, cost_building)`` EUR
        """
        d = self.data
        tg = d.t_ground
        fine_from = i1 - LAG - 1  # the last slots run at 15 minutes to record the lagged features
        el_s = gas_s = el_o = gas_o = c_s = c_o = 0.0
        i = i0
        while i < i1:
            m.t_ground = tg[i // SLOTS_PER_DAY]
            o, lt, zo = self._slot_inputs(i)
            # night / closed: the building's own set-back thermostat (not the agent's actions)
            mode, sp = (NIGHT, self._night_setback) if m.t_a < self._night_setback + 0.5 else (OFF, 0.0)
            if warm_control and o > 0.0:
                mode, sp = pi_const_command(d.winter[i // SLOTS_PER_DAY])
            n_sub = self._n_sub if o > 0.0 else 1
            g1, e1, g2, e2 = m.advance(
                STEP_SECONDS, n_sub, mode, sp, d.t_out[i], d.w_out[i], d.ghi[i], d.poa[i], o, lt, zo
            )
            pe, pg = d.elec[i], d.gas[i]
            el_s += e1
            gas_s += g1
            el_o += e2
            gas_o += g2
            c_s += e1 * pe + g1 * pg
            c_o += e2 * pe + g2 * pg
            i += 1
            if i > fine_from:
                hist.append(_reading(m))
        return el_s, gas_s, el_s + el_o, gas_s + gas_o, c_s, c_s + c_o

    def _advance_open(self, m: SupermarketModel, i: int, sched, mode: int, sp: float) -> tuple:
        """One agent slot ``i`` on model ``m`` (the opening-hours schedules ``sched`` of the day).

        :return: ``(gas_sales, el_sales, gas_other, el_other)`` kWh (:meth:`SupermarketModel.advance`)
        """
        d = self.data
        s = i % SLOTS_PER_DAY
        occ, lights, zopen = sched
        lt = lights[s]
        if lt is None:
            lt = self._lights_closed
        return m.advance(
            STEP_SECONDS, self._n_sub, mode, sp, d.t_out[i], d.w_out[i], d.ghi[i], d.poa[i], occ[s], lt, zopen[s]
        )

    def _reference_state(self, day: int) -> tuple:
        """``(model snapshot, history, night energy)`` at 07:30 of opening day ``day`` in the year's
        :class:`ReferenceRun` (computed up to ``day`` on first use, then cached with the year data)."""
        runs = self.data.reference_runs
        ref = runs.get(self.params)
        if ref is None:
            ref = runs[self.params] = ReferenceRun(self.params, self.data.t_ground[0])
        opening = self.data.opening
        d = self.data
        m, hist = ref.model, ref.hist
        while day not in ref.states:
            k = ref.next_index
            target = day_start_slot(opening[k])
            if k == 0:  # cold start: as every run of the year before this state existed
                m.reset_state(18.0 if d.winter[opening[0]] else 24.0, 50.0)
                night = self._simulate_free(m, hist, max(0, target - 2 * SLOTS_PER_DAY), target, warm_control=True)
            else:  # the previous opening day under the PI-CONST rule, then its night
                prev = opening[k - 1]
                date = d.dates[prev]
                n_steps = cal.episode_steps(date)
                sched = self._sched[cal.closing_hour(date)]
                winter = d.winter[prev]
                i0 = day_start_slot(prev)
                m.t_ground = d.t_ground[prev]
                for t in range(n_steps):
                    mode, sp = ACTION_COMMANDS[pi_const_action(winter, t + 1, n_steps - t)]
                    self._advance_open(m, i0 + t, sched, mode, sp)
                hist.clear()
                night = self._simulate_free(m, hist, i0 + n_steps, target, warm_control=False)
            ref.states[opening[k]] = (_snapshot(m), tuple(hist), night)
            ref.next_index = k + 1
        return ref.states[day]
