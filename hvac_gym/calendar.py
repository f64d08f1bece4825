"""Opening calendar of the supermarket and the heating season of each climate zone.

Opening hours: every day 08:00-20:00 (local standard time), except

* closed on 1 January, Easter Sunday, 25 and 26 December (the few closing days of an Italian
  supermarket; 2016 then has 362 opening days),
* early closing at 19:00 on 24 and 31 December.

An episode starts 30 minutes before opening (07:30) and ends at closing: 50 steps of 15 minutes
(46 on early-closing days). With this calendar the 2016 year has 360 x 50 + 2 x 46 = 18,092
transitions, exactly the thesis's dataset size (section 5.2.3).

Season: "winter" is the legal heating season of DPR 412/93 (zone E 15 Oct - 15 Apr, zone B
1 Dec - 31 Mar), "summer" the rest of the year.
"""

from __future__ import annotations

import datetime as dt
import functools

import numpy as np
from dateutil.easter import easter

from .climate import SITES

OPEN_HOUR = 8.0  # h
CLOSE_HOUR = 20.0  # h
EARLY_CLOSE_HOUR = 19.0  # h, 24 and 31 December
START_BEFORE_OPEN = 0.5  # h, episodes start 30 minutes before opening (thesis section 5.2)
STEP_HOURS = 0.25  # h, 15-minute control step
OFF_WINDOW_STEPS = 2  # steps: "turn off" is allowed in the 30 minutes after start / before closing


def day_dates(year: int) -> tuple[dt.date, ...]:
    d0 = dt.date(year, 1, 1)
    n = (dt.date(year + 1, 1, 1) - d0).days
    return tuple(d0 + dt.timedelta(days=i) for i in range(n))


@functools.lru_cache(maxsize=8)
def italian_holidays(year: int) -> frozenset:
    """National public holidays (used for the F3 electricity band)."""
    e = easter(year)
    fixed = [(1, 1), (1, 6), (4, 25), (5, 1), (6, 2), (8, 15), (11, 1), (12, 8), (12, 25), (12, 26)]
    days = {dt.date(year, m, d) for m, d in fixed}
    days.add(e)
    days.add(e + dt.timedelta(days=1))
    return frozenset(days)


def closing_days(year: int) -> frozenset:
    e = easter(year)
    return frozenset({dt.date(year, 1, 1), e, dt.date(year, 12, 25), dt.date(year, 12, 26)})


def closing_hour(date: dt.date) -> float:
    if (date.month, date.day) in ((12, 24), (12, 31)):
        return EARLY_CLOSE_HOUR
    return CLOSE_HOUR


def episode_steps(date: dt.date) -> int:
    return int(round((closing_hour(date) - OPEN_HOUR + START_BEFORE_OPEN) / STEP_HOURS))


@functools.lru_cache(maxsize=8)
def opening_days(year: int) -> tuple[int, ...]:
    """Day-of-year indices (0-based) of the opening days of ``year``."""
    closed = closing_days(year)
    return tuple(i for i, d in enumerate(day_dates(year)) if d not in closed)


def is_winter(zone: str, date: dt.date) -> bool:
    (m0, d0), (m1, d1) = SITES[zone].heating_season
    md = (date.month, date.day)
    # seasons wrap around the new year: winter if on/after the start or on/before the end
    return md >= (m0, d0) or md <= (m1, d1)


def parse_date(value, year: int, what: str) -> dt.date:
    """A date of ``year`` from a ``date`` / ``datetime``, an ISO string or a day-of-year int (0 = 1 January).

    :param value: the date
    :param year: the simulated year it must lie in
    :param what: the argument's name, for messages
    """
    if isinstance(value, dt.datetime):
        value = value.date()
    if isinstance(value, dt.date):
        d = value
    elif isinstance(value, str):
        try:
            d = dt.date.fromisoformat(value)
        except ValueError as exc:
            raise ValueError(f"{what} must be an ISO date 'YYYY-MM-DD', got {value!r}") from exc
    elif isinstance(value, int | np.integer) and not isinstance(value, bool):
        d = dt.date(year, 1, 1) + dt.timedelta(days=int(value))
    else:
        raise TypeError(f"{what} must be a date, an ISO string or a day-of-year int, got {type(value).__name__}")
    if d.year != year:
        raise ValueError(f"{what} {d.isoformat()} is outside the simulated year {year}")
    return d


def period_days(year: int, start_date=None, end_date=None) -> tuple[int, ...]:
    """Day-of-year indices (0-based) of the opening days of ``year`` between ``start_date`` and ``end_date``
    (inclusive; default: the whole year): the episodes of an env of that period.

    :param year: the simulated year
    :param start_date: first day (see :func:`parse_date`), ``None`` for 1 January
    :param end_date: last day, ``None`` for 31 December
    """
    d0 = parse_date(start_date, year, "start_date") if start_date is not None else dt.date(year, 1, 1)
    d1 = parse_date(end_date, year, "end_date") if end_date is not None else dt.date(year, 12, 31)
    if d1 < d0:
        raise ValueError(f"end_date {d1} is before start_date {d0}")
    lo, hi = (d0 - dt.date(year, 1, 1)).days, (d1 - dt.date(year, 1, 1)).days
    days = tuple(d for d in opening_days(year) if lo <= d <= hi)
    if not days:
        raise ValueError(f"no opening day between {d0} and {d1}")
    return days


def half_year_means(returns, dates) -> tuple[float, float]:
    """(mean over all episodes, mean over the episodes from 1 July on): the thesis's 12m / 6m returns (NaN
    where there is no such episode).

    :param returns: one return per episode
    :param dates: the date of each episode
    """
    r = np.asarray(returns, dtype=float)
    second = np.array([d.month >= 7 for d in dates], dtype=bool)
    return (float(r.mean()) if len(r) else float("nan")), (float(r[second].mean()) if second.any() else float("nan"))
