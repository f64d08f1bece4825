"""The observation of HVACSupermarket-v0 (the 28 features of :data:`hvac_gym.schema.OBSERVATION_NAMES`) from the
year data, the engine's readings and the day's clock, and the t+4 forecast error it carries."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from scipy.signal import lfilter

from .engine import LAG
from .schema import _FC_HI, _FC_LO, I_FORECAST, SimulationError, _state_in_bounds, check_observation

if TYPE_CHECKING:
    from .yeardata import _YearData

FORECAST_ERROR_PHI = 0.9  # -, lag-1 autocorrelation of the forecast error per 15 minutes


def forecast_error(rng: np.random.Generator, n: int, std: float) -> list:
    """The t+4 forecast error of ``n`` slots: a stationary AR(1) (:data:`FORECAST_ERROR_PHI`) of standard
    deviation ``std`` K, drawn from ``rng``."""
    e = rng.standard_normal(n)
    phi = FORECAST_ERROR_PHI
    # stationary AR(1): x_i = phi x_(i-1) + sqrt(1 - phi^2) e_i, unit variance
    out = lfilter([math.sqrt(1.0 - phi * phi)], [1.0, -phi], e)
    return (out * std).tolist()


def fill_observation(
    obs: np.ndarray,
    d: _YearData,
    i: int,
    hist,
    t: int,
    n_steps: int,
    winter: bool,
    weekday: int,
    fe: list,
    date_iso: str,
) -> np.ndarray:
    """Write the observation at slot ``i`` into ``obs`` and return a copy of it.

    :param obs: the ``float32`` buffer
    :param d: the year data (prices, weather)
    :param i: absolute slot of the year
    :param hist: the last ``LAG + 1`` engine readings, oldest first (:mod:`hvac_gym.engine`)
    :param t: steps of the day done
    :param n_steps: steps of the day
    :param winter: the day is in the heating season
    :param weekday: 1 = Monday ... 7 = Sunday
    :param fe: the forecast error per slot
    :param date_iso: the day, for error messages
    """
    h_now = hist[-1]
    h_lag = hist[0]
    tz, tzl = h_now[0], h_lag[0]
    ts = t + 1
    vals = [
        1.0 if winter else 0.0,
        weekday,
        ts,
        d.elec[i],
        d.elec[i - LAG],
        d.ghi[i],
        d.ghi[i - LAG],
        d.gas[i],
        d.gas[i - LAG],
        d.t_out[i],
        d.t_out[min(i + LAG, len(d.t_out) - 1)] + fe[i],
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
        n_steps - t,
    ]
    obs[:] = vals
    # The exogenous features (calendar, prices, weather) are validated on construction; the simulated
    # state is checked here. The lagged values were checked when they were "now", and at the start of
    # a day the whole history (warm-up) is checked.
    if t == 0 or not (_state_in_bounds(h_now) and _FC_LO <= vals[I_FORECAST] <= _FC_HI):
        check_observation(obs, f"on {date_iso} at step {ts}")
        for h in hist:
            if not _state_in_bounds(h):
                raise SimulationError(
                    f"simulated state out of its physical range before {date_iso} step {ts}: T_in of the "
                    f"passive zones {h[0]}, RH {h[1]!r}, T_send {h[2]!r}, T_sales {h[3]!r}"
                )
    return obs.copy()
