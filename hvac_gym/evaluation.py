"""Evaluation through a test year (thesis section 6.2) and the one episode loop of ``hvac_gym``.

:func:`evaluate_year` reports the mean episode return over 12 months and over the last six months, the
per-episode returns split into their energy and comfort parts, the year's KPIs (BOPTEST-style: thermal
discomfort K h, energy by carrier kWh, cost EUR, peak power kW), per-time-step action counts for the
heatmaps, and a "controllable" figure: the policy's return minus those of the best and of the worst
constant policies (how much a controller gains over a fixed thermostat, and the spread of the return that
control can move). ``backend="rc"`` (default) or ``"energyplus"`` picks the building engine.

``policy`` may be

* an SB3 model (``model.predict(obs, deterministic=True[, action_masks=mask])``),
* any callable ``obs -> action`` (e.g. :class:`~hvac_gym.controllers.PIConstController`),
* an :class:`~hvac_gym.controllers.FQIController`, which by default keeps learning online while it
  acts (epsilon ``fqi_epsilon``, refits as in training): the thesis's FQI baseline "is let to act
  and simultaneously train during the testing episodes" (section 6.2.1),
* a name: ``"pi-const"`` (the PI-CONST rule with :class:`~hvac_gym.controllers.PIConstController`'s default
  actions), or a name registered with :func:`register_policy` or in the entry-point group
  ``hvac_gym.policies`` (``"fqi"``: the FQI agent trained online through 2016, from the dataset cache of
  :mod:`hvac_gym.offline.datasets`, loaded only when that name is asked for).

A policy with ``act(obs, mask)``, ``observe(obs, action, reward, next_obs, done, next_mask)`` and
``end_episode()`` (the learning protocol of :class:`~hvac_gym.controllers.FQIController`) keeps learning
while it acts unless ``fqi_online=False``.

With ``finetune={...}`` the SB3 model is fine-tuned online while it runs (TD4-BC-FT / FTC):
``model.finetune(env, total_timesteps=<steps of the year>, **finetune, callback=...)``; returns are those
the agent obtained while fine-tuning.

This module imports neither ``sb3_offline`` nor SB3 (nor torch, nor :mod:`hvac_gym.controllers`): progress
goes to the stdlib logger ``"hvac_gym"``.
"""

from __future__ import annotations

import copy
import datetime as dt
import importlib.metadata
import inspect
import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .backends import check_backend, make_env
from .calendar import day_dates, episode_steps, half_year_means, is_winter
from .env import I_SEASON, I_TIMESTEP, HVACSupermarketEnv
from .results import (  # the names of the results, re-exported
    N_DAY_STEPS,  # noqa: F401
    N_TIMESTEPS,  # noqa: F401
    PEAK_KPIS,  # noqa: F401
    YearResult,
    season_action_counts,  # noqa: F401
    year_kpis,  # noqa: F401
    year_result,
)
from .schema import pi_const_policy

logger = logging.getLogger("hvac_gym")

#: the constant policies of the "controllable" figure: one winter action (set points 15-18 C or only
#: ventilation) and one summer action (set points 24-26 C or only ventilation), held all day every day
WINTER_CONSTANTS = tuple(range(0, 8))
SUMMER_CONSTANTS = tuple(range(8, 14))


# ---------------------------------------------------------------------------------------------- progress
#: s, least time between two progress lines (0: a line per episode)
PROGRESS_INTERVAL_S = 10.0


class _Progress:
    """Progress lines (days done, rate, ETA) on the ``"hvac_gym"`` logger, at most one per
    :data:`PROGRESS_INTERVAL_S`, plus a start and an end line.

    :param total: days to run
    :param what: the label that starts every line
    """

    def __init__(self, total: int, what: str):
        self.total, self.what, self.done = total, what, 0
        self.t0 = self.last = time.perf_counter()
        logger.info(f"{what}: started ({total} days)")

    def update(self, n: int = 1) -> None:
        self.done += n
        now = time.perf_counter()
        if now - self.last >= PROGRESS_INTERVAL_S and self.done < self.total:
            self.last = now
            rate = self.done / max(now - self.t0, 1e-9)
            eta = (self.total - self.done) / rate
            pct = 100.0 * self.done / max(self.total, 1)
            logger.info(f"{self.what}: {self.done}/{self.total} days ({pct:.1f}%), {rate:.2f} days/s, ETA {eta:.0f} s")

    def close(self) -> None:
        logger.info(f"{self.what}: done, {self.done} days in {time.perf_counter() - self.t0:.1f} s")


# ---------------------------------------------------------------------------------------------- the loop
@dataclass
class EpisodeLog:
    """What :func:`run_episodes` saw: per episode its return, date and KPIs (``info["kpis"]``)."""

    returns: list = field(default_factory=list)
    dates: list = field(default_factory=list)
    kpis: list = field(default_factory=list)


def run_episode(env: HVACSupermarketEnv, act: Callable, obs, mask=None, on_step: Callable | None = None) -> tuple:
    """Step ``env`` from ``obs`` (just reset) to the end of its episode.

    :param env: an HVACSupermarket env (either backend)
    :param act: ``act(obs, mask) -> action``
    :param obs: the observation after the reset
    :param mask: its action mask (default: ``env.action_masks()``)
    :param on_step: ``on_step(obs, mask, action, reward, next_obs, done, info)`` after every step
    :return: ``(episode return, info of the last step)`` (``info["kpis"]``: the episode's KPIs)
    """
    if mask is None:
        mask = env.action_masks()
    ret, done, info = 0.0, False, {}
    while not done:
        a = act(obs, mask)
        nobs, r, term, trunc, info = env.step(a)
        done = term or trunc
        if on_step is not None:
            on_step(obs, mask, a, r, nobs, done, info)
        ret += r
        obs, mask = nobs, info["action_mask"]
    return ret, info


def run_episodes(
    env: HVACSupermarketEnv,
    act: Callable,
    n_episodes: int | None = None,
    seed: int = 0,
    on_step: Callable | None = None,
    on_episode_end: Callable | None = None,
    what: str = "",
) -> EpisodeLog:
    """The episode loop: ``reset(seed=seed)``, then one episode per opening day of the period in order.

    :param env: an HVACSupermarket env (either backend)
    :param act: ``act(obs, mask) -> action``
    :param n_episodes: episodes to run (default: every opening day of the env's period)
    :param seed: seed of the first reset
    :param on_step: ``on_step(obs, mask, action, reward, next_obs, done, info)`` after every step
    :param on_episode_end: ``on_episode_end(episode_index)`` after every episode
    :param what: label of the progress lines (logger ``"hvac_gym"``); empty: no progress lines
    """
    n_ep = len(env.episode_days) if n_episodes is None else min(n_episodes, len(env.episode_days))
    progress = _Progress(n_ep, what) if what else None
    log = EpisodeLog()
    obs, info = env.reset(seed=seed)
    for ep in range(n_ep):
        if ep:
            obs, info = env.reset()
        mask = info["action_mask"]
        log.dates.append(env.current_date)
        ret, info = run_episode(env, act, obs, mask, on_step)
        log.returns.append(ret)
        log.kpis.append(info["kpis"])
        if on_episode_end is not None:
            on_episode_end(ep)
        if progress is not None:
            progress.update()
    if progress is not None:
        progress.close()
    return log


# ---------------------------------------------------------------------------------------------- policies
#: policy name -> ``loader(zone, seed, cache_dir, backend, **env_kwargs) -> policy`` (see register_policy)
POLICY_LOADERS: dict[str, Callable] = {}
#: entry-point group of named policies, loaded on first use of their name (``fqi``: hvac_gym.offline.datasets)
POLICY_ENTRY_POINTS = "hvac_gym.policies"


def register_policy(name: str, loader: Callable) -> None:
    """Make ``evaluate_year(name, ...)`` load a policy with ``loader(zone, seed, cache_dir, backend, **env_kwargs)``.

    :param name: the policy's name (lower case, ``-`` for ``_``)
    :param loader: the function returning the policy
    """
    POLICY_LOADERS[name.lower().replace("_", "-")] = loader


def _resolve_policy(policy, zone: str, seed: int, cache_dir, backend: str, env_kwargs: dict):
    if not isinstance(policy, str):
        return policy
    name = policy.lower().replace("_", "-")
    if name == "pi-const":
        return pi_const
    if name not in POLICY_LOADERS:  # plugins: the entry-point group "hvac_gym.policies" (setup.cfg: "fqi")
        for ep in importlib.metadata.entry_points(group=POLICY_ENTRY_POINTS):
            if ep.name == name:
                register_policy(name, ep.load())
    if name in POLICY_LOADERS:
        return POLICY_LOADERS[name](zone, seed, cache_dir, backend, **env_kwargs)
    raise ValueError(f"unknown policy name {policy!r}: expected 'pi-const' or one of {sorted(POLICY_LOADERS)}")


def pi_const(obs) -> int:
    """The PI-CONST rule: the unit off in the 30-minute windows at the start and the end of the day, else the
    season's constant set point (17.0 C / 25.0 C: the default actions of
    :class:`~hvac_gym.controllers.PIConstController` and of the env's reference run;
    :func:`hvac_gym.schema.pi_const_action`)."""
    return pi_const_policy(obs)


def _learns(policy) -> bool:
    """Whether ``policy`` offers the online-learning protocol (``act``, ``observe``, ``end_episode``)."""
    return all(callable(getattr(policy, n, None)) for n in ("act", "observe", "end_episode"))


def _predictor(policy):
    """A function (obs, mask) -> action for a callable ``obs -> action`` or an SB3 model (``predict``)."""
    if callable(policy):
        return lambda o, m: int(policy(o))
    if hasattr(policy, "predict"):
        try:
            takes_mask = "action_masks" in inspect.signature(policy.predict).parameters
        except (TypeError, ValueError):
            takes_mask = False
        if takes_mask:
            return lambda o, m: int(np.asarray(policy.predict(o, deterministic=True, action_masks=m)[0]).item())
        return lambda o, m: int(np.asarray(policy.predict(o, deterministic=True)[0]).item())
    raise TypeError(f"policy must be an SB3 model, a callable obs -> action or a policy name, got {policy!r}")


def policy_label(policy) -> str:
    """Short name of a policy for progress lines: its ``label`` attribute (the controllers': ``"PI-CONST"``,
    ``"FQI"``), else the model class or function name (of the wrapped policy for a wrapper that keeps it as
    ``.model`` or ``.controller``)."""
    for attr in ("model", "controller"):
        inner = getattr(policy, attr, None)
        if inner is not None and (hasattr(inner, "predict") or callable(inner)):
            policy = inner
            break
    if policy is pi_const:
        return "PI-CONST"
    label = getattr(type(policy), "label", None)
    if isinstance(label, str):
        return label
    if hasattr(policy, "predict"):
        return type(policy).__name__
    return getattr(policy, "__name__", type(policy).__name__)


class ConstantPolicy:
    """Hold one winter action and one summer action all day (no turn-off windows).

    :param winter_action: action on winter days (0-7)
    :param summer_action: action on summer days (8-13)
    """

    def __init__(self, winter_action: int, summer_action: int):
        if winter_action not in WINTER_CONSTANTS or summer_action not in SUMMER_CONSTANTS:
            raise ValueError(
                f"ConstantPolicy needs a winter action in {WINTER_CONSTANTS} and a summer action in "
                f"{SUMMER_CONSTANTS}, got ({winter_action}, {summer_action})"
            )
        self.winter_action, self.summer_action = winter_action, summer_action

    def __call__(self, obs) -> int:
        return self.winter_action if obs[I_SEASON] > 0.5 else self.summer_action

    def __repr__(self) -> str:
        return f"ConstantPolicy({self.winter_action}, {self.summer_action})"


# ---------------------------------------------------------------------------------------------- constants
_CONSTANT_CACHE: dict = {}


def _constant_log(pair: tuple, zone: str, year: int, seed: int, n_episodes, backend: str, env_kwargs: dict):
    env = make_env(backend, zone=zone, year=year, **env_kwargs)
    pol = ConstantPolicy(*pair)
    try:
        return run_episodes(env, lambda o, m: pol(o), n_episodes, seed)
    finally:
        env.close()


def constant_policy_baselines(
    zone: str, year: int = 2017, seed: int = 0, n_episodes: int | None = None, backend: str = "rc", **env_kwargs
) -> dict:
    """The best and the worst constant policy (:class:`ConstantPolicy`) by the 12-month mean return.

    Eight runs cover every winter action (:data:`WINTER_CONSTANTS`) and every summer action
    (:data:`SUMMER_CONSTANTS`) (run ``k`` pairs winter action ``k`` with summer action ``min(8 + k, 13)``); the
    best (worst) pair is the best (worst) winter action by its winter days' returns with the best (worst)
    summer action by its summer days' returns, and that pair is then run through the year once more, so the
    reported returns are those of real runs. Results are cached in the process per configuration.

    :param zone: ``"E"`` or ``"B"``
    :param year: the test year
    :param seed: reset seed (as the evaluated policy's)
    :param n_episodes: episodes per run (default: the whole period)
    :param backend: ``"rc"`` or ``"energyplus"``
    :param env_kwargs: env arguments (as the evaluated policy's)
    :return: ``{"best": {...}, "worst": {...}}``, each with ``winter_action``, ``summer_action``, ``mean_12m``,
        ``mean_6m``
    """
    key = (zone, year, seed, n_episodes, backend, json.dumps(env_kwargs, sort_keys=True, default=repr))
    if key in _CONSTANT_CACHE:
        return copy.deepcopy(_CONSTANT_CACHE[key])
    cfg = (zone, year, seed, n_episodes, backend, env_kwargs)
    winter_score = dict.fromkeys(WINTER_CONSTANTS, 0.0)
    summer_score = dict.fromkeys(SUMMER_CONSTANTS, 0.0)
    logs = {}
    for k, w in enumerate(WINTER_CONSTANTS):
        pair = (w, min(SUMMER_CONSTANTS[0] + k, SUMMER_CONSTANTS[-1]))
        log = logs[pair] = _constant_log(pair, *cfg)
        for d, r in zip(log.dates, log.returns, strict=True):
            if is_winter(zone, d):
                winter_score[pair[0]] += r
            elif k < len(SUMMER_CONSTANTS):  # the later runs repeat summer action 13
                summer_score[pair[1]] += r
    out = {}
    for name, pick in (("best", max), ("worst", min)):
        pair = (pick(winter_score, key=winter_score.get), pick(summer_score, key=summer_score.get))
        log = logs.get(pair) or _constant_log(pair, *cfg)
        logs[pair] = log
        m12, m6 = half_year_means(np.asarray(log.returns, dtype=float), log.dates)
        out[name] = {"winter_action": pair[0], "summer_action": pair[1], "mean_12m": m12, "mean_6m": m6}
    _CONSTANT_CACHE[key] = copy.deepcopy(out)
    return out


def _controllable(result: YearResult, baselines: dict) -> dict:
    best, worst = baselines["best"], baselines["worst"]
    return {
        "best_constant": best,
        "worst_constant": worst,
        "vs_best_12m": result.mean_12m - best["mean_12m"],
        "vs_worst_12m": result.mean_12m - worst["mean_12m"],
        "vs_best_6m": result.mean_6m - best["mean_6m"],
        "vs_worst_6m": result.mean_6m - worst["mean_6m"],
    }


# ---------------------------------------------------------------------------------------------- evaluate
def evaluate_year(
    policy,
    zone: str,
    year: int = 2017,
    finetune: dict | None = None,
    seed: int = 0,
    fqi_online: bool = True,
    fqi_epsilon: float = 0.02,
    n_episodes: int | None = None,
    cache_dir=None,
    backend: str = "rc",
    controllable: bool | None = None,
    **env_kwargs,
) -> YearResult:
    """Run ``policy`` through the opening days of ``year`` (see the module docstring).

    :param policy: an SB3 model, a callable ``obs -> action``, an FQIController or a policy name
    :param zone: ``"E"`` or ``"B"``
    :param year: the test year
    :param finetune: fine-tune the model online while it runs, with these ``finetune`` arguments
    :param seed: seed of the first reset
    :param fqi_online: an FQIController keeps learning while it acts
    :param fqi_epsilon: its exploration rate while it does
    :param n_episodes: evaluate only the first ``n_episodes`` days
    :param cache_dir: dataset cache of named policies (``"fqi"``)
    :param backend: ``"rc"`` or ``"energyplus"``
    :param controllable: also run the constant policies and report ``result.controllable`` (default: on for
        ``"rc"``, off for ``"energyplus"``, where 10 extra runs of the period take ~10 minutes)
    :param env_kwargs: env arguments
    """
    check_backend(backend)
    policy = _resolve_policy(policy, zone, seed, cache_dir, backend, env_kwargs)
    env = make_env(backend, zone=zone, year=year, **env_kwargs)
    try:
        if finetune is not None:
            result = _evaluate_finetune(policy, env, finetune, seed, n_episodes, backend)
        else:
            result = _evaluate(policy, env, seed, n_episodes, fqi_online, fqi_epsilon, backend)
    finally:
        env.close()
    if controllable is None:
        controllable = backend == "rc"
    if controllable:
        base = constant_policy_baselines(zone, year, seed, n_episodes, backend, **env_kwargs)
        result.controllable = _controllable(result, base)
    return result


def _evaluate(policy, env, seed, n_episodes, fqi_online, fqi_epsilon, backend) -> YearResult:
    learn = fqi_online and _learns(policy)
    if learn:
        policy = copy.deepcopy(policy)
        policy.epsilon = policy.epsilon_start = fqi_epsilon
        act = policy.act
    else:
        act = _predictor(policy)
    steps: list = []  # (winter, time-step of the day, action requested) per step

    def on_step(obs, mask, a, r, nobs, done, info):
        steps.append((bool(obs[I_SEASON] > 0.5), int(round(float(obs[I_TIMESTEP]))), info["action_requested"]))
        if learn:
            policy.observe(obs, a, r, nobs, done, info["action_mask"])

    what = "running and learning" if learn else "evaluating"
    log = run_episodes(
        env,
        act,
        n_episodes,
        seed,
        on_step,
        (lambda ep: policy.end_episode()) if learn else None,
        f"{what} {policy_label(policy)} on zone {env.zone} {env.year}",
    )
    return year_result(env.zone, env.year, log, steps, backend)


def _evaluate_finetune(model, env: HVACSupermarketEnv, finetune: dict, seed: int, n_episodes, backend) -> YearResult:
    if not hasattr(model, "finetune"):
        raise TypeError("finetune=... needs a model with a .finetune(env, total_timesteps, ...) method")
    days = env.episode_days if n_episodes is None else env.episode_days[:n_episodes]
    total = sum(episode_steps(day_dates(env.year)[d]) for d in days)
    steps: list = []  # (winter, time-step of the day, action requested) per step
    log = EpisodeLog()
    progress = _Progress(len(days), f"fine-tuning {policy_label(model)} on zone {env.zone} {env.year} ({total} steps)")

    def record(locals_: dict, globals_: dict) -> bool:
        """SB3 callback (a callable is wrapped in SB3's ``ConvertCallback``): records the steps' infos."""
        for info in locals_.get("infos", []):
            if "action_requested" not in info:
                continue
            steps.append((info["winter"], info["timestep"], info["action_requested"]))
            if info["timestep"] == 1:
                log.dates.append(dt.date.fromisoformat(info["date"]))
            if "kpis" in info:
                log.kpis.append(info["kpis"])
                log.returns.append(info["kpis"]["return"])
                progress.update()
        return True

    env.reset(seed=seed)  # seeds the forecast error ...
    env.rewind()  # ... and the fine-tuning loop's own first reset() starts on the first day
    kwargs = dict(finetune)
    kwargs.pop("total_timesteps", None)
    model.finetune(env, total_timesteps=total, callback=record, **kwargs)
    progress.close()
    log.dates = log.dates[: len(log.returns)]
    return year_result(env.zone, env.year, log, steps, backend)
