"""TD4-BC: discrete-action TD3+BC (thesis §4.4, Algorithm 7)."""

from __future__ import annotations

import functools
import importlib
from collections.abc import Callable
from types import SimpleNamespace
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule
from stable_baselines3.common.vec_env import VecEnv

from sb3_offline.common.losses import actor_losses, critic_loss, td_target
from sb3_offline.common.masks import apply_mask, check_feasible, env_action_masks, masks_from_fn
from sb3_offline.common.offline_algorithm import OfflineAlgorithm
from sb3_offline.td4bc.losses import cross_entropy_bc, expected_q, target_value
from sb3_offline.td4bc.policies import MlpPolicy, TD4BCPolicy

SelfTD4BC = TypeVar("SelfTD4BC", bound="TD4BC")


def resolve_callable(fn: Callable | str | None) -> Callable | None:
    """A callable, or the object an import path names (``"package.module.name"`` or ``"package.module:name"``)."""
    if fn is None or callable(fn):
        return fn
    if not isinstance(fn, str):
        raise TypeError(f"expected a callable or an import path string, got {type(fn).__name__}")
    module_name, _, attr = fn.partition(":") if ":" in fn else fn.rpartition(".")
    try:
        obj = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError, ValueError) as err:
        raise ValueError(f"cannot import {fn!r}: {err}") from err
    if not callable(obj):
        raise TypeError(f"{fn!r} is not callable")
    return obj


TARGET_POLICIES = ("sample", "expectation")


class TD4BC(OfflineAlgorithm):
    """Discrete TD3+BC (TD4-BC).

    Actor: a categorical policy over logits. Critics: twin ``Q(s, .)`` networks with targets. Per step:

    * critic update with ``y = r + gamma (1 - done) min_i Q'_i(s', a~)``, ``a~ ~ softmax(pi'(s'))``
      (``target_policy="sample"``, the thesis) or ``sum_a pi'(a|s') min_i Q'_i(s', a)``
      (``target_policy="expectation"``);
    * every ``policy_delay`` critic updates: ``E_pi Q = sum_a softmax(pi(s))_a Q_1(s, a)``,
      ``lambda = alpha / mean |E_pi Q|`` (detached), actor loss ``-lambda mean E_pi Q + CE(logits, a)``,
      then Polyak updates of all targets. With ``use_bc=False`` (naive fine-tuning, "TD4 online"),
      ``lambda = 1 / mean |E_pi Q|`` and no cross-entropy.

    Infeasible actions (masks from the dataset's ``action_masks``, from ``env.action_masks()`` online, or
    from ``action_mask_fn(raw_obs)``) get probability 0 in acting, in the target-action distribution and
    in ``E_pi Q``. Masks of ``s'`` for the dataset: its stored ``next_action_masks``, else
    ``action_mask_fn(next_obs)``, else the next row's mask within the same episode (see
    :func:`~sb3_offline.common.dataset_masks.dataset_masks`); masks from ``action_mask_fn`` must allow every
    logged action (checked at load time).

    :param alpha: weight of the RL term against BC (thesis-tuned 5.0, Tables 6.1-6.2)
    :param policy_delay: critic updates per actor/target update (thesis "p-freq", tuned 3)
    :param target_policy: ``"sample"`` or ``"expectation"``, see above
    :param use_bc: keep the BC term (TD4-BC); False gives the unregularised discrete TD3 ("TD4")
    :param action_mask_fn: optional ``raw_obs (obs_dim,) or (B, obs_dim) -> bool mask (n,) or (B, n)``, or
        its import path as a string (``"hvac_gym.action_mask"``, ``"pkg.mod:fn"``), as a YAML file gives it
    :param exploration_initial_eps: epsilon at the start of online ``learn`` without a dataset
    :param exploration_final_eps: final epsilon of online ``learn``
    :param exploration_fraction: fraction of online ``learn`` over which epsilon decays linearly
    Other parameters as in SB3's TD3 / :class:`~sb3_offline.common.offline_algorithm.OfflineAlgorithm`.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy}
    policy: TD4BCPolicy
    uses_action_masks: ClassVar[bool] = True

    def __init__(
        self,
        policy: str | type[TD4BCPolicy] = "MlpPolicy",
        env: GymEnv | str | None = None,
        learning_rate: float | Schedule = 3e-4,
        dataset: Any = None,
        buffer_size: int | None = None,
        learning_starts: int = 0,
        batch_size: int = 256,
        tau: float = 0.005,
        gamma: float = 0.99,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        alpha: float = 5.0,
        policy_delay: int = 3,
        target_policy: str = "sample",
        use_bc: bool = True,
        action_mask_fn: Callable[[np.ndarray], np.ndarray] | str | None = None,
        exploration_initial_eps: float = 1.0,
        exploration_final_eps: float = 0.02,
        exploration_fraction: float = 0.1,
        normalize_observations: bool = True,
        normalization_eps: float = 1e-3,
        evict_offline: bool = False,
        compile_train: bool = False,
        compile_kwargs: dict[str, Any] | None = None,
        observation_space: spaces.Space | None = None,
        action_space: spaces.Space | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        if target_policy not in TARGET_POLICIES:
            raise ValueError(f"target_policy must be one of {TARGET_POLICIES}, got {target_policy!r}")
        if policy_delay < 1:
            raise ValueError(f"policy_delay must be >= 1, got {policy_delay}")
        self.target_policy = target_policy
        self.action_mask_fn = resolve_callable(action_mask_fn)
        self.exploration_initial_eps = exploration_initial_eps
        self.exploration_final_eps = exploration_final_eps
        self.exploration_fraction = exploration_fraction
        self._last_action_masks: np.ndarray | None = None
        self.policy_delay = policy_delay
        self.alpha = alpha
        self.use_bc = use_bc
        super().__init__(
            policy,
            env,
            learning_rate,
            dataset=dataset,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            normalize_observations=normalize_observations,
            normalization_eps=normalization_eps,
            evict_offline=evict_offline,
            compile_train=compile_train,
            compile_kwargs=compile_kwargs,
            observation_space=observation_space,
            action_space=action_space,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            seed=seed,
            device=device,
            supported_action_spaces=(spaces.Discrete,),
            _init_setup_model=_init_setup_model,
        )

    def _check_action_space(self, action_space: spaces.Space | None) -> None:
        """Discrete actions are network output indices ``0 .. n-1``: a ``Discrete`` space with ``start != 0``
        would train on shifted actions, so it is refused."""
        if isinstance(action_space, spaces.Discrete) and int(action_space.start) != 0:
            raise ValueError(
                f"{type(self).__name__} needs a Discrete action space that starts at 0, got {action_space} "
                f"(start={int(action_space.start)}): shift the actions to 0..n-1 (e.g. with a gymnasium "
                "ActionWrapper and `a - start` in the dataset)."
            )

    def _excluded_save_params(self) -> list[str]:
        return super()._excluded_save_params() + ["_last_action_masks"]  # acting state, re-made by the next step

    def _create_heads(self) -> None:
        """The networks on normalised states: ``pi_net`` s -> logits (B, n), ``q_nets[i]`` s -> Q_i(s, .) (B, n)."""
        self.pi_net = self._maybe_compile(self.actor.logits_net)
        self.pi_target_net = self._maybe_compile(self.actor_target.logits_net)
        self.q_nets = [self._maybe_compile(q) for q in self.critic.q_networks]
        self.q_target_nets = [self._maybe_compile(q) for q in self.critic_target.q_networks]

    # ------------------------------------------------------------------ the update (Algorithm 7)
    def train(self, gradient_steps: int, batch_size: int = 256) -> None:
        self._set_training_mode()
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        for _ in range(gradient_steps):
            self._n_updates += 1
            # Sample a mini-batch of N transitions (s, a, r, s') from the buffer; s = (s - mu) / (sigma + eps)
            batch = self.replay_buffer.sample(batch_size)
            obs, next_obs = self._normalize(batch.observations), self._normalize(batch.next_observations)

            # y = r + gamma (1 - done) min_i Q'_i(s', a~),  a~ ~ softmax(pi'(s'))  (masked)
            target_q = self._target_q(next_obs, batch.rewards, batch.dones, batch.next_action_masks)

            # Critic update: sum_i mean (Q_i(s, a) - y)^2
            current_q = th.stack([q(obs).gather(1, batch.actions[:, None]).squeeze(1) for q in self.q_nets])
            loss = critic_loss(current_q, target_q)
            self._gradient_step(self.critic.optimizer, loss)
            self._accumulate(critic_loss=loss, q_mean=current_q[0].mean())

            if self._n_updates % self.policy_delay == 0:
                # E_pi Q = sum_a softmax(pi(s))_a Q_1(s, a); Q_1 does not depend on the actor's weights
                logits = apply_mask(self.pi_net(obs), batch.action_masks)
                with th.no_grad():
                    q1_all = self.q_nets[0](obs)
                _, q_pi = expected_q(logits, q1_all)
                # lambda = alpha / mean |E_pi Q| (detached); actor loss -lambda mean E_pi Q + CE(logits, a)
                # (without BC: 1 / mean |E_pi Q| and no cross-entropy)
                losses = actor_losses(q_pi, cross_entropy_bc(logits, batch.actions), self.alpha, self.use_bc)
                self._gradient_step(self.actor.optimizer, losses.actor_loss)
                # theta'_i <- tau theta_i + (1 - tau) theta'_i ; phi' <- tau phi + (1 - tau) phi'
                self._soft_update_targets()
                self._accumulate(**losses.stats())

    def _target_q(
        self, next_obs: th.Tensor, rewards: th.Tensor, dones: th.Tensor, next_masks: th.Tensor | None
    ) -> th.Tensor:
        """``y = r + gamma (1 - done) V'(s')`` with ``V'`` the min over target critics at the target
        actor's action (sampled, or its expectation), shape (B,); ``next_obs`` normalised."""
        with th.no_grad():
            next_logits = apply_mask(self.pi_target_net(next_obs), next_masks)
            next_q = functools.reduce(th.minimum, [q(next_obs) for q in self.q_target_nets])  # min_i Q'_i(s', .)
            uniform = th.rand_like(next_logits) if self.target_policy == "sample" else None
            return td_target(rewards, dones, target_value(next_logits, next_q, uniform), self.gamma)

    def _q1(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        return self.q_nets[0](obs).gather(1, actions.long()[:, None]).squeeze(1)

    # ------------------------------------------------------------------ masks (see common/masks.py)
    def _masks_from_fn(self, observations: np.ndarray) -> np.ndarray | None:
        """``action_mask_fn`` applied to raw observations (N, obs_dim) -> bool (N, n); None without one."""
        if self.action_mask_fn is None:
            return None
        return masks_from_fn(self.action_mask_fn, observations, int(self.action_space.n))

    def _dataset_mask_fn(self) -> Any:
        return self._masks_from_fn if self.action_mask_fn is not None else None

    def _current_masks(self, observation: np.ndarray, env: VecEnv | None = None) -> np.ndarray | None:
        """Masks for raw observations: ``action_mask_fn`` first, else the env's ``action_masks()``."""
        masks = self._masks_from_fn(np.asarray(observation).reshape(-1, spaces.flatdim(self.observation_space)))
        if masks is None:
            masks = env_action_masks(env)
        return masks

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
        action_masks: np.ndarray | None = None,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Greedy (``deterministic``) or sampled action. Masks: ``action_masks`` if given, else
        ``action_mask_fn(observation)``; masked actions are never returned."""
        self._check_observation(observation)
        if action_masks is None and self.action_mask_fn is not None:
            obs = np.asarray(observation)
            masks = self._masks_from_fn(obs.reshape(-1, spaces.flatdim(self.observation_space)))
            action_masks = masks if obs.ndim > 1 else masks[0]
        if action_masks is not None:
            action_masks = np.asarray(action_masks, dtype=bool)
            check_feasible(action_masks.reshape(-1, int(self.action_space.n)))
        return self.policy.predict(observation, state, episode_start, deterministic, action_masks=action_masks)

    # ------------------------------------------------------------------ online acting
    def _on_step(self) -> None:
        self.logger.record("rollout/exploration_rate", self._epsilon())

    def _epsilon(self) -> float:
        if self._exploration_eps is not None:  # finetune
            return self.exploration_rate
        start, end = self.exploration_initial_eps, self.exploration_final_eps
        progress = 1.0 - self._current_progress_remaining
        return start + min(1.0, progress / max(self.exploration_fraction, 1e-8)) * (end - start)

    def _sample_action(
        self, learning_starts: int, action_noise: Any = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        """Epsilon-greedy over feasible actions: with probability epsilon a uniformly random feasible
        action, otherwise the greedy masked action."""
        assert self._last_obs is not None
        masks = self._current_masks(self._last_obs, self.env)
        self._last_action_masks = masks
        n = int(self.action_space.n)
        feasible = np.ones((n_envs, n), dtype=bool) if masks is None else masks.reshape(n_envs, n)
        greedy, _ = self.predict(self._last_obs, deterministic=True, action_masks=masks)
        eps = 1.0 if self.num_timesteps < learning_starts else self._epsilon()
        explore = self._np_random.random(n_envs) < eps
        actions = np.asarray(greedy).reshape(n_envs).copy()
        for i in np.flatnonzero(explore):
            actions[i] = self._np_random.choice(np.flatnonzero(feasible[i]))
        return actions, actions

    def _acting_state(self) -> dict[str, Any]:
        return {} if self._last_action_masks is None else {"last_action_masks": self._last_action_masks}

    def _set_acting_state(self, state: dict[str, Any]) -> None:
        if "last_action_masks" in state:
            self._last_action_masks = state["last_action_masks"]

    def _store_transition(
        self,
        replay_buffer: Any,
        buffer_action: np.ndarray,
        new_obs: Any,
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """SB3's storing, plus the masks of ``s`` (used to act) and of ``s'``: from ``action_mask_fn`` on the
        true next observation, else the env's masks (all-True after an episode end, where the env has
        already reset)."""
        next_obs = np.array(new_obs, copy=True)
        for i, done in enumerate(dones):
            if done and infos[i].get("terminal_observation") is not None:
                next_obs[i] = infos[i]["terminal_observation"]
        next_masks = self._masks_from_fn(next_obs.reshape(len(dones), -1))
        if next_masks is None and self._last_action_masks is not None:
            next_masks = self._current_masks(new_obs, self.env)
            if next_masks is not None:
                next_masks[np.asarray(dones, dtype=bool)] = True
        # SB3's _store_transition calls replay_buffer.add(...) without masks: hand it an add with them bound
        with_masks = SimpleNamespace(
            add=functools.partial(replay_buffer.add, action_masks=self._last_action_masks, next_action_masks=next_masks)
        )
        super()._store_transition(with_masks, buffer_action, new_obs, reward, dones, infos)
