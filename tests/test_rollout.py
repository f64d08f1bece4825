"""sb3_offline.common.rollout: the library's one episode loop, against loops written out by hand."""

from contextlib import closing

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_offline.common.rollout import rollout
from tests._toy import MaskedEnv, parity_mask


def _push_away_from_the_fall(obs: np.ndarray) -> int:
    """A poor CartPole policy (episodes of about 10 steps): many episodes end in a short rollout."""
    return int(obs[2] <= 0)


def test_episode_returns_and_final_observations_equal_a_hand_loop():
    n_envs, n_steps, seed = 2, 120, 7
    venv = DummyVecEnv([lambda: gym.make("CartPole-v1")] * n_envs)
    policy = _push_away_from_the_fall
    got_returns: list[list[float]] = [[] for _ in range(n_envs)]
    got_rows: list[list[tuple]] = [[] for _ in range(n_envs)]
    for step in rollout(venv, lambda obs, masks: np.array([policy(o) for o in obs]), n_steps, seed=seed):
        assert step.masks is None and step.next_masks is None
        for i in range(n_envs):
            got_rows[i].append((step.observations[i], step.next_observations[i], bool(step.dones[i])))
            if step.dones[i]:
                got_returns[i].append(float(step.returns[i]))
    for i in range(n_envs):  # sub-env i, played alone: first reset with seed + i (VecEnv.seed), then unseeded
        env = gym.make("CartPole-v1")
        obs, _ = env.reset(seed=seed + i)
        returns, total = [], 0.0
        for t in range(n_steps):
            nxt, reward, terminated, truncated, _ = env.step(policy(obs))
            total += reward
            o, n, d = got_rows[i][t]
            np.testing.assert_allclose(o, obs, rtol=0, atol=0)
            np.testing.assert_allclose(n, nxt, rtol=0, atol=0)  # the final observation, not the reset one
            assert d == (terminated or truncated)
            obs = nxt
            if terminated or truncated:
                returns.append(total)
                total = 0.0
                obs, _ = env.reset()
        assert len(returns) >= 3  # several episodes ended: the returns restart at 0 after each
        assert got_returns[i] == returns


def test_masks_of_s_and_final_masks_of_s_prime_come_from_the_env():
    env = MaskedEnv(episode_length=5)
    venv = DummyVecEnv([lambda: env])
    rng = np.random.default_rng(0)
    seen = 0
    for step in rollout(venv, lambda obs, masks: np.array([rng.choice(np.flatnonzero(masks[0]))]), 23, seed=1):
        np.testing.assert_array_equal(step.masks[0], parity_mask(step.observations[0]))
        np.testing.assert_array_equal(step.next_masks[0], parity_mask(step.next_observations[0]))
        assert not step.next_mask_unknown.any()
        seen += int(step.dones[0])
        assert step.truncated[0] == step.dones[0]  # MaskedEnv only truncates
    assert seen == 4 and env.infeasible_taken == 0


def test_a_closed_rollout_gives_the_envs_back_unwrapped():
    venv = DummyVecEnv([lambda: MaskedEnv()])
    originals = list(venv.envs)
    with closing(rollout(venv, lambda obs, masks: np.zeros(1, dtype=np.int64), 100)) as run:
        next(run)
        assert venv.envs[0] is not originals[0]  # wrapped while it runs, to read final masks before a reset
    assert venv.envs == originals
