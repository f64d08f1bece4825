"""FQI against PI-CONST on both engines: the FQI agent trained online through 2016 (on the RC model or on
EnergyPlus), acting greedily (frozen, no learning) through 2017, next to PI-CONST on the same engines.

* ``--train-engine rc`` (default): the agent trained on the RC model acts through 2017 on the RC model and
  on EnergyPlus (does the policy learnt on the fast model still beat PI-CONST on the reference engine?).
  Writes ``report[zone]["fqi_frozen_rc" | "fqi_frozen_energyplus" | "pi_const_rc" | "pi_const_energyplus"]``.
* ``--train-engine energyplus``: the agent is trained online through 2016 on EnergyPlus itself (52 refits
  and the EnergyPlus year; cached, so a rerun skips it) and acts greedily through 2017 on EnergyPlus (and, for
  reference, on the RC model). Also reported: its 2016 return while it learnt against PI-CONST's 2016 return
  on EnergyPlus (the training year, where FQI settings are to be compared), and per month of both years the
  difference FQI minus PI-CONST with its energy and comfort parts, FQI's 2017 action counts by season, and
  the final agent's greedy return over 2016 (``--add-greedy-2016`` adds only that to rows already written).
  Writes ``report[zone]["trained_energyplus"]`` (``"trained_energyplus-<option tag>"`` with ``--fqi-option``).

Usage::

    SB3_OFFLINE_CACHE=DIR python benchmarks/hvac/fqi_energyplus.py --zones E B [--train-engine energyplus]
        [--seed 0] [--fqi-option season_epsilon=true] [--add-greedy-2016] [--energyplus-cache DIR] [--out DIR]

The agents and the 2016 datasets come from the HVAC dataset cache (``hvac_gym.offline.datasets``; trained
there if missing: minutes to tens of minutes per zone). PI-CONST's 2017 EnergyPlus traces are read from
``--energyplus-cache`` when ``validate_energyplus.py`` wrote them. Writes ``fqi_energyplus.json`` to ``--out``
(default ``benchmarks/hvac/results/hvac_validation``), rewritten after every zone (other rows kept).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from validate_energyplus import POLICIES, YEAR, _energyplus_year, returns_12m_6m, run_year  # noqa: E402

from hvac_gym.calendar import half_year_means  # noqa: E402
from hvac_gym.energyplus import HVACSupermarketEplusEnv  # noqa: E402
from hvac_gym.env import ACTION_NAMES, HVACSupermarketEnv  # noqa: E402
from hvac_gym.offline.datasets import generate_dataset, load_fqi_agent  # noqa: E402
from hvac_gym.schema import comfort_penalty  # noqa: E402
from sb3_offline.common.atomic import atomic_write_text  # noqa: E402

TRAIN_YEAR = 2016  # the thesis's training year (section 5.2.3); 2017 (YEAR) is the test year


def _rounded(x: float) -> float:
    return round(float(x), 4)


def run_year_actions(env, policy) -> dict:
    """:func:`validate_energyplus.run_year` of ``policy`` over the whole period plus the action of every step."""
    actions = []

    def acting(obs):
        a = int(policy(obs))
        actions.append(a)
        return a

    trace = run_year(env, acting, None)
    trace["action"] = np.asarray(actions, dtype=np.int64)
    return trace


def monthly_parts(per_day_energy, per_day_comfort, dates) -> dict:
    """Per month ``{month: [return, energy part, comfort part]}``: means over that month's episodes.

    :param per_day_energy: energy part of each episode's return (``-lambda * cost``), shape (n_days,)
    :param per_day_comfort: comfort part (minus the comfort penalties), shape (n_days,)
    :param dates: the date of each episode
    """
    e = np.asarray(per_day_energy, dtype=float)
    c = np.asarray(per_day_comfort, dtype=float)
    months = np.array([d.month for d in dates])
    return {int(m): [_rounded(x[months == m].mean()) for x in (e + c, e, c)] for m in np.unique(months)}


def trace_parts(trace: dict, rc_env) -> tuple[np.ndarray, np.ndarray, list]:
    """Per-episode energy and comfort parts of a :func:`run_year` trace under ``rc_env``'s reward (as
    :func:`validate_energyplus.returns_12m_6m`) and the episode dates."""
    r = rc_env.params.reward
    pen = np.array(
        [comfort_penalty(t, r.winter_band if w else r.summer_band)[1] for t, w in zip(trace["t_in"], trace["winter"])]
    )
    days = np.unique(trace["day"])
    energy = np.array([-r.lam * trace["cost"][trace["day"] == d].sum() for d in days])
    comfort = np.array([-pen[trace["day"] == d].sum() for d in days])
    return energy, comfort, [rc_env.data.dates[rc_env.episode_days[d]] for d in days]


def dataset_parts(ds) -> tuple[np.ndarray, np.ndarray, list]:
    """Per-episode energy and comfort parts of a generated HVAC dataset and the episode dates."""
    ep = np.asarray(ds.infos["episode"])
    n = int(ep.max()) + 1
    rewards = np.asarray(ds.rewards, dtype=float)
    comfort = -np.bincount(ep, weights=np.asarray(ds.infos["comfort_penalty"], dtype=float), minlength=n)
    total = np.bincount(ep, weights=rewards, minlength=n)
    dates = [np.datetime64(d).astype(object) for d in ds.metadata["episode_dates"]]
    return total - comfort, comfort, dates


def diff_months(a: dict, b: dict) -> dict:
    """``a - b`` per month and part (both from :func:`monthly_parts`)."""
    return {m: [_rounded(x - y) for x, y in zip(a[m], b[m], strict=True)] for m in a}


def season_counts(trace: dict) -> dict:
    """``{"winter" | "summer": {action name: steps}}`` of a :func:`run_year_actions` trace (actions used only)."""
    out = {}
    for season, sel in (("winter", trace["winter"]), ("summer", ~trace["winter"])):
        counts = np.bincount(trace["action"][sel], minlength=len(ACTION_NAMES))
        out[season] = {ACTION_NAMES[a]: int(k) for a, k in enumerate(counts) if k}
    return out


def parse_fqi_options(items: list[str]) -> dict:
    """``["key=value", ...]`` -> FQIController keyword arguments (FQI's settings are numbers and booleans:
    each value is JSON, e.g. ``gamma=0.99``, ``season_epsilon=true``)."""
    pairs = [item.partition("=") for item in items]
    bad = [item for item, (key, sep, value) in zip(items, pairs, strict=True) if not (key and sep and value)]
    if bad:
        raise SystemExit(f"--fqi-option expects key=value, got {bad[0]!r}")
    try:
        return {key: json.loads(value) for key, _, value in pairs}
    except json.JSONDecodeError as exc:
        raise SystemExit(f"--fqi-option values are JSON (0.99, true), got {items}: {exc}") from exc


def rc_trained_rows(zone: str, energyplus_cache: str | None) -> dict:
    """The RC-trained agent (the dataset cache's ``fqi`` agent of ``zone``) on both engines, PI-CONST too."""
    rc_env = HVACSupermarketEnv(zone=zone, year=YEAR)
    agent = load_fqi_agent(zone, TRAIN_YEAR, 0)
    t0 = time.perf_counter()
    fqi_rc = returns_12m_6m(run_year(rc_env, agent, None), rc_env)
    ep_env = HVACSupermarketEplusEnv(zone=zone, year=YEAR)
    try:
        fqi_ep = returns_12m_6m(run_year(ep_env, agent, None), rc_env)
    finally:
        ep_env.close()
    pi_rc = returns_12m_6m(run_year(HVACSupermarketEnv(zone=zone, year=YEAR), POLICIES["PI-CONST"], None), rc_env)
    pi_ep = returns_12m_6m(_energyplus_year(zone, "PI-CONST", POLICIES["PI-CONST"], None, energyplus_cache), rc_env)
    return {
        "fqi_frozen_rc": {"12m": fqi_rc[0], "6m": fqi_rc[1]},
        "fqi_frozen_energyplus": {"12m": fqi_ep[0], "6m": fqi_ep[1]},
        "pi_const_rc": {"12m": pi_rc[0], "6m": pi_rc[1]},
        "pi_const_energyplus": {"12m": pi_ep[0], "6m": pi_ep[1]},
        "seconds": round(time.perf_counter() - t0, 1),
    }


def greedy_2016(zone: str, seed: int, fqi_kwargs: dict) -> dict:
    """The EnergyPlus-trained agent acting greedily (frozen) through its own training year 2016 on EnergyPlus:
    the in-sample return of the final policy, without the exploration of the learning run (a training-year
    figure to compare FQI settings on, next to the learning return; 2017 stays the test year)."""
    kw = {"fqi_kwargs": fqi_kwargs} if fqi_kwargs else {}
    agent = load_fqi_agent(zone, TRAIN_YEAR, seed, backend="energyplus", **kw)
    rc_env = HVACSupermarketEnv(zone=zone, year=TRAIN_YEAR)
    ep_env = HVACSupermarketEplusEnv(zone=zone, year=TRAIN_YEAR)
    try:
        trace = run_year(ep_env, agent, None)
    finally:
        ep_env.close()
    m12, m6 = returns_12m_6m(trace, rc_env)
    return {"12m": m12, "6m": m6, "monthly": monthly_parts(*trace_parts(trace, rc_env))}


def energyplus_trained_row(zone: str, seed: int, fqi_kwargs: dict, energyplus_cache: str | None) -> dict:
    """The agent trained online through 2016 on EnergyPlus, frozen through 2017, against PI-CONST (see the
    module docstring for the fields)."""
    rc_env = HVACSupermarketEnv(zone=zone, year=YEAR)
    t0 = time.perf_counter()
    kw = {"fqi_kwargs": fqi_kwargs} if fqi_kwargs else {}
    ds = generate_dataset(zone, "fqi", TRAIN_YEAR, seed, None, verbose=1, backend="energyplus", **kw)
    agent = load_fqi_agent(zone, TRAIN_YEAR, seed, backend="energyplus", **kw)
    pi16 = generate_dataset(zone, "pi-const", TRAIN_YEAR, seed, None, backend="energyplus")
    t_train = time.perf_counter() - t0
    ep_env = HVACSupermarketEplusEnv(zone=zone, year=YEAR)
    try:
        fqi_trace = run_year_actions(ep_env, agent)
    finally:
        ep_env.close()
    pi_trace = _energyplus_year(zone, "PI-CONST", POLICIES["PI-CONST"], None, energyplus_cache)
    fqi_on_rc = returns_12m_6m(run_year(HVACSupermarketEnv(zone=zone, year=YEAR), agent, None), rc_env)
    fqi17, pi17 = returns_12m_6m(fqi_trace, rc_env), returns_12m_6m(pi_trace, rc_env)
    f16_e, f16_c, f16_d = dataset_parts(ds)
    p16_e, p16_c, p16_d = dataset_parts(pi16)
    f16, p16 = half_year_means(f16_e + f16_c, f16_d), half_year_means(p16_e + p16_c, p16_d)
    m_fqi17 = monthly_parts(*trace_parts(fqi_trace, rc_env))
    m_pi17 = monthly_parts(*trace_parts(pi_trace, rc_env))
    return {
        "seed": seed,
        "fqi_options": fqi_kwargs,
        "fqi_frozen_energyplus": {"12m": fqi17[0], "6m": fqi17[1]},
        "pi_const_energyplus": {"12m": pi17[0], "6m": pi17[1]},
        "fqi_frozen_rc": {"12m": fqi_on_rc[0], "6m": fqi_on_rc[1]},
        "train_2016_fqi_energyplus": {"12m": f16[0], "6m": f16[1]},
        "train_2016_pi_const_energyplus": {"12m": p16[0], "6m": p16[1]},
        "train_2016_seconds": ds.metadata["generation_seconds"],
        "monthly_2016_fqi_minus_pi_const": diff_months(
            monthly_parts(f16_e, f16_c, f16_d), monthly_parts(p16_e, p16_c, p16_d)
        ),
        "monthly_2017_fqi_minus_pi_const": diff_months(m_fqi17, m_pi17),
        "monthly_2017_fqi": m_fqi17,
        "monthly_fields": ["return", "energy part", "comfort part"],
        "actions_2017_fqi": season_counts(fqi_trace),
        "actions_2016_fqi": {
            ACTION_NAMES[a]: int(k) for a, k in enumerate(np.bincount(ds.actions, minlength=len(ACTION_NAMES))) if k
        },
        "greedy_2016_fqi_energyplus": greedy_2016(zone, seed, fqi_kwargs),
        "seconds": round(time.perf_counter() - t0, 1),
        "seconds_after_training": round(time.perf_counter() - t0 - t_train, 1),
    }


def _pair(d: dict | None) -> str:
    return f"{d['12m']:.2f} / {d['6m']:.2f}" if d else "-"


def _setting(row: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in sorted(row["fqi_options"].items())) or "default"


def selection_summary(report: dict) -> str:
    """Markdown: per zone and seed, every EnergyPlus-trained FQI setting with its 2016 returns (learning,
    greedy) and 2017 frozen returns. The candidates are the settings run for every seed of the zone; per seed,
    the one with the best greedy 2016 12-month return is ``**selected**`` (the choice uses the training year
    alone). Then the mean over seeds of the selected agents against PI-CONST."""
    lines = []
    for zone in sorted(report):
        rows = [r for k, r in report[zone].items() if k.startswith("trained_energyplus") and isinstance(r, dict)]
        if not rows:
            continue
        pi17, pi16 = rows[0]["pi_const_energyplus"], rows[0]["train_2016_pi_const_energyplus"]
        seeds = sorted({int(r["seed"]) for r in rows})
        per_seed = {seed: [r for r in rows if int(r["seed"]) == seed] for seed in seeds}
        candidates = set.intersection(*({_setting(r) for r in mine} for mine in per_seed.values()))
        lines += [
            f"Zone {zone}, EnergyPlus (12m / 6m). PI-CONST: 2016 {_pair(pi16)}, 2017 {_pair(pi17)}. "
            f"Candidates (run for every seed): {', '.join(sorted(candidates))}.",
            "",
            "| seed | setting | 2016 learning | 2016 greedy | 2017 frozen, EnergyPlus | 2017 frozen, RC | selected |",
            "|---|---|---|---|---|---|---|",
        ]
        selected = []
        for seed, mine in per_seed.items():
            ranked = [r for r in mine if _setting(r) in candidates]
            best = None
            if all(r.get("greedy_2016_fqi_energyplus") for r in ranked):
                best = max(ranked, key=lambda r: r["greedy_2016_fqi_energyplus"]["12m"])
                selected.append(best)
            for r in sorted(mine, key=lambda r: (bool(r["fqi_options"]), _setting(r))):
                if _setting(r) not in candidates:
                    mark = "not a candidate"
                else:
                    mark = "**selected**" if r is best else ("" if best else "not ranked: no greedy 2016 return")
                lines.append(
                    f"| {seed} | {_setting(r)} | {_pair(r['train_2016_fqi_energyplus'])} | "
                    f"{_pair(r.get('greedy_2016_fqi_energyplus'))} | {_pair(r['fqi_frozen_energyplus'])} | "
                    f"{_pair(r.get('fqi_frozen_rc'))} | {mark} |"
                )
        if selected:
            m12 = float(np.mean([r["fqi_frozen_energyplus"]["12m"] for r in selected]))
            m6 = float(np.mean([r["fqi_frozen_energyplus"]["6m"] for r in selected]))
            lines += [
                "",
                f"Selected agents ({len(selected)} seed(s)), mean 2017 on EnergyPlus: {m12:.2f} / {m6:.2f} "
                f"against PI-CONST {_pair(pi17)} ({m12 - pi17['12m']:+.2f} / {m6 - pi17['6m']:+.2f}).",
            ]
        lines.append("")
    return "\n".join(lines)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--zones", nargs="+", default=["E", "B"])
    p.add_argument("--train-engine", default="rc", choices=["rc", "energyplus"], help="engine FQI is trained on")
    p.add_argument("--seed", type=int, default=0, help="seed of the EnergyPlus-trained agent (env and FQI)")
    p.add_argument("--fqi-option", nargs="*", default=[], help="FQIController key=value (EnergyPlus-trained)")
    p.add_argument(
        "--add-greedy-2016",
        action="store_true",
        help="only add the greedy 2016 return to existing EnergyPlus-trained rows (agents from the cache)",
    )
    p.add_argument(
        "--summary",
        action="store_true",
        help="only write fqi_energyplus_selection.md (the settings of each seed ranked on the greedy 2016 return)",
    )
    p.add_argument("--energyplus-cache", default=None, help="folder of validate_energyplus.py's EnergyPlus traces")
    p.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "hvac_validation"))
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    fqi_kwargs = parse_fqi_options(args.fqi_option)
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, "fqi_energyplus.json")
    if args.summary:
        text = selection_summary(json.loads(Path(path).read_text()))
        atomic_write_text(Path(args.out, "fqi_energyplus_selection.md"), text)
        print(text)
        return
    for zone in args.zones:
        if args.train_engine == "rc":
            key, row = None, rc_trained_rows(zone, args.energyplus_cache)
        else:
            tag = "-".join(f"{k}={v}" for k, v in sorted(fqi_kwargs.items()))
            key = "trained_energyplus" + (f"-{tag}" if tag else "") + (f"-seed{args.seed}" if args.seed else "")
            if args.add_greedy_2016:
                report = json.loads(Path(path).read_text()) if os.path.exists(path) else {}
                if key not in report.get(zone, {}):
                    raise SystemExit(f"{path} has no row {zone}/{key} to add the greedy 2016 return to")
                t0 = time.perf_counter()
                greedy = greedy_2016(zone, args.seed, fqi_kwargs)
                row = {**report[zone][key], "greedy_2016_fqi_energyplus": greedy}
                row["seconds_greedy_2016"] = round(time.perf_counter() - t0, 1)
            else:
                row = energyplus_trained_row(zone, args.seed, fqi_kwargs, args.energyplus_cache)
        print(zone, key, json.dumps(row), flush=True)
        # read again just before writing: another run of this script may have written its zone meanwhile
        report = json.loads(Path(path).read_text()) if os.path.exists(path) else {}
        if key is None:
            report[zone] = {**report.get(zone, {}), **row}
        else:
            report.setdefault(zone, {})[key] = row
        atomic_write_text(path, json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
