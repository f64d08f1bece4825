"""Minari datasets and SB3 replay buffers <-> :class:`OfflineDataset`."""

from __future__ import annotations

import json
import os
import secrets
import shutil
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.save_util import load_from_pkl

from sb3_offline.common.atomic import TMP_MARKER
from sb3_offline.datasets.cache import writer_alive
from sb3_offline.datasets.core import OfflineDataset
from sb3_offline.datasets.errors import DatasetError
from sb3_offline.datasets.headers import decode_header
from sb3_offline.datasets.space_json import space_from_json

MINARI_HEADER_KEY = "sb3_offline_header"


# --------------------------------------------------------------------------------------------
# Minari
# --------------------------------------------------------------------------------------------


def minari_root() -> Path:
    """Minari's local datasets folder (``$MINARI_DATASETS_PATH`` or ``~/.minari/datasets``), without creating it
    (``minari`` itself creates it on every look-up)."""
    env = os.environ.get("MINARI_DATASETS_PATH")
    return Path(env) if env else Path.home() / ".minari" / "datasets"


def minari_dataset_exists(dataset_id: str) -> bool:
    """True when ``dataset_id`` (``namespace/name-vN``, or without ``-vN`` for the latest version) is a local
    Minari dataset. Touches nothing on disk and never downloads.

    :param dataset_id: a Minari dataset id
    """
    root = minari_root()
    if "/" not in dataset_id or not root.is_dir():
        return False
    if (root / dataset_id).is_dir():
        return True
    folder, _, name = dataset_id.rpartition("/")
    return (root / folder).is_dir() and any(p.is_dir() for p in (root / folder).glob(f"{name}-v*"))


def load_minari(
    dataset: Any,
    observation_space: spaces.Space | None = None,
    action_space: spaces.Space | None = None,
) -> OfflineDataset:
    """Load a Minari dataset given by id (``minari.load_dataset``), directory, or ``MinariDataset``.

    Episodes are flattened: ``observations[t]``/``next_observations[t]`` come from the episode's
    ``L + 1`` observations, ``terminals`` = terminations, ``timeouts`` = truncations. Only Box
    observations and Discrete/Box actions are supported. Minari's ``ref_min_score``/``ref_max_score``
    are kept in the metadata.
    """
    source = str(getattr(dataset, "id", None) or dataset)
    try:
        import minari
        from minari.dataset.minari_dataset import MinariDataset

        if isinstance(dataset, MinariDataset):
            mds = dataset
        else:
            p = Path(dataset)
            if p.is_dir():
                mds = MinariDataset(p / "data" if (p / "data").is_dir() else p)
            else:
                mds = minari.load_dataset(str(dataset))
        obs_l, nobs_l, act_l, rew_l, term_l, trunc_l = [], [], [], [], [], []
        for ep in mds.iterate_episodes():
            obs = np.asarray(ep.observations)
            if not isinstance(obs, np.ndarray) or obs.dtype.kind not in "biuf" or len(obs) != len(ep.rewards) + 1:
                raise DatasetError(
                    source,
                    f"episode {ep.id}/observations",
                    "an array of L + 1 observations (Box space)",
                    f"{type(ep.observations).__name__}",
                )
            obs_l.append(obs[:-1])
            nobs_l.append(obs[1:])
            act_l.append(np.asarray(ep.actions))
            rew_l.append(np.asarray(ep.rewards))
            term_l.append(np.asarray(ep.terminations))
            trunc_l.append(np.asarray(ep.truncations))
        if not obs_l:
            raise DatasetError(source, "episodes", "at least one episode", "none")
        raw_meta = dict(mds.storage.metadata)
        obs_space = observation_space or mds.observation_space
        act_space = action_space or mds.action_space
    except DatasetError:
        raise
    except Exception as exc:  # noqa: BLE001 - any Minari failure (unknown id, bad files) is a data error
        raise DatasetError(
            source, "<minari>", "a loadable local Minari dataset", f"{type(exc).__name__}: {exc}"
        ) from exc
    meta: dict[str, Any] = {}
    header = None
    if MINARI_HEADER_KEY in raw_meta:
        header = decode_header(raw_meta[MINARI_HEADER_KEY], source)
        meta.update(header.get("metadata", {}) or {})
    for k in ("dataset_id", "ref_min_score", "ref_max_score", "algorithm_name"):
        v = raw_meta.get(k)
        if isinstance(v, str | int | float) and k not in meta:
            meta[k] = v
    if header is not None and observation_space is None:
        obs_space = space_from_json(header.get("observation_space"), source, "observation_space") or obs_space
    if header is not None and action_space is None:
        act_space = space_from_json(header.get("action_space"), source, "action_space") or act_space
    if not isinstance(obs_space, spaces.Box) or obs_space.dtype != np.float32:
        obs_space = (
            spaces.Box(obs_space.low, obs_space.high, obs_space.shape, np.float32)
            if isinstance(obs_space, spaces.Box)
            else obs_space
        )
    return OfflineDataset(
        np.concatenate(obs_l),
        np.concatenate(act_l),
        np.concatenate(rew_l),
        np.concatenate(nobs_l),
        np.concatenate(term_l),
        np.concatenate(trunc_l),
        metadata=meta,
        observation_space=obs_space,
        action_space=act_space,
        source=source,
    )


def to_minari(ds: OfflineDataset, dataset_id: str, env: Any = None, **kw: Any) -> Any:
    """Export ``ds`` as a local Minari dataset ``dataset_id`` (under ``$MINARI_DATASETS_PATH``).

    Episodes come from :meth:`OfflineDataset.episode_bounds`; each episode's ``L + 1``
    observations are its observations plus the last ``next_observation``. The dataset's spaces,
    metadata and reference scores go with it (``action_masks``/``infos`` are not exported).
    Extra keywords go to ``minari.create_dataset_from_buffers``. Returns the ``MinariDataset``.

    The export is atomic: it is written under a private staging folder next to the Minari root and
    renamed into place, so a killed export leaves no half-written dataset behind.
    """
    from minari import create_dataset_from_buffers
    from minari.data_collector.episode_buffer import EpisodeBuffer

    buffers = []
    for i, (a, b) in enumerate(ds.episode_bounds()):
        obs = np.concatenate([ds.observations[a:b], ds.next_observations[b - 1 : b]])
        buffers.append(
            EpisodeBuffer(
                id=i,
                observations=obs,
                actions=ds.actions[a:b],
                rewards=ds.rewards[a:b],
                terminations=ds.terminals[a:b],
                truncations=ds.timeouts[a:b],
                infos={},
            )
        )
    refs = {}
    if "ref_min_score" in ds.metadata and "ref_max_score" in ds.metadata:
        refs = {
            "ref_min_score": float(ds.metadata["ref_min_score"]),
            "ref_max_score": float(ds.metadata["ref_max_score"]),
        }
    kw.setdefault("algorithm_name", str(ds.metadata.get("behavior_policy", "unknown")))
    kw.setdefault("author", "sb3_offline")
    kw.setdefault("author_email", "unknown")
    kw.setdefault("code_permalink", "https://github.com/sb3-offline")
    kw.setdefault("description", f"Exported from sb3_offline ({ds.source})")
    root = minari_root()
    final = root / dataset_id
    for old in root.parent.glob(f".{root.name}{TMP_MARKER}*"):  # staging folders of killed exports
        if not writer_alive(old):
            shutil.rmtree(old, ignore_errors=True)
    if final.exists():
        raise ValueError(f"a Minari dataset {dataset_id!r} already exists at {final}")
    # Written into a private staging root, then renamed into place: a killed export leaves no half dataset.
    staging = root.parent / f".{root.name}{TMP_MARKER}{os.getpid()}-{secrets.token_hex(4)}"
    old_env = os.environ.get("MINARI_DATASETS_PATH")
    try:
        os.environ["MINARI_DATASETS_PATH"] = str(staging)
        mds = create_dataset_from_buffers(
            dataset_id,
            buffers,
            env=env,
            observation_space=ds.observation_space,
            action_space=ds.action_space,
            **refs,
            **kw,
        )
        mds.storage.update_metadata({MINARI_HEADER_KEY: json.dumps(ds.header())})
        del mds
        # rename the highest folder of the dataset's path that the real root lacks (new namespaces come along)
        top = final
        while top.parent != root and not top.parent.exists():
            top = top.parent
        root.mkdir(parents=True, exist_ok=True)
        try:
            os.rename(staging / top.relative_to(root), top)
        except OSError:  # e.g. the root is a mount point: not atomic, but complete
            shutil.move(str(staging / top.relative_to(root)), str(top))
    finally:
        if old_env is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old_env
        shutil.rmtree(staging, ignore_errors=True)
    from minari.dataset.minari_dataset import MinariDataset

    return MinariDataset(final / "data")


# --------------------------------------------------------------------------------------------
# SB3 replay buffers (pickles: explicit opt-in only)
# --------------------------------------------------------------------------------------------


def load_replay_buffer(
    path: str | os.PathLike | Any,
    observation_space: spaces.Space | None = None,
    action_space: spaces.Space | None = None,
) -> OfflineDataset:
    """Convert an SB3 ``ReplayBuffer`` (a ``.pkl`` written by ``model.save_replay_buffer``, or the object).

    .. warning:: Unpickling runs arbitrary code. Only load replay buffers you created yourself or
       fully trust. :func:`~sb3_offline.datasets.as_dataset` reads ``.pkl`` files only with
       ``allow_pickle=True``.

    ``dones`` that are time-limit truncations (``timeouts``) become ``timeouts``; the rest become
    ``terminals``. Sub-envs are laid out one after another, each in time order (wrap-around of a
    full buffer is undone). With ``optimize_memory_usage`` the newest transition of each env has no
    stored next observation and is dropped.
    """
    source = str(path) if isinstance(path, str | os.PathLike) else "<ReplayBuffer>"
    try:
        if isinstance(path, ReplayBuffer):
            buf = path
        else:
            buf = load_from_pkl(path)
    except Exception as exc:  # noqa: BLE001
        raise DatasetError(source, "<file>", "a pickled SB3 ReplayBuffer", f"{type(exc).__name__}: {exc}") from exc
    if not isinstance(buf, ReplayBuffer):
        raise DatasetError(source, "<file>", "an SB3 ReplayBuffer", type(buf).__name__)
    try:
        size = buf.buffer_size if buf.full else buf.pos
        if size == 0:
            raise DatasetError(source, "observations", "a non-empty replay buffer", "0 transitions")
        order = np.arange(buf.pos, buf.pos + buf.buffer_size) % buf.buffer_size if buf.full else np.arange(buf.pos)
        optimize = bool(getattr(buf, "optimize_memory_usage", False))
        if optimize:
            next_idx = (order + 1) % buf.buffer_size
            order, next_idx = order[:-1], next_idx[:-1]
        parts: dict[str, list[np.ndarray]] = {k: [] for k in ("o", "no", "a", "r", "t", "to")}
        for e in range(buf.n_envs):
            obs = buf.observations[order, e]
            nobs = buf.observations[next_idx, e] if optimize else buf.next_observations[order, e]
            dones = buf.dones[order, e].astype(bool)
            tout = buf.timeouts[order, e].astype(bool) & dones if hasattr(buf, "timeouts") else np.zeros_like(dones)
            parts["o"].append(obs.reshape(len(order), *buf.obs_shape))
            parts["no"].append(nobs.reshape(len(order), *buf.obs_shape))
            parts["a"].append(buf.actions[order, e])
            parts["r"].append(buf.rewards[order, e])
            parts["t"].append(dones & ~tout)
            parts["to"].append(tout)
        cat = {k: np.concatenate(v) for k, v in parts.items()}
    except DatasetError:
        raise
    except Exception as exc:  # noqa: BLE001 - inconsistent buffer internals
        raise DatasetError(source, "<buffer>", "a consistent SB3 ReplayBuffer", f"{type(exc).__name__}: {exc}") from exc
    obs_space = observation_space or buf.observation_space
    act_space = action_space or buf.action_space
    if isinstance(obs_space, spaces.Box) and obs_space.dtype != np.float32:
        obs_space = spaces.Box(
            obs_space.low.astype(np.float32), obs_space.high.astype(np.float32), obs_space.shape, np.float32
        )
    actions = cat["a"]
    if (
        isinstance(buf.action_space, spaces.Box)
        and np.all(np.isfinite(buf.action_space.low))
        and np.all(np.isfinite(buf.action_space.high))
    ):
        # SB3 off-policy algorithms store Box actions scaled to [-1, 1]; map them back to env units.
        low, high = buf.action_space.low, buf.action_space.high
        if not (np.all(low == -1) and np.all(high == 1)):
            actions = low + 0.5 * (actions.reshape(len(actions), *low.shape) + 1.0) * (high - low)
    return OfflineDataset(
        cat["o"],
        actions,
        cat["r"],
        cat["no"],
        cat["t"],
        cat["to"],
        observation_space=obs_space,
        action_space=act_space,
        source=source,
        metadata={"origin": "sb3 ReplayBuffer"},
    )
