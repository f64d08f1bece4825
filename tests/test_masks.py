"""sb3_offline.common.masks: one way to ask an env for masks, one way to apply a mask function."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_offline import TD4BC
from sb3_offline.common.masks import apply_mask, check_feasible, env_action_masks, masks_from_fn


class _MaskedEnv(gym.Env):
    """Three actions; action 2 is forbidden while the state is below 0.5."""

    observation_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = spaces.Discrete(3)

    def __init__(self, value: float = 0.0):
        self.value = value

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        return np.array([self.value], np.float32), {}

    def step(self, action):
        return np.array([self.value], np.float32), 0.0, False, False, {}

    def action_masks(self):
        return np.array([True, True, self.value >= 0.5])


def test_env_action_masks_gym_wrapped_vec_and_unsupported():
    assert env_action_masks(_MaskedEnv()).tolist() == [True, True, False]
    wrapped = gym.wrappers.TimeLimit(_MaskedEnv(0.9), max_episode_steps=5)  # found through wrappers
    assert env_action_masks(wrapped).tolist() == [True, True, True]
    venv = DummyVecEnv([lambda: _MaskedEnv(0.0), lambda: _MaskedEnv(0.9)])
    masks = env_action_masks(venv)
    assert masks.dtype == bool and masks.tolist() == [[True, True, False], [True, True, True]]
    assert env_action_masks(gym.make("CartPole-v1")) is None
    assert env_action_masks(None) is None


def test_masks_from_fn_batch_or_single_and_infeasible_rows():
    obs = np.array([[0.0], [0.9]])
    batched = masks_from_fn(lambda o: np.c_[np.ones((len(o), 2), bool), o[:, 0] >= 0.5], obs, 3)
    single = masks_from_fn(lambda o: [True, True, bool(o[0] >= 0.5)], obs, 3)
    assert batched.tolist() == single.tolist() == [[True, True, False], [True, True, True]]
    with pytest.raises(ValueError, match="observation index 1"):
        masks_from_fn(lambda o: [o[0] < 0.5] * 3, obs, 3)
    with pytest.raises(ValueError, match="observation index 0"):
        check_feasible(np.array([[False, False], [True, False]]))


def test_apply_mask_fills_forbidden_entries_only():
    values = th.zeros(2, 3)
    out = apply_mask(values, th.tensor([[True, False, True], [True, True, True]]), fill=-7.0)
    assert out.tolist() == [[0.0, -7.0, 0.0], [0.0, 0.0, 0.0]]
    assert apply_mask(values, None) is values


def test_td4bc_predict_masks_are_an_argument_not_policy_state():
    model = TD4BC("MlpPolicy", _MaskedEnv(), policy_kwargs={"net_arch": [8]}, seed=0)
    obs = np.zeros((64, 1), np.float32)
    masks = np.tile([False, True, False], (64, 1))
    actions, _ = model.policy.predict(obs, deterministic=False, action_masks=masks)
    assert (actions == 1).all()
    assert not hasattr(model.policy, "_action_masks")  # nothing staged on the policy
    again, _ = model.policy.predict(obs[0], deterministic=True)  # unmasked afterwards, single observation
    assert np.ndim(again) == 0


def test_online_steps_store_the_env_masks_of_s_and_s_next():
    env = gym.wrappers.TimeLimit(_MaskedEnv(0.0), max_episode_steps=7)  # action 2 always forbidden
    model = TD4BC("MlpPolicy", env, policy_kwargs={"net_arch": [8]}, learning_starts=5, batch_size=4, seed=0)
    model.learn(total_timesteps=20)
    fields = model.replay_buffer.fields()
    masks, next_masks = fields["action_masks"].numpy(), fields["next_action_masks"].numpy()
    assert len(masks) == 20 and not masks[:, 2].any() and masks[:, :2].all()
    ends = fields["dones"].numpy().astype(bool) | np.isin(np.arange(20) % 7, [6])  # s' after a reset: all True
    assert not next_masks[~ends, 2].any() and (fields["actions"].numpy() != 2).all()
