"""hvac_gym baselines (PI-CONST, FQI), dataset generation and the evaluation helper."""

from __future__ import annotations

import numpy as np
import pytest

import hvac_gym
from hvac_gym.controllers import FQIController, PIConstController
from hvac_gym.env import N_ACTIONS, OBS_DIM, HVACSupermarketEnv, action_mask
from hvac_gym.evaluation import YearResult, evaluate_year
from hvac_gym.offline.datasets import cache_path, dataset_action_counts, generate_dataset, main, rollout
from hvac_gym.offline.plots import plot_action_heatmaps

SHORT = {"start_date": "2016-04-10", "end_date": "2016-04-20"}  # spans E's end of heating season


def test_exports():
    for name in ("action_mask", "HVACSupermarketEnv", "PIConstController", "FQIController"):
        assert hasattr(hvac_gym, name)
    assert hvac_gym.generate_dataset is generate_dataset and hvac_gym.evaluate_year is evaluate_year


def test_pi_const_uses_three_actions_and_is_feasible():
    env = HVACSupermarketEnv(zone="E", year=2016, **SHORT)
    data = rollout(env, PIConstController())
    assert set(np.unique(data["actions"])) == {4, 10, 14}
    assert data["action_masks"][np.arange(len(data["actions"])), data["actions"]].all()
    ts = data["infos"]["timestep"]
    assert (data["actions"][(ts <= 2) | (ts >= 49)] == 14).all()
    with pytest.raises(ValueError, match="winter_action"):
        PIConstController(winter_action=9)


def test_generate_dataset_format_and_cache(tmp_path):
    from sb3_offline.datasets import OfflineDataset

    ds = generate_dataset("E", "pi-const", 2016, seed=0, cache_dir=str(tmp_path), **SHORT)
    assert isinstance(ds, OfflineDataset)
    n = len(ds.rewards)
    assert n == 11 * 50  # 11 opening days (Easter Sunday, 27 March, is outside the window)
    assert ds.observations.shape == (n, 28) and ds.actions.dtype == np.int64
    assert ds.action_masks.shape == (n, N_ACTIONS) and ds.action_masks.dtype == bool
    assert not ds.terminals.any() and ds.timeouts.sum() == 11
    np.testing.assert_array_equal(ds.action_masks, action_mask(ds.observations))
    np.testing.assert_array_equal(ds.observations[1:50], ds.next_observations[:49])  # contiguous days
    md = ds.metadata
    assert md["zone"] == "E" and md["controller"] == "pi-const" and md["year"] == 2016 and md["seed"] == 0
    assert md["behavior_return_12m"] == pytest.approx(float(ds.rewards.sum()) / 11, rel=1e-4)
    counts = dataset_action_counts(ds)
    assert counts["winter"].sum() == 6 * 50 and counts["summer"].sum() == 5 * 50  # heating ends 15 April
    assert set(np.flatnonzero(counts["winter"].sum(axis=1))) == {4, 14}
    path = cache_path("E", "pi-const", 2016, 0, str(tmp_path), **SHORT)
    assert path.exists()
    again = generate_dataset("E", "pi-const", 2016, seed=0, cache_dir=str(tmp_path), **SHORT)
    np.testing.assert_array_equal(again.observations, ds.observations)
    with pytest.raises(ValueError, match="unknown controller"):
        generate_dataset("E", "mpc", cache_dir=str(tmp_path))


def test_cli(tmp_path, capsys):
    # the CLI on a small cached dataset: generate it once through the API, the CLI loads it
    generate_dataset("B", "pi-const", 2016, seed=0, cache_dir=str(tmp_path))
    assert (
        main(
            ["--zone", "B", "--controller", "pi-const", "--cache-dir", str(tmp_path), "--out-dir", str(tmp_path / "o")]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "18092 transitions" in out
    assert (tmp_path / "o" / "hvac-B-pi-const-2016-v0.npz").exists()


def test_fqi_tiny_online_training():
    env = HVACSupermarketEnv(zone="B", year=2016, start_date="2016-03-29", end_date="2016-04-03")
    agent = FQIController(n_estimators=4, n_iterations=2, warm_iterations=1, refit_every=2, seed=0)
    data = rollout(env, agent, learn=True)
    assert agent.model is not None and agent.n_transitions == len(data["rewards"]) == 6 * 50
    assert data["action_masks"][np.arange(len(data["actions"])), data["actions"]].all()
    # explores: epsilon starts at 1 (uniform over the feasible actions), and 29 March - 3 April spans both
    # seasons of zone B, so every one of the 15 actions is tried
    assert set(np.unique(data["actions"])) == set(range(N_ACTIONS))
    # the fitted Q is a regression of the Bellman targets: from scratch, one sweep fits Q(s, a) ~ r(s, a)
    fresh = FQIController(n_estimators=8, n_iterations=1, min_samples_leaf=2, seed=0)
    for o, a, r, no, d in zip(
        data["observations"], data["actions"], data["rewards"], data["next_observations"], data["timeouts"], strict=True
    ):
        fresh.observe(o, a, r, no, d)
    fresh.fit(1)
    q_taken = fresh.q_values(data["observations"])[np.arange(len(data["actions"])), data["actions"]]
    assert np.corrcoef(q_taken, data["rewards"])[0, 1] > 0.9
    # a second sweep bootstraps: Q(s, a) ~ r + gamma * max_a' feasible Q_1(s', a'), zero at the end of the day
    q1_next = np.where(action_mask(data["next_observations"]), fresh.q_values(data["next_observations"]), -np.inf)
    target = data["rewards"] + fresh.gamma * np.where(data["timeouts"], 0.0, q1_next.max(axis=1))
    fresh.fit(1)
    q2_taken = fresh.q_values(data["observations"])[np.arange(len(data["actions"])), data["actions"]]
    assert np.corrcoef(q2_taken, target)[0, 1] > 0.9
    assert np.abs(q2_taken - target).mean() < np.abs(q_taken - target).mean()
    # greedy prediction = argmax of Q over the feasible actions only
    obs5 = data["observations"][:5]
    acts, _ = agent.predict(obs5)
    masks = action_mask(obs5)
    np.testing.assert_array_equal(acts, np.argmax(np.where(masks, agent.q_values(obs5), -np.inf), axis=1))
    assert masks[np.arange(5), acts].all()


def test_evaluate_year_with_callable_and_sb3_like_model(tmp_path):
    res = evaluate_year(PIConstController(), "B", 2017, n_episodes=6)
    assert isinstance(res, YearResult) and len(res.returns) == 6
    assert res.mean_12m == pytest.approx(res.returns.mean()) and np.isnan(res.mean_6m)
    assert res.action_counts["winter"].shape == (N_ACTIONS, 50)
    assert res.action_counts["winter"].sum() == 300 and res.action_counts["summer"].sum() == 0
    assert res.action_counts["winter"][14, :2].sum() == 12

    class MaskedModel:
        def __init__(self):
            self.seen = 0

        def predict(self, obs, state=None, episode_start=None, deterministic=False, action_masks=None):
            assert deterministic and action_masks is not None
            self.seen += 1
            return np.array(int(np.flatnonzero(action_masks)[-1])), None

    m = MaskedModel()
    res2 = evaluate_year(m, "E", 2017, n_episodes=2, start_date="2017-06-30")
    assert m.seen == 100 and len(res2.returns) == 2
    assert res2.episode_dates[0].isoformat() == "2017-06-30" and np.isfinite(res2.mean_6m)
    fig = plot_action_heatmaps(res, tmp_path / "h.png")
    # the two panels show exactly the counts (action x time-step), and a real PNG was written
    np.testing.assert_array_equal(fig.axes[0].images[0].get_array(), res.action_counts["winter"])
    np.testing.assert_array_equal(fig.axes[1].images[0].get_array(), res.action_counts["summer"])
    assert [ax.get_title() for ax in fig.axes[:2]] == ["winter", "summer"]
    assert (tmp_path / "h.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_evaluate_year_finetune_protocol():
    from stable_baselines3.common.callbacks import BaseCallback, ConvertCallback

    class FakeFinetuner:
        logger = None
        num_timesteps = 0

        def get_env(self):
            return None

        def predict(self, obs, deterministic=True):
            return np.array(7), None

        def finetune(self, env, total_timesteps, conservative=True, eps_start=0.2, callback=None, **kw):
            # a plain callable, as SB3's learn() accepts it (wrapped in ConvertCallback)
            assert callable(callback) and not isinstance(callback, BaseCallback)
            callback = ConvertCallback(callback)
            self.total = total_timesteps
            callback.init_callback(self)
            obs, _ = env.reset()
            for _ in range(total_timesteps):
                obs, r, term, trunc, info = env.step(7)
                callback.update_locals({"infos": [info]})
                callback.on_step()
                if term or trunc:
                    obs, _ = env.reset()
            return self

    fake = FakeFinetuner()
    res = evaluate_year(fake, "E", 2017, finetune={"conservative": True, "eps_start": 0.02}, n_episodes=3)
    assert fake.total == 150 and len(res.returns) == 3 and len(res.episode_dates) == 3
    assert res.action_counts["winter"][7].sum() == 150
    plain = evaluate_year(lambda o: 7, "E", 2017, n_episodes=3)
    np.testing.assert_allclose(res.returns, plain.returns, rtol=1e-6)


def test_evaluate_fqi_keeps_learning():
    env = HVACSupermarketEnv(zone="B", year=2016, start_date="2016-06-01", end_date="2016-06-06")
    agent = FQIController(n_estimators=4, n_iterations=2, warm_iterations=1, refit_every=2, seed=1)
    rollout(env, agent, learn=True)
    n0 = agent.n_transitions
    res = evaluate_year(agent, "B", 2017, n_episodes=2, start_date="2017-06-01")
    assert len(res.returns) == 2 and agent.n_transitions == n0  # the caller's agent is not mutated
    res_frozen = evaluate_year(agent, "B", 2017, n_episodes=2, start_date="2017-06-01", fqi_online=False)
    # frozen: exactly the greedy policy over the feasible actions (no exploration, no learning)
    greedy = evaluate_year(lambda o: agent.greedy(o), "B", 2017, n_episodes=2, start_date="2017-06-01")
    np.testing.assert_array_equal(res_frozen.returns, greedy.returns)
    for s in ("winter", "summer"):
        np.testing.assert_array_equal(res_frozen.action_counts[s], greedy.action_counts[s])
    # online: epsilon-greedy at fqi_epsilon; with epsilon 1 it explores (other actions than greedy)
    explore = evaluate_year(agent, "B", 2017, n_episodes=2, start_date="2017-06-01", fqi_epsilon=1.0)
    assert (explore.action_counts["summer"] != greedy.action_counts["summer"]).any()
    assert agent.n_transitions == n0


def test_default_cache_is_reused_for_other_cache_dirs(tmp_path, monkeypatch):
    monkeypatch.setenv("SB3_OFFLINE_CACHE", str(tmp_path / "root"))
    ds = generate_dataset("B", "pi-const", 2016, **SHORT)
    assert cache_path("B", "pi-const", 2016, 0, None, **SHORT).parent == tmp_path / "root" / "hvac"
    other = generate_dataset("B", "pi-const", 2016, cache_dir=str(tmp_path / "other"), **SHORT)
    np.testing.assert_array_equal(other.rewards, ds.rewards)
    assert cache_path("B", "pi-const", 2016, 0, str(tmp_path / "other"), **SHORT).exists()


def test_long_steps_log_progress_lines_with_rate_and_eta(caplog, monkeypatch):
    import logging

    import hvac_gym.controllers as controllers
    import hvac_gym.evaluation as evaluation

    # a zero interval makes every update a line (the default is one line every 10 s)
    monkeypatch.setattr(evaluation, "PROGRESS_INTERVAL_S", 0.0)
    with caplog.at_level(logging.INFO, logger="hvac_gym"):  # evaluation logs through the stdlib, not sb3_offline
        evaluate_year("pi-const", "B", 2017, n_episodes=3, controllable=False)
    lines = [r.getMessage() for r in caplog.records if r.name == "hvac_gym"]
    assert lines[0] == "evaluating PI-CONST on zone B 2017: started (3 days)"
    assert any(
        ln.startswith("evaluating PI-CONST on zone B 2017: 2/3 days (66.7%)") and "days/s" in ln and "ETA" in ln
        for ln in lines
    )
    assert lines[-1].startswith("evaluating PI-CONST on zone B 2017: done, 3 days in")
    caplog.clear()
    agent = FQIController(n_estimators=2, n_iterations=2, refit_every=1, seed=0)
    env = HVACSupermarketEnv(zone="B", year=2016, start_date="2016-06-01", end_date="2016-06-01")
    with caplog.at_level(logging.INFO, logger=controllers.FQI_LOGGER_NAME):
        rollout(env, agent, learn=True)
    fit = [r.getMessage() for r in caplog.records if r.name == "hvac_gym.fqi"]
    assert fit[0] == "FQI fit (50 transitions, 2 iteration(s), 16 ensembles each): started (2 iterations)"
    assert any("1/2 iterations (50.0%)" in ln and "ETA" in ln for ln in fit) and "done, 2 iterations" in fit[-1]


def test_simulator_modules_do_not_import_sb3_offline():
    import subprocess
    import sys

    # hvac_gym.evaluation too (issue 12): it logs through the stdlib, not sb3_offline's ProgressLog (torch)
    code = (
        "import sys; import hvac_gym, hvac_gym.env, hvac_gym.params, hvac_gym.weather, hvac_gym.prices, "
        "hvac_gym.calendar, hvac_gym.physics, hvac_gym.evaluation, hvac_gym.backends; "
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('sb3_offline', 'torch', 'stable_baselines3')); "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr


def _synthetic_bandit(n: int, seed: int):
    """One-step transitions whose reward is a large action-independent part (range 100) plus a small
    action effect: +1 for the best action ``best(s) = 3 if s_1 > 0 else 9``, 0 for the others."""
    rng = np.random.default_rng(seed)
    obs = np.zeros((n, OBS_DIM), dtype=np.float32)  # three informative features, the others constant
    obs[:, :3] = rng.uniform(-1.0, 1.0, size=(n, 3))
    act = rng.integers(0, N_ACTIONS, size=n)
    best = np.where(obs[:, 1] > 0, 3, 9)
    rew = -50.0 * obs[:, 0] + (act == best)
    return obs, act, rew, best


def _fqi_on(obs, act, rew, **kw) -> FQIController:
    agent = FQIController(n_estimators=10, min_samples_leaf=5, seed=0, **kw)
    for o, a, r in zip(obs, act, rew, strict=True):
        agent.observe(o, a, r, o, True, np.ones(N_ACTIONS, dtype=bool))
    agent.fit(1)
    return agent


def test_fqi_decomposition_q_is_v_plus_residual_and_recovers_the_best_action():
    obs, act, rew, _ = _synthetic_bandit(3000, seed=0)
    test_obs, _, _, best = _synthetic_bandit(400, seed=1)
    adv = _fqi_on(obs, act, rew)
    plain = _fqi_on(obs, act, rew, advantage=False)
    assert adv.value_model is not None and plain.value_model is None
    # Q(s, a) = V(s) + A_a(s): the shared ensemble plus the action's residual ensemble
    v = adv.state_values(test_obs)
    resid = np.stack([adv._predict(m, test_obs) for m in adv.model], axis=1)
    np.testing.assert_allclose(adv.q_values(test_obs), v[:, None] + resid)
    # the residuals are small (the action effect), the shared part carries the large uncontrollable value
    assert np.abs(resid).max() < 0.05 * np.ptp(v)
    # greedy = masked argmax of Q; the decomposition finds the best action, per-action regressions of the
    # whole value mostly do not (their errors exceed the gap of 1 between actions)
    full = np.ones((len(test_obs), N_ACTIONS), dtype=bool)
    acc_adv = (adv.predict(test_obs, action_masks=full)[0] == best).mean()
    acc_plain = (plain.predict(test_obs, action_masks=full)[0] == best).mean()
    assert acc_adv > 0.9 and acc_plain < 0.5
    only = np.zeros(N_ACTIONS, dtype=bool)
    only[[0, 5]] = True  # neither best action allowed: the greedy pick stays in the mask
    picks = [adv.greedy(o, only) for o in test_obs[:20]]
    assert set(picks) <= {0, 5}
    q = adv.q_values(test_obs[:20])
    np.testing.assert_array_equal(picks, np.where(q[:, 0] >= q[:, 5], 0, 5))


def test_fqi_decomposition_untried_action_gets_the_state_value():
    obs, act, rew, _ = _synthetic_bandit(1500, seed=2)
    act = np.where(act == 7, 6, act)  # action 7 never tried
    adv = _fqi_on(obs, act, rew)
    assert adv.model[7] is None
    np.testing.assert_allclose(adv.q_values(obs[:50])[:, 7], adv.state_values(obs[:50]))
    plain = _fqi_on(obs, act, rew, advantage=False)
    np.testing.assert_allclose(plain.q_values(obs[:50])[:, 7], rew.mean(), rtol=1e-5)
    np.testing.assert_array_equal(plain.state_values(obs[:50]), 0.0)
