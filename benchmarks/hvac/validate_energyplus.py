"""Validation of the fast RC model against EnergyPlus (issue 12, section 2).

For 2017, zones E and B, PI-CONST and three constant-set-point policies, both engines run the same
opening-hours year with the same weather, prices and actions. EnergyPlus is the reference ("measured"
in ASHRAE Guideline 14 terms). Compared:

* hourly Sales temperature during the controlled hours (means of the four 15-minute values);
* daily gas and electricity of the Sales unit during the controlled hours (the RC backend does not
  report the night);
* the Sales temperature in the opening hours 07:00-09:00 (the 15-minute values at the end of the steps from
  07:30 to 09:00, the episode starting at 07:30): the morning that the comfort term scores most;
* the mean episode return of each policy on each engine, and per month the mean per episode of its comfort and
  energy terms.

Statistics (ASHRAE Guideline 14-2014, clause 5.2.11, with p = 1):
``CV(RMSE) = sqrt(sum((m - s)^2) / (n - 1)) / mean(m)`` and ``NMBE = sum(m - s) / ((n - 1) * mean(m))`` in %,
``m`` = EnergyPlus, ``s`` = RC. Hourly calibration targets: CV(RMSE) <= 30 %, |NMBE| <= 10 %.

Usage::

    python benchmarks/hvac/validate_energyplus.py [--zones E B] [--days N] [--out DIR] [--energyplus-cache DIR]

Writes ``validation_energyplus.{json,md}`` and ``validation_energyplus_<zone>.png`` to ``--out`` (default
``benchmarks/hvac/results``; the committed validation of ``docs/hvac_validation.md`` is in
``benchmarks/hvac/results/hvac_validation``). Returns are recomputed from each trace's cost and Sales
temperature under the RC env's reward (one comfort rule for both engines).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from hvac_gym.calendar import half_year_means
from hvac_gym.controllers import PIConstController
from hvac_gym.energyplus import HVACSupermarketEplusEnv
from hvac_gym.env import ACTION_NAMES, I_SEASON, HVACSupermarketEnv
from hvac_gym.schema import comfort_penalty

YEAR = 2017
MONTHS = ("Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec")
OPENING_STEPS = 6  # steps ending 07:45 ... 09:00: the 07:00-09:00 window of an episode starting at 07:30
CV_TARGET, NMBE_TARGET = 30.0, 10.0  # %, ASHRAE Guideline 14 hourly calibration criteria


class ConstantSetpoint:
    """Constant seasonal set points all day (no turn-off windows).

    :param winter_action: action index 0..6 used in the heating season.
    :param summer_action: action index 8..12 used otherwise.
    """

    def __init__(self, winter_action: int, summer_action: int):
        self.winter_action = winter_action
        self.summer_action = summer_action

    def __call__(self, obs) -> int:
        return self.winter_action if obs[I_SEASON] > 0.5 else self.summer_action


POLICIES = {
    "PI-CONST": PIConstController(),
    "const 15.0/24.0": ConstantSetpoint(0, 8),
    "const 16.5/25.0": ConstantSetpoint(3, 10),
    "const 18.0/26.0": ConstantSetpoint(6, 12),
}


def run_year(env, policy, days: int | None) -> dict:
    """Roll ``policy`` through the opening days; per-step Sales temperature, energy and reward."""
    n_days = len(env.episode_days) if days is None else min(days, len(env.episode_days))
    t_in, gas, el, rew, day_idx, cost, winter = [], [], [], [], [], [], []
    obs, _ = env.reset(seed=0)
    for k in range(n_days):
        if k:
            obs, _ = env.reset()
        done = False
        while not done:
            obs, r, term, trunc, info = env.step(policy(obs))
            t_in.append(info["T_in"]["Sales"])
            gas.append(info["gas_kwh"])
            el.append(info["electric_kwh"])
            rew.append(r)
            day_idx.append(k)
            cost.append(info["cost_eur"])
            winter.append(info["winter"])
            done = term or trunc
    return {
        "t_in": np.array(t_in),
        "gas": np.array(gas),
        "el": np.array(el),
        "reward": np.array(rew),
        "day": np.array(day_idx),
        "cost": np.array(cost),
        "winter": np.array(winter, dtype=bool),
    }


def returns_12m_6m(trace: dict, env) -> tuple[float, float]:
    """Mean episode return of ``trace`` over the year and from 1 July on (the thesis's 12m / 6m), under the
    reward of ``env`` (its cost weight and comfort bands), recomputed from the recorded cost and Sales
    temperature, so that a cached EnergyPlus trace is scored with the current comfort rule.

    :param trace: a :func:`run_year` trace
    :param env: the RC env of the same zone and year (reward parameters, episode dates)
    """
    r = env.params.reward
    pen = np.array(
        [comfort_penalty(t, r.winter_band if w else r.summer_band)[1] for t, w in zip(trace["t_in"], trace["winter"])]
    )
    rewards = -r.lam * trace["cost"] - pen
    days = np.unique(trace["day"])
    per_day = [rewards[trace["day"] == d].sum() for d in days]
    return half_year_means(per_day, [env.data.dates[env.episode_days[d]] for d in days])


def reward_terms(trace: dict, env) -> np.ndarray:
    """Per-step (energy, comfort) reward terms of ``trace`` under the reward of ``env`` (as
    :func:`returns_12m_6m`, so that a cached EnergyPlus trace is scored with the current rule), shape ``(n, 2)``."""
    r = env.params.reward
    pen = np.array(
        [comfort_penalty(t, r.winter_band if w else r.summer_band)[1] for t, w in zip(trace["t_in"], trace["winter"])]
    )
    return np.stack([-r.lam * trace["cost"], -pen], axis=1)


def monthly_reward_terms(trace: dict, env) -> dict:
    """Per month, the mean per episode of the energy and comfort terms of ``trace`` (``{"Jan": {...}, ...}``)."""
    terms = reward_terms(trace, env)
    month = np.array([env.data.dates[env.episode_days[d]].month for d in trace["day"]])
    out = {}
    for m in range(1, 13):
        sel = month == m
        n = len(np.unique(trace["day"][sel]))
        out[MONTHS[m - 1]] = {"energy": float(terms[sel, 0].sum() / n), "comfort": float(terms[sel, 1].sum() / n)}
    return out


def opening_steps(trace: dict) -> np.ndarray:
    """Boolean mask of the first :data:`OPENING_STEPS` steps of every episode of ``trace``."""
    k = np.concatenate([np.arange((trace["day"] == d).sum()) for d in np.unique(trace["day"])])
    return k < OPENING_STEPS


def _energyplus_year(zone: str, name: str, policy, days: int | None, cache: str | None) -> dict:
    """The EnergyPlus trace of ``policy`` (:func:`run_year`), read from / written to ``cache`` if given."""
    path = None
    if cache is not None:
        os.makedirs(cache, exist_ok=True)
        tag = name.replace(" ", "_").replace("/", "-")
        path = os.path.join(cache, f"{zone}_{tag}_{YEAR}_{'all' if days is None else days}.npz")
        if os.path.exists(path):
            with np.load(path) as f:
                return {k: f[k] for k in f.files}
    env = HVACSupermarketEplusEnv(zone=zone, year=YEAR)
    try:
        trace = run_year(env, policy, days)
    finally:
        env.close()
    if path is not None:
        np.savez(path + ".tmp.npz", **trace)
        os.replace(path + ".tmp.npz", path)
    return trace


def g14(measured: np.ndarray, simulated: np.ndarray) -> dict:
    """CV(RMSE) and NMBE in % (ASHRAE Guideline 14, p = 1) of ``simulated`` against ``measured``."""
    m = np.asarray(measured, dtype=float)
    s = np.asarray(simulated, dtype=float)
    n = len(m)
    mean = m.mean()
    if n < 2 or abs(mean) < 1e-12:
        return {"cv_rmse": float("nan"), "nmbe": float("nan"), "n": n, "mean_measured": float(mean)}
    cv = 100.0 * np.sqrt(((m - s) ** 2).sum() / (n - 1)) / mean
    nmbe = 100.0 * (m - s).sum() / ((n - 1) * mean)
    return {"cv_rmse": float(cv), "nmbe": float(nmbe), "n": n, "mean_measured": float(mean)}


def hourly(x: np.ndarray, day: np.ndarray) -> np.ndarray:
    """Means of consecutive groups of four 15-minute values inside each day (a partial last group kept)."""
    out = []
    for d in np.unique(day):
        v = x[day == d]
        out.extend(v[i : i + 4].mean() for i in range(0, len(v), 4))
    return np.array(out)


def daily(x: np.ndarray, day: np.ndarray) -> np.ndarray:
    return np.array([x[day == d].sum() for d in np.unique(day)])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--zones", nargs="+", default=["E", "B"])
    p.add_argument("--days", type=int, default=None, help="only the first N opening days (quick check)")
    p.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results"))
    p.add_argument(
        "--energyplus-cache",
        default=None,
        help="folder of saved EnergyPlus traces (<zone>_<policy>.npz): read when present, written otherwise. "
        "The EnergyPlus side of these policies does not depend on the RC model's physical parameters, so RC "
        "calibration runs can reuse it",
    )
    args = p.parse_args()
    os.makedirs(args.out, exist_ok=True)
    results = {}
    traces = {}
    for zone in args.zones:
        for name, pol in POLICIES.items():
            t0 = time.perf_counter()
            rc_env = HVACSupermarketEnv(zone=zone, year=YEAR)
            rc = run_year(rc_env, pol, args.days)
            t_rc = time.perf_counter() - t0
            t0 = time.perf_counter()
            ep = _energyplus_year(zone, name, pol, args.days, args.energyplus_cache)
            t_ep = time.perf_counter() - t0
            n_days = int(ep["day"].max()) + 1
            ret_rc, ret_ep = returns_12m_6m(rc, rc_env), returns_12m_6m(ep, rc_env)
            res = {
                "hourly_t_sales": g14(hourly(ep["t_in"], ep["day"]), hourly(rc["t_in"], rc["day"])),
                "daily_gas": g14(daily(ep["gas"], ep["day"]), daily(rc["gas"], rc["day"])),
                "daily_electricity": g14(daily(ep["el"], ep["day"]), daily(rc["el"], rc["day"])),
                "opening_t_sales": g14(ep["t_in"][opening_steps(ep)], rc["t_in"][opening_steps(rc)]),
                "monthly_rc": monthly_reward_terms(rc, rc_env),
                "monthly_energyplus": monthly_reward_terms(ep, rc_env),
                "return_rc": ret_rc[0],
                "return_energyplus": ret_ep[0],
                "return_6m_rc": ret_rc[1],
                "return_6m_energyplus": ret_ep[1],
                "gas_kwh_rc": float(rc["gas"].sum()),
                "gas_kwh_energyplus": float(ep["gas"].sum()),
                "electricity_kwh_rc": float(rc["el"].sum()),
                "electricity_kwh_energyplus": float(ep["el"].sum()),
                "days": n_days,
                "wall_s_rc": round(t_rc, 1),
                "wall_s_energyplus": round(t_ep, 1),
            }
            results[f"{zone} {name}"] = res
            traces[(zone, name)] = (rc, ep)
            print(
                f"{zone} {name}: " + json.dumps({k: v for k, v in res.items() if not isinstance(v, dict)}), flush=True
            )
            print(
                "   T hourly",
                res["hourly_t_sales"],
                "\n   T 07:00-09:00",
                res["opening_t_sales"],
                "\n   gas",
                res["daily_gas"],
                "\n   el",
                res["daily_electricity"],
            )
    with open(os.path.join(args.out, "validation_energyplus.json"), "w") as f:
        json.dump(
            {"year": YEAR, "policies": {k: str(v.__dict__) for k, v in POLICIES.items()}, "results": results},
            f,
            indent=1,
        )
    _write_md(results, os.path.join(args.out, "validation_energyplus.md"))
    _plot(traces, args.out)


def _fmt(st: dict) -> str:
    return f"{st['cv_rmse']:.1f} / {st['nmbe']:+.1f}"


def _write_md(results: dict, path: str) -> None:
    lines = [
        f"# RC model vs EnergyPlus, {YEAR} (EnergyPlus = reference)",
        "",
        "CV(RMSE) / NMBE in % (ASHRAE Guideline 14, p = 1; hourly targets <= 30 % / within +-10 %).",
        "Energy: Sales unit, controlled hours only. Return: mean episode return.",
        "",
        "| zone, policy | hourly T_sales | T_sales 07:00-09:00 | daily gas | daily electricity | 12m return RC / E+ |"
        " 6m return RC / E+ | gas kWh RC / E+ | electricity kWh RC / E+ |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for k, r in results.items():
        lines.append(
            f"| {k} | {_fmt(r['hourly_t_sales'])} | {_fmt(r['opening_t_sales'])} | {_fmt(r['daily_gas'])} | "
            f"{_fmt(r['daily_electricity'])} | "
            f"{r['return_rc']:.2f} / {r['return_energyplus']:.2f} | "
            f"{r['return_6m_rc']:.2f} / {r['return_6m_energyplus']:.2f} | "
            f"{r['gas_kwh_rc']:.0f} / {r['gas_kwh_energyplus']:.0f} | "
            f"{r['electricity_kwh_rc']:.0f} / {r['electricity_kwh_energyplus']:.0f} |"
        )
    lines += [
        "",
        "Return gap: (RC - E+) / |E+| of the 12-month mean episode return.",
        "",
        "| zone, policy | return gap % |",
        "|---|---|",
    ]
    for k, r in results.items():
        lines.append(
            f"| {k} | {100.0 * (r['return_rc'] - r['return_energyplus']) / abs(r['return_energyplus']):+.1f} |"
        )
    for term in ("comfort", "energy"):
        lines += [
            "",
            f"Mean {term} term per episode by month, RC / EnergyPlus.",
            "",
            "| zone, policy | " + " | ".join(MONTHS) + " |",
            "|---|" + "---|" * 12,
        ]
        for k, r in results.items():
            cells = [f"{r['monthly_rc'][m][term]:.1f} / {r['monthly_energyplus'][m][term]:.1f}" for m in MONTHS]
            lines.append(f"| {k} | " + " | ".join(cells) + " |")
    lines += ["", "Policies: " + ", ".join(f"{k}" for k in POLICIES), f"Actions: {ACTION_NAMES}"]
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")


def _plot(traces: dict, out: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for zone in sorted({z for z, _ in traces}):
        rc, ep = traces[(zone, "PI-CONST")]
        fig, axes = plt.subplots(3, 1, figsize=(11, 9))
        for ax, (lo, hi), title in zip(axes[:2], ((5, 12), (190, 197)), ("winter week", "summer week"), strict=True):
            sel_rc = (rc["day"] >= lo) & (rc["day"] < hi)
            sel_ep = (ep["day"] >= lo) & (ep["day"] < hi)
            ax.plot(rc["t_in"][sel_rc], label="RC")
            ax.plot(ep["t_in"][sel_ep], label="EnergyPlus")
            ax.set_title(f"zone {zone}, PI-CONST, Sales temperature, opening days {lo}-{hi - 1} ({title})")
            ax.set_ylabel("C")
            ax.set_xlabel("15-minute step of the opening hours")
            ax.legend()
        ax = axes[2]
        ax.plot(daily(rc["gas"], rc["day"]), label="gas RC")
        ax.plot(daily(ep["gas"], ep["day"]), label="gas EnergyPlus")
        ax.plot(daily(rc["el"], rc["day"]), label="electricity RC")
        ax.plot(daily(ep["el"], ep["day"]), label="electricity EnergyPlus")
        ax.set_title(f"zone {zone}, PI-CONST, daily Sales-unit energy (controlled hours)")
        ax.set_ylabel("kWh")
        ax.set_xlabel("opening day")
        ax.legend()
        fig.tight_layout()
        fig.savefig(os.path.join(out, f"validation_energyplus_{zone}.png"), dpi=90)
        plt.close(fig)


if __name__ == "__main__":
    main()
