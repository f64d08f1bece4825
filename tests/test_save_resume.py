"""Saving and resuming: crash-safe saves, optimizer and RNG states, exact resume offline and in finetune,
finetune checkpoints, replay-buffer save/load, rl-zoo3's ``-i``."""

from __future__ import annotations

import os
import random
import subprocess
import sys
import threading
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_offline import TD3BC, TD4BC
from sb3_offline.common.atomic import TMP_MARKER
from tests._toy import masked_env_data, random_continuous_data, random_discrete_data

TINY = dict(policy_kwargs=dict(net_arch=[32, 32]), batch_size=64)
DATA = {TD4BC: random_discrete_data, TD3BC: random_continuous_data}
ALGOS = [TD3BC, TD4BC]
REPO = Path(__file__).resolve().parents[1]


def _model(algo, seed=0, **kwargs):
    return algo.load_dataset(DATA[algo](), **{**TINY, "seed": seed, **kwargs})


def _state(model) -> dict[str, th.Tensor]:
    """Every tensor the model trains: networks, targets, normalisation and both optimizers' states."""
    out = {f"policy.{k}": v for k, v in model.policy.state_dict().items()}
    for name in ("actor", "critic"):
        opt = getattr(model, name).optimizer.state_dict()
        for i, slot in opt["state"].items():
            for key, value in slot.items():
                out[f"{name}.opt.{i}.{key}"] = th.as_tensor(value)
    return out


def _assert_same_state(a, b, atol=1e-6):
    sa, sb = _state(a), _state(b)
    assert sa.keys() == sb.keys()
    for key in sa:
        np.testing.assert_allclose(sa[key].float().numpy(), sb[key].float().numpy(), atol=atol, rtol=0, err_msg=key)


def _scramble_global_rng() -> None:
    """What another process (or other work in this one) does to the global generators before a resume."""
    th.manual_seed(12345)
    np.random.seed(12345)
    random.seed(12345)


def _temporaries(folder: Path) -> list[Path]:
    return [p for p in folder.iterdir() if TMP_MARKER in p.name]


class _StopAt(BaseCallback):
    """Ends training at ``step`` (stands for the process being killed right after a checkpoint)."""

    def __init__(self, step: int) -> None:
        super().__init__()
        self.step = step

    def _on_step(self) -> bool:
        return self.num_timesteps < self.step


# ---------------------------------------------------------------------------- crash-safe saves
def _torn_write(path, *args, **kwargs):
    """Half a zip on disk, then the process dies (a kill -9 in the middle of a save)."""
    with open(path, "wb") as f:
        f.write(b"PK\x03\x04 half a zip")
        f.flush()
    os._exit(9)


_CRASHING_SAVE = """
import sys
import sb3_offline.common.saving as oa
from sb3_offline import TD4BC
from tests.test_save_resume import _torn_write

model = TD4BC.load(sys.argv[1])
oa.save_to_zip_file = _torn_write
model.save(sys.argv[1])
"""


def _save_in_a_dying_process(model, target: Path) -> int:
    """Runs ``model.save(target)`` in a child process killed half-way through writing; its exit status."""
    if hasattr(os, "fork"):  # fast: no new interpreter
        pid = os.fork()
        if pid == 0:  # pragma: no cover - the child never returns
            import sb3_offline.common.saving as oa

            oa.save_to_zip_file = _torn_write
            model.save(target)
            os._exit(0)
        return os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, "-c", _CRASHING_SAVE, str(target)], env=env, cwd=REPO, check=False
    ).returncode


def test_model_killed_mid_save_keeps_previous_file_and_leaves_no_temporary(tmp_path):
    model = _model(TD4BC).learn_offline(10)
    target = tmp_path / "model.zip"
    model.save(target)
    before = target.read_bytes()
    model.learn_offline(5)
    assert _save_in_a_dying_process(model, target) == 9
    assert target.read_bytes() == before  # the previous model is intact
    assert len(_temporaries(tmp_path)) == 1  # the killed save's torn temporary
    loaded = TD4BC.load(target)  # loads, and removes the dead process's temporary
    assert loaded.num_timesteps == 10
    assert _temporaries(tmp_path) == []


@pytest.mark.skipif(not hasattr(os, "fork"), reason="kills a forked child; the torn-write test above covers others")
def test_sigkill_at_random_moments_of_repeated_saves_never_leaves_an_unloadable_file(tmp_path):
    import signal
    import time
    import zipfile

    model = TD4BC.load_dataset(DATA[TD4BC](), policy_kwargs=dict(net_arch=[128, 128]), seed=0)  # ~300 KB zips
    target = tmp_path / "model.zip"
    model.save(target)
    rng = np.random.default_rng(0)
    for _ in range(5):
        pid = os.fork()
        if pid == 0:  # pragma: no cover - the child saves until it is killed
            while True:
                model.save(target)
        time.sleep(float(rng.uniform(0.02, 0.2)))
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        with zipfile.ZipFile(target) as whole:  # whatever the moment, a whole zip is there
            assert whole.testzip() is None
    assert TD4BC.load(target).num_timesteps == 0
    assert _temporaries(tmp_path) == []  # load removed the killed saves' temporaries


def test_failed_save_leaves_previous_file_and_next_save_cleans_up(tmp_path, monkeypatch):
    import sb3_offline.common.saving as oa

    model = _model(TD3BC).learn_offline(5)
    model.save(tmp_path / "m")  # SB3's rule: .zip appended
    before = (tmp_path / "m.zip").read_bytes()
    # a leftover of a killed save by a process that no longer runs (pid 2**22 + 1 is above Linux's pid_max)
    orphan = tmp_path / f".m{TMP_MARKER}{2**22 + 1}-deadbeef.zip"
    orphan.write_bytes(b"torn")

    def failing_write(path, *args, **kwargs):
        Path(path).write_bytes(b"partial")
        raise KeyboardInterrupt  # interrupted half-way

    monkeypatch.setattr(oa, "save_to_zip_file", failing_write)
    with pytest.raises(KeyboardInterrupt):
        model.save(tmp_path / "m")
    assert (tmp_path / "m.zip").read_bytes() == before
    assert _temporaries(tmp_path) == []  # its own temporary removed, the orphan cleaned before writing
    monkeypatch.undo()
    orphan.write_bytes(b"torn")
    model.save(tmp_path / "m")
    assert _temporaries(tmp_path) == [] and TD3BC.load(tmp_path / "m").num_timesteps == 5


# ---------------------------------------------------------------------------- optimizers, RNG, exact resume
@pytest.mark.parametrize("algo", ALGOS)
def test_both_optimizer_states_are_saved(algo, tmp_path):
    model = _model(algo).learn_offline(30)
    model.save(tmp_path / "m")
    loaded = algo.load(tmp_path / "m")
    for name in ("actor", "critic"):
        state = getattr(loaded, name).optimizer.state_dict()["state"]
        assert state and int(state[0]["step"]) == int(getattr(model, name).optimizer.state_dict()["state"][0]["step"])
    _assert_same_state(model, loaded, atol=0)


def test_file_without_optimizer_states_loads_with_a_warning(tmp_path):
    import zipfile

    model = _model(TD4BC).learn_offline(10)
    model.save(tmp_path / "new.zip")
    with zipfile.ZipFile(tmp_path / "new.zip") as src, zipfile.ZipFile(tmp_path / "old.zip", "w") as dst:
        for item in src.namelist():
            if "optimizer" not in item:  # what files saved before optimizers were saved hold
                dst.writestr(item, src.read(item))
    with pytest.warns(UserWarning, match="actor.optimizer, critic.optimizer"):
        old = TD4BC.load(tmp_path / "old.zip")
    obs = DATA[TD4BC]()["observations"][:20]
    np.testing.assert_array_equal(old.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])


@pytest.mark.parametrize("reset_num_timesteps", [False, True])
@pytest.mark.parametrize("algo", ALGOS)
def test_offline_checkpoint_resumes_exactly(algo, reset_num_timesteps, tmp_path):
    total, cut = 60, 25  # cut not a multiple of policy_delay: the update counter must go on
    full = _model(algo, seed=5).learn_offline(total)
    killed = _model(algo, seed=5)
    killed.learn_offline(total, callback=[CheckpointCallback(save_freq=cut, save_path=str(tmp_path)), _StopAt(cut)])
    assert killed.num_timesteps == cut
    del killed
    _scramble_global_rng()
    resumed = algo.load(tmp_path / f"rl_model_{cut}_steps.zip", dataset=DATA[algo]())
    assert resumed.num_timesteps == resumed._n_updates == cut
    resumed.learn(total - cut, reset_num_timesteps=reset_num_timesteps)
    # SB3's default (True) restarts num_timesteps, never the update counter; a constant learning rate makes
    # the weights the same either way
    assert resumed.num_timesteps == (total - cut if reset_num_timesteps else total)
    assert resumed._n_updates == full._n_updates == total
    _assert_same_state(full, resumed)


def test_training_mode_is_restored_and_a_new_seed_reseeds(tmp_path):
    model = _model(TD4BC, seed=1).learn_offline(10)
    model.policy.set_training_mode(False)
    model.save(tmp_path / "m")
    model.policy.set_training_mode(True)
    assert not TD4BC.load(tmp_path / "m").policy.training
    # the saved generator state is used unless a different seed is asked for
    a = TD4BC.load(tmp_path / "m", dataset=DATA[TD4BC]()).learn_offline(5, reset_num_timesteps=False)
    b = TD4BC.load(tmp_path / "m", dataset=DATA[TD4BC](), seed=1).learn_offline(5, reset_num_timesteps=False)
    c = TD4BC.load(tmp_path / "m", dataset=DATA[TD4BC](), seed=2).learn_offline(5, reset_num_timesteps=False)
    _assert_same_state(a, b, atol=0)
    with pytest.raises(AssertionError):
        _assert_same_state(a, c)


# ---------------------------------------------------------------------------- fine-tuning
class LineEnv(gym.Env):
    """Deterministic: ``x`` moves by the action (x 0.2), reward ``-|x - 1|``, episodes of ``length`` steps,
    reset to ``x = 0``. Its whole state is ``(x, t)`` (``get_state`` / ``set_state``)."""

    def __init__(self, discrete: bool = True, length: int = 12) -> None:
        self.discrete, self.length = discrete, length
        self.observation_space = spaces.Box(-10.0, 10.0, (2,), np.float32)
        self.action_space = spaces.Discrete(3) if discrete else spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.x, self.t = 0.0, 0
        self.lock = threading.Lock()  # unpicklable, as many real envs (sockets, simulators) are
        self.trace = np.zeros(10_000)  # a bulky info entry (a simulator's trace): not a checkpoint's business

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.x, self.t = 0.0, 0
        return self._obs(), {}

    def _obs(self) -> np.ndarray:
        return np.array([self.x, self.t / self.length], dtype=np.float32)

    def step(self, action):
        move = int(action) - 1 if self.discrete else float(np.asarray(action).reshape(-1)[0])
        self.x = float(np.clip(self.x + 0.2 * move, -10.0, 10.0))
        self.t += 1
        return self._obs(), -abs(self.x - 1.0), False, self.t >= self.length, {"trace": self.trace}

    def get_state(self) -> tuple[float, int]:
        return self.x, self.t

    def set_state(self, state: tuple[float, int]) -> None:
        self.x, self.t = state


def _line_data(discrete: bool, n: int = 300, seed: int = 0) -> dict:
    env, rng = LineEnv(discrete), np.random.default_rng(seed)
    obs, _ = env.reset()
    rows: dict[str, list] = {k: [] for k in ("observations", "actions", "rewards", "next_observations", "timeouts")}
    for _ in range(n):
        action = int(rng.integers(3)) if discrete else rng.uniform(-1, 1, 1).astype(np.float32)
        nxt, reward, _, truncated, _ = env.step(action)
        for key, value in zip(rows, (obs, action, reward, nxt, truncated)):
            rows[key].append(value)
        obs = env.reset()[0] if truncated else nxt
    data = {k: np.asarray(v) for k, v in rows.items()}
    data["rewards"] = data["rewards"].astype(np.float32)
    data["terminals"] = np.zeros(n, dtype=bool)
    return data


def _venv(discrete: bool) -> DummyVecEnv:
    return DummyVecEnv([lambda: Monitor(LineEnv(discrete))])


class _CheckpointAndDie(BaseCallback):
    """At ``step``: saves the model, the online rows of its buffer and the env's state, then stops."""

    def __init__(self, step: int, folder: Path) -> None:
        super().__init__()
        self.step, self.folder, self.env_state = step, folder, None

    def _on_step(self) -> bool:
        if self.num_timesteps != self.step:
            return True
        self.model.save(self.folder / "ckpt")
        self.model.save_replay_buffer(self.folder / "online", include_offline=False)
        self.env_state = self.training_env.env_method("get_state")[0]
        return False


def _pretrained(algo, data, seed=3):
    kw = dict(learning_starts=7, policy_delay=2, train_freq=2)
    return algo.load_dataset(data, **TINY, seed=seed, **kw).learn_offline(20)


@pytest.mark.parametrize("cut", [17, 12])  # mid-episode; on an episode's last step (episodes of 12 steps)
@pytest.mark.parametrize("algo", ALGOS)
def test_finetune_checkpoint_resumes_exactly_with_a_restored_env(algo, cut, tmp_path):
    discrete, total = algo is TD4BC, 45
    data = _line_data(discrete)
    kw = dict(eps_start=0.5, eps_end=0.1, eps_decay_steps=30, conservative=False)
    full = _pretrained(algo, data).finetune(_venv(discrete), total, **kw)

    die = _CheckpointAndDie(20 + cut, tmp_path)
    _pretrained(algo, data).finetune(_venv(discrete), total, callback=die, **kw)
    _scramble_global_rng()
    env = _venv(discrete)
    env.reset()
    env.env_method("set_state", die.env_state)  # the caller restores its env
    resumed = algo.load(tmp_path / "ckpt", env=env, dataset=data, force_reset=False)
    resumed.load_replay_buffer(tmp_path / "online")
    resumed.finetune(env, resume=True)

    assert resumed.num_timesteps == full.num_timesteps == 20 + total
    assert resumed._n_updates == full._n_updates and resumed._episode_num == full._episode_num
    for key, values in full.replay_buffer.fields().items():
        np.testing.assert_allclose(resumed.replay_buffer.fields()[key].numpy(), values.numpy(), atol=1e-6, err_msg=key)
    _assert_same_state(full, resumed)
    assert resumed.use_bc and resumed.learning_starts == 7 and resumed._exploration_eps is None


@pytest.mark.parametrize("algo", ALGOS)
def test_finetune_checkpoint_is_a_plain_model(algo, tmp_path):
    discrete = algo is TD4BC
    data = _line_data(discrete, n=5000)  # a buffer much larger than the networks
    model = _pretrained(algo, data)
    checkpoint = CheckpointCallback(save_freq=10, save_path=str(tmp_path / "ckpt"))
    model.finetune(_venv(discrete), 10, conservative=False, callback=checkpoint)  # env holds a lock
    model.save(tmp_path / "plain")
    ckpt, plain = tmp_path / "ckpt" / "rl_model_30_steps.zip", tmp_path / "plain.zip"
    # the same content but the unfinished step (one transition) and the fine-tuning progress (a few numbers)
    assert ckpt.stat().st_size < plain.stat().st_size + 4096, (ckpt.stat().st_size, plain.stat().st_size)
    loaded = algo.load(ckpt)
    assert loaded.use_bc and loaded.learning_starts == 7 and loaded.train_freq.frequency == 2
    assert loaded._exploration_eps is None and loaded.exploration_rate == 0.0
    assert loaded.action_noise is None and loaded.num_timesteps == 30


def test_finetune_resume_needs_a_checkpoint_and_its_last_observation(tmp_path):
    data = _line_data(True)
    model = _pretrained(TD4BC, data)
    with pytest.raises(ValueError, match="checkpoint saved during finetune"):
        model.finetune(_venv(True), resume=True)
    with pytest.raises(ValueError, match="total_timesteps"):
        model.finetune(_venv(True))
    die = _CheckpointAndDie(25, tmp_path)
    model.finetune(_venv(True), 10, callback=die)
    env = _venv(True)
    with pytest.raises(ValueError, match="force_reset=False"):
        TD4BC.load(tmp_path / "ckpt", env=env, dataset=data).finetune(env, resume=True)
    with pytest.raises(ValueError, match="total_timesteps=10"):
        TD4BC.load(tmp_path / "ckpt", env=env, dataset=data, force_reset=False).finetune(env, 11, resume=True)


# ---------------------------------------------------------------------------- replay buffer
def _finetuned_masked(tmp_path) -> TD4BC:
    from tests._toy import MaskedEnv

    env = MaskedEnv()
    model = TD4BC.load_dataset(masked_env_data(200), env=env, buffer_size=260, **TINY, seed=0)
    model.finetune(env, total_timesteps=90)  # 60 online rows over a ring of 60: wrapped once
    return model


def test_replay_buffer_round_trip_samples_identically(tmp_path):
    model = _finetuned_masked(tmp_path)
    buf = model.replay_buffer
    assert (buf.size, buf.n_offline, buf._next_online) == (260, 200, 30) and buf.masks_used
    model.save_replay_buffer(tmp_path / "rb")  # SB3's suffix rule: rb.pkl
    model.save_replay_buffer(tmp_path / "online.pkl", include_offline=False)
    empty = TD4BC(observation_space=buf.observation_space, action_space=buf.action_space, buffer_size=260, **TINY)
    empty.load_replay_buffer(tmp_path / "rb")
    again = TD4BC.load_dataset(masked_env_data(200), buffer_size=260, **TINY)
    again.load_replay_buffer(tmp_path / "online.pkl")
    for other in (empty, again):
        b = other.replay_buffer
        assert (b.size, b.n_offline, b._next_online, b.masks_used) == (260, 200, 30, True)
        for key, values in buf.fields().items():
            assert th.equal(b.fields()[key], values), key
        th.manual_seed(7)
        x = buf.sample(32)
        th.manual_seed(7)
        y = b.sample(32)
        for u, v in zip(x, y):
            assert th.equal(u, v)
    # online rows only: the dataset must be attached, and only once
    with pytest.raises(ValueError, match="attach the same dataset"):
        empty.load_replay_buffer(tmp_path / "online.pkl")
    with pytest.raises(ValueError, match="obs_dim"):
        TD4BC.load_dataset(random_discrete_data(obs_dim=3), **TINY).load_replay_buffer(tmp_path / "rb.pkl")


def test_load_replay_buffer_refuses_pickles(tmp_path):
    import pickle

    (tmp_path / "evil.pkl").write_bytes(pickle.dumps({"format": "not a buffer"}))
    with pytest.raises(ValueError, match="evil.pkl"):
        _model(TD4BC).load_replay_buffer(tmp_path / "evil.pkl")


# ---------------------------------------------------------------------------- rl-zoo3 -i
def test_zoo_trained_agent_resume_keeps_counters_and_replay_buffer(tmp_path):
    from sb3_offline.zoo.__main__ import main
    from sb3_offline.zoo.testing import write_random_dataset, write_tiny_config

    env_id = "LunarLander-v3"
    data = write_random_dataset(tmp_path / "lunar.npz", env_id, n=400, seed=0)
    conf = write_tiny_config(tmp_path / "tiny.yml", env_id, data)
    base = ["train", "--algo", "td4bc", "--env", env_id, "--conf-file", str(conf), "--eval-freq", "-1"]
    base += ["--seed", "0", "--num-threads", "1", "--verbose", "0", "-f", str(tmp_path / "logs")]
    assert main([*base, "-n", "30", "--save-replay-buffer"]) == 0
    first = tmp_path / "logs" / "td4bc" / f"{env_id}_1"
    assert (first / "replay_buffer.pkl").is_file()
    assert main([*base, "-n", "20", "-i", str(first / f"{env_id}.zip")]) == 0
    assert main([*base, "-n", "50"]) == 0  # the same run, uninterrupted
    resumed = TD4BC.load(tmp_path / "logs" / "td4bc" / f"{env_id}_2" / f"{env_id}.zip")
    straight = TD4BC.load(tmp_path / "logs" / "td4bc" / f"{env_id}_3" / f"{env_id}.zip")
    assert resumed.num_timesteps == resumed._n_updates == 50
    _assert_same_state(straight, resumed)


def test_load_docstring_says_a_zip_is_a_pickle():
    for algo in ALGOS:
        doc = algo.load.__doc__
        assert "pickle" in doc and "runs" in doc and "export" in doc
