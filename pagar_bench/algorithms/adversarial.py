"""What the adversarial learners share: the discriminator's settings, its objective and its steps.

GAIL and VAIL train a discriminator D over (s, a) and pay the policy r = log(1 - D) - log D;
PAGAR trains the same discriminator with its regret term added. :class:`AdversarialConfig`
holds the settings of both the policy (PPO) and the discriminator, :func:`make_irl` builds
the GAIL or VAIL objective J_IRL, and :func:`reward_steps` takes the discriminator's gradient
steps. The decisions behind the defaults: ``docs/algorithms/gail.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import torch

from pagar_bench.algorithms.irl import GAILObjective, IRLObjective, VAILObjective
from pagar_bench.algorithms.learner import ExpertBuffer
from pagar_bench.algorithms.ppo import PPOConfig
from pagar_bench.reward import TRANSFORMS, make_reward
from pagar_bench.tasks.spec import TaskSpec
from pagar_bench.validation import setting


@dataclass
class AdversarialConfig(PPOConfig):
    """PPO settings plus the discriminator's (GAIL and VAIL, and PAGAR's IRL part)."""

    reward_lr: float = setting(1e-3, low=0.0, high=10.0)
    reward_steps: int = setting(4, low=1, high=10_000)
    reward_batch: int = setting(0, low=0, high=1 << 20)  # 0: the whole rollout against as many expert samples
    transform: str = setting("log(1-D)-log(D)", choices=TRANSFORMS)
    grad_penalty: float = setting(0.0, low=0.0, high=1e6)
    reward_clip: float = setting(10.0, positive=True)
    normalize_reward: bool = False  # PPO sees r / std(discounted return) (the learned reward stays r)
    # VAIL's bottleneck
    bottleneck: int = setting(32, low=1, high=4096)
    info_constraint: float = setting(0.5, low=0.0, high=1e6)
    beta_lr: float = setting(1e-4, low=0.0, high=10.0)

    @classmethod
    def for_task(cls, task: TaskSpec, **overrides: Any) -> "AdversarialConfig":
        base = PPOConfig.for_task(task).__dict__.copy()
        if task.family in ("mujoco",):
            base["transform"] = "-log(D)"  # termination is failure there: a positive reward (docs)
        # MiniGrid: PPO sees the reward over its return's running std (docs/algorithms/gail.md)
        base["normalize_reward"] = task.family == "minigrid"
        base.update(overrides)
        return cls(**base)


def make_irl(name: str, reward_space: tuple, config: AdversarialConfig, algorithm: str, task_id: str) -> IRLObjective:
    """The IRL objective ``name`` ("gail" or "vail") with a fresh discriminator reward."""
    obs_space, act_space = reward_space
    bottleneck = config.bottleneck if name == "vail" else None
    reward = make_reward("state-action", obs_space, act_space, transform=config.transform,
                         bottleneck=bottleneck, clip=config.reward_clip, gamma=config.gamma,
                         algorithm=algorithm, task=task_id)
    if name == "gail":
        return GAILObjective(reward, grad_penalty=config.grad_penalty)
    if name == "vail":
        return VAILObjective(reward, info_constraint=config.info_constraint, beta_lr=config.beta_lr)
    raise ValueError(name)


def reward_steps(irl: IRLObjective, optimizer: torch.optim.Optimizer, expert: ExpertBuffer,
                 agent: dict[str, torch.Tensor], config: AdversarialConfig, generator: torch.Generator,
                 step: Callable[[torch.optim.Optimizer, torch.Tensor, str], bool], *, steps: int | None = None,
                 extra_loss=None, extra_batches: tuple = (), clamp_rewards: bool = True) -> dict[str, float]:
    """``steps`` (default ``config.reward_steps``) gradient steps on J_IRL, plus ``extra_loss`` if given.

    Each step draws as many expert samples as the agent batch (a ``reward_batch`` subsample
    of ``agent`` when that is set). ``extra_loss(r_agent, r_extra)`` gets the rewards (with
    gradient) of the agent batch of the step and of each of ``extra_batches``, computed in
    the same forward pass as J_IRL (:meth:`IRLObjective.loss_and_rewards`; clamped unless
    ``clamp_rewards=False``), and returns ``(loss, stats)``. ``step(optimizer, loss, key)``
    takes the step (the learner's :meth:`Learner.finite_step`: a step whose loss or gradient
    is NaN/inf is skipped and counted, so a saturated discriminator cannot poison it).
    """
    n = agent["obs"].shape[0]
    stats: dict[str, float] = {}
    for _ in range(config.reward_steps if steps is None else steps):
        if config.reward_batch and config.reward_batch < n:
            idx = torch.randint(n, (config.reward_batch,), generator=generator)
            agent_mb = {k: v[idx] for k, v in agent.items()}
        else:
            agent_mb = agent
        expert_mb = expert.sample(agent_mb["obs"].shape[0], generator)
        if extra_loss is None:
            loss, stats = irl.loss(expert_mb, agent_mb)
        else:
            loss, stats, r_agent, r_extra = irl.loss_and_rewards(expert_mb, agent_mb, extra_batches,
                                                                 clamp=clamp_rewards)
            extra, extra_stats = extra_loss(r_agent, r_extra)
            loss = loss + extra
            stats.update(extra_stats)
        step(optimizer, loss, "reward")
        irl.after_step(stats)
    return stats
