"""Benchmark fixes of issue 12 section 3 on the EnergyPlus backend (a few days each; skipped without pyenergyplus)."""

import numpy as np
import pytest

pytest.importorskip("pyenergyplus")

from hvac_gym.controllers import PIConstController  # noqa: E402
from hvac_gym.energyplus import HVACSupermarketEplusEnv  # noqa: E402
from hvac_gym.env import KPI_NAMES  # noqa: E402
from hvac_gym.evaluation import evaluate_year, run_episode  # noqa: E402
from hvac_gym.offline.datasets import generate_dataset  # noqa: E402

PI = PIConstController()
PERIOD = {"start_date": "2017-01-09", "end_date": "2017-01-11"}  # Monday to Wednesday, winter in zone E


def _day(env, obs):
    """Rewards and infos of the rest of the day under PI-CONST."""
    rows = []
    run_episode(env, lambda o, m: PI(o), obs, None, lambda *step: rows.append(step))
    return np.array([row[3] for row in rows]), [row[6] for row in rows]


def test_jump_agrees_with_sequence_and_night_kpis_are_reported():
    seq = HVACSupermarketEplusEnv(zone="E", year=2017, night_cost=True, **PERIOD)
    jump = HVACSupermarketEplusEnv(zone="E", year=2017, **PERIOD)
    try:
        obs, info = seq.reset(seed=0)
        for _ in range(2):
            _day(seq, obs)
            obs, info = seq.reset()
        assert info["date"] == "2017-01-11"
        # the night after a day's closing, run by EnergyPlus: all six units heat on their set-back thermostats
        assert info["night_building_gas_kwh"] > 0.0 and info["night_cost_eur"] > 0.0
        r_seq, infos = _day(seq, obs)
        lam = seq.params.reward.lam
        first = infos[0]
        assert first["night_cost_eur"] == info["night_cost_eur"]  # night_cost=True: charged to the first step
        scope = "building_cost_eur" if seq.params.reward.cost_scope == "building" else "sales_cost_eur"
        assert first["cost_eur"] == pytest.approx(first[scope] + info["night_cost_eur"])
        assert first["reward_energy"] == pytest.approx(-lam * first["cost_eur"])
        for r, i in zip(r_seq, infos, strict=True):
            assert r == pytest.approx(i["reward_energy"] + i["reward_comfort"] + i["reward_infeasible"], abs=1e-12)
        kpi = infos[-1]["kpis"]
        assert set(kpi) == set(KPI_NAMES) and kpi["return"] == pytest.approx(r_seq.sum())
        assert kpi["night_building_gas_kwh"] == info["night_building_gas_kwh"]
        assert kpi["building_gas_kwh"] == pytest.approx(sum(i["building_gas_kwh"] for i in infos))
        # a jump to the same day (a new run, EnergyPlus warm-up + WARMUP_DAYS of PI-CONST) sees the same building
        obs, info_j = jump.reset(seed=0, options={"day": "2017-01-11"})
        r_jump, _ = _day(jump, obs)
        day_cost_part = r_seq.sum() + lam * info["night_cost_eur"]  # the jump env does not cost the night
        assert r_jump.sum() == pytest.approx(day_cost_part, rel=0.02)
        # the night reported after a jump is the one after the last warm-up day, not the warm-up days
        assert info_j["night_building_gas_kwh"] == pytest.approx(info["night_building_gas_kwh"], rel=0.2)
    finally:
        seq.close()
        jump.close()


def test_evaluate_year_and_generate_dataset_on_energyplus(tmp_path):
    kw = dict(start_date="2017-01-09", end_date="2017-01-09")
    res = evaluate_year("pi-const", "E", 2017, backend="energyplus", **kw)
    assert res.backend == "energyplus" and res.controllable == {}  # constant policies: off by default here
    rc = evaluate_year("pi-const", "E", 2017, backend="rc", controllable=False, **kw)
    assert len(res.returns) == len(rc.returns) == 1 and res.returns[0] != rc.returns[0]
    np.testing.assert_allclose(res.returns_energy + res.returns_comfort, res.returns)
    kw16 = dict(start_date="2016-01-11", end_date="2016-01-11")  # a Monday
    ds = generate_dataset("E", "pi-const", 2016, cache_dir=str(tmp_path), backend="energyplus", **kw16)
    assert ds.metadata["env_id"] == "HVACSupermarketEplus-v0" and ds.metadata["backend"] == "energyplus"
    assert len(ds.rewards) == 50 and ds.timeouts[-1]
