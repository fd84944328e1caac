"""How a learned reward reaches an agent: a Gymnasium wrapper and an SB3 ``VecEnv`` wrapper.

Both replace the env's reward with ``reward(s, a, s', terminated)`` of a
:class:`~pagar_bench.reward.LearnedReward` and keep the env's own reward in
``info["original_reward"]``. Any SB3 / sb3-contrib algorithm trains on the result unchanged.
Either takes the reward or the folder it was saved in, loaded with the reading its card
recommends (``serve_as``; as trained where it names none).
"""

from __future__ import annotations

import os
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.error import ResetNeeded
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from pagar_bench.reward import LearnedReward


def as_reward(reward: LearnedReward | str | os.PathLike, env: Any, what: str = "env") -> LearnedReward:
    """``reward`` itself, or the reward saved in that folder read as its card recommends
    (``serve_as``; :meth:`LearnedReward.load`); its spaces checked against ``env``'s."""
    if isinstance(reward, (str, os.PathLike)):
        return LearnedReward.load(reward, env=env)
    reward.check_spaces(env, what)
    return reward


class LearnedRewardWrapper(gym.Wrapper):
    """Replaces the reward with a learned one; the env's own is kept in ``info["original_reward"]``.

    Each step scores the transition (s, a, s', terminated), s being the observation before
    the step. Raises :class:`~pagar_bench.errors.SpaceMismatchError` at construction when
    the env's spaces differ from the reward's.

    Args:
        env: the env to wrap.
        reward: the learned reward, or the folder it was saved in (:func:`as_reward`).
    """

    def __init__(self, env: gym.Env, reward: LearnedReward | str | os.PathLike):
        super().__init__(env)
        reward = as_reward(reward, env)
        self.learned_reward = reward
        self._obs: np.ndarray | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._obs = np.array(obs, copy=True)
        return obs, info

    def step(self, action):
        if self._obs is None:
            raise ResetNeeded("LearnedRewardWrapper: call reset() before step()")
        obs, original, terminated, truncated, info = self.env.step(action)
        reward = self.learned_reward.reward(
            self._obs[None], np.asarray(action)[None], np.asarray(obs)[None], np.array([terminated])
        )
        self._obs = np.array(obs, copy=True)
        info = dict(info)
        info["original_reward"] = float(original)
        return obs, float(reward[0]), terminated, truncated, info


class VecLearnedReward(VecEnvWrapper):
    """The vectorised counterpart of :class:`LearnedRewardWrapper`: one forward pass per step.

    Where an env's episode ended, SB3 has already reset it: s' is read from
    ``infos[i]["terminal_observation"]`` and the done flag passed to the reward is true
    termination only (``infos[i]["TimeLimit.truncated"]`` marks truncation). Put this
    wrapper directly on the envs (below ``VecNormalize``) so it scores raw observations.

    Args:
        venv: the vectorised env to wrap.
        reward: the learned reward, or the folder it was saved in (:func:`as_reward`).
    """

    def __init__(self, venv: VecEnv, reward: LearnedReward | str | os.PathLike):
        super().__init__(venv)
        reward = as_reward(reward, venv, "vec env")
        self.learned_reward = reward
        self._obs: np.ndarray | None = None
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        obs = self.venv.reset()
        self._obs = np.array(obs, copy=True)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.array(actions, copy=True)
        self.venv.step_async(actions)

    def step_wait(self) -> VecEnvStepReturn:
        if self._obs is None:
            raise ResetNeeded("VecLearnedReward: call reset() before step()")
        obs, original, dones, infos = self.venv.step_wait()
        next_obs = np.array(obs, copy=True)
        terminated = np.zeros(self.num_envs, dtype=bool)
        for i in np.flatnonzero(dones):
            next_obs[i] = infos[i]["terminal_observation"]
            terminated[i] = not infos[i].get("TimeLimit.truncated", False)
        rewards = self.learned_reward.reward(self._obs, self._actions, next_obs, terminated)
        for info, r in zip(infos, original):
            info["original_reward"] = float(r)
        self._obs = np.array(obs, copy=True)
        return obs, rewards, dones, infos
