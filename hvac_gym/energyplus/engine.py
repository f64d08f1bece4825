"""The EnergyPlus engine of ``HVACSupermarketEplus-v0``: the DOE reference supermarket
(:mod:`hvac_gym.energyplus.idf`) run step by step through the pyenergyplus API (:mod:`hvac_gym.energyplus.runner`)
behind the :class:`hvac_gym.engine.Engine` protocol. See ``docs/energyplus.md``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import shutil
import tempfile
import weakref

from .. import calendar as cal
from ..climate import SLOTS_PER_DAY
from ..constants import RHO_AIR
from ..engine import ACTION_COMMANDS, DayStart, EngineSetup, day_start_slot
from ..physics import COOL, HEAT, MIXED_AIR_LOW_LIMIT, OFF, VENT_ECO
from ..schema import pi_const_action
from ..yeardata import OCCUPANCY_BY_HOUR
from .epw import write_epw
from .idf import build_idf, sales_air_loop, set_run_period
from .runner import HIGH_COOL_SETPOINT, LOW_HEAT_SETPOINT, Command, Energy, EnergyPlusError, EnergyPlusRunner

#: days simulated under the PI-CONST rule before a jump target, after EnergyPlus's own warm-up days (which
#: repeat the first day until the zone temperatures converge). Measured, zone E 2017-04-20 under PI-CONST:
#: jump vs a sequential run from 2 January -355.79 vs -356.85 with 2 days (0.30 %), -356.80 with 7 (0.01 %).
WARMUP_DAYS = 7


def _cleanup(resources: dict) -> None:
    """Close the runner and remove the temporary folder (also called by the garbage collector)."""
    runner = resources.pop("runner", None)
    if runner is not None:
        runner.close()
    root = resources.pop("root", None)
    if root is not None:
        shutil.rmtree(root, ignore_errors=True)


def _reading(s) -> tuple:
    tz = s.t_zones
    return tuple(tz[1:]), s.rh_sales, s.t_send, tz[0]


class EnergyPlusEngine:
    """EnergyPlus as an :class:`hvac_gym.engine.Engine`.

    One EnergyPlus run covers the period from the first day started (after a ``WARMUP_DAYS`` PI-CONST warm-up) to
    the period's last day; :meth:`start_day` continues it to the next opening day (the night is simulated by
    EnergyPlus on the building's own schedules), a cold start starts a new run. :meth:`close` (or garbage
    collection) stops the run and removes its temporary folder.

    :param setup: the env's zone, year, parameters, year data and period
    :param tmp_dir: parent of the temporary folder (default: the system temp dir).
    :param extra_variables: EnergyPlus output variables ``((name, key), ...)`` recorded at every zone time step
        (nights included) into :attr:`extra_trace` (a list of ``(slot, values)`` over all runs): diagnostics only.
    :ivar idf: the input file of the runs (:class:`hvac_gym.energyplus.idf.IDF`)
    """

    label = " (EnergyPlus)"

    def __init__(self, setup: EngineSetup, tmp_dir: str | None = None, extra_variables: tuple = ()):
        self.extra_variables = tuple(extra_variables)
        self.extra_trace: list = []
        if tmp_dir is not None and not os.path.isdir(tmp_dir):
            raise ValueError(f"tmp_dir {tmp_dir!r} is not a directory")
        self._tmp_parent = tmp_dir
        self.data = d = setup.data
        self.episode_days = setup.episode_days
        self._opening_set = frozenset(d.opening)
        self._period_end = d.dates[self.episode_days[-1]]
        b, a = setup.params.building, setup.params.ahu
        self.idf = build_idf(
            setup.zone,
            setup.year,
            d.weather.t_out,
            d.weather.rh_out,
            d.dates[self.episode_days[0]],
            self._period_end,
            OCCUPANCY_BY_HOUR,
            b.lights_closed,
            b.night_setback_heat,
        )
        self._sales_loop = sales_air_loop(self.idf)
        # minimum outdoor-air fraction of the Sales unit, as in the RC backend (1.5 L/(s m2) of the supply)
        self._x_min = min(1.0, a.oa_per_area * b.sales_area * RHO_AIR / a.supply_flow)
        self._res: dict = {}
        self._finalizer = weakref.finalize(self, _cleanup, self._res)
        self._runner: EnergyPlusRunner | None = None
        self.n_runs = 0
        self.slot: int | None = None
        self._last = None
        self._awaiting = False  # the worker waits for the command of slot self.slot

    # ------------------------------------------------------------------ runs
    def _root(self) -> str:
        root = self._res.get("root")
        if root is None or not os.path.isdir(root):
            root = tempfile.mkdtemp(prefix="hvac_gym_eplus_", dir=self._tmp_parent)
            self._res["root"] = root
            write_epw(self.data.weather, os.path.join(root, "weather.epw"))
        return root

    def _stop_run(self) -> None:
        runner = self._res.pop("runner", None)
        self._runner = None
        if runner is not None:
            runner.close()

    def _day_slots(self, e: int) -> range:
        s0 = day_start_slot(e)
        return range(s0, s0 + cal.episode_steps(self.data.dates[e]))

    def _new_run(self, day: int) -> None:
        """Start EnergyPlus ``WARMUP_DAYS`` before day-of-year ``day``; the agent controls from ``day`` on."""
        self._stop_run()
        root = self._root()
        d = self.data
        first = max(0, day - WARMUP_DAYS)
        set_run_period(self.idf, d.dates[first], self._period_end)
        self.n_runs += 1
        work = os.path.join(root, f"run{self.n_runs}")
        os.makedirs(work)
        idf_path = os.path.join(work, "in.idf")
        self.idf.write(idf_path)
        agent = set()
        for e in self.episode_days:
            if e >= day:
                agent.update(self._day_slots(e))
        free = {}
        warm_days = [e for e in range(first, day) if e in self._opening_set]
        for e in warm_days:
            free.update(dict.fromkeys(self._day_slots(e), self._pi_const(d.winter[e])))
        agent_slots = frozenset(agent)
        # the night before ``day`` starts at the closing of the last warm-up day (as on the RC backend)
        night_from = self._day_slots(warm_days[-1]).stop if warm_days else -1
        self._night_from = max(night_from, first * SLOTS_PER_DAY)
        runner = EnergyPlusRunner(
            idf_path,
            os.path.join(root, "weather.epw"),
            work,
            agent_slots.__contains__,
            free.get,
            self._sales_loop,
            energy_from=night_from,
            extra_variables=self.extra_variables,
            extra_trace=self.extra_trace,
        )
        self._res["runner"] = runner
        self._runner = runner
        self._awaiting = False
        self.slot = None

    def _pi_const(self, winter: bool) -> Command:
        """The PI-CONST rule's set point of the season (warm-up days, the rest of a day left by a reset)."""
        return self._command(*ACTION_COMMANDS[pi_const_action(winter)])

    def _command(self, mode: int, sp: float) -> Command:
        # as the RC backend: heating coil only for winter set points, DX coil only for summer set points
        if mode == HEAT:
            return Command(sp, HIGH_COOL_SETPOINT, True, cool_coil=False)
        if mode == COOL:
            return Command(LOW_HEAT_SETPOINT, sp, True, heat_coil=False)
        if mode == OFF:
            return Command(LOW_HEAT_SETPOINT, HIGH_COOL_SETPOINT, False, heat_coil=False, cool_coil=False)
        frac = None
        if mode == VENT_ECO:
            t_a = self._last.t_zones[0]
            t_out = self.data.t_out[self.slot]
            if t_out < t_a:  # economizer to the mixed-air low limit, as the RC backend
                x = (MIXED_AIR_LOW_LIMIT - t_a) / (t_out - t_a)
                frac = min(1.0, max(self._x_min, x))
        return Command(LOW_HEAT_SETPOINT, HIGH_COOL_SETPOINT, True, frac, heat_coil=False, cool_coil=False)

    # ------------------------------------------------------------------ protocol
    def start_day(self, day: int, cold: bool) -> DayStart:
        target = day_start_slot(day)
        r = self._runner
        first = self.slot
        if cold or r is None or not r.alive or self.slot is None or self.slot > target:
            self._new_run(day)
            first = self._night_from
        night = Energy()
        if self._awaiting:  # reset in the middle of a day: the rest of it runs under the PI-CONST rule
            self._runner.send(self._pi_const(self.data.winter[self.slot // SLOTS_PER_DAY]))
            self._awaiting = False
        while True:
            msg = self._runner.receive()
            kind = msg[0]
            if kind == "done":
                self._stop_run()
                raise EnergyPlusError(f"the EnergyPlus run ended before {self.data.dates[day]}")
            e = msg[2]
            for f in dataclasses.fields(Energy):
                setattr(night, f.name, getattr(night, f.name) + getattr(e, f.name))
            if kind == "end":
                continue
            hist = msg[1]
            slot = hist[-1].slot
            if slot == target:
                self._awaiting = True
                break
            if slot > target:  # pragma: no cover - guarded by the run start above
                raise EnergyPlusError(f"EnergyPlus is at slot {slot}, past the requested start {target}")
            # the rest of an unfinished day: the PI-CONST rule
            self._runner.send(self._pi_const(self.data.winter[slot // SLOTS_PER_DAY]))
        self._last = hist[-1]
        self.slot = target
        # EnergyPlus sums the energy, not its cost: the night is costed at the mean prices of its slots
        d = self.data
        n = max(1, target - first)
        pe = math.fsum(d.elec[first:target]) / n
        pg = math.fsum(d.gas[first:target]) / n
        cost_s = night.sales_electric * pe + night.sales_gas * pg
        cost_b = night.building_electric * pe + night.building_gas * pg
        energy = (night.sales_electric, night.sales_gas, night.building_electric, night.building_gas)
        return DayStart(tuple(_reading(s) for s in hist), (*energy, cost_s, cost_b))

    def advance(self, mode: int, setpoint: float, last: bool = False) -> tuple[tuple, tuple]:
        r = self._runner
        r.send(self._command(mode, setpoint))
        self._awaiting = False
        msg = r.receive()
        if msg[0] != "end":
            raise EnergyPlusError(f"unexpected EnergyPlus message {msg[0]!r} after an action")
        s, e = msg[1], msg[2]
        self._last = s
        self.slot += 1
        if not last:
            nxt = r.receive()  # the worker now waits for the next command
            if nxt[0] != "start":
                raise EnergyPlusError(f"unexpected EnergyPlus message {nxt[0]!r} inside an episode")
            self._awaiting = True
        return _reading(s), (e.sales_electric, e.sales_gas, e.building_electric, e.building_gas)

    def reading(self) -> tuple | None:
        return None if self._last is None else _reading(self._last)

    def rewind(self) -> None:
        self.slot = None

    def close(self) -> None:
        """Stop EnergyPlus and remove the temporary folder (a day can be started again afterwards)."""
        _cleanup(self._res)
        self._runner = None
        self._awaiting = False
        self.slot = None
