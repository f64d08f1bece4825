"""Fitted Q evaluation (Le, Voloshin & Yue 2019): a critic of the fixed policy, fitted on logged transitions.

Each fit trains ``Q`` (an SB3 MLP, 256-256 ReLU by default; discrete: normalised ``s -> Q(s, .)`` (n,),
continuous: ``(s, a) -> Q(s, a)`` with ``a`` in the scaled space [-1, 1]) by Adam on the squared error to
``y = r + gamma (1 - terminal) sum_a' pi(a'|s') Q'(s', a')`` (deterministic policies: ``Q'(s', pi(s'))``), with
``Q'`` a target copy updated every ``target_update_interval`` steps by ``Q' <- tau Q + (1 - tau) Q'`` (Polyak;
``tau=1`` gives a periodic copy). Time-outs bootstrap (only terminals stop the target).

An ensemble of ``n_ensemble`` fits differs in initial weights, mini-batch order and (``bootstrap_episodes``)
the data: each member trains on the dataset's episodes drawn with replacement. The value is the mean over
members and complete-episode starts of ``V(s_0) = sum_a pi(a|s_0) Q(s_0, a)``; the interval, see
:mod:`sb3_offline.ope.result`.

:func:`fit_single` fits the members one after the other with plain ``nn.Sequential`` / ``torch.optim.Adam``;
:func:`fit_stacked` fits the members of K policies in one graph with :mod:`sb3_offline.multi.batched`
(``bmm`` over (M, B, ...) stacks), drawing the same mini-batches, so it equals K single fits (to float rounding).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3.common.torch_layers import create_mlp
from torch import nn

from sb3_offline.multi.batched import StackedAdam, StackedMLP
from sb3_offline.ope.policy import PolicyView, dataset_actions


@dataclass(frozen=True)
class FQEConfig:
    """Settings of the FQE fits.

    :param n_steps: gradient steps per fit
    :param net_arch: hidden layer sizes of the critic
    :param learning_rate: Adam's learning rate
    :param batch_size: transitions per step
    :param tau: Polyak coefficient of the target update (1.0: copy)
    :param target_update_interval: gradient steps between two target updates
    :param n_ensemble: fits per policy (>= 1)
    :param bootstrap_episodes: each member trains on an episode bootstrap resample of the data
    """

    n_steps: int = 10_000
    net_arch: tuple[int, ...] = (256, 256)
    learning_rate: float = 3e-4
    batch_size: int = 256
    tau: float = 0.005
    target_update_interval: int = 1
    n_ensemble: int = 5
    bootstrap_episodes: bool = True

    def __post_init__(self) -> None:
        if self.n_steps < 1 or self.batch_size < 1 or self.n_ensemble < 1 or self.target_update_interval < 1:
            raise ValueError(f"FQE settings must be positive: {self}")
        if not 0.0 < self.tau <= 1.0:
            raise ValueError(f"tau must be in (0, 1], got {self.tau}")

    @classmethod
    def from_kwargs(cls, n_steps: int | None = None, **kwargs: Any) -> FQEConfig:
        """A config from keyword arguments (unknown ones raise a ``TypeError`` naming them)."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(kwargs) - names)
        if unknown:
            raise TypeError(f"unknown FQE settings {unknown}; known: {sorted(names)}")
        if "net_arch" in kwargs:
            kwargs["net_arch"] = tuple(kwargs["net_arch"])
        if n_steps is not None:
            kwargs["n_steps"] = int(n_steps)
        return cls(**kwargs)


@dataclass
class FitData:
    """One policy's view of the data as tensors (N rows).

    ``obs``/``next_obs`` (N, obs_dim) normalised; ``actions`` int64 (N,) or float32 (N, act_dim) scaled;
    ``rewards``, ``not_done`` (N,) float32; ``pi``/``next_pi`` probabilities (N, n) or actions (N, act_dim);
    ``bounds`` (n_ep, 2) of every episode (for the bootstrap pools).
    """

    discrete: bool
    obs: th.Tensor
    next_obs: th.Tensor
    actions: th.Tensor
    rewards: th.Tensor
    not_done: th.Tensor
    pi: th.Tensor
    next_pi: th.Tensor
    bounds: np.ndarray

    @property
    def in_dim(self) -> int:
        return int(self.obs.shape[-1] + (0 if self.discrete else self.actions.shape[-1]))

    @property
    def out_dim(self) -> int:
        return int(self.pi.shape[-1]) if self.discrete else 1


def fit_data(model: Any, data: Any, view: PolicyView) -> FitData:
    """Tensors of ``data`` for ``model``'s critic, normalised with ``view``'s statistics."""
    n = len(data)

    def norm(x: np.ndarray) -> th.Tensor:
        flat = x.reshape(n, -1).astype(np.float32)
        return th.as_tensor((flat - view.obs_mean) / view.obs_std)

    return FitData(
        discrete=view.discrete,
        obs=norm(data.observations),
        next_obs=norm(data.next_observations),
        actions=th.as_tensor(dataset_actions(model, data)),
        rewards=th.as_tensor(data.rewards.astype(np.float32)),
        not_done=th.as_tensor(1.0 - data.terminals.astype(np.float32)),
        pi=th.as_tensor(view.at_obs),
        next_pi=th.as_tensor(view.at_next),
        bounds=data.episode_bounds(),
    )


def q_sa(q: Any, discrete: bool, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
    """``Q(s, a)`` (..., B) for ``obs`` (..., B, d) and actions (..., B) / (..., B, act_dim)."""
    if discrete:
        return th.gather(q(obs), -1, actions.unsqueeze(-1)).squeeze(-1)
    return q(th.cat([obs, actions], dim=-1)).squeeze(-1)


def v_pi(q: Any, discrete: bool, obs: th.Tensor, pi: th.Tensor) -> th.Tensor:
    """``V(s) = sum_a pi(a|s) Q(s, a)`` (discrete) or ``Q(s, pi(s))`` (continuous), shape (..., B)."""
    if discrete:
        return (q(obs) * pi).sum(dim=-1)
    return q(th.cat([obs, pi], dim=-1)).squeeze(-1)


def member_seed(seed: int, member: int) -> int:
    """The seed of ensemble member ``member`` (init, mini-batches, bootstrap pool); the same for every policy."""
    return int(np.random.SeedSequence([int(seed), int(member)]).generate_state(1, dtype=np.uint32)[0])


def member_pool(bounds: np.ndarray, n_rows: int, seed: int, bootstrap: bool) -> th.Tensor:
    """Row indices a member samples from: every row, or the rows of ``len(bounds)`` episodes drawn with replacement."""
    if not bootstrap:
        return th.arange(n_rows)
    rng = np.random.default_rng(seed)
    chosen = bounds[rng.integers(len(bounds), size=len(bounds))]
    return th.as_tensor(np.concatenate([np.arange(a, b) for a, b in chosen]), dtype=th.long)


def make_critic(in_dim: int, out_dim: int, net_arch: Sequence[int], seed: int) -> nn.Sequential:
    """A fresh MLP critic initialised from ``seed`` (the global torch RNG is left as it was)."""
    with th.random.fork_rng(devices=[]):
        th.manual_seed(seed)
        return nn.Sequential(*create_mlp(in_dim, out_dim, list(net_arch)))


def fit_single(fd: FitData, cfg: FQEConfig, gamma: float, seed: int) -> list[nn.Sequential]:
    """The ``cfg.n_ensemble`` critics of one policy, fitted one after the other."""
    n_rows = len(fd.rewards)
    critics = []
    for e in range(cfg.n_ensemble):
        s = member_seed(seed, e)
        q = make_critic(fd.in_dim, fd.out_dim, cfg.net_arch, s)
        q_target = copy.deepcopy(q).requires_grad_(False)
        online, target = list(q.parameters()), list(q_target.parameters())
        optimizer = th.optim.Adam(online, lr=cfg.learning_rate)
        pool = member_pool(fd.bounds, n_rows, s, cfg.bootstrap_episodes)
        generator = th.Generator().manual_seed(s)
        for step in range(cfg.n_steps):
            idx = pool[th.randint(len(pool), (cfg.batch_size,), generator=generator)]
            with th.no_grad():
                y = fd.rewards[idx] + gamma * fd.not_done[idx] * v_pi(
                    q_target, fd.discrete, fd.next_obs[idx], fd.next_pi[idx]
                )
            loss = F.mse_loss(q_sa(q, fd.discrete, fd.obs[idx], fd.actions[idx]), y)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            if (step + 1) % cfg.target_update_interval == 0:
                with th.no_grad():
                    th._foreach_lerp_(target, online, cfg.tau)
        critics.append(q.requires_grad_(False))
    return critics


@dataclass
class StackedCritics:
    """The critics of K policies x E members as one :class:`StackedMLP` (member ``m`` = policy ``m // E``)."""

    q: StackedMLP
    n_policies: int
    n_ensemble: int


def _stack_rows(stacked: th.Tensor, policy_of: th.Tensor, idx: th.Tensor) -> th.Tensor:
    """Rows ``idx`` (M, B) of each member's policy tensor: (K, N, ...) -> (M, B, ...)."""
    return stacked[policy_of[:, None], idx]


def fit_stacked(fds: Sequence[FitData], cfg: FQEConfig, gammas: Sequence[float], seed: int) -> StackedCritics:
    """The critics of K policies (one :class:`FitData` each, same rows), E members each, fitted as one graph.

    Member (k, e) draws exactly the mini-batches, initial weights and pool of member e of ``fit_single`` for
    policy k, so the results agree with K single fits up to float rounding.
    """
    k_count, e_count = len(fds), cfg.n_ensemble
    first = fds[0]
    n_rows = len(first.rewards)
    if any(fd.discrete != first.discrete or fd.in_dim != first.in_dim or len(fd.rewards) != n_rows for fd in fds):
        raise ValueError("evaluate_many needs policies of one action space on the same data")
    seeds = [member_seed(seed, e) for e in range(e_count)]
    nets = [make_critic(first.in_dim, first.out_dim, cfg.net_arch, seeds[e]) for _ in fds for e in range(e_count)]
    q = StackedMLP(nets, requires_grad=True)
    q_target = StackedMLP(nets, requires_grad=False)
    m_count = k_count * e_count
    optimizer = StackedAdam(q.parameters())
    lr = th.full((m_count,), cfg.learning_rate)
    lr_values = [cfg.learning_rate] * m_count
    pools = [member_pool(first.bounds, n_rows, seeds[e], cfg.bootstrap_episodes) for e in range(e_count)]
    generators = [th.Generator().manual_seed(seeds[e]) for _ in fds for e in range(e_count)]
    policy_of = th.arange(m_count) // e_count
    gamma = th.tensor([float(gammas[k]) for k in range(k_count) for _ in range(e_count)])[:, None]
    obs, next_obs = th.stack([fd.obs for fd in fds]), th.stack([fd.next_obs for fd in fds])  # (K, N, d)
    pi_next, actions = th.stack([fd.next_pi for fd in fds]), th.stack([fd.actions for fd in fds])
    for step in range(cfg.n_steps):
        draws = [
            th.randint(len(pools[m % e_count]), (cfg.batch_size,), generator=generators[m]) for m in range(m_count)
        ]
        idx = th.stack([pools[m % e_count][draw] for m, draw in enumerate(draws)])  # (M, B) row indices
        with th.no_grad():
            v_next = v_pi(
                q_target, first.discrete, _stack_rows(next_obs, policy_of, idx), _stack_rows(pi_next, policy_of, idx)
            )
            y = first.rewards[idx] + gamma * first.not_done[idx] * v_next
        pred = q_sa(q, first.discrete, _stack_rows(obs, policy_of, idx), _stack_rows(actions, policy_of, idx))
        loss = ((pred - y) ** 2).mean(dim=1).sum()  # sum of the members' mean losses: each gets its own gradient
        grads = th.autograd.grad(loss, q.parameters())
        optimizer.step(grads, lr, lr_values)
        if (step + 1) % cfg.target_update_interval == 0:
            with th.no_grad():
                th._foreach_lerp_(q_target.parameters(), q.parameters(), cfg.tau)
    for p in q.parameters():
        p.requires_grad_(False)
    return StackedCritics(q, k_count, e_count)


def values_single(critics: Sequence[nn.Sequential], fd: FitData, rows: np.ndarray) -> np.ndarray:
    """``V(s)`` of each member at ``rows``: float64 (E, len(rows))."""
    idx = th.as_tensor(rows, dtype=th.long)
    with th.no_grad():
        return np.stack([v_pi(q, fd.discrete, fd.obs[idx], fd.pi[idx]).double().numpy() for q in critics])


def values_stacked(critics: StackedCritics, fds: Sequence[FitData], rows: np.ndarray) -> np.ndarray:
    """``V(s)`` of every member at ``rows``: float64 (K, E, len(rows))."""
    idx = th.as_tensor(rows, dtype=th.long)
    e_count = critics.n_ensemble
    obs = th.stack([fd.obs[idx] for fd in fds for _ in range(e_count)])
    pi = th.stack([fd.pi[idx] for fd in fds for _ in range(e_count)])
    with th.no_grad():
        out = v_pi(critics.q, fds[0].discrete, obs, pi).double().numpy()
    return out.reshape(critics.n_policies, e_count, len(rows))


def critic_tables(critics: Sequence[nn.Sequential], fd: FitData) -> dict[str, np.ndarray]:
    """Per member, over all N rows: ``q_sa`` = Q(s, a_logged), ``v`` = V(s), ``v_next`` = V(s'); float64 (E, N)."""
    out: dict[str, list[np.ndarray]] = {"q_sa": [], "v": [], "v_next": []}
    with th.no_grad():
        for q in critics:
            out["q_sa"].append(q_sa(q, fd.discrete, fd.obs, fd.actions).double().numpy())
            out["v"].append(v_pi(q, fd.discrete, fd.obs, fd.pi).double().numpy())
            out["v_next"].append(v_pi(q, fd.discrete, fd.next_obs, fd.next_pi).double().numpy())
    return {name: np.stack(arrays) for name, arrays in out.items()}
