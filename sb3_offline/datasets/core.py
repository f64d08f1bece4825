"""The offline dataset object (validation and coercion: :mod:`.validation`; space JSON: :mod:`.space_json`).

A dataset is a flat table of ``N`` transitions in the D4RL layout:

=====================  ==========================  =========================================
field                  shape                       dtype
=====================  ==========================  =========================================
``observations``       ``(N, *obs_shape)``         float32
``actions``            ``(N,)`` / ``(N, act_dim)``  int64 (Discrete) / float32 (Box)
``rewards``            ``(N,)``                    float32
``next_observations``  ``(N, *obs_shape)``         float32
``terminals``          ``(N,)``                    bool (true MDP termination, no bootstrap)
``timeouts``           ``(N,)``                    bool (truncation, e.g. a time limit)
``action_masks``       ``(N, n_actions)`` or None  bool (True = action allowed in ``s``)
``next_action_masks``  ``(N, n_actions)`` or None  bool (actions allowed in ``s'``)
``infos``              dict of ``(N, ...)`` arrays or None
=====================  ==========================  =========================================
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_offline.datasets.errors import DatasetError, check_keys
from sb3_offline.datasets.space_json import space_to_json
from sb3_offline.datasets.validation import (
    check_fits_spaces,
    coerce_actions,
    coerce_flags,
    coerce_infos,
    coerce_masks,
    coerce_metadata,
    coerce_observations,
    coerce_rewards,
    infer_action_space,
    infer_observation_space,
    warn_feature_scales,
)

REQUIRED_KEYS = ("observations", "actions", "rewards", "next_observations", "terminals")
OPTIONAL_KEYS = ("timeouts", "action_masks", "next_action_masks", "infos")
#: the per-transition arrays of a dataset, in their canonical order (``infos`` is a dict of arrays)
ARRAY_KEYS = REQUIRED_KEYS + ("timeouts", "action_masks", "next_action_masks")
#: keys of a D4RL-style dict that are not per-transition arrays but are understood
KNOWN_EXTRA_KEYS = ("infos", "metadata")
#: the constructor arguments of :class:`OfflineDataset`, each kept as the attribute of the same name
CONSTRUCTOR_FIELDS = ARRAY_KEYS + KNOWN_EXTRA_KEYS + ("observation_space", "action_space", "source")

#: ``save(ds, path)`` and ``load(path, **kw)`` by file suffix, installed by :mod:`sb3_offline.datasets.loading`
#: (imported with the package): this module knows no file format, the formats know this module
FILE_IO: dict[str, Callable[..., Any]] = {}


class OfflineDataset:
    """Transitions of an offline RL dataset (D4RL layout) with its spaces and metadata.

    Arrays are coerced to the canonical dtypes (see the module docstring) and checked on
    construction; any problem raises :class:`DatasetError`. Spaces are taken from the arguments
    or inferred: a Box from the data for observations; ``Discrete(n)`` for integer actions with
    ``n`` from the mask width, ``metadata["n_actions"]`` or ``max + 1``; a Box for float actions with
    bounds from ``metadata["action_low"/"action_high"]``, else ``[-1, 1]`` when all actions lie
    inside, else the per-dimension min/max.

    ``metadata`` is a JSON-serialisable dict; conventional keys: ``env_id``, ``behavior_score``,
    ``ref_min_score`` (random policy return), ``ref_max_score`` (expert return).
    """

    def __init__(
        self,
        observations: Any,
        actions: Any,
        rewards: Any,
        next_observations: Any,
        terminals: Any,
        timeouts: Any = None,
        action_masks: Any = None,
        infos: Mapping[str, Any] | None = None,
        metadata: Mapping[str, Any] | None = None,
        observation_space: spaces.Space | None = None,
        action_space: spaces.Space | None = None,
        source: str = "<memory>",
        next_action_masks: Any = None,
    ) -> None:
        self.source = str(source)
        src = self.source
        self.metadata: dict = coerce_metadata(src, metadata)
        obs, nobs = coerce_observations(src, observations, next_observations)
        n = obs.shape[0]
        self.observations: np.ndarray = obs
        self.next_observations: np.ndarray = nobs
        self.rewards: np.ndarray = coerce_rewards(src, rewards, n)
        self.terminals: np.ndarray = coerce_flags(src, "terminals", terminals, n)
        self.timeouts: np.ndarray = (
            np.zeros(n, dtype=bool) if timeouts is None else coerce_flags(src, "timeouts", timeouts, n)
        )
        masks, next_masks = coerce_masks(src, action_masks, next_action_masks, n)
        self.action_masks: np.ndarray | None = masks
        self.next_action_masks: np.ndarray | None = next_masks
        masked = masks is not None or next_masks is not None
        self.actions: np.ndarray = coerce_actions(src, actions, action_space, n, masked)
        self.infos: dict[str, np.ndarray] | None = coerce_infos(src, infos, n)
        self.observation_space: spaces.Space = (
            observation_space if observation_space is not None else infer_observation_space(obs, nobs)
        )
        self.action_space: spaces.Space = (
            action_space
            if action_space is not None
            else infer_action_space(src, self.actions, self.metadata, masks, next_masks)
        )
        self.validate()
        warn_feature_scales(src, self.observations, self.metadata)

    # ---------------------------------------------------------------- validation
    def validate(
        self,
        observation_space: spaces.Space | None = None,
        action_space: spaces.Space | None = None,
        check_observation_bounds: bool = False,
    ) -> None:
        """Check the data against the spaces (the dataset's own, or the given env spaces).

        Checks: observation shape (and bounds when ``check_observation_bounds``), actions inside
        the action space, action masks of the right width that allow every logged action.
        Raises :class:`DatasetError` on the first problem.
        """
        check_fits_spaces(
            self.source,
            self.observations,
            self.next_observations,
            self.actions,
            self.terminals,
            self.action_masks,
            self.next_action_masks,
            observation_space if observation_space is not None else self.observation_space,
            action_space if action_space is not None else self.action_space,
            check_observation_bounds,
        )

    # ---------------------------------------------------------------- basic protocol
    def __len__(self) -> int:
        return int(self.observations.shape[0])

    def __repr__(self) -> str:
        return (
            f"OfflineDataset(n={len(self)}, episodes={self.n_episodes}, obs={self.observation_space}, "
            f"act={self.action_space}, source={self.source!r})"
        )

    @property
    def is_discrete(self) -> bool:
        """True for a Discrete action space."""
        return isinstance(self.action_space, spaces.Discrete)

    @property
    def n_actions(self) -> int | None:
        """Number of discrete actions (None for a Box action space)."""
        return int(self.action_space.n) if self.is_discrete else None

    @property
    def dones(self) -> np.ndarray:
        """``terminals | timeouts`` as bool (N,): where an episode ends. Only for episode bookkeeping:
        a learner must bootstrap through time-outs, so its ``dones`` are ``terminals`` alone."""
        return self.terminals | self.timeouts

    def to_dict(self) -> dict[str, Any]:
        """D4RL-style dict of the arrays (no copies); optional keys only when present."""
        d: dict[str, Any] = {
            "observations": self.observations,
            "actions": self.actions,
            "rewards": self.rewards,
            "next_observations": self.next_observations,
            "terminals": self.terminals,
            "timeouts": self.timeouts,
        }
        if self.action_masks is not None:
            d["action_masks"] = self.action_masks
        if self.next_action_masks is not None:
            d["next_action_masks"] = self.next_action_masks
        if self.infos is not None:
            d["infos"] = dict(self.infos)
        return d

    def fingerprint(self) -> str:
        """Hex sha256 of the transitions: every array of :meth:`to_dict` (infos included), by name, with its
        dtype and shape. Metadata and spaces are not part of it, so two collections of the same transitions
        match whatever their timing metadata; ~0.1 s per 100 MB."""
        digest = hashlib.sha256()

        def feed(name: str, array: np.ndarray) -> None:
            array = np.ascontiguousarray(array)
            digest.update(f"{name}|{array.dtype.str}|{array.shape}|".encode())
            digest.update(memoryview(array).cast("B"))

        for name, value in self.to_dict().items():
            if name == "infos":
                for key in sorted(value):
                    feed(f"infos/{key}", value[key])
            else:
                feed(name, value)
        return digest.hexdigest()

    def header(self) -> dict:
        """JSON description stored next to the arrays in every file format."""
        return {
            "format": "sb3_offline.OfflineDataset",
            "version": 1,
            "metadata": self.metadata,
            "observation_space": space_to_json(self.observation_space),
            "action_space": space_to_json(self.action_space),
        }

    # ---------------------------------------------------------------- episodes
    def episode_bounds(self) -> np.ndarray:
        """``(n_episodes, 2)`` int64 array of ``[start, stop)`` rows.

        An episode ends after a terminal or timeout, and a new one starts wherever
        ``next_observations[i - 1] != observations[i]`` (data stitched from several runs).
        The last transition always closes an episode (possibly an unfinished one).
        """
        n = len(self)
        starts = np.zeros(n, dtype=bool)
        starts[0] = True
        if n > 1:
            starts[1:] |= self.dones[:-1]
            flat_next = self.next_observations[:-1].reshape(n - 1, -1)
            flat_obs = self.observations[1:].reshape(n - 1, -1)
            starts[1:] |= np.any(flat_next != flat_obs, axis=1)
        idx = np.flatnonzero(starts)
        stops = np.append(idx[1:], n)
        return np.stack([idx, stops], axis=1).astype(np.int64)

    @property
    def episode_starts(self) -> np.ndarray:
        """Start index of each episode, int64 (n_episodes,)."""
        return self.episode_bounds()[:, 0]

    @property
    def n_episodes(self) -> int:
        """Number of episodes (see :meth:`episode_bounds`)."""
        return int(self.episode_bounds().shape[0])

    def episodes(self) -> list[slice]:
        """One ``slice`` into the arrays per episode."""
        return [slice(int(a), int(b)) for a, b in self.episode_bounds()]

    def episode_returns(self, complete_only: bool = False) -> np.ndarray:
        """Undiscounted return of each episode, float64 (n_episodes,).

        With ``complete_only`` only episodes that end in a terminal or a timeout are counted.
        """
        b = self.episode_bounds()
        csum = np.concatenate([[0.0], np.cumsum(self.rewards, dtype=np.float64)])
        rets = csum[b[:, 1]] - csum[b[:, 0]]
        if complete_only:
            rets = rets[self.dones[b[:, 1] - 1]]
        return rets

    def episode_lengths(self) -> np.ndarray:
        """Length of each episode in transitions, int64 (n_episodes,)."""
        b = self.episode_bounds()
        return b[:, 1] - b[:, 0]

    def replace(self, **changes: Any) -> OfflineDataset:
        """A new, validated dataset with this one's constructor arguments except ``changes`` (as
        :func:`dataclasses.replace`): the one way to derive a dataset.

        :param changes: constructor arguments (``observations``, ..., ``observation_space``, ``source``)
        """
        unknown = sorted(set(changes) - set(CONSTRUCTOR_FIELDS))
        if unknown:
            raise TypeError(f"OfflineDataset.replace(): unknown fields {unknown}; fields: {list(CONSTRUCTOR_FIELDS)}")
        return OfflineDataset(**{**{name: getattr(self, name) for name in CONSTRUCTOR_FIELDS}, **changes})

    def subset(self, index: Any, source: str | None = None) -> OfflineDataset:
        """A new dataset with the transitions selected by ``index`` (slice, int or bool array)."""
        arrays = {name: None if getattr(self, name) is None else getattr(self, name)[index] for name in ARRAY_KEYS}
        infos = None if self.infos is None else {k: v[index] for k, v in self.infos.items()}
        return self.replace(**arrays, infos=infos, source=source or self.source)

    def split(self, val_fraction: float = 0.1, seed: int = 0) -> tuple[OfflineDataset, OfflineDataset]:
        """Split by whole episodes into ``(train, validation)``.

        ``val_fraction`` of the episodes (at least one, and at least one left for training) are
        drawn at random with ``seed``. Needs two or more episodes.
        """
        if not 0.0 < val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in (0, 1), got {val_fraction}")
        bounds = self.episode_bounds()
        n_ep = bounds.shape[0]
        if n_ep < 2:
            raise DatasetError(self.source, "episodes", "at least 2 episodes to split", f"{n_ep}")
        n_val = min(max(1, int(round(val_fraction * n_ep))), n_ep - 1)
        rng = np.random.default_rng(seed)
        val_ep = np.zeros(n_ep, dtype=bool)
        val_ep[rng.choice(n_ep, size=n_val, replace=False)] = True
        lengths = bounds[:, 1] - bounds[:, 0]
        per_step = np.repeat(val_ep, lengths)
        return self.subset(~per_step), self.subset(per_step)

    # ---------------------------------------------------------------- statistics
    def summary(self) -> dict[str, Any]:
        """JSON-serialisable statistics: size, episodes, return distribution, action coverage, ranges."""
        rets = self.episode_returns()
        lens = self.episode_lengths()
        out: dict[str, Any] = {
            "size": len(self),
            "episodes": int(rets.size),
            "terminals": int(self.terminals.sum()),
            "timeouts": int(self.timeouts.sum()),
            "episode_length": {"mean": float(lens.mean()), "min": int(lens.min()), "max": int(lens.max())},
            "returns": {
                "mean": float(rets.mean()),
                "std": float(rets.std()),
                "min": float(rets.min()),
                "p25": float(np.percentile(rets, 25)),
                "median": float(np.median(rets)),
                "p75": float(np.percentile(rets, 75)),
                "max": float(rets.max()),
            },
            "reward": {
                "mean": float(self.rewards.mean()),
                "min": float(self.rewards.min()),
                "max": float(self.rewards.max()),
            },
        }
        if self.is_discrete:
            n = int(self.action_space.n)
            counts = np.bincount(self.actions - int(self.action_space.start), minlength=n)
            out["action_coverage"] = {
                "counts": [int(c) for c in counts],
                "fraction": [float(c) / len(self) for c in counts],
                "unseen_actions": [int(a) + int(self.action_space.start) for a in np.flatnonzero(counts == 0)],
            }
            if self.action_masks is not None:
                out["action_coverage"]["allowed_fraction"] = [float(x) for x in self.action_masks.mean(axis=0)]
        else:
            out["action_coverage"] = {
                "min": [float(x) for x in self.actions.min(axis=0)],
                "max": [float(x) for x in self.actions.max(axis=0)],
                "mean": [float(x) for x in self.actions.mean(axis=0)],
                "std": [float(x) for x in self.actions.std(axis=0)],
            }
        flat = self.observations.reshape(len(self), -1)
        out["observation_ranges"] = {
            "min": [float(x) for x in flat.min(axis=0)],
            "max": [float(x) for x in flat.max(axis=0)],
            "mean": [float(x) for x in flat.mean(axis=0)],
            "std": [float(x) for x in flat.std(axis=0)],
        }
        return out

    def normalized_score(self, score: float | np.ndarray) -> float | np.ndarray:
        """D4RL score ``100 * (score - ref_min) / (ref_max - ref_min)`` with the metadata references."""
        try:
            lo = float(self.metadata["ref_min_score"])
            hi = float(self.metadata["ref_max_score"])
        except KeyError as exc:
            raise DatasetError(self.source, f"metadata/{exc.args[0]}", "a reference score", "missing") from exc
        return d4rl_score(score, lo, hi)

    # ---------------------------------------------------------------- combination
    @classmethod
    def concatenate(cls, datasets: list[OfflineDataset], metadata: Mapping | None = None) -> OfflineDataset:
        """Join datasets with identical spaces (metadata from the first unless given)."""
        if not datasets:
            raise DatasetError("<memory>", "datasets", "at least one dataset", "none")
        first = datasets[0]
        has_masks = first.action_masks is not None
        has_next = first.next_action_masks is not None
        keys = set(first.infos) if first.infos is not None else None
        for d in datasets[1:]:
            if (d.action_masks is not None) != has_masks:
                raise DatasetError(d.source, "action_masks", "masks in all or none of the datasets", "a mix")
            if (d.next_action_masks is not None) != has_next:
                raise DatasetError(d.source, "next_action_masks", "masks in all or none of the datasets", "a mix")
            if (set(d.infos) if d.infos is not None else None) != keys:
                raise DatasetError(d.source, "infos", f"the same info keys {keys}", f"{d.infos and set(d.infos)}")
        cat = lambda name: np.concatenate([getattr(d, name) for d in datasets])  # noqa: E731
        return cls(
            cat("observations"),
            cat("actions"),
            cat("rewards"),
            cat("next_observations"),
            cat("terminals"),
            cat("timeouts"),
            action_masks=cat("action_masks") if has_masks else None,
            infos=None if keys is None else {k: np.concatenate([d.infos[k] for d in datasets]) for k in keys},
            metadata=first.metadata if metadata is None else metadata,
            observation_space=first.observation_space,
            action_space=first.action_space,
            source=first.source,
            next_action_masks=cat("next_action_masks") if has_next else None,
        )

    # ---------------------------------------------------------------- I/O (see loading.py)
    def save(self, path: Any) -> None:
        """Save atomically (temporary file + ``os.replace``); format by extension:
        ``.npz`` (default), ``.h5``/``.hdf5`` (D4RL layout), ``.csv``, ``.parquet``."""
        FILE_IO["save"](self, path)

    @classmethod
    def load(cls, path: Any, **kw: Any) -> OfflineDataset:
        """Load a file saved by :meth:`save` (or a D4RL HDF5 / tabular log); see :func:`.loading.load`."""
        return FILE_IO["load"](path, **kw)

    @classmethod
    def from_dict(
        cls,
        data: Mapping[str, Any],
        observation_space: spaces.Space | None = None,
        action_space: spaces.Space | None = None,
        source: str = "<dict>",
        metadata: Mapping | None = None,
    ) -> OfflineDataset:
        """Build from a D4RL-style dict; missing required keys raise :class:`DatasetError`."""
        if not isinstance(data, Mapping):
            raise DatasetError(source, "<root>", "a dict of arrays", type(data).__name__)
        check_keys(source, data.keys(), ARRAY_KEYS + KNOWN_EXTRA_KEYS)
        for key in REQUIRED_KEYS:
            if key not in data:
                raise DatasetError(source, key, "the key to be present", f"keys {sorted(map(str, data))}")
        meta = dict(data.get("metadata", {}) or {}) if isinstance(data.get("metadata"), Mapping) else {}
        if metadata:
            meta.update(metadata)
        return cls(
            data["observations"],
            data["actions"],
            data["rewards"],
            data["next_observations"],
            data["terminals"],
            data.get("timeouts"),
            action_masks=data.get("action_masks"),
            infos=_infos_of(data),
            metadata=meta,
            observation_space=observation_space,
            action_space=action_space,
            source=source,
            next_action_masks=data.get("next_action_masks"),
        )


def _infos_of(data: Mapping[str, Any]) -> Any:
    """``data["infos"]`` plus D4RL's flattened ``infos/<name>`` keys (None when there are none)."""
    flat = {k[len("infos/") :]: v for k, v in data.items() if isinstance(k, str) and k.startswith("infos/")}
    if not flat:
        return data.get("infos")
    infos = data.get("infos")
    if infos is None:
        return flat
    return {**flat, **dict(infos)} if isinstance(infos, Mapping) else infos


def d4rl_score(score: float | np.ndarray, random_score: float, expert_score: float) -> float | np.ndarray:
    """D4RL normalised score: ``100 * (score - random_score) / (expert_score - random_score)``."""
    if expert_score == random_score:
        raise ValueError("expert_score and random_score must differ")
    out = 100.0 * (np.asarray(score, dtype=np.float64) - random_score) / (expert_score - random_score)
    return float(out) if np.ndim(out) == 0 else out


__all__ = [
    "ARRAY_KEYS",
    "CONSTRUCTOR_FIELDS",
    "FILE_IO",
    "KNOWN_EXTRA_KEYS",
    "OPTIONAL_KEYS",
    "REQUIRED_KEYS",
    "OfflineDataset",
    "d4rl_score",
]
