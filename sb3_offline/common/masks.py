"""Action masks of discrete actions: one way to ask an env, one way to apply a user function, one way to
mask logits.

* :func:`env_action_masks` asks an env through sb3-contrib's ``get_action_masks`` (an ``action_masks()``
  method, on a gymnasium env or every sub-env of a ``VecEnv``), so that anything ``MaskablePPO`` can use works.
* :func:`masks_from_fn` applies a user's ``action_mask_fn`` to a batch of raw observations.
* :func:`apply_mask` puts a large negative value on forbidden logits / Q-values.

Masks are bool, ``True`` = allowed, shape ``(n,)`` for one observation or ``(B, n)`` for a batch.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th
from sb3_contrib.common.maskable.utils import get_action_masks, is_masking_supported

from sb3_offline.common.policies import MASKED_LOGIT

__all__ = ["apply_mask", "check_feasible", "env_action_masks", "masks_from_fn"]


def env_action_masks(env: Any) -> np.ndarray | None:
    """The env's current masks (bool; ``(n_envs, n)`` for a ``VecEnv``, ``(n,)`` for a gymnasium env), or None
    when ``env`` is None or has no ``action_masks()`` method.

    :param env: a gymnasium env, an SB3 ``VecEnv`` or None
    """
    if env is None or not is_masking_supported(env):
        return None
    return np.asarray(get_action_masks(env), dtype=bool)


def check_feasible(masks: np.ndarray, what: str = "action_masks") -> None:
    """Raise ``ValueError`` naming the first row of ``masks`` (B, n) that forbids every action.

    :param masks: bool masks (B, n) or (n,)
    :param what: where the masks come from, for the message
    """
    rows = np.asarray(masks, dtype=bool).reshape(-1, np.shape(masks)[-1])
    empty = ~rows.any(axis=1)
    if empty.any():
        raise ValueError(f"{what} forbid every action for observation index {int(np.flatnonzero(empty)[0])}")


def masks_from_fn(fn: Callable[[np.ndarray], Any], observations: np.ndarray, n_actions: int) -> np.ndarray:
    """``fn`` applied to raw observations (N, obs_dim) -> bool masks (N, n_actions). ``fn`` may take the whole
    batch or one observation at a time; a row that forbids every action raises ``ValueError``.

    :param fn: ``fn(observations) -> (N, n)`` or ``fn(observation) -> (n,)``
    :param observations: raw (not normalised) observations (N, obs_dim)
    :param n_actions: the number of discrete actions
    """
    obs = np.asarray(observations)
    masks = np.asarray(fn(obs), dtype=bool)
    if masks.shape != (len(obs), n_actions):  # a function written for one observation
        masks = np.stack([np.asarray(fn(o), dtype=bool).reshape(n_actions) for o in obs])
    if not masks.any(axis=1).all():
        bad = int(np.flatnonzero(~masks.any(axis=1))[0])
        raise ValueError(f"action_mask_fn forbids every action for observation index {bad}: {obs[bad]}")
    return masks


def apply_mask(values: th.Tensor, mask: th.Tensor | None, fill: float = MASKED_LOGIT) -> th.Tensor:
    """``values`` (B, n) with the entries where ``mask`` (B, n) is False replaced by ``fill``.

    :param values: logits or Q-values (B, n)
    :param mask: bool (B, n), True = allowed; None leaves ``values`` as they are
    :param fill: the value of forbidden entries (a large negative number, see ``MASKED_LOGIT``)
    """
    if mask is None:
        return values
    return values.masked_fill(~mask, fill)
