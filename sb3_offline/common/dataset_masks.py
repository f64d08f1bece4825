"""The masks of a dataset's transitions: of ``s`` and of ``s'``, from the stored ones, a user's ``action_mask_fn`` or
the next row of the same episode (what the buffer stores and the OPE estimators use)."""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

from sb3_offline.datasets.errors import DatasetError

#: a user's ``action_mask_fn``: raw observations (N, obs_dim) -> bool masks (N, n), or None
MaskFn = Callable[[np.ndarray], "np.ndarray | None"]


def _mask_array(source: str, field: str, masks: Any, n: int, n_actions: int) -> np.ndarray:
    """``masks`` as a bool (n, n_actions) array (no copy when it already is one), or a DatasetError."""
    masks = np.asarray(masks)
    if masks.shape != (n, n_actions):
        raise DatasetError(source, field, f"bool masks of shape ({n}, {n_actions})", f"shape {masks.shape}")
    return masks if masks.dtype == bool else masks.astype(bool)


def dataset_masks(
    dataset: Any, n_actions: int, action_mask_fn: MaskFn | None = None
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Masks of ``s`` and of ``s'`` (bool (N, n) each, or None) for the transitions of ``dataset``.

    Mask of ``s``: the dataset's ``action_masks``, else ``action_mask_fn(observations)``.
    Mask of ``s'``, in this order: the dataset's stored ``next_action_masks``; else
    ``action_mask_fn(next_observations)``; else the mask of the next row *of the same episode* (episode
    bounds from ``dataset.episode_bounds()``, which also splits runs stitched together), and all-True
    where the episode ends without a terminal (a time-out, a seam between stitched runs, the last row):
    that mask is unknown, so a ``UserWarning`` says how many rows are concerned. After a terminal the
    next mask is never used (``done = 1``).

    Masks from ``action_mask_fn`` must allow every logged action: the first row where they do not raises
    a :class:`DatasetError` naming its index, the action and how many rows are concerned.
    """
    source = str(getattr(dataset, "source", "<dataset>"))
    n = len(dataset)
    actions = np.asarray(dataset.actions).reshape(n)
    masks = getattr(dataset, "action_masks", None)
    if masks is not None:
        masks = _mask_array(source, "action_masks", masks, n, n_actions)
    fn_masks = None if action_mask_fn is None else action_mask_fn(np.asarray(dataset.observations))
    if fn_masks is not None:
        fn_masks = _mask_array(source, "action_mask_fn", fn_masks, n, n_actions)
        allowed = fn_masks[np.arange(n), actions]
        if not allowed.all():
            bad = np.flatnonzero(~allowed)
            i = int(bad[0])
            raise DatasetError(
                source,
                "action_mask_fn",
                "masks that allow every logged action",
                f"action {int(actions[i])} forbidden; {bad.size} of {n} rows ({100.0 * bad.size / n:.1f} %) "
                "have a logged action the function forbids",
                index=i,
            )
        if masks is None:
            masks = fn_masks
    next_masks = getattr(dataset, "next_action_masks", None)
    if next_masks is not None:
        next_masks = _mask_array(source, "next_action_masks", next_masks, n, n_actions)
    elif action_mask_fn is not None:
        next_masks = action_mask_fn(np.asarray(dataset.next_observations))
        if next_masks is not None:
            next_masks = _mask_array(source, "action_mask_fn(next_observations)", next_masks, n, n_actions)
    elif masks is not None:
        next_masks = np.ones_like(masks)
        next_masks[:-1] = masks[1:]
        last = np.asarray(dataset.episode_bounds())[:, 1] - 1  # last row of each episode
        next_masks[last] = True
        unknown = int((~np.asarray(dataset.terminals, dtype=bool)[last]).sum())
        if unknown:
            warnings.warn(
                f"{source}: {unknown} episode(s) end without a terminal (time-out, seam between stitched runs or "
                "the last row) and their next-state mask is unknown: every action counts as feasible in those "
                "targets. Store next_action_masks in the dataset or pass action_mask_fn.",
                stacklevel=3,
            )
    return masks, next_masks
