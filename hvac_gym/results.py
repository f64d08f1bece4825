"""What :func:`hvac_gym.evaluation.evaluate_year` reports: :class:`YearResult`, the year's KPIs from the episodes'
and the per-time-step action counts of the heatmaps (re-exported by :mod:`hvac_gym.evaluation`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .calendar import half_year_means
from .kpis import KPI_NAMES
from .schema import N_ACTIONS

#: time-steps of a full opening day (07:30-20:00, 15 minutes each): the heatmaps' columns
N_DAY_STEPS = 50
N_TIMESTEPS = N_DAY_STEPS
#: KPIs that are a maximum over the steps (the others add up over episodes)
PEAK_KPIS = tuple(k for k in KPI_NAMES if "peak" in k)


@dataclass
class YearResult:
    """What :func:`hvac_gym.evaluation.evaluate_year` measured.

    :param zone: ``"E"`` or ``"B"``
    :param year: the test year
    :param returns: per-episode returns, shape ``(n_episodes,)``
    :param episode_dates: ``datetime.date`` per episode
    :param mean_12m: mean episode return over the year
    :param mean_6m: mean episode return over the last six months (NaN when not covered)
    :param action_counts: ``"winter"`` / ``"summer"`` -> ``(15, 50)`` int array
    :param kpis: the year's KPIs (:data:`hvac_gym.env.KPI_NAMES`: sums, peaks as maxima) plus
        ``comfort_violation_kh`` (= ``discomfort_kh``)
    :param returns_energy: per-episode energy part of the return (``-lambda * cost``)
    :param returns_comfort: per-episode comfort part of the return (``-sum exp(p)``)
    :param episode_kpis: per-episode KPI dicts
    :param controllable: the policy against the constant policies
        (:func:`hvac_gym.evaluation.constant_policy_baselines`), or ``{}``
    :param backend: ``"rc"`` or ``"energyplus"``
    """

    zone: str
    year: int
    returns: np.ndarray
    episode_dates: list
    mean_12m: float
    mean_6m: float
    action_counts: dict = field(default_factory=dict)
    kpis: dict = field(default_factory=dict)
    returns_energy: np.ndarray = field(default_factory=lambda: np.zeros(0))
    returns_comfort: np.ndarray = field(default_factory=lambda: np.zeros(0))
    episode_kpis: list = field(default_factory=list)
    controllable: dict = field(default_factory=dict)
    backend: str = "rc"

    @property
    def mean_energy_12m(self) -> float:
        """Mean energy part of the episode return over the year."""
        return float(np.mean(self.returns_energy)) if len(self.returns_energy) else float("nan")

    @property
    def mean_comfort_12m(self) -> float:
        """Mean comfort part of the episode return over the year."""
        return float(np.mean(self.returns_comfort)) if len(self.returns_comfort) else float("nan")

    def summary(self) -> str:
        n = len(self.returns)
        text = (
            f"zone {self.zone} {self.year} ({self.backend}): 12m {self.mean_12m:.2f}  6m {self.mean_6m:.2f}  "
            f"(energy {self.mean_energy_12m:.2f}, comfort {self.mean_comfort_12m:.2f}; {n} episodes)"
        )
        c = self.controllable
        if c:
            text += f"; vs best constant {c['vs_best_12m']:+.2f}, vs worst constant {c['vs_worst_12m']:+.2f}"
        return text


def season_action_counts(winter, timesteps, actions) -> dict:
    """Counts of each action at each time-step of the day (1..50), split by season (thesis Figs 5.2-5.5):
    ``{"winter": (15, 50) int64, "summer": (15, 50) int64}``; steps outside 1..50 are not counted.

    :param winter: bool per step (N,)
    :param timesteps: the time-step of the day per step (N,), 1-based
    :param actions: the action index per step (N,)
    """
    winter = np.asarray(winter, dtype=bool).reshape(-1)
    ts = np.asarray(timesteps, dtype=np.int64).reshape(-1)
    act = np.asarray(actions, dtype=np.int64).reshape(-1)
    out = {}
    for name, sel in (("winter", winter), ("summer", ~winter)):
        c = np.zeros((N_ACTIONS, N_DAY_STEPS), dtype=np.int64)
        ok = sel & (ts >= 1) & (ts <= N_DAY_STEPS)
        np.add.at(c, (act[ok], ts[ok] - 1), 1)
        out[name] = c
    return out


def year_kpis(episode_kpis: list) -> dict:
    """The year's KPIs from per-episode ones: sums, peaks (:data:`PEAK_KPIS`) as maxima, plus
    ``comfort_violation_kh`` (= ``discomfort_kh``, the name of earlier releases)."""
    out = {}
    for k in KPI_NAMES:
        values = [e[k] for e in episode_kpis]
        out[k] = float(max(values, default=0.0)) if k in PEAK_KPIS else float(np.sum(values))
    out["comfort_violation_kh"] = out["discomfort_kh"]
    return out


def year_result(zone, year, log, steps: list, backend: str) -> YearResult:
    """The :class:`YearResult` of an :class:`~hvac_gym.evaluation.EpisodeLog` (its returns, dates and KPIs).

    ``steps``: ``(winter, time-step of the day, action requested)`` of every step, for the action counts."""
    winter, timesteps, actions = (np.asarray(column) for column in zip(*steps)) if steps else ([], [], [])
    r = np.asarray(log.returns, dtype=float)
    mean_12m, mean_6m = half_year_means(r, log.dates)
    return YearResult(
        zone=zone,
        year=year,
        returns=r,
        episode_dates=list(log.dates),
        mean_12m=mean_12m,
        mean_6m=mean_6m,
        action_counts=season_action_counts(winter, timesteps, actions),
        kpis=year_kpis(log.kpis),
        returns_energy=np.array([k["return_energy"] for k in log.kpis], dtype=float),
        returns_comfort=np.array([k["return_comfort"] for k in log.kpis], dtype=float),
        episode_kpis=list(log.kpis),
        backend=backend,
    )
