"""LearnedRewardWrapper and VecLearnedReward: what they score, and SB3 algorithms training through them."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.error import ResetNeeded
from gymnasium.wrappers import TimeLimit
from sb3_contrib import QRDQN, TRPO, RecurrentPPO
from stable_baselines3 import A2C, DQN, PPO, SAC, TD3
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv

import pagar_bench  # noqa: F401  (registers PAGAR/*)
from pagar_bench.errors import SpaceMismatchError
from pagar_bench.networks import policy_kwargs_for
from pagar_bench.reward import LearnedReward, SoftQReward, StateActionReward, StateReward
from pagar_bench.wrappers import LearnedRewardWrapper, VecLearnedReward

torch.set_num_threads(1)

DOORKEY = "PAGAR/DoorKey-5x5-v0"
PENDULUM = "PAGAR/InvertedPendulum-v0"


class Drift(gym.Env):
    """A tiny discrete-action env that terminates at random: exercises terminated vs truncated."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (3,), np.float32)
    action_space = gym.spaces.Discrete(3)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state = self.np_random.normal(size=3).astype(np.float32)
        return self.state.copy(), {}

    def step(self, action):
        self.state = (self.state + (int(action) - 1) * 0.5 + self.np_random.normal(size=3) * 0.1).astype(np.float32)
        terminated = bool(self.np_random.random() < 0.15)
        return self.state.copy(), 1.0 + int(action), terminated, False, {}


def make_drift() -> gym.Env:
    return TimeLimit(Drift(), max_episode_steps=5)


def make_short_doorkey() -> gym.Env:
    return gym.make(DOORKEY, max_steps=6)


def make_pendulum() -> gym.Env:
    return gym.make(PENDULUM)


def fresh_reward(kind: type[LearnedReward], env: gym.Env, seed: int = 0, **kwargs) -> LearnedReward:
    torch.manual_seed(seed)
    return kind(env.observation_space, env.action_space, **kwargs)


def sample_actions(space: gym.Space, rng: np.random.Generator, n: int) -> np.ndarray:
    if isinstance(space, gym.spaces.Discrete):
        return rng.integers(space.n, size=n)
    return rng.uniform(space.low, space.high, size=(n, *space.shape)).astype(space.dtype)


def test_wrapper_keeps_original_reward_in_info_and_returns_the_learned_one():
    env = make_drift()
    reward = fresh_reward(SoftQReward, env, gamma=0.9)
    wrapped = LearnedRewardWrapper(env, reward)
    obs, _ = wrapped.reset(seed=0)
    ends = 0
    for t in range(30):
        action = t % 3
        next_obs, r, terminated, truncated, info = wrapped.step(action)
        assert info["original_reward"] == 1.0 + action
        expected = reward.reward(obs[None], np.array([action]), next_obs[None], np.array([terminated]))[0]
        assert isinstance(r, float) and r == pytest.approx(float(expected), abs=0)
        obs = next_obs
        if terminated or truncated:
            ends += 1
            obs, _ = wrapped.reset()
    assert ends >= 3


def test_wrapper_refuses_a_reward_for_other_spaces():
    doorkey, pendulum = gym.make(DOORKEY), make_pendulum()
    reward = fresh_reward(StateActionReward, doorkey)
    with pytest.raises(SpaceMismatchError, match="reward observation space vs env"):
        LearnedRewardWrapper(pendulum, reward)
    with pytest.raises(SpaceMismatchError, match="reward observation space vs vec env"):
        VecLearnedReward(DummyVecEnv([make_pendulum]), reward)


def test_wrapper_step_before_reset_is_refused():
    env = make_drift()
    with pytest.raises(ResetNeeded):
        LearnedRewardWrapper(env, fresh_reward(StateReward, env)).step(0)


@pytest.mark.parametrize(
    "make_env,kind,kwargs",
    [
        (make_drift, SoftQReward, {"gamma": 0.9, "alpha": 0.3}),  # terminations and truncations
        (make_short_doorkey, SoftQReward, {}),  # truncated MiniGrid episodes bootstrap V(s')
        (make_pendulum, StateReward, {"use_next_obs": True}),  # r(s') at terminations
    ],
    ids=["drift-soft-q", "doorkey-soft-q", "pendulum-state-next"],
)
def test_vec_wrapper_equals_single_env_wrapper_including_episode_ends(make_env, kind, kwargs):
    n_envs, seed = 3, 7
    reward = fresh_reward(kind, make_env(), **kwargs)
    vec = VecLearnedReward(DummyVecEnv([make_env] * n_envs), reward)
    vec.seed(seed)
    vec_obs = vec.reset()
    singles = [LearnedRewardWrapper(make_env(), reward) for _ in range(n_envs)]
    obs = [env.reset(seed=seed + i)[0] for i, env in enumerate(singles)]
    np.testing.assert_array_equal(vec_obs, np.stack(obs))
    rng = np.random.default_rng(seed)
    ends = {"terminated": 0, "truncated": 0}
    for _ in range(40):
        actions = sample_actions(vec.action_space, rng, n_envs)
        vec_obs, vec_rewards, dones, infos = vec.step(actions)
        for i, env in enumerate(singles):
            next_obs, r, terminated, truncated, info = env.step(actions[i])
            assert vec_rewards[i] == pytest.approx(r, rel=1e-5, abs=1e-6)
            assert infos[i]["original_reward"] == info["original_reward"]
            assert dones[i] == (terminated or truncated)
            if dones[i]:
                np.testing.assert_array_equal(infos[i]["terminal_observation"], next_obs)
                ends["terminated" if terminated else "truncated"] += 1
                next_obs, _ = env.reset()
            np.testing.assert_array_equal(vec_obs[i], next_obs)
    assert vec_rewards.dtype == np.float32
    assert ends["terminated"] + ends["truncated"] >= 3
    if make_env is make_drift:
        assert ends["terminated"] >= 1 and ends["truncated"] >= 1


class SeenRewards(BaseCallback):
    """Records the rewards an algorithm received from ``env.step`` and the env's own rewards."""

    def __init__(self):
        super().__init__()
        self.rewards: list[np.ndarray] = []
        self.original: list[list[float]] = []

    def _on_step(self) -> bool:
        self.rewards.append(np.array(self.locals["rewards"], dtype=np.float64, copy=True))
        self.original.append([info["original_reward"] for info in self.locals["infos"]])
        return True

    def check_learned(self, total: int) -> None:
        seen, original = np.concatenate(self.rewards), np.ravel(self.original)
        assert seen.size == original.size >= total
        assert not np.allclose(seen, original)


def check_rollout_buffer(model, reward: LearnedReward) -> None:
    """Every reward in the last rollout is the learned reward of its (s, a)."""
    buffer = model.rollout_buffer
    rewards = buffer.rewards
    if buffer.generator_ready:  # training flattened observations and actions env-major, not rewards
        rewards = rewards.swapaxes(0, 1)
    obs = buffer.observations.reshape(-1, *model.observation_space.shape)
    actions = buffer.actions.reshape(obs.shape[0], -1)
    np.testing.assert_allclose(rewards.reshape(-1), reward.reward(obs, actions), rtol=1e-5, atol=1e-6)


def check_replay_buffer(model, reward: LearnedReward) -> None:
    """Every stored reward is the learned reward of its (s, a, s', terminated), in env units."""
    buffer, pos = model.replay_buffer, model.replay_buffer.pos
    shape = model.observation_space.shape
    obs = buffer.observations[:pos].reshape(-1, *shape)
    next_obs = buffer.next_observations[:pos].reshape(-1, *shape)
    actions = buffer.actions[:pos].reshape(obs.shape[0], -1)
    if isinstance(model.action_space, gym.spaces.Box):
        actions = model.policy.unscale_action(actions)  # buffers hold actions scaled to [-1, 1]
    terminated = buffer.dones[:pos].reshape(-1) * (1 - buffer.timeouts[:pos].reshape(-1))
    expected = reward.reward(obs, actions, next_obs, terminated)
    np.testing.assert_allclose(buffer.rewards[:pos].reshape(-1), expected, rtol=1e-5, atol=1e-6)


def doorkey_envs(reward: LearnedReward, n_envs: int, vectorised: bool):
    if vectorised:
        return VecLearnedReward(make_vec_env(DOORKEY, n_envs=n_envs, seed=0), reward)
    return make_vec_env(
        DOORKEY, n_envs=n_envs, seed=0, wrapper_class=LearnedRewardWrapper, wrapper_kwargs={"reward": reward}
    )


@pytest.mark.parametrize(
    "algo,policy,kind,vectorised,kwargs",
    [
        (PPO, "MlpPolicy", StateActionReward, True, {"n_steps": 64, "batch_size": 64, "n_epochs": 1}),
        (A2C, "MlpPolicy", StateReward, False, {"n_steps": 16}),
        (TRPO, "MlpPolicy", StateActionReward, False, {"n_steps": 64, "batch_size": 64}),
        (RecurrentPPO, "MlpLstmPolicy", StateReward, True, {"n_steps": 64, "batch_size": 64, "n_epochs": 1}),
    ],
    ids=["ppo", "a2c", "trpo", "recurrent-ppo"],
)
def test_on_policy_algorithms_train_on_the_learned_reward(algo, policy, kind, vectorised, kwargs):
    probe = gym.make(DOORKEY)
    reward = fresh_reward(kind, probe)
    env = doorkey_envs(reward, 4, vectorised)
    policy_kwargs = policy_kwargs_for(probe.observation_space, algo)
    model = algo(policy, env, policy_kwargs=policy_kwargs, seed=0, device="cpu", **kwargs)
    seen = SeenRewards()
    model.learn(total_timesteps=256, callback=seen)
    seen.check_learned(256)
    check_rollout_buffer(model, reward)  # 64 steps per env: no time-limit bootstrap in the buffer


@pytest.mark.parametrize(
    "algo,kind,vectorised,reward_kwargs",
    [
        (DQN, SoftQReward, False, {}),
        (QRDQN, StateReward, True, {"use_next_obs": True}),
    ],
    ids=["dqn", "qr-dqn"],
)
def test_value_based_algorithms_train_on_the_learned_reward(algo, kind, vectorised, reward_kwargs):
    probe = gym.make(DOORKEY)
    reward = fresh_reward(kind, probe, **reward_kwargs)
    env = doorkey_envs(reward, 2, vectorised)
    model = algo(
        "MlpPolicy", env, policy_kwargs=policy_kwargs_for(probe.observation_space, algo),
        buffer_size=1000, learning_starts=64, batch_size=32, seed=0, device="cpu",
    )
    seen = SeenRewards()
    model.learn(total_timesteps=256, callback=seen)
    seen.check_learned(256)
    check_replay_buffer(model, reward)


@pytest.mark.parametrize(
    "algo,kind,vectorised,reward_kwargs",
    [(SAC, StateActionReward, True, {}), (TD3, StateReward, False, {"use_next_obs": True})],
    ids=["sac", "td3"],
)
def test_continuous_algorithms_train_on_the_learned_reward(algo, kind, vectorised, reward_kwargs):
    probe = make_pendulum()
    reward = fresh_reward(kind, probe, **reward_kwargs)
    if vectorised:
        env = VecLearnedReward(make_vec_env(PENDULUM, n_envs=1, seed=0), reward)
    else:
        env = make_vec_env(
            PENDULUM, n_envs=1, seed=0, wrapper_class=LearnedRewardWrapper, wrapper_kwargs={"reward": reward}
        )
    model = algo(
        "MlpPolicy", env, policy_kwargs=policy_kwargs_for(probe.observation_space, algo),
        buffer_size=1000, learning_starts=64, batch_size=64, seed=0, device="cpu",
    )
    seen = SeenRewards()
    model.learn(total_timesteps=256, callback=seen)
    seen.check_learned(256)
    check_replay_buffer(model, reward)
    # episodes ended, so some s' came from terminal_observation
    assert model.replay_buffer.dones[: model.replay_buffer.pos].sum() >= 1
