"""The IRL part of a learner: the loss J_IRL its reward minimises.

GAIL, VAIL, AIRL and PAGAR share it: GAIL, VAIL and AIRL minimise J_IRL alone; PAGAR
minimises J_IRL + c * (-Regret) (``pagar.py``), so anything implementing :class:`IRLObjective`
can be PAGAR's IRL part (``PAGAR(task, demos, irl="gail" | "vail" | "airl" | "firl")``).

Batches are dicts of tensors with keys ``obs``, ``actions``, ``next_obs``, ``terminated``
(and, for AIRL, ``log_probs``: :meth:`IRLObjective.prepare`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
import torch.nn.functional as F

from pagar_bench.algorithms.rollout import evaluate_policy
from pagar_bench.reward import LearnedReward, reward_from_logits


class IRLObjective:
    """J_IRL(theta) over expert and agent batches, for a reward module ``self.reward``."""

    name = "irl"

    def __init__(self, reward: LearnedReward):
        self.reward = reward

    def loss(self, expert: dict[str, torch.Tensor], agent: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        """J_IRL and scalar statistics to log."""
        raise NotImplementedError

    def loss_and_rewards(self, expert: dict[str, torch.Tensor], agent: dict[str, torch.Tensor],
                         others: Sequence[dict[str, torch.Tensor]] = (), clamp: bool = True):
        """J_IRL, its statistics, and the rewards (with gradient) of ``agent`` and of each of
        ``others``: ``(loss, stats, r_agent, [r_other, ...])``. PAGAR's regret needs the
        rewards of the same batches J_IRL reads; objectives that can, get them all from one
        forward pass through the reward network. ``clamp=False``: the rewards made finite
        but not clamped (:meth:`LearnedReward.unclamped`), so they keep their gradient where
        the clamp would cut it."""
        loss, stats = self.loss(expert, agent)
        read = self.reward if clamp else self.reward.unclamped
        return loss, stats, read(**_reward_args(agent)), [read(**_reward_args(b)) for b in others]

    def prepare(self, batch: dict[str, torch.Tensor], log_probs: torch.Tensor | None = None
                ) -> dict[str, torch.Tensor]:
        """``batch`` with what this objective reads beyond the transitions: nothing here (the
        same dict back); AIRL adds the policy's log pi(a|s) (``log_probs`` where the caller has
        them for the policy as it is now, else computed). Call it once per batch per reward
        update, not per step."""
        return batch

    def after_step(self, stats: dict[str, float]) -> None:
        """Dual or schedule updates after each reward step (VAIL's beta)."""

    def start_iteration(self) -> None:
        """Called before an iteration's reward steps (VAIL's ``beta_reset``)."""

    @torch.no_grad()
    def policy_rewards(self, batch: dict[str, torch.Tensor], clamp: bool = True) -> torch.Tensor:
        """The rewards PPO gets for ``batch`` (flat transitions): the reward's, clamped to its
        ``clip`` unless ``clamp=False`` (then made finite only)."""
        read = self.reward if clamp else self.reward.unclamped
        return read(**_reward_args(batch))

    def state(self) -> dict[str, float]:
        """Scalar state to checkpoint (e.g. beta)."""
        return {}

    def load_state(self, state: dict[str, float]) -> None:
        pass


def _reward_args(batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {"obs": batch["obs"], "actions": batch["actions"], "next_obs": batch.get("next_obs"),
            "terminated": batch.get("terminated")}


def _joined(batches: Sequence[dict[str, torch.Tensor]]) -> tuple[torch.Tensor, torch.Tensor, list[int]]:
    """Observations and actions of several batches, concatenated (for one forward pass), and
    their sizes (to split the outputs)."""
    sizes = [b["obs"].shape[0] for b in batches]
    if len(batches) == 1:
        return batches[0]["obs"], batches[0]["actions"], sizes
    obs = torch.cat([b["obs"] for b in batches])
    actions = torch.cat([b["actions"].reshape(n, -1) for b, n in zip(batches, sizes)])
    return obs, actions, sizes


def _gradient_penalty(reward: LearnedReward, expert: dict[str, torch.Tensor], agent: dict[str, torch.Tensor]) -> torch.Tensor:
    """Zero-centred gradient penalty on the expert inputs (continuous observations only)."""
    obs = expert["obs"].float().requires_grad_(True)
    logits = reward.logits(obs, expert["actions"])
    (grad,) = torch.autograd.grad(logits.sum(), obs, create_graph=True)
    return grad.pow(2).flatten(1).sum(1).mean()


class GAILObjective(IRLObjective):
    """GAIL's discriminator loss: BCE with agent label 1, expert label 0, summed over the two.

    J = E_agent[-log D] + E_expert[-log(1 - D)] (chance level 2 ln 2 = 1.386), with D = P(agent).
    """

    name = "gail"

    def __init__(self, reward: LearnedReward, grad_penalty: float = 0.0):
        super().__init__(reward)
        self.grad_penalty = grad_penalty

    @property
    def transform(self) -> str:
        """How PPO's reward is read off a logit (:func:`reward_from_logits`)."""
        return self.reward.transform

    def logits(self, batches: Sequence[dict[str, torch.Tensor]]) -> list[torch.Tensor]:
        """The discriminator's logits (sigmoid = P(agent)) of each batch, from one forward pass."""
        obs, actions, sizes = _joined(batches)
        return list(self.reward.logits(obs, actions).split(sizes))

    def loss(self, expert, agent):
        loss, stats, _, _ = self.loss_and_rewards(expert, agent, need_rewards=False)
        return loss, stats

    def loss_and_rewards(self, expert, agent, others=(), need_rewards=True, clamp=True):
        logits = self.logits([agent, expert, *others])
        agent_logits, expert_logits = logits[0], logits[1]
        loss_agent = F.binary_cross_entropy_with_logits(agent_logits, torch.ones_like(agent_logits))
        loss_expert = F.binary_cross_entropy_with_logits(expert_logits, torch.zeros_like(expert_logits))
        loss = loss_agent + loss_expert
        with torch.no_grad():
            monitor = torch.stack([loss, (agent_logits > 0).float().mean(), (expert_logits < 0).float().mean()]).tolist()
        stats = {"irl_loss": monitor[0], "disc_agent_acc": monitor[1], "disc_expert_acc": monitor[2]}
        if self.grad_penalty > 0 and expert["obs"].dtype.is_floating_point:
            gp = _gradient_penalty(self.reward, expert, agent)
            loss = loss + self.grad_penalty * gp
            stats["grad_penalty"] = gp.item()
        if not need_rewards:
            return loss, stats, None, []
        finish = self.reward.bounded if clamp else self.reward.finite
        rewards = [finish(reward_from_logits(x, self.transform)) for i, x in enumerate(logits) if i != 1]
        return loss, stats, rewards[0], rewards[1:]


class AIRLObjective(GAILObjective):
    """AIRL's discriminator (Fu, Luo & Levine, 2018): GAIL's loss on a structured logit.

    AIRL writes D_AIRL(s, a, s') = exp(f) / (exp(f) + pi(a|s)) = P(expert), with
    f = g(s) + gamma (1 - d) h(s') - h(s) (:meth:`AIRLReward.shaped`). Ours is D = P(agent)
    = 1 - D_AIRL, so its logit is

        logit = log pi(a|s) - f(s, a, s')      (AIRL's own logit, f - log pi, negated)

    and J = E_agent[-log D] + E_expert[-log(1 - D)] is GAIL's BCE on it. PPO's reward off the
    logit (``transform`` default) is -logit = f - log pi = log D_AIRL - log(1 - D_AIRL), AIRL's.
    log pi is ``policy``'s (the current one: the agent's, PAGAR's antagonist's) for every
    sample, expert ones too; a batch brings it as ``log_probs`` (:meth:`prepare`).
    """

    name = "airl"

    def __init__(self, reward: LearnedReward, policy: Any, transform: str = "log(1-D)-log(D)"):
        super().__init__(reward)
        self.policy = policy
        self._transform = transform

    @property
    def transform(self) -> str:
        return self._transform

    @torch.no_grad()
    def log_pi(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """log pi(a|s) of the policy as it is now, without gradient."""
        return evaluate_policy(self.policy, obs, actions)[1]

    def prepare(self, batch, log_probs=None):
        if "log_probs" in batch:
            return batch
        if log_probs is None:
            log_probs = self.log_pi(batch["obs"], batch["actions"])
        return {**batch, "log_probs": log_probs.reshape(batch["obs"].shape[0])}

    def logits(self, batches):
        batches = [self.prepare(b) for b in batches]
        sizes = [b["obs"].shape[0] for b in batches]
        obs = torch.cat([b["obs"] for b in batches])
        next_obs = torch.cat([b["next_obs"] for b in batches])
        terminated = torch.cat([b["terminated"].reshape(-1) for b in batches])
        log_pi = torch.cat([b["log_probs"] for b in batches])
        f = self.reward.shaped(obs, next_obs, terminated)
        return list((log_pi.to(f.dtype) - f).split(sizes))

    @torch.no_grad()
    def policy_rewards(self, batch, clamp=True):
        r = reward_from_logits(self.logits([batch])[0], self.transform)
        return self.reward.bounded(r) if clamp else self.reward.finite(r)


class VAILObjective(IRLObjective):
    """VAIL: GAIL on a variational bottleneck z ~ E(z | s, a), with a dual-ascended beta.

    J = E_agent[-log D(z)] + E_expert[-log(1 - D(z))] + beta (E[KL(E(z|s,a) || N(0, I))] - I_c)
    beta <- max(0, beta + alpha_beta (KL - I_c)) after every step, never reset.
    The reward reads the code's mean (``StateActionReward.logits``).
    """

    name = "vail"

    def __init__(self, reward: LearnedReward, info_constraint: float = 0.5, beta_lr: float = 1e-4,
                 beta: float = 0.0, *, beta_reset: bool = False, beta_update: str = "after_step",
                 reward_z: str = "mean"):
        super().__init__(reward)
        self.info_constraint = info_constraint
        self.beta_lr = beta_lr
        self.beta = beta
        self.beta_reset = beta_reset  # beta back to 0 before every iteration's steps (the PAGAR authors')
        self.beta_update = beta_update  # "before_step": beta moves on the step's KL before its loss is formed
        self.reward_z = reward_z  # "sample": PPO's rewards read a sampled code, not its mean

    def loss(self, expert, agent):
        loss, stats, _, _ = self.loss_and_rewards(expert, agent, need_rewards=False)
        return loss, stats

    def loss_and_rewards(self, expert, agent, others=(), need_rewards=True, clamp=True):
        obs, actions, sizes = _joined([agent, expert, *others])
        mean, logvar = self.reward.encode(obs, actions)
        n_ae = sizes[0] + sizes[1]
        mu, lv = mean[:n_ae], logvar[:n_ae]
        z = mu + torch.randn_like(mu) * (0.5 * lv).exp()
        # KL(N(mean, var) || N(0, I)) per sample
        kl_agent, kl_expert = (0.5 * (mu.pow(2) + lv.exp() - 1.0 - lv).sum(-1)).split(sizes[:2])
        agent_logits, expert_logits = self.reward.discriminate(z, actions[:n_ae]).split(sizes[:2])
        bce = (F.binary_cross_entropy_with_logits(agent_logits, torch.ones_like(agent_logits))
               + F.binary_cross_entropy_with_logits(expert_logits, torch.zeros_like(expert_logits)))
        kl = 0.5 * (kl_agent.mean() + kl_expert.mean())
        if self.beta_update == "before_step":
            self._move_beta(kl.detach().item())
        loss = bce + self.beta * (kl - self.info_constraint)
        with torch.no_grad():
            monitor = torch.stack([bce, kl, (agent_logits > 0).float().mean(),
                                   (expert_logits < 0).float().mean()]).tolist()
        # PAGAR's constraint J_IRL <= delta is on the discriminator's BCE: report it as irl_loss
        stats = {"irl_loss": monitor[0], "kl": monitor[1], "beta": self.beta,
                 "disc_agent_acc": monitor[2], "disc_expert_acc": monitor[3]}
        if not need_rewards:
            return loss, stats, None, []
        # the reward reads the code's mean (StateActionReward.logits)
        mean_logits = self.reward.discriminate(mean, actions).split(sizes)
        finish = self.reward.bounded if clamp else self.reward.finite
        rewards = [finish(reward_from_logits(x, self.reward.transform)) for i, x in enumerate(mean_logits) if i != 1]
        return loss, stats, rewards[0], rewards[1:]

    def after_step(self, stats):
        if self.beta_update == "after_step":
            self._move_beta(stats["kl"])

    def _move_beta(self, kl: float) -> None:
        if math.isfinite(kl):  # a NaN KL (skipped step) must not reset beta to 0
            self.beta = max(0.0, self.beta + self.beta_lr * (kl - self.info_constraint))

    def start_iteration(self):
        if self.beta_reset:
            self.beta = 0.0

    @torch.no_grad()
    def policy_rewards(self, batch, clamp=True):
        if self.reward_z == "mean":
            return super().policy_rewards(batch, clamp)
        # a code drawn from E(z | s, a) for each step, as the authors' rewards read it
        mean, logvar = self.reward.encode(batch["obs"], batch["actions"])
        z = mean + torch.randn_like(mean) * (0.5 * logvar).exp()
        r = reward_from_logits(self.reward.discriminate(z, batch["actions"]), self.reward.transform)
        return self.reward.bounded(r) if clamp else self.reward.finite(r)

    def state(self):
        return {"beta": self.beta}

    def load_state(self, state: dict[str, Any]):
        beta = float(state.get("beta", self.beta))
        if not 0.0 <= beta < math.inf:
            raise ValueError(f"VAIL's beta must be a non-negative number, got {beta}")
        self.beta = beta
