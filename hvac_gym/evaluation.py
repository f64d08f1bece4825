"""Evaluation through a test year (thesis section 6.2): mean episode return over 12 months and over
the last six months, per-episode returns, and per-time-step action counts for the heatmaps.

``policy`` may be

* an SB3 model (``model.predict(obs, deterministic=True[, action_masks=mask])``),
* any callable ``obs -> action`` (e.g. :class:`~hvac_gym.controllers.PIConstController`),
* an :class:`~hvac_gym.controllers.FQIController`, which by default keeps learning online while it
  acts (epsilon ``fqi_epsilon``, refits as in training): the thesis's FQI baseline "is let to act
  and simultaneously train during the testing episodes" (section 6.2.1),
* the strings ``"pi-const"`` or ``"fqi"`` (the FQI agent trained online through 2016, from the
  dataset cache).

With ``finetune={...}`` the SB3 model is fine-tuned online while it runs (TD4-BC-FT / FTC):
``model.finetune(env, total_timesteps=<steps of the year>, **finetune, callback=...)`` on a
``Monitor``-wrapped env; returns are those the agent obtained while fine-tuning.
"""

from __future__ import annotations

import copy
import datetime as dt
import inspect
from dataclasses import dataclass, field

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor

from sb3_offline.common.progress import ProgressLog

from .calendar import day_dates, episode_steps, half_year_means
from .controllers import FQIController, PIConstController
from .env import ACTION_NAMES, I_SEASON, I_TIMESTEP, N_ACTIONS, HVACSupermarketEnv
from .offline.datasets import N_DAY_STEPS, load_fqi_agent, season_action_counts

N_TIMESTEPS = N_DAY_STEPS  # time-steps of a full opening day (07:30-20:00)


@dataclass
class YearResult:
    zone: str
    year: int
    returns: np.ndarray  # per-episode returns
    episode_dates: list  # datetime.date per episode
    mean_12m: float
    mean_6m: float
    action_counts: dict = field(default_factory=dict)  # "winter"/"summer" -> (15, 50) int array
    kpis: dict = field(default_factory=dict)  # yearly totals (kWh, EUR, K h)

    def summary(self) -> str:
        n = len(self.returns)
        return f"zone {self.zone} {self.year}: 12m {self.mean_12m:.2f}  6m {self.mean_6m:.2f}  ({n} episodes)"


def _predictor(policy):
    """A function (obs, mask) -> action for an SB3 model or a callable."""
    if hasattr(policy, "predict") and not isinstance(policy, PIConstController | FQIController):
        try:
            takes_mask = "action_masks" in inspect.signature(policy.predict).parameters
        except (TypeError, ValueError):
            takes_mask = False
        if takes_mask:
            return lambda o, m: int(np.asarray(policy.predict(o, deterministic=True, action_masks=m)[0]).item())
        return lambda o, m: int(np.asarray(policy.predict(o, deterministic=True)[0]).item())
    if callable(policy):
        return lambda o, m: int(policy(o))
    raise TypeError(f"policy must be an SB3 model, a callable obs -> action or 'pi-const'/'fqi', got {policy!r}")


def policy_label(policy) -> str:
    """Short name of a policy for progress lines: ``"PI-CONST"``, ``"FQI"``, the model class or function name
    (of the wrapped policy for a wrapper that keeps it as ``.model`` or ``.controller``)."""
    for attr in ("model", "controller"):
        inner = getattr(policy, attr, None)
        if inner is not None and (hasattr(inner, "predict") or callable(inner)):
            policy = inner
            break
    if isinstance(policy, PIConstController):
        return "PI-CONST"
    if isinstance(policy, FQIController):
        return "FQI"
    if hasattr(policy, "predict"):
        return type(policy).__name__
    return getattr(policy, "__name__", type(policy).__name__)


def _result(zone, year, returns, dates, steps: list, kpis) -> YearResult:
    """``steps``: ``(winter, time-step of the day, action requested)`` of every step, for the action counts."""
    winter, timesteps, actions = (np.asarray(column) for column in zip(*steps)) if steps else ([], [], [])
    counts = season_action_counts(winter, timesteps, actions)
    r = np.asarray(returns, dtype=float)
    mean_12m, mean_6m = half_year_means(r, dates)
    return YearResult(
        zone=zone,
        year=year,
        returns=r,
        episode_dates=list(dates),
        mean_12m=mean_12m,
        mean_6m=mean_6m,
        action_counts=counts,
        kpis=kpis,
    )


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
    **env_kwargs,
) -> YearResult:
    """Run ``policy`` through the opening days of ``year`` (see the module docstring)."""
    if isinstance(policy, str):
        name = policy.lower().replace("_", "-")
        if name == "pi-const":
            policy = PIConstController()
        elif name == "fqi":
            policy = load_fqi_agent(zone, 2016, seed, cache_dir, **env_kwargs)
        else:
            raise ValueError(f"unknown policy name {policy!r}: expected 'pi-const' or 'fqi'")
    env = HVACSupermarketEnv(zone=zone, year=year, **env_kwargs)
    if finetune is not None:
        return _evaluate_finetune(policy, env, finetune, seed, n_episodes)
    learn = isinstance(policy, FQIController) and fqi_online
    if learn:
        policy = copy.deepcopy(policy)
        policy.epsilon = policy.epsilon_start = fqi_epsilon
        act = policy.act
    else:
        pred = _predictor(policy)
    steps: list = []  # (winter, time-step of the day, action requested) per step
    returns, dates = [], []
    kpi = {"electric_kwh": 0.0, "gas_kwh": 0.0, "cost_eur": 0.0, "comfort_violation_kh": 0.0}
    n_ep = len(env.episode_days) if n_episodes is None else min(n_episodes, len(env.episode_days))
    what = "running and learning" if learn else "evaluating"
    progress = ProgressLog(n_ep, f"{what} {policy_label(policy)} on zone {zone} {year}", unit="days")
    obs, info = env.reset(seed=seed)
    for ep in range(n_ep):
        if ep:
            progress.update()
            obs, info = env.reset()
        mask = info["action_mask"]
        winter = bool(obs[I_SEASON] > 0.5)
        dates.append(env.current_date)
        ret, done = 0.0, False
        while not done:
            a = act(obs, mask) if learn else pred(obs, mask)
            ts = int(round(float(obs[I_TIMESTEP])))
            nobs, r, term, trunc, info = env.step(a)
            steps.append((winter, ts, info["action_requested"]))
            for k in kpi:
                kpi[k] += info[k]
            if learn:
                policy.observe(obs, a, r, nobs, term or trunc, info["action_mask"])
            ret += r
            done = term or trunc
            obs, mask = nobs, info["action_mask"]
        returns.append(ret)
        if learn:
            policy.end_episode()
    progress.update()
    progress.close()
    return _result(zone, year, returns, dates, steps, kpi)


def _evaluate_finetune(model, env: HVACSupermarketEnv, finetune: dict, seed: int, n_episodes=None) -> YearResult:
    if not hasattr(model, "finetune"):
        raise TypeError("finetune=... needs a model with a .finetune(env, total_timesteps, ...) method")
    days = env.episode_days if n_episodes is None else env.episode_days[:n_episodes]
    total = sum(episode_steps(day_dates(env.year)[d]) for d in days)
    steps: list = []  # (winter, time-step of the day, action requested) per step
    kpi = {"electric_kwh": 0.0, "gas_kwh": 0.0, "cost_eur": 0.0, "comfort_violation_kh": 0.0}
    dates: list = []
    progress = ProgressLog(
        len(days), f"fine-tuning {policy_label(model)} on zone {env.zone} {env.year} ({total} steps)", unit="days"
    )

    class _Recorder(BaseCallback):
        def _on_step(self) -> bool:
            for info in self.locals.get("infos", []):
                if "action_requested" not in info:
                    continue
                steps.append((info["winter"], info["timestep"], info["action_requested"]))
                for k in kpi:
                    kpi[k] += info[k]
                date = dt.date.fromisoformat(info["date"])
                if info["timestep"] == 1:
                    dates.append(date)
                if info["timestep"] == episode_steps(date):
                    progress.update()
            return True

    env.reset(seed=seed)  # seeds the forecast error ...
    env.rewind()  # ... and the fine-tuning loop's own first reset() starts on the first day
    mon = Monitor(env)
    kwargs = dict(finetune)
    kwargs.pop("total_timesteps", None)
    with progress:
        model.finetune(mon, total_timesteps=total, callback=_Recorder(), **kwargs)
    returns = list(mon.get_episode_rewards())
    dates = dates[: len(returns)]
    return _result(env.zone, env.year, returns, dates, steps, kpi)


def plot_action_heatmaps(result: YearResult, path=None, title: str | None = None):
    """Thesis-style heatmaps (action x time-step of the day, winter | summer); returns the figure (a plain
    :class:`matplotlib.figure.Figure`: no pyplot state, no backend switch)."""
    from matplotlib.figure import Figure  # plotting only: kept out of ``import hvac_gym.evaluation``

    fig = Figure(figsize=(14, 5))
    axes = fig.subplots(1, 2, sharey=True)
    for ax, season in zip(axes, ("winter", "summer"), strict=True):
        c = result.action_counts[season]
        im = ax.imshow(c, aspect="auto", origin="lower", cmap="viridis", extent=(0.5, N_TIMESTEPS + 0.5, -0.5, 14.5))
        ax.set_title(f"{season}")
        ax.set_xlabel("time-step of the day")
        fig.colorbar(im, ax=ax, label="count")
    axes[0].set_yticks(range(N_ACTIONS))
    axes[0].set_yticklabels([f"{i}: {n}" for i, n in enumerate(ACTION_NAMES)], fontsize=7)
    fig.suptitle(title or f"zone {result.zone} {result.year}: actions per time-step")
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=100)
    return fig
