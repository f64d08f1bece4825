"""FQI trained online on the EnergyPlus backend (runs EnergyPlus for a few days), its cache, the per-season
exploration schedule and the leap-year flag of the EPW that EnergyPlus reads."""

import numpy as np
import pytest

from hvac_gym.controllers import FQIController
from hvac_gym.env import I_SEASON, OBS_DIM
from hvac_gym.offline import datasets
from hvac_gym.offline.datasets import cache_path, fqi_agent_path, generate_dataset, load_fqi_agent

TINY = {"n_estimators": 2, "n_iterations": 1, "warm_iterations": 1, "refit_every": 1}


def _obs(winter: bool) -> np.ndarray:
    o = np.zeros(OBS_DIM, dtype=np.float32)
    o[I_SEASON] = float(winter)
    return o


def _episode(agent: FQIController, winter: bool) -> None:
    o = _obs(winter)
    agent.observe(o, 0, -1.0, o, True)
    agent.end_episode()


def test_season_epsilon_counts_the_decay_in_episodes_of_the_current_season():
    agent = FQIController(epsilon_start=1.0, epsilon=0.0, epsilon_decay_episodes=4, season_epsilon=True)
    plain = FQIController(epsilon_start=1.0, epsilon=0.0, epsilon_decay_episodes=4)
    for _ in range(4):
        _episode(agent, winter=True)
        _episode(plain, winter=True)
    assert agent.season_episodes == [0, 4] and agent.episodes == 4
    assert agent.current_epsilon(_obs(True)) == 0.0  # winter: decayed
    assert agent.current_epsilon(_obs(False)) == 1.0  # summer not met yet: explores as on the first day
    assert plain.current_epsilon(_obs(False)) == plain.current_epsilon(_obs(True)) == 0.0
    _episode(agent, winter=False)
    assert agent.current_epsilon(_obs(False)) == pytest.approx(0.75)
    assert agent.current_epsilon() == 0.0  # no observation: all episodes, as the plain schedule


def test_fqi_kwargs_name_their_own_cache_file(tmp_path):
    default = cache_path("B", "fqi", 2016, 0, tmp_path, "energyplus")
    assert cache_path("B", "fqi", 2016, 0, tmp_path, "energyplus", {}) == default
    own = cache_path("B", "fqi", 2016, 0, tmp_path, "energyplus", {"season_epsilon": True})
    assert own != default and own.parent == default.parent
    assert fqi_agent_path("B", 2016, 0, tmp_path, "energyplus", {"season_epsilon": True}) == own.with_suffix(
        ".agent.skops"
    )
    with pytest.raises(ValueError, match="fqi_kwargs apply to the 'fqi' controller only"):
        cache_path("B", "pi-const", 2016, 0, tmp_path, fqi_kwargs={"season_epsilon": True})


def test_epw_flags_leap_years_so_energyplus_keeps_february_29(tmp_path):
    pytest.importorskip("pvlib")
    from hvac_gym.energyplus.epw import write_epw
    from hvac_gym.weather import synthetic_weather

    for year, flag in ((2016, "Yes"), (2017, "No")):
        path = tmp_path / f"{year}.epw"
        write_epw(synthetic_weather("B", year), str(path))
        header = path.read_text().splitlines()[4]
        assert header == f"HOLIDAYS/DAYLIGHT SAVINGS,{flag},0,0,0"


def test_fqi_trains_online_on_energyplus_after_february_29_and_is_cached(tmp_path, monkeypatch):
    pytest.importorskip("pyenergyplus")
    # 31 March (winter in zone B) to 2 April 2016 (summer), after the leap day: with the EPW flagged as a
    # common year, EnergyPlus numbered these days one short and the run ended before the last one
    dates = {"start_date": "2016-03-31", "end_date": "2016-04-02"}
    kw = {**TINY, "season_epsilon": True}
    ds = generate_dataset("B", "fqi", 2016, 0, str(tmp_path), backend="energyplus", fqi_kwargs=kw, **dates)
    md = ds.metadata
    assert md["backend"] == "energyplus" and md["env_id"] == "HVACSupermarketEplus-v0"
    assert md["episode_dates"] == ["2016-03-31", "2016-04-01", "2016-04-02"] and md["fqi_kwargs"] == kw
    ep = np.asarray(ds.infos["episode"])
    assert ds.timeouts.sum() == 3 and (np.flatnonzero(ds.timeouts) == np.flatnonzero(np.diff(ep, append=3))).all()
    winter = ds.observations[:, I_SEASON] > 0.5
    assert winter[ep == 0].all() and not winter[ep >= 1].any()
    assert ds.action_masks[np.arange(len(ds.actions)), ds.actions].all()
    path = fqi_agent_path("B", 2016, 0, str(tmp_path), "energyplus", kw, **dates)
    assert path.exists() and path != fqi_agent_path("B", 2016, 0, str(tmp_path), "energyplus", **dates)
    # a second call loads the cached agent and dataset: no training
    monkeypatch.setattr(datasets, "train_fqi", lambda *a, **k: pytest.fail("trained again"))
    agent = load_fqi_agent("B", 2016, 0, str(tmp_path), "energyplus", kw, **dates)
    assert agent.season_epsilon and agent.season_episodes == [2, 1] and agent.episodes == 3
    assert agent.model is not None and agent.n_transitions == len(ds.rewards)
    again = generate_dataset("B", "fqi", 2016, 0, str(tmp_path), backend="energyplus", fqi_kwargs=kw, **dates)
    np.testing.assert_array_equal(again.rewards, ds.rewards)
    # the agent learnt from EnergyPlus's transitions: its replay memory is the dataset
    np.testing.assert_array_equal(np.stack(agent._obs), ds.observations)
    np.testing.assert_allclose(agent._rew, ds.rewards, rtol=1e-6)


def test_benchmark_month_parts_and_options():
    import datetime as dt
    import importlib
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks" / "hvac"))
    try:
        bench = importlib.import_module("fqi_energyplus")
    finally:
        sys.path.pop(0)
    dates = [dt.date(2017, 1, 2), dt.date(2017, 1, 3), dt.date(2017, 2, 1)]
    a = bench.monthly_parts([-2.0, -4.0, -1.0], [0.0, -2.0, -5.0], dates)
    assert a == {1: [-4.0, -3.0, -1.0], 2: [-6.0, -1.0, -5.0]}  # per month: mean return, energy, comfort
    b = bench.monthly_parts([-1.0, -1.0, -1.0], [0.0, 0.0, 0.0], dates)
    assert bench.diff_months(a, b) == {1: [-3.0, -2.0, -1.0], 2: [-5.0, 0.0, -5.0]}
    assert bench.parse_fqi_options(["gamma=0.99", "season_epsilon=true"]) == {"gamma": 0.99, "season_epsilon": True}
    for bad in (["gamma"], ["gamma=fast"]):
        with pytest.raises(SystemExit, match="--fqi-option"):
            bench.parse_fqi_options(bad)


def _bench():
    import importlib
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks" / "hvac"))
    try:
        return importlib.import_module("fqi_energyplus")
    finally:
        sys.path.pop(0)


def _trained_row(seed, options, greedy, frozen):
    pair = lambda v: {"12m": v, "6m": v - 10.0}  # noqa: E731
    return {
        "seed": seed,
        "fqi_options": options,
        "train_2016_fqi_energyplus": pair(-110.0),
        "train_2016_pi_const_energyplus": pair(-105.0),
        "greedy_2016_fqi_energyplus": None if greedy is None else pair(greedy),
        "fqi_frozen_energyplus": pair(frozen),
        "pi_const_energyplus": pair(-122.0),
        "fqi_frozen_rc": pair(-77.0),
    }


def test_selection_summary_picks_on_the_greedy_2016_return_among_settings_run_for_every_seed():
    bench = _bench()
    report = {
        "B": {
            "pi_const_rc": {"12m": -77.0, "6m": -88.0},  # not a trained row: ignored
            "trained_energyplus": _trained_row(0, {}, -104.0, -125.0),
            "trained_energyplus-season_epsilon=True": _trained_row(0, {"season_epsilon": True}, -103.0, -120.0),
            # the best greedy return of seed 0, but run for seed 0 only: never selected
            "trained_energyplus-gamma=0.99": _trained_row(0, {"gamma": 0.99}, -90.0, -200.0),
            "trained_energyplus-seed1": _trained_row(1, {}, -103.0, -119.0),
            "trained_energyplus-season_epsilon=True-seed1": _trained_row(1, {"season_epsilon": True}, -105.0, -124.0),
        },
        "E": {
            "trained_energyplus": _trained_row(0, {}, None, -97.0),
            "trained_energyplus-season_epsilon=True": _trained_row(0, {"season_epsilon": True}, -92.0, -95.0),
        },
    }
    text = bench.selection_summary(report)
    b, e = text.split("Zone E")
    assert "| 0 | season_epsilon=True | -110.00 / -120.00 | -103.00 / -113.00 | -120.00 / -130.00" in b
    assert b.count("**selected**") == 2 and "| 0 | gamma=0.99 |" in b and "not a candidate" in b
    selected = [line.split(" | ")[1] for line in b.splitlines() if "**selected**" in line]
    assert selected == ["season_epsilon=True", "default"]  # seed 0, seed 1
    # the mean of the selected agents (-120, -119) against PI-CONST -122
    assert "mean 2017 on EnergyPlus: -119.50 / -129.50 against PI-CONST -122.00 / -132.00 (+2.50 / +2.50)" in b
    assert "**selected**" not in e and e.count("not ranked") == 2 and "Selected agents" not in e
