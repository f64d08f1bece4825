"""The Sales zone's EnergyPlus numbers behind the RC model's parameters (issue 12, section 2).

Runs the building of the EnergyPlus backend (:func:`hvac_gym.energyplus.idf.build_idf`, the DOE reference
supermarket on the site and synthetic weather of the zone) for a whole year on its own schedules (no agent),
with EnergyPlus's reports switched on, and prints what :mod:`hvac_gym.params` takes from it:

* the autosized Sales unit (``eplusout.eio``, "Component Sizing Information" of ``PSZ-AC:4``): supply flow,
  fan power, heating and cooling capacities (:data:`hvac_gym.params.AUTOSIZED`);
* the Sales envelope ("Envelope Summary": areas and U-factors of the roof, the south wall, the slab and the
  window);
* the Sales infiltration ("ZoneInfiltration Airflow Stats");
* hourly means of the refrigerated cases' sensible credit to Sales, of the fan's heat to the air and of the
  zone temperature, split into opening hours (08:00-20:00) and the rest.

Usage::

    python benchmarks/hvac/energyplus_balance.py --zone E [--out DIR]

Takes one EnergyPlus year (20-60 s). Writes ``energyplus_balance_<zone>.json`` to ``--out`` (default
``benchmarks/hvac/results/hvac_validation``).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import sqlite3
import tempfile

import numpy as np

from hvac_gym.energyplus.epw import write_epw
from hvac_gym.energyplus.idf import build_idf, sales_air_loop
from hvac_gym.energyplus.runner import energyplus_api
from hvac_gym.env import OCCUPANCY_BY_HOUR, HVACSupermarketEnv

YEAR = 2017
OPEN_HOURS = (9, 20)  # EnergyPlus hour-ending labels 9..20 = 08:00-20:00 (the opening hours of a full day)
#: EnergyPlus day types of the closing days (the backend marks 1 January, Easter and 25-26 December "Holiday";
#: the supermarket opens every other day, Sundays included, :mod:`hvac_gym.calendar`)
CLOSED_DAY_TYPES = ("Holiday",)
HOURLY = {
    "Sales": ["Zone Mean Air Temperature", "Refrigeration Zone Case and Walk In Sensible Cooling Rate"],
    "{loop}_Fan": ["Fan Electricity Rate", "Fan Heat Gain to Air", "Fan Air Mass Flow Rate"],
    "{loop}_HeatC": ["Heating Coil Heating Rate"],
}


def run(zone: str, work: str) -> str:
    """Run EnergyPlus on the backend's building for ``zone`` in ``work``; returns the SQLite output's path.

    :param zone: "E" or "B"
    :param work: an empty folder
    """
    env = HVACSupermarketEnv(zone=zone, year=YEAR)
    d = env.data
    idf = build_idf(
        zone,
        YEAR,
        d.weather.t_out,
        d.weather.rh_out,
        dt.date(YEAR, 1, 1),
        dt.date(YEAR, 12, 31),
        OCCUPANCY_BY_HOUR,
        env.params.building.lights_closed,
        env.params.building.night_setback_heat,
    )
    loop = sales_air_loop(idf)
    idf.remove("OutputControl:Files")
    idf.add("OutputControl:Files", "No", "No", "No", "Yes", "Yes", "Yes", "No", "No")  # EIO, tabular, SQLite
    idf.add("Output:SQLite", "SimpleAndTabular")
    idf.add("Output:Table:SummaryReports", "AllSummary")
    for key, names in HOURLY.items():
        for name in names:
            idf.add("Output:Variable", key.format(loop=loop), name, "Hourly")
    idf_path = os.path.join(work, "in.idf")
    epw_path = os.path.join(work, "weather.epw")
    idf.write(idf_path)
    write_epw(d.weather, epw_path)
    api = energyplus_api()
    state = api.state_manager.new_state()
    api.runtime.set_console_output_status(state, False)
    try:
        rc = api.runtime.run_energyplus(state, ["-d", work, "-w", epw_path, idf_path])
    finally:
        api.state_manager.delete_state(state)
    if rc != 0:
        raise RuntimeError(f"EnergyPlus failed (exit {rc}); see {work}/eplusout.err")
    return os.path.join(work, "eplusout.sql")


def sizing(eio: str, loop: str) -> dict:
    """Autosized values of the Sales unit from ``eplusout.eio``."""
    want = {
        ("Fan:ConstantVolume", f"{loop}_FAN", "Design Size Maximum Flow Rate [m3/s]"): "supply_flow_m3_s",
        ("Fan:ConstantVolume", f"{loop}_FAN", "Design Electric Power Consumption [W]"): "fan_power_w",
        ("Coil:Heating:Fuel", f"{loop}_HEATC", "Design Size Nominal Capacity [W]"): "heating_capacity_w",
        (
            "Coil:Cooling:DX:TwoSpeed",
            f"{loop}_COOLC DXCOIL",
            "Design Size High Speed Gross Rated Total Cooling Capacity [W]",
        ): "cooling_capacity_w",
    }
    out = {}
    with open(eio, encoding="latin-1") as f:
        for line in f:
            parts = [p.strip() for p in line.split(",")]
            if len(parts) >= 5 and parts[0] == "Component Sizing Information":
                key = (parts[1], parts[2].upper(), parts[3])
                if key in want:
                    out[want[key]] = float(parts[4])
            if len(parts) > 10 and parts[0] == "ZoneInfiltration Airflow Stats Nominal" and parts[4] == "SALES":
                out["infiltration_ach_nominal"] = float(parts[10])
    return out


def envelope(con: sqlite3.Connection) -> dict:
    """Areas and U-factors (with films) of the Sales surfaces from the "Envelope Summary"."""
    rows = con.execute(
        "select TableName, RowName, ColumnName, Value from TabularDataWithStrings "
        "where ReportName = 'EnvelopeSummary' and RowName like 'SALES%'"
    ).fetchall()
    cols = {"Net Area", "Gross Area", "U-Factor with Film", "Glass U-Factor", "Glass SHGC", "Area of One Opening"}
    out: dict = {}
    for _table, row, col, value in rows:
        if col in cols:
            try:
                out.setdefault(row, {})[col] = float(value)
            except ValueError:
                pass
    return out


def hourly_means(con: sqlite3.Connection) -> dict:
    """Means of the hourly outputs over the opening hours of the opening days and over the rest (nights and
    closing days: the RC model's ``refrigeration_night_factor`` period)."""
    dic = con.execute("select ReportDataDictionaryIndex, KeyValue, Name from ReportDataDictionary").fetchall()
    times = dict(
        (i, (h, t))
        for i, h, t in con.execute(
            "select TimeIndex, Hour, DayType from Time where Interval = 60 and Month is not null"
        )
    )
    out = {}
    for idx, key, name in dic:
        vals = con.execute("select TimeIndex, Value from ReportData where ReportDataDictionaryIndex = ?", (idx,))
        v_open, v_closed = [], []
        for ti, v in vals:
            if ti not in times:
                continue
            hour, day_type = times[ti]
            is_open = OPEN_HOURS[0] <= hour <= OPEN_HOURS[1] and day_type not in CLOSED_DAY_TYPES
            (v_open if is_open else v_closed).append(v)
        if v_open:
            out[f"{key} / {name}"] = {"open_mean": float(np.mean(v_open)), "closed_mean": float(np.mean(v_closed))}
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--zone", default="E", choices=["E", "B"])
    p.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "hvac_validation"))
    args = p.parse_args()
    os.makedirs(args.out, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="hvac_balance_") as work:
        sql = run(args.zone, work)
        loop = "PSZ-AC:4"
        con = sqlite3.connect(sql)
        try:
            report = {
                "zone": args.zone,
                "year": YEAR,
                "sizing": sizing(os.path.join(work, "eplusout.eio"), loop),
                "envelope": envelope(con),
                "hourly_means": hourly_means(con),
            }
        finally:
            con.close()
    path = os.path.join(args.out, f"energyplus_balance_{args.zone}.json")
    with open(path, "w") as f:
        json.dump(report, f, indent=1)
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
