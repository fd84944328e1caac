"""PAGAR: protagonist-antagonist guided adversarial reward (Zhou & Li, NeurIPS 2024).

The protagonist pi_P minimises the worst-case regret over rewards under which the expert
is near-optimal (R_{E,delta} = {r : J_IRL(r) <= delta}):

    min_{pi_P} max_{r in R_{E,delta}} [ max_{pi_A} U_r(pi_A) - U_r(pi_P) ]

relaxed with a multiplier c: the reward minimises L = J_IRL + c * (-Regret_hat), and after
each reward step c <- c * exp(delta - J_IRL). One iteration: roll out pi_P and pi_A; the
reward steps on L over B_E, B_A, B_P (first, as our GAIL does); score both rollouts; PPO on
pi_P over B_P plus the clipped off-policy term on B_A (ratio pi_P / pi_A); PPO on pi_A over
B_A. The IRL part is any :class:`IRLObjective` (GAIL's, VAIL's, AIRL's or f-IRL's loss).
Every setting, each decision and its evidence: ``docs/algorithms/pagar.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar, Union

import torch
from gymnasium import spaces

from pagar_bench.algorithms.adversarial import (DUAL_UPDATES, AdversarialConfig, agent_batches, check_remedies,
                                                make_irl, reward_stepper, reward_steps)
from pagar_bench.algorithms.agent import PPOAgent
from pagar_bench.algorithms.f_irl import make_firl_objective
from pagar_bench.algorithms.learner import Learner, adam
from pagar_bench.algorithms.memory import AdversarialMemory
from pagar_bench.algorithms.rollout import Rollout, evaluate_policy
from pagar_bench.errors import PagarBenchError
from pagar_bench.reward import LearnedReward
from pagar_bench.tasks import spec
from pagar_bench.tasks.spec import TaskSpec
from pagar_bench.validation import setting

POLICY_REWARDS = ("discriminator", "corrected", "log-pi-A")
IRL_OBJECTIVES = ("gail", "vail", "airl", "firl")
#: the reward's regret loss: R_P and R_A (terms 1 and 2), or with the authors' windowed terms 3 and 4
PAIR_TERMS = ("1+2", "1+2+3+4")
#: how the regret pairs rewards with importance weights: sample by sample, or each reward with
#: every weight (the N x N outer product the authors' code computes)
PAIR_BROADCASTS = ("per_sample", "outer")
#: the r inside the regret: the reward, or the reward plus the other policy's log-prob (the authors')
REGRET_REWARDS = ("discriminator", "log-pi")
#: the policies the regret's ratios, log-probs and alpha are read from: as they are when the reward
#: steps, or as they collected the rollouts (the same unless the reward steps last)
REGRET_POLICIES = ("current", "collection")
#: log 1e-6, the authors' floor under the protagonist's reward and PAGAR-VAIL's regret reward on B_A
LOG_FLOOR = math.log(1e-6)
#: |log c| without bounds stays under this (exp stays a finite float64)
LOG_C_LIMIT = 700.0


@dataclass
class PAGARConfig(AdversarialConfig):
    """PPO and discriminator settings plus PAGAR's (defaults: the paper's MiniGrid runs)."""

    irl: str = setting("gail", choices=IRL_OBJECTIVES)
    multiplier: float = setting(1e-3, positive=True)  # c_0
    delta: float = 1.2  # bound on J_IRL: under GAIL's chance level 2 ln 2 = 1.386
    adaptive: bool = True  # False: c stays at `multiplier`
    c_min: float = setting(1e-2, positive=True)  # floor of c; wins over a smaller c_0
    c_max: float = setting(0.1, positive=True, at_least="c_min")  # ceiling of c
    ratio_clip: float = setting(20.0, low=0.0, high=1e6)
    off_policy_term: bool = True  # protagonist also learns from B_A (ratio pi_P / pi_A)
    off_policy_dual_clip: float = setting(3.0, low=0.0, high=1e6)  # bound on its negative-advantage surrogate (0: none)
    off_policy_entropy: bool = True  # that term pays the entropy bonus too
    regret_clamp: bool = True  # the regret reads the clamped rewards
    regret_slack_grad: bool = False  # let the slack C alpha^2 max|r| move the reward
    policy_reward: str = setting("corrected", choices=POLICY_REWARDS)  # what PPO maximises
    # the authors' MiniGrid code as settings (docs/algorithms/pagar.md, "The authors' protocol as settings")
    multiplier_bounds: bool = True  # False: c moves without the bounds [c_min, c_max]
    multiplier_update: str = setting("after_step", choices=DUAL_UPDATES)  # c moves on a step's J_IRL after / before it
    pair_terms: str = setting("1+2", choices=PAIR_TERMS)  # the terms of the reward's regret loss
    pair_broadcast: str = setting("per_sample", choices=PAIR_BROADCASTS)  # "outer": every reward with every weight
    regret_reward: str = setting("discriminator", choices=REGRET_REWARDS)  # the r inside the regret
    regret_floor: bool = False  # r on B_A floored at log 1e-6 (PAGAR-VAIL's code)
    alpha_per_batch: bool = False  # alpha of B_P's states in R_P, of B_A's in R_A (not one over both)
    ratio_clamp: bool = True  # the regret's importance ratios clamped to [0, ratio_clip]
    regret_policies: str = setting("current", choices=REGRET_POLICIES)  # whose log-probs the regret reads
    protagonist_reward_floor: bool = False  # r + log pi_A floored at log 1e-6 in the protagonist's reward
    off_policy_same_indices: bool = False  # B_A's minibatches take B_P's (step, env) positions
    antagonist_stream: str = setting("own", choices=("own", "same"))  # the antagonist's envs' episode seeds

    # fields added after runs were recorded, and the value those runs had (what the sweep
    # compares a record without the field against: pagar_bench.protocol.learner_diff)
    ADDED_FIELDS: ClassVar[dict[str, Any]] = {
        **AdversarialConfig.ADDED_FIELDS, "off_policy_entropy": True, "regret_clamp": True, "reward_first": False,
        "multiplier_bounds": True, "multiplier_update": "after_step", "pair_terms": "1+2",
        "pair_broadcast": "per_sample", "regret_reward": "discriminator", "regret_floor": False,
        "alpha_per_batch": False, "ratio_clamp": True, "regret_policies": "current",
        "protagonist_reward_floor": False, "off_policy_same_indices": False, "antagonist_stream": "own"}

    @classmethod
    def for_task(cls, task: TaskSpec, **overrides: Any) -> "PAGARConfig":
        base = AdversarialConfig.for_task(task).__dict__.copy()
        firl = overrides.get("irl") == "firl"
        # f-IRL's reward has no fixed scale (it drifts to the clamp): PPO needs it scaled
        base["normalize_reward"] = base["normalize_reward"] or firl
        # the log-prob corrections are read for a discriminator over (s, a) on MiniGrid
        base["policy_reward"] = "corrected" if task.family == "minigrid" and not firl else "discriminator"
        # f-IRL's own loop updates its reward after the policy, and PAGAR over f-IRL keeps that order
        base["reward_first"] = not firl
        base.update(overrides)
        return cls(**base)


def policy_distance(dist_p: torch.Tensor, dist_a: torch.Tensor, discrete: bool) -> torch.Tensor:
    """alpha: batch mean of ||pi_P(.|s) - pi_A(.|s)||_1 over the action probabilities
    (``discrete``), else of the squared distance of the Gaussian means."""
    if discrete:
        return (dist_p - dist_a).abs().sum(-1).mean()
    return (dist_p - dist_a).pow(2).sum(-1).mean()


class PerSample:
    """Rewards r_i, one per sample (any shape that broadcasts with its weights): what
    :func:`regret_estimate` and :func:`window_terms` read of a batch's rewards."""

    def __init__(self, r: torch.Tensor):
        self.r = r

    def weighted_mean(self, w: torch.Tensor) -> torch.Tensor:
        return (w * self.r).mean()

    def mean(self) -> torch.Tensor:
        return self.r.mean()

    def abs_max(self) -> torch.Tensor:
        return self.r.abs().max()

    def finite_mean(self) -> torch.Tensor:
        return _finite_mean(self.r)

    def window(self, own_logp: torch.Tensor, clip: float) -> tuple[torch.Tensor, torch.Tensor, int]:
        """sum(r w 1[w in 1 +- clip]) and sum(1[...]) over the finite products, w = exp(r - own_logp)
        with its gradient; and the window's size."""
        w = torch.exp(self.r - own_logp.detach())
        inside = ((w <= 1.0 + clip) & (w >= 1.0 - clip)).to(self.r.dtype).detach()
        product = self.r * w * inside
        finite = torch.isfinite(product)
        return product[finite].sum(), inside[finite].sum(), int(inside.sum())


class _Given(torch.autograd.Function):
    """``value`` as a function of ``g`` whose gradient is ``grad`` (both computed already)."""

    @staticmethod
    def forward(ctx, g: torch.Tensor, value: torch.Tensor, grad: torch.Tensor) -> torch.Tensor:
        ctx.save_for_backward(grad)
        return value.clone()

    @staticmethod
    def backward(ctx, out: torch.Tensor):
        (grad,) = ctx.saved_tensors
        return out * grad, None, None


class Outer:
    """The N x M rewards r_ij = g_i + l_j (floored at ``floor`` where given) of the authors'
    broadcast: reward i of the discriminator with log-prob and weight j of the batch. Only
    ``g`` has a gradient; each reading is computed on the matrix without autograd and given
    its exact gradient in g (a sum over j for each i), so the N x M products never enter the
    graph (the same values and first derivatives as the broadcast tensors, at O(N) memory in
    the graph). The matrix is never held whole: each reading makes it a block of rows at a
    time (:data:`OUTER_BLOCK` entries, which stay in cache), with float 0/1 masks (boolean
    ones cost several times as much on a CPU); a block with an entry that is not finite takes
    the slower exact path, which leaves the entry out."""

    def __init__(self, g: torch.Tensor, l: torch.Tensor, floor: float | None = None):
        self.g, self.l, self.floor = g, l.detach(), floor
        self.shape = (g.shape[0], self.l.shape[0])
        self.n = self.shape[0] * self.shape[1]
        self._finite: bool | None = None

    def _blocks(self):
        """(r, kept) for each block of rows: r the block of the matrix, kept 1 where the
        entry's gradient reaches g (torch's clamp passes it at raw == floor too; None: everywhere)."""
        g = self.g.detach()
        step = max(1, OUTER_BLOCK // max(1, self.shape[1]))
        for start in range(0, self.shape[0], step):
            raw = g[start:start + step, None] + self.l[None, :]
            if self.floor is None:
                yield raw, None
            else:
                yield raw.clamp(min=self.floor), (raw >= self.floor).to(raw.dtype)

    @property
    def finite(self) -> bool:
        """Whether every r_ij is finite (a NaN or inf entry makes a block's sum one)."""
        if self._finite is None:
            with torch.no_grad():
                self._finite = all(bool(torch.isfinite(r.sum())) for r, _ in self._blocks())
        return self._finite

    def _with_grad(self, value: torch.Tensor, grad: torch.Tensor) -> torch.Tensor:
        """``value``, whose gradient in g is ``grad``."""
        return _Given.apply(self.g, value, grad)

    def _reduce(self, block) -> tuple[torch.Tensor, torch.Tensor]:
        """The sum over the blocks of ``block(r, kept)``'s value (a scalar or a vector of them)
        and its gradient rows, concatenated."""
        with torch.no_grad():
            values, grads = zip(*(block(r, kept) for r, kept in self._blocks()))
            return torch.stack(values).sum(0), torch.cat(grads)

    def weighted_mean(self, w: torch.Tensor) -> torch.Tensor:
        """mean_ij r_ij w_j."""
        w = w.detach()

        def block(r, kept):
            return (r * w).sum(), w.sum().expand(r.shape[0]) if kept is None else kept @ w

        value, grad = self._reduce(block)
        return self._with_grad(value / self.n, grad / self.n)

    def mean(self) -> torch.Tensor:
        def block(r, kept):
            return r.sum(), torch.full_like(r[:, 0], r.shape[1]) if kept is None else kept.sum(1)

        value, grad = self._reduce(block)
        return self._with_grad(value / self.n, grad / self.n)

    def finite_mean(self) -> torch.Tensor:
        """The mean of the finite r_ij."""
        if self.finite:
            return self.mean()

        def block(r, kept):
            finite = torch.isfinite(r)
            counted = finite.to(r.dtype) if kept is None else finite.to(r.dtype) * kept
            return torch.stack([_finite_sum(r, finite), finite.sum().to(r.dtype)]), counted.sum(1)

        totals, grad = self._reduce(block)  # (sum, count) summed over the blocks
        return self._with_grad(totals[0] / totals[1], grad / totals[1])

    def abs_max(self) -> torch.Tensor:
        """max_ij |r_ij|, its gradient shared evenly by the entries that attain it (as torch's max)."""
        with torch.no_grad():
            value = torch.stack([r.abs().max() for r, _ in self._blocks()]).max()

        def block(r, kept):
            top = (r.abs() == value).to(r.dtype)
            return top.sum(), ((top if kept is None else top * kept) * r.sign()).sum(1)

        ties, grad = self._reduce(block)
        return self._with_grad(value, grad / ties)

    def window(self, own_logp: torch.Tensor, clip: float) -> tuple[torch.Tensor, torch.Tensor, int]:
        """:meth:`PerSample.window` of the matrix, w_ij = exp(r_ij - own_logp_j)."""
        own = own_logp.detach()[None, :]

        def block(r, kept):
            w = torch.exp(r - own)
            inside = ((w <= 1.0 + clip) & (w >= 1.0 - clip)).to(w.dtype)
            if bool(torch.isfinite(r.sum())) and bool(torch.isfinite(w.sum())):  # every product finite
                w_in = w * inside
                value, count = (r * w_in).sum(), inside.sum()
                d = w_in * (1.0 + r)  # d(r w)/dg_i = w (1 + r), r = g_i + l_j (no gradient where floored)
            else:
                product = r * w * inside
                finite = torch.isfinite(product)
                counted = inside.bool() & finite
                value, count = _finite_sum(product, finite), counted.to(w.dtype).sum()
                d = torch.where(counted, w * (1.0 + r), torch.zeros((), dtype=w.dtype))
            return torch.stack([value, count, inside.sum()]), (d if kept is None else d * kept).sum(1)

        (value, count, size), grad = self._reduce(block)
        return self._with_grad(value, grad), count, int(size)


#: entries of an :class:`Outer` block (rows of the N x M matrix made at once): 256 KB of float32
OUTER_BLOCK = 1 << 16


Rewards = Union[PerSample, Outer]


def _rewards(r: torch.Tensor | PerSample | Outer) -> PerSample | Outer:
    return r if isinstance(r, (PerSample, Outer)) else PerSample(r)


def regret_estimate(r_p: torch.Tensor | Rewards, r_a: torch.Tensor | Rewards, ratio_ap: torch.Tensor,
                    ratio_pa: torch.Tensor, alpha: torch.Tensor, gamma: float, slack_grad: bool = False,
                    alpha_a: torch.Tensor | None = None) -> tuple[torch.Tensor, dict[str, float]]:
    """Regret_hat = R_P + R_A from both sample sets (TRPO-style bounds).

    R_P = E_P[(pi_A/pi_P) r] - E_P[r] - C alpha^2 max|r|   (lower bound, from B_P)
    R_A = E_A[r] - E_A[(pi_P/pi_A) r] + C alpha^2 max|r|   (upper bound, from B_A)
    with C = 4 gamma / (1 - gamma); ratios and alpha are detached: only r moves. Unless
    ``slack_grad``, the slack terms C alpha^2 max|r| enter the value but not the gradient.
    ``alpha_a``: R_A's own alpha (``alpha`` is then R_P's). The rewards are tensors (one per
    sample, or any shapes that broadcast with the ratios) or an :class:`Outer` product (the
    authors' N x N pairing); the means and maxima run over every entry.
    """
    p, a = _rewards(r_p), _rewards(r_a)
    c = 4.0 * gamma / (1.0 - gamma)
    penalty = c * alpha.detach() ** 2
    penalty_a = penalty if alpha_a is None else c * alpha_a.detach() ** 2
    max_p, max_a = p.abs_max(), a.abs_max()
    if not slack_grad:
        max_p, max_a = max_p.detach(), max_a.detach()
    r_lower = p.weighted_mean(ratio_ap.detach()) - p.mean() - penalty * max_p
    r_upper = a.mean() - a.weighted_mean(ratio_pa.detach()) + penalty_a * max_a
    regret = r_lower + r_upper
    return regret, {"regret": regret.item(), "regret_lower": r_lower.item(), "regret_upper": r_upper.item(),
                    "alpha": float(alpha), **({"alpha_antagonist": float(alpha_a)} if alpha_a is not None else {})}


def _finite_sum(x: torch.Tensor, finite: torch.Tensor) -> torch.Tensor:
    """The sum of ``x`` over its ``finite`` entries."""
    return torch.where(finite, x, torch.zeros((), dtype=x.dtype)).sum()


def _finite_mean(x: torch.Tensor) -> torch.Tensor:
    return x[torch.isfinite(x)].mean()


def window_terms(r_p: torch.Tensor | Rewards, r_a: torch.Tensor | Rewards, own_logp_p: torch.Tensor,
                 own_logp_a: torch.Tensor, clip: float) -> tuple[torch.Tensor, torch.Tensor, dict[str, float]]:
    """The authors' third and fourth pair losses (their pgail.py), with w = exp(r) / pi (an
    estimate of pi_E / pi under the optimal discriminator when r is g + the other policy's log-prob):

        l3 = -sum(r_A w_3 1[w_3 in 1 +- clip]) / sum(1[...]) + E_P[r],  w_3 = exp(r_A) / pi_A(a|s) on B_A
        l4 = +sum(r_P w_4 1[w_4 in 1 +- clip]) / sum(1[...]) - E_A[r],  w_4 = exp(r_P) / pi_P(a|s) on B_P

    w keeps its gradient (only the window's indicator is detached); samples outside the
    window are dropped, not clipped; non-finite entries are left out of every sum and mean.
    ``own_logp_*``: each batch's log-probs under the policy that collected it (one per sample;
    for an :class:`Outer` product, one per column). A term with no sample in its window is NaN
    (0/0): the caller leaves it out. Returns (l3, l4, stats)."""
    p, a = _rewards(r_p), _rewards(r_a)
    sum_a, count_a, in_a = a.window(own_logp_a, clip)
    sum_p, count_p, in_p = p.window(own_logp_p, clip)
    l3 = -sum_a / count_a + p.finite_mean()
    l4 = sum_p / count_p - a.finite_mean()
    return l3, l4, {"pair_window_antagonist": in_a, "pair_window_protagonist": in_p}


class PAGAR(Learner):
    """PAGAR with a PPO protagonist and antagonist over an IRL objective (``irl``).

    ``PAGAR(task, demos, irl="gail" | "vail" | "airl" | "firl", seed=0, **config)``; see
    :class:`PAGARConfig`. ``.policy`` is the protagonist's SB3 PPO model; ``.protagonist`` and
    ``.antagonist`` are the two :class:`PPOAgent` s.
    """

    algo: ClassVar[str] = "pagar"
    Config: ClassVar[type] = PAGARConfig
    default_irl: ClassVar[str] = "gail"

    def __init__(self, task, demos=10, seed: int = 0, config: PAGARConfig | None = None, irl: str | None = None,
                 **overrides: Any):
        if irl is not None:
            overrides["irl"] = irl
            if config is None:  # the family/IRL-dependent defaults of the IRL asked for
                config = PAGARConfig.for_task(spec(task), irl=irl)
        super().__init__(task, demos, seed, config, **overrides)

    @classmethod
    def default_config(cls, task: TaskSpec) -> PAGARConfig:
        return PAGARConfig.for_task(task, irl=cls.default_irl)

    @property
    def name(self) -> str:
        return f"pagar-{self.config.irl}"

    def _build(self) -> None:
        c = self.config
        if c.log_pi_reward:
            raise PagarBenchError("log_pi_reward is GAIL's and VAIL's; PAGAR's policies' rewards are policy_reward's")
        check_remedies(c, c.irl)
        self.algo = f"pagar-{c.irl}"  # type: ignore[misc]
        self.protagonist = PPOAgent(self.task, c, self.seed, stream=0, warn=self.warn)
        # antagonist_stream="same": its envs replay the protagonist's episode seeds (the authors')
        self.antagonist = PPOAgent(self.task, c, self.seed, stream=1 if c.antagonist_stream == "own" else 0,
                                   weight_seed=self.seed + 1, warn=self.warn)
        spaces_ = (self.protagonist.venv.observation_space, self.protagonist.venv.action_space)
        if c.irl == "firl":
            self.irl = make_firl_objective(spaces_, c, self.algo, self.task.id)
        else:
            # AIRL's D reads the log pi of the policy whose samples are its agent's: the antagonist's
            self.irl = make_irl(c.irl, spaces_, c, self.algo, self.task.id, policy=self.antagonist.policy)
        self.reward_optimizer = adam(self.irl.reward.parameters(), lr=c.reward_lr)
        self.memory = AdversarialMemory(c, self.irl.reward)  # disc_replay, reward_ensemble
        self.log_c = math.log(c.multiplier) if not (c.adaptive and c.multiplier_bounds) else \
            min(math.log(c.c_max), max(math.log(c.c_min), math.log(c.multiplier)))

    @property
    def multiplier(self) -> float:
        return math.exp(self.log_c)

    def _iteration(self) -> dict[str, float]:
        c = self.config
        # 1. roll out pi_P, then pi_A, under the current reward
        roll_p = self.protagonist.collect()
        roll_a = self.antagonist.collect()
        regret_inputs = None
        if c.reward_first:  # GAIL's order: the reward learns from these rollouts, then scores them
            stats = self._reward_update(roll_p, roll_a)
        elif c.regret_policies == "collection":  # the reward steps last, on the policies as they collected
            regret_inputs = self._regret_inputs(roll_p, roll_a)
        # pi_A has not moved since it collected: B_A's log-probs are its own (AIRL's D reads pi_A's)
        rewards_p = raw_p = self.irl.policy_rewards(self.irl.prepare(roll_p.transitions()), clamp=c.reward_clamp)
        rewards_a = self.irl.policy_rewards(self.irl.prepare(roll_a.transitions(), roll_a.flat("log_probs")),
                                            clamp=c.reward_clamp)
        if c.policy_reward != "discriminator":
            # D = rho_A / (rho_A + rho_E), so log((1 - D)/D) + log pi_A estimates log pi_E(a|s); the
            # log-probs are the policies' as they collected (pi_A on B_P: before its update)
            bound = self.irl.reward.bounded if c.reward_clamp else self.irl.reward.finite
            logp_a_on_p = self.antagonist.log_probs(roll_p)
            estimate = rewards_p + logp_a_on_p
            if c.protagonist_reward_floor:  # the authors' clamp of pi_A (1 - D) / D at 1e-6, before the log
                estimate = estimate.clamp(min=LOG_FLOOR)
            if c.policy_reward == "corrected":  # r_P = r + log pi_A - log pi_P (~ log pi_E/pi_P); r_A = r
                rewards_p = bound(estimate - roll_p.flat("log_probs"))
            else:  # "log-pi-A": r + log pi_A for both
                rewards_p = bound(estimate)
                rewards_a = bound(rewards_a + roll_a.flat("log_probs"))
        self.protagonist.compute_advantages(roll_p, rewards_p, c.normalize_reward)
        self.antagonist.compute_advantages(roll_a, rewards_a, c.normalize_reward)
        # 2. protagonist: PPO on B_P + off-policy clipped term on B_A (ratio pi_P / pi_A)
        batches = [(roll_p, True)] + ([(roll_a, False)] if c.off_policy_term else [])
        ppo_p = self.protagonist.update(batches, self.generator, dual_clip=c.off_policy_dual_clip or None,
                                        off_policy_entropy=c.off_policy_entropy,
                                        same_indices=c.off_policy_same_indices)
        # 3. antagonist: PPO on B_A
        ppo_a = self.antagonist.update([(roll_a, True)], self.generator)
        # 4. reward: J_IRL + c * (-Regret_hat) over B_E, B_A, B_P; then the multiplier
        if not c.reward_first:
            stats = self._reward_update(roll_p, roll_a, regret_inputs)
        self.memory.after_iteration(self.iterations + 1)
        metrics = {f"reward/{k}": v for k, v in stats.items()}
        metrics.update({f"protagonist/{k}": v for k, v in ppo_p.items()})
        metrics.update({f"antagonist/{k}": v for k, v in ppo_a.items()})
        metrics["reward/mean_learned_reward"] = float(raw_p.mean())
        metrics["reward/mean_policy_reward"] = float(roll_p.rewards.mean())  # as PPO saw it (scaled)
        metrics.update(self.protagonist.stats.drain())
        metrics.update({k.replace("train/", "train_antagonist/"): v for k, v in self.antagonist.stats.drain().items()})
        return metrics

    @torch.no_grad()
    def _regret_inputs(self, roll_p: Rollout, roll_a: Rollout) -> tuple[torch.Tensor, ...]:
        """Each current policy once over B_P and B_A (concatenated): its log-probabilities of the
        taken actions (for pi_A/pi_P on B_P and pi_P/pi_A on B_A) and its action distributions
        (for alpha): ``(logp_p, logp_a, dist_p, dist_a)``."""
        batch_p, batch_a = roll_p.transitions(), roll_a.transitions()
        obs = torch.cat([batch_p["obs"], batch_a["obs"]])
        acts = torch.cat([batch_p["actions"], batch_a["actions"]])
        _, logp_p, _, dist_p = evaluate_policy(self.protagonist.policy, obs, acts)
        _, logp_a, _, dist_a = evaluate_policy(self.antagonist.policy, obs, acts)
        return logp_p, logp_a, dist_p, dist_a

    def _move_multiplier(self, irl_loss: float) -> None:
        """c <- c * exp(delta - J_IRL): more regret weight while J_IRL is under delta; within
        [c_min, c_max] unless ``multiplier_bounds=False``. A NaN J_IRL does not move c."""
        c = self.config
        if not math.isfinite(irl_loss):
            self.warn("multiplier_update_skipped")
        elif c.adaptive and c.multiplier_bounds:
            self.log_c = min(math.log(c.c_max), max(math.log(c.c_min), self.log_c + c.delta - irl_loss))
        elif c.adaptive:
            log_c = self.log_c + c.delta - irl_loss
            if abs(log_c) > LOG_C_LIMIT:  # exp(log c) would leave float64
                self.warn("multiplier_at_float_limit")
            self.log_c = max(-LOG_C_LIMIT, min(LOG_C_LIMIT, log_c))

    def _reward_update(self, roll_p: Rollout, roll_a: Rollout,
                       regret_inputs: tuple[torch.Tensor, ...] | None = None) -> dict[str, float]:
        c = self.config
        logp_p, logp_a, dist_p, dist_a = regret_inputs or self._regret_inputs(roll_p, roll_a)
        # J_IRL's agent half: B_A (with disc_replay, drawn from B_A and the antagonist's past rollouts);
        # its log-probs are pi_A's as it is now unless its PPO update came first
        disc_a, batch_a, draw = agent_batches(self.irl, self.memory.replay, roll_a.transitions(),
                                              roll_a.flat("log_probs") if c.reward_first else None)
        batch_p = self.irl.prepare(roll_p.transitions())
        n_p = batch_p["obs"].shape[0]
        discrete = isinstance(self.protagonist.policy.action_space, spaces.Discrete)
        with torch.no_grad():
            ratio_ap = (logp_a[:n_p] - logp_p[:n_p]).exp()
            ratio_pa = (logp_p[n_p:] - logp_a[n_p:]).exp()
            if c.ratio_clamp:
                ratio_ap, ratio_pa = ratio_ap.clamp(0, c.ratio_clip), ratio_pa.clamp(0, c.ratio_clip)
            if c.alpha_per_batch:  # R_P's alpha over B_P's states, R_A's over B_A's
                alpha = policy_distance(dist_p[:n_p], dist_a[:n_p], discrete)
                alpha_a = policy_distance(dist_p[n_p:], dist_a[n_p:], discrete)
            else:
                alpha, alpha_a = policy_distance(dist_p, dist_a, discrete), None
        # the reward of B_A is read off the J_IRL pass unless J_IRL sees a subsample of it (or a draw
        # from the replay)
        subsampled = (bool(c.reward_batch) and c.reward_batch < batch_a["obs"].shape[0]) or disc_a is not batch_a
        extra_batches = (batch_p, batch_a) if subsampled else (batch_p,)
        log_pi = c.regret_reward == "log-pi"  # r1 = g + log pi_A on B_P, r2 = g + log pi_P on B_A
        floor = LOG_FLOOR if log_pi and c.regret_floor else None

        regret_part: list[torch.Tensor] = []  # this step's regret loss, for the gradient share

        def neg_regret(r_agent: torch.Tensor, r_extra: list[torch.Tensor], irl_stats: dict[str, float]):
            loss, loss_stats = _neg_regret(r_agent, r_extra, irl_stats)
            regret_part[:] = [loss]
            return loss, loss_stats

        def _neg_regret(r_agent: torch.Tensor, r_extra: list[torch.Tensor], irl_stats: dict[str, float]):
            if c.multiplier_update == "before_step":  # c moves on this step's J_IRL, and this step uses it
                self._move_multiplier(irl_stats["irl_loss"])
            r_p = r_extra[0]
            r_a = r_extra[1] if subsampled else r_agent
            if c.pair_broadcast == "outer":  # r_i + log pi_j: every reward with every log-prob and weight
                l_p, l_a = (logp_a[:n_p], logp_p[n_p:]) if log_pi \
                    else (torch.zeros_like(ratio_ap), torch.zeros_like(ratio_pa))
                r_p, r_a = Outer(r_p, l_p), Outer(r_a, l_a, floor)
            elif log_pi:
                r_p, r_a = r_p + logp_a[:n_p], r_a + logp_p[n_p:]
                if floor is not None:
                    r_a = r_a.clamp(min=floor)
            regret, regret_stats = regret_estimate(r_p, r_a, ratio_ap, ratio_pa, alpha, c.gamma,
                                                   c.regret_slack_grad, alpha_a)
            if c.pair_terms == "1+2":
                return -self.multiplier * regret, regret_stats
            # the authors' terms 3 and 4, each only where finite (an empty window is 0/0)
            l3, l4, window_stats = window_terms(r_p, r_a, logp_p[:n_p], logp_a[n_p:], c.clip)
            pair = -regret
            for name, term in (("pair_loss3", l3), ("pair_loss4", l4)):
                finite = bool(torch.isfinite(term))
                regret_stats[name] = term.item() if finite else 0.0
                if finite:
                    pair = pair + term
                else:
                    self.warn(f"{name}_left_out")
            return self.multiplier * pair, {**regret_stats, **window_stats}

        stats: dict[str, float] = {}
        self.irl.start_iteration()
        step = reward_stepper(self)
        shares: dict[str, float] = {}

        def measured_step(optimizer: torch.optim.Optimizer, loss: torch.Tensor, key: str) -> bool:
            # the iteration's last reward step: how much of its gradient the regret makes
            shares.update(self._gradient_shares(optimizer, loss, regret_part[0]))
            return step(optimizer, loss, key)

        for i in range(c.reward_steps):
            # one step at a time so that c moves after each reward step, as the dual ascent says
            stats = reward_steps(self.irl, self.reward_optimizer, self.expert, disc_a, c, self.generator,
                                 measured_step if i == c.reward_steps - 1 else step, steps=1,
                                 extra_loss=neg_regret, extra_batches=extra_batches, clamp_rewards=c.regret_clamp,
                                 draw=draw)
            if c.multiplier_update == "after_step":
                self._move_multiplier(stats["irl_loss"])
        stats.update(shares)
        if self.memory.replay is not None:
            self.memory.replay.push(roll_a.transitions())
        stats["multiplier"] = self.multiplier
        return stats

    @staticmethod
    def _gradient_shares(optimizer: torch.optim.Optimizer, loss: torch.Tensor,
                         regret_loss: torch.Tensor) -> dict[str, float]:
        """The norms of the reward's gradient from the regret part of ``loss`` (c times the
        negated regret, with terms 3 and 4 where they enter) and from the rest (J_IRL, with VAIL's
        and the gradient penalty's terms), before any clipping, and the regret's share
        ||g_regret|| / (||g_regret|| + ||g_IRL||) (NaN when both are 0 or either is not finite).
        Two extra backward passes of this step's graph; the step itself is untouched."""
        params = [p for group in optimizer.param_groups for p in group["params"] if p.requires_grad]
        g_regret = torch.autograd.grad(regret_loss, params, retain_graph=True, allow_unused=True)
        g_total = torch.autograd.grad(loss, params, retain_graph=True, allow_unused=True)
        zero = torch.zeros(())
        with torch.no_grad():
            n_regret = torch.sqrt(sum(((g if g is not None else zero) ** 2).sum() for g in g_regret))
            n_irl = torch.sqrt(sum((((t if t is not None else zero) - (g if g is not None else zero)) ** 2).sum()
                                   for t, g in zip(g_total, g_regret)))
            both = float(n_regret + n_irl)
            share = float(n_regret) / both if math.isfinite(both) and both > 0 else math.nan
        return {"regret_grad_norm": float(n_regret), "irl_grad_norm": float(n_irl), "regret_grad_share": share}

    @property
    def reward(self) -> LearnedReward:
        return self.irl.reward

    @property
    def policy(self):
        return self.protagonist.model

    @property
    def agents(self):
        return (self.protagonist, self.antagonist)

    def _modules(self):
        return {"protagonist": self.protagonist.policy, "antagonist": self.antagonist.policy,
                **self.memory.modules()}

    def export_reward(self):
        return self.memory.export()

    def _load_reward(self, saved) -> None:
        self.memory.load_reward(saved)

    def _optimizers(self):
        opts = {"protagonist": self.protagonist.policy.optimizer, "antagonist": self.antagonist.policy.optimizer,
                "reward": self.reward_optimizer}
        if hasattr(self.irl, "classifier_optimizer"):  # PAGAR-f-IRL's state classifier
            opts["classifier"] = self.irl.classifier_optimizer
        return opts

    def _extra_state(self):
        return {"log_c": self.log_c, "irl": self.irl.state(),
                "return_scalers": [self.protagonist.scaler.state(), self.antagonist.scaler.state()],
                **self.memory.state()}

    def _load_extra_state(self, state):
        self.log_c = float(state.get("log_c", self.log_c))
        self.irl.load_state(state.get("irl", {}))
        if "return_scalers" in state:
            self.protagonist.scaler.load_state(state["return_scalers"][0])
            self.antagonist.scaler.load_state(state["return_scalers"][1])
        self.memory.load_state(state)

    def _extra_tensors(self):
        return self.memory.tensors()

    def _load_extra_tensors(self, tensors):
        self.memory.load_tensors(tensors)


class PAGARGAIL(PAGAR):
    """PAGAR on GAIL's discriminator loss (the paper's PAGAR-GAIL)."""

    default_irl: ClassVar[str] = "gail"


class PAGARVAIL(PAGAR):
    """PAGAR on VAIL's bottlenecked discriminator loss (the paper's PAGAR-VAIL)."""

    default_irl: ClassVar[str] = "vail"


class PAGARAIRL(PAGAR):
    """PAGAR on AIRL's discriminator loss (D's logit log pi_A(a|s) - f(s, a, s'); the reward served: g(s))."""

    default_irl: ClassVar[str] = "airl"


class PAGARFIRL(PAGAR):
    """PAGAR on f-IRL's state-marginal-matching loss."""

    default_irl: ClassVar[str] = "firl"
