"""A PPO agent: one policy with its own envs, rollout collector and return scaler.

GAIL, VAIL and f-IRL each hold one; PAGAR holds two, the protagonist and the antagonist.
A learner scores the agent's rollouts with its learned reward, then the agent turns the
rewards into advantages (:meth:`PPOAgent.compute_advantages`) and updates its policy
(:meth:`PPOAgent.update`).
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.policies import ActorCriticPolicy

from pagar_bench.algorithms.ppo import PPOConfig, ReturnScaler, compute_gae, make_actor_critic, ppo_update
from pagar_bench.algorithms.rollout import CollectingAgent, Rollout, RolloutCollector, evaluate_policy, make_vec_env
from pagar_bench.tasks.spec import TaskSpec


class PPOAgent(CollectingAgent):
    """One PPO policy and what it acts and learns with.

    Args:
        task: the task whose envs the agent steps.
        config: PPO settings (``n_envs``, ``n_steps``, the update's).
        seed: the run seed: the envs' episode stream and, unless ``weight_seed``, the weights.
        stream: which of the run's episode streams the envs draw from (one per agent).
        weight_seed: the seed of the policy's initial weights.
        warn: the owning learner's fault counter, called as ``warn(key, count)``.
    """

    def __init__(self, task: TaskSpec, config: PPOConfig, seed: int, *, stream: int = 0,
                 weight_seed: int | None = None, warn: Callable[[str, int], None] | None = None):
        self.config = config
        self.venv = make_vec_env(task, config.n_envs, seed, stream=stream)
        self.model: PPO = make_actor_critic(self.venv, config, seed if weight_seed is None else weight_seed)
        self.collector = RolloutCollector(self.venv, self.model.policy)
        self.scaler = ReturnScaler(config.n_envs, config.gamma)
        self._warn = warn

    @property
    def policy(self) -> ActorCriticPolicy:
        """The SB3 actor-critic (``self.model.policy``)."""
        return self.model.policy

    def collect(self) -> Rollout:
        """``n_steps`` steps of every env under the current policy."""
        return self.collector.collect(self.config.n_steps)

    def compute_advantages(self, rollout: Rollout, rewards: torch.Tensor, normalize: bool) -> None:
        """Fill ``rollout``'s rewards, advantages and returns by GAE from the learned ``rewards``
        (divided by the running std of the discounted return where ``normalize``: what PPO sees,
        ``rollout.rewards``); NaN/inf advantages and returns become 0, counted."""
        if normalize:
            rewards = self.scaler(rewards.reshape(rollout.n_steps, -1), rollout.done())
        compute_gae(rollout, rewards, self.config.gamma, self.config.gae_lambda, self.config.bootstrap_timeouts)
        self.finite_advantages(rollout)

    def finite_advantages(self, rollout: Rollout) -> None:
        """Replace NaN/inf advantages and returns of ``rollout`` by 0 before a PPO update, counting them."""
        for name in ("advantages", "returns"):
            x = getattr(rollout, name)
            bad = ~torch.isfinite(x)
            if bool(bad.any()):
                if self._warn is not None:
                    self._warn(f"{name}_nonfinite", int(bad.sum()))
                setattr(rollout, name, torch.where(bad, torch.zeros_like(x), x))

    def update(self, rollouts: Sequence[tuple[Rollout, bool]], generator: torch.Generator,
               **options: Any) -> dict[str, float]:
        """One PPO update on ``rollouts`` (:func:`ppo_update`; ``options`` are its keywords)."""
        return ppo_update(self.policy, rollouts, self.config, generator, **options)

    @torch.no_grad()
    def log_probs(self, rollout: Rollout) -> torch.Tensor:
        """log pi(a|s) of this policy for every step of ``rollout`` (flat)."""
        _, logp, _, _ = evaluate_policy(self.policy, rollout.flat("obs"), rollout.flat("actions"))
        return logp


def iteration_metrics(reward_stats: dict[str, float], ppo_stats: dict[str, float], rewards: torch.Tensor,
                      agent: PPOAgent) -> dict[str, float]:
    """What a one-agent learner logs per iteration: the reward step's and PPO's statistics,
    the mean learned reward and the training episodes."""
    metrics = {f"reward/{k}": v for k, v in reward_stats.items()}
    metrics.update({f"policy/{k}": v for k, v in ppo_stats.items()})
    metrics["reward/mean_learned_reward"] = float(rewards.mean())
    metrics.update(agent.stats.drain())
    return metrics
