"""TD3BC / TD4BC: SB3 integration, save/load, determinism, learning on small problems, masks, fine-tuning."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
import torch as th
from gymnasium import spaces
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from stable_baselines3.common.callbacks import (
    BaseCallback,
    CheckpointCallback,
    EvalCallback,
    StopTrainingOnNoModelImprovement,
)
from stable_baselines3.common.logger import configure
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from sb3_offline import TD3BC, TD4BC, DatasetError
from sb3_offline.common.callbacks import GradientStepProgressBar
from tests._toy import (
    MaskedEnv,
    bandit_data,
    chain_data,
    masked_env_data,
    parity_mask,
    random_continuous_data,
    random_discrete_data,
)

TINY = dict(policy_kwargs=dict(net_arch=[32, 32]), batch_size=64)
DATA = {TD4BC: random_discrete_data, TD3BC: random_continuous_data}
ALGOS = [TD3BC, TD4BC]


def _model(algo, seed=0, **kwargs):
    return algo.load_dataset(DATA[algo](), **{**TINY, "seed": seed, **kwargs})


def _env_space_data(env: gym.Env, n: int, seed: int = 0) -> dict:
    """``n`` transitions drawn from ``env``'s spaces (the dataset then matches the env for evaluation)."""
    env.observation_space.seed(seed)
    env.action_space.seed(seed)
    obs = np.stack([env.observation_space.sample() for _ in range(n)]).astype(np.float32)
    return dict(
        observations=obs,
        actions=np.stack([env.action_space.sample() for _ in range(n)]),
        rewards=np.random.default_rng(seed).normal(size=n).astype(np.float32),
        next_observations=obs,
        terminals=np.zeros(n, bool),
    )


def _params(model) -> list[np.ndarray]:
    return [p.detach().cpu().numpy().copy() for p in model.policy.parameters()]


@pytest.mark.parametrize("algo", ALGOS)
def test_is_sb3_off_policy_algorithm(algo):
    model = _model(algo)
    assert isinstance(model, OffPolicyAlgorithm)
    assert "MlpPolicy" in algo.policy_aliases
    assert model.get_env() is None
    assert len(model.replay_buffer) == 512 and model.replay_buffer.n_offline == 512


@pytest.mark.parametrize("algo", ALGOS)
def test_same_seed_same_parameters(algo):
    a = _model(algo, seed=3).learn_offline(60)
    b = _model(algo, seed=3).learn_offline(60)
    c = _model(algo, seed=4).learn_offline(60)
    assert all(np.array_equal(x, y) for x, y in zip(_params(a), _params(b)))
    assert not all(np.array_equal(x, y) for x, y in zip(_params(a), _params(c)))


@pytest.mark.parametrize("algo", ALGOS)
def test_save_load_predicts_identically_without_dataset(algo, tmp_path):
    model = _model(algo).learn_offline(50)
    obs = DATA[algo]()["observations"][:20]
    before, _ = model.predict(obs, deterministic=True)
    model.save(tmp_path / "model")
    loaded = algo.load(tmp_path / "model")  # no dataset needed: normalisation is part of the model
    after, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_array_equal(before, after)
    for x, y in zip(model.observation_normalization, loaded.observation_normalization):
        np.testing.assert_array_equal(x, y)
    assert not loaded.has_offline_data
    # set_parameters from the saved file is accepted too
    fresh = _model(algo, seed=9)
    fresh.set_parameters(str(tmp_path / "model.zip"))
    np.testing.assert_array_equal(fresh.predict(obs, deterministic=True)[0], before)


@pytest.mark.parametrize("algo", ALGOS)
def test_save_load_with_dataset_continues_offline(algo, tmp_path):
    model = _model(algo).learn_offline(30)
    model.save(tmp_path / "model")
    loaded = algo.load(tmp_path / "model", dataset=DATA[algo]())
    obs = DATA[algo]()["observations"][:10]
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    assert loaded.has_offline_data and loaded.replay_buffer.n_offline == len(DATA[algo]()["actions"])
    saved_norm = loaded.observation_normalization
    before = _params(loaded)
    loaded.learn(20, reset_num_timesteps=False)
    assert loaded.num_timesteps == 50 and loaded._n_updates == 50  # the counters go on from the checkpoint
    assert all(not np.array_equal(x, y) for x, y in zip(before, _params(loaded)))  # every tensor trained on
    for x, y in zip(saved_norm, loaded.observation_normalization):  # the saved normalisation is kept
        np.testing.assert_array_equal(x, y)
    # the dataset given to load() is what training samples: a shifted copy is normalised with the old stats
    shifted = DATA[algo]()
    shifted["observations"] = shifted["observations"] + 100.0
    other = algo.load(tmp_path / "model", dataset=shifted)
    np.testing.assert_array_equal(other.observation_normalization[0], saved_norm[0])
    assert float(other.replay_buffer.fields()["observations"].mean()) > 90.0


def test_normalisation_statistics_come_from_dataset():
    data = random_discrete_data()
    data["observations"] = data["observations"] * 3.0 + 7.0
    model = TD4BC.load_dataset(data, **TINY)
    mean, std = model.observation_normalization
    np.testing.assert_allclose(mean, data["observations"].mean(0), rtol=1e-5)
    np.testing.assert_allclose(std, data["observations"].std(0) + 1e-3, rtol=1e-5)
    off = TD4BC.load_dataset(data, normalize_observations=False, **TINY)
    np.testing.assert_array_equal(off.observation_normalization[0], 0.0)


class _CountSteps(BaseCallback):
    def __init__(self):
        super().__init__()
        self.calls = 0

    def _on_step(self) -> bool:
        self.calls += 1
        return True


@pytest.mark.parametrize("algo", ALGOS)
def test_learn_offline_drives_sb3_callbacks_once_per_gradient_step(algo, tmp_path):
    counter = _CountSteps()
    env_id = "CartPole-v1" if algo is TD4BC else "Pendulum-v1"
    model = algo.load_dataset(_env_space_data(gym.make(env_id), 256), env=env_id, **TINY)
    evaluation = EvalCallback(gym.make(env_id), eval_freq=40, n_eval_episodes=1, log_path=str(tmp_path))
    checkpoint = CheckpointCallback(save_freq=50, save_path=str(tmp_path / "ckpt"))
    model.learn(100, callback=[counter, evaluation, checkpoint])
    assert counter.calls == 100 and model.num_timesteps == 100
    assert np.load(tmp_path / "evaluations.npz")["timesteps"].tolist() == [40, 80]
    assert len(list((tmp_path / "ckpt").glob("*.zip"))) == 2


@pytest.mark.parametrize("algo", ALGOS)
def test_logger_records_thesis_quantities(algo, tmp_path):
    model = _model(algo, learning_rate=1e-4, alpha=2.5)
    with th.no_grad():  # Q = 100 everywhere at first (and still > 0 after 40 small steps): |Q| = Q
        for q in (*model.critic.q_networks, *model.critic_target.q_networks):
            q[-1].weight.zero_()
            q[-1].bias.fill_(100.0)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn_offline(40, log_interval=20)
    log = pd.read_csv(tmp_path / "progress.csv")
    for key in ("critic_loss", "actor_loss", "rl_loss", "bc_loss", "lambda", "q_pi_mean", "q_mean", "bc_coef"):
        assert f"train/{key}" in log.columns, key
    assert len(log) == 2 and log["train/n_updates"].tolist() == [20, 40]
    assert (log["train/bc_coef"] == 1.0).all()
    # lambda = alpha / mean |Q(s, pi(s))| per batch, so with Q > 0 the RL term is exactly -alpha
    np.testing.assert_allclose(log["train/rl_loss"], -2.5, rtol=1e-5)
    np.testing.assert_allclose(log["train/actor_loss"], log["train/rl_loss"] + log["train/bc_loss"], rtol=1e-5)
    assert ((log["train/lambda"] - 2.5 / log["train/q_pi_mean"]).abs() < 1e-3).all()
    assert (log["train/q_mean"] > 90).all() and (log["train/critic_loss"] > 0).all()
    assert (log["train/bc_loss"] > 0).all()


def test_td4bc_large_alpha_finds_optimal_action_small_alpha_clones_behaviour():
    data = bandit_data()
    obs = np.eye(3, dtype=np.float32)
    kw = dict(policy_kwargs=dict(net_arch=[32, 32]), batch_size=256, learning_rate=3e-3, seed=0, policy_delay=2)
    rl = TD4BC.load_dataset(data, alpha=20.0, **kw).learn_offline(1500)
    bc = TD4BC.load_dataset(data, alpha=1e-4, **kw).learn_offline(1500)
    np.testing.assert_array_equal(rl.predict(obs, deterministic=True)[0], [2, 2, 2])
    np.testing.assert_array_equal(bc.predict(obs, deterministic=True)[0], [0, 0, 0])
    # the BC policy's probabilities approach the behaviour frequencies
    with th.no_grad():
        probs = th.softmax(bc.actor(th.as_tensor(obs)), dim=1).mean(0).numpy()
    np.testing.assert_allclose(probs, [0.6, 0.25, 0.15], atol=0.08)


@pytest.mark.parametrize("target_policy", ["sample", "expectation"])
def test_td4bc_critic_matches_analytic_q_on_chain(target_policy):
    gamma, length = 0.9, 5
    data = chain_data(length)
    del data["action_masks"]
    model = TD4BC.load_dataset(
        data,
        action_space=spaces.Discrete(2),
        gamma=gamma,
        tau=0.05,
        alpha=0.1,
        learning_rate=1e-3,
        target_policy=target_policy,
        policy_kwargs=dict(net_arch=[64, 64]),
        batch_size=128,
        seed=0,
    ).learn_offline(3000)
    with th.no_grad():
        q = model.critic.q1_forward(th.eye(length))[:, 0].numpy()
    np.testing.assert_allclose(q, gamma ** np.arange(length - 1, -1, -1), atol=0.06)


def test_td3bc_recovers_better_action_from_mixed_data():
    rng = np.random.default_rng(0)
    n = 4000
    good = rng.random(n) < 0.3  # 30 % good actions near +0.6, 70 % bad near -0.6: BC alone would go negative
    actions = np.where(good, 0.6, -0.6) + rng.normal(0, 0.05, n)
    obs = rng.normal(size=(n, 1)).astype(np.float32)
    data = dict(
        observations=obs,
        actions=np.clip(actions, -1, 1).astype(np.float32)[:, None],
        rewards=(-((actions - 0.6) ** 2)).astype(np.float32),
        next_observations=obs,
        terminals=np.ones(n, bool),
    )
    kw = dict(policy_kwargs=dict(net_arch=[32, 32]), learning_rate=1e-3, seed=0)
    model = TD3BC.load_dataset(data, action_space=spaces.Box(-1, 1, (1,)), **kw).learn_offline(2000)
    pred, _ = model.predict(obs[:200], deterministic=True)
    assert pred.mean() > 0.4, pred.mean()
    bc = TD3BC.load_dataset(data, action_space=spaces.Box(-1, 1, (1,)), alpha=1e-4, **kw).learn_offline(2000)
    assert bc.predict(obs[:200], deterministic=True)[0].mean() < 0.0


def test_td3bc_maps_dataset_actions_to_scaled_space():
    data = random_continuous_data()
    data["actions"] = data["actions"] * 2.0  # env bounds [-2, 2]
    model = TD3BC.load_dataset(data, action_space=spaces.Box(-2, 2, (2,)), **TINY)
    stored = model.replay_buffer.fields()["actions"].numpy()
    np.testing.assert_allclose(stored, data["actions"] / 2.0, atol=1e-6)
    obs = data["observations"][:50]
    pred, _ = model.predict(obs, deterministic=True)
    with th.no_grad():
        scaled = model.actor(th.as_tensor(obs)).numpy()  # the tanh output in [-1, 1]
    np.testing.assert_allclose(pred, 2.0 * scaled, rtol=1e-6, atol=1e-6)  # predict maps it back to [-2, 2]
    # and training on those scaled actions imitates the logged ones in env units: all logged actions 1.5
    data["actions"][:] = 1.5
    bc = TD3BC.load_dataset(data, action_space=spaces.Box(-2, 2, (2,)), alpha=1e-4, learning_rate=3e-3, **TINY)
    bc.learn_offline(300)
    imitated = bc.predict(obs, deterministic=True)[0]
    assert (imitated > 1.0).all() and abs(float(imitated.mean()) - 1.5) < 0.1  # beyond tanh's [-1, 1]: unscaled


# ---------------------------------------------------------------------------- action masks
def _forbid_data(data: dict, forbidden: int) -> dict:
    data = dict(data)
    data["actions"] = np.where(data["actions"] == forbidden, (forbidden + 1) % 3, data["actions"])
    masks = np.ones((len(data["actions"]), 3), dtype=bool)
    masks[:, forbidden] = False
    data["action_masks"] = masks
    return data


def test_masked_actions_never_predicted_with_explicit_masks():
    model = TD4BC.load_dataset(bandit_data(), **TINY).learn_offline(200)  # learns to prefer action 2
    obs = np.eye(3, dtype=np.float32)
    mask = np.array([True, True, False])
    for deterministic in (True, False):
        for _ in range(20):
            actions, _ = model.predict(obs, deterministic=deterministic, action_masks=np.tile(mask, (3, 1)))
            assert (actions != 2).all()
    with pytest.raises(ValueError, match="forbid every action"):
        model.predict(obs[0], action_masks=np.zeros(3, bool))


def test_action_mask_fn_masks_predict_without_caller_masks():
    data = masked_env_data()
    model = TD4BC.load_dataset(data, action_mask_fn=parity_mask, **TINY).learn_offline(100)
    obs = np.random.default_rng(1).uniform(-2, 2, (200, 2)).astype(np.float32)
    for deterministic in (True, False):
        actions, _ = model.predict(obs, deterministic=deterministic)
        assert parity_mask(obs)[np.arange(200), actions].all()
    single, _ = model.predict(obs[0], deterministic=True)
    assert parity_mask(obs[0])[int(single)]


def test_dataset_masks_reach_buffer_and_next_state_masks():
    data = masked_env_data()
    model = TD4BC.load_dataset(data, **TINY)
    stored = model.replay_buffer.fields()
    np.testing.assert_array_equal(stored["action_masks"].numpy(), data["action_masks"])
    ends = data["terminals"] | data["timeouts"]
    same = np.flatnonzero(~ends[:-1])
    np.testing.assert_array_equal(stored["next_action_masks"].numpy()[same], data["action_masks"][same + 1])
    assert stored["next_action_masks"].numpy()[np.flatnonzero(ends)].all()


def test_target_action_distribution_respects_masks():
    model = TD4BC.load_dataset(_forbid_data(bandit_data(), 0), gamma=0.5, **TINY)
    with th.no_grad():
        # target actor strongly prefers action 0; target critics value action 0 at 1000, the rest at 0
        for net in (model.actor_target.logits_net, *model.critic_target.q_networks):
            net[-1].weight.zero_()
        model.actor_target.logits_net[-1].bias.copy_(th.tensor([50.0, 0.0, 0.0]))
        for q in model.critic_target.q_networks:
            q[-1].bias.copy_(th.tensor([1000.0, 0.0, 0.0]))
    obs = th.eye(3)
    rewards, dones = th.zeros(3), th.zeros(3)
    allowed = th.tensor([[False, True, True]] * 3)
    for mode in ("sample", "expectation"):
        model.target_policy = mode
        masked = model._target_q(obs, rewards, dones, allowed)
        unmasked = model._target_q(obs, rewards, dones, None)
        np.testing.assert_allclose(masked.numpy(), 0.0, atol=1e-3)
        assert (unmasked > 400).all()


def test_masked_action_gets_zero_probability_in_policy_update(tmp_path):
    # Q_1 values action 2 at 1000, the others at 0; action 2 is infeasible everywhere. With lr = 0 nothing
    # moves, so the logged E_pi Q is exactly sum_a pi(a|s) Q_1(s, a) over the feasible actions: 0.
    logged = {}
    for name, data in (("masked", _forbid_data(bandit_data(), 2)), ("unmasked", bandit_data())):
        model = TD4BC.load_dataset(data, learning_rate=0.0, policy_delay=1, **TINY)
        with th.no_grad():
            for q in model.critic.q_networks:
                q[-1].weight.zero_()
                q[-1].bias.copy_(th.tensor([0.0, 0.0, 1000.0]))
        model.set_logger(configure(str(tmp_path / name), ["csv"]))
        model.learn_offline(3, log_interval=3)
        logged[name] = pd.read_csv(tmp_path / name / "progress.csv")["train/q_pi_mean"].iloc[-1]
    assert logged["masked"] == 0.0 and logged["unmasked"] > 100.0
    # in training, the logit of an always-infeasible action gets no gradient at all (neither from E_pi Q nor
    # from the cross-entropy), so its output weights never move, while those of the feasible ones do
    model = TD4BC.load_dataset(_forbid_data(bandit_data(), 2), alpha=20.0, **TINY)
    head = model.actor.logits_net[-1]
    w0, b0 = head.weight.detach().clone(), head.bias.detach().clone()
    model.learn_offline(30)
    assert th.equal(head.weight[2], w0[2]) and th.equal(head.bias[2], b0[2])
    assert not th.equal(head.weight[:2], w0[:2])


def test_finetune_never_takes_infeasible_env_actions():
    data = masked_env_data()
    env = MaskedEnv()
    model = TD4BC.load_dataset(data, env=env, **TINY).learn_offline(50)
    model.finetune(env, total_timesteps=200, eps_start=1.0, eps_end=0.5)  # masks from env.action_masks()
    assert env.steps_taken == 200 and env.infeasible_taken == 0
    online = model.replay_buffer.fields()
    n_off = model.replay_buffer.n_offline
    masks = online["action_masks"][n_off:].numpy()
    acts = online["actions"][n_off:].numpy()
    assert masks[np.arange(len(acts)), acts].all()


# ---------------------------------------------------------------------------- fine-tuning
@pytest.mark.parametrize("algo", ALGOS)
def test_finetune_appends_online_data_and_keeps_offline(algo):
    env_id = "CartPole-v1" if algo is TD4BC else "Pendulum-v1"
    env = gym.make(env_id)
    n = 300
    model = algo.load_dataset(_env_space_data(env, n), env=env, **TINY).learn_offline(20)
    offline_before = model.replay_buffer.fields()["observations"].clone()
    model.finetune(env, total_timesteps=150, eps_start=0.2, eps_end=0.02)
    buf = model.replay_buffer
    assert buf.n_offline == n and len(buf) == n + 150
    assert th.equal(buf.fields()["observations"][:n], offline_before)
    assert model._n_updates == 20 + 150  # one update per new transition


def test_finetune_epsilon_decays_linearly_then_holds():
    env = MaskedEnv()
    model = TD4BC.load_dataset(masked_env_data(), env=env, **TINY)
    seen = []

    class Record(BaseCallback):
        def _on_step(self) -> bool:
            seen.append(self.model.exploration_rate)
            return True

    model.finetune(env, total_timesteps=100, eps_start=0.2, eps_end=0.02, eps_decay_steps=50, callback=Record())
    expected = [0.2 + min(1.0, t / 50) * (0.02 - 0.2) for t in range(1, 101)]
    np.testing.assert_allclose(seen, expected, atol=1e-9)
    assert model.exploration_rate == 0.0  # exploration is only active during finetune


@pytest.mark.parametrize("conservative", [True, False])
def test_naive_finetune_drops_bc_term(conservative, tmp_path):
    env = MaskedEnv()
    model = TD4BC.load_dataset(masked_env_data(), env=env, **TINY, policy_delay=1, seed=0)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.finetune(env, total_timesteps=80, conservative=conservative, log_interval=1)
    log = pd.read_csv(tmp_path / "progress.csv").dropna(subset=["train/bc_coef"])
    assert len(log) >= 3 and (log["train/bc_coef"] == (1.0 if conservative else 0.0)).all()
    # the actor loss is the RL term plus the cross-entropy (conservative) or the RL term alone (naive);
    # window means are linear, so the identity holds exactly for the logged values
    expected = log["train/rl_loss"] + (log["train/bc_loss"] if conservative else 0.0)
    np.testing.assert_allclose(log["train/actor_loss"], expected, rtol=1e-5, atol=1e-6)
    assert (log["train/bc_loss"] > 0.1).all()  # the cross-entropy is there to be dropped
    if not conservative:  # lambda = 1 / mean |E_pi Q|: the RL term alone is bounded by 1 in size
        assert (log["train/rl_loss"].abs() <= 1.0 + 1e-5).all()
    assert model.use_bc  # restored after fine-tuning


def test_td4_online_without_dataset_learns_through_sb3_learn():
    model = TD4BC("MlpPolicy", "CartPole-v1", use_bc=False, learning_starts=50, seed=0, **TINY)
    model.learn(300)
    assert model.num_timesteps == 300 and len(model.replay_buffer) == 300
    assert model._n_updates == 300 - 50


def test_no_env_no_dataset_is_a_clear_error():
    with pytest.raises(ValueError, match="needs an env, a dataset"):
        TD4BC("MlpPolicy")


def test_bad_datasets_raise_dataset_error():
    data = random_discrete_data()
    data["observations"][5, 1] = np.nan
    with pytest.raises(DatasetError, match="observations"):
        TD4BC.load_dataset(data)
    data = random_discrete_data()
    with pytest.raises(DatasetError, match="actions"):
        TD4BC.load_dataset(data, env="CartPole-v1")  # obs dim 4 ok, actions up to 2 outside Discrete(2)
    data = random_discrete_data()
    del data["rewards"]
    with pytest.raises(DatasetError, match="rewards"):
        TD4BC.load_dataset(data)
    with pytest.raises(ValueError, match="target_policy"):
        TD4BC.load_dataset(random_discrete_data(), target_policy="argmax")


def test_td4bc_rejects_continuous_and_td3bc_rejects_discrete_spaces():
    with pytest.raises((ValueError, AssertionError)):
        TD4BC.load_dataset(random_continuous_data())
    with pytest.raises((ValueError, AssertionError)):
        TD3BC.load_dataset(random_discrete_data())


def test_validation_td_error_is_finite_and_drops_with_training():
    data = chain_data()
    del data["action_masks"]
    model = TD4BC.load_dataset(data, action_space=spaces.Discrete(2), learning_rate=1e-3, **TINY, seed=0)
    before = model.validation_td_error(data)
    model.learn_offline(500)
    after = model.validation_td_error(data)
    assert np.isfinite(before) and after < before


def test_buffer_cap_evicts_online_rows_only_unless_asked():
    env = MaskedEnv()
    data = masked_env_data(200)
    model = TD4BC.load_dataset(data, env=env, buffer_size=250, **TINY)
    offline = model.replay_buffer.fields()["observations"][:200].clone()
    model.finetune(env, total_timesteps=120)
    assert len(model.replay_buffer) == 250
    assert th.equal(model.replay_buffer.fields()["observations"][:200], offline)
    evicting = TD4BC.load_dataset(data, env=env, buffer_size=250, evict_offline=True, **TINY)
    evicting.finetune(env, total_timesteps=120)
    f = {k: v.numpy() for k, v in evicting.replay_buffer.fields().items()}
    assert len(evicting.replay_buffer) == 250
    # 50 online rows fill 200..249, the next 70 overwrite the oldest rows 0..69; rows 70..199 stay offline
    np.testing.assert_array_equal(f["observations"][70:200], offline[70:200].numpy())
    assert (f["observations"][:70] != offline[:70].numpy()).any(axis=1).all()
    # the overwritten rows continue the online stream: s of online step k+1 is s' of step k (same episode)
    np.testing.assert_array_equal(f["observations"][0], f["next_observations"][249])  # steps 50 and 51
    same_episode = [i for i in range(69) if (i + 51) % 20 != 0]  # MaskedEnv episodes last 20 steps
    np.testing.assert_array_equal(f["observations"][1:70][same_episode], f["next_observations"][:69][same_episode])


@pytest.mark.parametrize("algo", ALGOS)
def test_compiled_training_path_matches_eager(algo, tmp_path):
    eager = _model(algo, seed=1).learn_offline(40)
    compiled = _model(algo, seed=1, compile_train=True, compile_kwargs={"backend": "aot_eager"}).learn_offline(40)
    head = compiled.actor.logits_net if algo is TD4BC else compiled.actor.mu
    assert compiled.pi_net is not head  # the training path really is compiled
    for x, y in zip(_params(eager), _params(compiled)):
        np.testing.assert_allclose(x, y, atol=1e-5)
    compiled.save(tmp_path / "compiled")
    loaded = algo.load(tmp_path / "compiled")
    obs = DATA[algo]()["observations"][:8]
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], eager.predict(obs, deterministic=True)[0])


def test_action_mask_fn_accepts_an_import_path():
    model = TD4BC.load_dataset(masked_env_data(), action_mask_fn="tests._toy:parity_mask", **TINY)
    assert model.action_mask_fn is parity_mask
    with pytest.raises(ValueError, match="cannot import"):
        TD4BC.load_dataset(masked_env_data(), action_mask_fn="tests._toy.no_such_function", **TINY)


def test_finetune_adopts_env_spaces_when_built_from_data_alone():
    data = masked_env_data()
    model = TD4BC.load_dataset(data, **TINY)  # observation bounds inferred from the data
    env = MaskedEnv()
    model.finetune(env, total_timesteps=30)
    assert model.observation_space == env.observation_space and len(model.replay_buffer) == len(data["actions"]) + 30
    with pytest.raises(ValueError, match="do not match"):
        TD4BC.load_dataset(random_discrete_data(obs_dim=3), **TINY).finetune(MaskedEnv(), total_timesteps=5)


_MASK_MODEL = {}


def _mask_model() -> TD4BC:
    if not _MASK_MODEL:
        _MASK_MODEL["m"] = TD4BC.load_dataset(random_discrete_data(n_actions=5, obs_dim=3), **TINY).learn_offline(30)
    return _MASK_MODEL["m"]


@settings(max_examples=60, deadline=None)
@given(
    masks=hnp.arrays(bool, st.tuples(st.integers(1, 6), st.just(5))).filter(lambda m: m.any(axis=1).all()),
    deterministic=st.booleans(),
    seed=st.integers(0, 2**16),
)
def test_predict_never_returns_a_masked_action(masks, deterministic, seed):
    model = _mask_model()
    obs = np.random.default_rng(seed).normal(size=(len(masks), 3)).astype(np.float32) * 10
    actions, _ = model.predict(obs, deterministic=deterministic, action_masks=masks)
    assert masks[np.arange(len(masks)), actions].all()


class _EpisodeCounter(gym.Wrapper):
    """Counts the episodes that end in the wrapped env."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.episodes = 0

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.episodes += int(terminated or truncated)
        return obs, reward, terminated, truncated, info


def test_learn_offline_eval_env_and_early_stopping(tmp_path):
    env_id = "CartPole-v1"
    data = _env_space_data(gym.make(env_id), 200)
    data["actions"][:] = 0
    data["rewards"][:] = 0.0
    model = TD4BC.load_dataset(data, env=env_id, **TINY)
    eval_env = _EpisodeCounter(gym.make(env_id))
    model.learn_offline(60, eval_env=eval_env, eval_freq=20, n_eval_episodes=2)
    assert model.num_timesteps == 60
    assert eval_env.episodes == 3 * 2  # evaluations at steps 20, 40 and 60, two episodes each
    stopper = StopTrainingOnNoModelImprovement(max_no_improvement_evals=1, min_evals=1)
    counted = _EpisodeCounter(gym.make(env_id))
    evaluation = EvalCallback(counted, eval_freq=10, n_eval_episodes=1, callback_after_eval=stopper)
    model.learn_offline(1000, callback=evaluation)
    # training stops right after the second evaluation in a row without improvement: a multiple of eval_freq
    assert model.num_timesteps < 1000 and model.num_timesteps % 10 == 0
    assert stopper.no_improvement_evals == 2 and counted.episodes == model.num_timesteps // 10


class _CountingNoise:
    """Wraps an action noise and counts its draws."""

    def __init__(self, noise) -> None:
        self.noise, self.calls = noise, 0

    def __call__(self) -> np.ndarray:
        self.calls += 1
        return self.noise()

    def reset(self) -> None:
        self.noise.reset()


def test_td3bc_online_without_dataset_uses_gaussian_exploration():
    model = TD3BC("MlpPolicy", "Pendulum-v1", learning_starts=30, seed=0, **TINY)
    # TD3's N(0, 0.1) exploration when acting online from scratch
    assert isinstance(model.action_noise, NormalActionNoise)
    np.testing.assert_array_equal(model.action_noise._sigma, [0.1])
    model.action_noise = _CountingNoise(model.action_noise)
    model.learn(120)
    assert model.num_timesteps == 120 and len(model.replay_buffer) == 120 and model._n_updates == 120 - 30
    assert model.action_noise.calls == 120  # SB3 adds the noise to every action, warm-up included


def test_sb3_progress_bar_callback_counts_gradient_steps_offline():
    from stable_baselines3.common.callbacks import ProgressBarCallback

    model = _model(TD4BC)
    bar = ProgressBarCallback()
    model.learn(25, callback=[bar])  # SB3's own bar would read the (absent) env's num_envs
    assert model.num_timesteps == 25
    assert isinstance(bar, GradientStepProgressBar)  # converted in place
    done = bar.pbar.n if bar.pbar is not None else bar.progress_log.n  # rich bar on a terminal, log lines otherwise
    assert done == 25
