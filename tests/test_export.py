"""Pickle-free export (TorchScript, ONNX): the exported graph acts as ``predict(deterministic=True)``."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_offline import TD3BC, TD4BC
from sb3_offline.common.atomic import TMP_MARKER
from tests._toy import random_continuous_data, random_discrete_data

TINY = dict(policy_kwargs=dict(net_arch=[32, 32]), batch_size=64, seed=0)
N_OBS = 1000
LOW, HIGH = np.array([0.0, -3.0], np.float32), np.array([5.0, 1.0], np.float32)  # asymmetric bounds


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Both models and their files in both formats (ONNX export costs seconds: once per module)."""
    folder = tmp_path_factory.mktemp("export")
    out = {}
    for name, model in (("td4bc", _td4bc()), ("td3bc", _td3bc())):
        out[name] = model
        for fmt in ("torchscript", "onnx"):
            out[name, fmt] = model.export(folder / name, format=fmt)
    return out


def _td4bc() -> TD4BC:
    data = random_discrete_data(n_actions=5)
    data["observations"] = data["observations"] * np.array([1.0, 10.0, 0.1, 3.0], np.float32) + 4.0
    return TD4BC.load_dataset(data, **TINY).learn_offline(60)


def _td3bc() -> TD3BC:
    data = random_continuous_data()
    data["observations"] = data["observations"] * 5.0 - 2.0
    data["actions"] = LOW + (data["actions"] + 1.0) * 0.5 * (HIGH - LOW)
    return TD3BC.load_dataset(data, action_space=spaces.Box(LOW, HIGH), **TINY).learn_offline(60)


def _observations(model, seed: int = 1) -> np.ndarray:
    mean, std = model.observation_normalization
    rng = np.random.default_rng(seed)
    return (mean + 2.0 * std * rng.normal(size=(N_OBS, len(mean)))).astype(np.float32)


def _masks(n_actions: int, seed: int = 2) -> np.ndarray:
    rng = np.random.default_rng(seed)
    masks = rng.random((N_OBS, n_actions)) < 0.5
    masks[np.arange(N_OBS), rng.integers(0, n_actions, N_OBS)] = True  # at least one feasible action
    return masks


def _onnx_run(path: Path, **inputs: np.ndarray) -> np.ndarray:
    import onnxruntime

    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return session.run(None, inputs)[0]


def test_td4bc_exports_act_as_predict_with_and_without_masks(exported):
    model = exported["td4bc"]
    obs, masks = _observations(model), _masks(5)
    greedy, _ = model.predict(obs, deterministic=True)
    masked, _ = model.predict(obs, deterministic=True, action_masks=masks)
    assert (greedy != masked).any()  # the masks change decisions: the test can see them ignored
    scripted = th.jit.load(str(exported["td4bc", "torchscript"]))
    np.testing.assert_array_equal(scripted(th.as_tensor(obs)).numpy(), greedy)
    np.testing.assert_array_equal(scripted(th.as_tensor(obs), th.as_tensor(masks)).numpy(), masked)
    onnx_file = exported["td4bc", "onnx"]
    assert onnx_file.name == "td4bc.onnx" and exported["td4bc", "torchscript"].name == "td4bc.pt"
    np.testing.assert_array_equal(_onnx_run(onnx_file, observation=obs, action_mask=masks), masked)
    np.testing.assert_array_equal(_onnx_run(onnx_file, observation=obs, action_mask=np.ones_like(masks)), greedy)
    assert _onnx_run(onnx_file, observation=obs[:1], action_mask=masks[:1]).shape == (1,)  # any batch size


def test_td3bc_exports_act_as_predict_in_env_bounds(exported):
    model = exported["td3bc"]
    obs = _observations(model)
    expected, _ = model.predict(obs, deterministic=True)
    assert expected.shape == (N_OBS, 2) and (expected[:, 0] > 1.0).any()  # outside [-1, 1]: really unscaled
    scripted = th.jit.load(str(exported["td3bc", "torchscript"]))
    np.testing.assert_allclose(scripted(th.as_tensor(obs)).numpy(), expected, rtol=1e-6, atol=1e-6)
    onnx_out = _onnx_run(exported["td3bc", "onnx"], observation=obs)
    np.testing.assert_allclose(onnx_out, expected, rtol=1e-5, atol=1e-5)


_PLAIN_LOAD = """
import sys
sys.modules["sb3_offline"] = None  # any import of this package fails
sys.modules["stable_baselines3"] = None
import numpy as np, onnxruntime, torch
obs = np.load(sys.argv[3])
a = torch.jit.load(sys.argv[1])(torch.as_tensor(obs)).numpy()
b = onnxruntime.InferenceSession(sys.argv[2]).run(None, {"observation": obs})[0]
np.save(sys.argv[4], np.stack([a, b]))
"""


def test_exported_files_load_without_this_package(exported, tmp_path):
    model = exported["td3bc"]
    obs = _observations(model)[:20]
    np.save(tmp_path / "obs.npy", obs)
    files = [exported["td3bc", f] for f in ("torchscript", "onnx")]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": ""}
    args = [str(files[0]), str(files[1]), str(tmp_path / "obs.npy"), str(tmp_path / "out.npy")]
    subprocess.run([sys.executable, "-c", _PLAIN_LOAD, *args], env=env, cwd=tmp_path, check=True)
    for actions in np.load(tmp_path / "out.npy"):
        np.testing.assert_allclose(actions, model.predict(obs, deterministic=True)[0], rtol=1e-5, atol=1e-5)


def test_export_is_atomic_and_checks_its_format(exported, tmp_path, monkeypatch):
    model = exported["td4bc"]
    target = model.export(tmp_path / "policy.pt")
    before = target.read_bytes()

    def torn_save(module, path, *args, **kwargs):
        Path(path).write_bytes(b"half a file")
        raise KeyboardInterrupt

    monkeypatch.setattr(th.jit, "save", torn_save)
    with pytest.raises(KeyboardInterrupt):
        model.export(target)
    assert target.read_bytes() == before and not [p for p in tmp_path.iterdir() if TMP_MARKER in p.name]
    monkeypatch.undo()
    with pytest.raises(ValueError, match="format must be one of"):
        model.export(tmp_path / "x", format="pickle")
    model.action_mask_fn = lambda obs: np.ones((len(obs), 5), bool)
    try:
        with pytest.warns(UserWarning, match="action_mask_fn"):
            model.export(tmp_path / "masked.pt")
    finally:
        model.action_mask_fn = None
