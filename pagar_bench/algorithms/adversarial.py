"""What the adversarial learners share: the discriminator's settings, its objective and its steps.

GAIL and VAIL train a discriminator D over (s, a) and pay the policy r = log(1 - D) - log D;
PAGAR trains the same discriminator with its regret term added. :class:`AdversarialConfig`
holds the settings of both the policy (PPO) and the discriminator, :func:`make_irl` builds
the GAIL or VAIL objective J_IRL, and :func:`reward_steps` takes the discriminator's gradient
steps. The decisions behind the defaults: ``docs/algorithms/gail.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, ClassVar

import torch

from pagar_bench.algorithms.irl import GAILObjective, IRLObjective, VAILObjective
from pagar_bench.algorithms.learner import ExpertBuffer
from pagar_bench.algorithms.ppo import PPOConfig, torch_ac_init
from pagar_bench.reward import TRANSFORMS, make_reward
from pagar_bench.tasks.spec import TaskSpec
from pagar_bench.validation import setting


#: what a discriminator step does with its gradient (:meth:`Learner.clipped_step`)
REWARD_GRAD_CLIPS = ("none", "norm", "nan_to_num")
#: the expert samples of each discriminator step: as many as the agent batch, drawn; or every frame
EXPERT_BATCHES = ("sampled", "all")
#: when a dual variable (VAIL's beta, PAGAR's c) moves on a step's constraint value
DUAL_UPDATES = ("after_step", "before_step")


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
    # the PAGAR authors' MiniGrid code as settings (docs/algorithms/gail.md, "The authors' protocol as settings")
    reward_first: bool = True  # the reward steps on a rollout before scoring it (False: reward last)
    reward_clamp: bool = True  # PPO's rewards clamped to +-reward_clip (False: made finite only)
    log_pi_reward: bool = False  # GAIL and VAIL: PPO maximises r + log pi(a|s) (PAGAR: policy_reward)
    reward_grad_clip: str = setting("none", choices=REWARD_GRAD_CLIPS)  # the discriminator's gradient
    expert_batch: str = setting("sampled", choices=EXPERT_BATCHES)  # each step's expert samples
    disc_action_encoding: str = setting("one-hot", choices=("one-hot", "index"))  # a Discrete action into D
    vail_head: str = setting("linear", choices=("linear", "categorical"))  # what scores VAIL's code
    vail_reward_z: str = setting("mean", choices=("mean", "sample"))  # the code PPO's rewards read
    beta_reset: bool = False  # VAIL's beta back to 0 before every iteration's steps
    beta_update: str = setting("after_step", choices=DUAL_UPDATES)  # beta moves on a step's KL after / before it

    ADDED_FIELDS: ClassVar[dict[str, Any]] = {
        **PPOConfig.ADDED_FIELDS, "reward_first": True, "reward_clamp": True, "log_pi_reward": False,
        "reward_grad_clip": "none", "expert_batch": "sampled", "disc_action_encoding": "one-hot",
        "vail_head": "linear", "vail_reward_z": "mean", "beta_reset": False, "beta_update": "after_step"}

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
                         algorithm=algorithm, task=task_id, action_encoding=config.disc_action_encoding,
                         **({"vail_head": config.vail_head} if name == "vail" else {}))
    if config.init == "torch-ac":
        torch_ac_init(reward)
    if name == "gail":
        return GAILObjective(reward, grad_penalty=config.grad_penalty)
    if name == "vail":
        return VAILObjective(reward, info_constraint=config.info_constraint, beta_lr=config.beta_lr,
                             beta_reset=config.beta_reset, beta_update=config.beta_update,
                             reward_z=config.vail_reward_z)
    raise ValueError(name)


def reward_stepper(learner: Any) -> Callable[[torch.optim.Optimizer, torch.Tensor, str], bool]:
    """The ``step`` :func:`reward_steps` takes for ``learner``: its :meth:`Learner.clipped_step`
    with the gradient treated as ``reward_grad_clip`` says (``"none"``: :meth:`Learner.finite_step`)."""
    c = learner.config
    if c.reward_grad_clip == "none":
        return learner.finite_step
    return lambda optimizer, loss, key: learner.clipped_step(optimizer, loss, key, c.reward_grad_clip,
                                                             c.max_grad_norm)


def reward_steps(irl: IRLObjective, optimizer: torch.optim.Optimizer, expert: ExpertBuffer,
                 agent: dict[str, torch.Tensor], config: AdversarialConfig, generator: torch.Generator,
                 step: Callable[[torch.optim.Optimizer, torch.Tensor, str], bool], *, steps: int | None = None,
                 extra_loss=None, extra_batches: tuple = (), clamp_rewards: bool = True) -> dict[str, float]:
    """``steps`` (default ``config.reward_steps``) gradient steps on J_IRL, plus ``extra_loss`` if given.

    Each step draws as many expert samples as the agent batch (a ``reward_batch`` subsample
    of ``agent`` when that is set), or takes every expert frame (``expert_batch="all"``).
    ``extra_loss(r_agent, r_extra, stats)`` gets the rewards (with gradient) of the agent
    batch of the step and of each of ``extra_batches``, computed in the same forward pass as
    J_IRL (:meth:`IRLObjective.loss_and_rewards`; clamped unless ``clamp_rewards=False``),
    and J_IRL's statistics of the step, and returns ``(loss, stats)``. ``step(optimizer, loss, key)``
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
        expert_mb = expert.all() if config.expert_batch == "all" else expert.sample(agent_mb["obs"].shape[0], generator)
        if extra_loss is None:
            loss, stats = irl.loss(expert_mb, agent_mb)
        else:
            loss, stats, r_agent, r_extra = irl.loss_and_rewards(expert_mb, agent_mb, extra_batches,
                                                                 clamp=clamp_rewards)
            extra, extra_stats = extra_loss(r_agent, r_extra, stats)
            loss = loss + extra
            stats.update(extra_stats)
        step(optimizer, loss, "reward")
        irl.after_step(stats)
    return stats
