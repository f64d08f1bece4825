"""Off-policy evaluation (``sb3_offline.ope``): estimators against values known in closed form."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch as th
from _toy import masked_env_data, random_continuous_data
from gymnasium import spaces
from stable_baselines3.common.callbacks import StopTrainingOnNoModelImprovement
from stable_baselines3.common.logger import configure

from sb3_offline import TD3BC, TD4BC
from sb3_offline.datasets import OfflineDataset
from sb3_offline.ope import (
    CoverageWarning,
    OffPolicyEvalCallback,
    compare,
    episode_split,
    evaluate,
    evaluate_many,
)
from sb3_offline.ope.policy import policy_view

#: TD4BC on the masked env's data: its time-outs have unknown next-state masks (see ``dataset_masks``)
pytestmark = pytest.mark.filterwarnings("ignore:.*next-state mask is unknown:UserWarning")

#: small, fast FQE settings (periodic target copies converge in few steps on tabular problems)
FAST = dict(net_arch=(32, 32), learning_rate=1e-3, batch_size=64, n_ensemble=2, n_bootstrap=200)


class TablePolicy:
    """A fixed deterministic policy on one-hot observations: ``action = table[argmax(obs)]``."""

    def __init__(self, table) -> None:
        self.table = np.asarray(table, dtype=np.int64)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return self.table[np.asarray(obs).reshape(-1, np.shape(obs)[-1]).argmax(axis=1)], state


# ---------------------------------------------------------------------------------------------- tabular MDP
N_STATES, N_ACTIONS = 6, 2
NEXT = np.array([[1, 2], [3, 0], [4, 1], [-1, 2], [0, -1], [4, 3]])  # -1: terminal
REWARD = np.array([[0.5, -0.2], [1.0, 0.0], [-0.5, 0.3], [2.0, -1.0], [0.1, 1.5], [-0.3, 0.4]])
# from state 0 the policy cycles 0 -> 1 -> 3 -> 2 -> 1 ... (bootstraps through time-outs); from 5: 5 -> 4 -> end
POLICY = np.array([0, 0, 1, 1, 1, 0])


def _exact_value(gamma: float) -> np.ndarray:
    """``V^pi = (I - gamma P_pi)^-1 r_pi`` of the deterministic MDP above."""
    p = np.zeros((N_STATES, N_STATES))
    for s in range(N_STATES):
        if NEXT[s, POLICY[s]] >= 0:
            p[s, NEXT[s, POLICY[s]]] = 1.0
    return np.linalg.solve(np.eye(N_STATES) - gamma * p, REWARD[np.arange(N_STATES), POLICY])


def _mdp_data(n_episodes: int = 300, horizon: int = 30, seed: int = 0) -> OfflineDataset:
    """Uniform-random behaviour from state 0 or 5; episodes end in the terminal or at ``horizon`` (a time-out)."""
    rng = np.random.default_rng(seed)
    eye = np.eye(N_STATES, dtype=np.float32)
    obs, act, rew, nxt, term, tout = [], [], [], [], [], []
    for _ in range(n_episodes):
        s = int(rng.choice([0, 5]))
        for t in range(horizon):
            a = int(rng.integers(N_ACTIONS))
            s2 = int(NEXT[s, a])
            obs.append(eye[s]), act.append(a), rew.append(REWARD[s, a])
            nxt.append(eye[s] if s2 < 0 else eye[s2]), term.append(s2 < 0), tout.append(s2 >= 0 and t == horizon - 1)
            if s2 < 0:
                break
            s = s2
    return OfflineDataset(
        np.array(obs), np.array(act), np.array(rew, np.float32), np.array(nxt), np.array(term), np.array(tout),
        action_space=spaces.Discrete(N_ACTIONS),
    )  # fmt: skip


def test_fqe_recovers_the_exact_value_of_a_tabular_mdp():
    gamma = 0.8
    data = _mdp_data()
    settings = dict(FAST, net_arch=(64, 64), tau=1.0, target_update_interval=50)
    result = evaluate(TablePolicy(POLICY), data, "fqe", n_steps=1500, gamma=gamma, **settings)
    starts = data.observations[data.episode_starts].argmax(axis=1)
    exact = float(_exact_value(gamma)[starts].mean())  # the mean over the data's episode starts
    assert {0, 5} == set(starts.tolist())
    assert result.value == pytest.approx(exact, rel=0.02)
    assert result.ci_low <= result.value <= result.ci_high
    assert result.method == "fqe" and result.n_episodes == data.n_episodes and result.gamma == gamma


# ---------------------------------------------------------------------------------------------- bandit
MU = np.array([[0.2, 0.8, 0.5], [0.9, 0.1, 0.4], [0.3, 0.3, 0.7]])  # mean reward of (context, action)
BEHAVIOUR = np.array([[0.6, 0.2, 0.2], [0.1, 0.3, 0.6], [0.25, 0.25, 0.5]])  # beta(a | context)
TARGET = np.array([1, 0, 2])  # best action per context: true value mean(MU[c, TARGET[c]]) = 0.8


def _bandit(n: int, rng: np.random.Generator, behaviour=BEHAVIOUR) -> tuple[OfflineDataset, np.ndarray]:
    """One-step episodes: a uniform context (one-hot), a logged action, a Bernoulli reward; and beta(a_i|s_i)."""
    ctx = rng.integers(3, size=n)
    actions = (rng.random(n)[:, None] > np.cumsum(behaviour[ctx], axis=1)).sum(axis=1)
    rewards = (rng.random(n) < MU[ctx, actions]).astype(np.float32)
    obs = np.eye(3, dtype=np.float32)[ctx]
    data = OfflineDataset(
        obs, actions, rewards, obs.copy(), np.ones(n, bool), action_space=spaces.Discrete(3), metadata=None
    )
    return data, behaviour[ctx, actions]


def test_wis_is_unbiased_on_a_bandit_with_known_propensities():
    rng = np.random.default_rng(1)
    true = float(MU[np.arange(3), TARGET].mean())
    estimates, naive = [], []
    for _ in range(150):
        data, propensities = _bandit(300, rng)
        kwargs = dict(gamma=0.9, n_bootstrap=20)
        estimates.append(evaluate(TablePolicy(TARGET), data, "wis", behaviour_probs=propensities, **kwargs).value)
        naive.append(evaluate(TablePolicy(TARGET), data, "wis", behaviour_probs=np.full(300, 1 / 3), **kwargs).value)
    estimates, naive = np.asarray(estimates), np.asarray(naive)
    tolerance = 4.0 * estimates.std(ddof=1) / np.sqrt(len(estimates))
    assert abs(estimates.mean() - true) < tolerance
    assert abs(naive.mean() - true) > tolerance  # wrong propensities are detected: the check has power


def test_dr_and_wis_intervals_hold_the_true_bandit_value():
    data, propensities = _bandit(1500, np.random.default_rng(2))
    true = float(MU[np.arange(3), TARGET].mean())
    for method in ("wis", "dr"):
        r = evaluate(TablePolicy(TARGET), data, method, n_steps=300, gamma=0.9, behaviour_probs=propensities, **FAST)
        assert r.ci_low <= true <= r.ci_high, (method, r)
        assert abs(r.value - true) < 0.05
    fitted = evaluate(TablePolicy(TARGET), data, "wis", gamma=0.9, n_bootstrap=200)  # behaviour cloned
    assert fitted.ci_low <= true <= fitted.ci_high and fitted.details["coverage_share"] == 0.0


def test_coverage_warning_names_the_share():
    # beta gives action 2 probability 0.01 in every context; the policy takes it in context 0 only
    rare = np.array([[0.495, 0.495, 0.01]] * 3)
    data, _ = _bandit(600, np.random.default_rng(3), behaviour=rare)
    probs = np.broadcast_to(rare[0], (len(data), 3))
    share = float((data.observations.argmax(axis=1) == 0).mean())
    policy = TablePolicy([2, 0, 1])
    with pytest.warns(CoverageWarning, match=rf"puts {100 * share:.1f} % of its probability mass"):
        result = evaluate(policy, data, "wis", gamma=0.9, behaviour_probs=probs, n_bootstrap=50)
    assert result.details["coverage_share"] == pytest.approx(share)


def _verdict_data(seed: int = 0) -> OfflineDataset:
    """One-step episodes, uniform behaviour over 3 actions of mean rewards 0, 0.5, 1 (noise 0.2): V(beta) = 0.5."""
    rng = np.random.default_rng(seed)
    n = 1000
    ctx = rng.integers(3, size=n)
    actions = rng.integers(3, size=n)
    rewards = (0.5 * actions + rng.normal(0, 0.2, n)).astype(np.float32)
    obs = np.eye(3, dtype=np.float32)[ctx]
    return OfflineDataset(obs, actions, rewards, obs.copy(), np.ones(n, bool), action_space=spaces.Discrete(3))


@pytest.mark.parametrize(("action", "expected"), [(2, "better"), (1, "not shown"), (0, "worse")])
def test_compare_verdicts_against_the_logged_policy(action, expected):
    data = _verdict_data()
    result = compare(TablePolicy([action] * 3), "logged", data, n_steps=300, gamma=0.9, **FAST)
    assert result.verdict == expected, result
    assert result.behaviour_value == pytest.approx(0.5, abs=0.1)
    assert result.value == pytest.approx(0.5 * action, abs=0.1)
    assert result.split is not None and result.split["n_val_episodes"] == 200 == result.n_episodes


def test_compare_against_a_controller_is_paired():
    data = _verdict_data(1)
    better = compare(TablePolicy([2] * 3), TablePolicy([0] * 3), data, n_steps=300, gamma=0.9, **FAST)
    assert better.verdict == "better" and better.diff == pytest.approx(1.0, abs=0.1)
    same = compare(TablePolicy([1] * 3), TablePolicy([1] * 3), data, n_steps=300, gamma=0.9, **FAST)
    assert same.diff == pytest.approx(0.0, abs=1e-6) and same.verdict == "not shown"  # identical paired fits


# ---------------------------------------------------------------------------------------------- models
def _td4bc_models(data: OfflineDataset, seeds=(0, 1), **kwargs) -> list[TD4BC]:
    models = []
    for seed in seeds:
        model = TD4BC.load_dataset(data, seed=seed, batch_size=32, policy_kwargs=dict(net_arch=[16, 16]), **kwargs)
        model.learn_offline(20, log_interval=0)
        models.append(model)
    return models


@pytest.fixture(scope="module")
def masked() -> OfflineDataset:
    return OfflineDataset.from_dict(masked_env_data(400))


def test_evaluate_many_equals_single_fits(masked):
    train, val, record = episode_split(masked)
    models = _td4bc_models(train)
    many = evaluate_many(models, masked, n_steps=200, **FAST)
    for model, batched in zip(models, many):
        single = evaluate(model, val, "fqe", n_steps=200, **FAST)
        np.testing.assert_allclose(batched.ensemble_values, single.ensemble_values, atol=1e-5, rtol=0)
        for name in ("value", "ci_low", "ci_high"):
            assert getattr(batched, name) == pytest.approx(getattr(single, name), abs=1e-5)
        assert batched.split == record and single.split is None
    assert abs(many[0].value - many[1].value) > 1e-3  # two different policies, two different values
    continuous = OfflineDataset.from_dict(random_continuous_data(300))
    td3 = [TD3BC.load_dataset(continuous, seed=s, policy_kwargs=dict(net_arch=[16, 16])) for s in (0, 1)]
    many = evaluate_many(td3, continuous, n_steps=100, val_fraction=None, **FAST)
    for model, batched in zip(td3, many):
        single = evaluate(model, continuous, "fqe", n_steps=100, **FAST)
        np.testing.assert_allclose(batched.ensemble_values, single.ensemble_values, atol=1e-5, rtol=0)


def test_deployed_policy_respects_masks_and_predict(masked):
    (model,) = _td4bc_models(masked, seeds=(0,))
    view = policy_view(model, masked)
    greedy, _ = model.predict(masked.observations, deterministic=True, action_masks=masked.action_masks)
    np.testing.assert_array_equal(view.at_obs, np.eye(4)[greedy])  # one-hot on the deployed action
    assert (view.at_obs[~masked.action_masks] == 0).all()
    stochastic = policy_view(model, masked, stochastic=True)
    assert (stochastic.at_obs[~masked.action_masks] == 0).all()
    np.testing.assert_allclose(stochastic.at_obs.sum(axis=1), 1.0, atol=1e-6)
    np.testing.assert_allclose(view.obs_mean, model.observation_normalization[0], atol=1e-6)


def test_evaluation_is_deterministic_and_leaves_the_global_rng_alone(masked):
    (model,) = _td4bc_models(masked, seeds=(0,))
    state = th.get_rng_state()
    first = evaluate(model, masked, "dr", n_steps=50, **FAST)
    assert th.equal(state, th.get_rng_state())
    second = evaluate(model, masked, "dr", n_steps=50, **FAST)
    assert first.value == second.value and first.ci_low == second.ci_low


def test_callback_logs_saves_best_by_lower_bound_and_stops(tmp_path):
    data = _verdict_data()  # the policy learns to pick the best action: the estimates rise, then stay
    model = TD4BC.load_dataset(
        data, seed=0, batch_size=64, learning_rate=1e-2, gamma=0.9, policy_kwargs=dict(net_arch=[16])
    )
    model.set_logger(configure(str(tmp_path / "log"), ["csv"]))
    settings = dict(n_steps=100, net_arch=(16,), learning_rate=1e-2, n_ensemble=1, n_bootstrap=100)
    stop = StopTrainingOnNoModelImprovement(max_no_improvement_evals=1)
    callback = OffPolicyEvalCallback(
        data, eval_freq=10, best_model_save_path=str(tmp_path), callback_after_eval=stop, verbose=0, **settings
    )
    model.learn_offline(100, callback=callback, log_interval=0)
    lows = [r.ci_low for _, r in callback.results]
    # evaluations 1 and 3 improve the lower bound, 4 and 5 do not: the stop callback ends training at step 50
    assert lows[1] == lows[0] < lows[2] == lows[3] == lows[4]
    assert model.num_timesteps == 50 and len(lows) == 5
    assert callback.best_mean_reward == max(lows) and callback.last_mean_reward == lows[-1]
    log = pd.read_csv(tmp_path / "log" / "progress.csv")
    assert {"ope/value", "ope/ci_low", "ope/ci_high"} <= set(log.columns)
    np.testing.assert_allclose(log["ope/ci_low"].dropna(), lows, rtol=1e-6)
    best = TD4BC.load(tmp_path / "best_model.zip")
    assert best.num_timesteps == 30  # saved at the last strict improvement
    assert evaluate(best, data, **settings).ci_low == pytest.approx(max(lows), abs=1e-6)


# ---------------------------------------------------------------------------------------------- bad input
def test_clear_errors_for_bad_input(masked):
    policy = TablePolicy([0, 1, 2])
    data, _ = _bandit(50, np.random.default_rng(0))
    unfinished = data.replace(terminals=np.zeros(len(data), bool))
    unfinished = unfinished.replace(next_observations=np.roll(unfinished.observations, -1, axis=0))
    with pytest.raises(ValueError, match="no complete episode"):
        evaluate(policy, unfinished, gamma=0.9)
    (model,) = _td4bc_models(masked, seeds=(0,))
    rng = np.random.default_rng(0)
    obs3 = rng.normal(size=(10, 3)).astype(np.float32)
    wrong_shape = OfflineDataset(
        obs3, np.zeros(10, np.int64), np.zeros(10, np.float32), obs3, np.ones(10, bool), action_space=spaces.Discrete(4)
    )
    with pytest.raises(ValueError, match=r"observation shape mismatch.*\(3,\).*\(2,\)"):
        evaluate(model, wrong_shape)
    continuous = OfflineDataset.from_dict(random_continuous_data(100))
    td3 = TD3BC.load_dataset(continuous, seed=0, policy_kwargs=dict(net_arch=[8]))
    for method in ("wis", "dr"):
        with pytest.raises(ValueError, match="needs discrete actions"):
            evaluate(td3, continuous, method)
    with pytest.raises(ValueError, match="method must be one of"):
        evaluate(policy, data, "is", gamma=0.9)
    with pytest.raises(ValueError, match="behaviour_probs must have shape"):
        evaluate(policy, data, "wis", gamma=0.9, behaviour_probs=np.ones(7))
    with pytest.raises(ValueError, match="has no gamma"):
        evaluate(policy, data)
    with pytest.raises(TypeError, match="unknown FQE settings"):
        evaluate(policy, data, gamma=0.9, n_critics=3)
