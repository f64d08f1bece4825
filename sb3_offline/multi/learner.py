"""K independent TD3-BC / TD4-BC learners updated as one graph (see :mod:`sb3_offline.multi.batched`).

:class:`BatchedLearner` takes K ordinary models (built with the same dataset and network shape), stacks
their networks, and runs the single-run update of :meth:`TD3BC.train` / :meth:`TD4BC.train` on all of
them at once. Each learner keeps its own

* initial weights (those of its model, i.e. of its seed),
* mini-batch indices and target-policy noise, drawn from its own ``torch.Generator`` that starts from the
  global RNG state its model left right after construction: exactly the draws the single run with that
  seed would make in ``learn_offline``,
* Adam moments and target networks, ``alpha`` and learning rate.

``write_back`` copies weights, targets, Adam states and counters into the models, which then save, load,
predict and fine-tune like single-run models.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch as th
from torch import nn

from sb3_offline.common.losses import (
    ACTOR_STATS,
    CRITIC_STATS,
    ActorLosses,
    actor_losses,
    critic_loss,
    critic_loss_grad,
    td_target,
)
from sb3_offline.common.masks import apply_mask
from sb3_offline.common.offline_algorithm import OfflineAlgorithm
from sb3_offline.multi.batched import StackedAdam, StackedMLP
from sb3_offline.multi.shared import adam_settings, check_shared, heads, transition_table, update_algorithm
from sb3_offline.td3bc.losses import mse_bc, smoothed_target_action
from sb3_offline.td4bc import TD4BC
from sb3_offline.td4bc import losses as td4bc_losses


class BatchedLearner:
    """The stacked update of K models of one algorithm.

    :param models: K ``TD3BC`` or ``TD4BC`` models with the same dataset, spaces, network shape,
        ``batch_size``, ``policy_delay``, ``gamma``, ``tau`` and ``use_bc``; each one's ``alpha`` and
        ``learning_rate`` are used
    :param generators: one ``torch.Generator`` per model for its mini-batches and noise
    :param compile_train: run the stacked networks through ``torch.compile``
    :param compile_kwargs: arguments for ``torch.compile``
    :param table: :func:`transition_table` of the first model, when the caller shares one between learners
    """

    def __init__(
        self,
        models: Sequence[OfflineAlgorithm],
        generators: Sequence[th.Generator],
        compile_train: bool = False,
        compile_kwargs: dict[str, Any] | None = None,
        table: tuple[th.Tensor, th.Tensor | None] | None = None,
    ) -> None:
        if not models:
            raise ValueError("BatchedLearner needs at least one model")
        if len(generators) != len(models):
            raise ValueError(f"{len(models)} models but {len(generators)} generators")
        check_shared(models)
        first = models[0]
        self.algo = update_algorithm(type(first))
        self.models = list(models)
        self.discrete = self.algo is TD4BC
        self.device = first.device
        self.batch_size, self.policy_delay = int(first.batch_size), int(first.policy_delay)
        self.gamma, self.tau, self.use_bc = float(first.gamma), float(first.tau), bool(first.use_bc)
        if self.discrete:
            self.target_policy = first.target_policy
        else:
            self.target_policy_noise = float(first.target_policy_noise)
            self.target_noise_clip = float(first.target_noise_clip)
        buffer = first.replay_buffer
        self.n_rows = len(buffer)
        self.masks_used = bool(buffer.masks_used)
        self.obs_mean, self.obs_std = first._obs_mean, first._obs_std
        self.table, self.discrete_actions = transition_table(first) if table is None else table
        fields = buffer.fields()
        # (rows, 2 n) masks of the state and the next state, gathered together (TD4-BC with stored masks only)
        self.mask_table = (
            th.cat([fields["action_masks"], fields["next_action_masks"]], dim=1)
            if self.discrete and self.masks_used
            else None
        )
        obs_dim = int(first._obs_mean.numel())
        act_dim = 0 if self.discrete else int(np.prod(first.action_space.shape))
        #: column slices of :attr:`table`: (s, a) for TD3-BC's critic input, s, s', r, done
        self._cols = {
            "obs": slice(0, obs_dim),
            "obs_act": slice(0, obs_dim + act_dim),
            "act": slice(obs_dim, obs_dim + act_dim),
            "next_obs": slice(obs_dim + act_dim, 2 * obs_dim + act_dim),
            "reward": 2 * obs_dim + act_dim,
            "done": 2 * obs_dim + act_dim + 1,
        }
        self.generators = list(generators)
        #: run index (into ``models``) of every member still training, in member order
        self.active = list(range(len(models)))
        self.n_updates = int(first._n_updates)

        compile_fn = None
        if compile_train:
            kwargs = dict(compile_kwargs or {})

            def compile_fn(fn: Callable) -> Callable:
                return th.compile(fn, **kwargs)

        parts = [heads(m) for m in models]
        self.n_critics = len(parts[0][2])
        self.pi = StackedMLP([p[0] for p in parts], compile_fn=compile_fn)
        self.pi_target = StackedMLP([p[1] for p in parts], requires_grad=False, compile_fn=compile_fn)
        # critic members are critic-major: member c * K + k is critic c of run k
        self.q = StackedMLP([p[2][c] for c in range(self.n_critics) for p in parts], compile_fn=compile_fn)
        self.q_target = StackedMLP(
            [p[3][c] for c in range(self.n_critics) for p in parts], requires_grad=False, compile_fn=compile_fn
        )
        #: differentiate the critics and TD4-BC's actor without autograd: the loss gradients in closed form, then
        #: StackedMLP.backward (ReLU networks; compiled networks keep autograd through their compiled forward)
        self.manual_backward = not compile_train and self.q.relu_only and (self.pi.relu_only or not self.discrete)
        adam = adam_settings(first)
        self.actor_adam = StackedAdam(self.pi.parameters(), **adam)
        self.critic_adam = StackedAdam(self.q.parameters(), **adam)
        self.alpha = th.tensor([float(m.alpha) for m in models], dtype=th.float32, device=self.device)
        self._constant_lr = all(not callable(m.learning_rate) for m in models)
        self._lr = self._learning_rates(1.0)
        self._critic_lr_of: th.Tensor | None = None
        self._critic_lr_cache = self._lr
        self._stat_sums = {
            "critic": th.zeros(len(CRITIC_STATS), len(models), device=self.device),
            "actor": th.zeros(len(ACTOR_STATS), len(models), device=self.device),
        }
        self._stat_counts = {"critic": 0, "actor": 0}

    # ------------------------------------------------------------------ bookkeeping
    @property
    def n_active(self) -> int:
        return len(self.active)

    def _learning_rates(self, progress_remaining: float) -> th.Tensor:
        """Each active run's learning rate (K_active,) from its model's schedule."""
        self._lr_values = [float(self.models[k].lr_schedule(progress_remaining)) for k in self.active]
        return th.tensor(self._lr_values, dtype=th.float32, device=self.device)

    def _targets(self) -> list[th.Tensor]:
        return self.pi_target.parameters() + self.q_target.parameters()

    def _onlines(self) -> list[th.Tensor]:
        return self.pi.parameters() + self.q.parameters()

    def _critic_members(self, members: Sequence[int]) -> list[int]:
        k = self.n_active
        return [c * k + i for c in range(self.n_critics) for i in members]

    def drop(self, runs: Sequence[int]) -> None:
        """Stops training runs ``runs`` (run indices); call :meth:`write_back` for them first."""
        keep = [i for i, k in enumerate(self.active) if k not in set(runs)]
        if len(keep) == self.n_active:
            return
        idx = th.as_tensor(keep, dtype=th.long, device=self.device)
        critic_idx = th.as_tensor(self._critic_members(keep), dtype=th.long, device=self.device)
        for net, adam, members in ((self.pi, self.actor_adam, idx), (self.q, self.critic_adam, critic_idx)):
            net.select(members)
            adam.set_params(net.parameters())
            adam.select(members)
        self.pi_target.select(idx)
        self.q_target.select(critic_idx)
        self.alpha = self.alpha[idx]
        self._stat_sums = {name: s[:, idx] for name, s in self._stat_sums.items()}
        self.generators = [self.generators[i] for i in keep]
        self.active = [self.active[i] for i in keep]
        self._lr = self._lr[idx]
        self._lr_values = [self._lr_values[i] for i in keep]

    # ------------------------------------------------------------------ sampling
    def sample(self) -> tuple[th.Tensor, th.Tensor | None]:
        """Each active run's mini-batch indices (K, B) and target-policy noise (K, B, d) from its generator:
        uniform(0, 1) for TD4-BC's Gumbel sampling (None with ``target_policy="expectation"``), N(0, 1) for
        TD3-BC's smoothing, in the order and shapes of the single-run update."""
        shape = (self.batch_size,)
        kw = {"device": self.device}
        idx = th.stack([th.randint(0, self.n_rows, shape, generator=g, **kw) for g in self.generators])
        if self.discrete:
            if self.target_policy != "sample":
                return idx, None
            n = int(self.models[0].action_space.n)
            noise = th.stack([th.rand((self.batch_size, n), generator=g, **kw) for g in self.generators])
        else:
            dim = int(np.prod(self.models[0].action_space.shape))
            noise = th.stack([th.randn((self.batch_size, dim), generator=g, **kw) for g in self.generators])
        return idx, noise

    def _normalize(self, obs: th.Tensor) -> th.Tensor:
        return (obs - self.obs_mean) / self.obs_std

    # ------------------------------------------------------------------ the update
    def train_step(self, progress_remaining: float = 1.0) -> None:
        """One gradient step of every active run, batches drawn by :meth:`sample`."""
        idx, noise = self.sample()
        self.update(idx, noise, progress_remaining)

    def update(self, idx: th.Tensor, noise: th.Tensor | None, progress_remaining: float = 1.0) -> None:
        """One gradient step of every active run on rows ``idx`` (K, B) with target noise ``noise``.

        :param idx: buffer rows of each run's mini-batch (K_active, B)
        :param noise: see :meth:`sample`
        :param progress_remaining: SB3's progress (1 -> 0) for learning-rate schedules
        """
        if not self._constant_lr:
            self._lr = self._learning_rates(progress_remaining)
        self.n_updates += 1
        cols = self._cols
        flat = idx.reshape(-1)
        rows = self.table.index_select(0, flat).view(*idx.shape, -1)  # (K, B, width): one gather for every field
        obs, next_obs = rows[..., cols["obs"]], rows[..., cols["next_obs"]]
        rewards, dones = rows[..., cols["reward"]], rows[..., cols["done"]]
        actor_step = self.n_updates % self.policy_delay == 0
        if self.discrete:
            actions = self.discrete_actions[idx]
            masks = next_masks = None
            if self.mask_table is not None:
                masks, next_masks = self.mask_table.index_select(0, flat).view(*idx.shape, -1).chunk(2, dim=2)
            critic_stats = self._td4bc_critic(obs, actions, rewards, next_obs, dones, next_masks, noise)
            actor_stats = self._td4bc_actor(obs, actions, masks) if actor_step else None
        else:
            obs_actions = rows[..., cols["obs_act"]]  # (s, a) side by side: the critic's input as stored
            critic_stats = self._td3bc_critic(obs_actions, rewards, next_obs, dones, noise)
            actor_stats = self._td3bc_actor(obs, obs_actions[..., cols["act"]]) if actor_step else None
        self._stat_sums["critic"] += critic_stats
        self._stat_counts["critic"] += 1
        if actor_stats is not None:
            # theta'_i <- tau theta_i + (1 - tau) theta'_i ; phi' <- tau phi + (1 - tau) phi'
            with th.no_grad():
                th._foreach_lerp_(self._targets(), self._onlines(), self.tau)
            self._stat_sums["actor"] += actor_stats
            self._stat_counts["actor"] += 1

    def _critic_lr(self) -> th.Tensor:
        """The learning rate of every critic member (C K,), critic-major like the members."""
        if self._critic_lr_of is not self._lr:
            self._critic_lr_of, self._critic_lr_cache = self._lr, th.cat([self._lr] * self.n_critics)
        return self._critic_lr_cache

    def _critic_step(
        self,
        current_q: th.Tensor,
        target_q: th.Tensor,
        grads_of: Callable[[th.Tensor], list[th.Tensor]] | None = None,
    ) -> th.Tensor:
        """Critic update from ``Q_i(s, a)`` (C, K, B) and ``y`` (K, B); returns the stats (2, K).

        :param grads_of: None: autograd through ``current_q``; else ``grads_of(dL/dQ_i(s, a))`` (C, K, B) returns
            the critics' parameter gradients (:meth:`StackedMLP.backward`)
        """
        loss = critic_loss(current_q, target_q)  # per run (K,)
        if grads_of is None:
            grads = th.autograd.grad(loss.sum(), self.q.parameters())
        else:
            grads = grads_of(critic_loss_grad(current_q.detach(), target_q))
        self.critic_adam.step(grads, self._critic_lr(), self._lr_values * self.n_critics)
        return th.stack([loss.detach(), current_q[0].detach().mean(dim=1)])

    def _actor_step(
        self,
        losses: ActorLosses,
        grads_of: Callable[[th.Tensor], list[th.Tensor]] | None = None,
    ) -> th.Tensor:
        """Actor update from its losses per run (K,); returns the stats (5, K).

        :param grads_of: None: autograd through ``losses.actor_loss``; else ``grads_of(lambda)`` returns the
            actor's parameter gradients
        """
        if grads_of is None:
            grads = th.autograd.grad(losses.actor_loss.sum(), self.pi.parameters())
        else:
            grads = grads_of(losses.lmbda)
        self.actor_adam.step(grads, self._lr, self._lr_values)
        return th.stack(list(losses.stats().values()))

    def _td4bc_critic(
        self,
        obs: th.Tensor,
        actions: th.Tensor,
        rewards: th.Tensor,
        next_obs: th.Tensor,
        dones: th.Tensor,
        next_masks: th.Tensor | None,
        uniform: th.Tensor | None,
    ) -> th.Tensor:
        k, c = self.n_active, self.n_critics
        with th.no_grad():
            next_logits = apply_mask(self.pi_target(next_obs), next_masks)
            next_q = self.q_target(th.cat([next_obs] * c)).view(c, k, self.batch_size, -1).amin(dim=0)
            target_q = td_target(rewards, dones, td4bc_losses.target_value(next_logits, next_q, uniform), self.gamma)
        index = th.cat([actions] * c).unsqueeze(2)  # (C K, B, 1): the logged action of every member's batch
        if not self.manual_backward:
            q_all = self.q(th.cat([obs] * c))  # (C K, B, n)
            return self._critic_step(q_all.gather(2, index).view(c, k, self.batch_size), target_q)
        q_all, saved = self.q.forward_saved(th.cat([obs] * c))

        def grads_of(d_current: th.Tensor) -> list[th.Tensor]:  # dL/dQ(s, .) is dL/dQ(s, a) at a, else 0
            return self.q.backward(saved, th.zeros_like(q_all).scatter_(2, index, d_current.view(c * k, -1, 1)))

        return self._critic_step(q_all.gather(2, index).view(c, k, self.batch_size), target_q, grads_of)

    def _td4bc_actor(self, obs: th.Tensor, actions: th.Tensor, masks: th.Tensor | None) -> th.Tensor:
        k = self.n_active
        if self.manual_backward:
            raw_logits, saved = self.pi.forward_saved(obs)
        else:
            raw_logits = self.pi(obs)
        logits = apply_mask(raw_logits, masks)
        with th.no_grad():
            q1_all = self.q(obs, members=slice(0, k))
        probs, q_pi = td4bc_losses.expected_q(logits, q1_all)  # E_pi Q (K, B)
        losses = actor_losses(q_pi, td4bc_losses.cross_entropy_bc(logits, actions), self.alpha, self.use_bc)
        if not self.manual_backward:
            return self._actor_step(losses)

        def grads_of(lmbda: th.Tensor) -> list[th.Tensor]:
            d_logits = td4bc_losses.actor_logits_grad(probs, q1_all, q_pi.detach(), actions, lmbda, self.use_bc)
            return self.pi.backward(saved, d_logits)

        return self._actor_step(losses, grads_of)

    def _td3bc_critic(
        self,
        obs_actions: th.Tensor,
        rewards: th.Tensor,
        next_obs: th.Tensor,
        dones: th.Tensor,
        normal: th.Tensor,
    ) -> th.Tensor:
        k, c = self.n_active, self.n_critics
        with th.no_grad():
            next_pi = self.pi_target(next_obs)
            next_action = smoothed_target_action(next_pi, normal, self.target_policy_noise, self.target_noise_clip)
            next_sa = th.cat([th.cat([next_obs, next_action], dim=2)] * c)
            next_q = self.q_target(next_sa).view(c, k, self.batch_size).amin(dim=0)
            target_q = td_target(rewards, dones, next_q, self.gamma)
        if not self.manual_backward:
            return self._critic_step(self.q(th.cat([obs_actions] * c)).view(c, k, self.batch_size), target_q)
        q_out, saved = self.q.forward_saved(th.cat([obs_actions] * c))  # (C K, B, 1)

        def grads_of(d_current: th.Tensor) -> list[th.Tensor]:
            return self.q.backward(saved, d_current.view(c * k, -1, 1))

        return self._critic_step(q_out.view(c, k, self.batch_size), target_q, grads_of)

    def _td3bc_actor(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        k = self.n_active
        pi = self.pi(obs)
        q_pi = self.q(th.cat([obs, pi], dim=2), members=slice(0, k)).squeeze(2)  # Q_1(s, pi(s)) (K, B)
        return self._actor_step(actor_losses(q_pi, mse_bc(pi, actions), self.alpha, self.use_bc))

    # ------------------------------------------------------------------ statistics
    def pop_stats(self) -> dict[int, dict[str, float]]:
        """Means since the last call of every statistic, per active run: ``{run: {name: value}}``."""
        out: dict[int, dict[str, float]] = {k: {} for k in self.active}
        for group, names in (("critic", CRITIC_STATS), ("actor", ACTOR_STATS)):
            count = self._stat_counts[group]
            if count:
                means = (self._stat_sums[group] / count).tolist()
                for row, name in zip(means, names):
                    for k, value in zip(self.active, row):
                        out[k][name] = value
            self._stat_sums[group].zero_()
            self._stat_counts[group] = 0
        return out

    # ------------------------------------------------------------------ members -> models
    def write_back(self, runs: Sequence[int] | None = None, num_timesteps: int | None = None) -> None:
        """Copies the state of active runs ``runs`` (default: all active) into their models: weights, target
        networks, Adam states (step counts and moments), ``_n_updates`` and ``num_timesteps``."""
        runs = self.active if runs is None else list(runs)
        k_active = self.n_active
        for k in runs:
            i = self.active.index(k)
            model = self.models[k]
            actor, actor_target, critics, critic_targets = heads(model)
            self.pi.write_member(i, actor)
            self.pi_target.write_member(i, actor_target)
            self._write_adam(self.actor_adam, i, actor, model.actor.optimizer)
            for c, (critic, critic_target) in enumerate(zip(critics, critic_targets)):
                member = c * k_active + i
                self.q.write_member(member, critic)
                self.q_target.write_member(member, critic_target)
                self._write_adam(self.critic_adam, member, critic, model.critic.optimizer)
            lr = float(self._lr[i])
            for optimizer in (model.actor.optimizer, model.critic.optimizer):
                for group in optimizer.param_groups:
                    group["lr"] = lr
            model._n_updates = self.n_updates
            if num_timesteps is not None:
                model.num_timesteps = int(num_timesteps)

    @staticmethod
    def _write_adam(adam: StackedAdam, member: int, module: nn.Sequential, optimizer: th.optim.Optimizer) -> None:
        if adam.n_steps == 0:
            return
        for j, layer in enumerate(StackedMLP.linear_layers(module)):
            for offset, param in enumerate((layer.weight, layer.bias)):
                state = adam.member_state(member, 2 * j + offset, transpose=offset == 0)
                optimizer.state[param] = {name: value.to(param.device) for name, value in state.items()}
                optimizer.state[param]["step"] = state["step"]  # Adam keeps the non-capturable step on the CPU

    # ------------------------------------------------------------------ checkpoints
    def _nets(self) -> dict[str, StackedMLP]:
        return {"pi": self.pi, "pi_target": self.pi_target, "q": self.q, "q_target": self.q_target}

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume the batch exactly (tensors, ints and lists only: ``weights_only`` safe)."""
        return {
            "active": list(self.active),
            "n_updates": self.n_updates,
            "nets": {name: [p.detach().clone() for p in net.parameters()] for name, net in self._nets().items()},
            "adam": {
                name: {"n_steps": a.n_steps, "exp_avgs": list(a.exp_avgs), "exp_avg_sqs": list(a.exp_avg_sqs)}
                for name, a in (("actor", self.actor_adam), ("critic", self.critic_adam))
            },
            "alpha": self.alpha.clone(),
            "generators": [g.get_state() for g in self.generators],
            "stat_sums": {name: s.clone() for name, s in self._stat_sums.items()},
            "stat_counts": dict(self._stat_counts),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restores :meth:`state_dict` (on a learner built from the same K models)."""
        all_runs = list(range(len(self.models)))
        active = [int(k) for k in state["active"]]
        if self.active != all_runs or not set(active) <= set(all_runs):
            raise ValueError("load_state_dict needs a fresh learner over the same runs as the checkpoint")
        self.drop([k for k in all_runs if k not in active])
        for name, net in self._nets().items():
            saved = state["nets"][name]
            current = net.parameters()
            if [tuple(t.shape) for t in saved] != [tuple(t.shape) for t in current]:
                raise ValueError(f"checkpoint network {name!r} has shapes that differ from this batch's")
            with th.no_grad():
                for dst, src in zip(current, saved):
                    dst.copy_(src)
        for name, adam in (("actor", self.actor_adam), ("critic", self.critic_adam)):
            saved = state["adam"][name]
            adam.n_steps = int(saved["n_steps"])
            adam.exp_avgs = [t.to(self.device).clone() for t in saved["exp_avgs"]]
            adam.exp_avg_sqs = [t.to(self.device).clone() for t in saved["exp_avg_sqs"]]
        self.alpha = state["alpha"].to(self.device)
        for generator, g_state in zip(self.generators, state["generators"]):
            generator.set_state(g_state)
        self.n_updates = int(state["n_updates"])
        self._stat_sums = {name: s.to(self.device).clone() for name, s in state["stat_sums"].items()}
        self._stat_counts = {name: int(v) for name, v in state["stat_counts"].items()}
        self._lr = self._learning_rates(1.0) if self._constant_lr else self._lr

    # ------------------------------------------------------------------ acting
    def actor_outputs(self, obs: th.Tensor) -> th.Tensor:
        """The active runs' actor outputs on raw observations (K, N, obs_dim): logits (K, N, n) for TD4-BC,
        scaled actions in [-1, 1] (K, N, act_dim) for TD3-BC."""
        with th.no_grad():
            return self.pi(self._normalize(obs.reshape(obs.shape[0], obs.shape[1], -1).float()))
