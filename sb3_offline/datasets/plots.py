"""Action-coverage heatmaps (action x time step, one panel per condition), as thesis Figs 5.2-5.5."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from sb3_offline.datasets.core import OfflineDataset


def _time_steps(ds: OfflineDataset, time_step: Any) -> np.ndarray:
    if time_step is None:  # position inside the episode, starting at 1
        bounds = ds.episode_bounds()
        return np.concatenate([np.arange(1, b - a + 1) for a, b in bounds])
    if isinstance(time_step, int | np.integer):
        return np.rint(ds.observations.reshape(len(ds), -1)[:, int(time_step)]).astype(np.int64)
    arr = np.asarray(time_step)
    if arr.shape != (len(ds),):
        raise ValueError(f"time_step must have shape ({len(ds)},), got {arr.shape}")
    return np.rint(arr).astype(np.int64)


def _conditions(ds: OfflineDataset, condition: Any) -> np.ndarray:
    if condition is None:
        return np.zeros(len(ds), dtype=np.int64)
    if callable(condition):
        return np.asarray(condition(ds.observations))
    if isinstance(condition, int | np.integer):
        return ds.observations.reshape(len(ds), -1)[:, int(condition)]
    arr = np.asarray(condition)
    if arr.shape != (len(ds),):
        raise ValueError(f"condition must have shape ({len(ds)},), got {arr.shape}")
    return arr


def action_coverage(
    ds: OfflineDataset,
    time_step: int | np.ndarray | None = None,
    condition: int | np.ndarray | Callable[[np.ndarray], np.ndarray] | None = None,
    action_dim: int = 0,
    action_bins: int = 11,
) -> tuple[dict[Any, np.ndarray], np.ndarray, np.ndarray]:
    """Counts of actions per time step, per condition value.

    :param time_step: an observation feature index holding the time step, a ``(N,)`` array, or
        None for the step index inside each episode (1-based).
    :param condition: what to split by (e.g. the season feature): a feature index, a ``(N,)`` array
        of labels, or a callable ``observations -> labels``; None = one panel.
    :param action_dim, action_bins: for Box actions, which dimension to bin and into how many bins.
    :returns: ``({label: counts (n_action_rows, n_time_steps)}, action row labels, time steps)``.
    """
    t = _time_steps(ds, time_step)
    cond = _conditions(ds, condition)
    times = np.arange(t.min(), t.max() + 1)
    if ds.is_discrete:
        start = int(ds.action_space.start)
        rows = np.arange(start, start + int(ds.action_space.n))
        a_idx = ds.actions - start
    else:
        low = float(np.min(ds.actions[:, action_dim]))
        high = float(np.max(ds.actions[:, action_dim]))
        if np.isfinite(ds.action_space.low[action_dim]) and np.isfinite(ds.action_space.high[action_dim]):
            low, high = float(ds.action_space.low[action_dim]), float(ds.action_space.high[action_dim])
        edges = np.linspace(low, high, action_bins + 1)
        rows = 0.5 * (edges[1:] + edges[:-1])
        a_idx = np.clip(np.digitize(ds.actions[:, action_dim], edges[1:-1]), 0, action_bins - 1)
    out: dict[Any, np.ndarray] = {}
    for label in np.unique(cond):
        sel = cond == label
        counts = np.zeros((len(rows), len(times)), dtype=np.int64)
        np.add.at(counts, (a_idx[sel], t[sel] - times[0]), 1)
        key = label.item() if hasattr(label, "item") else label
        out[key] = counts
    return out, rows, times


def plot_count_panels(
    panels: Mapping[Any, np.ndarray],
    row_names: Sequence[str],
    times: np.ndarray,
    normalize: str | None = "column",
    panel_names: Mapping[Any, str] | None = None,
    xlabel: str = "time step",
    ylabel: str = "action",
    title: str | None = None,
    path: str | None = None,
    cmap: str = "viridis",
    dpi: int = 120,
) -> Any:
    """Side-by-side heatmaps of count tables, one panel per key of ``panels``.

    :param panels: ``{label: counts (len(row_names), len(times))}``, e.g. from :func:`action_coverage`
    :param row_names: the y tick labels (one per row, bottom to top)
    :param times: the x values of the columns (consecutive integers)
    :param normalize: ``"column"`` (share of each row at each time step, as the thesis figures),
        ``"all"`` (share of the panel's total) or None (raw counts)
    :param panel_names: panel titles by label (default ``str(label)``)
    :param title: the figure's title (the panel's title when there is one panel and no ``panel_names``)
    :param path: where to save the figure (PNG, ``dpi``), if given
    :returns: a plain :class:`matplotlib.figure.Figure` (no pyplot state, no backend switch: it saves anywhere)
    """
    from matplotlib.figure import Figure  # plotting only: kept out of ``import sb3_offline``

    times = np.asarray(times)
    fig = Figure(figsize=(5.5 * len(panels), 4))
    axes = fig.subplots(1, len(panels), squeeze=False)
    one_untitled_panel = len(panels) == 1 and panel_names is None
    for ax, (label, counts) in zip(axes[0], panels.items(), strict=True):
        data = np.asarray(counts, dtype=np.float64)
        if data.shape != (len(row_names), len(times)):
            raise ValueError(
                f"panel {label!r}: counts must have shape ({len(row_names)}, {len(times)}) "
                f"(rows x time steps), got {data.shape}"
            )
        if normalize == "column":
            data = data / np.maximum(data.sum(axis=0, keepdims=True), 1)
        elif normalize == "all":
            data = data / max(data.sum(), 1)
        elif normalize is not None:
            raise ValueError(f"normalize must be 'column', 'all' or None, got {normalize!r}")
        im = ax.imshow(
            data,
            aspect="auto",
            origin="lower",
            cmap=cmap,
            interpolation="nearest",
            extent=(times[0] - 0.5, times[-1] + 0.5, -0.5, len(row_names) - 0.5),
        )
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        step = max(1, len(row_names) // 15)
        ax.set_yticks(np.arange(len(row_names))[::step])
        ax.set_yticklabels(list(row_names)[::step], fontsize=7 if max(map(len, row_names), default=0) > 8 else None)
        if one_untitled_panel:
            ax.set_title(title or "action coverage")
        else:
            ax.set_title(panel_names.get(label, str(label)) if panel_names else str(label))
        fig.colorbar(im, ax=ax, label={"column": "share per time step", "all": "share"}.get(normalize, "count"))
    if title and not one_untitled_panel:
        fig.suptitle(title)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=dpi)
    return fig


def plot_action_heatmap(
    ds: OfflineDataset,
    time_step: int | np.ndarray | None = None,
    condition: int | np.ndarray | Callable[[np.ndarray], np.ndarray] | None = None,
    condition_names: Mapping[Any, str] | None = None,
    action_names: Mapping[int, str] | None = None,
    normalize: str | None = "column",
    action_dim: int = 0,
    action_bins: int = 11,
    title: str | None = None,
    path: str | None = None,
    cmap: str = "viridis",
) -> Any:
    """Heatmap(s) of a dataset's actions (rows) x time step (columns), one panel per condition value.

    ``normalize``: ``"column"`` (share of each action at each time step, as the thesis figures),
    ``"all"`` (share of the panel's transitions) or None (raw counts). Saved to ``path`` when given.
    Returns a plain :class:`matplotlib.figure.Figure` (see :func:`plot_count_panels`).
    """
    panels, rows, times = action_coverage(ds, time_step, condition, action_dim, action_bins)
    if ds.is_discrete:
        names = [action_names.get(int(r), str(int(r))) if action_names else str(int(r)) for r in rows]
    else:
        names = [f"{r:.2f}" for r in rows]
    if condition is None:
        panel_names = None
    else:
        panel_names = {label: (condition_names or {}).get(label, str(label)) for label in panels}
    return plot_count_panels(
        panels,
        names,
        times,
        normalize=normalize,
        panel_names=panel_names,
        ylabel="action" if ds.is_discrete else f"action[{action_dim}]",
        title=title,
        path=path,
        cmap=cmap,
    )
