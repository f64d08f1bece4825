"""The shared losses: one run and K stacked runs go through the same function; the batched learner's
closed-form gradients equal autograd of those same losses; train_many refuses what it would train wrongly."""

from __future__ import annotations

import pytest
import torch as th

from sb3_offline import TD3BC, TD4BC, train_many
from sb3_offline.common.losses import ACTOR_STATS, LAMBDA_EPS, actor_losses, critic_loss, critic_loss_grad, td_target
from sb3_offline.multi.learner import BatchedLearner
from sb3_offline.multi.shared import generator_from_global
from sb3_offline.td3bc.losses import mse_bc, smoothed_target_action
from sb3_offline.td4bc.losses import actor_logits_grad, cross_entropy_bc, expected_q, target_value
from tests._toy import random_continuous_data, random_discrete_data

K, C, B, N, D = 3, 2, 7, 4, 2
TINY = dict(policy_kwargs=dict(net_arch=[8, 8]), batch_size=16)


def _gen(seed: int = 0) -> th.Generator:
    return th.Generator().manual_seed(seed)


def _logits_and_q(g: th.Generator, masked: bool) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    logits = th.randn(K, B, N, generator=g)
    q_all = 3.0 * th.randn(K, B, N, generator=g) + 1.0
    actions = th.randint(0, N, (K, B), generator=g)
    if masked:  # action N-1 infeasible wherever it was not logged, filled as apply_mask fills it
        mask = th.ones(K, B, N, dtype=th.bool)
        mask[..., N - 1] = actions == N - 1
        logits = logits.masked_fill(~mask, -1e8)
    return logits, q_all, actions


def test_k_runs_equal_k_single_runs_in_every_loss():
    """Each function on (K, ...) tensors equals K calls on one run's tensors: the batch axis is last."""
    g = _gen()
    logits, q_all, actions = _logits_and_q(g, masked=False)
    uniform = th.rand(K, B, N, generator=g)
    current = th.randn(C, K, B, generator=g)
    rewards, dones, next_v = th.randn(K, B, generator=g), (th.rand(K, B, generator=g) < 0.3).float(), th.randn(K, B)
    pi, act, normal = th.rand(K, B, D, generator=g) * 2 - 1, th.rand(K, B, D, generator=g) * 2 - 1, th.randn(K, B, D)
    alpha = th.tensor([1.0, 2.5, 5.0])
    y = td_target(rewards, dones, next_v, 0.9)
    probs, q_pi = expected_q(logits, q_all)
    stacked = {
        "target_value": target_value(logits, q_all, uniform),
        "target_value_expectation": target_value(logits, q_all, None),
        "td_target": y,
        "critic_loss": critic_loss(current, y),
        "critic_loss_grad": critic_loss_grad(current, y),
        "expected_q": q_pi,
        "cross_entropy_bc": cross_entropy_bc(logits, actions),
        "mse_bc": mse_bc(pi, act),
        "smoothed": smoothed_target_action(pi, normal, 0.2, 0.5),
        "actor_loss": actor_losses(q_pi, cross_entropy_bc(logits, actions), alpha, True).actor_loss,
    }
    for k in range(K):
        yk = td_target(rewards[k], dones[k], next_v[k], 0.9)
        _, q_pi_k = expected_q(logits[k], q_all[k])
        single = {
            "target_value": target_value(logits[k], q_all[k], uniform[k]),
            "target_value_expectation": target_value(logits[k], q_all[k], None),
            "td_target": yk,
            "critic_loss": critic_loss(current[:, k], yk),
            "critic_loss_grad": critic_loss_grad(current[:, k], yk),
            "expected_q": q_pi_k,
            "cross_entropy_bc": cross_entropy_bc(logits[k], actions[k]),
            "mse_bc": mse_bc(pi[k], act[k]),
            "smoothed": smoothed_target_action(pi[k], normal[k], 0.2, 0.5),
            "actor_loss": actor_losses(
                q_pi_k, cross_entropy_bc(logits[k], actions[k]), float(alpha[k]), True
            ).actor_loss,
        }
        for name, value in single.items():
            expected = stacked[name][:, k] if name.startswith("critic_loss_grad") else stacked[name][k]
            th.testing.assert_close(value, expected, rtol=1e-6, atol=1e-6, msg=name)


def test_losses_are_the_thesis_formulas():
    """Hand-computed values: y, the critics' summed MSE, lambda = alpha / mean |Q| and its floor, no BC term
    without BC, the clipped smoothing noise and the categorical target's expectation."""
    y = td_target(th.tensor([1.0, 2.0]), th.tensor([0.0, 1.0]), th.tensor([10.0, 10.0]), 0.5)
    assert y.tolist() == [6.0, 2.0]
    current = th.tensor([[7.0, 2.0], [6.0, 4.0]])  # two critics
    assert critic_loss(current, y).item() == pytest.approx((1.0 + 0.0) / 2 + (0.0 + 4.0) / 2)
    q_pi, bc = th.tensor([2.0, -4.0]), th.tensor(0.7)
    with_bc = actor_losses(q_pi, bc, 3.0, True)
    assert with_bc.lmbda.item() == pytest.approx(1.0) and with_bc.actor_loss.item() == pytest.approx(1.0 + 0.7)
    without = actor_losses(q_pi, bc, 3.0, False)
    assert without.lmbda.item() == pytest.approx(1.0 / 3.0) and without.actor_loss.item() == pytest.approx(1.0 / 3.0)
    assert without.bc_loss.item() == pytest.approx(0.7)  # still reported
    assert tuple(with_bc.stats()) == ACTOR_STATS and with_bc.stats()["lambda"] is not with_bc.lmbda  # detached
    pi, logged = th.tensor([[0.5, -1.0], [0.0, 0.25]]), th.tensor([[0.25, -0.5], [0.5, 0.25]])
    assert mse_bc(pi, logged).item() == pytest.approx((0.0625 + 0.25 + 0.25 + 0.0) / 4)
    assert actor_losses(th.zeros(3), bc, 2.0, True).lmbda.item() == pytest.approx(2.0 / LAMBDA_EPS)
    a = smoothed_target_action(th.tensor([[0.9, -0.2]]), th.tensor([[10.0, -10.0]]), 0.2, 0.5)
    assert a.tolist() == [[1.0, pytest.approx(-0.7)]]
    logits, q = th.log(th.tensor([[0.25, 0.75]])), th.tensor([[4.0, 8.0]])
    assert target_value(logits, q, None).item() == pytest.approx(7.0)
    # a Gumbel-max draw: u -> 1 makes its action the argmax whatever the logits
    assert target_value(logits, q, th.tensor([[1.0 - 1e-7, 1e-3]])).item() == 4.0


@pytest.mark.parametrize("one_run", [False, True])
@pytest.mark.parametrize("use_bc", [True, False])
@pytest.mark.parametrize("masked", [False, True])
def test_td4bc_closed_form_actor_gradient_equals_autograd(use_bc, masked, one_run):
    g = _gen(1)
    raw, q_all, actions = _logits_and_q(g, masked)
    alpha = th.tensor([1.0, 2.5, 5.0])
    if one_run:  # (B, n) tensors and a float alpha, as TD4BC.train has them
        raw, q_all, actions, alpha = raw[1], q_all[1], actions[1], 2.5
    logits = raw.clone().requires_grad_(True)
    probs, q_pi = expected_q(logits, q_all)
    losses = actor_losses(q_pi, cross_entropy_bc(logits, actions), alpha, use_bc)
    (expected,) = th.autograd.grad(losses.actor_loss.sum(), logits)
    got = actor_logits_grad(probs.detach(), q_all, q_pi.detach(), actions, losses.lmbda, use_bc)
    th.testing.assert_close(got, expected, rtol=1e-5, atol=1e-7)


def test_critic_closed_form_gradient_equals_autograd():
    g = _gen(2)
    current = th.randn(C, K, B, generator=g, requires_grad=True)
    y = th.randn(K, B, generator=g)
    (expected,) = th.autograd.grad(critic_loss(current, y).sum(), current)
    th.testing.assert_close(critic_loss_grad(current.detach(), y), expected, rtol=1e-6, atol=1e-7)


class _OwnUpdate(TD4BC):
    def train(self, gradient_steps: int, batch_size: int = 256) -> None:  # pragma: no cover - never run
        raise AssertionError("train_many must not be asked to run this")


class _SameUpdate(TD4BC):
    """A subclass that adds nothing to the update (a user's logging hook, say)."""


def test_train_many_refuses_a_subclass_with_its_own_update_and_trains_one_without():
    data = random_discrete_data()
    with pytest.raises(TypeError, match="_OwnUpdate overrides train of TD4BC"):
        train_many(_OwnUpdate, data, [0, 1], 5, **TINY)
    sub = train_many(_SameUpdate, data, [0, 1], 6, **TINY)
    parent = train_many(TD4BC, data, [0, 1], 6, **TINY)
    assert all(type(m) is _SameUpdate for m in sub.models)
    for a, b in zip(sub.models, parent.models):
        for x, y in zip(a.policy.state_dict().values(), b.policy.state_dict().values()):
            assert th.equal(x, y)


def _models(algo, data_fn, changes: dict, data_changes: dict | None = None):
    first = algo.load_dataset(data_fn(), seed=0, **TINY)
    gens = [generator_from_global(first.device)]
    other = algo.load_dataset(data_fn(**(data_changes or {})), seed=1, **{**TINY, **changes})
    gens.append(generator_from_global(other.device))
    return [first, other], gens


@pytest.mark.parametrize(
    "algo, changes, data_changes, message",
    [
        (TD4BC, {"target_policy": "expectation"}, None, "target_policy='expectation'"),
        (TD4BC, {"policy_kwargs": dict(net_arch=[8, 8], n_critics=3)}, None, "n_critics=3"),
        (TD4BC, {"policy_kwargs": dict(net_arch=[8, 8], activation_fn=th.nn.Tanh)}, None, "actor network"),
        (TD4BC, {}, {"seed": 5}, "other data than model 0"),
        (TD4BC, {"normalize_observations": False}, None, "normalisation"),
        (TD3BC, {"target_policy_noise": 0.3}, None, "target_policy_noise=0.3"),
        (TD3BC, {"target_noise_clip": 0.1}, None, "target_noise_clip=0.1"),
        (TD3BC, {"gamma": 0.9}, None, "gamma=0.9"),
    ],
)
def test_a_batch_refuses_models_that_do_not_share_their_update(algo, changes, data_changes, message):
    data_fn = random_discrete_data if algo is TD4BC else random_continuous_data
    models, gens = _models(algo, data_fn, changes, data_changes)
    with pytest.raises((ValueError, TypeError), match=message):
        BatchedLearner(models, gens)


def test_a_batch_accepts_models_on_equal_data_in_separate_buffers():
    models, gens = _models(TD4BC, random_discrete_data, {"alpha": 2.0, "learning_rate": 1e-3})
    assert models[0].replay_buffer is not models[1].replay_buffer
    BatchedLearner(models, gens)  # alpha and the learning rate are per run
