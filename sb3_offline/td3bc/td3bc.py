"""TD3+BC (Fujimoto & Gu 2021; thesis §4.3, Algorithm 6)."""

from __future__ import annotations

import functools
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.noise import ActionNoise, NormalActionNoise
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule

from sb3_offline.common.losses import actor_losses, critic_loss, td_target
from sb3_offline.common.offline_algorithm import OfflineAlgorithm
from sb3_offline.td3bc.losses import mse_bc, smoothed_target_action
from sb3_offline.td3bc.policies import MlpPolicy, TD3BCPolicy

SelfTD3BC = TypeVar("SelfTD3BC", bound="TD3BC")


class _DecayingNormalNoise(ActionNoise):
    """Gaussian exploration noise whose std follows the model's ``exploration_rate`` (fine-tuning)."""

    def __init__(self, model: TD3BC, dim: int) -> None:
        super().__init__()
        self.model, self.dim = model, dim

    def __call__(self) -> np.ndarray:
        return self.model._np_random.normal(0.0, self.model.exploration_rate, self.dim).astype(np.float32)


class TD3BC(OfflineAlgorithm):
    """TD3+BC for continuous actions.

    Per step: ``a~ = clip(pi'(s') + clip(N(0, target_policy_noise), -c, c), -1, 1)``,
    ``y = r + gamma (1 - done) min_i Q'_i(s', a~)``, MSE critic loss; every ``policy_delay`` steps the actor
    minimises ``-lambda mean Q_1(s, pi(s)) + mean (pi(s) - a)^2`` with
    ``lambda = alpha / mean |Q_1(s, pi(s))|`` (detached, per mini-batch), then Polyak updates of the
    targets. Dataset actions are mapped to SB3's scaled [-1, 1] space when loaded.

    :param alpha: weight of the RL term (2.5, the reference value)
    :param policy_delay: critic updates per actor/target update (2)
    :param target_policy_noise: std of the target smoothing noise, in scaled action units (0.2)
    :param target_noise_clip: clip of that noise (0.5)
    :param action_noise: exploration noise for online ``learn`` without a dataset (default N(0, 0.1))
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy}
    policy: TD3BCPolicy

    def __init__(
        self,
        policy: str | type[TD3BCPolicy] = "MlpPolicy",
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
        action_noise: ActionNoise | None = None,
        alpha: float = 2.5,
        policy_delay: int = 2,
        target_policy_noise: float = 0.2,
        target_noise_clip: float = 0.5,
        use_bc: bool = True,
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
        if policy_delay < 1:
            raise ValueError(f"policy_delay must be >= 1, got {policy_delay}")
        self.target_policy_noise = target_policy_noise
        self.target_noise_clip = target_noise_clip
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
            action_noise=action_noise,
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
            supported_action_spaces=(spaces.Box,),
            _init_setup_model=_init_setup_model,
        )

    def _setup_model(self) -> None:
        super()._setup_model()
        if self.action_noise is None and self.env is not None and not self.has_offline_data:
            dim = int(np.prod(self.action_space.shape))
            self.action_noise = NormalActionNoise(np.zeros(dim), 0.1 * np.ones(dim))  # TD3's default std 0.1

    def _create_heads(self) -> None:
        """The networks on normalised states: ``pi_net`` s -> tanh action (B, act_dim), ``q_nets[i]``
        [s, a] -> Q_i(s, a) (B, 1)."""
        self.pi_net = self._maybe_compile(self.actor.mu)
        self.pi_target_net = self._maybe_compile(self.actor_target.mu)
        self.q_nets = [self._maybe_compile(q) for q in self.critic.q_networks]
        self.q_target_nets = [self._maybe_compile(q) for q in self.critic_target.q_networks]

    # ------------------------------------------------------------------ the update (Algorithm 6)
    def train(self, gradient_steps: int, batch_size: int = 256) -> None:
        self._set_training_mode()
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        for _ in range(gradient_steps):
            self._n_updates += 1
            # Sample a mini-batch of N transitions (s, a, r, s') from the buffer; s = (s - mu) / (sigma + eps)
            batch = self.replay_buffer.sample(batch_size)
            obs, next_obs = self._normalize(batch.observations), self._normalize(batch.next_observations)

            # a~ = clip(pi'(s') + clip(N(0, sigma~), -c, c), -1, 1)
            # y = r + gamma (1 - done) min_i Q'_i(s', a~)
            target_q = self._target_q(next_obs, batch.rewards, batch.dones, None)

            # Critic update: sum_i mean (Q_i(s, a) - y)^2
            obs_action = th.cat([obs, batch.actions], dim=1)
            current_q = th.stack([q(obs_action).squeeze(1) for q in self.q_nets])
            loss = critic_loss(current_q, target_q)
            self._gradient_step(self.critic.optimizer, loss)
            self._accumulate(critic_loss=loss, q_mean=current_q[0].mean())

            if self._n_updates % self.policy_delay == 0:
                pi = self.pi_net(obs)
                # lambda = alpha / mean |Q_1(s, pi(s))| (detached); actor loss -lambda mean Q_1(s, pi(s)) + BC,
                # BC = mean (pi(s) - a)^2 (without BC: 1 / mean |Q| and no BC term)
                losses = actor_losses(self._q1(obs, pi), mse_bc(pi, batch.actions), self.alpha, self.use_bc)
                self._gradient_step(self.actor.optimizer, losses.actor_loss)
                # theta'_i <- tau theta_i + (1 - tau) theta'_i ; phi' <- tau phi + (1 - tau) phi'
                self._soft_update_targets()
                self._accumulate(**losses.stats())

    def _target_q(self, next_obs: th.Tensor, rewards: th.Tensor, dones: th.Tensor, next_masks: Any) -> th.Tensor:
        """``y = r + gamma (1 - done) min_i Q'_i(s', a~)`` with the smoothed target action, shape (B,)."""
        with th.no_grad():
            next_pi = self.pi_target_net(next_obs)
            normal = th.randn_like(next_pi)
            next_action = smoothed_target_action(next_pi, normal, self.target_policy_noise, self.target_noise_clip)
            next_obs_action = th.cat([next_obs, next_action], dim=1)
            next_q = functools.reduce(th.minimum, [q(next_obs_action).squeeze(1) for q in self.q_target_nets])
            return td_target(rewards, dones, next_q, self.gamma)

    def _q1(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        return self.q_nets[0](th.cat([obs, actions], dim=1)).squeeze(1)

    def _finetune_noise(self) -> ActionNoise:
        """Fine-tuning's exploration: Gaussian noise whose std (in scaled action units) decays from ``eps_start``
        to ``eps_end`` (see :meth:`OfflineAlgorithm.finetune`)."""
        return _DecayingNormalNoise(self, int(np.prod(self.action_space.shape)))
