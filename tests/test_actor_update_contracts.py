"""The actor update's lambda and losses, stated for both algorithms (thesis Algorithms 6/7):
lambda = alpha / mean |Q_1(s, pi(s))| with BC and 1 / mean |Q_1| without, only a zero mean guarded, and the
default mini-batch of 256. Part of the mutation benchmark's selections for td3bc and td4bc (docs/mutation.md).
"""

from __future__ import annotations

import numpy as np
import pytest
from stable_baselines3.common.logger import Logger

from sb3_offline import TD3BC, TD4BC
from tests._toy import fix_critics, random_continuous_data, random_discrete_data, train_log

TINY = dict(policy_kwargs=dict(net_arch=[16, 16]), batch_size=32)
DATA = {TD3BC: random_continuous_data, TD4BC: random_discrete_data}


def _model(algo, **kwargs):
    return algo.load_dataset(DATA[algo](n=128), **{**TINY, "seed": 0, **kwargs})


@pytest.mark.parametrize("algo", [TD3BC, TD4BC])
def test_without_bc_lambda_is_one_over_mean_abs_q_and_the_loss_is_the_rl_term(algo, tmp_path):
    # use_bc=False (naive fine-tuning / plain TD3): lambda = 1 / mean |Q_1(s, pi(s))|, actor loss = RL term
    model = _model(algo, use_bc=False, alpha=7.0, learning_rate=1e-5, policy_delay=1)
    fix_critics(model, 50.0, 60.0)
    log = train_log(model, tmp_path, 4)
    np.testing.assert_allclose(log["train/rl_loss"], -1.0, rtol=1e-4)  # -lambda mean Q with Q > 0
    np.testing.assert_allclose(log["train/lambda"] * log["train/q_pi_mean"], 1.0, rtol=1e-4)
    np.testing.assert_allclose(log["train/actor_loss"], log["train/rl_loss"], rtol=1e-6)
    assert (log["train/bc_loss"] > 0).all() and (log["train/bc_coef"] == 0.0).all()


@pytest.mark.parametrize("algo", [TD3BC, TD4BC])
def test_lambda_is_alpha_over_mean_abs_q_also_for_small_q(algo, tmp_path):
    # only a zero mean |Q| is guarded (clamped at 1e-8): |Q| = 0.01 gives lambda = alpha / 0.01
    model = _model(algo, alpha=2.0, learning_rate=0.0, policy_delay=1)
    fix_critics(model, 0.01, 0.02)
    log = train_log(model, tmp_path, 2)
    np.testing.assert_allclose(log["train/lambda"], 200.0, rtol=1e-4)
    np.testing.assert_allclose(log["train/rl_loss"], -2.0, rtol=1e-4)


@pytest.mark.parametrize("algo", [TD3BC, TD4BC])
def test_train_samples_the_default_batch_of_256(algo):
    model = _model(algo)
    sizes = []
    sample = model.replay_buffer.sample
    model.replay_buffer.sample = lambda batch_size: sizes.append(batch_size) or sample(batch_size)
    model.set_logger(Logger(None, []))
    model.train(gradient_steps=2)  # SB3 passes batch_size; called without, it is the paper's 256
    assert sizes == [256, 256]
