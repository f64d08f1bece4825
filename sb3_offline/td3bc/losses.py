"""TD3-BC's own loss terms (Fujimoto & Gu 2021; thesis §4.3, Algorithm 6), shape-generic as in
:mod:`sb3_offline.common.losses`: actions ``(..., B, d)`` in the scaled space [-1, 1], one run ``(B, d)`` or
K runs ``(K, B, d)``."""

from __future__ import annotations

import torch as th


def smoothed_target_action(next_pi: th.Tensor, normal: th.Tensor, noise_std: float, noise_clip: float) -> th.Tensor:
    """Target policy smoothing: ``a~ = clip(pi'(s') + clip(sigma~ N(0, 1), -c, c), -1, 1)``.

    :param next_pi: the target actor's actions at ``s'``, ``(..., B, d)``
    :param normal: N(0, 1) draws of the same shape
    :param noise_std: ``sigma~`` (TD3's 0.2), in scaled action units
    :param noise_clip: ``c`` (TD3's 0.5)
    """
    noise = (normal * noise_std).clamp(-noise_clip, noise_clip)
    return (next_pi + noise).clamp(-1.0, 1.0)


def mse_bc(pi: th.Tensor, actions: th.Tensor) -> th.Tensor:
    """The BC term ``mean_{b, j} (pi(s)_j - a_j)^2`` per run: ``(..., B, d) -> (...)``."""
    return (pi - actions).square().mean(dim=(-2, -1))
