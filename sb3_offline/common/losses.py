"""The losses TD3-BC and TD4-BC share (thesis Algorithms 6 and 7), written once for one run and for K runs.

Every function is shape-generic: the batch is the last axis of per-sample values, so one run's tensors
(``(B,)``, ``(B, n)``) and K stacked runs' (``(K, B)``, ``(K, B, n)``) go through the same arithmetic, and
``train()`` and :class:`~sb3_offline.multi.learner.BatchedLearner` cannot drift apart. Critics come as a
leading axis ``C`` (``(C, B)`` or ``(C, K, B)``). A reduction "per run" is over the batch axis only: a scalar
for one run, ``(K,)`` for K runs.
"""

from __future__ import annotations

from typing import NamedTuple

import torch as th

#: the floor of ``mean |Q|`` in ``lambda = alpha / mean |Q|``: keeps lambda finite when Q is ~0 (a fresh critic
#: on zero rewards); far below any |Q| of a trained critic, so it never changes a real update
LAMBDA_EPS = 1e-8


def td_target(rewards: th.Tensor, dones: th.Tensor, next_v: th.Tensor, gamma: float) -> th.Tensor:
    """``y = r + gamma (1 - done) V'(s')``, elementwise, shape of ``rewards`` (``(B,)`` or ``(K, B)``)."""
    return rewards + (1.0 - dones) * gamma * next_v


def critic_loss(current_q: th.Tensor, target_q: th.Tensor) -> th.Tensor:
    """``sum_i mean_b (Q_i(s, a) - y)^2`` per run.

    :param current_q: ``Q_i(s, a)`` of every critic, ``(C, B)`` or ``(C, K, B)``
    :param target_q: ``y`` (detached), ``(B,)`` or ``(K, B)``
    :return: a scalar or ``(K,)``
    """
    return (current_q - target_q.unsqueeze(0)).square().mean(dim=-1).sum(dim=0)


def critic_loss_grad(current_q: th.Tensor, target_q: th.Tensor) -> th.Tensor:
    """``d critic_loss / d Q_i(s, a) = 2 (Q_i(s, a) - y) / B``, the shape of ``current_q``: the closed form the
    batched learner feeds to :meth:`~sb3_offline.multi.batched.StackedMLP.backward` instead of autograd."""
    return (current_q - target_q.unsqueeze(0)).mul_(2.0 / current_q.shape[-1])


def bc_lambda(q_pi: th.Tensor, alpha: float | th.Tensor, use_bc: bool) -> th.Tensor:
    """``lambda = alpha / mean_b |Q(s, pi(s))|`` per run, detached; without BC (naive fine-tuning)
    ``1 / mean_b |Q|``.

    :param q_pi: ``Q_1(s, pi(s))`` (TD3-BC) or ``E_pi Q_1(s, .)`` (TD4-BC), ``(B,)`` or ``(K, B)``
    :param alpha: a float, or one per run ``(K,)``
    """
    scale = alpha if use_bc else 1.0
    return scale / q_pi.abs().mean(dim=-1).detach().clamp_min(LAMBDA_EPS)


#: the training logger's names of a critic step's statistics: ``critic_loss`` and the mean of ``Q_1(s, a)``
CRITIC_STATS = ("critic_loss", "q_mean")

#: the training logger's names of :class:`ActorLosses`' terms, in order (``train/lambda``, ...)
ACTOR_STATS = ("actor_loss", "rl_loss", "bc_loss", "q_pi_mean", "lambda")


class ActorLosses(NamedTuple):
    """One actor update's terms, per run (scalars or ``(K,)``), under the training logger's names."""

    actor_loss: th.Tensor
    rl_loss: th.Tensor
    bc_loss: th.Tensor
    q_pi_mean: th.Tensor
    lmbda: th.Tensor

    def stats(self) -> dict[str, th.Tensor]:
        """The terms detached, keyed as the logger records them (``train/lambda``, ...)."""
        return {("lambda" if name == "lmbda" else name): value.detach() for name, value in self._asdict().items()}


def actor_losses(q_pi: th.Tensor, bc_loss: th.Tensor, alpha: float | th.Tensor, use_bc: bool) -> ActorLosses:
    """The BC-regularised actor loss of TD3+BC: ``-lambda mean_b Q(s, pi(s)) + BC``, or ``-lambda mean_b Q``
    alone when ``use_bc`` is False (the BC term is still reported).

    :param q_pi: the critic's value of the actor's action(s), ``(B,)`` or ``(K, B)``, differentiable in the actor
    :param bc_loss: the behaviour-cloning term per run, a scalar or ``(K,)``
    """
    lmbda = bc_lambda(q_pi, alpha, use_bc)
    q_mean = q_pi.mean(dim=-1)
    rl_loss = -lmbda * q_mean
    return ActorLosses(rl_loss + bc_loss if use_bc else rl_loss, rl_loss, bc_loss, q_mean, lmbda)
