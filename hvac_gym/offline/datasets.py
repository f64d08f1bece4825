"""The thesis's HVAC datasets (section 5.2.3): one year of transitions per zone and controller.

* ``pi-const``: the rule-based PI-CONST controller acting through the year (three actions only).
* ``fqi``: the FQI agent trained online through the year with epsilon-greedy exploration and
  periodic refits, its transitions recorded while it learns.

One-line use::

    from hvac_gym import generate_dataset
    ds = generate_dataset("E", "pi-const")          # 2016, 18,092 transitions, cached on disk

CLI (console script ``hvac-datasets``)::

    hvac-datasets --zone E B --controller pi-const fqi --year 2016 --out-dir data/

Datasets are cached under ``cache_dir`` (default ``$SB3_OFFLINE_CACHE/hvac`` or
``~/.cache/sb3_offline/hvac``) as ``.npz`` files without pickles, each with a ``.sha256`` sidecar:
a cached file is used only when its checksum matches and it loads (else it is regenerated, with a
warning), generation runs under a file lock (concurrent processes generate once), and every write
is atomic. The registry ids ``hvac-<zone>-<controller>-<year>-v0`` of :mod:`sb3_offline.datasets`
use these same files (one cache; registered by :mod:`hvac_gym.offline.registry`). The trained FQI agent
is cached next to them (``.agent.skops``: its trees, replay memory and RNG state, pickle-free, see
:mod:`hvac_gym.fqi_io`) so the FQI baseline can carry on learning through the test year.

Layout: D4RL keys (``observations``, ``actions`` int64, ``rewards``, ``next_observations``,
``terminals`` all False, ``timeouts`` True at each day's closing, ``action_masks`` bool (N, 15),
``next_action_masks`` bool (N, 15): the mask of ``next_observations``, at the day's closing too),
``infos`` with per-step KPIs (``episode``, ``timestep``, ``cost_eur``, ``electric_kwh``,
``gas_kwh``, ``comfort_violation_kh``, ``t_in_sales``, ``action_applied``) and ``metadata``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import hashlib
import json
import logging
import shutil
import time
import warnings
from pathlib import Path

import numpy as np

from hvac_gym.backends import BACKENDS, check_backend, env_id, make_env
from hvac_gym.calendar import half_year_means
from hvac_gym.controllers import FQIController, PIConstController, make_controller
from hvac_gym.env import ACTION_NAMES, I_SEASON, I_TIMESTEP, N_ACTIONS, OBS_DIM, OBSERVATION_NAMES, HVACSupermarketEnv
from hvac_gym.evaluation import N_DAY_STEPS, register_policy, run_episodes, season_action_counts
from hvac_gym.fqi_io import FQIFileError
from sb3_offline.common.atomic import atomic_write
from sb3_offline.datasets.cache import cache_lock, cache_root, verify_checksum, write_checksum
from sb3_offline.datasets.core import OfflineDataset
from sb3_offline.datasets.errors import DatasetError

CONTROLLERS = ("pi-const", "fqi")
#: the HVAC files' folder inside the sb3_offline cache (shared with the registry ids: one copy)
CACHE_SUBDIR = "hvac"
#: 3: ``next_action_masks`` stored, checksummed cache; 4: FQI with a shared V(s) + per-action residuals;
#: 5: RC model recalibrated to EnergyPlus, comfort bands of EN ISO 7730 (issue 12); 6: simulator 6 (the RC model's
#: opening hours follow EnergyPlus: TARP air-mass convection and the IDF's gain shares, reward fidelity)
DATASET_VERSION = 6
#: suffix of the cached FQI agent next to its dataset (a skops archive, :mod:`hvac_gym.fqi_io`)
AGENT_SUFFIX = ".agent.skops"

logger = logging.getLogger("hvac_gym")


def default_cache_dir() -> Path:
    """``$SB3_OFFLINE_CACHE/hvac`` or ``~/.cache/sb3_offline/hvac`` (the registry's HVAC files live here too)."""
    return cache_root() / CACHE_SUBDIR


def _check_controller(controller: str) -> str:
    c = str(controller).lower().replace("_", "-")
    if c not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}: expected one of {list(CONTROLLERS)}")
    return c


def _kwargs_tag(env_kwargs: dict) -> str:
    if not env_kwargs:
        return ""
    text = json.dumps(env_kwargs, sort_keys=True, default=repr)
    return "-" + hashlib.sha1(text.encode()).hexdigest()[:10]


def cache_path(
    zone: str,
    controller: str,
    year: int = 2016,
    seed: int = 0,
    cache_dir=None,
    backend: str = "rc",
    fqi_kwargs: dict | None = None,
    **env_kwargs,
) -> Path:
    """The cached file of one HVAC dataset (nothing is created): ``<cache_dir>/hvac-<zone>-<controller>-<year>-
    seed<seed>[-<hash of env_kwargs>]-v<DATASET_VERSION>.npz``. (A registry id's file: ``sb3_offline.datasets.
    registry.dataset_path(id)``.)

    :param zone: "E" or "B"
    :param controller: "pi-const" or "fqi"
    :param year: the simulated year
    :param seed: the generation seed
    :param cache_dir: the folder (default :func:`default_cache_dir`)
    :param backend: ``"rc"`` or ``"energyplus"`` (hashed into the name, except ``"rc"``)
    :param fqi_kwargs: non-default :class:`~hvac_gym.controllers.FQIController` arguments of an ``"fqi"``
        dataset (hashed into the name when given; ``None`` or ``{}``: the default agent's file)
    :param env_kwargs: extra ``HVACSupermarketEnv`` arguments (hashed into the name)
    """
    c = _check_controller(controller)
    if check_backend(backend) != "rc":
        env_kwargs = {**env_kwargs, "backend": backend}
    if fqi_kwargs:
        if c != "fqi":
            raise ValueError(f"fqi_kwargs apply to the 'fqi' controller only, got controller {controller!r}")
        env_kwargs = {**env_kwargs, "fqi_kwargs": dict(fqi_kwargs)}
    d = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    return d / f"hvac-{zone}-{c}-{year}-seed{seed}{_kwargs_tag(env_kwargs)}-v{DATASET_VERSION}.npz"


def rollout(
    env: HVACSupermarketEnv,
    controller,
    learn: bool = False,
    seed: int = 0,
    n_episodes: int | None = None,
    verbose: int = 0,
):
    """Run ``controller`` over the env's period (one episode per opening day, :func:`hvac_gym.evaluation.
    run_episodes`); returns a dict of D4RL arrays, ``infos``, ``episode_returns`` and ``episode_dates``.

    With ``learn=True`` the controller must offer ``act(obs, mask)``, ``observe(...)`` and
    ``end_episode()`` (:class:`~hvac_gym.controllers.FQIController`): it explores and trains online.

    :param env: an HVACSupermarket env (either backend)
    :param controller: a callable ``obs -> action`` (or the learning protocol with ``learn=True``)
    :param learn: let the controller explore and learn online
    :param seed: seed of the first reset
    :param n_episodes: episodes to run (default: the env's whole period)
    :param verbose: 1 logs the mean return of every 30 episodes (logger ``"hvac_gym"``)
    """
    obs_l, act_l, rew_l, nobs_l, tout_l, mask_l, nmask_l = [], [], [], [], [], [], []
    info_keys = ("cost_eur", "electric_kwh", "gas_kwh", "comfort_violation_kh", "comfort_penalty")
    inf = {k: [] for k in (*info_keys, "episode", "timestep", "t_in_sales", "action_applied")}
    episode = [0]
    ep_return, returns = [0.0], []

    def on_step(obs, mask, a, r, nobs, done, info):
        obs_l.append(obs)
        act_l.append(a)
        rew_l.append(r)
        nobs_l.append(nobs)
        tout_l.append(done)
        mask_l.append(mask)
        nmask_l.append(info["action_mask"])  # the mask of nobs (at the day's closing too)
        for k in info_keys:
            inf[k].append(info[k])
        inf["episode"].append(episode[0])
        inf["timestep"].append(info["timestep"])
        inf["t_in_sales"].append(info["T_in"]["Sales"])
        inf["action_applied"].append(info["action_applied"])
        ep_return[0] += r
        if learn:
            controller.observe(obs, a, r, nobs, done, info["action_mask"])

    def on_episode_end(ep):
        episode[0] = ep + 1
        returns.append(ep_return[0])
        ep_return[0] = 0.0
        if learn:
            controller.end_episode()
        if verbose and (ep + 1) % 30 == 0:
            logger.info(f"  {env.current_date}: {ep + 1} episodes, mean return {np.mean(returns[-30:]):.1f}")

    act = controller.act if learn else (lambda o, m: int(controller(o)))
    what = f"HVAC rollout ({type(controller).__name__}{' learning online' if learn else ''}), zone {env.zone}"
    log = run_episodes(env, act, n_episodes, seed, on_step, on_episode_end, what)
    n = len(obs_l)
    return {
        "observations": np.asarray(obs_l, dtype=np.float32).reshape(n, OBS_DIM),
        "actions": np.asarray(act_l, dtype=np.int64),
        "rewards": np.asarray(rew_l, dtype=np.float32),
        "next_observations": np.asarray(nobs_l, dtype=np.float32).reshape(n, OBS_DIM),
        "terminals": np.zeros(n, dtype=bool),
        "timeouts": np.asarray(tout_l, dtype=bool),
        "action_masks": np.asarray(mask_l, dtype=bool).reshape(n, N_ACTIONS),
        "next_action_masks": np.asarray(nmask_l, dtype=bool).reshape(n, N_ACTIONS),
        "infos": {k: np.asarray(v) for k, v in inf.items()},
        "episode_returns": np.asarray(log.returns),
        "episode_dates": log.dates,
    }


def _jsonable(v):
    if isinstance(v, str | int | float | bool) or v is None:
        return v
    if isinstance(v, list | tuple) and all(isinstance(x, str | int | float | bool) for x in v):
        return list(v)
    if isinstance(v, dict):
        try:
            json.dumps(v)
            return v
        except TypeError:
            pass
    return repr(v)


def _wrap(data: dict, metadata: dict, env: HVACSupermarketEnv):
    return OfflineDataset(
        data["observations"],
        data["actions"],
        data["rewards"],
        data["next_observations"],
        data["terminals"],
        timeouts=data["timeouts"],
        action_masks=data["action_masks"],
        next_action_masks=data.get("next_action_masks"),
        infos=data["infos"],
        metadata=metadata,
        observation_space=env.observation_space,
        action_space=env.action_space,
    )


def fqi_agent_path(
    zone: str,
    year: int = 2016,
    seed: int = 0,
    cache_dir=None,
    backend: str = "rc",
    fqi_kwargs: dict | None = None,
    **env_kwargs,
) -> Path:
    """The cached FQI agent next to its dataset (arguments as :func:`cache_path`)."""
    return cache_path(zone, "fqi", year, seed, cache_dir, backend, fqi_kwargs, **env_kwargs).with_suffix(AGENT_SUFFIX)


def train_fqi(
    zone: str, year: int = 2016, seed: int = 0, fqi_kwargs=None, verbose: int = 0, backend: str = "rc", **env_kwargs
):
    """Train FQI online through ``year`` on ``backend``: returns ``(agent, rollout dict, env)``.

    :param zone: "E" or "B"
    :param year: the simulated year
    :param seed: seeds the env's first reset and FQI's exploration and trees
    :param fqi_kwargs: :class:`~hvac_gym.controllers.FQIController` arguments (default: its defaults)
    :param verbose: 1 logs the mean return of every 30 episodes
    :param backend: ``"rc"`` or ``"energyplus"``
    :param env_kwargs: env arguments
    """
    env = make_env(backend, zone=zone, year=year, **env_kwargs)
    agent = FQIController(seed=seed, **(fqi_kwargs or {}))
    data = rollout(env, agent, learn=True, seed=seed, verbose=verbose)
    return agent, data, env


def load_fqi_agent(
    zone: str,
    year: int = 2016,
    seed: int = 0,
    cache_dir=None,
    backend: str = "rc",
    fqi_kwargs: dict | None = None,
    **env_kwargs,
) -> FQIController:
    """The FQI agent trained online through ``year`` (trained and cached on first use; arguments as
    :func:`generate_dataset`). A cached dataset without a readable agent file next to it (a torn or foreign
    file, or a cache from before the pickle-free format, whose ``.agent.pkl`` is never read) is generated again,
    with a warning: the seeded training gives the same dataset and agent."""
    path = fqi_agent_path(zone, year, seed, cache_dir, backend, fqi_kwargs, **env_kwargs)
    kwargs = dict(backend=backend, fqi_kwargs=fqi_kwargs, **env_kwargs)
    if not path.exists():
        dataset = cache_path(zone, "fqi", year, seed, cache_dir, backend, fqi_kwargs, **env_kwargs)
        legacy = path.with_suffix(".pkl")
        if dataset.exists():
            why = f"; {legacy.name} is a pickle and is not read" if legacy.exists() else ""
            warnings.warn(f"{dataset} has no FQI agent file {path.name}{why}: training FQI again", stacklevel=2)
        generate_dataset(zone, "fqi", year, seed, cache_dir, regenerate=dataset.exists(), **kwargs)
    try:
        return FQIController.load(path)
    except FQIFileError as exc:
        warnings.warn(f"{exc}: training FQI again", stacklevel=2)
    generate_dataset(zone, "fqi", year, seed, cache_dir, regenerate=True, **kwargs)
    return FQIController.load(path)


def fqi_policy(zone: str, seed: int, cache_dir, backend: str, **env_kwargs) -> FQIController:
    """``evaluate_year("fqi", ...)``: the FQI agent trained online through 2016 (the thesis's training year)."""
    return load_fqi_agent(zone, 2016, seed, cache_dir, backend, **env_kwargs)


register_policy("fqi", fqi_policy)


def _load_verified(path: Path):
    """The dataset cached at ``path`` when its checksum matches and it loads; else None (with a warning
    saying why, when a file is there)."""
    if not path.exists():
        return None
    if not verify_checksum(path):
        why = "has no checksum" if not Path(str(path) + ".sha256").exists() else "does not match its checksum"
        warnings.warn(f"cached HVAC dataset {path} {why}; regenerating", UserWarning, stacklevel=3)
        return None
    try:
        return OfflineDataset.load(path)
    except DatasetError as exc:
        warnings.warn(f"cached HVAC dataset {path} does not load ({exc}); regenerating", UserWarning, stacklevel=3)
        return None


def generate_dataset(
    zone: str,
    controller: str,
    year: int = 2016,
    seed: int = 0,
    cache_dir: str | None = None,
    verbose: int = 0,
    regenerate: bool = False,
    backend: str = "rc",
    fqi_kwargs: dict | None = None,
    **env_kwargs,
):
    """The ``controller`` dataset ("pi-const" or "fqi") of ``zone`` for ``year`` as an
    :class:`sb3_offline.datasets.OfflineDataset` (generated once, then loaded from the cache).

    :param zone: "E" or "B"
    :param controller: "pi-const" or "fqi"
    :param year: the simulated year
    :param seed: seeds the env (and FQI's exploration)
    :param cache_dir: cache folder (default :func:`default_cache_dir`)
    :param verbose: 1 prints FQI's learning progress
    :param regenerate: generate afresh even when a verified copy is cached
    :param backend: the building engine, ``"rc"`` or ``"energyplus"`` (part of the cached file's name)
    :param fqi_kwargs: FQI's non-default :class:`~hvac_gym.controllers.FQIController` arguments (``"fqi"``
        only; part of the cached file's name when given)
    :param env_kwargs: extra ``HVACSupermarketEnv`` arguments (part of the cached file's name)
    """
    c = _check_controller(controller)
    fqi_kwargs = dict(fqi_kwargs or {})
    path = cache_path(zone, c, year, seed, cache_dir, backend, fqi_kwargs, **env_kwargs)
    with cache_lock(path):
        return _generate_locked(
            path, zone, c, year, seed, cache_dir, verbose, regenerate, backend, fqi_kwargs, **env_kwargs
        )


def _generate_locked(
    path: Path, zone, c, year, seed, cache_dir, verbose, regenerate, backend, fqi_kwargs, **env_kwargs
):
    if not regenerate:
        ds = _load_verified(path)
        if ds is not None:
            return ds
        default = cache_path(zone, c, year, seed, None, backend, fqi_kwargs, **env_kwargs)
        ds = _load_verified(default) if cache_dir is not None and default != path else None
        if ds is not None:  # already generated (and verified) in the default cache: reuse it
            ds.save(path)
            write_checksum(path)
            agent = default.with_suffix(AGENT_SUFFIX)
            if c == "fqi" and agent.exists():
                with atomic_write(path.with_suffix(AGENT_SUFFIX)) as tmp:
                    shutil.copyfile(agent, tmp)
            return ds
    t0 = time.perf_counter()
    if c == "fqi":
        agent, data, env = train_fqi(zone, year, seed, fqi_kwargs, verbose, backend, **env_kwargs)
    else:
        env = make_env(backend, zone=zone, year=year, **env_kwargs)
        agent = PIConstController()
        data = rollout(env, agent, learn=False, seed=seed)
    env.close()
    m12, m6 = half_year_means(data["episode_returns"], data["episode_dates"])
    metadata = {
        "env_id": env_id(backend),
        "backend": backend,
        "env_kwargs": {"zone": zone, "year": int(year), **{k: _jsonable(v) for k, v in env_kwargs.items()}},
        "zone": zone,
        "year": int(year),
        "controller": c,
        "seed": int(seed),
        **({"fqi_kwargs": {k: _jsonable(v) for k, v in fqi_kwargs.items()}} if fqi_kwargs else {}),
        "n_episodes": len(data["episode_returns"]),
        "behavior_return_12m": m12,
        "behavior_return_6m": None if np.isnan(m6) else m6,
        "behavior_score": m12,
        "episode_returns": [float(x) for x in data["episode_returns"]],
        "episode_dates": [d.isoformat() for d in data["episode_dates"]],
        "observation_names": list(OBSERVATION_NAMES),
        "action_names": list(ACTION_NAMES),
        "n_actions": N_ACTIONS,
        "generated_utc": dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "generation_seconds": round(time.perf_counter() - t0, 1),
        "hvac_dataset_version": DATASET_VERSION,
    }
    ds = _wrap(data, metadata, env)
    path.parent.mkdir(parents=True, exist_ok=True)
    if c == "fqi":  # the agent first: a dataset whose checksum is written always has its agent
        agent_path = fqi_agent_path(zone, year, seed, cache_dir, backend, fqi_kwargs, **env_kwargs)
        with atomic_write(agent_path) as tmp:
            agent.save(tmp)
    ds.save(path)
    write_checksum(path)
    return ds


def dataset_action_counts(ds) -> dict:
    """Action counts per time-step of the day, split by season, of a dataset (thesis Figs 5.2-5.5):
    ``{"winter": (15, 50) array, "summer": (15, 50) array}``."""
    obs = np.asarray(ds.observations if hasattr(ds, "observations") else ds["observations"])
    act = np.asarray(ds.actions if hasattr(ds, "actions") else ds["actions"])
    return season_action_counts(obs[:, I_SEASON] > 0.5, np.rint(obs[:, I_TIMESTEP]).astype(int), act)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="hvac-datasets", description="Generate the thesis's HVAC datasets.")
    p.add_argument("--zone", nargs="+", default=["E", "B"], choices=["E", "B"])
    p.add_argument("--controller", nargs="+", default=list(CONTROLLERS), choices=list(CONTROLLERS))
    p.add_argument("--year", type=int, default=2016)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--cache-dir", default=None, help="cache directory (default $SB3_OFFLINE_CACHE/hvac)")
    p.add_argument("--out-dir", default=None, help="also write hvac-<zone>-<controller>-<year>-v0.npz here")
    p.add_argument("--backend", default="rc", choices=sorted(BACKENDS), help="building engine (default rc)")
    args = p.parse_args(argv)
    for z in args.zone:
        for c in args.controller:
            t0 = time.perf_counter()
            ds = generate_dataset(z, c, args.year, args.seed, args.cache_dir, verbose=1, backend=args.backend)
            md = ds.metadata
            line = (
                f"{z} {c} {args.year}: {len(ds.rewards)} transitions, behaviour return "
                f"12m {md['behavior_return_12m']:.2f} / 6m {md['behavior_return_6m'] or float('nan'):.2f} "
                f"({time.perf_counter() - t0:.1f} s)"
            )
            if args.out_dir:
                tag = "" if args.backend == "rc" else f"-{args.backend}"
                out = Path(args.out_dir) / f"hvac-{z}-{c}-{args.year}{tag}-v0.npz"
                out.parent.mkdir(parents=True, exist_ok=True)
                ds.save(out)
                line += f" -> {out}"
            print(line)
    return 0


__all__ = [
    "CONTROLLERS",
    "N_DAY_STEPS",
    "cache_path",
    "dataset_action_counts",
    "default_cache_dir",
    "generate_dataset",
    "half_year_means",
    "load_fqi_agent",
    "main",
    "make_controller",
    "rollout",
    "season_action_counts",
    "train_fqi",
]

if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
