"""``SuccessInfo``: put the task's success verdict into ``info["is_success"]``.

A success predicate is a function of how an episode ended (:class:`EpisodeOutcome`); the
tasks (``pagar_bench.tasks``) give one to each env they make through this wrapper.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import gymnasium as gym


@dataclass
class EpisodeOutcome:
    """How an episode ended; what a success predicate is given.

    Attributes:
        env: the unwrapped env, in its final state.
        info: the ``info`` dict of the final step, as the base env returned it.
        episode_return: undiscounted sum of the env's own rewards.
        length: number of steps taken.
        terminated: the episode reached a terminal state.
        truncated: the episode was cut by a time limit.
    """

    env: gym.Env
    info: dict
    episode_return: float
    length: int
    terminated: bool
    truncated: bool


SuccessPredicate = Callable[[EpisodeOutcome], bool]



class SuccessInfo(gym.Wrapper):
    """Adds ``info["is_success"]`` (a bool) on the last step of every episode.

    The verdict comes from the task's success predicate applied to the episode's outcome;
    ``is_success`` is the key SB3's ``Monitor`` and ``EvalCallback`` read. Steps before the
    last carry no ``is_success`` key, so a running success rate is never polluted by
    unfinished episodes.
    """

    def __init__(self, env: gym.Env, success: SuccessPredicate):
        super().__init__(env)
        self._success = success
        self._return = 0.0
        self._length = 0

    def reset(self, **kwargs: Any):
        self._return = 0.0
        self._length = 0
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._return += float(reward)
        self._length += 1
        if terminated or truncated:
            outcome = EpisodeOutcome(
                env=self.env.unwrapped,
                info=info,
                episode_return=self._return,
                length=self._length,
                terminated=bool(terminated),
                truncated=bool(truncated),
            )
            info = dict(info)
            info["is_success"] = bool(self._success(outcome))
        return obs, reward, terminated, truncated, info
