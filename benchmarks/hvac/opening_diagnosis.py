"""Why EnergyPlus's Sales opens colder than the RC model's on summer-season mornings (reward fidelity).

Runs 2017 under PI-CONST on both engines for each zone and records every 15-minute slot, nights included:

* RC model (``HVACSupermarket-v0``): the Sales air and mass nodes, the five passive zones, the under-slab
  temperature, the unit's mode, and the heat flows into the Sales air node (mass coupling, passive zones,
  infiltration, window, cases, convective gains, supply air), W;
* EnergyPlus (``HVACSupermarketEplus-v0`` with extra output variables): the Sales air, the inside-face
  temperature and convection coefficient of every Sales surface (floor, roof, walls, window, internal mass),
  the zone air heat balance (surface convection, internal convective gains, infiltration, system air),
  infiltration, the refrigerated cases' sensible credit, the supply flow (unit on / off);
* each step's reward terms (``info["reward_energy"]``, ``info["reward_comfort"]``) on both engines.

Usage::

    python benchmarks/hvac/opening_diagnosis.py [--zones E B] [--out DIR] [--energyplus-cache DIR]

Writes ``opening_diagnosis.{json,md}`` (per-month comfort and energy terms of both engines, the night
balance of the Sales air on both engines, the opening-hours temperatures) and ``opening_diagnosis_<zone>.png``
(hourly traces of shoulder-month days) to ``--out`` (default ``benchmarks/hvac/results/hvac_validation``).
One EnergyPlus year per zone (20-60 s each); ``--energyplus-cache`` keeps the EnergyPlus traces (``.npz``).
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np

from hvac_gym.climate import SLOTS_PER_DAY
from hvac_gym.controllers import PIConstController
from hvac_gym.energyplus import HVACSupermarketEplusEnv
from hvac_gym.env import HVACSupermarketEnv
from hvac_gym.physics import OFF

ONE_THIRD = 1.0 / 3.0  # TARP exponent (as hvac_gym.physics; defined here so the script also runs on older models)
YEAR = 2017
MONTHS = ("Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec")
SHOULDER = (4, 5, 6, 9, 10)  # months where the comfort terms of the two engines differ most (issue)
CLOSE_SLOT, START_SLOT = 80, 30  # 20:00 and 07:30 as 15-minute slots of the day
ZONE_VARS = (
    "Zone Mean Air Temperature",
    "Zone Mean Radiant Temperature",
    "Zone Air Heat Balance Surface Convection Rate",
    "Zone Air Heat Balance Internal Convective Heat Gain Rate",
    "Zone Air Heat Balance Outdoor Air Transfer Rate",
    "Zone Air Heat Balance Interzone Air Transfer Rate",
    "Zone Air Heat Balance System Air Transfer Rate",
    "Zone Air Heat Balance Air Energy Storage Rate",
    "Zone Infiltration Sensible Heat Loss Energy",
    "Zone Infiltration Sensible Heat Gain Energy",
    "Refrigeration Zone Case and Walk In Sensible Cooling Rate",
    "Zone Total Internal Convective Heating Rate",
)


def sales_surfaces(idf) -> list[str]:
    """Names of the surfaces that face the Sales air: its detailed surfaces, their windows, its internal mass."""
    walls = [o[1] for o in idf.find("BuildingSurface:Detailed") if len(o) > 4 and o[4].lower() == "sales"]
    wins = [o[1] for o in idf.find("FenestrationSurface:Detailed") if len(o) > 4 and o[4] in walls]
    mass = [o[1] for o in idf.find("InternalMass") if len(o) > 3 and o[3].lower() == "sales"]
    return walls + wins + mass


def surface_areas(idf) -> dict:
    """Areas of the Sales surfaces, m2 (polygons of the IDF; internal mass: its field)."""
    out = {}
    for o in idf.find("BuildingSurface:Detailed") + idf.find("FenestrationSurface:Detailed"):
        # the vertices are the last 3 n fields
        try:
            n = int(o[11] if o[0].lower().startswith("building") else o[9])
        except (ValueError, IndexError):
            continue
        xyz = np.array([float(v) for v in o[-3 * n :]]).reshape(n, 3)
        c = np.zeros(3)
        for k in range(n):
            c += np.cross(xyz[k], xyz[(k + 1) % n])
        out[o[1]] = 0.5 * float(np.linalg.norm(c))
    for o in idf.find("InternalMass"):
        out[o[1]] = float(o[-1])
    return out


def run_rc(zone: str) -> dict:
    """PI-CONST through 2017 on the RC model: per slot (nights included) the states and the air-node flows."""
    env = HVACSupermarketEnv(zone=zone, year=YEAR)
    pol = PIConstController()
    m = env.model
    rec = []
    orig = m.advance

    def advance(dt, n_sub, mode, sp, t_out, w_out, ghi, poa, occ, lights, zones_open):
        t_a0, t_m0, tz0 = m.t_a, m.t_m, list(m.t_z)
        out = orig(dt, n_sub, mode, sp, t_out, w_out, ghi, poa, occ, lights, zones_open)
        fan_on = mode != OFF
        ta = 0.5 * (t_a0 + m.t_a)
        h_inf = m.h_inf_on if fan_on else m.h_inf_off
        q_conv = getattr(m, "gains_open_conv", 0.5 * m.gains_open) * lights
        q_conv += getattr(m, "people_conv", 0.5) * m.people_sens * occ
        if getattr(m, "tarp", False):  # the coupling at the step's start (as the first sub-step)
            h_ms = max(m.k_ms * abs(t_m0 - t_a0) ** ONE_THIRD, m.h_ms_min)
        else:
            h_ms = m.h_ms
        refr = m.refr if zones_open else m.refr_night
        rec.append(
            (
                m.t_a,
                m.t_m,
                *m.t_z,
                m.t_ground,
                mode,
                h_ms * (0.5 * (t_m0 + m.t_m) - ta),  # W, mass -> air
                sum(g * (0.5 * (a + b) - ta) for g, a, b in zip(m.z_g, tz0, m.t_z, strict=True)),  # W, zones -> air
                h_inf * (t_out - ta),  # W, infiltration
                m.h_win * (t_out - ta),  # W, window conduction
                -refr,  # W, cases
                q_conv + m.sol_air * m.sol_win * poa,  # W, convective gains + window solar
                (m.m_sup if fan_on else 0.0) * 1005.0 * (m.t_send - ta),  # W, supply air
                t_out,
            )
        )
        return out

    m.advance = advance
    steps = run_days(env, pol, rec)
    env.close()
    return steps


RC_COLS = (
    "t_a",
    "t_m",
    "t_bakery",
    "t_deli",
    "t_drystorage",
    "t_office",
    "t_produce",
    "t_ground",
    "mode",
    "q_mass",
    "q_zones",
    "q_inf",
    "q_win",
    "q_cases",
    "q_gains",
    "q_supply",
    "t_out",
)


def run_days(env, pol, rec: list | None) -> dict:
    """Roll ``pol`` through the year; per step the reward terms and, for the RC model, the slots of ``rec``."""
    out = {k: [] for k in ("slot", "t_in", "r_energy", "r_comfort", "reward", "day", "winter")}
    slots_rc = []
    obs, _ = env.reset(seed=0)
    if rec is not None:
        rec.clear()  # the first morning comes from the reference run (not recorded)
    for k in range(len(env.episode_days)):
        if k:
            n_night = len(rec) if rec is not None else 0
            obs, _ = env.reset()
            if rec is not None:
                first = env.engine.slot - (len(rec) - n_night)
                slots_rc.extend(range(first, env.engine.slot))
        done = False
        while not done:
            slot = env.engine.slot
            obs, r, term, trunc, info = env.step(pol(obs))
            if rec is not None:
                slots_rc.append(slot)
            out["slot"].append(slot)
            out["t_in"].append(info["T_in"]["Sales"])
            out["r_energy"].append(info["reward_energy"])
            out["r_comfort"].append(info["reward_comfort"])
            out["reward"].append(r)
            out["day"].append(k)
            out["winter"].append(info["winter"])
            done = term or trunc
    res = {k: np.array(v) for k, v in out.items()}
    if rec is not None:
        arr = np.array(rec)
        res["rc_slot"] = np.array(slots_rc)
        for j, c in enumerate(RC_COLS):
            res["rc_" + c] = arr[:, j]
    return res


def run_energyplus(zone: str, cache: str | None) -> dict:
    path = os.path.join(cache, f"diag_{zone}_PI-CONST_{YEAR}.npz") if cache else None
    if path and os.path.exists(path):
        with np.load(path, allow_pickle=False) as f:
            return {k: f[k] for k in f.files}
    env = HVACSupermarketEplusEnv(zone=zone, year=YEAR)
    surf = sales_surfaces(env.engine.idf)
    areas = surface_areas(env.engine.idf)
    var = [(v, "SALES") for v in ZONE_VARS]
    for s in surf:
        var += [("Surface Inside Face Temperature", s), ("Surface Inside Face Convection Heat Transfer Coefficient", s)]
    var.append(("Fan Air Mass Flow Rate", "PSZ-AC:4_Fan"))
    var += [("Zone Mean Air Temperature", z) for z in ("BAKERY", "DELI", "DRYSTORAGE", "OFFICE", "PRODUCE")]
    env.close()
    env = HVACSupermarketEplusEnv(zone=zone, year=YEAR, extra_variables=tuple(var))
    try:
        res = run_days(env, PIConstController(), None)
        tr = env.extra_trace
    finally:
        env.close()
    # a record at the start of slot s is the state at the end of slot s - 1 (the RC records' convention)
    res["ep_slot"] = np.array([s for s, _ in tr]) - 1
    vals = np.array([v for _, v in tr])
    names = [f"{n} | {k}" for n, k in var]
    res["ep_names"] = np.array(names)
    res["ep_values"] = vals
    res["ep_areas"] = np.array([areas.get(s, np.nan) for s in surf])
    res["ep_surfaces"] = np.array(surf)
    if path:
        os.makedirs(cache, exist_ok=True)
        np.savez(path + ".tmp.npz", **res)
        os.replace(path + ".tmp.npz", path)
    return res


def monthly_terms(tr: dict, dates) -> dict:
    """Mean per episode of the comfort and energy terms by month."""
    month = np.array([dates[s // SLOTS_PER_DAY].month for s in tr["slot"]])
    out = {}
    for mth in range(1, 13):
        sel = month == mth
        n_ep = len(np.unique(tr["day"][sel]))
        out[MONTHS[mth - 1]] = {
            "comfort": float(tr["r_comfort"][sel].sum() / n_ep),
            "energy": float(tr["r_energy"][sel].sum() / n_ep),
            "episodes": n_ep,
        }
    return out


def ep_column(ep: dict, name: str) -> np.ndarray:
    names = list(ep["ep_names"])
    return ep["ep_values"][:, names.index(name)]


def night_balance(rc: dict, ep: dict, dates, months) -> dict:
    """Sales air over the nights (20:00-07:30) of ``months``: cooling rate of the air, the air-minus-surface
    temperature difference, and the heat flows into the air, on both engines."""
    out = {}
    # --- RC
    s = rc["rc_slot"]
    day, sod = s // SLOTS_PER_DAY, s % SLOTS_PER_DAY
    mth = np.array([dates[d].month for d in day])
    night = ((sod >= CLOSE_SLOT) | (sod < START_SLOT)) & np.isin(mth, months)
    out["rc"] = {
        c: float(rc["rc_" + c][night].mean() / 1e3)
        for c in ("q_mass", "q_zones", "q_inf", "q_win", "q_cases", "q_gains", "q_supply")
    }
    out["rc"]["t_air"] = float(rc["rc_t_a"][night].mean())
    out["rc"]["t_mass"] = float(rc["rc_t_m"][night].mean())
    out["rc"]["t_mass_minus_air"] = float((rc["rc_t_m"] - rc["rc_t_a"])[night].mean())
    out["rc"]["h_air_mass_kw_per_k"] = float(out["rc"]["q_mass"] / out["rc"]["t_mass_minus_air"])
    out["rc"]["unit_on_share"] = float((rc["rc_mode"][night] != OFF).mean())
    # --- EnergyPlus
    s = ep["ep_slot"]
    day, sod = s // SLOTS_PER_DAY, s % SLOTS_PER_DAY
    mth = np.array([dates[d].month for d in day])
    night = ((sod >= CLOSE_SLOT) | (sod < START_SLOT)) & np.isin(mth, months)
    ta = ep_column(ep, "Zone Mean Air Temperature | SALES")
    surf = list(ep["ep_surfaces"])
    areas = ep["ep_areas"]
    ts = np.stack([ep_column(ep, f"Surface Inside Face Temperature | {x}") for x in surf], axis=1)
    hc = np.stack([ep_column(ep, f"Surface Inside Face Convection Heat Transfer Coefficient | {x}") for x in surf], 1)
    ha = hc * areas[None, :]
    q_conv = (ha * (ts - ta[:, None])).sum(axis=1)
    inf = (
        ep_column(ep, "Zone Infiltration Sensible Heat Gain Energy | SALES")
        - ep_column(ep, "Zone Infiltration Sensible Heat Loss Energy | SALES")
    ) / 900.0
    e = {
        "q_surfaces": float(q_conv[night].mean() / 1e3),
        "q_surfaces_reported": float(
            ep_column(ep, "Zone Air Heat Balance Surface Convection Rate | SALES")[night].mean()
        )
        / 1e3,
        "q_internal_convective": float(
            ep_column(ep, "Zone Air Heat Balance Internal Convective Heat Gain Rate | SALES")[night].mean() / 1e3
        ),
        "q_cases": -float(
            ep_column(ep, "Refrigeration Zone Case and Walk In Sensible Cooling Rate | SALES")[night].mean() / 1e3
        ),
        "q_inf": float(inf[night].mean() / 1e3),
        "q_system": float(ep_column(ep, "Zone Air Heat Balance System Air Transfer Rate | SALES")[night].mean() / 1e3),
        "q_interzone": float(
            ep_column(ep, "Zone Air Heat Balance Interzone Air Transfer Rate | SALES")[night].mean() / 1e3
        ),
        "t_air": float(ta[night].mean()),
        "unit_on_share": float((ep_column(ep, "Fan Air Mass Flow Rate | PSZ-AC:4_Fan")[night] > 0.01).mean()),
    }
    e["h_air_surfaces_kw_per_k"] = float(ha[night].sum(axis=1).mean() / 1e3)
    e["surfaces_minus_air_hA_weighted"] = float(
        (q_conv[night] / ha[night].sum(axis=1)).mean()
    )  # K, the hA-weighted mean surface minus the air
    e["by_surface"] = {
        x: {
            "area_m2": float(areas[j]),
            "t_surface": float(ts[night, j].mean()),
            "h_conv": float(hc[night, j].mean()),
            "hA_kw_per_k": float(ha[night, j].mean() / 1e3),
            "q_kw": float((ha[:, j] * (ts[:, j] - ta))[night].mean() / 1e3),
        }
        for j, x in enumerate(surf)
    }
    out["energyplus"] = e
    return out


def opening_temperatures(tr: dict, dates, months) -> dict:
    """Mean Sales temperature at the end of each step from 07:30 to 10:00 over the episodes of ``months``."""
    sod = tr["slot"] % SLOTS_PER_DAY
    mth = np.array([dates[s // SLOTS_PER_DAY].month for s in tr["slot"]])
    sel = np.isin(mth, months)
    return {
        f"{(k + 1) // 4:02d}:{((k + 1) % 4) * 15:02d}": float(tr["t_in"][sel & (sod == k)].mean())
        for k in range(START_SLOT, START_SLOT + 10)
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--zones", nargs="+", default=["E", "B"])
    p.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "hvac_validation"))
    p.add_argument("--energyplus-cache", default=None)
    p.add_argument("--tag", default="", help="suffix of the output files (e.g. _before)")
    args = p.parse_args()
    os.makedirs(args.out, exist_ok=True)
    report = {}
    traces = {}
    for zone in args.zones:
        rc = run_rc(zone)
        ep = run_energyplus(zone, args.energyplus_cache)
        dates = HVACSupermarketEnv(zone=zone, year=YEAR).data.dates
        report[zone] = {
            "monthly_rc": monthly_terms(rc, dates),
            "monthly_energyplus": monthly_terms(ep, dates),
            "night_shoulder": night_balance(rc, ep, dates, SHOULDER),
            "night_by_month": {MONTHS[mm - 1]: night_balance(rc, ep, dates, (mm,)) for mm in range(1, 13)},
            "opening_t_shoulder_rc": opening_temperatures(rc, dates, SHOULDER),
            "opening_t_shoulder_energyplus": opening_temperatures(ep, dates, SHOULDER),
        }
        traces[zone] = (rc, ep, dates)
        print(zone, json.dumps(report[zone]["night_shoulder"], indent=1), flush=True)
    with open(os.path.join(args.out, f"opening_diagnosis{args.tag}.json"), "w") as f:
        json.dump(report, f, indent=1)
    _write_md(report, os.path.join(args.out, f"opening_diagnosis{args.tag}.md"))
    _plot(traces, args.out, args.tag)


def _write_md(report: dict, path: str) -> None:
    lines = [f"# Opening-hours diagnosis, PI-CONST {YEAR}, RC vs EnergyPlus", ""]
    for zone, r in report.items():
        lines += [
            f"## Zone {zone}",
            "",
            "Mean per episode of the reward terms by month (RC / EnergyPlus).",
            "",
            "| month | comfort RC | comfort E+ | energy RC | energy E+ |",
            "|---|---|---|---|---|",
        ]
        for mth in MONTHS:
            a, b = r["monthly_rc"][mth], r["monthly_energyplus"][mth]
            lines.append(f"| {mth} | {a['comfort']:.1f} | {b['comfort']:.1f} | {a['energy']:.1f} | {b['energy']:.1f} |")
        n = r["night_shoulder"]
        lines += ["", "Night (20:00-07:30) of the shoulder months, Sales air balance, kW (into the air):", ""]
        lines.append("RC: " + ", ".join(f"{k} {v:.2f}" for k, v in n["rc"].items()))
        lines.append("")
        lines.append(
            "EnergyPlus: " + ", ".join(f"{k} {v:.2f}" for k, v in n["energyplus"].items() if k != "by_surface")
        )
        lines += ["", "| surface | area m2 | T surface | h_conv | hA kW/K | q kW |", "|---|---|---|---|---|---|"]
        for s, v in n["energyplus"]["by_surface"].items():
            lines.append(
                f"| {s} | {v['area_m2']:.0f} | {v['t_surface']:.2f} | {v['h_conv']:.2f} | {v['hA_kw_per_k']:.2f} | "
                f"{v['q_kw']:.2f} |"
            )
        lines += ["", "Mean Sales temperature after each step, shoulder months (RC / EnergyPlus):", ""]
        lines.append(
            ", ".join(
                f"{k} {a:.2f}/{b:.2f}"
                for (k, a), b in zip(
                    r["opening_t_shoulder_rc"].items(), r["opening_t_shoulder_energyplus"].values(), strict=True
                )
            )
        )
        lines.append("")
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")


def _plot(traces: dict, out: str, tag: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for zone, (rc, ep, dates) in traces.items():
        days = [d for d in range(len(dates)) if (dates[d].month, dates[d].day) in ((4, 24), (10, 9))]
        fig, axes = plt.subplots(len(days), 1, figsize=(12, 4.5 * len(days)))
        for ax, d0 in zip(np.atleast_1d(axes), days, strict=True):
            lo, hi = (d0 - 1) * SLOTS_PER_DAY + CLOSE_SLOT - 8, (d0 + 1) * SLOTS_PER_DAY
            sr = (rc["rc_slot"] >= lo) & (rc["rc_slot"] < hi)
            x = (rc["rc_slot"][sr] - d0 * SLOTS_PER_DAY + 1) / 4.0
            ax.plot(x, rc["rc_t_a"][sr], "b-", label="RC Sales air")
            ax.plot(x, rc["rc_t_m"][sr], "b--", label="RC mass node")
            ax.plot(x, rc["rc_t_produce"][sr], "b:", label="RC Produce")
            se = (ep["ep_slot"] >= lo) & (ep["ep_slot"] < hi)
            xe = (ep["ep_slot"][se] - d0 * SLOTS_PER_DAY + 1) / 4.0
            ax.plot(xe, ep_column(ep, "Zone Mean Air Temperature | SALES")[se], "r-", label="E+ Sales air")
            for s, style in (("Sales_Floor", "r--"), ("Sales Internal Mass", "r-."), ("Sales_Ceiling", "m--")):
                ax.plot(xe, ep_column(ep, f"Surface Inside Face Temperature | {s}")[se], style, label=f"E+ {s}")
            ax.plot(xe, ep_column(ep, "Zone Mean Air Temperature | PRODUCE")[se], "r:", label="E+ Produce")
            ax.axvspan(7.5, 8.0, color="0.9")
            ax.set_title(f"zone {zone}: the night before {dates[d0]} and that day (PI-CONST); hour of the day")
            ax.set_ylabel("C")
            ax.legend(ncol=4, fontsize=7)
        fig.tight_layout()
        fig.savefig(os.path.join(out, f"opening_diagnosis_{zone}{tag}.png"), dpi=80)
        plt.close(fig)


if __name__ == "__main__":
    main()
