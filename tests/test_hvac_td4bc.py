"""TD4BC on the HVAC benchmark end to end: dataset -> offline training -> masked evaluation -> fine-tuning."""

from __future__ import annotations

import numpy as np

import hvac_gym
from hvac_gym.evaluation import evaluate_year
from sb3_offline import TD4BC


def test_td4bc_trains_on_hvac_data_and_never_requests_an_infeasible_action(tmp_path):
    from hvac_gym.datasets import generate_dataset

    dataset = generate_dataset("B", "pi-const", year=2016, cache_dir=str(tmp_path), end_date="2016-01-31")
    assert dataset.action_masks is not None and dataset.n_episodes >= 20
    model = TD4BC.load_dataset(
        dataset, action_mask_fn=hvac_gym.action_mask, policy_kwargs=dict(net_arch=[32, 32]), batch_size=64, seed=0
    ).learn_offline(100)
    result = evaluate_year(model, "B", year=2017, n_episodes=3)
    assert len(result.returns) == 3 and np.isfinite(result.returns).all()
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
    from hvac_gym.datasets import generate_dataset

    dataset = generate_dataset("E", "pi-const", year=2016, cache_dir=str(tmp_path), end_date="2016-01-15")
    model = TD4BC.load_dataset(
        dataset, action_mask_fn=hvac_gym.action_mask, policy_kwargs=dict(net_arch=[32, 32]), batch_size=64, seed=0
    ).learn_offline(50)
    n_offline = len(model.replay_buffer)
    result = evaluate_year(model, "E", year=2017, n_episodes=2, finetune=dict(conservative=True, eps_start=0.02))
    assert len(result.returns) == 2 and np.isfinite(result.returns).all()
    assert len(model.replay_buffer) > n_offline and model.replay_buffer.n_offline == n_offline
