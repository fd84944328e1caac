"""The training loop's fast paths compute what the slow ones do.

- ``TaskVecEnv`` steps like SB3's ``DummyVecEnv`` (observations, rewards, dones, final
  observations, time-limit flags) and keeps termination and truncation apart;
- ``sample_actions`` / ``evaluate_policy`` give SB3's log-probabilities, entropies and
  values for Categorical and Gaussian policies;
- the collector's V(s') (reused from the next step) equals the critic on the true next
  observations;
- the MiniGrid env converts numpy actions without changing the game.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv

from pagar_bench.algorithms.ppo import PPOConfig, make_actor_critic
from pagar_bench.algorithms.rollout import RolloutCollector, evaluate_policy, make_vec_env, sample_actions
from pagar_bench.tasks import spec
from pagar_bench.vec_env import TaskVecEnv, make_task_vec_env


@pytest.mark.parametrize("task_id", ["PAGAR/DoorKey-5x5-v0", "PAGAR/InvertedPendulum-v0"])
def test_task_vec_env_steps_like_dummy_vec_env(task_id):
    task = spec(task_id)
    fast, slow = TaskVecEnv([task.make] * 3), DummyVecEnv([task.make] * 3)
    fast.seed(7)
    slow.seed(7)
    np.testing.assert_array_equal(fast.reset(), slow.reset())
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(300):
        if isinstance(fast.action_space, spaces.Discrete):
            actions = rng.integers(0, fast.action_space.n, size=3)
        else:
            actions = rng.uniform(-1, 1, size=(3, *fast.action_space.shape)).astype(np.float32)
        o1, r1, d1, i1 = fast.step(actions)
        o2, r2, d2, i2 = slow.step(actions)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(d1, d2)
        for k in np.flatnonzero(d1):
            ends += 1
            np.testing.assert_array_equal(i1[k]["terminal_observation"], i2[k]["terminal_observation"])
            assert i1[k]["TimeLimit.truncated"] == i2[k]["TimeLimit.truncated"]
            assert i1[k]["is_success"] == i2[k]["is_success"]
            assert fast.last_truncated[k] == i2[k]["TimeLimit.truncated"]
            # exactly one: a true end, or a time-limit cut of an episode that did not end (SB3's reading)
            assert fast.last_terminated[k] == (not fast.last_truncated[k])
        assert not (fast.last_terminated | fast.last_truncated)[~d1].any()
    assert ends > 0


def test_task_vec_env_returns_copies():
    venv = TaskVecEnv([spec("PAGAR/DoorKey-5x5-v0").make] * 2)
    first = venv.reset()
    kept = first.copy()
    venv.step(np.array([2, 2]))
    np.testing.assert_array_equal(first, kept)  # the buffer was not handed out


def test_dict_observation_envs_fall_back_to_dummy_vec_env():
    import gymnasium as gym

    class DictEnv(gym.Env):
        observation_space = spaces.Dict({"x": spaces.Box(-1, 1, (2,))})
        action_space = spaces.Discrete(2)

        def reset(self, *, seed=None, options=None):
            return {"x": np.zeros(2, np.float32)}, {}

        def step(self, action):
            return {"x": np.zeros(2, np.float32)}, 0.0, False, False, {}

    venv = make_task_vec_env([DictEnv, DictEnv])
    assert type(venv) is DummyVecEnv
    with pytest.raises(TypeError, match="array observations"):
        TaskVecEnv([DictEnv])


def test_sb3_ppo_trains_on_task_vec_env():
    venv = make_vec_env(spec("PAGAR/DoorKey-5x5-v0"), 2, seed=0)
    assert isinstance(venv, TaskVecEnv)
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=32, n_epochs=1, device="cpu")
    model.learn(64)
    assert model.num_timesteps == 64


@pytest.mark.parametrize("task_id", ["PAGAR/DoorKey-5x5-v0", "PAGAR/InvertedPendulum-v0"])
def test_lean_policy_heads_match_sb3(task_id):
    venv = make_vec_env(spec(task_id), 4, seed=0)
    policy = make_actor_critic(venv, PPOConfig.for_task(spec(task_id)), seed=0).policy
    obs = torch.as_tensor(np.stack([venv.reset() for _ in range(8)]).reshape(-1, *venv.observation_space.shape))
    torch.manual_seed(0)
    actions, values, log_probs = sample_actions(policy, obs)
    discrete = isinstance(venv.action_space, spaces.Discrete)
    assert actions.shape == ((obs.shape[0],) if discrete else (obs.shape[0], *venv.action_space.shape))
    with torch.no_grad():
        sb3_values, sb3_logp, sb3_entropy = policy.evaluate_actions(obs, actions)
        v, logp, entropy, dist = evaluate_policy(policy, obs, actions)
        sb3_dist = policy.get_distribution(obs).distribution
    torch.testing.assert_close(values, sb3_values.flatten())
    torch.testing.assert_close(log_probs, sb3_logp)
    torch.testing.assert_close(v, sb3_values.flatten())
    torch.testing.assert_close(logp, sb3_logp)
    torch.testing.assert_close(entropy, sb3_entropy)
    torch.testing.assert_close(dist, sb3_dist.probs if discrete else sb3_dist.mean)


def test_sampled_actions_follow_the_policy():
    venv = make_vec_env(spec("PAGAR/DoorKey-5x5-v0"), 1, seed=0)
    policy = make_actor_critic(venv, PPOConfig(), seed=0).policy
    obs = torch.as_tensor(venv.reset()).repeat(20_000, 1, 1, 1)
    with torch.no_grad():
        actions, _, _ = sample_actions(policy, obs)
        probs = policy.get_distribution(obs[:1]).distribution.probs[0]
    freq = torch.bincount(actions, minlength=probs.numel()).float() / actions.numel()
    assert (freq - probs).abs().max() < 0.015


@pytest.mark.parametrize("task_id", ["PAGAR/DoorKey-5x5-v0", "PAGAR/InvertedPendulum-v0"])
def test_collector_next_values_are_the_critic_on_true_next_observations(task_id):
    task = spec(task_id)
    venv = make_vec_env(task, 4, seed=3)
    policy = make_actor_critic(venv, PPOConfig.for_task(task), seed=0).policy
    rollout = RolloutCollector(venv, policy).collect(task.horizon + 10)  # every env ends an episode
    assert bool((rollout.terminated | rollout.truncated).any())  # episodes ended inside the rollout
    with torch.no_grad():
        expected = policy.predict_values(rollout.flat("next_obs")).reshape(rollout.n_steps, rollout.n_envs)
    torch.testing.assert_close(rollout.next_values, expected, rtol=1e-5, atol=1e-5)
    # and the true next observation of a non-final step is the next step's observation
    done = rollout.terminated | rollout.truncated
    same = ~done[:-1]
    torch.testing.assert_close(rollout.next_obs[:-1][same], rollout.obs[1:][same])


def test_numpy_actions_play_the_same_minigrid_game():
    import gymnasium as gym
    import minigrid  # noqa: F401

    ours = spec("PAGAR/DoorKey-6x6-v0").make()
    stock = gym.make("MiniGrid-DoorKey-6x6-v0")
    o1, _ = ours.reset(seed=11)
    o2, _ = stock.reset(seed=11)
    rng = np.random.default_rng(1)
    for action in rng.integers(0, 7, size=400):
        o1, r1, t1, u1, _ = ours.step(np.int64(action))
        o2, r2, t2, u2, _ = stock.step(np.int64(action))
        np.testing.assert_array_equal(o1, o2["image"])
        assert (r1, t1, u1) == (r2, t2, u2)
        if t1 or u1:
            o1, _ = ours.reset()
            o2, _ = stock.reset()
