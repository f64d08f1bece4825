"""train_many: K batched runs equal K single runs; evaluation, early stopping, checkpoints, logs."""

from __future__ import annotations

import logging
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.logger import configure

from sb3_offline import TD3BC, TD4BC, train_many
from sb3_offline.datasets import OfflineDataset
from sb3_offline.multi.batched import StackedAdam, StackedMLP
from sb3_offline.multi.evaluation import policy_actions
from sb3_offline.multi.learner import BatchedLearner
from sb3_offline.multi.shared import generator_from_global
from tests._toy import MaskedEnv, masked_env_data, parity_mask, random_continuous_data, random_discrete_data

# a large tau and learning rates: the weights and targets move far in a few steps, so that a wrong detail of
# the update (a constant, a mixed-up member) shows far above the 1e-5 tolerance
TINY = dict(policy_kwargs=dict(net_arch=[16, 16]), batch_size=32, tau=0.3)
SEEDS = [0, 1, 2]
ALPHAS = [1.0, 2.5, 5.0]
RATES = [3e-2, 1e-2, 3e-3]
CASES = {
    "td4bc": (TD4BC, random_discrete_data, {}),
    "td4bc-masked": (TD4BC, masked_env_data, {}),
    "td4bc-mask-fn": (TD4BC, masked_env_data, {"action_mask_fn": parity_mask}),
    "td4bc-expectation": (TD4BC, random_discrete_data, {"target_policy": "expectation"}),
    "td4bc-no-bc": (TD4BC, masked_env_data, {"use_bc": False}),
    # Tanh hidden layers: the networks StackedMLP.backward does not handle, differentiated by autograd
    "td4bc-tanh": (TD4BC, random_discrete_data, {"policy_kwargs": dict(net_arch=[16, 16], activation_fn=th.nn.Tanh)}),
    "td3bc": (TD3BC, random_continuous_data, {}),
}


def _single(algo, data, seed, alpha, lr, steps, **kwargs):
    model = algo.load_dataset(data, seed=seed, alpha=alpha, learning_rate=lr, **{**TINY, **kwargs})
    model.set_logger(configure(None, []))
    return model.learn_offline(steps, log_interval=0)


def _state(model) -> list[th.Tensor]:
    """Every trained number of a model: policy (online + target networks) and both Adam states."""
    out = [t.detach().clone() for t in model.policy.state_dict().values()]
    for optimizer in (model.actor.optimizer, model.critic.optimizer):
        for param in optimizer.param_groups[0]["params"]:
            state = optimizer.state[param]
            out += [state["step"].reshape(1).float(), state["exp_avg"], state["exp_avg_sq"]]
    return out


def _assert_close(a, b, atol=1e-5):
    for x, y in zip(_state(a), _state(b), strict=True):
        np.testing.assert_allclose(x.numpy(), y.numpy(), atol=atol, rtol=0)


@pytest.mark.parametrize("case", sorted(CASES))
def test_batched_runs_equal_single_runs(case):
    algo, make_data, extra = CASES[case]
    data = make_data()
    steps = 13  # not a multiple of policy_delay: the last step is a critic-only step
    result = train_many(algo, data, SEEDS, steps, alpha=ALPHAS, learning_rate=RATES, **{**TINY, **extra})
    assert len(result.models) == len(SEEDS)
    if case == "td4bc-masked":
        assert result.models[0].replay_buffer.masks_used  # the masked path really ran
    for model, seed, alpha, lr in zip(result.models, SEEDS, ALPHAS, RATES):
        single = _single(algo, data, seed, alpha, lr, steps, **extra)
        assert model.alpha == alpha and model.learning_rate == lr and model.seed == seed
        assert model._n_updates == single._n_updates == steps and model.num_timesteps == steps
        _assert_close(model, single)
    # the runs really differ: different seeds give different weights
    first = [next(m.policy.parameters()) for m in result.models[:2]]
    assert not th.allclose(*first)


@pytest.mark.parametrize("algo", [TD4BC, TD3BC])
def test_initial_weights_are_those_of_the_single_run_seed(algo):
    data = (random_discrete_data if algo is TD4BC else random_continuous_data)()
    result = train_many(algo, data, [7, 8], 0, **TINY)
    for model, seed in zip(result.models, [7, 8]):
        fresh = algo.load_dataset(data, seed=seed, **TINY)
        for x, y in zip(model.policy.state_dict().values(), fresh.policy.state_dict().values()):
            assert th.equal(x, y)


def _fixed_batches_single_step(model, idx, noise, monkeypatch):
    """One single-run ``train()`` step on rows ``idx`` (B,) with target noise ``noise``."""
    rows = {name: values[idx] for name, values in model.replay_buffer.fields().items()}
    masks_used = model.replay_buffer.masks_used
    from sb3_offline.common.buffers import OfflineBufferSamples

    batch = OfflineBufferSamples(
        observations=rows["observations"],
        actions=rows["actions"],
        next_observations=rows["next_observations"],
        dones=rows["dones"],
        rewards=rows["rewards"],
        action_masks=rows["action_masks"] if masks_used else None,
        next_action_masks=rows["next_action_masks"] if masks_used else None,
    )
    monkeypatch.setattr(model.replay_buffer, "sample", lambda batch_size, env=None: batch)
    fake = (lambda x: noise.clone()) if noise is not None else None
    if fake is not None:
        monkeypatch.setattr(th, "rand_like" if isinstance(model, TD4BC) else "randn_like", fake)
    model.train(gradient_steps=1, batch_size=model.batch_size)
    monkeypatch.undo()


@pytest.mark.parametrize("case", ["td4bc", "td4bc-masked", "td3bc"])
def test_given_batches_batched_update_equals_single_train_steps(case, monkeypatch):
    """The same explicit mini-batches and noise fed to both: K batched updates == K single ``train()`` steps."""
    algo, make_data, extra = CASES[case]
    data = make_data()
    singles = [algo.load_dataset(data, seed=s, alpha=a, **TINY, **extra) for s, a in zip(SEEDS, ALPHAS)]
    batched = [algo.load_dataset(data, seed=s, alpha=a, **TINY, **extra) for s, a in zip(SEEDS, ALPHAS)]
    for model in singles:
        model.set_logger(configure(None, []))
    learner = BatchedLearner(batched, [th.Generator() for _ in batched])
    rng = th.Generator().manual_seed(123)
    n_rows = len(batched[0].replay_buffer)
    space = batched[0].action_space
    width = int(space.n) if algo is TD4BC else int(np.prod(space.shape))
    draw = th.rand if algo is TD4BC else th.randn  # uniform for the Gumbel trick, normal for TD3's smoothing
    for _ in range(4):
        idx = th.randint(0, n_rows, (len(SEEDS), 32), generator=rng)
        noise = draw((len(SEEDS), 32, width), generator=rng)
        learner.update(idx, noise)
        for k, model in enumerate(singles):
            _fixed_batches_single_step(model, idx[k], noise[k], monkeypatch)
    learner.write_back(num_timesteps=4)
    for single, model in zip(singles, batched):
        _assert_close(model, single)


@pytest.mark.parametrize("case", ["td4bc-mask-fn", "td3bc"])
def test_saved_member_predicts_what_the_batch_predicted(case, tmp_path):
    algo, make_data, extra = CASES[case]
    data = make_data()
    models = [algo.load_dataset(data, seed=s, **TINY, **extra) for s in SEEDS]
    learner = BatchedLearner(models, [generator_from_global(m.device) for m in models])
    for _ in range(6):
        learner.train_step()
    obs = np.asarray(data["observations"][:20], dtype=np.float32) * 3.0
    x = th.as_tensor(np.broadcast_to(obs, (len(SEEDS),) + obs.shape).copy())
    masks = None
    if "action_mask_fn" in extra:
        masks = np.broadcast_to(parity_mask(obs), (len(SEEDS), len(obs), 4))
    batch_actions = policy_actions(models[0], learner.actor_outputs(x), masks)
    learner.write_back(num_timesteps=6)
    for k, model in enumerate(models):
        model.save(tmp_path / f"run_{k}")
        loaded = algo.load(tmp_path / f"run_{k}")
        np.testing.assert_allclose(loaded.predict(obs, deterministic=True)[0], batch_actions[k], atol=1e-5)
        if masks is not None:
            assert masks[k][np.arange(len(obs)), batch_actions[k]].all()


def test_stacked_adam_equals_torch_adam_with_weight_decay():
    th.manual_seed(0)
    params = [th.randn(3, 4, 5), th.randn(3, 4)]
    singles = [[p[k].clone().requires_grad_(True) for p in params] for k in range(3)]
    lrs = th.tensor([1e-2, 1e-3, 3e-2])
    optimizers = [th.optim.Adam(s, lr=float(lr), weight_decay=0.1, betas=(0.8, 0.99)) for s, lr in zip(singles, lrs)]
    stacked = [p.clone() for p in params]
    adam = StackedAdam(stacked, betas=(0.8, 0.99), weight_decay=0.1)
    for _ in range(5):
        grads = [th.randn_like(p) for p in params]
        adam.step(grads, lrs)
        for k, optimizer in enumerate(optimizers):
            for p, g in zip(singles[k], grads):
                p.grad = g[k].clone()
            optimizer.step()
    for k in range(3):
        for p, s in zip(stacked, singles[k]):
            np.testing.assert_allclose(p[k].numpy(), s.detach().numpy(), atol=1e-6)


def test_stacked_mlp_backward_equals_autograd():
    th.manual_seed(0)

    def net(relu_last: bool) -> th.nn.Sequential:
        layers = [th.nn.Linear(3, 5), th.nn.ReLU(), th.nn.Linear(5, 4), th.nn.ReLU(), th.nn.Linear(4, 2)]
        return th.nn.Sequential(*layers, *([th.nn.ReLU()] if relu_last else []))

    for relu_last in (False, True):
        stacked = StackedMLP([net(relu_last) for _ in range(3)])
        assert stacked.relu_only
        x, grad_out = th.randn(3, 7, 3), th.randn(3, 7, 2)
        out, saved = stacked.forward_saved(x)
        reference = stacked(x)
        assert th.equal(out, reference) and not out.requires_grad
        expected = th.autograd.grad(reference, stacked.parameters(), grad_out)
        given = grad_out.clone()
        for got, want in zip(stacked.backward(saved, grad_out), expected, strict=True):
            np.testing.assert_allclose(got.numpy(), want.numpy(), atol=1e-6, rtol=0)
        assert th.equal(grad_out, given)  # the caller's gradient is not masked in place
    tanh = th.nn.Sequential(th.nn.Linear(3, 5), th.nn.Tanh(), th.nn.Linear(5, 2))
    assert not StackedMLP([tanh]).relu_only


def test_stacked_mlp_rejects_layers_it_cannot_stack():
    with pytest.raises(ValueError, match="LayerNorm"):
        StackedMLP([th.nn.Sequential(th.nn.Linear(2, 3), th.nn.LayerNorm(3), th.nn.Linear(3, 1))])
    with pytest.raises(ValueError, match="depth"):
        StackedMLP([th.nn.Sequential(th.nn.Linear(2, 1)), th.nn.Sequential(th.nn.Linear(2, 2), th.nn.Linear(2, 1))])


def _cartpole_data(n: int = 300, seed: int = 0) -> dict:
    env = gym.make("CartPole-v1")
    env.observation_space.seed(seed)
    rng = np.random.default_rng(seed)
    obs = np.stack([env.observation_space.sample() for _ in range(n)]).astype(np.float32) * 0.05
    return dict(
        observations=obs,
        actions=rng.integers(0, 2, n),
        rewards=np.ones(n, np.float32),
        next_observations=obs,
        terminals=np.zeros(n, bool),
    )


def _play(model, env_id: str, seeds: list[int]) -> list[float]:
    returns = []
    for seed in seeds:
        env = gym.make(env_id)
        obs, _ = env.reset(seed=seed)
        done, total = False, 0.0
        while not done:
            obs, reward, terminated, truncated, _ = env.step(model.predict(obs, deterministic=True)[0])
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return returns


def test_batched_evaluation_matches_each_member_played_alone():
    data = OfflineDataset.from_dict(_cartpole_data(), metadata={"ref_min_score": 10.0, "ref_max_score": 500.0})
    result = train_many(
        TD4BC, data, [0, 1], 40, eval_env="CartPole-v1", eval_freq=20, n_eval_episodes=2, eval_seed=5, **TINY
    )
    for model, curve in zip(result.models, result.evaluations):
        assert curve["steps"] == [20, 40]
        assert len(curve["returns"]) == 2 and len(curve["returns"][-1]) == 2
        assert curve["returns"][-1] == _play(model, "CartPole-v1", [5, 6])  # the final policy, played alone
        assert curve["mean_return"][-1] == pytest.approx(np.mean(curve["returns"][-1]))
        assert curve["std_return"][-1] == pytest.approx(np.std(curve["returns"][-1]))
        assert curve["d4rl_score"][-1] == pytest.approx(100 * (curve["mean_return"][-1] - 10.0) / 490.0)


def test_batched_evaluation_of_continuous_policies_in_env_bounds():
    env = gym.make("Pendulum-v1")
    env.observation_space.seed(0)
    obs = np.stack([env.observation_space.sample() for _ in range(200)]).astype(np.float32)
    data = dict(
        observations=obs,
        actions=np.random.default_rng(0).uniform(-2, 2, (200, 1)).astype(np.float32),
        rewards=np.zeros(200, np.float32),
        next_observations=obs,
        terminals=np.zeros(200, bool),
    )
    make = lambda: gym.wrappers.TimeLimit(gym.make("Pendulum-v1").unwrapped, 15)  # noqa: E731
    result = train_many(TD3BC, data, [0, 1], 10, env="Pendulum-v1", eval_env=make, eval_freq=10, n_eval_episodes=1)
    for model, curve in zip(result.models, result.evaluations):
        single_env = make()
        o, _ = single_env.reset(seed=0)
        total = 0.0
        for _ in range(15):
            o, r, *_ = single_env.step(model.predict(o, deterministic=True)[0])
            total += float(r)
        assert curve["returns"][-1][0] == pytest.approx(total, rel=1e-5)
        assert "d4rl_score" not in curve


def test_per_run_early_stopping_freezes_each_run_at_its_stop_step(tmp_path):
    # constant rewards: the greedy policies' returns rarely improve, so runs stop at different evaluations
    data = _cartpole_data()
    result = train_many(
        TD4BC,
        data,
        SEEDS,
        60,
        eval_env="CartPole-v1",
        eval_freq=10,
        n_eval_episodes=1,
        patience=0,
        best_model_save_path=tmp_path,
        **TINY,
    )
    for k in range(len(SEEDS)):
        best = TD4BC.load(tmp_path / f"run_{k}" / "best_model.zip")
        assert best.num_timesteps in result.evaluations[k]["steps"]
    stopped = [s for s in result.stop_steps if s is not None]
    assert stopped, "expected at least one run to stop early"
    for model, seed, stop in zip(result.models, SEEDS, result.stop_steps):
        steps = 60 if stop is None else stop
        assert model.num_timesteps == steps and len(result.evaluations[SEEDS.index(seed)]["steps"]) == steps // 10
        _assert_close(model, _single(TD4BC, data, seed, 5.0, 3e-4, steps))


def test_on_eval_returning_false_stops_every_run():
    calls = []
    result = train_many(
        TD4BC,
        _cartpole_data(),
        [0, 1],
        100,
        eval_env="CartPole-v1",
        eval_freq=10,
        n_eval_episodes=1,
        on_eval=lambda step, evaluations: calls.append(step) or step < 20,
        **TINY,
    )
    assert calls == [10, 20] and result.stop_steps == [20, 20]
    assert all(m.num_timesteps == 20 for m in result.models)


def test_checkpoint_resume_is_exact(tmp_path):
    kwargs = dict(
        eval_env="CartPole-v1", eval_freq=10, n_eval_episodes=1, patience=0, log_interval=10, alpha=[2.0, 5.0], **TINY
    )
    kwargs["chunk_size"] = 1  # two chunks: the checkpoint holds both
    data = _cartpole_data()
    full = train_many(TD4BC, data, [3, 4], 40, checkpoint_freq=20, checkpoint_path=tmp_path, **kwargs)
    assert (tmp_path / "batch_20_steps.pt").is_file()
    resumed = train_many(TD4BC, data, [3, 4], 40, resume_from=tmp_path / "batch_20_steps.pt", **kwargs)
    for a, b in zip(full.models, resumed.models):
        _assert_close(a, b, atol=0.0)
        assert a.num_timesteps == b.num_timesteps
    assert full.logs == resumed.logs
    assert full.evaluations == resumed.evaluations and full.stop_steps == resumed.stop_steps
    with pytest.raises(ValueError, match="seeds"):
        train_many(TD4BC, data, [3, 5], 40, resume_from=tmp_path / "batch_20_steps.pt", **kwargs)


def test_resume_refuses_other_transitions_and_warns_on_an_unrecorded_dataset(tmp_path):
    """A checkpoint resumes only on the transitions it was trained on (a regenerated dataset must hold the
    same ones); one written before the dataset was recorded resumes with a warning."""
    data = random_discrete_data()
    train_many(TD4BC, data, [0, 1], 10, checkpoint_freq=5, checkpoint_path=tmp_path, **TINY)
    path = tmp_path / "batch_5_steps.pt"
    other = {**data, "rewards": data["rewards"] + 1.0}  # same size and spaces; other rewards
    with pytest.raises(ValueError, match="checkpoint dataset='[0-9a-f]{64}', this call '[0-9a-f]{64}'"):
        train_many(TD4BC, other, [0, 1], 10, resume_from=path, **TINY)
    ckpt = th.load(path, weights_only=True)
    del ckpt["config"]["dataset"]
    th.save(ckpt, tmp_path / "old.pt")
    with pytest.warns(UserWarning, match="does not record 'dataset'"):
        resumed = train_many(TD4BC, other, [0, 1], 10, resume_from=tmp_path / "old.pt", **TINY)
    assert all(m.num_timesteps == 10 for m in resumed.models)


def test_training_logs_per_run():
    result = train_many(TD4BC, random_discrete_data(), [0, 1], 30, alpha=[1.0, 8.0], log_interval=10, **TINY)
    for log in result.logs:
        assert log["step"] == [10, 20, 30]
        assert all(np.isfinite(log[name]).all() for name in ("critic_loss", "q_pi_mean", "lambda"))
    # lambda = alpha / mean |E_pi Q|: the run with 8x the alpha has a larger lambda for similar Q scales
    assert result.logs[1]["lambda"][0] > result.logs[0]["lambda"][0]


def test_bad_arguments_are_clear_errors():
    data = random_discrete_data()
    with pytest.raises(ValueError, match="alpha has 2 values for 3 seeds"):
        train_many(TD4BC, data, SEEDS, 5, alpha=[1.0, 2.0], **TINY)
    with pytest.raises(TypeError, match="TD3BC and TD4BC"):
        train_many(dict, data, SEEDS, 5)
    with pytest.raises(ValueError, match="seeds"):
        train_many(TD4BC, data, SEEDS, 5, seed=1)
    with pytest.raises(ValueError, match="K \\* n_eval_episodes = 6"):
        train_many(TD4BC, _cartpole_data(), SEEDS, 5, eval_env=[gym.make("CartPole-v1")], n_eval_episodes=2)


def test_compile_train_matches_eager_and_compiles_every_network():
    """compile_train=True gives the eager result, and every call's networks really go through dynamo: each
    stacked network has its own compile cache, so one batch's actors, critics, targets and chunk sizes (and a
    later call's) do not exhaust a shared recompile limit, past which dynamo silently runs eagerly."""
    graphs: list[th.fx.GraphModule] = []

    def counting_backend(gm: th.fx.GraphModule, example_inputs: list) -> Callable:
        graphs.append(gm)
        return gm.forward  # run the captured graph as it is (fast, no code generation)

    for algo, make_data in ((TD3BC, random_continuous_data), (TD4BC, random_discrete_data)):
        data = make_data()
        eager = train_many(algo, data, SEEDS, 5, chunk_size=2, **TINY)
        before = len(graphs)
        compiled = train_many(
            algo, data, SEEDS, 5, chunk_size=2, compile_train=True, compile_kwargs={"backend": counting_backend}, **TINY
        )
        assert len(graphs) > before, f"no graph of {algo.__name__} was compiled"
        for a, b in zip(eager.models, compiled.models, strict=True):
            _assert_close(a, b)


def test_progress_lines_without_a_terminal(caplog):
    with caplog.at_level(logging.INFO, logger="sb3_offline.progress"):
        train_many(TD4BC, random_discrete_data(), [0, 1], 5, progress_bar=True, **TINY)
    assert any("train_many TD4BC x2" in r.getMessage() and "done" in r.getMessage() for r in caplog.records)


def test_members_continue_training_like_single_runs():
    data = masked_env_data()
    result = train_many(TD4BC, data, [0], 9, **TINY)
    single = _single(TD4BC, data, 0, 5.0, 3e-4, 9)
    th.manual_seed(11)
    result.models[0].learn_offline(4, log_interval=0)
    th.manual_seed(11)
    single.learn_offline(4, log_interval=0, reset_num_timesteps=True)
    _assert_close(result.models[0], single)


def test_optuna_trials_scored_over_seeds_trained_in_one_batch(tmp_path):
    import optuna

    from sb3_offline.zoo.__main__ import main
    from sb3_offline.zoo.multiseed import trial_seeds
    from sb3_offline.zoo.storage import make_storage
    from sb3_offline.zoo.testing import write_random_dataset, write_tiny_config

    env_id = "CartPole-v1"
    data = write_random_dataset(tmp_path / "cartpole.npz", env_id, n=500, seed=0)
    conf = write_tiny_config(tmp_path / "tiny.yml", env_id, data)
    base = ["train", "--algo", "td4bc", "--env", env_id, "--conf-file", str(conf), "-n", "40", "--seed", "3"]
    base += ["--eval-episodes", "2", "--num-threads", "1", "--verbose", "0", "-f", str(tmp_path / "logs")]
    base += ["-optimize", "--n-trials", "2", "--n-evaluations", "2", "--no-optim-plots", "--n-seeds", "3"]
    for objective in ("online", "offline"):
        storage = tmp_path / f"{objective}.log"
        assert main([*base, "--objective", objective, "--storage", str(storage), "--study-name", objective]) == 0
        trials = optuna.load_study(study_name=objective, storage=make_storage(str(storage))).trials
        assert [t.state.name for t in trials] == ["COMPLETE", "COMPLETE"]
        assert [t.user_attrs["seeds"] for t in trials] == [trial_seeds(3, t.number, 3) for t in trials]
        for t in trials:
            if objective == "online":
                per_seed = t.user_attrs["mean_return_per_seed"]
                assert len(per_seed) == 3 and t.value == pytest.approx(np.mean(per_seed))
                assert len(t.intermediate_values) == 2  # every batched evaluation reported to the pruner
            else:
                errors = t.user_attrs["validation_td_error_per_seed"]
                assert len(errors) == 3 and t.value == pytest.approx(-np.mean(errors))
    assert trial_seeds(3, 1, 3) == [6, 7, 8]


def test_chunking_changes_nothing_but_the_speed():
    data = _cartpole_data()
    kwargs = dict(eval_env="CartPole-v1", eval_freq=10, n_eval_episodes=2, patience=0, log_interval=10, **TINY)
    whole = train_many(TD4BC, data, [0, 1, 2, 3], 40, chunk_size=4, **kwargs)
    for chunk_size in (1, 3):  # chunks 1+1+1+1 and 2+2
        chunked = train_many(TD4BC, data, [0, 1, 2, 3], 40, chunk_size=chunk_size, **kwargs)
        for a, b in zip(whole.models, chunked.models):
            _assert_close(a, b, atol=1e-6)
        assert chunked.evaluations == whole.evaluations and chunked.stop_steps == whole.stop_steps
        assert chunked.logs[0]["step"] == whole.logs[0]["step"]


def test_default_chunks_fit_a_cpu_cache():
    from sb3_offline.multi.group import CPU_CHUNK_BYTES, default_chunk_size

    models = [TD4BC.load_dataset(random_discrete_data(), seed=s, batch_size=256) for s in range(3)]  # 256-256
    # the twin critics' stacked activations (2 runs x 2 critics, 256 rows, 256 wide, float32) fill the budget
    assert default_chunk_size(models) == CPU_CHUNK_BYTES // (2 * 256 * 256 * 4) == 2
    one_critic = [TD4BC.load_dataset(random_discrete_data(), seed=0, batch_size=256, policy_kwargs={"n_critics": 1})]
    assert default_chunk_size(one_critic) == 4


def test_batched_evaluation_asks_the_envs_for_masks_as_predict_does():
    # no action_mask_fn: the masks come from each env's action_masks() (common.masks.env_action_masks)
    data = masked_env_data()
    result = train_many(
        TD4BC,
        data,
        [0, 1],
        20,
        eval_env=lambda: MaskedEnv(episode_length=7),
        eval_freq=20,
        n_eval_episodes=2,
        eval_seed=3,
        **TINY,
    )
    for model, curve in zip(result.models, result.evaluations):
        returns = []
        for seed in (3, 4):
            env = MaskedEnv(episode_length=7)
            obs, _ = env.reset(seed=seed)
            total, done = 0.0, False
            while not done:
                action = model.predict(obs, deterministic=True, action_masks=env.action_masks())[0]
                obs, reward, terminated, truncated, _ = env.step(action)
                total, done = total + reward, terminated or truncated
            assert env.infeasible_taken == 0
            returns.append(total)
        assert curve["returns"][-1] == pytest.approx(returns, rel=1e-6)


class _StepRaises(gym.Wrapper):
    """CartPole whose reset and step fail: an objective that needs no environment must never call them."""

    def reset(self, **kwargs):
        raise AssertionError("an offline objective reset the environment")

    def step(self, action):
        raise AssertionError("an offline objective stepped the environment")


@pytest.mark.parametrize(("objective", "n_seeds"), [("offline", 1), ("offline", 2), ("fqe", 1), ("fqe", 2)])
def test_offline_objectives_never_step_an_environment(tmp_path, objective, n_seeds):
    import optuna

    from sb3_offline.zoo.__main__ import main
    from sb3_offline.zoo.storage import make_storage
    from sb3_offline.zoo.testing import write_random_dataset, write_tiny_config

    env_id = "StepRaisesCartPole-v0"
    if env_id not in gym.registry:
        gym.register(env_id, entry_point=lambda **kwargs: _StepRaises(gym.make("CartPole-v1", **kwargs)))
    data = write_random_dataset(tmp_path / "cartpole.npz", "CartPole-v1", n=500, seed=0)
    conf = write_tiny_config(tmp_path / "tiny.yml", env_id, data)
    storage = tmp_path / "study.log"
    argv = ["train", "--algo", "td4bc", "--env", env_id, "--conf-file", str(conf), "-n", "30", "--seed", "0"]
    argv += ["--num-threads", "1", "--verbose", "0", "-f", str(tmp_path / "logs"), "-optimize", "--n-trials", "2"]
    argv += ["--n-evaluations", "1", "--no-optim-plots", "--n-seeds", str(n_seeds), "--objective", objective]
    argv += ["--fqe-steps", "20", "--fqe-ensemble", "2", "--storage", str(storage), "--study-name", "s"]
    assert main(argv) == 0
    trials = optuna.load_study(study_name="s", storage=make_storage(str(storage))).trials
    assert [t.state.name for t in trials] == ["COMPLETE", "COMPLETE"]
    for t in trials:
        if objective == "fqe":  # the mean over the seeds of their FQE lower bounds
            lows = t.user_attrs["fqe_ci_low_per_seed"]
            assert len(lows) == n_seeds and t.value == pytest.approx(np.mean(lows))
            assert all(lo <= v for lo, v in zip(lows, t.user_attrs["fqe_value_per_seed"], strict=True))
