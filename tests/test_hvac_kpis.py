"""Benchmark fixes of issue 12 section 3 on the RC backend: jumps from a continuous run, night energy,
start-day offsets for vector envs, episode KPIs and the reward split, and the evaluation helper."""

import pickle

import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

from hvac_gym import controllers
from hvac_gym.backends import day_offsets, env_class, make_env, vec_env_fns
from hvac_gym.controllers import PIConstController
from hvac_gym.energyplus import HVACSupermarketEplusEnv
from hvac_gym.env import KPI_NAMES, REFERENCE_SUMMER_ACTION, REFERENCE_WINTER_ACTION, HVACSupermarketEnv
from hvac_gym.evaluation import ConstantPolicy, evaluate_year, pi_const, run_episode, run_episodes
from hvac_gym.offline.datasets import cache_path, generate_dataset

PI = PIConstController()


def _day(env, obs):
    """Rewards and infos of the rest of the day under PI-CONST."""
    rows = []
    run_episode(env, lambda o, m: PI(o), obs, None, lambda *step: rows.append(step))
    return np.array([row[3] for row in rows]), [row[6] for row in rows]


@pytest.mark.parametrize(("zone", "days"), [("E", ("2017-01-10", "2017-04-20")), ("B", ("2017-02-14", "2017-04-20"))])
def test_a_jump_starts_from_the_state_of_a_continuous_run(zone, days):
    # the sequential run: PI-CONST from 1 January; a jump must see the same building (issue 12: E 2017-04-20 gave
    # -2433 in sequence vs -824 by jump with a two-day warm-up)
    seq = HVACSupermarketEnv(zone=zone, year=2017, end_date=days[-1])
    obs, info = seq.reset(seed=0)
    seq_returns = {}
    while True:
        r, _ = _day(seq, obs)
        seq_returns[info["date"]] = r.sum()
        if info["date"] == days[-1]:
            break
        obs, info = seq.reset()
    for day in days:
        jump = HVACSupermarketEnv(zone=zone, year=2017, start_date="2017-01-02")
        obs, info = jump.reset(seed=0, options={"day": day})
        r, _ = _day(jump, obs)
        assert r.sum() == pytest.approx(seq_returns[day], rel=0.02), day
        # a period that starts on the day (a cold start) agrees too
        cold = HVACSupermarketEnv(zone=zone, year=2017, start_date=day, end_date=day)
        obs, _ = cold.reset(seed=0)
        r_cold, _ = _day(cold, obs)
        assert r_cold.sum() == pytest.approx(seq_returns[day], rel=0.02), day


def test_reference_rule_is_the_pi_const_controller():
    assert (REFERENCE_WINTER_ACTION, REFERENCE_SUMMER_ACTION) == (
        controllers.PI_CONST_WINTER_ACTION,
        controllers.PI_CONST_SUMMER_ACTION,
    )
    env = HVACSupermarketEnv(zone="B", year=2017)
    for day in ("2017-01-16", "2017-07-17"):
        obs, _ = env.reset(options={"day": day})
        done = False
        while not done:
            assert pi_const(obs) == PI(obs)
            obs, _, _, done, _ = env.step(PI(obs))


def test_night_energy_is_reported_and_optionally_costed():
    kw = dict(zone="E", year=2017, start_date="2017-01-09", end_date="2017-01-10", night_setback_heat=19.0)
    plain, costed = HVACSupermarketEnv(**kw), HVACSupermarketEnv(night_cost=True, **kw)
    for ep in range(2):
        obs_p, info_p = plain.reset(seed=0) if ep == 0 else plain.reset()
        obs_c, info_c = costed.reset(seed=0) if ep == 0 else costed.reset()
        assert info_p["night_gas_kwh"] > 0.0 and info_p["night_building_gas_kwh"] >= info_p["night_gas_kwh"]
        assert info_p["night_cost_eur"] > 0.0 and info_c["night_cost_eur"] == info_p["night_cost_eur"]
        r_p, inf_p = _day(plain, obs_p)
        r_c, inf_c = _day(costed, obs_c)
        lam = plain.params.reward.lam
        assert r_c[0] == pytest.approx(r_p[0] - lam * info_p["night_cost_eur"])  # charged to the first step
        np.testing.assert_array_equal(r_c[1:], r_p[1:])
        assert inf_c[0]["night_cost_eur"] == info_p["night_cost_eur"] and inf_p[0]["night_cost_eur"] == 0.0
        assert inf_c[-1]["kpis"]["night_cost_eur"] == pytest.approx(info_p["night_cost_eur"])
        assert inf_p[-1]["kpis"]["night_gas_kwh"] == info_p["night_gas_kwh"]
    with pytest.raises(TypeError, match="night_cost must be a bool"):
        HVACSupermarketEnv(night_cost="yes")


def test_kpis_at_episode_end_and_the_reward_split():
    env = HVACSupermarketEnv(zone="B", year=2017, infeasible_penalty=0.5)
    obs, _ = env.reset(options={"day": "2017-01-16"})
    actions = [14, 14, 2, 9, 7, 6, 13, 4]  # 9 and 13 are infeasible in winter
    infos, rewards = [], []
    done, k = False, 0
    while not done:
        obs, r, _, done, info = env.step(actions[k % len(actions)])
        rewards.append(r)
        infos.append(info)
        k += 1
    for r, i in zip(rewards, infos, strict=True):
        assert r == pytest.approx(i["reward_energy"] + i["reward_comfort"] + i["reward_infeasible"], abs=1e-12)
        assert i["reward_energy"] == pytest.approx(-env.params.reward.lam * i["cost_eur"])
        assert i["reward_infeasible"] == (0.0 if i["action_feasible"] else -0.5)
    assert all("kpis" not in i for i in infos[:-1])
    kpi = infos[-1]["kpis"]
    assert set(kpi) == set(KPI_NAMES)
    assert any(not i["action_feasible"] for i in infos) and kpi["return_infeasible"] < 0.0

    def total(key):
        return sum(i[key] for i in infos)

    assert kpi["return"] == pytest.approx(sum(rewards))
    assert kpi["return_energy"] == pytest.approx(total("reward_energy"))
    assert kpi["return_comfort"] == pytest.approx(total("reward_comfort"))
    assert kpi["discomfort_kh"] == pytest.approx(total("comfort_violation_kh"))
    for key in ("electric_kwh", "gas_kwh", "building_electric_kwh", "building_gas_kwh", "cost_eur"):
        assert kpi[key] == pytest.approx(total(key)), key
    assert kpi["gas_kwh"] > 0.0 and kpi["building_gas_kwh"] > kpi["gas_kwh"]
    assert kpi["peak_gas_kw"] == pytest.approx(max(i["gas_kwh"] for i in infos) / 0.25)
    assert kpi["building_peak_electric_kw"] == pytest.approx(max(i["building_electric_kwh"] for i in infos) / 0.25)


def test_start_day_offsets_spread_vector_env_copies():
    kw = dict(zone="E", year=2017, start_date="2017-03-01", end_date="2017-03-31")
    n_days = len(HVACSupermarketEnv(**kw).episode_days)
    assert day_offsets(3, n_days) == [0, n_days // 3, 2 * n_days // 3]
    venv = DummyVecEnv(vec_env_fns(3, **kw))
    venv.seed(0)
    venv.reset()
    dates = [e.current_date for e in venv.envs]
    assert len(set(dates)) == 3
    assert [e.episode_days.index(e._day) for e in venv.envs] == day_offsets(3, n_days)
    fns = vec_env_fns(3, **kw)  # picklable, for SubprocVecEnv / AsyncVectorEnv
    assert pickle.loads(pickle.dumps(fns[2]))().start_day_offset == day_offsets(3, n_days)[2]
    same = DummyVecEnv(vec_env_fns(3, spread=False, **kw))
    same.reset()
    assert len({e.current_date for e in same.envs}) == 1
    # the copies then run the following days in sequence and wrap around at the end of the period
    env = HVACSupermarketEnv(start_day_offset=n_days - 1, **kw)
    _, info = env.reset(seed=1)
    assert info["date"] == "2017-03-31"
    env.reset()
    assert env.current_date.isoformat() == "2017-03-01"
    # "random": drawn from the seed (the same seed, the same day)
    first = {s: HVACSupermarketEnv(start_day_offset="random", **kw).reset(seed=s)[1]["date"] for s in range(6)}
    assert len(set(first.values())) > 1
    assert HVACSupermarketEnv(start_day_offset="random", **kw).reset(seed=3)[1]["date"] == first[3]
    with pytest.raises(ValueError, match="start_day_offset must be an int or 'random'"):
        HVACSupermarketEnv(start_day_offset=1.5, **kw)
    with pytest.raises(ValueError, match="sets start_day_offset itself"):
        vec_env_fns(2, start_day_offset=1, **kw)


def test_backends_and_run_episodes():
    assert env_class("rc") is HVACSupermarketEnv and env_class("energyplus") is HVACSupermarketEplusEnv
    with pytest.raises(ValueError, match="backend must be one of"):
        make_env("trnsys")
    env = make_env("rc", zone="B", year=2017, start_date="2017-05-02", end_date="2017-05-04")
    seen = []
    log = run_episodes(env, lambda o, m: PI(o), None, 0, on_episode_end=seen.append)
    assert seen == [0, 1, 2] and len(log.returns) == 3 and len(log.kpis) == 3
    assert [d.isoformat() for d in log.dates] == ["2017-05-02", "2017-05-03", "2017-05-04"]
    np.testing.assert_allclose(log.returns, [k["return"] for k in log.kpis])


def test_evaluate_year_reports_the_parts_kpis_and_controllable_figure():
    kw = dict(n_episodes=3, start_date="2017-01-09")  # three winter days
    res = evaluate_year("pi-const", "B", 2017, **kw)
    same = evaluate_year(PI, "B", 2017, controllable=False, **kw)
    np.testing.assert_array_equal(res.returns, same.returns)
    assert same.controllable == {}
    np.testing.assert_allclose(res.returns_energy + res.returns_comfort, res.returns)
    assert (
        res.kpis["discomfort_kh"]
        == res.kpis["comfort_violation_kh"]
        == sum(k["discomfort_kh"] for k in res.episode_kpis)
    )
    assert res.kpis["peak_electric_kw"] == max(k["peak_electric_kw"] for k in res.episode_kpis)
    c = res.controllable
    # every winter constant, run on its own: the best and the worst are found, the figures are differences
    winter = {w: evaluate_year(ConstantPolicy(w, 8), "B", 2017, controllable=False, **kw).mean_12m for w in range(8)}
    assert c["best_constant"]["mean_12m"] == pytest.approx(max(winter.values()))
    assert c["worst_constant"]["mean_12m"] == pytest.approx(min(winter.values()))
    assert c["best_constant"]["winter_action"] == max(winter, key=winter.get)
    assert c["vs_best_12m"] == pytest.approx(res.mean_12m - max(winter.values()))
    assert c["vs_worst_12m"] == pytest.approx(res.mean_12m - min(winter.values()))
    assert "vs best constant" in res.summary()


def test_generate_dataset_backend_names_its_cache(tmp_path):
    kw = dict(start_date="2016-01-04", end_date="2016-01-04")
    rc = cache_path("E", "pi-const", 2016, 0, str(tmp_path), **kw)
    assert cache_path("E", "pi-const", 2016, 0, str(tmp_path), "rc", **kw) == rc  # RC names unchanged
    assert cache_path("E", "pi-const", 2016, 0, str(tmp_path), "energyplus", **kw) != rc
    ds = generate_dataset("E", "pi-const", 2016, cache_dir=str(tmp_path), backend="rc", **kw)
    assert ds.metadata["backend"] == "rc" and ds.metadata["env_id"] == "HVACSupermarket-v0" and rc.exists()
    with pytest.raises(ValueError, match="backend must be one of"):
        generate_dataset("E", "pi-const", 2016, cache_dir=str(tmp_path), backend="rcx", **kw)


def test_named_policies_load_through_entry_points(monkeypatch):
    import hvac_gym.evaluation as evaluation
    import hvac_gym.offline.datasets as datasets

    calls = []
    monkeypatch.setattr(datasets, "load_fqi_agent", lambda *a, **k: calls.append((a, k)) or "agent")
    monkeypatch.delitem(evaluation.POLICY_LOADERS, "fqi", raising=False)
    # "fqi" is found in the entry-point group hvac_gym.policies (setup.cfg), not by an import in evaluation
    assert evaluation._resolve_policy("fqi", "E", 3, None, "rc", {"lam": 1.0}) == "agent"
    assert calls == [(("E", 2016, 3, None, "rc"), {"lam": 1.0})]
    with pytest.raises(ValueError, match="unknown policy name 'fqx'"):
        evaluate_year("fqx", "E", 2017, n_episodes=1)
