"""The IRL part of a learner: the loss J_IRL its reward minimises.

GAIL, VAIL and PAGAR share it: GAIL and VAIL minimise J_IRL alone; PAGAR minimises
J_IRL + c * (-Regret) (``pagar.py``), so anything implementing :class:`IRLObjective` can
be PAGAR's IRL part (``PAGAR(task, demos, irl="gail" | "vail" | "firl")``).

Batches are dicts of tensors with keys ``obs``, ``actions``, ``next_obs``, ``terminated``.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F

from pagar_bench.reward import LearnedReward


class IRLObjective:
    """J_IRL(theta) over expert and agent batches, for a reward module ``self.reward``."""

    name = "irl"

    def __init__(self, reward: LearnedReward):
        self.reward = reward

    def loss(self, expert: dict[str, torch.Tensor], agent: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        """J_IRL and scalar statistics to log."""
        raise NotImplementedError

    def after_step(self, stats: dict[str, float]) -> None:
        """Dual or schedule updates after each reward step (VAIL's beta)."""

    def state(self) -> dict[str, float]:
        """Scalar state to checkpoint (e.g. beta)."""
        return {}

    def load_state(self, state: dict[str, float]) -> None:
        pass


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

    def loss(self, expert, agent):
        agent_logits = self.reward.logits(agent["obs"], agent["actions"])
        expert_logits = self.reward.logits(expert["obs"], expert["actions"])
        loss_agent = F.binary_cross_entropy_with_logits(agent_logits, torch.ones_like(agent_logits))
        loss_expert = F.binary_cross_entropy_with_logits(expert_logits, torch.zeros_like(expert_logits))
        loss = loss_agent + loss_expert
        stats = {
            "irl_loss": loss.item(),
            "disc_agent_acc": float((agent_logits > 0).float().mean()),
            "disc_expert_acc": float((expert_logits < 0).float().mean()),
        }
        if self.grad_penalty > 0 and expert["obs"].dtype.is_floating_point:
            gp = _gradient_penalty(self.reward, expert, agent)
            loss = loss + self.grad_penalty * gp
            stats["grad_penalty"] = gp.item()
        return loss, stats


class VAILObjective(IRLObjective):
    """VAIL: GAIL on a variational bottleneck z ~ E(z | s, a), with a dual-ascended beta.

    J = E_agent[-log D(z)] + E_expert[-log(1 - D(z))] + beta (E[KL(E(z|s,a) || N(0, I))] - I_c)
    beta <- max(0, beta + alpha_beta (KL - I_c)) after every step, never reset.
    The reward reads the code's mean (``StateActionReward.logits``).
    """

    name = "vail"

    def __init__(self, reward: LearnedReward, info_constraint: float = 0.5, beta_lr: float = 1e-4,
                 beta: float = 0.0):
        super().__init__(reward)
        self.info_constraint = info_constraint
        self.beta_lr = beta_lr
        self.beta = beta

    def _codes(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        mean, logvar = self.reward.encode(batch["obs"], batch["actions"])
        z = mean + torch.randn_like(mean) * (0.5 * logvar).exp()
        # KL(N(mean, var) || N(0, I)) per sample
        kl = 0.5 * (mean.pow(2) + logvar.exp() - 1.0 - logvar).sum(-1)
        return self.reward.discriminate(z), kl

    def loss(self, expert, agent):
        agent_logits, kl_agent = self._codes(agent)
        expert_logits, kl_expert = self._codes(expert)
        bce = (F.binary_cross_entropy_with_logits(agent_logits, torch.ones_like(agent_logits))
               + F.binary_cross_entropy_with_logits(expert_logits, torch.zeros_like(expert_logits)))
        kl = 0.5 * (kl_agent.mean() + kl_expert.mean())
        loss = bce + self.beta * (kl - self.info_constraint)
        # PAGAR's constraint J_IRL <= delta is on the discriminator's BCE: report it as irl_loss
        return loss, {"irl_loss": bce.item(), "kl": kl.item(), "beta": self.beta,
                      "disc_agent_acc": float((agent_logits > 0).float().mean()),
                      "disc_expert_acc": float((expert_logits < 0).float().mean())}

    def after_step(self, stats):
        self.beta = max(0.0, self.beta + self.beta_lr * (stats["kl"] - self.info_constraint))

    def state(self):
        return {"beta": self.beta}

    def load_state(self, state: dict[str, Any]):
        self.beta = float(state.get("beta", self.beta))
