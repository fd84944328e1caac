"""Turning "a policy" in any of its forms into one function ``obs -> action``.

Evaluation and demonstration recording accept the same things: an SB3 model (anything
with ``predict``), a plain callable ``obs -> action``, or the strings ``"expert"`` (the
task's scripted expert acting in that env) and ``"random"``.
"""

from __future__ import annotations

from typing import Any, Callable

import gymnasium as gym
import numpy as np

from pagar_bench.errors import PagarBenchError
from pagar_bench.experts import make_expert

ActionFn = Callable[[Any], Any]


def as_action_fn(policy: Any, env: gym.Env, task: Any = None, deterministic: bool = True,
                 rng: np.random.Generator | None = None) -> ActionFn:
    """One function ``obs -> action`` acting in ``env`` for ``policy``.

    Args:
        policy: an SB3 model, a callable, ``"expert"`` or ``"random"``.
        env: the env the policy acts in (experts read its true state).
        task: the task id or spec (needed for ``"expert"``).
        deterministic: passed to SB3's ``predict``.
        rng: source of randomness for ``"random"`` (a seeded default otherwise).
    """
    if isinstance(policy, str):
        if policy == "expert":
            if task is None:
                raise PagarBenchError("policy='expert' needs the task whose expert to use")
            return make_expert(task, env)
        if policy == "random":
            rng = rng if rng is not None else np.random.default_rng(0)
            space = env.action_space
            space.seed(int(rng.integers(2**31)))
            return lambda obs: space.sample()
        raise PagarBenchError(f"unknown policy {policy!r}: use 'expert', 'random', an SB3 model or a callable")
    if hasattr(policy, "predict"):
        def act(obs: Any) -> Any:
            action, _ = policy.predict(obs, deterministic=deterministic)
            return action

        return act
    if callable(policy):
        return policy
    raise PagarBenchError(
        f"cannot act with a {type(policy).__name__}: pass an SB3 model, a callable obs -> action, "
        "'expert' or 'random'"
    )


def add_noise(action: Any, space: gym.Space, epsilon: float, rng: np.random.Generator) -> Any:
    """An epsilon-noisy version of ``action``: for discrete spaces a uniformly random action
    with probability ``epsilon``; for boxes Gaussian noise of std ``epsilon`` times the half
    range, clipped to the bounds."""
    if epsilon <= 0:
        return action
    if isinstance(space, gym.spaces.Discrete):
        if rng.random() < epsilon:
            return np.int64(space.start + rng.integers(space.n))
        return action
    if isinstance(space, gym.spaces.Box):
        half = (space.high - space.low) / 2.0
        noisy = np.asarray(action, dtype=np.float64) + rng.normal(0.0, epsilon, size=space.shape) * half
        return np.clip(noisy, space.low, space.high).astype(space.dtype)
    raise PagarBenchError(f"noisy demonstrations are defined for Discrete and Box actions, not {space!r}")
