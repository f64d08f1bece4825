"""Contracts of the offline base class (sb3_offline/common/offline_algorithm.py) stated directly: the base
class's defaults and that every constructor argument reaches the model, space and dataset errors, the buffer
set-up, normalisation, save exclusions and the save/load paths, logging, ``learn``/``learn_offline`` options,
``finetune`` settings and their restoration, the exploration schedule and the validation TD error. Tiny
networks and a few steps: each test runs well under a second."""

from __future__ import annotations

import io
import pathlib
import warnings
from collections import deque
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ProgressBarCallback
from stable_baselines3.common.logger import Logger, configure
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.save_util import load_from_zip_file

from sb3_offline import TD3BC, TD4BC, DatasetError
from sb3_offline.common import finetuning, offline_data, saving
from sb3_offline.common import offline_algorithm as oa
from sb3_offline.common.callbacks import GradientStepProgressBar
from sb3_offline.common.offline_algorithm import DEFAULT_OFFLINE_LOG_INTERVAL, OfflineAlgorithm
from sb3_offline.common.saving import RESUME_STATE_KEY
from tests._toy import MaskedEnv, masked_env_data, random_continuous_data, random_discrete_data

TINY = dict(policy_kwargs=dict(net_arch=[8]), batch_size=8)
BOX2 = spaces.Box(-1, 1, (2,))
OBS4 = spaces.Box(-np.inf, np.inf, (4,))


def _td3(n: int = 64, **kw) -> TD3BC:
    return TD3BC.load_dataset(random_continuous_data(n), **{**TINY, "seed": 0, **kw})


def _td4(n: int = 64, **kw) -> TD4BC:
    return TD4BC.load_dataset(random_discrete_data(n), **{**TINY, "seed": 0, **kw})


class _Bare(TD3BC):
    """TD3BC whose base class gets only the required arguments: what the base class's defaults give."""

    def __init__(self, dataset=None, env=None, **kwargs) -> None:
        self.alpha, self.policy_delay, self.use_bc = 2.5, 2, True
        self.target_policy_noise, self.target_noise_clip = 0.2, 0.5
        OfflineAlgorithm.__init__(self, "MlpPolicy", env, 1e-3, dataset=dataset, **kwargs)


class _Records(Logger):
    """A logger that keeps every recorded value (and the step of every dump)."""

    def __init__(self) -> None:
        super().__init__(folder=None, output_formats=[])
        self.values: dict[str, list] = {}
        self.excluded: dict[str, object] = {}
        self.dumps: list[int] = []

    def record(self, key, value, exclude=None) -> None:
        self.values.setdefault(key, []).append(value)
        self.excluded[key] = exclude
        super().record(key, value, exclude)

    def dump(self, step: int = 0) -> None:
        self.dumps.append(step)
        super().dump(step)


# ---------------------------------------------------------------------------- construction
def test_base_class_defaults():
    model = _Bare(random_continuous_data(64))
    assert model.buffer_size is None and model.replay_buffer.max_size is None
    assert model.learning_starts == 0 and model.batch_size == 256
    assert model.tau == 0.005 and model.gamma == 0.99
    assert model.train_freq.frequency == 1 and model.train_freq.unit.value == "step"
    assert model.gradient_steps == 1 and model.action_noise is None
    assert model.normalize_observations is True and model.normalization_eps == 1e-3
    assert model.evict_offline is False and model.replay_buffer.evict_offline is False
    assert model.compile_train is False and model.compile_kwargs is None
    assert model.policy_kwargs == {} and model._stats_window_size == 100
    assert model.tensorboard_log is None and model.verbose == 0 and model.seed is None
    assert model.device == th.device("cuda" if th.cuda.is_available() else "cpu")
    assert model.use_sde is False
    assert model.dataset_source is None and model.has_offline_data
    assert model._finetune_start == 0 and not hasattr(model, "_finetune_steps")
    assert model._exploration_eps is None and model._finetune_overrides is None
    assert model._finetune_session is None and model._pending_step is None
    assert model._stat_sums == {} and model._stat_counts == {}
    _, std = model.observation_normalization
    np.testing.assert_allclose(std, random_continuous_data(64)["observations"].std(0) + 1e-3, rtol=1e-5)


def test_every_constructor_argument_reaches_the_model(tmp_path):
    noise = NormalActionNoise(np.zeros(2), 0.3 * np.ones(2))
    model = TD3BC.load_dataset(
        random_continuous_data(64),
        buffer_size=500,
        learning_starts=7,
        batch_size=16,
        tau=0.1,
        gamma=0.5,
        train_freq=(3, "episode"),
        gradient_steps=2,
        action_noise=noise,
        normalize_observations=False,
        normalization_eps=0.25,
        evict_offline=True,
        compile_kwargs={"backend": "eager"},
        policy_kwargs=dict(net_arch=[6]),
        stats_window_size=7,
        tensorboard_log=str(tmp_path),
        verbose=0,
        seed=3,
        device="cpu",
        learning_rate=0.01,
    )
    assert model.buffer_size == 500 and model.replay_buffer.max_size == 500 and model.replay_buffer.evict_offline
    assert model.learning_starts == 7 and model.batch_size == 16 and model.tau == 0.1 and model.gamma == 0.5
    assert model.train_freq.frequency == 3 and model.train_freq.unit.value == "episode"
    assert model.gradient_steps == 2 and model.action_noise is noise
    assert model.normalize_observations is False and model.normalization_eps == 0.25 and model.evict_offline
    assert model.compile_kwargs == {"backend": "eager"} and model.policy_kwargs == dict(net_arch=[6])
    assert model.actor.mu[0].out_features == 6
    assert model._stats_window_size == 7 and model.tensorboard_log == str(tmp_path) and model.seed == 3
    assert model.device == th.device("cpu") and model.learning_rate == 0.01
    assert model.actor.optimizer.param_groups[0]["lr"] == 0.01
    mean, std = model.observation_normalization  # without normalisation: identity, eps unused
    np.testing.assert_array_equal(mean, 0.0)
    np.testing.assert_array_equal(std, 1.0)
    loud = TD3BC.load_dataset(random_continuous_data(16), verbose=2, **TINY)
    assert loud.verbose == 2


def test_seed_seeds_the_exploration_generator():
    a, b, c = _td4(seed=5), _td4(seed=5), _td4(seed=6)
    assert a._np_random.random() == b._np_random.random() != c._np_random.random()


def test_spaces_come_from_explicit_spaces_then_the_dataset():
    explicit = TD3BC("MlpPolicy", observation_space=OBS4, action_space=BOX2, **TINY)
    assert explicit.observation_space == OBS4 and explicit.action_space == BOX2 and explicit.n_envs == 1
    assert not explicit.has_offline_data and explicit.replay_buffer.capacity == 1024
    data = random_continuous_data(32)
    from_data = TD3BC.load_dataset(data, **TINY)
    assert from_data.observation_space.shape == (4,) and from_data.action_space.shape == (2,)
    assert from_data.n_envs == 1
    only_obs = TD3BC.load_dataset(data, observation_space=spaces.Box(-9, 9, (4,)), **TINY)
    assert only_obs.observation_space == spaces.Box(-9, 9, (4,)) and only_obs.action_space.shape == (2,)
    only_act = TD3BC.load_dataset(data, action_space=spaces.Box(-2, 2, (2,)), **TINY)
    assert only_act.action_space == spaces.Box(-2, 2, (2,)) and only_act.observation_space.shape == (4,)


def test_missing_spaces_and_unsupported_spaces_are_clear_errors():
    with pytest.raises(
        ValueError, match="TD3BC needs an env, a dataset or explicit observation_space and action_space"
    ):
        TD3BC("MlpPolicy", observation_space=OBS4, **TINY)
    with pytest.raises(ValueError, match="needs an env, a dataset"):
        TD3BC("MlpPolicy", action_space=BOX2, **TINY)
    bare = TD3BC("MlpPolicy", _init_setup_model=False)  # SB3's load fills the spaces in afterwards
    assert getattr(bare, "policy", None) is None and getattr(bare, "replay_buffer", None) is None
    with pytest.raises(ValueError, match=r"TD3BC supports action spaces \(<class .*Box'>,\), got Discrete\(3\)"):
        TD3BC("MlpPolicy", observation_space=OBS4, action_space=spaces.Discrete(3), **TINY)
    with pytest.raises(ValueError, match=r"starts at 0, got Discrete\(3, start=1\) \(start=1\): shift the actions"):
        TD4BC("MlpPolicy", observation_space=OBS4, action_space=spaces.Discrete(3, start=1), **TINY)
    with pytest.raises(ValueError, match="starts at 0"):
        TD4BC.load_dataset(random_discrete_data(32), action_space=spaces.Discrete(3, start=-1), **TINY)
    TD4BC("MlpPolicy", observation_space=OBS4, action_space=spaces.Discrete(3, start=0), **TINY)  # start 0 is fine


def test_load_dataset_takes_the_policy_from_kwargs():
    class Bigger(TD3BC.policy_aliases["MlpPolicy"]):
        pass

    assert type(_td3().policy).__name__ == "TD3BCPolicy"
    assert type(_td3(policy=Bigger).policy) is Bigger


def test_buffer_setup_follows_dataset_and_buffer_size():
    assert _td4().replay_buffer.with_masks and not _td3().replay_buffer.with_masks
    free = TD3BC("MlpPolicy", observation_space=OBS4, action_space=BOX2, **TINY)
    assert free.replay_buffer.capacity == 1024 and free.replay_buffer.max_size is None
    small = TD3BC("MlpPolicy", observation_space=OBS4, action_space=BOX2, buffer_size=10, **TINY)
    assert small.replay_buffer.capacity == 10 and small.replay_buffer.max_size == 10
    big = TD3BC("MlpPolicy", observation_space=OBS4, action_space=BOX2, buffer_size=5000, **TINY)
    assert big.replay_buffer.capacity == 1024
    model = _td3(n=64, buffer_size=100)
    assert model.replay_buffer.size == 64 and model.replay_buffer.max_size == 100
    assert model.replay_buffer.device == model.device
    with pytest.raises(ValueError, match=r"TD3BC: buffer_size=10 is smaller than the dataset \(64 transitions from "
                       r"<dict>\): 54 rows would be dropped. Use buffer_size=None \(no cap\) or >= 64"):  # fmt: skip
        _td3(n=64, buffer_size=10)
    assert len(model._online_params) == len([*model.actor.parameters(), *model.critic.parameters()])
    assert all(p is q for p, q in zip(model._target_params, [*model.actor_target.parameters(),
                                                             *model.critic_target.parameters()]))  # fmt: skip


def test_gradient_step_clears_the_old_gradients():
    layer = th.nn.Linear(2, 1)
    optimizer = th.optim.SGD(layer.parameters(), lr=1.0)
    before = layer.weight.detach().clone()
    x = th.ones(1, 2)
    layer.weight.grad = th.full_like(layer.weight, 100.0)  # stale gradient from elsewhere
    layer.bias.grad = th.full_like(layer.bias, 100.0)
    OfflineAlgorithm._gradient_step(optimizer, layer(x).sum())
    np.testing.assert_allclose(layer.weight.detach().numpy(), before.numpy() - 1.0)


def test_soft_update_is_polyak_at_rate_tau():
    model = _td3(tau=0.25)
    online = [p.detach().clone() for p in model._online_params]
    with th.no_grad():
        for p in model._target_params:
            p.zero_()
    model._soft_update_targets()
    for target, value in zip(model._target_params, online):
        th.testing.assert_close(target, 0.25 * value)


def test_normalize_uses_the_dataset_statistics():
    model = _td3(normalization_eps=0.5)
    obs = th.as_tensor(random_continuous_data(64)["observations"][:5])
    mean, std = model.observation_normalization
    expected = (obs.numpy() - mean) / std
    np.testing.assert_allclose(model._normalize(obs).numpy(), expected, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(std, random_continuous_data(64)["observations"].std(0) + 0.5, rtol=1e-5)
    assert model._normalize(obs.reshape(5, 2, 2)).shape == (5, 4)


def test_compile_is_opt_in_with_a_device_dependent_default_mode(monkeypatch):
    calls = []
    monkeypatch.setattr(oa.th, "compile", lambda module, **kw: calls.append(kw) or module)
    model = _td3()
    module = th.nn.Linear(1, 1)
    assert model._maybe_compile(module) is module and calls == []
    model.compile_train = True
    assert model._maybe_compile(module) is module
    assert calls == [{"mode": "default"}]
    model.compile_kwargs = {"backend": "eager"}
    model._maybe_compile(module)
    assert calls[-1] == {"backend": "eager"} and model.compile_kwargs == {"backend": "eager"}
    model.compile_kwargs = None
    model.device = th.device("cuda")
    model._maybe_compile(module)
    assert calls[-1] == {"mode": "reduce-overhead"}


# ---------------------------------------------------------------------------- saving and loading
def test_save_leaves_out_aliases_internals_and_torch_state(tmp_path):
    model = _td3()
    model.save(tmp_path / "m")
    assert (tmp_path / "m.zip").is_file()
    data, params, _ = load_from_zip_file(tmp_path / "m.zip")
    for name in ["actor", "actor_target", "critic", "critic_target", "_obs_mean", "_obs_std", "_dataset",
                 "_stat_sums", "_stat_counts", "_online_params", "_target_params", "_np_random",
                 "_finetune_overrides", "policy", "replay_buffer", "env"]:  # fmt: skip
        assert name not in data, name
    assert {"gamma", "tau", "normalization_eps", "_finetune_session", RESUME_STATE_KEY} <= set(data)
    assert {"policy", "actor.optimizer", "critic.optimizer"} == set(params)
    resume = data[RESUME_STATE_KEY]
    assert resume["seed"] == 0 and resume["training"] is bool(model.policy.training)
    assert {"torch", "numpy", "python", "np_random"} <= set(resume)


def test_save_exclude_and_include(tmp_path):
    model = _td3(gamma=0.5)
    model._stat_counts = {"x": 3}
    model.save(tmp_path / "m.zip", exclude=["gamma"], include=["_stat_counts"])
    data, _, _ = load_from_zip_file(tmp_path / "m.zip")
    assert "gamma" not in data and data["_stat_counts"] == {"x": 3}
    assert TD3BC.load(tmp_path / "m.zip").gamma == 0.99  # the constructor's default: gamma was not saved
    model.save(tmp_path / "n.zip", exclude=("tau",))
    data, _, _ = load_from_zip_file(tmp_path / "n.zip")
    assert "tau" not in data and "_stat_counts" not in data and "gamma" in data


def test_save_to_a_file_object_and_a_path_with_a_suffix(tmp_path):
    model = _td3()
    buffer = io.BytesIO()
    model.save(buffer)
    buffer.seek(0)
    from_object = TD3BC.load(buffer)
    (tmp_path / "model.bin").parent.mkdir(exist_ok=True)
    model.save(tmp_path / "model.bin")  # a suffix is kept
    assert (tmp_path / "model.bin").is_file() and not (tmp_path / "model.bin.zip").exists()
    from_suffix = TD3BC.load(str(tmp_path / "model.bin"))
    obs = random_continuous_data(8)["observations"]
    expected = model.predict(obs, deterministic=True)[0]
    for loaded in (from_object, from_suffix):
        np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], expected)


def test_load_cleans_temporaries_and_refills_the_buffer(tmp_path):
    from sb3_offline.common.atomic import TMP_MARKER

    model = _td3()
    model.save(tmp_path / "m")
    orphan = tmp_path / f".m{TMP_MARKER}{2**22 + 1}-deadbeef.zip"  # written by a process that is gone
    orphan.write_bytes(b"half")
    loaded = TD3BC.load(tmp_path / "m")  # no suffix: m.zip is read
    assert not orphan.exists()
    assert not loaded.has_offline_data and RESUME_STATE_KEY not in loaded.__dict__
    again = TD3BC.load(str(tmp_path / "m.zip"), dataset=random_continuous_data(32))
    assert again.has_offline_data and again.replay_buffer.size == 32
    np.testing.assert_array_equal(again.observation_normalization[0], model.observation_normalization[0])


def test_load_restores_the_random_states_unless_reseeded(tmp_path):
    model = _td3(seed=1)
    model.save(tmp_path / "m.zip")
    expected = th.rand(3)  # what the saved torch state draws next
    th.manual_seed(99)
    TD3BC.load(tmp_path / "m.zip")
    th.testing.assert_close(th.rand(3), expected)
    th.manual_seed(99)
    after_99 = th.rand(3)
    th.manual_seed(99)
    TD3BC.load(tmp_path / "m.zip", seed=2)  # another seed: the saved states are not restored
    assert not th.equal(th.rand(3), expected)
    th.manual_seed(99)
    TD3BC.load(tmp_path / "m.zip", seed=1)  # the same seed: restored
    th.testing.assert_close(th.rand(3), expected)
    assert after_99.shape == (3,)


def test_resume_state_restores_training_mode_and_generators():
    model = _td4()
    model.policy.set_training_mode(True)
    state = model._get_resume_state()
    assert state["training"] is True and state["seed"] == 0 and "cuda" not in state
    draws = (th.rand(1), np.random.rand(), model._np_random.random())
    model.policy.set_training_mode(False)
    model._set_resume_state(state)
    assert model.policy.training
    assert (th.rand(1), np.random.rand(), model._np_random.random()) == draws
    model._set_resume_state({**state, "training": False}, restore_rng=False)
    assert not model.policy.training
    model._set_resume_state({k: v for k, v in state.items() if k != "training"}, restore_rng=False)
    assert not model.policy.training  # a state without the mode: evaluation mode


def test_resume_state_keeps_a_buffer_generator():
    model = _td4()
    model.replay_buffer.generator = th.Generator().manual_seed(4)
    state = model._get_resume_state()
    expected = th.rand(2, generator=model.replay_buffer.generator)
    model._set_resume_state(state)
    th.testing.assert_close(th.rand(2, generator=model.replay_buffer.generator), expected)
    model.replay_buffer.generator = None
    assert "buffer_generator" not in model._get_resume_state()


def test_export_passes_path_and_format(monkeypatch, tmp_path):
    calls = []
    monkeypatch.setattr(saving, "export_policy", lambda *a, **kw: calls.append((a, kw)) or pathlib.Path("x"))
    model = _td3()
    assert model.export(tmp_path / "p", format="onnx") == pathlib.Path("x")
    assert calls == [((model, tmp_path / "p"), {"format": "onnx"})]
    model.export(tmp_path / "q")
    assert calls[-1][1] == {"format": "torchscript"}


def test_replay_buffer_save_and_load_paths(tmp_path):
    model = _td4()
    model.replay_buffer.extend(**{k: v[:3] for k, v in _online_rows().items()})
    model.save_replay_buffer(tmp_path / "rb")
    assert (tmp_path / "rb.pkl").is_file()
    model.save_replay_buffer(tmp_path / "online.bin", include_offline=False)
    assert (tmp_path / "online.bin").is_file()
    stream = io.BytesIO()
    model.save_replay_buffer(stream)
    stream.seek(0)
    whole = TD4BC("MlpPolicy", observation_space=model.observation_space, action_space=model.action_space, **TINY)
    whole.load_replay_buffer(stream)
    assert whole.replay_buffer.size == 67 and whole.replay_buffer.n_offline == 64
    from_path = TD4BC("MlpPolicy", observation_space=model.observation_space, action_space=model.action_space, **TINY)
    from_path.load_replay_buffer(str(tmp_path / "rb"))  # .pkl found
    assert from_path.replay_buffer.size == 67
    online = _td4()
    online.load_replay_buffer(tmp_path / "online.bin")
    assert online.replay_buffer.size == 67 and th.equal(online.replay_buffer.fields()["rewards"][64:],
                                                          th.tensor([0.5, 1.5, 2.5]))  # fmt: skip
    (tmp_path / "torn.pkl").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match=r"torn.pkl is not a replay buffer saved by TD4BC.save_replay_buffer: "):
        online.load_replay_buffer(tmp_path / "torn.pkl")


def _online_rows() -> dict[str, np.ndarray]:
    return dict(
        observations=np.zeros((3, 4), np.float32),
        actions=np.array([0, 1, 2]),
        rewards=np.array([0.5, 1.5, 2.5], np.float32),
        next_observations=np.zeros((3, 4), np.float32),
        dones=np.zeros(3, np.float32),
    )


def test_attach_dataset_keeps_the_normalisation_unless_asked():
    model = _td3()
    saved = model.observation_normalization
    empty = TD3BC("MlpPolicy", observation_space=model.observation_space, action_space=model.action_space, **TINY)
    empty.attach_dataset(random_continuous_data(64, seed=5))
    assert empty.has_offline_data and empty.dataset_source is None
    np.testing.assert_array_equal(empty.observation_normalization[0], 0.0)  # not recomputed
    fresh = TD3BC("MlpPolicy", observation_space=model.observation_space, action_space=model.action_space, **TINY)
    fresh.attach_dataset(random_continuous_data(64), update_normalization=True)
    np.testing.assert_allclose(fresh.observation_normalization[0], saved[0], rtol=1e-6)
    with pytest.raises(ValueError, match="attach_dataset needs an empty buffer; this model's buffer already holds"):
        fresh.attach_dataset(random_continuous_data(64))
    assert fresh._dataset is not None and len(fresh._dataset) == 64


def test_attach_dataset_remembers_a_dataset_id(tmp_path, monkeypatch):
    data = random_continuous_data(32)
    for module in (oa, offline_data):  # construction and attach_dataset both resolve ids
        monkeypatch.setattr(module, "as_dataset", lambda d, **kw: _as_dataset(data, **kw))
    model = TD3BC("MlpPolicy", observation_space=OBS4, action_space=BOX2, **TINY)
    model.attach_dataset("some/registered-v0")
    assert model.dataset_source == "some/registered-v0"
    built = TD3BC.load_dataset("some/registered-v0", **TINY)
    assert built.dataset_source == "some/registered-v0"


def _as_dataset(data, **kw):
    from sb3_offline.datasets.loading import as_dataset

    return as_dataset(data, **kw)


# ---------------------------------------------------------------------------- acting
def test_predict_checks_the_observation_shape():
    model = _td3()
    assert model.predict(np.zeros(4, np.float32))[0].shape == (2,)
    assert model.predict(np.zeros((3, 4), np.float32))[0].shape == (3, 2)
    with pytest.raises(ValueError, match=r"TD3BC.predict: observation of shape \(5,\) does not fit the observation "
                       r"space .*: expected \(4,\) or \(n_envs, 4\)"):  # fmt: skip
        model.predict(np.zeros(5, np.float32))
    with pytest.raises(ValueError, match=r"shape \(2, 3\)"):
        model.predict(np.zeros((2, 3), np.float32))
    image = TD4BC("MlpPolicy", observation_space=spaces.Box(0, 1, (2, 3)), action_space=spaces.Discrete(2), **TINY)
    with pytest.raises(ValueError, match=r"expected \(2, 3\) or \(n_envs, 2, 3\)"):
        image.predict(np.zeros((3, 3), np.float32))
    discrete_obs = TD4BC("MlpPolicy", observation_space=spaces.Discrete(5), action_space=spaces.Discrete(2), **TINY)
    discrete_obs.predict(np.array(3))  # not a Box: no shape check


def test_has_offline_data_and_training_mode():
    assert _td3().has_offline_data
    model = TD3BC("MlpPolicy", observation_space=OBS4, action_space=BOX2, **TINY)
    assert not model.has_offline_data
    model.replay_buffer = None
    assert not model.has_offline_data
    model = _td3()
    model.policy.set_training_mode(False)
    model._set_training_mode()
    assert model.policy.training and model.actor.training and model.critic.training


# ---------------------------------------------------------------------------- statistics and logs
def test_accumulated_statistics_are_logged_as_means(monkeypatch):
    monkeypatch.setattr(oa.OffPolicyAlgorithm, "dump_logs", lambda self: None)  # SB3's online part
    model = _td3()
    model._n_updates = 12
    logger = _Records()
    model.set_logger(logger)
    model._accumulate(a=th.tensor(1.0), b=th.tensor(10.0))
    model._accumulate(a=th.tensor(3.0), b=th.tensor(20.0))
    model._accumulate(c=th.tensor(5))
    assert model._stat_counts == {("a", "b"): 2, ("c",): 1}
    model._record_train_stats()
    assert (
        logger.values["train/a"] == [2.0] and logger.values["train/b"] == [15.0] and logger.values["train/c"] == [5.0]
    )
    assert logger.values["train/bc_coef"] == [1.0] and logger.values["train/n_updates"] == [12]
    assert model._stat_sums == {} and model._stat_counts == {}
    model.use_bc = False
    model._record_train_stats()
    assert logger.values["train/bc_coef"] == [1.0, 0.0] and "train/a" in logger.values
    assert logger.values["train/a"] == [2.0]
    model._accumulate(a=th.tensor(7.0))
    model.dump_logs()
    assert logger.values["train/a"] == [2.0, 7.0]


def test_offline_logs_dump_every_log_interval_with_rates():
    model = _td3()
    logger = _Records()
    model.set_logger(logger)
    model.learn_offline(10, log_interval=4)
    assert logger.dumps == [4, 8]
    assert logger.values["time/total_timesteps"] == [4, 8]
    assert all(v >= 0 and isinstance(v, int) for v in logger.values["time/gradient_steps_per_s"])
    assert all(isinstance(v, int) for v in logger.values["time/time_elapsed"])
    assert "train/critic_loss" in logger.values and "rollout/ep_rew_mean" not in logger.values
    model.ep_info_buffer.extend([{"r": 1.0, "l": 1}, {"r": 3.0, "l": 1}])
    model._dump_offline_logs()
    assert logger.values["rollout/ep_rew_mean"] == [2.0]
    quiet = _td3()
    quiet_logger = _Records()
    quiet.set_logger(quiet_logger)
    quiet.learn_offline(6, log_interval=0)
    assert quiet_logger.dumps == []
    assert DEFAULT_OFFLINE_LOG_INTERVAL == 1000  # what learn() uses offline (see test_learn_passes_...)


def test_gradient_steps_per_second_counts_this_call_only(monkeypatch):
    model = _td3()
    logger = _Records()
    model.set_logger(logger)
    model.learn_offline(5, log_interval=0)
    clock = iter([5 * 10**9, 7 * 10**9])  # the start of the call, then 2 s later at the dump
    monkeypatch.setattr(oa, "time", SimpleNamespace(time_ns=lambda: next(clock)))
    model.learn_offline(3, log_interval=4, reset_num_timesteps=False)
    # 3 steps (5 -> 8) in 2 s
    assert logger.values["time/gradient_steps_per_s"] == [1] and logger.values["time/time_elapsed"] == [2]
    assert logger.dumps == [8]
    assert logger.excluded["time/time_elapsed"] == "tensorboard" == logger.excluded["time/total_timesteps"]


# ---------------------------------------------------------------------------- learn / learn_offline
def test_learn_offline_counts_and_reset_num_timesteps():
    model = _td3()
    model.learn_offline(5)
    assert model.num_timesteps == 5 and model._n_updates == 5 and model._total_timesteps == 5
    model.learn_offline(3, reset_num_timesteps=False)
    assert model.num_timesteps == 8 and model._total_timesteps == 8 and model._num_timesteps_at_start == 5
    model._episode_num = 4
    model.ep_info_buffer.append({"r": 1.0, "l": 1})
    model.learn_offline(2, reset_num_timesteps=False)
    assert model._episode_num == 4 and len(model.ep_info_buffer) == 1
    model.learn_offline(2)
    assert model.num_timesteps == 2 and model._episode_num == 0 and len(model.ep_info_buffer) == 0
    assert model.ep_info_buffer.maxlen == model._stats_window_size == model.ep_success_buffer.maxlen
    assert model._current_progress_remaining == 0.0


def test_learn_offline_progress_remaining_and_callback_stop():
    model = _td3()
    seen = []

    class Stop(BaseCallback):
        def _on_step(self) -> bool:
            seen.append((self.num_timesteps, self.model._current_progress_remaining, self.locals["total_timesteps"]))
            return self.num_timesteps < 3

    model.learn_offline(8, callback=Stop())
    assert model.num_timesteps == 3
    assert seen == [(1, 1 - 1 / 8, 8), (2, 1 - 2 / 8, 8), (3, 1 - 3 / 8, 8)]


def test_learn_offline_callbacks_see_training_start_and_end():
    events = []

    class Events(BaseCallback):
        def _on_training_start(self) -> None:
            events.append(("start", self.num_timesteps, self.locals["total_timesteps"]))

        def _on_step(self) -> bool:
            return True

        def _on_training_end(self) -> None:
            events.append(("end", self.num_timesteps))

    model = _td3()
    model.learn_offline(3, callback=Events())
    model.learn_offline(2, callback=Events(), reset_num_timesteps=False)
    assert events == [("start", 0, 3), ("end", 3), ("start", 3, 5), ("end", 5)]


def test_learn_offline_eval_env_is_evaluated_every_eval_freq():
    env = gym.make("Pendulum-v1", max_episode_steps=5)
    obs = np.stack([env.observation_space.sample() for _ in range(64)]).astype(np.float32)
    data = dict(observations=obs, actions=np.zeros((64, 1), np.float32), rewards=np.zeros(64, np.float32),
                next_observations=obs, terminals=np.zeros(64, bool))  # fmt: skip
    model = TD3BC.load_dataset(data, env=env, **TINY)
    steps = []

    class Counting(gym.Wrapper):
        def step(self, action):
            steps.append(1)
            return super().step(action)

    seen = []

    class Mine(BaseCallback):
        def _on_step(self) -> bool:
            seen.append(self.num_timesteps)
            return True

    model.learn_offline(6, eval_env=Counting(gym.make("Pendulum-v1", max_episode_steps=5)), eval_freq=3,
                        n_eval_episodes=2, callback=Mine())  # fmt: skip
    assert len(steps) == 2 * 2 * 5  # at steps 3 and 6, two episodes of 5 steps each
    assert seen == [1, 2, 3, 4, 5, 6]  # the caller's callback runs too


def test_learn_offline_without_data_and_learn_without_env_are_errors():
    model = TD3BC("MlpPolicy", observation_space=OBS4, action_space=BOX2, **TINY)
    with pytest.raises(ValueError, match=r"TD3BC.learn_offline\(\) needs a model built with a dataset"):
        model.learn_offline(2)
    with pytest.raises(ValueError, match=r"TD3BC.learn\(\) needs an env when the model holds no dataset"):
        model.learn(2)


def test_learn_offline_uses_the_model_batch_size(monkeypatch):
    model = _td3(batch_size=5)
    sizes = []
    sample = model.replay_buffer.sample
    monkeypatch.setattr(model.replay_buffer, "sample", lambda n, env=None: sizes.append(n) or sample(n))
    model.learn_offline(2)
    assert sizes == [5, 5]


def test_learn_passes_its_arguments_offline(monkeypatch):
    model = _td3()
    calls = []
    monkeypatch.setattr(model, "learn_offline", lambda *a, **kw: calls.append((a, kw)) or model)
    assert model.learn(7, callback="cb", tb_log_name="run", reset_num_timesteps=False, progress_bar=True) is model
    assert calls == [((7,), dict(callback="cb", log_interval=1000, tb_log_name="run", reset_num_timesteps=False,
                                 progress_bar=True, num_threads=None))]  # fmt: skip
    model.learn(3, log_interval=5)
    assert calls[-1][1]["log_interval"] == 5 and calls[-1][1]["tb_log_name"] == "TD3BC"
    assert calls[-1][1]["reset_num_timesteps"] is True and calls[-1][1]["progress_bar"] is False


def test_learn_online_passes_its_arguments_to_sb3(monkeypatch):
    model = TD3BC("MlpPolicy", "Pendulum-v1", **TINY)
    calls = []
    monkeypatch.setattr(oa.OffPolicyAlgorithm, "learn", lambda self, *a, **kw: calls.append((a, kw)) or self)
    model.learn(9, callback="cb", tb_log_name="x", reset_num_timesteps=False, progress_bar=True)
    assert calls == [((9,), dict(callback="cb", log_interval=4, tb_log_name="x", reset_num_timesteps=False,
                                 progress_bar=True))]  # fmt: skip
    model.learn(9, log_interval=2)
    assert calls[-1][1]["log_interval"] == 2 and calls[-1][1]["tb_log_name"] == "TD3BC"


def test_offline_setup_keeps_a_custom_logger_and_names_the_run(tmp_path):
    model = _td3(tensorboard_log=None)
    logger = configure(str(tmp_path / "custom"), ["csv"])
    model.set_logger(logger)
    model.learn_offline(2)
    assert model.logger is logger
    fresh = _td3(tensorboard_log=str(tmp_path / "tb"))
    fresh.learn_offline(2, tb_log_name="myrun")
    assert (tmp_path / "tb" / "myrun_1").is_dir()
    fresh.learn_offline(2)
    assert (tmp_path / "tb" / "TD3BC_1").is_dir()
    fresh.learn_offline(2, tb_log_name="myrun", reset_num_timesteps=False)
    assert not (tmp_path / "tb" / "myrun_2").exists()  # continuing a run keeps its folder
    fresh.learn_offline(2, tb_log_name="myrun")
    assert (tmp_path / "tb" / "myrun_2").is_dir()


def test_offline_progress_bar_is_added_only_when_asked():
    model = _td3()
    total, callback = model._setup_offline_learn(5, None, True, "run", True)
    assert total == 5 and isinstance(callback, CallbackList)
    bars = [c for c in callback.callbacks if isinstance(c, GradientStepProgressBar)]
    assert len(bars) == 1 and bars[0].model is model
    _, plain = model._setup_offline_learn(5, None, True, "run", False)
    assert not isinstance(plain, CallbackList) or not any(isinstance(c, ProgressBarCallback) for c in plain.callbacks)


# ---------------------------------------------------------------------------- finetune
def test_finetune_sets_its_schedule_and_restores_the_model_settings():
    env = MaskedEnv(episode_length=5)
    model = TD4BC.load_dataset(masked_env_data(64), env=env, learning_starts=50, train_freq=(2, "episode"),
                               gradient_steps=3, **TINY)  # fmt: skip
    model.learn_offline(4)
    during = []

    class Look(BaseCallback):
        def _on_step(self) -> bool:
            m = self.model
            during.append((m.learning_starts, m.train_freq.frequency, m.train_freq.unit.value, m.gradient_steps,
                           m._exploration_eps, m._finetune_start, m._finetune_session["end"], m.use_bc))  # fmt: skip
            return True

    model.finetune(env, total_timesteps=10, eps_start=0.5, eps_end=0.1, callback=[Look()])
    assert during[0] == (0, 1, "step", 1, (0.5, 0.1, 1), 4, 14, True)
    assert model.num_timesteps == 14 and model.replay_buffer.size == 74 and model._n_updates == 14
    assert model.learning_starts == 50 and model.train_freq.frequency == 2 and model.gradient_steps == 3
    assert model._exploration_eps is None and model._finetune_overrides is None
    assert model._finetune_session is None and model._pending_step is None and model.use_bc
    model.finetune(env, total_timesteps=20, conservative=False, eps_decay_steps=7, callback=Look())
    assert during[-1][4] == (0.2, 0.02, 7) and during[-1][5] == 14 and during[-1][6] == 34 and not during[-1][7]
    assert model.use_bc and model.num_timesteps == 34
    model.finetune(env, total_timesteps=30, callback=Look(), reset_num_timesteps=True)
    assert during[-1][4] == (0.2, 0.02, 3) and during[-1][5] == 0 and during[-1][6] == 30
    assert model.num_timesteps == 30


def test_finetune_settings_are_restored_even_when_it_fails():
    env = MaskedEnv(episode_length=5)
    model = TD4BC.load_dataset(masked_env_data(64), env=env, learning_starts=50, **TINY)

    class Boom(BaseCallback):
        def _on_step(self) -> bool:
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        model.finetune(env, total_timesteps=10, callback=Boom())
    assert model.learning_starts == 50 and model._exploration_eps is None and model._finetune_overrides is None
    assert model._finetune_session is None and model._pending_step is None


def test_finetune_accepts_plain_function_callbacks():
    env = MaskedEnv(episode_length=5)
    model = TD4BC.load_dataset(masked_env_data(64), env=env, **TINY)
    steps = []
    model.finetune(env, total_timesteps=4, callback=lambda local, glob: steps.append(1) or True)
    assert len(steps) == 4


def test_finetune_argument_errors():
    env = MaskedEnv()
    model = TD4BC.load_dataset(masked_env_data(64), env=env, **TINY)
    with pytest.raises(ValueError, match=r"finetune needs total_timesteps \(or resume=True\)"):
        model.finetune(env)
    with pytest.raises(ValueError, match="needs a model loaded from a checkpoint saved during finetune"):
        model.finetune(env, resume=True)
    model._finetune_session = dict(total=10, start=0, end=10, eps=(0.2, 0.02, 1), conservative=True)
    with pytest.raises(ValueError, match="the interrupted finetune ran total_timesteps=10, got 5"):
        model.finetune(env, total_timesteps=5, resume=True)
    model._last_obs = None
    with pytest.raises(ValueError, match="continues from the saved last observation: load the checkpoint with "
                       "force_reset=False"):  # fmt: skip
        model.finetune(env, total_timesteps=10, resume=True)


def test_finetune_resume_takes_the_session_of_the_checkpoint():
    env = MaskedEnv(episode_length=5)
    model = TD4BC.load_dataset(masked_env_data(64), env=env, **TINY)
    model.learn_offline(2)
    model._last_obs = model.env.reset()
    model._finetune_session = dict(total=6, start=2, end=8, eps=(0.3, 0.1, 2), conservative=False)
    seen = []

    class Look(BaseCallback):
        def _on_step(self) -> bool:
            seen.append((self.model.use_bc, self.model._exploration_eps, self.model._finetune_start))
            return True

    model.finetune(model.env, resume=True, callback=Look(), reset_num_timesteps=True, conservative=True)
    assert seen[0] == (False, (0.3, 0.1, 2), 2) and model.num_timesteps == 8 and len(seen) == 6


def test_exploration_rate_decays_linearly_from_the_finetune_start():
    model = _td4()
    assert model.exploration_rate == 0.0
    model._exploration_eps = (0.5, 0.1, 4)
    model._finetune_start = 10
    rates = []
    for t in range(10, 17):
        model.num_timesteps = t
        rates.append(model.exploration_rate)
    np.testing.assert_allclose(rates, [0.5, 0.4, 0.3, 0.2, 0.1, 0.1, 0.1])


def test_env_spaces_replace_bounds_inferred_from_data_only():
    env = MaskedEnv()
    model = TD4BC.load_dataset(masked_env_data(64), **TINY)
    assert model.observation_space != env.observation_space  # bounds from the data's min/max
    model._adopt_env_spaces(env)
    assert model.observation_space == env.observation_space
    for module in (model.policy, model.actor, model.critic, model.actor_target, model.critic_target):
        assert module.observation_space == env.observation_space
    box = TD3BC.load_dataset(random_continuous_data(64), **TINY)
    wider = gym.make("Pendulum-v1")
    with pytest.raises(ValueError, match=r"env spaces do not match the model's \(env vs model\): observations .* vs "
                       r".*; actions .* vs .*"):  # fmt: skip
        box._adopt_env_spaces(wider)
    same_obs = _SpacesEnv(box.observation_space, spaces.Box(-2, 2, (2,)))
    with pytest.raises(ValueError, match=r"actions .* vs .* \(same shape, different bounds\)$"):
        box._adopt_env_spaces(same_obs)
    other_shape = _SpacesEnv(box.observation_space, spaces.Box(-1, 1, (3,)))
    with pytest.raises(ValueError, match=r"\(env vs model\): actions Box") as info:
        box._adopt_env_spaces(other_shape)
    assert "same shape" not in str(info.value) and "observations" not in str(info.value)
    obs_only = _SpacesEnv(spaces.Box(-1, 1, (5,)), box.action_space)
    with pytest.raises(ValueError, match=r"observations .* vs [^;]*$"):
        box._adopt_env_spaces(obs_only)
    equal_bounds = _SpacesEnv(spaces.Box(-3, 3, (4,)), spaces.Box(-1.0, 1.0, (2,)))
    box._adopt_env_spaces(equal_bounds)  # same shapes, same action bounds: adopted
    assert box.observation_space == spaces.Box(-3, 3, (4,))
    same_type = _SpacesEnv(spaces.Discrete(4), box.action_space)
    with pytest.raises(ValueError, match="observations"):
        box._adopt_env_spaces(same_type)
    box.env = object()  # a model with an env keeps its spaces
    box._adopt_env_spaces(wider)
    assert box.observation_space == spaces.Box(-3, 3, (4,))


class _SpacesEnv(gym.Env):
    def __init__(self, observation_space, action_space) -> None:
        self.observation_space, self.action_space = observation_space, action_space


# ---------------------------------------------------------------------------- validation TD error
def test_validation_td_error_is_the_mean_squared_td_error_over_every_batch():
    model = _td4(target_policy="expectation")  # a deterministic target
    data = random_discrete_data(37, seed=3)
    buffer = model.replay_buffer.from_dataset(
        __import__("sb3_offline").datasets.as_dataset(data, observation_space=model.observation_space,
                                                      action_space=model.action_space),  # fmt: skip
        model.observation_space, model.action_space)  # fmt: skip
    f = buffer.fields()
    with th.no_grad():
        obs, nxt = model._normalize(f["observations"]), model._normalize(f["next_observations"])
        y = model._target_q(nxt, f["rewards"], f["dones"], f.get("next_action_masks"))
        expected = float(((model._q1(obs, f["actions"]) - y) ** 2).mean())
    for batch_size in (4096, 5, 1):
        assert model.validation_td_error(data, batch_size=batch_size) == pytest.approx(expected, rel=1e-5)


def test_base_class_hooks_are_abstract_or_neutral():
    model = _td4()
    for name in ("_create_heads",):
        with pytest.raises(NotImplementedError):
            getattr(OfflineAlgorithm, name)(model)
    with pytest.raises(NotImplementedError):
        OfflineAlgorithm._target_q(model, None, None, None, None)
    with pytest.raises(NotImplementedError):
        OfflineAlgorithm._q1(model, None, None)
    assert OfflineAlgorithm._dataset_mask_fn(model) is None and OfflineAlgorithm._finetune_noise(model) is None
    assert OfflineAlgorithm._acting_state(model) == {} and OfflineAlgorithm._set_acting_state(model, {}) is None


# ---------------------------------------------------------------------------- more edges
def test_env_action_space_is_checked_and_dataset_gets_the_model_spaces():
    class ShiftedEnv(MaskedEnv):
        def __init__(self) -> None:
            super().__init__()
            self.action_space = spaces.Discrete(4, start=1)

    with pytest.raises(ValueError, match="starts at 0"):
        TD4BC("MlpPolicy", ShiftedEnv(), **TINY)
    env = MaskedEnv()
    model = TD4BC.load_dataset(masked_env_data(64), env=env, **TINY)
    assert model._dataset.observation_space == env.observation_space
    assert model._dataset.action_space == env.action_space
    given = spaces.Box(-7, 7, (4,))
    explicit = TD4BC.load_dataset(random_discrete_data(32), observation_space=given, action_space=spaces.Discrete(3),
                                  **TINY)  # fmt: skip
    assert explicit._dataset.observation_space == given and explicit.observation_space == given


def test_cuda_random_state_is_saved_and_restored_on_cuda(monkeypatch):
    model = _td4()
    got, put = [], []
    monkeypatch.setattr(oa.th.cuda, "get_rng_state", lambda device: got.append(device) or "cuda-state")
    monkeypatch.setattr(oa.th.cuda, "set_rng_state", lambda state, device: put.append((state, device)))
    model.device = th.device("cuda", 0)
    state = model._get_resume_state()
    assert state["cuda"] == "cuda-state" and got == [th.device("cuda", 0)]
    model._set_resume_state(state)
    assert put == [("cuda-state", th.device("cuda", 0))]
    model.device = th.device("cpu")
    model._set_resume_state(state)  # saved on a GPU, resumed on the CPU: the CUDA state is skipped
    assert len(put) == 1 and "cuda" not in model._get_resume_state()


def test_replay_buffer_file_without_suffix_is_read_as_it_is(tmp_path):
    model = _td4()
    stream = io.BytesIO()
    model.save_replay_buffer(stream)
    (tmp_path / "rb").write_bytes(stream.getvalue())  # an existing file with no suffix: not rb.pkl
    other = TD4BC("MlpPolicy", observation_space=model.observation_space, action_space=model.action_space, **TINY)
    other.load_replay_buffer(tmp_path / "rb")
    assert other.replay_buffer.size == 64


def test_attach_dataset_keeps_a_known_dataset_id():
    model = TD3BC("MlpPolicy", observation_space=OBS4, action_space=BOX2, **TINY)
    model.dataset_source = "registered/id-v0"
    model.attach_dataset(random_continuous_data(32))
    assert model.dataset_source == "registered/id-v0"


def test_buffer_size_equal_to_the_dataset_is_enough():
    assert _td3(n=64, buffer_size=64).replay_buffer.size == 64


def test_dict_observations_are_left_to_sb3():
    model = _td3()
    with pytest.raises(Exception) as info:
        model.predict({"obs": np.zeros(4, np.float32)})
    assert "does not fit the observation space" not in str(info.value)


def test_first_offline_call_without_reset_still_gets_episode_buffers():
    model = _td3()
    model.ep_info_buffer = model.ep_success_buffer = None
    model.learn_offline(2, reset_num_timesteps=False)
    assert model.ep_info_buffer is not None and model.ep_info_buffer.maxlen == 100
    assert model.ep_success_buffer is not None and model.num_timesteps == 2


def test_verbose_models_log_to_stdout(capsys):
    from stable_baselines3.common.logger import HumanOutputFormat

    loud = _td3(verbose=1)
    loud.learn_offline(1, log_interval=0)
    assert any(isinstance(f, HumanOutputFormat) for f in loud.logger.output_formats)
    quiet = _td3(verbose=0)
    quiet.learn_offline(1, log_interval=0)
    assert not any(isinstance(f, HumanOutputFormat) for f in quiet.logger.output_formats)


def test_no_sb3_progress_bar_offline_or_in_finetune(monkeypatch):
    import stable_baselines3.common.base_class as base_class

    class NoBar(BaseCallback):
        def __init__(self, *a, **kw) -> None:
            raise AssertionError("SB3's own progress bar was requested")

    monkeypatch.setattr(base_class, "ProgressBarCallback", NoBar)
    _td3().learn_offline(2)
    env = MaskedEnv(episode_length=5)
    TD4BC.load_dataset(masked_env_data(64), env=env, **TINY).finetune(env, total_timesteps=2)


def test_set_num_threads_gets_the_request_the_policy_and_the_batch_size(monkeypatch):
    calls = []
    monkeypatch.setattr(oa, "set_num_threads", lambda *a: calls.append(a))
    model = _td3(batch_size=5)
    model.learn(1, num_threads=3)
    assert calls == [(3, model.policy, 5), (None, model.policy, 5)]
    model.learn_offline(1, num_threads=2)
    assert calls[-1] == (2, model.policy, 5)
    online = TD3BC("MlpPolicy", "Pendulum-v1", learning_starts=1, **TINY)
    online.learn(2, num_threads=4)
    assert calls[-1] == (4, online.policy, 8)


def test_finetune_clears_a_stale_pending_step_and_logs_per_episode(tmp_path):
    env = MaskedEnv(episode_length=5)
    model = TD4BC.load_dataset(masked_env_data(64), env=env, tensorboard_log=str(tmp_path), **TINY)
    model._pending_step = {"stale": True}
    at_start = []

    class Start(BaseCallback):
        def _on_training_start(self) -> None:
            at_start.append(self.model._pending_step)

        def _on_step(self) -> bool:
            return True

    logger = _Records()
    model.set_logger(logger)
    model.finetune(env, total_timesteps=10, callback=Start(), log_interval=1)
    assert at_start == [None]
    assert len(logger.dumps) == 2  # two episodes of 5 steps, a dump after each
    model.finetune(env, total_timesteps=10)
    assert logger.dumps == [5, 10, 20]  # default: every 4 episodes (the 4th ends at step 20)
    fresh = TD4BC.load_dataset(masked_env_data(64), env=env, tensorboard_log=str(tmp_path), **TINY)
    fresh.finetune(env, total_timesteps=2)
    assert (tmp_path / "finetune_0").is_dir()  # SB3's numbering when a run continues (reset_num_timesteps=False)


def _spy_progress_bars(monkeypatch) -> list:
    """Replace the gradient-step progress bar by a spy callback; returns the list of the bars made."""
    made = []

    class Spy(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            made.append(self)

        def _on_step(self) -> bool:
            return True

    for module in (oa, finetuning):  # learn_offline's bar and finetune's
        monkeypatch.setattr(module, "GradientStepProgressBar", Spy)
    return made


def test_finetune_progress_bar_is_the_gradient_step_bar(monkeypatch):
    made = _spy_progress_bars(monkeypatch)
    env = MaskedEnv(episode_length=5)
    model = TD4BC.load_dataset(masked_env_data(64), env=env, **TINY)
    model.finetune(env, total_timesteps=2)
    assert made == []
    model.finetune(env, total_timesteps=2, progress_bar=True)
    assert len(made) == 1 and made[0].n_calls == 2


def test_finetune_keeps_only_the_infos_that_storing_reads():
    class Extra(gym.Wrapper):
        def step(self, action):
            obs, r, term, trunc, info = super().step(action)
            return obs, r, term, trunc, {**info, "is_success": True, "junk": object()}

    env = Extra(MaskedEnv(episode_length=3))
    model = TD4BC.load_dataset(masked_env_data(64), env=env, **TINY)
    kept = []

    class Look(BaseCallback):
        def _on_step(self) -> bool:
            kept.append(self.model._pending_step)
            return True

    model.finetune(env, total_timesteps=3, callback=Look())
    assert set(kept[0]) == {"buffer_actions", "new_obs", "rewards", "dones", "infos", "acting_state"}
    assert set(kept[0]["infos"][0]) == {"is_success", "TimeLimit.truncated"}
    assert set(kept[2]["infos"][0]) == {"is_success", "terminal_observation", "TimeLimit.truncated", "episode"}
    assert kept[2]["dones"].tolist() == [True] and set(kept[0]["acting_state"]) == set(model._acting_state())
    np.testing.assert_array_equal(kept[1]["new_obs"], kept[1]["new_obs"])
    assert finetuning._STORED_INFO_KEYS == ("terminal_observation", "TimeLimit.truncated", "episode", "is_success")


def test_td3bc_finetune_restores_its_action_noise():
    env = gym.make("Pendulum-v1", max_episode_steps=5)
    obs = np.stack([env.observation_space.sample() for _ in range(64)]).astype(np.float32)
    data = dict(observations=obs, actions=np.zeros((64, 1), np.float32), rewards=np.zeros(64, np.float32),
                next_observations=obs, terminals=np.zeros(64, bool))  # fmt: skip
    own = NormalActionNoise(np.zeros(1), 0.05 * np.ones(1))
    model = TD3BC.load_dataset(data, env=env, action_noise=own, **TINY)
    noises = []

    class Look(BaseCallback):
        def _on_step(self) -> bool:
            noises.append(self.model.action_noise)
            return True

    model.finetune(env, total_timesteps=2, callback=Look())
    assert noises[0] is not own and model.action_noise is own


# ---------------------------------------------------------------------------- whole messages
def _message(fn, error=ValueError) -> str:
    with pytest.raises(error) as info:
        fn()
    return str(info.value)


def test_error_messages_in_full():
    from stable_baselines3.common.torch_layers import FlattenExtractor

    assert _message(lambda: TD3BC("MlpPolicy", observation_space=OBS4, **TINY)) == (
        "TD3BC needs an env, a dataset or explicit observation_space and action_space to know its spaces."
    )
    assert _message(lambda: TD3BC("MlpPolicy", observation_space=OBS4, action_space=spaces.Discrete(3), **TINY)) == (
        f"TD3BC supports action spaces {(spaces.Box,)}, got {spaces.Discrete(3)}"
    )
    shifted = spaces.Discrete(3, start=1)
    assert _message(lambda: TD4BC("MlpPolicy", observation_space=OBS4, action_space=shifted, **TINY)) == (
        f"TD4BC needs a Discrete action space that starts at 0, got {shifted} (start=1): shift the actions to 0..n-1 "
        "(e.g. with a gymnasium ActionWrapper and `a - start` in the dataset)."
    )
    kwargs = dict(policy_kwargs=dict(net_arch=[8], features_extractor_class=FlattenExtractor), batch_size=8)
    assert _message(lambda: TD3BC("MlpPolicy", observation_space=OBS4, action_space=BOX2, **kwargs)) == (
        "TD3BC: features extractor FlattenExtractor (policy.actor) is not supported: training bypasses the features "
        "extractor (it runs the MLP heads on states normalised with the dataset statistics), so a custom one would "
        "only act in predict. Leave features_extractor_class at its default (NormalizedFlattenExtractor) and "
        "preprocess observations in the env/dataset instead."
    )
    model = _td3()
    assert _message(lambda: model.attach_dataset(random_continuous_data(8))) == (
        "attach_dataset needs an empty buffer; this model's buffer already holds data."
    )
    assert _message(lambda: _td3(n=64, buffer_size=10)) == (
        "TD3BC: buffer_size=10 is smaller than the dataset (64 transitions from <dict>): 54 rows would be dropped. "
        "Use buffer_size=None (no cap) or >= 64."
    )

    class Sourceless:
        def __len__(self) -> int:
            return 12

    small = TD3BC("MlpPolicy", observation_space=OBS4, action_space=BOX2, buffer_size=10, **TINY)
    assert _message(lambda: small._load_into_buffer(Sourceless())) == (
        "TD3BC: buffer_size=10 is smaller than the dataset (12 transitions from the dataset): 2 rows would be "
        "dropped. Use buffer_size=None (no cap) or >= 12."
    )
    assert _message(lambda: model.predict(np.zeros(5, np.float32))) == (
        f"TD3BC.predict: observation of shape (5,) does not fit the observation space "
        f"{oa.describe_space(model.observation_space)}: expected (4,) or (n_envs, 4)"
    )
    image = TD4BC("MlpPolicy", observation_space=spaces.Box(0, 1, (2, 3)), action_space=spaces.Discrete(2), **TINY)
    assert _message(lambda: image.predict(np.zeros((3, 3), np.float32))).endswith(": expected (2, 3) or (n_envs, 2, 3)")
    empty = TD3BC("MlpPolicy", observation_space=OBS4, action_space=BOX2, **TINY)
    assert _message(lambda: empty.learn(2)) == "TD3BC.learn() needs an env when the model holds no dataset."
    assert _message(lambda: empty.learn_offline(2)) == "TD3BC.learn_offline() needs a model built with a dataset."


def test_finetune_and_space_messages_in_full():
    env = MaskedEnv()
    model = TD4BC.load_dataset(masked_env_data(64), env=env, **TINY)
    assert _message(lambda: model.finetune(env)) == "finetune needs total_timesteps (or resume=True)"
    assert _message(lambda: model.finetune(env, resume=True)) == (
        "finetune(resume=True) needs a model loaded from a checkpoint saved during finetune"
    )
    model._finetune_session = dict(total=10, start=0, end=10, eps=(0.2, 0.02, 1), conservative=True)
    assert _message(lambda: model.finetune(env, total_timesteps=5, resume=True)) == (
        "the interrupted finetune ran total_timesteps=10, got 5"
    )
    model._last_obs = None
    assert _message(lambda: model.finetune(env, resume=True)) == (
        "finetune(resume=True) continues from the saved last observation: load the checkpoint with "
        "force_reset=False and an env restored to the state it had at the checkpoint"
    )
    box = TD3BC.load_dataset(random_continuous_data(64), **TINY)
    wider = gym.make("Pendulum-v1")
    d = oa.describe_space
    assert _message(lambda: box._adopt_env_spaces(wider)) == (
        f"env spaces do not match the model's (env vs model): observations {d(wider.observation_space)} vs "
        f"{d(box.observation_space)}; actions {d(wider.action_space)} vs {d(box.action_space)}"
    )
    bounds = _SpacesEnv(box.observation_space, spaces.Box(-2, 2, (2,)))
    assert _message(lambda: box._adopt_env_spaces(bounds)) == (
        f"env spaces do not match the model's (env vs model): actions {d(bounds.action_space)} vs "
        f"{d(box.action_space)} (same shape, different bounds)"
    )


def test_missing_optimizer_states_warning_in_full():
    model = _td3()
    with pytest.warns(UserWarning) as record:
        model.set_parameters({"policy": model.policy.state_dict()})
    assert str(record[0].message) == (
        "actor.optimizer, critic.optimizer not in the saved parameters (a file saved by an older sb3-offline): "
        "those optimizers start afresh, so training does not continue exactly"
    )
    assert record[0].filename == __file__ or not record[0].filename.endswith("offline_algorithm.py")
    only_actor = {"policy": model.policy.state_dict(), "actor.optimizer": model.actor.optimizer.state_dict()}
    with pytest.warns(UserWarning, match=r"^critic.optimizer not in the saved parameters"):
        model.set_parameters(only_actor)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model.set_parameters({**only_actor, "critic.optimizer": model.critic.optimizer.state_dict()})
        model.set_parameters({"actor.optimizer": model.actor.optimizer.state_dict()}, exact_match=False)


def test_logged_counters_are_kept_out_of_tensorboard():
    model = _td3()
    logger = _Records()
    model.set_logger(logger)
    model._n_updates = 3
    model._record_train_stats()
    assert logger.name_to_excluded["train/n_updates"] == ("tensorboard",)
    model.learn_offline(2, log_interval=2)
    assert logger.dumps == [2]


def test_default_evaluation_settings(monkeypatch):
    made = []

    class Spy(BaseCallback):
        def __init__(self, env, **kw) -> None:
            super().__init__()
            made.append((env, kw))

        def _on_step(self) -> bool:
            return True

    monkeypatch.setattr(oa, "EvalCallback", Spy)
    model = _td3(verbose=0)
    model.learn_offline(1, eval_env="the env")
    assert made == [("the env", dict(n_eval_episodes=10, eval_freq=5000, verbose=0))]


def test_learn_and_learn_offline_default_thread_request(monkeypatch):
    calls = []
    monkeypatch.setattr(oa, "set_num_threads", lambda *a: calls.append(a[0]))
    model = _td3()
    model.learn(1)
    model.learn_offline(1)
    assert calls == ["auto", None, "auto"]


def test_load_passes_its_arguments_to_sb3(monkeypatch, tmp_path):
    model = _td3()
    model.save(tmp_path / "m.zip")
    calls = []
    real = oa.OffPolicyAlgorithm.load.__func__

    def spy(cls, *args, **kwargs):
        calls.append((args, kwargs))
        return real(cls, *args, **kwargs)

    monkeypatch.setattr(oa.OffPolicyAlgorithm, "load", classmethod(spy))
    TD3BC.load(tmp_path / "m.zip")
    assert calls[-1] == ((tmp_path / "m.zip", None, "auto", None, False, True), {})
    TD3BC.load(tmp_path / "m.zip", device="cpu", custom_objects={"gamma": 0.3}, force_reset=False, seed=0)
    assert calls[-1] == ((tmp_path / "m.zip", None, "cpu", {"gamma": 0.3}, False, False), {"seed": 0})


def test_set_parameters_from_a_file_and_exact_match_by_default(tmp_path):
    model = _td3(seed=1)
    other = _td3(seed=2)
    model.save(tmp_path / "m.zip")
    other.set_parameters(str(tmp_path / "m.zip"))
    for a, b in zip(model.policy.parameters(), other.policy.parameters()):
        assert th.equal(a, b)
    optimizers = {"actor.optimizer": model.actor.optimizer.state_dict(),
                  "critic.optimizer": model.critic.optimizer.state_dict()}  # fmt: skip
    with pytest.raises(ValueError):  # no "policy": SB3's exact match refuses it
        other.set_parameters(optimizers)
    other.set_parameters(optimizers, exact_match=False)


def _pendulum_model() -> TD3BC:
    from stable_baselines3.common.vec_env import DummyVecEnv

    env = DummyVecEnv([lambda: gym.make("Pendulum-v1", max_episode_steps=5)])
    obs = np.random.default_rng(0).uniform(-1, 1, (64, 3)).astype(np.float32)
    data = dict(observations=obs, actions=np.zeros((64, 1), np.float32), rewards=np.zeros(64, np.float32),
                next_observations=obs, terminals=np.zeros(64, bool))  # fmt: skip
    model = TD3BC.load_dataset(data, env=env, **TINY)
    model._last_obs = model.env.reset()
    model.ep_info_buffer, model.ep_success_buffer = deque(maxlen=100), deque(maxlen=100)  # as SB3's learn sets them
    model.set_logger(_Records())
    return model


class _RecordingNoise:
    def __init__(self) -> None:
        self.resets: list[dict] = []

    def __call__(self) -> np.ndarray:
        return np.zeros(1, np.float32)

    def reset(self, **kwargs) -> None:
        self.resets.append(kwargs)


def test_complete_pending_step_does_what_the_interrupted_step_would_have_done():
    model = _pendulum_model()
    model._total_timesteps, model.num_timesteps, model._n_updates = 10, 5, 0
    model.action_noise = _RecordingNoise()
    new_obs = np.full((1, 3), 0.5, np.float32)
    info = {"episode": {"r": 3.0, "l": 5, "t": 0.1}, "terminal_observation": new_obs[0], "TimeLimit.truncated": True}
    model._pending_step = dict(buffer_actions=np.array([[0.25]], np.float32), new_obs=new_obs,
                               rewards=np.array([2.0], np.float32), dones=np.array([True]), infos=[info],
                               acting_state={})  # fmt: skip
    model._complete_pending_step()
    assert model._pending_step is None
    buffer = model.replay_buffer.fields()
    assert model.replay_buffer.size == 65 and buffer["rewards"][64] == 2.0 and buffer["actions"][64, 0] == 0.25
    assert buffer["dones"][64] == 0.0  # a time-out: stored as not done
    assert [e["r"] for e in model.ep_info_buffer] == [3.0] and model._episode_num == 1
    assert model.action_noise.resets == [{}]  # one env: reset without indices
    assert model._n_updates == 1 and model._current_progress_remaining == pytest.approx(0.5)
    np.testing.assert_array_equal(model._last_obs, new_obs)
    model._complete_pending_step()  # nothing pending: nothing happens
    assert model.replay_buffer.size == 65 and model._n_updates == 1


def test_complete_pending_step_resets_the_noise_of_the_finished_env_only(monkeypatch):
    model = _pendulum_model()  # TD3BC takes one env: two envs' step stored through a stand-in
    stored = []
    monkeypatch.setattr(model, "_store_transition", lambda buffer, actions, obs, rewards, dones, infos: stored.append(
        (buffer, actions, obs, rewards, dones, infos)))  # fmt: skip
    model._total_timesteps, model.num_timesteps = 10, 4
    model.learning_starts, model.gradient_steps = 4, 3  # no update yet at step 4
    model.action_noise = _RecordingNoise()
    new_obs = np.zeros((2, 3), np.float32)
    infos = [{}, {"terminal_observation": new_obs[1], "TimeLimit.truncated": False}]
    model._pending_step = dict(buffer_actions=np.zeros((2, 1), np.float32), new_obs=new_obs,
                               rewards=np.zeros(2, np.float32), dones=np.array([False, True]), infos=infos)  # fmt: skip
    model._complete_pending_step()  # an older checkpoint: the acting state was kept in the step itself
    assert model.action_noise.resets == [{"indices": [1]}] and model._episode_num == 1
    assert model._n_updates == 0 and len(stored) == 1
    buffer, actions, obs, rewards, dones, infos = stored[0]
    assert buffer is model.replay_buffer and obs is new_obs and dones.tolist() == [False, True] and infos is not None
    model.num_timesteps = 5
    model._pending_step = dict(buffer_actions=np.zeros((2, 1), np.float32), new_obs=new_obs,
                               rewards=np.zeros(2, np.float32), dones=np.zeros(2, bool), infos=[{}, {}])  # fmt: skip
    model._complete_pending_step()
    assert model._n_updates == 3  # past learning_starts: gradient_steps updates


def test_finetune_on_a_new_env_starts_from_its_reset():
    class Marked(MaskedEnv):
        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            self._obs = np.array([4.0, 4.0], np.float32)
            return self._obs.copy(), {}

    first = MaskedEnv(episode_length=50)
    model = TD4BC.load_dataset(masked_env_data(64), env=first, **TINY)
    model.finetune(first, total_timesteps=3)
    model.finetune(Marked(episode_length=50), total_timesteps=1)
    np.testing.assert_array_equal(model.replay_buffer.fields()["observations"][67].numpy(), [4.0, 4.0])


def test_an_env_with_an_unsupported_action_space_is_refused_by_sb3s_check():
    with pytest.raises(AssertionError, match=r"only supports .*Box.* as action spaces but Discrete\(2\)"):
        TD3BC("MlpPolicy", "CartPole-v1", **TINY)


def test_predict_passes_state_and_deterministic_to_sb3():
    model = _td4(n=64)
    obs = np.zeros((200, 4), np.float32)
    _, state = model.predict(obs[:1], state=("kept",))
    assert state == ("kept",)  # a non-recurrent policy hands the state back
    th.manual_seed(0)
    sampled = model.predict(obs)[0]  # by default: sampled from the policy
    assert len(set(sampled.tolist())) > 1
    greedy = model.predict(obs, deterministic=True)[0]
    assert len(set(greedy.tolist())) == 1
    greedy_again = model.predict(obs, None, None, True)[0]
    np.testing.assert_array_equal(greedy_again, greedy)


def test_completing_a_pending_step_sets_the_acting_state_and_counts_success(monkeypatch):
    model = _pendulum_model()
    model._total_timesteps, model.num_timesteps, model._episode_num = 10, 5, 3
    seen = []
    monkeypatch.setattr(model, "_set_acting_state", lambda state: seen.append(state))
    new_obs = np.zeros((1, 3), np.float32)
    info = {"terminal_observation": new_obs[0], "TimeLimit.truncated": False, "is_success": True}
    step = dict(buffer_actions=np.zeros((1, 1), np.float32), new_obs=new_obs, rewards=np.zeros(1, np.float32),
                dones=np.array([True]), infos=[info], acting_state={"saved": 1})  # fmt: skip
    model._pending_step = dict(step)
    model._complete_pending_step()
    assert seen == [{"saved": 1}] and model._episode_num == 4 and list(model.ep_success_buffer) == [True]
    old = {k: v for k, v in step.items() if k != "acting_state"}  # an older checkpoint: the state in the step
    model._pending_step = dict(old)
    model._complete_pending_step()
    assert seen[-1] == old and model._episode_num == 5


def test_validation_td_error_checks_the_data_against_the_model_spaces():
    model = _td4()
    bad_action = random_discrete_data(16)
    bad_action["actions"][3] = 3  # the model has 3 actions
    with pytest.raises(DatasetError):
        model.validation_td_error(bad_action)
    bad_obs = random_discrete_data(16, obs_dim=5)
    with pytest.raises(DatasetError):
        model.validation_td_error(bad_obs)


def test_validation_td_error_uses_masks_the_device_and_one_row(monkeypatch):
    from tests._toy import parity_mask

    data = masked_env_data(40)
    data.pop("action_masks")  # masks from the model's action_mask_fn
    model = TD4BC.load_dataset(data, env=MaskedEnv(), action_mask_fn=parity_mask, target_policy="expectation", **TINY)
    seen = []
    real = oa.TensorReplayBuffer.from_dataset.__func__

    def spy(cls, *args, **kwargs):
        seen.append(kwargs)
        return real(cls, *args, **kwargs)

    monkeypatch.setattr(oa.TensorReplayBuffer, "from_dataset", classmethod(spy))
    got = model.validation_td_error(data)
    assert seen[-1]["device"] == model.device and seen[-1]["action_mask_fn"] is not None
    buffer = real(oa.TensorReplayBuffer, offline_data.as_dataset(data, observation_space=model.observation_space,
                  action_space=model.action_space), model.observation_space, model.action_space,
                  action_mask_fn=model._dataset_mask_fn())  # fmt: skip
    f = buffer.fields()
    assert "next_action_masks" in f and not f["next_action_masks"].all()
    with th.no_grad():
        y = model._target_q(model._normalize(f["next_observations"]), f["rewards"], f["dones"],
                            f["next_action_masks"])  # fmt: skip
        expected = float(((model._q1(model._normalize(f["observations"]), f["actions"]) - y) ** 2).mean())
    assert got == pytest.approx(expected, rel=1e-5)
    one = {k: (v[:1] if isinstance(v, np.ndarray) else v) for k, v in data.items()}
    single = model.validation_td_error(one)
    f1 = {k: v[:1] for k, v in f.items()}
    with th.no_grad():
        y1 = model._target_q(model._normalize(f1["next_observations"]), f1["rewards"], f1["dones"],
                             f1["next_action_masks"])  # fmt: skip
        e1 = float(((model._q1(model._normalize(f1["observations"]), f1["actions"]) - y1) ** 2).sum())
    assert single == pytest.approx(e1, rel=1e-5)


def test_load_replay_buffer_maps_to_the_model_device_and_refuses_code(monkeypatch, tmp_path):
    import pickle

    model = _td4()
    model.save_replay_buffer(tmp_path / "rb.pkl")
    calls = []
    real_load = th.load
    monkeypatch.setattr(oa.th, "load", lambda *a, **kw: calls.append(kw) or real_load(*a, **kw))
    model.load_replay_buffer(tmp_path / "rb.pkl")
    assert calls == [dict(map_location=model.device, weights_only=True)]
    (tmp_path / "code.pkl").write_bytes(pickle.dumps({"format": "x", "path": pathlib.PurePosixPath("a")}))
    message = _message(lambda: model.load_replay_buffer(tmp_path / "code.pkl"))
    assert message.startswith(f"{tmp_path / 'code.pkl'} is not a replay buffer saved by TD4BC.save_replay_buffer: ")


def test_env_action_space_of_another_dtype_with_the_same_bounds_is_adopted():
    model = TD3BC.load_dataset(random_continuous_data(32), action_space=spaces.Box(-1, 1, (2,), np.float32), **TINY)
    env = _SpacesEnv(spaces.Box(-4, 4, (4,), np.float32), spaces.Box(-1, 1, (2,), np.float64))
    assert env.action_space != model.action_space  # Box equality includes the dtype
    model._adopt_env_spaces(env)
    assert model.action_space == env.action_space and model.observation_space == env.observation_space
    other_high = _SpacesEnv(env.observation_space, spaces.Box(np.array([-1, -1]), np.array([1, 2]), dtype=np.float64))
    with pytest.raises(ValueError, match="same shape, different bounds"):
        TD3BC.load_dataset(random_continuous_data(32), **TINY)._adopt_env_spaces(other_high)


def test_attach_dataset_checks_the_data_and_refuses_a_buffer_with_one_row():
    model = TD4BC("MlpPolicy", observation_space=OBS4, action_space=spaces.Discrete(3), **TINY)
    bad_action = random_discrete_data(16)
    bad_action["actions"][3] = 3
    with pytest.raises(DatasetError):
        model.attach_dataset(bad_action)
    with pytest.raises(DatasetError):
        model.attach_dataset(random_discrete_data(16, obs_dim=5))
    model.replay_buffer.extend(**{k: v[:1] for k, v in _online_rows().items()})
    with pytest.raises(ValueError, match="attach_dataset needs an empty buffer"):
        model.attach_dataset(random_discrete_data(16))


def test_load_cleans_the_temporaries_of_the_file_it_reads(tmp_path):
    from sb3_offline.common.atomic import TMP_MARKER

    model = _td3()
    model.save(tmp_path / "m.zip")
    zip_orphan = tmp_path / f".m{TMP_MARKER}{2**22 + 1}-deadbeef.zip"
    plain_orphan = tmp_path / f".m{TMP_MARKER}{2**22 + 1}-deadbeef"
    zip_orphan.write_bytes(b"torn")
    plain_orphan.write_bytes(b"torn")
    TD3BC.load(tmp_path / "m")  # reads m.zip: its temporaries go, those of a file named "m" stay
    assert not zip_orphan.exists() and plain_orphan.exists()
    (tmp_path / "m").write_bytes((tmp_path / "m.zip").read_bytes())
    plain_orphan.write_bytes(b"torn")
    TD3BC.load(tmp_path / "m")  # "m" exists now and is read: its temporaries go
    assert not plain_orphan.exists()


def test_a_file_without_resume_state_loads():
    model = _td3()
    stream = io.BytesIO()
    OffPolicyAlgorithm.save(model, stream)  # SB3's own save: no resume state in the file
    stream.seek(0)
    loaded = TD3BC.load(stream)
    assert loaded.gamma == model.gamma


def test_finetune_continues_on_the_models_own_env():
    env = MaskedEnv(episode_length=50)
    model = TD4BC.load_dataset(masked_env_data(64), env=env, **TINY)
    model.finetune(env, total_timesteps=3)
    model.finetune(model.env, total_timesteps=1)  # the model's own env: the episode goes on, no reset
    fields = model.replay_buffer.fields()
    np.testing.assert_array_equal(fields["observations"][67].numpy(), fields["next_observations"][66].numpy())


def test_resume_state_without_a_buffer_generator_leaves_the_buffer_generator_alone():
    model = _td4()
    state = model._get_resume_state()
    model.replay_buffer.generator = th.Generator().manual_seed(9)
    expected = th.Generator().manual_seed(9)
    model._set_resume_state(state)  # saved before the buffer had a generator: nothing to restore
    assert th.equal(th.rand(2, generator=model.replay_buffer.generator), th.rand(2, generator=expected))


def test_td3bc_predict_hands_the_state_back():
    model = _td3()
    assert model.predict(np.zeros(4, np.float32), state=("kept",))[1] == ("kept",)
    assert model.predict(np.zeros(4, np.float32), ("kept",), None, True)[1] == ("kept",)


def test_learn_offline_adds_no_progress_bar_unless_asked_and_passes_globals(monkeypatch):
    made = _spy_progress_bars(monkeypatch)
    seen = []

    class Globals(BaseCallback):
        def _on_training_start(self) -> None:
            seen.append(self.globals)

        def _on_step(self) -> bool:
            return True

    _td3().learn_offline(1, callback=Globals())
    assert made == [] and isinstance(seen[0], dict) and "OfflineAlgorithm" in seen[0]


def test_model_mask_function_reaches_the_offline_buffer():
    from tests._toy import parity_mask

    data = masked_env_data(40)
    data.pop("action_masks")
    model = TD4BC.load_dataset(data, env=MaskedEnv(), action_mask_fn=parity_mask, **TINY)
    assert model.replay_buffer.masks_used
    np.testing.assert_array_equal(
        model.replay_buffer.fields()["action_masks"].numpy(), parity_mask(data["observations"])
    )


def test_training_end_is_signalled_when_a_callback_stops_training():
    events = []

    class StopAtTwo(BaseCallback):
        def _on_step(self) -> bool:
            return self.num_timesteps < 2

        def _on_training_end(self) -> None:
            events.append(self.num_timesteps)

    model = _td3()
    model.learn_offline(10, callback=StopAtTwo())
    assert events == [2] and model.num_timesteps == 2
