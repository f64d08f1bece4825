"""Pickle-free export of a trained policy to TorchScript or ONNX (``model.export(path, format=...)``).

A model zip is a pickle, and loading it runs code. The exported file holds only the deterministic policy
as a computation graph, with the observation normalisation inside it, and is loaded without this package:

    torch.jit.load("policy.pt")(obs)                                  # TorchScript
    onnxruntime.InferenceSession("policy.onnx").run(None, {"observation": obs})   # ONNX

Inputs and outputs (B = batch size, any value):

* ``observation``: float32 (B, *obs_shape), raw (not normalised) as the env gives it;
* TD4BC also takes ``action_mask``: bool (B, n_actions), False for infeasible actions (TorchScript:
  optional; ONNX: required, all-True when every action is allowed). An ``action_mask_fn`` is Python code and
  is not exported: compute its mask and pass it;
* output ``action``: TD4BC int64 (B,), the greedy feasible action; TD3BC float32 (B, *act_shape) in the env's
  action bounds (the actor's [-1, 1] output unscaled as ``predict`` does).

These are ``predict(obs, deterministic=True)`` (with ``action_masks=mask`` for TD4BC).
"""

from __future__ import annotations

import copy
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from torch import nn

from sb3_offline.common.atomic import atomic_write, clean_orphaned_temporaries
from sb3_offline.common.policies import MASKED_LOGIT

FORMATS: dict[str, str] = {"torchscript": "pt", "onnx": "onnx"}  # format -> suffix added to a bare path
#: ONNX operator set of the exported graphs (supported by onnxruntime >= 1.16)
ONNX_OPSET = 18


class _Normalize(nn.Module):
    """Raw observations (B, *obs_shape) -> ``(s - mean) / std`` (B, obs_dim) in float32."""

    def __init__(self, mean: np.ndarray, std: np.ndarray) -> None:
        super().__init__()
        self.register_buffer("mean", th.as_tensor(mean, dtype=th.float32).reshape(-1))
        self.register_buffer("std", th.as_tensor(std, dtype=th.float32).reshape(-1))

    def forward(self, observation: th.Tensor) -> th.Tensor:
        return (observation.reshape(observation.shape[0], -1).to(th.float32) - self.mean) / self.std


class ContinuousPolicy(nn.Module):
    """TD3BC's deterministic actor: normalise, ``mu`` (tanh, [-1, 1]), unscale to ``[low, high]``."""

    def __init__(self, normalize: _Normalize, mu: nn.Module, low: np.ndarray, high: np.ndarray) -> None:
        super().__init__()
        self.normalize, self.mu = normalize, mu
        self.register_buffer("low", th.as_tensor(low, dtype=th.float32))
        self.register_buffer("high", th.as_tensor(high, dtype=th.float32))

    def forward(self, observation: th.Tensor) -> th.Tensor:
        scaled = self.mu(self.normalize(observation)).reshape((observation.shape[0],) + self.low.shape)
        return self.low + 0.5 * (scaled + 1.0) * (self.high - self.low)  # SB3's unscale_action


class DiscretePolicy(nn.Module):
    """TD4BC's greedy actor: normalise, logits, infeasible actions masked, argmax -> int64 (B,)."""

    def __init__(self, normalize: _Normalize, logits_net: nn.Module) -> None:
        super().__init__()
        self.normalize, self.logits_net = normalize, logits_net
        self.masked_logit = MASKED_LOGIT

    def forward(self, observation: th.Tensor, action_mask: th.Tensor | None = None) -> th.Tensor:
        logits = self.logits_net(self.normalize(observation))
        if action_mask is not None:
            logits = logits.masked_fill(~action_mask.to(th.bool), self.masked_logit)
        return logits.argmax(dim=1)


class _MaskedDiscretePolicy(nn.Module):
    """:class:`DiscretePolicy` with a required mask input (ONNX graphs have fixed inputs)."""

    def __init__(self, policy: DiscretePolicy) -> None:
        super().__init__()
        self.policy = policy

    def forward(self, observation: th.Tensor, action_mask: th.Tensor) -> th.Tensor:
        return self.policy(observation, action_mask)


def policy_module(model: Any) -> nn.Module:
    """A CPU copy of ``model``'s deterministic policy as a plain ``torch.nn.Module`` (see the module doc)."""
    if not isinstance(model.observation_space, spaces.Box):
        raise ValueError(f"export supports Box observation spaces, got {model.observation_space}")
    mean, std = model.observation_normalization
    normalize = _Normalize(mean, std)
    if isinstance(model.action_space, spaces.Discrete):
        module: nn.Module = DiscretePolicy(normalize, copy.deepcopy(model.actor.logits_net).cpu())
    elif isinstance(model.action_space, spaces.Box):
        mu = copy.deepcopy(model.actor.mu).cpu()
        module = ContinuousPolicy(normalize, mu, model.action_space.low, model.action_space.high)
    else:
        raise ValueError(f"export supports Discrete and Box action spaces, got {model.action_space}")
    return module.eval().requires_grad_(False)


def export_policy(model: Any, path: str | os.PathLike[str], format: str = "torchscript") -> Path:
    """Writes ``model``'s deterministic policy to ``path`` (crash-safe: temporary file and rename).

    :param model: a TD3BC or TD4BC model
    :param path: output file; ``.pt`` (TorchScript) or ``.onnx`` is appended when it has no suffix
    :param format: ``"torchscript"`` or ``"onnx"`` (needs the ``onnx`` and ``onnxscript`` packages)
    :return: the written path
    """
    if format not in FORMATS:
        raise ValueError(f"format must be one of {tuple(FORMATS)}, got {format!r}")
    target = Path(path)
    if not target.suffix:
        target = Path(f"{target}.{FORMATS[format]}")
    module = policy_module(model)
    discrete = isinstance(module, DiscretePolicy)
    if getattr(model, "action_mask_fn", None) is not None:
        warnings.warn(
            "the exported policy does not apply the model's action_mask_fn (Python code): compute its masks and "
            "pass them as the graph's action_mask input",
            stacklevel=3,
        )
    example_obs = th.as_tensor(np.stack([model.observation_space.sample()] * 2), dtype=th.float32)
    clean_orphaned_temporaries(target)
    with atomic_write(target) as tmp:
        if format == "torchscript":
            th.jit.save(th.jit.script(module), str(tmp))
        else:
            _export_onnx(module, example_obs, int(model.action_space.n) if discrete else None, tmp)
    return target


def _export_onnx(module: nn.Module, example_obs: th.Tensor, n_actions: int | None, tmp: Path) -> None:
    try:
        import onnx  # noqa: F401 - needed by torch.onnx.export
    except ImportError as error:  # pragma: no cover - optional dependency
        raise ImportError("ONNX export needs `pip install sb3-offline[export]` (onnx, onnxscript)") from error
    batch = th.export.Dim("batch", min=1)
    if n_actions is None:
        args: tuple[th.Tensor, ...] = (example_obs,)
        names, shapes = ["observation"], {"observation": {0: batch}}
    else:
        module = _MaskedDiscretePolicy(module)  # type: ignore[arg-type]
        args = (example_obs, th.ones((len(example_obs), n_actions), dtype=th.bool))
        names, shapes = ["observation", "action_mask"], {"observation": {0: batch}, "action_mask": {0: batch}}
    program = th.onnx.export(
        module,
        args,
        input_names=names,
        output_names=["action"],
        dynamic_shapes=shapes,
        opset_version=ONNX_OPSET,
        dynamo=True,
        external_data=False,
        verbose=False,
    )
    program.save(str(tmp))
