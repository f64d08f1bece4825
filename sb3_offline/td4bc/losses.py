"""TD4-BC's own loss terms (thesis §4.4, Algorithm 7), shape-generic as in :mod:`sb3_offline.common.losses`:
the action axis is last (``n`` logits or Q-values), the batch axis before it; one run ``(B, n)`` or K runs
``(K, B, n)``. Masked logits arrive already filled by :func:`~sb3_offline.common.masks.apply_mask`."""

from __future__ import annotations

import torch as th
import torch.nn.functional as F

#: floor of the uniform draws in the Gumbel-max trick, so that ``-log(-log(u))`` stays finite at u = 0
GUMBEL_EPS = 1e-20


def target_value(next_logits: th.Tensor, next_q: th.Tensor, uniform: th.Tensor | None) -> th.Tensor:
    """``V'(s')`` of the target actor under the min of the target critics.

    :param next_logits: the target actor's masked logits at ``s'``, ``(..., B, n)``
    :param next_q: ``min_i Q'_i(s', .)``, ``(..., B, n)``
    :param uniform: U(0, 1) draws of the shape of ``next_logits``: ``V' = min_i Q'_i(s', a~)`` with
        ``a~ ~ softmax(logits)`` sampled by the Gumbel-max trick (``argmax(logits + Gumbel)`` is an exact
        categorical sample, cheaper than ``multinomial`` for a batch; ``target_policy="sample"``, the thesis);
        None: the expectation ``sum_a pi'(a|s') min_i Q'_i(s', a)`` (``target_policy="expectation"``)
    :return: ``(..., B)``
    """
    if uniform is None:
        return (th.softmax(next_logits, dim=-1) * next_q).sum(dim=-1)
    gumbel = -th.log(-th.log(uniform.clamp_min(GUMBEL_EPS)))
    next_action = (next_logits + gumbel).argmax(dim=-1, keepdim=True)
    return next_q.gather(-1, next_action).squeeze(-1)


def expected_q(logits: th.Tensor, q_all: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """``pi = softmax(logits)`` and ``E_pi Q = sum_a pi(a|s) Q_1(s, a)``; ``(..., B, n) -> (..., B, n), (..., B)``.
    ``q_all`` is detached by the caller: the actor's loss does not move the critic."""
    probs = th.softmax(logits, dim=-1)
    return probs, (probs * q_all).sum(dim=-1)


def cross_entropy_bc(logits: th.Tensor, actions: th.Tensor) -> th.Tensor:
    """The BC term ``mean_b CE(logits, a)`` on the logged actions per run: ``(..., B, n), (..., B) -> (...)``."""
    n = logits.shape[-1]
    per_sample = F.cross_entropy(logits.reshape(-1, n), actions.reshape(-1), reduction="none")
    return per_sample.view(actions.shape).mean(dim=-1)


def actor_logits_grad(
    probs: th.Tensor, q_all: th.Tensor, q_pi: th.Tensor, actions: th.Tensor, lmbda: th.Tensor, use_bc: bool
) -> th.Tensor:
    """``d actor_loss / d logits`` in closed form, for the batched learner's manual backward:
    ``-lambda / B * pi (Q_1 - E_pi Q)`` (softmax's Jacobian) plus, with BC, ``(pi - onehot(a)) / B``.

    Shapes as :func:`expected_q` with ``lmbda`` one per run (``(...)``). Masked logits get 0, as through
    ``masked_fill``: their ``pi`` is exactly 0 and the logged actions are feasible.
    """
    batch = q_pi.shape[-1]
    d_logits = (q_all - q_pi.unsqueeze(-1)).mul_(probs).mul_((-lmbda / batch)[..., None, None])
    if use_bc:
        minus = th.full_like(q_pi, -1.0 / batch).unsqueeze(-1)
        d_logits.add_(probs, alpha=1.0 / batch).scatter_add_(-1, actions.unsqueeze(-1), minus)
    return d_logits
