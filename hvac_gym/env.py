"""Gymnasium interface: ``HVACSupermarket-v0``.

One episode is one opening day of the supermarket (thesis section 5.2): it starts at 07:30, 30 minutes
before opening, and ends at closing (20:00, 19:00 on 24 and 31 December) with 15-minute steps:
50 steps (46 on early-closing days). The episode end is a time limit (``truncated=True``,
``terminated=False``). ``reset()`` moves on to the next opening day of the configured period; the
building state (temperatures, humidity) carries over and the night in between is simulated with the
Sales unit off (its energy: ``night_*`` in the reset ``info``). ``reset(options={"day": "2017-03-05"})`` (a
date, a ``datetime.date`` or a 0-based day-of-year) jumps to a chosen day and ``options={"random_day": True}``
to a random opening day; a jump (and the first day of a period) starts from the building state of a
continuous run of the year from 1 January under the PI-CONST rule (:class:`ReferenceRun`), so a jump sees the
state a sequential PI-CONST run would have. A ``seed`` passed to ``reset`` restarts the period from its first
day (or ``start_day_offset`` opening days later) and re-draws the forecast error.

Observation (``float32``, 28 values; ``env.unwrapped.observation_names``). Features 0-24 are the 17
features of thesis Table 5.6 with their lags (t-4 = one hour earlier) and the t+4 forecast; 25-27
are added so a policy knows the Sales temperature and the time left in the day:

=====  ==========================  ======  ==========================================================
index  name                        unit    meaning
=====  ==========================  ======  ==========================================================
0      ``season``                  -       1 = winter (legal heating season, DPR 412/93), 0 = summer
1      ``weekday``                 -       1 = Monday ... 7 = Sunday
2      ``timestep``                -       time-step of the day, 1 = 07:30 ... 50 (51 = closing, last obs)
3      ``elec_price``              EUR/kWh electricity price at t
4      ``elec_price_lag4``         EUR/kWh electricity price at t-4
5      ``solar``                   W/m2    global horizontal irradiance at t
6      ``solar_lag4``              W/m2    global horizontal irradiance at t-4
7      ``gas_price``               EUR/kWh gas price at t
8      ``gas_price_lag4``          EUR/kWh gas price at t-4
9      ``t_out``                   C       outdoor air temperature at t
10     ``t_out_forecast4``         C       forecast of the outdoor temperature at t+4 (actual + error)
11-20  ``t_in_<zone>``, ``_lag4``  C       T_in of Bakery, Deli, DryStorage, Office, Produce (t, t-4)
21     ``rh_sales``                %       relative humidity of Sales at t
22     ``rh_sales_lag4``           %       relative humidity of Sales at t-4
23     ``t_send_sales``            C       supply-air temperature of the Sales AHU at t
24     ``t_send_sales_lag4``       C       supply-air temperature at t-4
25     ``t_in_sales``              C       T_in of Sales at t (the controlled temperature)
26     ``t_in_sales_lag4``         C       T_in of Sales at t-4
27     ``steps_left``              -       steps until closing including the current one (50 ... 0)
=====  ==========================  ======  ==========================================================

Actions (``Discrete(15)``, thesis Table 5.7; ``ACTION_NAMES``):

=====  ===========================  =========================================================
index  meaning                      feasible
=====  ===========================  =========================================================
0-6    winter setpoint 15.0...18.0  winter (heating coil, PI loop on ``T_send``)
7      only ventilation (winter)    always (fan, minimum outdoor air, no coil)
8-12   summer setpoint 24.0...26.0  summer (DX coil + integrated economizer, PI loop)
13     only ventilation (summer)    always (fan, economizer to a 12.8 C mixed-air limit)
14     turn off                     first two and last two steps of the day (30-minute windows)
=====  ===========================  =========================================================

Infeasible actions are never a crash: they are replaced, deterministically, by the only-ventilation
action of the current season (7 in winter, 13 in summer); ``info["action_feasible"]`` is ``False``,
``info["action_applied"]`` tells what ran, and an optional ``infeasible_penalty`` is subtracted.

Reward (thesis section 5.2.1): ``r = -lambda * c - (0 if T_low <= T_in <= T_high else exp(p))`` with
``p = max(T_low - T_in, 0) + max(T_in - T_high, 0)``, ``lambda = 2``, ``c`` the electric + gas cost in
EUR of the step (of the Sales unit or of the whole building, ``cost_scope``) and ``T_in`` the Sales
temperature at the end of the step; bands per season in :class:`hvac_gym.params.RewardParams`. Every step's
``info`` splits the reward into ``reward_energy`` (``-lambda * c``), ``reward_comfort`` and
``reward_infeasible``; the last step's ``info["kpis"]`` holds the episode's KPIs (BOPTEST-style: thermal
discomfort K h, energy by carrier kWh, cost EUR, peak power kW; :data:`KPI_NAMES`). With ``night_cost=True``
the cost of the night before the day (closed hours since the previous step) is added to ``c`` of the day's
first step. See ``docs/hvac.md``.
"""

from __future__ import annotations

import collections
import datetime as dt
import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from scipy.signal import lfilter

from . import calendar as cal
from .params import (
    DEFAULT_PARAMS,
    ZONES,
    Range,
    SimParams,
    check_range,
    parameter_names,
    unknown_name_message,
    zone_params,
)
from .physics import (
    COOL,
    HEAT,
    NIGHT,
    OFF,
    VENT,
    VENT_ECO,
    SupermarketModel,
    relative_humidity,
)
from .prices import PriceTables
from .schema import (
    _FC_HI,
    _FC_LO,
    _MASK_ARRAYS,
    _MASKS,
    _OBS_HIGH,
    _OBS_LOW,
    ACTION_NAMES,
    I_FORECAST,
    I_SEASON,
    I_STEPS_LEFT,
    I_TIMESTEP,
    N_ACTIONS,
    OBS_DIM,
    OBS_INDEX,
    OBSERVATION_NAMES,
    PASSIVE_ZONES,
    SUMMER_SETPOINTS,
    TURN_OFF,
    VENT_SUMMER,
    VENT_WINTER,
    WINTER_SETPOINTS,
    InvalidActionError,
    SimulationError,
    _mask_key,
    _state_in_bounds,
    action_mask,
    check_observation,
    comfort_penalty,
    step_reward,
    validate_action,
)
from .weather import (
    SITES,
    SLOTS_PER_DAY,
    STEP_SECONDS,
    YEARS,
    check_zone_year,
)
from .yeardata import (
    OCCUPANCY_BY_HOUR,
    PRICE_RANGE,
    _schedules,
    _year_data,
)

#: the PI-CONST rule of the warm-up and the reference run: the default actions of
#: :class:`hvac_gym.controllers.PIConstController` (winter set point 17.0 C, summer 25.0 C; a test checks that
#: they agree), the unit turned off in the 30-minute windows at the start and the end of the day
REFERENCE_WINTER_ACTION, REFERENCE_SUMMER_ACTION = 4, 10
#: KPIs of ``info["kpis"]`` at the end of an episode (units in the names; "building" = all six units, else the
#: Sales unit; ``night_*``: the closed hours before the day; ``return_*``: the reward split into its parts)
KPI_NAMES = (
    "discomfort_kh",
    "electric_kwh",
    "gas_kwh",
    "building_electric_kwh",
    "building_gas_kwh",
    "night_electric_kwh",
    "night_gas_kwh",
    "night_building_electric_kwh",
    "night_building_gas_kwh",
    "cost_eur",
    "night_cost_eur",
    "peak_electric_kw",
    "peak_gas_kw",
    "building_peak_electric_kw",
    "building_peak_gas_kw",
    "return",
    "return_energy",
    "return_comfort",
    "return_infeasible",
)
_NO_ENERGY = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # (el_s, gas_s, el_b, gas_b, cost_s, cost_b) of nothing simulated


def _snapshot(model: SupermarketModel) -> dict:
    """The model's attributes, mutable ones copied (its state: temperatures, humidity, PI integrator ...);
    the parameters and the cached decay tables are left out (identical for models of the same params)."""
    return {k: (v.copy() if hasattr(v, "copy") else v) for k, v in vars(model).items() if k not in ("p", "_decay")}


class ReferenceRun:
    """A continuous run of the whole year under the PI-CONST rule: the building state at 07:30 of every
    opening day, computed lazily (up to the day asked for) and shared by the envs of one process with the
    same year data and parameters.

    The run starts on the first opening day of the year as a cold start does (two days of warm-up from a
    uniform 18 C / 24 C), then runs every opening day under the PI-CONST rule through the env's own step
    physics and every night and closed day as a sequential run does. A jump to a day therefore starts from
    exactly the state a sequential run of ``PIConstController`` would reach.

    :param params: the simulator parameters (zone-resolved)
    :param t_ground: C, ground temperature of the first day
    """

    def __init__(self, params: SimParams, t_ground: float):
        self.model = SupermarketModel(params, t_ground)
        self.hist: collections.deque = collections.deque(maxlen=LAG + 1)
        #: day-of-year -> (model snapshot, history of the last LAG + 1 slots, energy of the night before)
        self.states: dict = {}
        self.next_index = 0  # index in the year's opening days of the next state to compute


FORECAST_ERROR_PHI = 0.9  # -, lag-1 autocorrelation of the forecast error per 15 minutes
START_SLOT = int(round((cal.OPEN_HOUR - cal.START_BEFORE_OPEN) * 4))  # 07:30 -> slot 30
LAG = 4


#: The environment's own keyword arguments (everything else is a simulator parameter override).
ENV_ARGUMENTS = (
    "zone",
    "year",
    "weather",
    "prices",
    "params",
    "start_date",
    "end_date",
    "forecast_error_std",
    "render_mode",
    "night_cost",
    "start_day_offset",
)
#: K, accepted standard deviation of the t+4 forecast error (beyond ~5 K the "forecast" carries no
#: information, and the forecast feature could leave its observation bounds at weather extremes).
FORECAST_ERROR_STD_RANGE = Range(0.0, 5.0)


class HVACSupermarketEnv(gym.Env):
    """Supermarket HVAC retrofitting environment of thesis section 5.2 (see the module docstring).

    Parameters
    ----------
    zone: ``"E"`` (Bergamo) or ``"B"`` (Catania).
    year: simulated calendar year (2016 and 2017 with the built-in weather and prices).
    weather: ``None`` (synthetic, deterministic), an EPW / CSV path, a DataFrame or a
        :class:`~hvac_gym.weather.Weather` (see :mod:`hvac_gym.weather` and ``docs/hvac.md`` for the checks).
    prices: ``None`` or a dict / :class:`~hvac_gym.prices.PriceTables` overriding the price tables.
    params: ``None``, a :class:`~hvac_gym.params.SimParams` or a dict of flat parameter overrides;
        further keyword arguments are flat parameter overrides too (e.g. ``lam=1.0``,
        ``winter_band=(18, 22)``, ``supply_flow=10.0``).
    start_date, end_date: limit the episodes to a part of the year (inclusive).
    forecast_error_std: K, standard deviation of the t+4 outdoor temperature forecast error.
    night_cost: add the cost of the night before a day (closed hours, the building's set-back thermostat) to the
        cost of the day's first step (default ``False``: the night is reported in the reset ``info`` only).
    start_day_offset: the first episode after ``reset(seed=...)`` (and after the wrap-around at the end of the
        period) is the opening day this many days into the period (modulo its length), so copies of the env
        in a vector env simulate different days; ``"random"`` draws it from the seed. See :func:`vec_env_fns`.
    """

    metadata = {"render_modes": ["ansi"], "render_fps": 4}

    def __init__(
        self,
        zone: str = "E",
        year: int = 2017,
        weather=None,
        prices=None,
        params=None,
        start_date=None,
        end_date=None,
        forecast_error_std: float = 1.0,
        render_mode: str | None = None,
        night_cost: bool = False,
        start_day_offset: int | str = 0,
        **param_overrides,
    ):
        check_zone_year(zone, year)
        year = int(year)
        prices_t = PriceTables.from_user(prices)
        if weather is None and year not in YEARS:
            raise ValueError(
                f"year {year} is outside the built-in data (synthetic weather covers {list(YEARS)}); "
                "pass weather=<EPW/CSV/DataFrame> and prices=... for other years"
            )
        if year not in prices_t.pun or year not in prices_t.gas:
            raise ValueError(
                f"year {year} is outside the price tables (electricity {sorted(prices_t.pun)}, gas "
                f"{sorted(prices_t.gas)}); pass prices={{'pun': {{{year}: [...]}}, 'gas': {{{year}: [...]}}}}"
            )
        if params is None:
            sp = DEFAULT_PARAMS
        elif isinstance(params, SimParams):
            sp = params
        elif isinstance(params, dict):
            sp = DEFAULT_PARAMS.replace(**params)
        else:
            raise TypeError(f"params must be None, a dict or a SimParams, got {type(params).__name__}")
        if param_overrides:
            physics = set(parameter_names())
            for key in param_overrides:
                if key not in physics:
                    raise ValueError("HVACSupermarket-v0: " + unknown_name_message(key, ENV_ARGUMENTS, "argument"))
            sp = sp.replace(**param_overrides)
        sp = zone_params(zone, sp)
        sp.validate()
        check_range("forecast_error_std", forecast_error_std, FORECAST_ERROR_STD_RANGE, what="argument")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.zone = zone
        self.year = year
        self.params = sp
        self.prices = prices_t
        self.render_mode = render_mode
        self.forecast_error_std = float(forecast_error_std)
        self.data = _year_data(zone, year, weather, prices_t, sp)
        d0 = cal.parse_date(start_date, year, "start_date") if start_date is not None else dt.date(year, 1, 1)
        d1 = cal.parse_date(end_date, year, "end_date") if end_date is not None else dt.date(year, 12, 31)
        if d1 < d0:
            raise ValueError(f"end_date {d1} is before start_date {d0}")
        lo, hi = (d0 - dt.date(year, 1, 1)).days, (d1 - dt.date(year, 1, 1)).days
        self.episode_days = tuple(d for d in self.data.opening if lo <= d <= hi)
        if not self.episode_days:
            raise ValueError(f"no opening day between {d0} and {d1}")
        if not isinstance(night_cost, bool | np.bool_):
            raise TypeError(f"night_cost must be a bool, got {type(night_cost).__name__} {night_cost!r}")
        if start_day_offset != "random" and (
            isinstance(start_day_offset, bool) or not isinstance(start_day_offset, int | np.integer)
        ):
            raise ValueError(f"start_day_offset must be an int or 'random', got {start_day_offset!r}")
        self.night_cost = bool(night_cost)
        self.start_day_offset = start_day_offset
        self.observation_names = OBSERVATION_NAMES
        self.action_names = ACTION_NAMES
        self.observation_space = spaces.Box(_OBS_LOW, _OBS_HIGH, dtype=np.float32)
        self.action_space = spaces.Discrete(N_ACTIONS)
        self.model = SupermarketModel(sp, self.data.t_ground[0])
        self._sched = {h: _schedules(h) for h in (cal.CLOSE_HOUR, cal.EARLY_CLOSE_HOUR)}
        self._lights_closed = sp.building.lights_closed
        self._night_setback = sp.building.night_setback_heat
        self._n_sub = sp.ahu.substeps
        self._lam = sp.reward.lam
        self._bands = (sp.reward.summer_band, sp.reward.winter_band)
        self._building_cost = sp.reward.cost_scope == "building"
        self._infeasible_penalty = sp.reward.infeasible_penalty
        self._obs = np.zeros(OBS_DIM, dtype=np.float32)
        self._fe = None
        self._pos = -1  # position in episode_days of the current episode
        self._sim_slot = None  # absolute slot the model state refers to
        self._hist = collections.deque(maxlen=LAG + 1)
        self._day = None
        self._t = 0
        self._n_steps = 0
        self._opening_set = frozenset(self.data.opening)
        self._date = None
        self._setpoint_actions = [(HEAT, s) for s in WINTER_SETPOINTS] + [(VENT, 0.0)]
        self._setpoint_actions += [(COOL, s) for s in SUMMER_SETPOINTS] + [(VENT_ECO, 0.0), (OFF, 0.0)]
        self._night = _NO_ENERGY
        self._steps_log: list = []

    # ------------------------------------------------------------------ helpers
    def _draw_forecast_error(self) -> None:
        n = len(self.data.t_out)
        e = self.np_random.standard_normal(n)
        phi = FORECAST_ERROR_PHI
        # stationary AR(1): x_i = phi x_(i-1) + sqrt(1 - phi^2) e_i, unit variance
        out = lfilter([math.sqrt(1.0 - phi * phi)], [1.0, -phi], e)
        self._fe = (out * self.forecast_error_std).tolist()

    def _slot_inputs(self, i: int):
        day = i // SLOTS_PER_DAY
        date = self.data.dates[day]
        s = i % SLOTS_PER_DAY
        open_day = day in self._opening_set
        if open_day:
            occ, lights, zopen = self._sched[cal.closing_hour(date)]
            o, lt, zo = occ[s], lights[s], zopen[s]
            if lt is None:
                lt = self._lights_closed
        else:
            o, lt, zo = 0.0, self._lights_closed, False
        return o, lt, zo

    def _record(self) -> None:
        m = self.model
        self._hist.append((tuple(m.t_z), relative_humidity(m.t_a, m.w), m.t_send, m.t_a))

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
                winter = d.winter[i // SLOTS_PER_DAY]
                mode, sp = self._setpoint_actions[REFERENCE_WINTER_ACTION if winter else REFERENCE_SUMMER_ACTION]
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
                hist.append((tuple(m.t_z), relative_humidity(m.t_a, m.w), m.t_send, m.t_a))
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
            target = opening[k] * SLOTS_PER_DAY + START_SLOT
            if k == 0:  # cold start: as every run of the year before this state existed
                m.reset_state(18.0 if d.winter[opening[0]] else 24.0, 50.0)
                night = self._simulate_free(m, hist, max(0, target - 2 * SLOTS_PER_DAY), target, warm_control=True)
            else:  # the previous opening day under the PI-CONST rule, then its night
                prev = opening[k - 1]
                date = d.dates[prev]
                n_steps = cal.episode_steps(date)
                sched = self._sched[cal.closing_hour(date)]
                winter = d.winter[prev]
                on = self._setpoint_actions[REFERENCE_WINTER_ACTION if winter else REFERENCE_SUMMER_ACTION]
                off = self._setpoint_actions[TURN_OFF]
                i0 = prev * SLOTS_PER_DAY + START_SLOT
                m.t_ground = d.t_ground[prev]
                for t in range(n_steps):
                    in_window = t + 1 <= cal.OFF_WINDOW_STEPS or n_steps - t <= cal.OFF_WINDOW_STEPS
                    mode, sp = off if in_window else on
                    self._advance_open(m, i0 + t, sched, mode, sp)
                hist.clear()
                night = self._simulate_free(m, hist, i0 + n_steps, target, warm_control=False)
            ref.states[opening[k]] = (_snapshot(m), tuple(hist), night)
            ref.next_index = k + 1
        return ref.states[day]

    def _start_day(self, pos: int, cold: bool) -> None:
        day = self.episode_days[pos]
        target = day * SLOTS_PER_DAY + START_SLOT
        self._hist.clear()
        if cold or self._sim_slot is None or self._sim_slot > target:
            snap, hist, night = self._reference_state(day)
            m = vars(self.model)
            for k, v in snap.items():
                m[k] = v.copy() if hasattr(v, "copy") else v
            self._hist.extend(hist)
        else:
            night = self._simulate_free(self.model, self._hist, self._sim_slot, target, warm_control=False)
        while len(self._hist) < LAG + 1:
            self._hist.appendleft(self._hist[0])
        self._begin_day(pos, night)
        self.model.t_ground = self.data.t_ground[day]

    def _begin_day(self, pos: int, night: tuple) -> None:
        """Set the calendar of episode ``pos`` (its first step next) and start its KPIs; ``night``: energy of the
        closed hours before it ``(el_s, gas_s, el_b, gas_b, cost_s, cost_b)``."""
        day = self.episode_days[pos]
        self._night = night
        self._pos = pos
        self._day = day
        self._date = self.data.dates[day]
        self._date_iso = self._date.isoformat()
        self._weekday = self._date.weekday() + 1
        self._winter = self.data.winter[day]
        self._n_steps = cal.episode_steps(self._date)
        self._t = 0
        self._slot = self._sim_slot = day * SLOTS_PER_DAY + START_SLOT
        self._sched_today = self._sched[cal.closing_hour(self._date)]
        self._band = self._bands[1 if self._winter else 0]
        self._steps_log = []  # per step: (p K, el_s, gas_s, el_b, gas_b, cost, night cost, r_energy, comfort, r_inf)

    def _night_info(self) -> dict:
        n = self._night
        return {
            "night_electric_kwh": n[0],
            "night_gas_kwh": n[1],
            "night_building_electric_kwh": n[2],
            "night_building_gas_kwh": n[3],
            "night_cost_eur": n[5] if self._building_cost else n[4],
        }

    def _fill_obs(self) -> np.ndarray:
        d = self.data
        i = self._slot
        h_now = self._hist[-1]
        h_lag = self._hist[0]
        tz, tzl = h_now[0], h_lag[0]
        ts = self._t + 1
        vals = [
            1.0 if self._winter else 0.0,
            self._weekday,
            ts,
            d.elec[i],
            d.elec[i - LAG],
            d.ghi[i],
            d.ghi[i - LAG],
            d.gas[i],
            d.gas[i - LAG],
            d.t_out[i],
            d.t_out[min(i + LAG, len(d.t_out) - 1)] + self._fe[i],
            tz[0],
            tzl[0],
            tz[1],
            tzl[1],
            tz[2],
            tzl[2],
            tz[3],
            tzl[3],
            tz[4],
            tzl[4],
            h_now[1],
            h_lag[1],
            h_now[2],
            h_lag[2],
            h_now[3],
            h_lag[3],
            self._n_steps - self._t,
        ]
        obs = self._obs
        obs[:] = vals
        # The exogenous features (calendar, prices, weather) are validated on construction; the simulated
        # state is checked here. The lagged values were checked when they were "now", and at the start of
        # a day the whole history (warm-up) is checked.
        if self._t == 0 or not (_state_in_bounds(h_now) and _FC_LO <= vals[I_FORECAST] <= _FC_HI):
            check_observation(obs, f"on {self._date_iso} at step {ts}")
            for h in self._hist:
                if not _state_in_bounds(h):
                    raise SimulationError(
                        f"simulated state out of its physical range before {self._date_iso} step {ts}: T_in of the "
                        f"passive zones {h[0]}, RH {h[1]!r}, T_send {h[2]!r}, T_sales {h[3]!r}"
                    )
        return obs.copy()

    # ------------------------------------------------------------------ API
    @property
    def current_date(self) -> dt.date | None:
        return None if self._day is None else self._date

    def action_masks(self) -> np.ndarray:
        """Feasible actions now (sb3-contrib ``MaskablePPO`` convention)."""
        return _MASK_ARRAYS[_mask_key(self._winter, self._t + 1, self._n_steps - self._t)].copy()

    def _mask_now(self) -> tuple:
        return _MASKS[_mask_key(self._winter, self._t + 1, self._n_steps - self._t)]

    def rewind(self) -> None:
        """Make the next plain ``reset()`` start again from the first day of the period (cold)."""
        self._pos = -1
        self._sim_slot = None

    def _first_pos(self) -> int:
        """Position in ``episode_days`` of the period's first episode (``start_day_offset``)."""
        n = len(self.episode_days)
        if self.start_day_offset == "random":
            return int(self.np_random.integers(n))
        return int(self.start_day_offset) % n

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"day", "random_day"}
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; known: ['day', 'random_day']")
        if self._fe is None or seed is not None:
            self._draw_forecast_error()
        cold = False
        if "day" in options and options["day"] is not None:
            d = cal.parse_date(options["day"], self.year, "options['day']")
            doy = (d - dt.date(self.year, 1, 1)).days
            if doy not in self.episode_days:
                raise ValueError(f"options['day'] {d} is not an opening day of the configured period")
            pos = self.episode_days.index(doy)
            cold = pos != self._pos + 1 or self._sim_slot is None
        elif options.get("random_day"):
            pos = int(self.np_random.integers(len(self.episode_days)))
            cold = True
        elif seed is not None or self._pos < 0:
            pos, cold = self._first_pos(), True
        else:
            pos = self._pos + 1
            if pos >= len(self.episode_days):
                pos, cold = 0, True
        if cold:
            self._sim_slot = None
        self._start_day(pos, cold)
        obs = self._fill_obs()
        info = {"date": self._date_iso, "action_mask": self.action_masks(), "T_in": self._t_in()}
        info.update(self._night_info())
        return obs, info

    def _t_in(self) -> dict:
        m = self.model
        return dict(zip(ZONES, (m.t_a, *m.t_z), strict=True))

    def _t_send(self) -> float:
        return self.model.t_send

    # ------------------------------------------------------------------ engine hooks of the step
    def _advance(self, mode: int, sp: float) -> tuple:
        """Run the current slot with the Sales unit in ``mode`` at set point ``sp`` and record the sensors.

        :return: energy of the slot ``(el_sales, gas_sales, el_building, gas_building)`` kWh
        """
        gas_s, el_s, gas_o, el_o = self._advance_open(self.model, self._slot, self._sched_today, mode, sp)
        self._record()
        return el_s, gas_s, el_s + el_o, gas_s + gas_o

    def _after_step(self, truncated: bool) -> None:
        """Called after the clocks moved on and before the observation is read (the EnergyPlus backend waits
        for its next slot here)."""

    def step(self, action):
        if self._day is None:
            raise RuntimeError("call reset() before step()")
        if self._t >= self._n_steps:
            raise RuntimeError("the episode is over (truncated); call reset()")
        a = validate_action(action)
        feasible = self._mask_now()[a]
        applied = a if feasible else (VENT_WINTER if self._winter else VENT_SUMMER)
        mode, sp = self._setpoint_actions[applied]
        i = self._slot
        el_s, gas_s, el_b, gas_b = self._advance(mode, sp)
        self._t += 1
        self._slot = self._sim_slot = i + 1
        truncated = self._t >= self._n_steps
        self._after_step(truncated)
        d = self.data
        pe, pg = d.elec[i], d.gas[i]
        cost_sales = el_s * pe + gas_s * pg
        cost_building = el_b * pe + gas_b * pg
        cost = cost_building if self._building_cost else cost_sales
        night_cost = 0.0
        if self.night_cost and self._t == 1:  # the night before the day, charged to its first step
            night_cost = self._night[5] if self._building_cost else self._night[4]
            cost += night_cost
        t_in = self._t_in()
        reward, pen_k, comfort = step_reward(
            cost, t_in["Sales"], self._band, self._lam, feasible, self._infeasible_penalty
        )
        r_energy = -self._lam * cost
        r_infeasible = 0.0 if feasible else -self._infeasible_penalty
        obs = self._fill_obs()
        self._steps_log.append((pen_k, el_s, gas_s, el_b, gas_b, cost, night_cost, r_energy, comfort, r_infeasible))
        info = {
            "action_requested": a,
            "action_applied": applied,
            "action_feasible": feasible,
            "setpoint": sp if mode in (HEAT, COOL) else None,
            "electric_kwh": el_s,
            "gas_kwh": gas_s,
            "building_electric_kwh": el_b,
            "building_gas_kwh": gas_b,
            "cost_eur": cost,
            "sales_cost_eur": cost_sales,
            "building_cost_eur": cost_building,
            "night_cost_eur": night_cost,
            "comfort_violation_kh": pen_k * cal.STEP_HOURS,
            "comfort_penalty": comfort,
            "reward_energy": r_energy,
            "reward_comfort": -comfort,
            "reward_infeasible": r_infeasible,
            "T_in": t_in,
            "T_send": self._t_send(),
            "rh_sales": obs[OBS_INDEX["rh_sales"]].item(),
            "T_out": d.t_out[i + 1] if i + 1 < len(d.t_out) else d.t_out[i],
            "timestep": self._t,
            "winter": self._winter,
            "date": self._date_iso,
            "action_mask": self.action_masks(),
        }
        if truncated:
            info["kpis"] = self.episode_kpis()
        return obs, reward, False, truncated, info

    def episode_kpis(self) -> dict:
        """KPIs of the current episode so far (:data:`KPI_NAMES`; in ``info["kpis"]`` at its end)."""
        cols = list(zip(*self._steps_log, strict=True)) if self._steps_log else [()] * 10
        pen, el_s, gas_s, el_b, gas_b, cost, night_cost, r_energy, comfort, r_inf = cols
        n = self._night
        h = cal.STEP_HOURS
        r_e, r_c, r_i = sum(r_energy), -sum(comfort), sum(r_inf)
        return {
            "discomfort_kh": sum(pen) * h,
            "electric_kwh": sum(el_s),
            "gas_kwh": sum(gas_s),
            "building_electric_kwh": sum(el_b),
            "building_gas_kwh": sum(gas_b),
            "night_electric_kwh": n[0],
            "night_gas_kwh": n[1],
            "night_building_electric_kwh": n[2],
            "night_building_gas_kwh": n[3],
            "cost_eur": sum(cost),
            "night_cost_eur": sum(night_cost),
            "peak_electric_kw": max(el_s, default=0.0) / h,
            "peak_gas_kw": max(gas_s, default=0.0) / h,
            "building_peak_electric_kw": max(el_b, default=0.0) / h,
            "building_peak_gas_kw": max(gas_b, default=0.0) / h,
            "return": r_e + r_c + r_i,
            "return_energy": r_e,
            "return_comfort": r_c,
            "return_infeasible": r_i,
        }

    def render(self):
        if self.render_mode == "ansi":
            m = self.model
            return (
                f"{self.current_date} step {self._t}/{self._n_steps} T_sales={m.t_a:.2f}C "
                f"T_send={m.t_send:.1f}C RH={relative_humidity(m.t_a, m.w):.0f}%"
            )
        return None

    @property
    def site(self):
        return SITES[self.zone]


#: the public names (the schema and year-data names are re-exported from :mod:`.schema` / :mod:`.yeardata`)
__all__ = [
    "ACTION_NAMES",
    "ENV_ARGUMENTS",
    "FORECAST_ERROR_PHI",
    "FORECAST_ERROR_STD_RANGE",
    "HVACSupermarketEnv",
    "KPI_NAMES",
    "REFERENCE_SUMMER_ACTION",
    "REFERENCE_WINTER_ACTION",
    "ReferenceRun",
    "I_FORECAST",
    "I_SEASON",
    "I_STEPS_LEFT",
    "I_TIMESTEP",
    "InvalidActionError",
    "LAG",
    "N_ACTIONS",
    "OBSERVATION_NAMES",
    "OBS_DIM",
    "OBS_INDEX",
    "OCCUPANCY_BY_HOUR",
    "PASSIVE_ZONES",
    "PRICE_RANGE",
    "START_SLOT",
    "SUMMER_SETPOINTS",
    "SimulationError",
    "TURN_OFF",
    "VENT_SUMMER",
    "VENT_WINTER",
    "WINTER_SETPOINTS",
    "action_mask",
    "check_observation",
    "comfort_penalty",
    "step_reward",
    "validate_action",
]
