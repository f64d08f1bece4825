"""Thesis-style action heatmaps of an HVAC year (Figs. 6.x): the evaluation's per-time-step action counts drawn
with the library's panel plotter, so the two packages share one heatmap implementation."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from sb3_offline.datasets.plots import plot_count_panels

from ..env import ACTION_NAMES

if TYPE_CHECKING:  # only for the annotation
    from ..results import YearResult

__all__ = ["plot_action_heatmaps"]

#: the two panels, as the thesis draws them (winter left, summer right)
SEASONS = ("winter", "summer")


def plot_action_heatmaps(result: YearResult, path: Any = None, title: str | None = None) -> Any:
    """Heatmaps of action (rows, 0-14) x time-step of the opening day (1-50), winter | summer, in raw counts.

    :param result: an :func:`hvac_gym.evaluation.evaluate_year` result (its ``action_counts[season]`` has shape
        ``(N_ACTIONS, N_TIMESTEPS)``)
    :param path: where to save the PNG, if given
    :param title: the figure title (default: zone and year)
    :returns: a plain :class:`matplotlib.figure.Figure`
    """
    panels = {season: np.asarray(result.action_counts[season]) for season in SEASONS}
    return plot_count_panels(
        panels,
        [f"{i}: {name}" for i, name in enumerate(ACTION_NAMES)],
        np.arange(1, panels["winter"].shape[1] + 1),  # time-steps of the day, 1-based
        normalize=None,
        panel_names={season: season for season in SEASONS},
        xlabel="time-step of the day",
        title=title or f"zone {result.zone} {result.year}: actions per time-step",
        path=None if path is None else str(path),
        dpi=100,
    )
