"""Off-policy acting: a FIFO replay of the policy's transitions and the collector that fills it.

:class:`OnlineCollector` steps ``n_envs`` envs with an ``act`` function and stores each
transition (s, a, s', terminated) in an :class:`OnlineReplay`; s' of a finished episode is
its final observation and ``terminated`` is true termination only (a time-out bootstraps).
A replay made with ``rewards=True`` also keeps the env's reward of each transition (SAC on
the env reward; a learner with a learned reward relabels the batches it samples instead).
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv

from pagar_bench.algorithms.rollout import EpisodeStats


class OnlineReplay:
    """FIFO replay of the policy's own transitions (obs, action, next obs, terminated and, with
    ``rewards=True``, the env's reward)."""

    def __init__(self, capacity: int, obs_space: spaces.Box, action_shape: tuple[int, ...], action_dtype,
                 rewards: bool = False):
        obs_dtype = torch.uint8 if obs_space.dtype == np.uint8 else torch.float32
        self.obs = torch.zeros((capacity, *obs_space.shape), dtype=obs_dtype)
        self.next_obs = torch.zeros_like(self.obs)
        self.actions = torch.zeros((capacity, *action_shape), dtype=action_dtype)
        self.terminated = torch.zeros(capacity, dtype=torch.bool)
        self.rewards = torch.zeros(capacity, dtype=torch.float32) if rewards else None
        self.capacity = capacity
        self.pos = 0
        self.size = 0

    def _fields(self) -> tuple[str, ...]:
        return ("obs", "next_obs", "actions", "terminated") + (("rewards",) if self.rewards is not None else ())

    def add(self, obs: np.ndarray, actions: torch.Tensor, next_obs: np.ndarray, terminated: np.ndarray,
            rewards: np.ndarray | None = None) -> None:
        n = len(obs)
        # a slice where the rows do not wrap around (the usual case: no index tensor per step)
        idx = slice(self.pos, self.pos + n) if self.pos + n <= self.capacity else \
            (self.pos + torch.arange(n)) % self.capacity
        self.obs[idx] = torch.as_tensor(obs).to(self.obs.dtype)
        self.next_obs[idx] = torch.as_tensor(next_obs).to(self.obs.dtype)
        self.actions[idx] = actions.to(self.actions.dtype).reshape(n, *self.actions.shape[1:])
        self.terminated[idx] = torch.as_tensor(terminated)
        if self.rewards is not None:
            self.rewards[idx] = torch.as_tensor(rewards, dtype=torch.float32)
        self.pos = (self.pos + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, n: int, generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """``n`` transitions drawn uniformly with replacement (``rewards`` too where kept)."""
        idx = torch.randint(self.size, (n,), generator=generator)
        return {name: getattr(self, name)[idx] for name in self._fields()}

    def latest(self, n: int) -> dict[str, torch.Tensor]:
        """The ``n`` transitions written last (at most :attr:`size`), oldest first."""
        n = min(n, self.size)
        idx = (self.pos - n + torch.arange(n)) % self.capacity
        return {name: getattr(self, name)[idx] for name in self._fields()}

    def tensors(self) -> dict[str, torch.Tensor]:
        """The filled part and where it writes next (what a checkpoint keeps)."""
        return {**{f"replay/{name}": getattr(self, name)[:self.size] for name in self._fields()},
                "replay/pos": torch.tensor(self.pos, dtype=torch.int64)}

    def load_tensors(self, tensors: dict[str, torch.Tensor]) -> None:
        """Refill from :meth:`tensors`, after checking they fit this replay."""
        if not tensors:
            return
        n = tensors["replay/obs"].shape[0]
        pos = int(tensors["replay/pos"])
        if n > self.capacity or not 0 <= pos < self.capacity or (n < self.capacity and pos != n % self.capacity):
            raise ValueError(f"replay of {n} transitions at position {pos} does not fit a capacity of {self.capacity}")
        if set(tensors) != {f"replay/{name}" for name in self._fields()} | {"replay/pos"}:
            raise ValueError(f"replay tensors {sorted(tensors)} are not this replay's "
                             f"({', '.join(self._fields())} and pos)")
        for name in self._fields():
            value, like = tensors[f"replay/{name}"], getattr(self, name)
            if value.dtype != like.dtype or tuple(value.shape) != (n, *like.shape[1:]):
                raise ValueError(f"replay/{name} has shape {tuple(value.shape)} ({value.dtype}), "
                                 f"expected {(n, *like.shape[1:])} ({like.dtype})")
            like[:n] = value
        self.size, self.pos = n, pos


class OnlineCollector:
    """Steps ``venv`` with ``act(obs) -> (actions as stored, actions as sent to the env)`` and
    stores every transition in ``replay``; counts frames and training episodes."""

    def __init__(self, venv: VecEnv, replay: OnlineReplay, act: Callable[[np.ndarray], tuple[torch.Tensor, np.ndarray]]):
        self.venv = venv
        self.replay = replay
        self.act = act
        self.obs = venv.reset()
        self.frames = 0
        self.stats = EpisodeStats()
        self._ep_return = np.zeros(venv.num_envs)
        self._no_termination = np.zeros(venv.num_envs, dtype=bool)

    def step(self) -> None:
        """One step of every env (``n_envs`` frames)."""
        n = self.venv.num_envs
        actions, env_actions = self.act(self.obs)
        new_obs, rewards, dones, infos = self.venv.step(env_actions)
        self._ep_return += rewards
        next_obs, terminated = new_obs, self._no_termination
        if dones.any():
            # s' of a finished episode is its final observation, not the next episode's first
            next_obs, terminated = new_obs.copy(), np.zeros(n, dtype=bool)
            for i in np.flatnonzero(dones):
                info = infos[i]
                next_obs[i] = info["terminal_observation"]
                terminated[i] = not info.get("TimeLimit.truncated", False)
                self.stats.returns.append(float(self._ep_return[i]))
                self.stats.successes.append(bool(info.get("is_success", False)))
                self._ep_return[i] = 0.0
        self.replay.add(self.obs, actions, next_obs, terminated, rewards)
        self.obs = new_obs
        self.frames += n
