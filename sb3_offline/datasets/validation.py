"""Validation and coercion of dataset fields: the coercion of each constructor argument of
:class:`~.core.OfflineDataset` to its canonical dtype and shape, the inference of its spaces from the data, and the
check of the arrays against spaces. Every function takes arrays and spaces (never the dataset), and raises
:class:`~.errors.DatasetError`.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_offline.datasets.errors import DatasetError

#: ``n_actions`` inferred as ``actions.max() + 1`` is trusted up to this many actions ...
MAX_FREE_N_ACTIONS = 64
#: ... and beyond it only when at least 1/this of the inferred actions occur in the data
#: (a single corrupt action of 1e6 would otherwise build a model with a million outputs)
UNSEEN_ACTIONS_FACTOR = 4

# --------------------------------------------------------------------------------------------
# Spaces <-> JSON (never pickles)
# --------------------------------------------------------------------------------------------


def _first_bad(mask: np.ndarray) -> int | tuple:
    """Index (int for 1-D, tuple otherwise) of the first True entry of ``mask``."""
    idx = np.argwhere(mask)[0]
    return int(idx[0]) if idx.size == 1 else tuple(int(i) for i in idx)


def _as_numeric(source: str, field: str, value: Any) -> np.ndarray:
    try:
        arr = np.asarray(value)
    except Exception as exc:  # noqa: BLE001
        raise DatasetError(source, field, "an array", f"{type(value).__name__} ({exc})") from exc
    if arr.dtype.kind not in "biuf":
        raise DatasetError(source, field, "a numeric or boolean array", f"dtype {arr.dtype}")
    return arr


def _f32(arr: np.ndarray) -> np.ndarray:
    """Contiguous float32 copy; values beyond float32 range become inf (caught by the finite check)."""
    with np.errstate(over="ignore", invalid="ignore"):
        return np.ascontiguousarray(arr, dtype=np.float32)


#: rows per chunk of the finite check: its boolean temporaries stay small next to millions of rows
_FINITE_CHUNK_ROWS = 65_536


def _check_finite(source: str, field: str, arr: np.ndarray) -> None:
    if arr.dtype.kind == "f":
        for start in range(0, max(len(arr), 1) if arr.ndim else 1, _FINITE_CHUNK_ROWS):
            part = arr[start : start + _FINITE_CHUNK_ROWS] if arr.ndim else arr
            bad = ~np.isfinite(part)
            if bad.any():
                i = _first_bad(bad)
                # a 0-d array's index is () (no row to offset)
                i = (i + start) if isinstance(i, int) else (i[0] + start, *i[1:]) if i else i
                raise DatasetError(source, field, "finite values", f"{arr[i].item()!r}", index=i)


def _zero_one(source: str, field: str, arr: np.ndarray) -> np.ndarray:
    """``arr`` as a contiguous bool array: bool values as they are, 0/1 values converted; anything else raises."""
    if arr.dtype.kind != "b":
        bad = ~((arr == 0) | (arr == 1))
        if bad.any():
            i = _first_bad(bad)
            raise DatasetError(source, field, "boolean values (bool, or 0/1)", f"{arr[i]!r}", index=i)
        arr = arr != 0
    return np.ascontiguousarray(arr, dtype=bool)


def coerce_flags(source: str, field: str, value: Any, n: int) -> np.ndarray:
    """Bool ``(n,)`` flags (``(n, 1)`` accepted) from bool or 0/1 values."""
    arr = _as_numeric(source, field, value)
    if arr.ndim == 2 and arr.shape[1] == 1:
        arr = arr[:, 0]
    if arr.shape != (n,):
        raise DatasetError(source, field, f"shape ({n},)", f"shape {arr.shape}")
    return _zero_one(source, field, arr)


def _to_masks(source: str, field: str, value: Any, n: int) -> np.ndarray:
    """Bool ``(n, n_actions)`` masks from bool or 0/1 values."""
    masks = _as_numeric(source, field, value)
    if masks.ndim != 2 or masks.shape[0] != n or masks.shape[1] == 0:
        raise DatasetError(source, field, f"shape ({n}, n_actions)", f"shape {masks.shape}")
    return _zero_one(source, field, masks)


def coerce_metadata(source: str, metadata: Any) -> dict:
    if metadata is None:
        return {}
    if not isinstance(metadata, Mapping):
        raise DatasetError(source, "metadata", "a dict", type(metadata).__name__)
    try:
        return json.loads(json.dumps(dict(metadata), allow_nan=False))
    except (TypeError, ValueError) as exc:
        raise DatasetError(source, "metadata", "a JSON-serialisable dict", str(exc)) from exc


# --------------------------------------------------------------------------------------------
# The fields of an OfflineDataset, in the order its constructor checks them
# --------------------------------------------------------------------------------------------
def coerce_observations(source: str, observations: Any, next_observations: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(observations, next_observations)`` as finite float32 ``(N, *obs_shape)`` arrays, N >= 1.

    :param source: file or object name used in messages
    :param observations: ``s`` of each transition
    :param next_observations: ``s'`` of each transition (the same shape)
    """
    obs = _as_numeric(source, "observations", observations)
    if obs.ndim < 2:
        raise DatasetError(source, "observations", "an array of shape (N, *obs_shape)", f"shape {obs.shape}")
    if obs.shape[0] == 0:
        raise DatasetError(source, "observations", "at least one transition", "0 transitions")
    if obs[0].size == 0:
        raise DatasetError(source, "observations", "at least one feature per observation", f"shape {obs.shape}")
    obs = _f32(obs)
    _check_finite(source, "observations", obs)
    nobs = _as_numeric(source, "next_observations", next_observations)
    if nobs.shape != obs.shape:
        raise DatasetError(source, "next_observations", f"shape {obs.shape}", f"shape {nobs.shape}")
    nobs = _f32(nobs)
    _check_finite(source, "next_observations", nobs)
    return obs, nobs


def coerce_rewards(source: str, rewards: Any, n: int) -> np.ndarray:
    """Finite float32 rewards ``(n,)`` (``(n, 1)`` accepted).

    :param source: file or object name used in messages
    :param rewards: one reward per transition
    :param n: the number of transitions
    """
    rew = _as_numeric(source, "rewards", rewards)
    if rew.ndim == 2 and rew.shape[1] == 1:
        rew = rew[:, 0]
    if rew.shape != (n,):
        raise DatasetError(source, "rewards", f"shape ({n},)", f"shape {rew.shape}")
    rew = _f32(rew)
    _check_finite(source, "rewards", rew)
    return rew


def coerce_masks(
    source: str, action_masks: Any, next_action_masks: Any, n: int
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """``(action_masks, next_action_masks)`` as bool ``(n, n_actions)`` arrays of one width (each may be None).

    :param source: file or object name used in messages
    :param action_masks: the masks of ``s``, or None
    :param next_action_masks: the masks of ``s'``, or None
    :param n: the number of transitions
    """
    masks = None if action_masks is None else _to_masks(source, "action_masks", action_masks, n)
    next_masks = None if next_action_masks is None else _to_masks(source, "next_action_masks", next_action_masks, n)
    if next_masks is not None and masks is not None and next_masks.shape != masks.shape:
        raise DatasetError(source, "next_action_masks", f"shape {masks.shape} (as action_masks)", f"{next_masks.shape}")
    return masks, next_masks


def coerce_actions(source: str, actions: Any, action_space: spaces.Space | None, n: int, masked: bool) -> np.ndarray:
    """Discrete actions as int64 ``(n,)``, continuous ones as finite float32 ``(n, act_dim)``.

    The actions are discrete for a ``Discrete`` ``action_space``, or without one for integer actions or masks.

    :param source: file or object name used in messages
    :param actions: one action per transition
    :param action_space: the given space (a ``Discrete`` with start 0 or a ``Box``), or None
    :param n: the number of transitions
    :param masked: the dataset has action masks (so its actions are discrete)
    """
    act = _as_numeric(source, "actions", actions)
    discrete = isinstance(action_space, spaces.Discrete) or (
        action_space is None and (act.dtype.kind in "biu" or masked)
    )
    if action_space is not None and not isinstance(action_space, spaces.Discrete | spaces.Box):
        raise DatasetError(source, "action_space", "a Discrete or Box space", repr(action_space))
    if isinstance(action_space, spaces.Discrete) and int(action_space.start) != 0:
        raise DatasetError(
            source,
            "action_space",
            "a Discrete space with start=0 (shift the actions by -start and use Discrete(n))",
            f"Discrete({int(action_space.n)}, start={int(action_space.start)})",
        )
    if not discrete:
        if act.ndim == 1:
            act = act[:, None]
        if act.ndim != 2 or act.shape[0] != n:
            raise DatasetError(source, "actions", f"shape ({n}, act_dim)", f"shape {act.shape}")
        act = _f32(act)
        _check_finite(source, "actions", act)
        return act
    if act.ndim == 2 and act.shape[1] == 1:
        act = act[:, 0]
    if act.shape != (n,):
        raise DatasetError(source, "actions", f"shape ({n},) of discrete actions", f"shape {act.shape}")
    if act.dtype.kind == "f":
        _check_finite(source, "actions", act)
        bad = act != np.round(act)
        if bad.any():
            i = _first_bad(bad)
            raise DatasetError(source, "actions", "integer-valued discrete actions", f"{act[i]!r}", index=i)
        big = np.abs(act) > 2**53  # beyond it float64 no longer holds every integer
        if big.any():
            i = _first_bad(big)
            raise DatasetError(source, "actions", "a valid discrete action", f"{act[i]!r}", index=i)
    return np.ascontiguousarray(act, dtype=np.int64)


def coerce_infos(source: str, infos: Mapping[str, Any] | None, n: int) -> dict[str, np.ndarray] | None:
    """``infos`` as a dict of finite ``(n, ...)`` arrays (None stays None).

    :param source: file or object name used in messages
    :param infos: ``{name: one value per transition}`` or None
    :param n: the number of transitions
    """
    if infos is None:
        return None
    if not isinstance(infos, Mapping):
        raise DatasetError(source, "infos", "a dict of arrays", type(infos).__name__)
    out = {}
    for key, val in infos.items():
        arr = _as_numeric(source, f"infos/{key}", val)
        if arr.ndim == 0 or arr.shape[0] != n:
            raise DatasetError(source, f"infos/{key}", f"length {n}", f"shape {arr.shape}")
        _check_finite(source, f"infos/{key}", arr)
        out[str(key)] = np.ascontiguousarray(arr)
    return out


# --------------------------------------------------------------------------------------------
# Spaces inferred from the data
# --------------------------------------------------------------------------------------------
def infer_observation_space(observations: np.ndarray, next_observations: np.ndarray) -> spaces.Box:
    """The float32 Box spanning both arrays (min/max of each, then of the two: no concatenated copy).

    :param observations: ``s`` (N, *obs_shape)
    :param next_observations: ``s'`` (N, *obs_shape)
    """
    low = np.minimum(observations.min(axis=0), next_observations.min(axis=0))
    high = np.maximum(observations.max(axis=0), next_observations.max(axis=0))
    return spaces.Box(low=low, high=high, shape=low.shape, dtype=np.float32)


def _infer_n_actions(
    source: str,
    actions: np.ndarray,
    metadata: Mapping[str, Any],
    action_masks: np.ndarray | None,
    next_action_masks: np.ndarray | None,
) -> int:
    """The number of discrete actions: the mask width, ``metadata["n_actions"]``, else ``max + 1`` (refused when it
    looks like one corrupt action, see :data:`MAX_FREE_N_ACTIONS`)."""
    if action_masks is not None:
        return action_masks.shape[1]
    if next_action_masks is not None:
        return next_action_masks.shape[1]
    if "n_actions" in metadata:
        try:
            return int(metadata["n_actions"])
        except (TypeError, ValueError) as exc:
            raise DatasetError(source, "metadata/n_actions", "an integer", repr(metadata["n_actions"])) from exc
    n = int(actions.max()) + 1
    n_seen = int(np.unique(actions).size)
    if n > MAX_FREE_N_ACTIONS and n > UNSEEN_ACTIONS_FACTOR * n_seen:
        raise DatasetError(
            source,
            "actions",
            f"an action_space (or metadata['n_actions'] / action_masks): inferring n_actions = "
            f"max + 1 = {n} from {n_seen} distinct actions looks like a corrupt action",
            f"action {n - 1} (the largest)",
            index=int(np.argmax(actions)),
        )
    return n


def infer_action_space(
    source: str,
    actions: np.ndarray,
    metadata: Mapping[str, Any],
    action_masks: np.ndarray | None = None,
    next_action_masks: np.ndarray | None = None,
) -> spaces.Space:
    """``Discrete(n)`` for int64 actions (``n``: see :func:`_infer_n_actions`); for float32 ones a Box with the
    bounds of ``metadata["action_low"/"action_high"]``, else ``[-1, 1]`` when every action lies inside, else the
    per-dimension min/max.

    :param source: file or object name used in messages
    :param actions: coerced actions (see :func:`coerce_actions`)
    :param metadata: the dataset's metadata
    :param action_masks: bool (N, n) or None
    :param next_action_masks: bool (N, n) or None
    """
    if actions.dtype == np.int64:
        n = _infer_n_actions(source, actions, metadata, action_masks, next_action_masks)
        amin = int(actions.min())
        if amin < 0:
            raise DatasetError(
                source, "actions", "non-negative discrete actions", str(amin), index=int(np.argmin(actions))
            )
        if n <= 0:
            raise DatasetError(source, "metadata/n_actions", "a positive integer", str(n))
        return spaces.Discrete(n)
    dim = actions.shape[1]
    if "action_low" in metadata and "action_high" in metadata:
        try:
            low = np.broadcast_to(np.asarray(metadata["action_low"], dtype=np.float32), (dim,))
            high = np.broadcast_to(np.asarray(metadata["action_high"], dtype=np.float32), (dim,))
            return spaces.Box(low=low.copy(), high=high.copy(), dtype=np.float32)
        except (TypeError, ValueError) as exc:
            raise DatasetError(
                source, "metadata/action_low", f"bounds of shape ({dim},)", f"{metadata['action_low']!r:.100}"
            ) from exc
    if np.all(np.abs(actions) <= 1.0):
        return spaces.Box(low=-1.0, high=1.0, shape=(dim,), dtype=np.float32)
    return spaces.Box(low=actions.min(axis=0), high=actions.max(axis=0), dtype=np.float32)


# --------------------------------------------------------------------------------------------
# The data against its spaces
# --------------------------------------------------------------------------------------------
def check_fits_spaces(
    source: str,
    observations: np.ndarray,
    next_observations: np.ndarray,
    actions: np.ndarray,
    terminals: np.ndarray,
    action_masks: np.ndarray | None,
    next_action_masks: np.ndarray | None,
    observation_space: spaces.Space,
    action_space: spaces.Space,
    check_observation_bounds: bool = False,
) -> None:
    """Raise :class:`DatasetError` on the first place where coerced arrays (as ``coerce_*`` left them) leave the
    given spaces.

    Checks: the observation shape (and bounds when ``check_observation_bounds``), actions inside the action space,
    masks of its width that allow every logged action and one action in every non-terminal next state, no masks
    for a Box.

    :param source: file or object name used in messages
    :param observation_space: a Box
    :param action_space: a Discrete or a Box
    :param check_observation_bounds: also check that every observation lies inside the Box
    """
    _check_observations_fit(source, observation_space, observations, next_observations, check_observation_bounds)
    if isinstance(action_space, spaces.Discrete):
        _check_discrete_actions_fit(source, action_space, actions, terminals, action_masks, next_action_masks)
    elif isinstance(action_space, spaces.Box):
        _check_box_actions_fit(source, action_space, actions)
        for name, masks in (("action_masks", action_masks), ("next_action_masks", next_action_masks)):
            if masks is not None:
                raise DatasetError(source, name, "no masks for a continuous action space", "masks")
    else:
        raise DatasetError(source, "action_space", "a Discrete or Box space", repr(action_space))


def _check_observations_fit(
    source: str, space: spaces.Space, observations: np.ndarray, next_observations: np.ndarray, bounds: bool
) -> None:
    if not isinstance(space, spaces.Box):
        raise DatasetError(source, "observation_space", "a Box space", repr(space))
    if tuple(space.shape) != tuple(observations.shape[1:]):
        raise DatasetError(
            source,
            "observations",
            f"observation shape {tuple(space.shape)} (the space)",
            f"{tuple(observations.shape[1:])}",
        )
    if bounds:
        for field, arr in (("observations", observations), ("next_observations", next_observations)):
            bad = (arr < space.low) | (arr > space.high)
            if bad.any():
                i = _first_bad(bad)
                raise DatasetError(source, field, f"values inside {space}", f"{arr[i]!r}", index=i)


def _check_mask_width(source: str, field: str, masks: np.ndarray, n_actions: int) -> None:
    if masks.shape[1] != n_actions:
        raise DatasetError(source, field, f"width {n_actions} (the action space)", f"width {masks.shape[1]}")


def _check_discrete_actions_fit(
    source: str,
    space: spaces.Discrete,
    actions: np.ndarray,
    terminals: np.ndarray,
    action_masks: np.ndarray | None,
    next_action_masks: np.ndarray | None,
) -> None:
    if actions.dtype != np.int64 or actions.ndim != 1:
        raise DatasetError(
            source,
            "actions",
            f"integer actions of shape (N,) for {space}",
            f"dtype {actions.dtype}, shape {actions.shape}",
        )
    lo, hi = int(space.start), int(space.start) + int(space.n)
    bad = (actions < lo) | (actions >= hi)
    if bad.any():
        i = _first_bad(bad)
        raise DatasetError(source, "actions", f"actions in [{lo}, {hi})", str(int(actions[i])), index=i)
    if next_action_masks is not None:
        _check_mask_width(source, "next_action_masks", next_action_masks, int(space.n))
        # a bootstrapped next state needs an allowed action (the target maximises over them)
        empty = ~next_action_masks.any(axis=1) & ~terminals
        if empty.any():
            raise DatasetError(
                source,
                "next_action_masks",
                "at least one allowed action in every non-terminal next state",
                "an all-False mask",
                index=_first_bad(empty),
            )
    if action_masks is not None:
        _check_mask_width(source, "action_masks", action_masks, int(space.n))
        allowed = action_masks[np.arange(len(actions)), actions - lo]
        if not allowed.all():
            i = _first_bad(~allowed)
            raise DatasetError(
                source,
                "action_masks",
                "the logged action to be allowed by its mask",
                f"action {int(actions[i])} masked out",
                index=i,
            )


def _check_box_actions_fit(source: str, space: spaces.Box, actions: np.ndarray) -> None:
    if actions.dtype != np.float32 or actions.shape[1:] != tuple(space.shape):
        raise DatasetError(
            source,
            "actions",
            f"float actions of shape (N, {space.shape}) for the Box",
            f"dtype {actions.dtype}, shape {actions.shape}",
        )
    bad = (actions < space.low.astype(np.float32)) | (actions > space.high.astype(np.float32))
    if bad.any():
        i = _first_bad(bad)
        raise DatasetError(source, "actions", f"actions within [{space.low}, {space.high}]", f"{actions[i]!r}", index=i)


# --------------------------------------------------------------------------------------------
# Feature scales
# --------------------------------------------------------------------------------------------
#: a feature whose standard deviation exceeds this is reported: no observation of the shipped envs
#: (HVACSupermarket-v0, LunarLander-v3) comes near it, and beyond it float32 squares of normalised
#: differences lose all precision (one corrupt 1e30 value makes the std ~1e29)
EXTREME_STD = 1e6


def _feature_name(metadata: Mapping[str, Any], n_features: int, j: int) -> str:
    names = metadata.get("observation_names")
    if isinstance(names, list) and len(names) == n_features and isinstance(names[j], str):
        return f"observation feature {j} ('{names[j]}')"
    return f"observation feature {j}"


def warn_feature_scales(source: str, observations: np.ndarray, metadata: Mapping[str, Any]) -> None:
    """Warn about observation features that normalisation cannot handle: constant ones (std 0, divided by the
    normalisation epsilon only) and ones with an extreme spread (std > :data:`EXTREME_STD`). Called by the
    dataset's constructor: the warnings point at its caller (``stacklevel=3``).

    :param observations: coerced observations (N, *obs_shape)
    :param metadata: the dataset's metadata (its ``observation_names`` name the features)
    """
    n = len(observations)
    if n < 2:
        return
    flat = observations.reshape(n, -1)
    std = flat.std(axis=0, dtype=np.float64)
    constant = np.flatnonzero(std == 0.0)
    if constant.size:
        names = ", ".join(f"{_feature_name(metadata, flat.shape[1], int(j))} = {float(flat[0, j])!r}" for j in constant)
        warnings.warn(
            f"{source}: {constant.size} constant observation feature(s) (std 0 over {n} rows; "
            f"they carry no information and normalisation leaves them unscaled): {names}",
            UserWarning,
            stacklevel=3,
        )
    for j in np.flatnonzero(~(std <= EXTREME_STD)):
        i = int(np.argmax(np.abs(flat[:, j] - np.median(flat[:, j]))))
        warnings.warn(
            f"{source}: {_feature_name(metadata, flat.shape[1], int(j))} has an extreme std {float(std[j]):.3g} "
            f"(> {EXTREME_STD:g}); most extreme value {float(flat[i, j])!r} at index {i} (corrupt data?)",
            UserWarning,
            stacklevel=3,
        )
