"""Pickle-free files of a trained :class:`~hvac_gym.controllers.FQIController`.

The file is a `skops <https://skops.readthedocs.io>`_ archive (``.skops``, a zip of JSON and ``.npy``
entries: loading it runs no code from the file) of one dict::

    {"format": "sb3-offline FQIController", "version": 1,
     "params":      the constructor's arguments (gamma, n_estimators, ..., seed, n_jobs),
     "counters":    episodes, season_episodes [summer, winter], episode_winter, default_q,
     "rng":         the exploration / tree-seed generator (numpy Generator, its exact state),
     "model":       None, or per action an ExtraTreesRegressor or None,
     "value_model": None, or the V(s) ExtraTreesRegressor,
     "transitions": obs (N, OBS_DIM) float32, act (N,) int64, rew (N,) float64, next_obs (N, OBS_DIM)
                    float32, done (N,) bool, next_mask (N, 15) bool}

so a loaded agent acts, explores and refits exactly as the saved one would have.

skops trusts scikit-learn's estimators but not ``sklearn.tree._tree.Tree``: its node arrays are indexed
without bounds checks, so a crafted file could make ``predict`` read out of bounds. :func:`read_fqi` trusts
that one type and then checks every tree's nodes itself (children, features and value shapes in range)
before the state is used; any other type in the file is refused. ``FQIController.save`` / ``.load`` are the
front door; the agent turns itself into this dict and back (``FQIController.state`` / ``from_state``), so the
attributes it names live in one class and this module knows only the file.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.ensemble import ExtraTreesRegressor

from .env import N_ACTIONS, OBS_DIM

#: the ``format`` entry of an FQI agent file
FQI_FORMAT = "sb3-offline FQIController"
#: version of the layout above (bump when it changes; older versions are refused, not guessed at)
FQI_FORMAT_VERSION = 1
#: the only type outside skops's defaults that an FQI file may hold (checked node by node after loading)
TRUSTED_TYPES = ["sklearn.tree._tree.Tree"]
#: the constructor arguments stored under ``params``
PARAMS = (
    "gamma",
    "n_estimators",
    "min_samples_leaf",
    "n_iterations",
    "refit_every",
    "warm_iterations",
    "epsilon",
    "epsilon_start",
    "epsilon_decay_episodes",
    "max_samples",
    "advantage",
    "season_epsilon",
    "seed",
    "n_jobs",
)


class FQIFileError(ValueError):
    """An FQI agent file that cannot be loaded; the message names the file and what is wrong."""

    def __init__(self, path: str | os.PathLike[str], problem: str) -> None:
        super().__init__(f"FQI agent file {os.fspath(path)}: {problem}")
        self.path = Path(path)


def save_fqi(state: dict[str, Any], path: str | os.PathLike[str]) -> None:
    """Write an agent's ``state`` (``FQIController.state()``, the dict of the module docstring) to ``path`` (a
    skops archive; not atomic by itself: callers write to a temporary)."""
    import skops.io as sio  # a heavy import (~5 s: it indexes scikit-learn's types), only when a file is written

    sio.dump(state, os.fspath(path))


def check_ensemble(path: Path, where: str, ensemble: Any) -> None:
    """Raise :class:`FQIFileError` unless ``ensemble`` is a fitted ExtraTreesRegressor on OBS_DIM features whose
    trees' node arrays are all in range (what ``Tree.predict`` indexes without checks)."""
    if not isinstance(ensemble, ExtraTreesRegressor):
        raise FQIFileError(path, f"{where} is a {type(ensemble).__name__}, expected an ExtraTreesRegressor")
    estimators = getattr(ensemble, "estimators_", None)
    if not estimators:
        raise FQIFileError(path, f"{where} has no fitted trees")
    for i, est in enumerate(estimators):
        tree = getattr(est, "tree_", None)
        name = f"{where}.estimators_[{i}]"
        if tree is None:
            raise FQIFileError(path, f"{name} has no tree")
        n = int(tree.node_count)
        if tree.n_features != OBS_DIM or getattr(est, "n_features_in_", OBS_DIM) != OBS_DIM:
            raise FQIFileError(path, f"{name} is fitted on {tree.n_features} features, expected {OBS_DIM}")
        left, right, feature = tree.children_left, tree.children_right, tree.feature
        if n < 1 or not (len(left) == len(right) == len(feature) == n) or tree.value.shape[0] != n:
            raise FQIFileError(path, f"{name} has node arrays of inconsistent lengths (node_count {n})")
        leaf = left == -1
        if not np.array_equal(leaf, right == -1):
            raise FQIFileError(path, f"{name} has a node with one child")
        inner = ~leaf
        # a split node's children come after it (scikit-learn builds trees depth first): no cycles
        nodes = np.arange(n)
        for child in (left, right):
            bad = inner & ((child <= nodes) | (child >= n))
            if bad.any():
                node = int(np.flatnonzero(bad)[0])
                raise FQIFileError(path, f"{name} node {node} has child {int(child[node])}, outside ({node}, {n})")
        bad = inner & ((feature < 0) | (feature >= OBS_DIM))
        if bad.any():
            node = int(np.flatnonzero(bad)[0])
            raise FQIFileError(path, f"{name} node {node} splits on feature {int(feature[node])} of {OBS_DIM}")


def _array(path: Path, table: dict, key: str, dtype: Any, shape: tuple[int | None, ...]) -> np.ndarray:
    """``table[key]`` as an array of ``dtype`` and ``shape`` (None: any length, the same for all keys)."""
    if key not in table:
        raise FQIFileError(path, f"transitions has no {key!r}")
    arr = np.asarray(table[key])
    if arr.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, arr.shape)):
        raise FQIFileError(path, f"transitions[{key!r}] has shape {arr.shape}, expected {shape} (None: N)")
    if arr.dtype != np.dtype(dtype):
        raise FQIFileError(path, f"transitions[{key!r}] has dtype {arr.dtype}, expected {np.dtype(dtype)}")
    return arr


def read_fqi(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The state written by :func:`save_fqi` at ``path``, checked field by field (see the module docstring;
    ``transitions`` as arrays); :class:`FQIFileError` when the file is not one. ``FQIController.load`` builds
    the agent from it."""
    import skops.io as sio  # a heavy import (~5 s: it indexes scikit-learn's types), only when a file is read
    from skops.io.exceptions import UntrustedTypesFoundException

    path = Path(path)
    try:
        state = sio.load(os.fspath(path), trusted=TRUSTED_TYPES)
    except FileNotFoundError:
        raise
    except UntrustedTypesFoundException as exc:
        raise FQIFileError(path, f"holds types an FQI agent does not have ({exc})") from exc
    except Exception as exc:  # noqa: BLE001 - torn zip, bad JSON, ...: say which file
        raise FQIFileError(path, f"is not a readable skops archive ({type(exc).__name__}: {exc})") from exc
    if not isinstance(state, dict) or state.get("format") != FQI_FORMAT:
        got = state.get("format") if isinstance(state, dict) else type(state).__name__
        raise FQIFileError(path, f"format is {got!r}, expected {FQI_FORMAT!r}")
    if state.get("version") != FQI_FORMAT_VERSION:
        raise FQIFileError(path, f"version is {state.get('version')!r}, this code reads {FQI_FORMAT_VERSION}")
    missing = [k for k in ("params", "counters", "rng", "model", "value_model", "transitions") if k not in state]
    if missing:
        raise FQIFileError(path, f"has no {', '.join(missing)}")
    params = state["params"]
    if not isinstance(params, dict) or set(params) != set(PARAMS):
        raise FQIFileError(path, f"params has keys {sorted(params) if isinstance(params, dict) else params!r}")
    model, value_model = state["model"], state["value_model"]
    if model is not None:
        if not isinstance(model, list) or len(model) != N_ACTIONS:
            raise FQIFileError(path, f"model must be None or a list of {N_ACTIONS} ensembles/None")
        for a, m in enumerate(model):
            if m is not None:
                check_ensemble(path, f"model[{a}]", m)
    if value_model is not None:
        check_ensemble(path, "value_model", value_model)
    if not isinstance(state["rng"], np.random.Generator):
        raise FQIFileError(path, f"rng is a {type(state['rng']).__name__}, expected a numpy Generator")
    table = state["transitions"]
    if not isinstance(table, dict):
        raise FQIFileError(path, "transitions is not a table")
    obs = _array(path, table, "obs", np.float32, (None, OBS_DIM))
    n = len(obs)
    transitions = {
        "obs": obs,
        "act": _array(path, table, "act", np.int64, (n,)),
        "rew": _array(path, table, "rew", np.float64, (n,)),
        "next_obs": _array(path, table, "next_obs", np.float32, (n, OBS_DIM)),
        "done": _array(path, table, "done", bool, (n,)),
        "next_mask": _array(path, table, "next_mask", bool, (n, N_ACTIONS)),
    }
    if n and (transitions["act"].min() < 0 or transitions["act"].max() >= N_ACTIONS):
        raise FQIFileError(path, f"transitions['act'] holds actions outside 0..{N_ACTIONS - 1}")
    try:
        counters = state["counters"]
        winter = counters["episode_winter"]
        state["counters"] = {
            "episodes": int(counters["episodes"]),
            "season_episodes": [int(x) for x in counters["season_episodes"]],
            "episode_winter": None if winter is None else bool(winter),
            "default_q": float(counters["default_q"]),
        }
    except (KeyError, TypeError, ValueError) as exc:
        raise FQIFileError(path, f"counters are malformed ({type(exc).__name__}: {exc})") from exc
    if len(state["counters"]["season_episodes"]) != 2:
        raise FQIFileError(path, "counters['season_episodes'] must be [summer, winter]")
    state["transitions"] = transitions
    return state
