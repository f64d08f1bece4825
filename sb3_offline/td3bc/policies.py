"""Policies for TD3+BC: SB3's TD3 actor/critic with dataset state normalisation built in."""

from __future__ import annotations

from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.td3.policies import TD3Policy

from sb3_offline.common.policies import NormalizedFlattenExtractor


class TD3BCPolicy(TD3Policy):
    """TD3 policy (deterministic tanh actor, twin ``Q(s, a)`` critics and their targets) whose features
    extractor normalises raw observations with the dataset statistics.

    Defaults follow TD3+BC (Fujimoto & Gu 2021): 256-256 ReLU MLPs for actor and critics.
    The actor outputs actions in SB3's scaled space [-1, 1]; ``predict`` unscales them to the env's bounds.
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[th.nn.Module] = th.nn.ReLU,
        features_extractor_class: type[BaseFeaturesExtractor] = NormalizedFlattenExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_critics: int = 2,
        share_features_extractor: bool = False,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=[256, 256] if net_arch is None else net_arch,
            activation_fn=activation_fn,
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            n_critics=n_critics,
            share_features_extractor=share_features_extractor,
        )


MlpPolicy = TD3BCPolicy
