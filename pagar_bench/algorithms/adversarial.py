"""What the adversarial learners share: the discriminator's settings, its objective and its steps.

GAIL and VAIL train a discriminator D over (s, a) and pay the policy r = log(1 - D) - log D;
AIRL the same on D's structured logit; PAGAR trains the same discriminator with its regret
term added. :class:`AdversarialConfig` holds the settings of both the policy (PPO) and the
discriminator, :func:`make_irl` builds the GAIL, VAIL or AIRL objective J_IRL, and
:func:`reward_steps` takes the discriminator's gradient steps (:func:`agent_batches`: the agent
half they draw from, with ``disc_replay``). The decisions behind the defaults:
``docs/algorithms/gail.md``, ``docs/algorithms/airl.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, ClassVar

import torch

from pagar_bench.algorithms.irl import AIRLObjective, GAILObjective, IRLObjective, VAILObjective
from pagar_bench.algorithms.learner import ExpertBuffer
from pagar_bench.algorithms.memory import RolloutReplay
from pagar_bench.algorithms.ppo import PPOConfig, torch_ac_init
from pagar_bench.errors import PagarBenchError
from pagar_bench.reward import MAX_ENSEMBLE_MEMBERS, TRANSFORMS, make_reward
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
    # AIRL's reward (docs/algorithms/airl.md)
    airl_shaping: bool = True  # f = g(s) + gamma (1 - d) h(s') - h(s); False: f = g(s)
    # for a reward that trains a fresh agent (docs/algorithms/gail.md, "Remedies for transfer"); off by default
    disc_replay: int = setting(0, low=0, high=256)  # past rollouts the agent half of D's batches also draws from
    reward_ensemble: int = setting(1, low=1, high=MAX_ENSEMBLE_MEMBERS)  # the saved reward: mean of the last K snapshots
    reward_ensemble_every: int = setting(1, low=1, high=1_000_000)  # a snapshot every N iterations

    ADDED_FIELDS: ClassVar[dict[str, Any]] = {
        **PPOConfig.ADDED_FIELDS, "reward_first": True, "reward_clamp": True, "log_pi_reward": False,
        "reward_grad_clip": "none", "expert_batch": "sampled", "disc_action_encoding": "one-hot",
        "vail_head": "linear", "vail_reward_z": "mean", "beta_reset": False, "beta_update": "after_step",
        "airl_shaping": True, "disc_replay": 0, "reward_ensemble": 1, "reward_ensemble_every": 1}

    @classmethod
    def for_task(cls, task: TaskSpec, **overrides: Any) -> "AdversarialConfig":
        base = PPOConfig.for_task(task).__dict__.copy()
        if task.family in ("mujoco",):
            base["transform"] = "-log(D)"  # termination is failure there: a positive reward (docs)
        # MiniGrid: PPO sees the reward over its return's running std (docs/algorithms/gail.md)
        base["normalize_reward"] = task.family == "minigrid"
        base.update(overrides)
        return cls(**base)


def make_irl(name: str, reward_space: tuple, config: AdversarialConfig, algorithm: str, task_id: str,
             policy: Any = None) -> IRLObjective:
    """The IRL objective ``name`` ("gail", "vail" or "airl") with a fresh reward; AIRL's
    discriminator reads ``policy``'s log pi(a|s) (the policy whose samples are its agent's)."""
    obs_space, act_space = reward_space
    if name == "airl":
        return _make_airl(reward_space, config, algorithm, task_id, policy)
    bottleneck = config.bottleneck if name == "vail" else None
    reward = make_reward("state-action", obs_space, act_space, transform=config.transform,
                         bottleneck=bottleneck, clip=config.reward_clip, gamma=config.gamma,
                         algorithm=algorithm, task=task_id, action_encoding=config.disc_action_encoding,
                         **({"vail_head": config.vail_head} if name == "vail" else {}))
    if config.init == "torch-ac":
        torch_ac_init(reward)
    reward.serve_as = serving_reading(task_id, config.transform)
    if name == "gail":
        return GAILObjective(reward, grad_penalty=config.grad_penalty)
    if name == "vail":
        return VAILObjective(reward, info_constraint=config.info_constraint, beta_lr=config.beta_lr,
                             beta_reset=config.beta_reset, beta_update=config.beta_update,
                             reward_z=config.vail_reward_z)
    raise ValueError(name)


def serving_reading(task_id: str, transform: str) -> str | None:
    """The reading a fresh agent is served of a discriminator reward trained as ``transform`` on
    ``task_id`` (its card's ``serve_as``; None: as trained). On MiniGrid, where an episode ends
    only at the goal, the logit log(1-D) - log(D) pays every expert-like step a positive amount
    and the goal step no more, so an agent that stays among such states until the time limit
    out-earns one that finishes; it is served as the cost log(1-D), which pays only for ending
    well (docs/algorithms/gail.md, "The reading a fresh agent gets"). Elsewhere: as trained."""
    from pagar_bench.errors import UnknownTaskError
    from pagar_bench.tasks import spec

    try:
        family = spec(task_id).family
    except UnknownTaskError:  # a user's own env: no family known, as trained
        return None
    return "log(1-D)" if transform == "log(1-D)-log(D)" and family == "minigrid" else None


def _make_airl(reward_space: tuple, config: AdversarialConfig, algorithm: str, task_id: str,
               policy: Any) -> AIRLObjective:
    if policy is None:
        raise ValueError("AIRL's discriminator reads the policy's log pi(a|s): pass its policy")
    if config.grad_penalty:
        raise PagarBenchError("grad_penalty is GAIL's (on D's input); the AIRL objective takes none: leave it at 0")
    if config.disc_action_encoding != "one-hot":
        raise PagarBenchError("disc_action_encoding is a discriminator's over (s, a); AIRL's g and h read no "
                              "action (it enters D as log pi(a|s)): leave it at 'one-hot'")
    obs_space, act_space = reward_space
    reward = make_reward("airl", obs_space, act_space, shaping=config.airl_shaping, clip=config.reward_clip,
                         gamma=config.gamma, algorithm=algorithm, task=task_id)
    if config.init == "torch-ac":
        torch_ac_init(reward)
    reward.serve_as = "g"  # a fresh agent gets the state-only g (docs/algorithms/airl.md)
    return AIRLObjective(reward, policy, transform=config.transform)


def check_remedies(config: AdversarialConfig, irl: str) -> None:
    """Refuse a remedy the IRL part ``irl`` cannot take: ``disc_replay`` is a discriminator's."""
    if config.disc_replay and irl not in ("gail", "vail", "airl"):
        raise PagarBenchError(f"disc_replay replays past agent samples to a discriminator (gail, vail, airl); "
                              f"{irl!r} has none: leave it at 0")


def agent_batches(irl: IRLObjective, replay: RolloutReplay | None, batch: dict[str, torch.Tensor],
                  log_probs: torch.Tensor | None = None
                  ) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor], int | None]:
    """``(disc, batch, draw)`` for one reward update on a rollout's ``batch``: what the agent half
    of J_IRL's steps draws from (``batch``, or with ``disc_replay`` its union with the past
    rollouts kept, ``draw`` samples a step: as many as ``batch`` holds; None: no draw), and
    ``batch`` itself; each as the objective reads it (:meth:`IRLObjective.prepare`, with
    ``log_probs`` where the caller has the policy's as it is now)."""
    prepared = irl.prepare(batch, log_probs)
    if replay is None or not replay.batches:
        return prepared, prepared, None
    # the past samples' log pi are the policy's as it is now, like the expert's
    return irl.prepare(replay.union(batch)), prepared, batch["obs"].shape[0]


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
                 extra_loss=None, extra_batches: tuple = (), clamp_rewards: bool = True,
                 draw: int | None = None) -> dict[str, float]:
    """``steps`` (default ``config.reward_steps``) gradient steps on J_IRL, plus ``extra_loss`` if given.

    Each step's agent batch is ``agent``, or ``reward_batch`` samples of it drawn with
    replacement when that is set (else ``draw`` samples, when given: ``disc_replay``'s union
    of rollouts); it draws as many expert samples as the agent batch, or takes every expert
    frame (``expert_batch="all"``).
    ``extra_loss(r_agent, r_extra, stats)`` gets the rewards (with gradient) of the agent
    batch of the step and of each of ``extra_batches``, computed in the same forward pass as
    J_IRL (:meth:`IRLObjective.loss_and_rewards`; clamped unless ``clamp_rewards=False``),
    and J_IRL's statistics of the step, and returns ``(loss, stats)``. ``step(optimizer, loss, key)``
    takes the step (the learner's :meth:`Learner.finite_step`: a step whose loss or gradient
    is NaN/inf is skipped and counted, so a saturated discriminator cannot poison it).
    """
    n = agent["obs"].shape[0]
    size = config.reward_batch or draw or n
    stats: dict[str, float] = {}
    for _ in range(config.reward_steps if steps is None else steps):
        if size < n:
            idx = torch.randint(n, (size,), generator=generator)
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
