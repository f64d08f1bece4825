"""Policies for TD4-BC (discrete TD3+BC, thesis §4.4): a categorical actor over logits and twin critics
that output ``Q(s, .)`` for every action, each with a target copy."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BaseModel, BasePolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, create_mlp, get_actor_critic_arch
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn

from sb3_offline.common.masks import apply_mask
from sb3_offline.common.policies import NormalizedFlattenExtractor

__all__ = ["CategoricalActor", "DiscreteTwinCritic", "MlpPolicy", "TD4BCPolicy", "apply_mask"]


class CategoricalActor(BasePolicy):
    """Actor network: normalised state -> logits over the ``n`` discrete actions, shape (B, n)."""

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Discrete,
        net_arch: list[int],
        features_extractor: BaseFeaturesExtractor,
        features_dim: int,
        activation_fn: type[nn.Module] = nn.ReLU,
        normalize_images: bool = True,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            features_extractor=features_extractor,
            normalize_images=normalize_images,
        )
        self.net_arch = net_arch
        self.features_dim = features_dim
        self.activation_fn = activation_fn
        self.logits_net = nn.Sequential(*create_mlp(features_dim, int(action_space.n), net_arch, activation_fn))

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            dict(
                net_arch=self.net_arch,
                features_dim=self.features_dim,
                activation_fn=self.activation_fn,
                features_extractor=self.features_extractor,
            )
        )
        return data

    def forward(self, obs: th.Tensor) -> th.Tensor:
        return self.logits_net(self.extract_features(obs, self.features_extractor))

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        logits = self(observation)
        if deterministic:
            return logits.argmax(dim=1)
        return th.distributions.Categorical(logits=logits).sample()


class DiscreteTwinCritic(BaseModel):
    """``n_critics`` independent Q-networks, each normalised state -> ``Q(s, .)`` of shape (B, n)."""

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Discrete,
        net_arch: list[int],
        features_extractor: BaseFeaturesExtractor,
        features_dim: int,
        activation_fn: type[nn.Module] = nn.ReLU,
        normalize_images: bool = True,
        n_critics: int = 2,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            features_extractor=features_extractor,
            normalize_images=normalize_images,
        )
        self.n_critics = n_critics
        self.q_networks = nn.ModuleList(
            nn.Sequential(*create_mlp(features_dim, int(action_space.n), net_arch, activation_fn))
            for _ in range(n_critics)
        )

    def forward(self, obs: th.Tensor) -> tuple[th.Tensor, ...]:
        """All critics' ``Q(s, .)``, a tuple of (B, n) tensors."""
        features = self.extract_features(obs, self.features_extractor)
        return tuple(q(features) for q in self.q_networks)

    def q1_forward(self, obs: th.Tensor) -> th.Tensor:
        """``Q_1(s, .)`` only (the critic used by the policy update), shape (B, n)."""
        return self.q_networks[0](self.extract_features(obs, self.features_extractor))


class TD4BCPolicy(BasePolicy):
    """Actor, twin critics and their targets for TD4-BC.

    :param net_arch: hidden layers, a list shared by actor and critics or ``dict(pi=[...], qf=[...])``;
        default 256-256 as in TD3+BC
    :param n_critics: number of critics (2: clipped double-Q)
    """

    actor: CategoricalActor
    actor_target: CategoricalActor
    critic: DiscreteTwinCritic
    critic_target: DiscreteTwinCritic

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Discrete,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        features_extractor_class: type[BaseFeaturesExtractor] = NormalizedFlattenExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_critics: int = 2,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            features_extractor_class,
            features_extractor_kwargs,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            normalize_images=normalize_images,
        )
        self.net_arch = [256, 256] if net_arch is None else net_arch
        self.actor_arch, self.critic_arch = get_actor_critic_arch(self.net_arch)
        self.activation_fn = activation_fn
        self.n_critics = n_critics
        self._build(lr_schedule)

    def _build(self, lr_schedule: Schedule) -> None:
        self.actor = self.make_actor()
        self.actor_target = self.make_actor()
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.actor.optimizer = self.optimizer_class(self.actor.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)
        self.critic = self.make_critic()
        self.critic_target = self.make_critic()
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic.optimizer = self.optimizer_class(
            self.critic.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
        )
        self.actor_target.set_training_mode(False)
        self.critic_target.set_training_mode(False)

    def _net_kwargs(self, net_arch: list[int]) -> dict[str, Any]:
        extractor = self.make_features_extractor()
        return dict(
            observation_space=self.observation_space,
            action_space=self.action_space,
            net_arch=net_arch,
            features_extractor=extractor,
            features_dim=extractor.features_dim,
            activation_fn=self.activation_fn,
            normalize_images=self.normalize_images,
        )

    def make_actor(self) -> CategoricalActor:
        return CategoricalActor(**self._net_kwargs(self.actor_arch)).to(self.device)

    def make_critic(self) -> DiscreteTwinCritic:
        return DiscreteTwinCritic(**self._net_kwargs(self.critic_arch), n_critics=self.n_critics).to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            dict(
                net_arch=self.net_arch,
                activation_fn=self.activation_fn,
                n_critics=self.n_critics,
                lr_schedule=self._dummy_schedule,
                optimizer_class=self.optimizer_class,
                optimizer_kwargs=self.optimizer_kwargs,
                features_extractor_class=self.features_extractor_class,
                features_extractor_kwargs=self.features_extractor_kwargs,
            )
        )
        return data

    def forward(self, obs: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        return self._predict(obs, deterministic=deterministic)

    def _predict(
        self, observation: PyTorchObs, deterministic: bool = False, action_masks: th.Tensor | None = None
    ) -> th.Tensor:
        """Actions (B,) for observations; ``action_masks`` bool (B, n) or (n,): forbidden actions never chosen."""
        logits = self.actor(observation)
        if action_masks is not None:
            logits = apply_mask(logits, action_masks.reshape(logits.shape))
        if deterministic:
            return logits.argmax(dim=1)
        return th.distributions.Categorical(logits=logits).sample()

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
        action_masks: np.ndarray | None = None,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """SB3 ``predict`` plus ``action_masks`` (bool, shape (n,) or (n_envs, n)): masked actions are never
        returned, greedy (``deterministic``) or sampled. As sb3-contrib's maskable policies, the masks are an
        argument all the way down (no state is set on the policy)."""
        self.set_training_mode(False)
        if isinstance(observation, tuple) and len(observation) == 2 and isinstance(observation[1], dict):
            raise ValueError(
                "predict() got a tuple (obs, info): pass the observation only (gymnasium's reset() returns both)"
            )
        obs_tensor, vectorized_env = self.obs_to_tensor(observation)
        masks = None if action_masks is None else th.as_tensor(np.asarray(action_masks, dtype=bool), device=self.device)
        with th.no_grad():
            actions = self._predict(obs_tensor, deterministic=deterministic, action_masks=masks)
        out = actions.cpu().numpy().reshape((-1, *self.action_space.shape))
        if not vectorized_env:
            out = out.squeeze(axis=0)
        return out, state

    def set_training_mode(self, mode: bool) -> None:
        self.actor.set_training_mode(mode)
        self.critic.set_training_mode(mode)
        self.training = mode


MlpPolicy = TD4BCPolicy
