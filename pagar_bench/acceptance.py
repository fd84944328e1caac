"""Acceptance evaluation (Definition 1 of the paper): is a policy in the task's Pi_acc?

A policy is acceptable for a task when its success rate on held-out episodes is at
least the task's threshold ``p``. Held-out means evaluation seeds
(:func:`pagar_bench.tasks.eval_seeds`), which by construction never coincide with
training or demonstration seeds.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, Callable, Sequence

import gymnasium as gym
import numpy as np

from pagar_bench.errors import PagarBenchError
from pagar_bench.policy import as_action_fn
from pagar_bench.tasks import eval_seeds, spec
from pagar_bench.tasks.seeds import kind_of
from pagar_bench.tasks.spec import TaskSpec
from pagar_bench.wrappers.success import SuccessInfo


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (95% by default)."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


@dataclass
class EvaluationResult:
    """The outcome of :func:`evaluate`.

    ``acceptable`` applies Definition 1 to the point estimate (success rate >= threshold);
    ``ci_low``/``ci_high`` is the Wilson 95% interval of the success rate, so
    ``ci_low >= threshold`` is the confident version of the verdict.
    """

    task: str
    episodes: int
    successes: int
    success_rate: float
    ci_low: float
    ci_high: float
    mean_return: float
    std_return: float
    mean_length: float
    threshold: float
    acceptable: bool
    seeds: list[int] = field(repr=False)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def __str__(self) -> str:
        verdict = "acceptable" if self.acceptable else "not acceptable"
        return (f"{self.task}: success {self.success_rate:.3f} [{self.ci_low:.3f}, {self.ci_high:.3f}] "
                f"over {self.episodes} held-out episodes, return {self.mean_return:.2f} "
                f"-> {verdict} (p = {self.threshold})")


def _with_success_info(env: gym.Env, task: TaskSpec) -> gym.Env:
    """``env`` itself if it already reports ``is_success``, else wrapped so it does."""
    inner = env
    while isinstance(inner, gym.Wrapper):
        if isinstance(inner, SuccessInfo):
            return env
        inner = inner.env
    return SuccessInfo(env, task.success)


Episodes = tuple[list[float], list[int], list[bool]]


def _is_sb3_model(policy: Any) -> bool:
    # only real SB3 models are known to predict a batch; other objects with .predict may not
    from stable_baselines3.common.base_class import BaseAlgorithm

    return isinstance(policy, BaseAlgorithm)


@dataclass
class EpisodeTrace:
    """What :func:`play_episode` saw, step by step: ``observations`` holds the reset
    observation and then each step's (one more than ``actions`` and ``rewards``)."""

    observations: list = field(default_factory=list)
    actions: list = field(default_factory=list)
    rewards: list = field(default_factory=list)
    terminated: bool = False
    truncated: bool = False


def play_episode(env: gym.Env, act: Callable[[Any], Any], seed: int,
                 trace: EpisodeTrace | None = None) -> tuple[float, int, dict]:
    """Play one episode of ``env`` from ``reset(seed=seed)``, acting ``act(obs)``.

    Returns ``(return, length, info of the last step)``; with ``trace`` (an empty
    :class:`EpisodeTrace`) the episode's observations, actions and rewards are kept in it too.
    The one single-env rollout loop: held-out evaluation (:func:`evaluate`), recording
    demonstrations (:func:`pagar_bench.demos.record`), the locomotion trainer's checkpoint
    evaluation, the experts benchmark, the tests; noise or checks on the action go into ``act``.
    """
    obs, _ = env.reset(seed=seed)
    if trace is not None:
        trace.observations.append(obs)
    total, length = 0.0, 0
    while True:
        action = act(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        length += 1
        if trace is not None:
            trace.observations.append(obs)
            trace.actions.append(np.asarray(action))
            trace.rewards.append(float(reward))
        if terminated or truncated:
            if trace is not None:
                trace.terminated, trace.truncated = bool(terminated), bool(truncated)
            return total, length, info


def _episodes_one_env(policy: Any, task: TaskSpec, seeds: Sequence[int], deterministic: bool,
                      env: gym.Env | None) -> Episodes:
    own_env = env is None
    env = task.make() if own_env else _with_success_info(env, task)
    act = as_action_fn(policy, env, task, deterministic=deterministic, rng=np.random.default_rng(seeds[0]))
    returns, lengths, flags = [], [], []
    try:
        for s in seeds:
            total, steps, info = play_episode(env, act, s)
            flags.append(bool(info.get("is_success", False)))
            returns.append(total)
            lengths.append(steps)
    finally:
        if own_env:
            env.close()
    return returns, lengths, flags


def _batch_actor(model: Any, deterministic: bool) -> Callable[[np.ndarray], np.ndarray]:
    """``obs batch -> actions`` as ``model.predict`` gives them; for the mean action of a Gaussian
    actor-critic the same actions computed without SB3's per-call overhead."""
    from pagar_bench.algorithms.rollout import greedy_gaussian_actor  # torch and SB3: only for SB3 models

    fast = greedy_gaussian_actor(model) if deterministic else None
    if fast is not None:
        return fast
    return lambda obs: model.predict(obs, deterministic=deterministic)[0]


def _episodes_batched(model: Any, task: TaskSpec, seeds: Sequence[int], deterministic: bool,
                      n_envs: int) -> Episodes:
    """The same episodes (one per seed) on ``n_envs`` envs at once: one ``predict`` per step
    for the whole batch instead of one per env. Results come back in seed order."""
    act = _batch_actor(model, deterministic)
    envs = [task.make() for _ in range(min(n_envs, len(seeds)))]
    pending = list(enumerate(seeds))
    slot: dict[int, list] = {}  # env index -> [episode index, obs, return, length]
    out: dict[int, tuple[float, int, bool]] = {}

    def start(i: int) -> None:
        k, seed = pending.pop(0)
        obs, _ = envs[i].reset(seed=seed)
        slot[i] = [k, obs, 0.0, 0]

    try:
        for i in range(len(envs)):
            start(i)
        while slot:
            active = sorted(slot)
            actions = act(np.stack([slot[i][1] for i in active]))
            for j, i in enumerate(active):
                obs, reward, terminated, truncated, info = envs[i].step(actions[j])
                entry = slot[i]
                entry[1], entry[2], entry[3] = obs, entry[2] + float(reward), entry[3] + 1
                if terminated or truncated:
                    out[entry[0]] = (entry[2], entry[3], bool(info.get("is_success", False)))
                    del slot[i]
                    if pending:
                        start(i)
    finally:
        for env in envs:
            env.close()
    ordered = [out[k] for k in range(len(seeds))]
    return [r for r, _, _ in ordered], [n for _, n, _ in ordered], [f for _, _, f in ordered]


def evaluate(
    policy: Any,
    task: str | TaskSpec,
    episodes: int = 100,
    seeds: Sequence[int] | None = None,
    *,
    deterministic: bool = True,
    env: gym.Env | None = None,
    start: int = 0,
    n_envs: int = 16,
) -> EvaluationResult:
    """Success rate, its confidence interval, mean return, and the acceptance verdict.

    Args:
        policy: an SB3 model, a callable ``obs -> action``, ``"expert"`` or ``"random"``.
        task: a task id or spec.
        episodes: number of held-out episodes (ignored when ``seeds`` is given).
        seeds: explicit held-out seeds; each must lie in the evaluation range.
        deterministic: SB3 ``predict(deterministic=...)``.
        env: an env of the task to use instead of a fresh one (e.g. a transfer target).
        start: offset into the evaluation range (to draw a different held-out set).
        n_envs: episodes run side by side for SB3 models (one ``predict`` per step for the
            batch); callables and experts run one episode at a time.
    """
    task = spec(task)
    if seeds is None:
        if episodes <= 0:
            raise PagarBenchError(f"episodes must be positive, got {episodes}")
        seeds = eval_seeds(episodes, start)
    else:
        seeds = [int(s) for s in seeds]
        leaked = [s for s in seeds if kind_of(s) != "eval"]
        if leaked:
            raise PagarBenchError(
                f"evaluation seeds must be held out, but {leaked[:3]} are not in the evaluation range; "
                "use pagar_bench.tasks.eval_seeds(n)"
            )
    if env is None and n_envs > 1 and _is_sb3_model(policy):
        returns, lengths, flags = _episodes_batched(policy, task, seeds, deterministic, n_envs)
    else:
        returns, lengths, flags = _episodes_one_env(policy, task, seeds, deterministic, env)
    successes = int(sum(flags))
    n = len(seeds)
    rate = successes / n
    lo, hi = wilson_interval(successes, n)
    return EvaluationResult(
        task=task.id,
        episodes=n,
        successes=successes,
        success_rate=rate,
        ci_low=lo,
        ci_high=hi,
        mean_return=float(np.mean(returns)),
        std_return=float(np.std(returns)),
        mean_length=float(np.mean(lengths)),
        threshold=task.acceptance,
        acceptable=rate >= task.acceptance,
        seeds=list(seeds),
    )
