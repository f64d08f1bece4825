"""TD4BC on the HVAC benchmark end to end: dataset -> offline training -> masked evaluation -> fine-tuning."""

from __future__ import annotations

import numpy as np
import pytest

import hvac_gym
from hvac_gym.evaluation import evaluate_year
from sb3_offline import TD4BC


def test_td4bc_trains_on_hvac_data_and_never_requests_an_infeasible_action(tmp_path):
    from hvac_gym.offline.datasets import generate_dataset

    dataset = generate_dataset("B", "pi-const", year=2016, cache_dir=str(tmp_path), end_date="2016-01-31")
    assert dataset.action_masks is not None and dataset.n_episodes >= 20
    # a small alpha weights the BC term: 300 steps are enough to imitate PI-CONST's winter setpoint (action 4)
    model = TD4BC.load_dataset(
        dataset,
        action_mask_fn=hvac_gym.action_mask,
        alpha=0.1,
        policy_kwargs=dict(net_arch=[32, 32]),
        batch_size=64,
        seed=0,
    ).learn_offline(300)
    result = evaluate_year(model, "B", year=2017, n_episodes=3)
    assert len(result.returns) == 3
    winter = result.action_counts["winter"].sum(axis=1)
    assert winter.sum() == 150 and winter[4] >= 0.8 * 150  # learned from the data, not an arbitrary action
    # the evaluation is exactly the model's masked greedy policy run through the days
    env = hvac_gym.HVACSupermarketEnv(zone="B", year=2017)
    obs, info = env.reset(seed=0)
    manual = []
    for ep in range(3):
        if ep:
            obs, info = env.reset()
        ret, done = 0.0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True, action_masks=info["action_mask"])
            obs, r, _, done, info = env.step(int(action))
            ret += r
        manual.append(ret)
    np.testing.assert_array_equal(result.returns, manual)
    # predict without caller masks (action_mask_fn) only ever asks the env for feasible actions
    env = hvac_gym.HVACSupermarketEnv(zone="B", year=2017)
    obs, info = env.reset(seed=0)
    for _ in range(40):
        action, _ = model.predict(obs, deterministic=True)
        assert info["action_mask"][int(action)]
        obs, _, term, trunc, info = env.step(int(action))
        assert info["action_feasible"]
        if term or trunc:
            obs, info = env.reset()


def test_evaluate_year_fine_tunes_a_real_td4bc_model(tmp_path):
    from hvac_gym.offline.datasets import generate_dataset

    dataset = generate_dataset("E", "pi-const", year=2016, cache_dir=str(tmp_path), end_date="2016-01-15")
    model = TD4BC.load_dataset(
        dataset, action_mask_fn=hvac_gym.action_mask, policy_kwargs=dict(net_arch=[32, 32]), batch_size=64, seed=0
    ).learn_offline(50)
    n_offline = len(model.replay_buffer)
    result = evaluate_year(model, "E", year=2017, n_episodes=2, finetune=dict(conservative=True, eps_start=0.02))
    assert len(result.returns) == 2 and [d.isoformat() for d in result.episode_dates] == ["2017-01-02", "2017-01-03"]
    # the returns are those of the transitions the model stored while fine-tuning (2 days x 50 steps)
    assert len(model.replay_buffer) == n_offline + 100 and model.replay_buffer.n_offline == n_offline
    online = {k: v[n_offline:].cpu().numpy() for k, v in model.replay_buffer.fields().items()}
    assert float(online["rewards"].sum()) == pytest.approx(float(result.returns.sum()), rel=1e-5)
    assert online["rewards"][:50].sum() == pytest.approx(result.returns[0], rel=1e-5)
    # ... and the action counts of the result are the actions the model took
    counts = result.action_counts["winter"].sum(axis=1) + result.action_counts["summer"].sum(axis=1)
    np.testing.assert_array_equal(counts, np.bincount(online["actions"], minlength=15))
