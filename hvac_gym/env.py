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

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import calendar as cal
from .climate import SITES, YEARS, check_zone_year
from .engine import (
    ACTION_COMMANDS,
    LAG,
    NO_ENERGY,
    START_SLOT,
    Engine,
    EngineSetup,
    pad_history,
)
from .kpis import KPI_NAMES, episode_kpis, night_info
from .observation import FORECAST_ERROR_PHI, fill_observation, forecast_error
from .param_ranges import Range, check_range
from .params import (
    DEFAULT_PARAMS,
    ZONES,
    SimParams,
    parameter_names,
    unknown_name_message,
    zone_params,
)
from .physics import COOL, HEAT
from .prices import PriceTables
from .rc_engine import RCEngine, ReferenceRun
from .schema import (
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
    action_mask,
    check_observation,
    comfort_penalty,
    step_reward,
    validate_action,
)
from .schema import PI_CONST_SUMMER_ACTION as REFERENCE_SUMMER_ACTION
from .schema import PI_CONST_WINTER_ACTION as REFERENCE_WINTER_ACTION
from .yeardata import OCCUPANCY_BY_HOUR, PRICE_RANGE, _year_data

#: the default simulated year
DEFAULT_YEAR = 2017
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

    The building is simulated by an engine (:class:`hvac_gym.engine.Engine`, built by :meth:`make_engine`): the
    RC model here (:class:`hvac_gym.rc_engine.RCEngine`), EnergyPlus in
    :class:`hvac_gym.energyplus.env.HVACSupermarketEplusEnv`.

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
        year: int = DEFAULT_YEAR,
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
        self.episode_days = cal.period_days(year, start_date, end_date)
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
        self._lam = sp.reward.lam
        self._bands = (sp.reward.summer_band, sp.reward.winter_band)
        self._building_cost = sp.reward.cost_scope == "building"
        self._infeasible_penalty = sp.reward.infeasible_penalty
        self._obs = np.zeros(OBS_DIM, dtype=np.float32)
        self._fe = None
        self._pos = -1  # position in episode_days of the current episode
        self._hist = collections.deque(maxlen=LAG + 1)  # the engine's readings of the last LAG + 1 slots
        self._day = None
        self._t = 0
        self._n_steps = 0
        self._date = None
        self._night = NO_ENERGY
        self._steps_log: list = []
        #: the building engine (:class:`hvac_gym.engine.Engine`)
        self.engine: Engine = self.make_engine(EngineSetup(zone, year, sp, self.data, self.episode_days))

    def make_engine(self, setup: EngineSetup) -> Engine:
        """The building engine of this env (called once, at the end of the constructor): the RC model."""
        return RCEngine(setup)

    @property
    def model(self):
        """The RC engine's :class:`~hvac_gym.physics.SupermarketModel` (``None`` on an engine without one)."""
        return getattr(self.engine, "model", None)

    @property
    def _sim_slot(self) -> int | None:
        """Absolute slot the engine's state refers to (``None``: the next day starts cold)."""
        return self.engine.slot

    # ------------------------------------------------------------------ helpers
    def _start_day(self, pos: int, cold: bool) -> None:
        """Let the engine bring the building to episode ``pos`` and set its calendar (its first step next)."""
        start = self.engine.start_day(self.episode_days[pos], cold)
        self._hist.clear()
        self._hist.extend(start.history)
        pad_history(self._hist)
        day = self.episode_days[pos]
        self._night = start.night  # energy of the closed hours before it (el_s, gas_s, el_b, gas_b, cost_s, cost_b)
        self._pos = pos
        self._day = day
        self._date = self.data.dates[day]
        self._date_iso = self._date.isoformat()
        self._weekday = self._date.weekday() + 1
        self._winter = self.data.winter[day]
        self._n_steps = cal.episode_steps(self._date)
        self._t = 0
        self._slot = self.engine.slot
        self._band = self._bands[1 if self._winter else 0]
        self._steps_log = []  # per step: (p K, el_s, gas_s, el_b, gas_b, cost, night cost, r_energy, comfort, r_inf)

    def _fill_obs(self) -> np.ndarray:
        clock = (self._t, self._n_steps, self._winter, self._weekday)
        return fill_observation(self._obs, self.data, self._slot, self._hist, *clock, self._fe, self._date_iso)

    def _t_in(self) -> dict:
        h = self._hist[-1]
        return dict(zip(ZONES, (h[3], *h[0]), strict=True))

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
        self.engine.rewind()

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
            self._fe = forecast_error(self.np_random, len(self.data.t_out), self.forecast_error_std)
        cold = False
        if "day" in options and options["day"] is not None:
            d = cal.parse_date(options["day"], self.year, "options['day']")
            doy = (d - dt.date(self.year, 1, 1)).days
            if doy not in self.episode_days:
                raise ValueError(f"options['day'] {d} is not an opening day of the configured period")
            pos = self.episode_days.index(doy)
            cold = pos != self._pos + 1 or self.engine.slot is None
        elif options.get("random_day"):
            pos = int(self.np_random.integers(len(self.episode_days)))
            cold = True
        elif seed is not None or self._pos < 0:
            pos, cold = self._first_pos(), True
        else:
            pos = self._pos + 1
            if pos >= len(self.episode_days):
                pos, cold = 0, True
        self._start_day(pos, cold)
        obs = self._fill_obs()
        info = {"date": self._date_iso, "action_mask": self.action_masks(), "T_in": self._t_in()}
        info.update(night_info(self._night, self._building_cost))
        return obs, info

    def step(self, action):
        if self._day is None:
            raise RuntimeError("call reset() before step()")
        if self._t >= self._n_steps:
            raise RuntimeError("the episode is over (truncated); call reset()")
        a = validate_action(action)
        feasible = self._mask_now()[a]
        applied = a if feasible else (VENT_WINTER if self._winter else VENT_SUMMER)
        mode, sp = ACTION_COMMANDS[applied]
        i = self._slot
        truncated = self._t + 1 >= self._n_steps
        reading, (el_s, gas_s, el_b, gas_b) = self.engine.advance(mode, sp, truncated)
        self._hist.append(reading)
        self._t += 1
        self._slot = i + 1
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
            "T_send": reading[2],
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
        return episode_kpis(self._steps_log, self._night)

    def render(self):
        r = self.engine.reading() if self.render_mode == "ansi" else None
        if r is None:
            return None
        return (
            f"{self.current_date} step {self._t}/{self._n_steps} T_sales={r[3]:.2f}C "
            f"T_send={r[2]:.1f}C RH={r[1]:.0f}%{self.engine.label}"
        )

    def close(self) -> None:
        """Close the engine (EnergyPlus: stop the run and remove its folder; the env can be reset again)."""
        self.engine.close()
        super().close()

    @property
    def site(self):
        return SITES[self.zone]


#: the public names (the schema and year-data names are re-exported from :mod:`.schema` / :mod:`.yeardata`)
__all__ = [
    "ACTION_NAMES",
    "DEFAULT_YEAR",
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
