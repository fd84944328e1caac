"""PAGAR: protagonist-antagonist guided adversarial reward (Zhou & Li, NeurIPS 2024).

The protagonist pi_P minimises the worst-case regret over rewards under which the expert
is near-optimal:

    min_{pi_P} max_{r in R_{E,delta}} [ max_{pi_A} U_r(pi_A) - U_r(pi_P) ],
    R_{E,delta} = { r : J_IRL(r) <= delta }.

The constraint is relaxed with a multiplier c: the reward minimises
L(theta) = J_IRL(theta) + c * (-Regret_hat(theta)), and after each reward step
c <- c * exp(delta - J_IRL) (dual ascent on log c), or c stays fixed (``adaptive=False``).

One iteration (the order of the authors' MiniGrid code):
  1. roll out pi_P, then pi_A, under the current reward;
  2. update pi_P: PPO on B_P plus the PPO-clipped off-policy term on B_A (ratio
     pi_P / pi_A, B_A's advantages);
  3. update pi_A: PPO on B_A;
  4. update r: ``reward_steps`` steps on L over B_E, B_A, B_P; update c.

The IRL part is any :class:`pagar_bench.algorithms.irl.IRLObjective`: GAIL's or VAIL's
discriminator (trained antagonist, label 1, against expert, label 0) or f-IRL's loss.

Decisions beyond ALGORITHMS.md:
- the reward PPO maximises (``policy_reward``) is not the bare discriminator reward
  r = log(1 - D) - log D for both policies (ALGORITHMS.md; ``"discriminator"``). D is
  trained antagonist against expert, so its r estimates log(rho_E/rho_A): GAIL's reward for
  pi_A, not for pi_P. Against the protagonist's own GAIL reward ~log(pi_E/pi_P) it is off by
  log(pi_P/pi_A)(a|s): it overpays the protagonist for the actions the antagonist is less
  likely than it to take, i.e. pushes it away from the policy it is meant to learn from,
  most where D has no data of its own (few demos). The authors' MiniGrid code
  (torch-pairl's rollouts) corrects this with the policies' log-probs; it has two modes:
  without its ``--entropy`` flag (their DoorKey-6x6 runs) both policies get
  r + log pi_A(a|s) = log((1 - D)/D * pi_A), whose exp estimates pi_E (``"log-pi-A"``);
  with it (their SimpleCrossing runs) the antagonist gets r and the protagonist
  r + log pi_A(a|s) - log pi_P(a|s) ~ log(pi_E/pi_P), the reward its own GAIL would give
  (``"corrected"``). The default on MiniGrid is ``"corrected"``: its antagonist is exactly
  our GAIL (whose reward is the authors' GAIL under ``--entropy``), so PAGAR and GAIL
  differ only by PAGAR; and ``"log-pi-A"`` collapsed both policies to deterministic ones
  that never opened the door (DoorKey-6x6, 10 demos, seed 2: success 0.0 at every
  checkpoint, against a peak of 0.97 with ``"discriminator"`` and 1.0 from 253k frames on
  with ``"corrected"``; its log pi_A term, ~-1.9 a step at first against ~0.1 from D, pays
  any policy for losing entropy). The log-probs are those of the policies as they collected (pi_A on
  B_P: one pass before its update), carry no gradient, and do not enter the regret (its
  gradient would not change); the sum is clamped to [-reward_clip, reward_clip]. The
  exported reward (``.reward``) stays the discriminator's. ``"discriminator"`` outside
  MiniGrid (not checked against the authors' MuJoCo code; Gaussian log-densities are
  unbounded above) and for f-IRL (a state-only reward);
- importance ratios in the regret are detached and clamped into [0, ``ratio_clip``] so a
  single sample where one policy is near zero cannot dominate a batch;
- log c is kept within [log ``c_min``, log ``c_max``] (the dual ascent is otherwise
  unbounded while J_IRL stays under delta). The floor c_min = 1e-2 is ours: the
  discriminator never sees the protagonist's samples (antagonist against expert), so the
  regret term is the only thing that keeps the reward honest on them. Once the antagonist
  matches the expert, J_IRL sits near chance (1.386 > delta), c decays geometrically, and
  with c at 1e-6 we saw the protagonist drift into states where the reward was
  meaningless and collapse (DoorKey-5x5, seed 2: success 1.0 -> 0.01 late in training);
  with the floor at 1e-2 the same seed stayed at 0.97. The ceiling c_max = 0.1 is ours
  too (it was 1e2), and its evidence is thin: one collapse on one seed of one task, found
  on the quality bar's own seeds, plus the InvertedPendulum inversion below; we did not
  measure where the regret's gradient starts to outweigh J_IRL's (PAGAR-VAIL DoorKey-5x5
  seed 3 reached c = 0.89 and still finished at 0.98). On InvertedPendulum
  (PAGAR-VAIL, seed 0) c swung between the two bounds 1e-2 and 1e2 and at c = 100 pushed
  J_IRL to 2.81, twice GAIL's chance level (the discriminator inverted), against a peak of
  1.69 with c_max = 0.1 (success 1.0 either way). On DoorKey-5x5 (10 demos, 150k frames) c
  never came near 1e2: it sat on the floor for most of every run and peaked at 0.27
  (PAGAR-VAIL seed 2), 0.25 (PAGAR-GAIL seed 2), 0.89 (PAGAR-VAIL seed 3), <= 0.033 for
  seeds 0-1, so a ceiling of 1 or 10 changes nothing there (c_max = 1: seed 2
  bit-identical, 0.70). PAGAR-VAIL seed 2's late collapse (held-out 1.00 -> 0.63, final
  0.70) came after c rose 0.01 -> 0.27 over 117k-135k frames; with c_max = 0.1 it ends at
  0.91 (last checkpoint 0.98), with c fixed at 0.01 at 0.98. Final success with c_max =
  0.1 against 1e2: PAGAR-VAIL seeds 0-4 0.99/0.97/0.91/1.00/0.99 against
  0.99/0.97/0.70/0.98/0.99; PAGAR-GAIL seeds 0-2 0.99/0.97/1.00, unchanged. We keep the
  dual ascent (c still adapts, within [1e-2, 1e-1]) rather than fix c. The cost: with c
  at most 0.1 and delta = 1.2 below chance, PAGAR's reward is J_IRL plus a small regret
  term, so PAGAR sits closer to its base method than the paper's unbounded multiplier
  would put it; the leaderboard tests the paper's claims against this PAGAR, and
  ``--set c_max=...`` runs another (its records say so in ``learner_config``);
- the slack terms C alpha^2 max|r| of the two bounds count in the regret's value but not
  in its gradient (``regret_slack_grad=False``): their gradient falls on the one sample of
  each batch with the largest |r|, with weight C alpha^2 (about 140 at alpha = 0.6 and
  gamma = 0.99, against 1/2048 for every other sample), and in our DoorKey runs it swamped
  J_IRL as soon as c reached 1, so the discriminator stopped discriminating;
- the authors' two optional clipped terms with w = exp(r)/pi are not implemented yet
  (ALGORITHMS.md keeps them off by default);
- the off-policy protagonist term on B_A uses dual-clip PPO (``off_policy_dual_clip``):
  pi_P / pi_A is far from 1 on most of another policy's samples, and without the bound the
  negative-advantage samples dominated the protagonist's update.

Known properties, found in review and kept as they are (changing them would change every
PAGAR record of the leaderboard mid-sweep; each is a candidate for a later, re-run change):
- the protagonist's update pays the entropy bonus on B_P and again on B_A
  (:func:`core.ppo_update` adds it per rollout), so its effective ``ent_coef`` is twice the
  antagonist's and GAIL's; one gradient-norm clip covers both terms
  (``off_policy_entropy=False`` pays it on B_P only);
- with ``reward_first=False``, the regret's importance ratios are taken after the two PPO
  updates, on samples the policies drew before them (PPO's clip keeps the drift small);
- ALGORITHMS.md's order (the authors') updates the reward last, so the rollouts are scored
  by the previous iteration's reward; our GAIL trains its discriminator on the new rollout
  first and then scores it. PAGAR's antagonist was then GAIL with a reward one iteration
  late, and PAGAR and GAIL differed by more than PAGAR. So the reward step comes first
  (``reward_first=True``, the default since the ablation below; runs recorded before had
  ``False``): on the new rollouts, with the policies that drew them in the regret's ratios,
  then scoring, then the two PPO updates. ``reward_first=False`` is the authors' order;
- the regret sees rewards after the clamp to [-reward_clip, reward_clip], where it has no
  gradient. On DoorKey-6x6 with 1 demo the discriminator saturates: in the final learners
  of the leaderboard's first 5 seeds (made before ``normalize_reward`` was on for
  MiniGrid; ``git show 4aef298:leaderboards/runs/minigrid/``), 83-91% of B_P's and B_A's rewards sit at -10, c sits at its ceiling 0.1
  (J_IRL ~0.12), and the protagonist's critic had collapsed to a constant (V ~-314 with
  no spread). The antagonist, trained as GAIL is, failed as much (0.00-0.22 success), and
  GAIL itself was at 0.10 on average at 300k frames, the protagonist's budget. The
  critic's collapse is what ``normalize_reward`` now prevents (gail.py's docstring); the
  saturation, and with it the regret's missing gradient, remain (``regret_clamp=False``:
  the regret reads the unclamped rewards, the policies still the clamped ones).

Which of these makes PAGAR-GAIL trail GAIL on DoorKey-6x6 with 1 demo? Ablation on
seeds 100-104, which the leaderboard does not use (``python benchmarks/ablation.py --name
pagar-gail-doorkey6-1demo ...``, the full command in its JSON; 600k frames, 100 held-out
episodes at the end, 30 a checkpoint): final success, mean over seeds, and the mean of the
success curve (13 checkpoints): defaults 0.98 / 0.45; ``off_policy_entropy=False`` 0.98 /
0.46; ``regret_clamp=False`` 0.78 / 0.38 (one seed at 0.10); ``policy_reward="discriminator"``
(both policies on D's reward, ALGORITHMS.md's reading) 0.82 / 0.38; GAIL on the same seeds
1.00 / 0.68 (success 0.62 at 200k frames, where PAGAR-GAIL is at 0.15); ``reward_first=True``
0.98 / 0.59 (0.31 at 200k, 0.73 at 303k against the defaults' 0.39). So the reward's
one-iteration lag is most of the gap, the other three are not. (These "defaults" are those
before ``reward_first`` became the default.) PAGAR-VAIL, same setting (``--name
pagar-vail-doorkey6-1demo``): reward last 0.96 / 0.61, reward first 0.97 / 0.71 (success at
200k frames 0.39 -> 0.68). Hence ``reward_first=True``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from gymnasium import spaces

from pagar_bench.algorithms.core import ExpertBuffer, Learner, ReturnScaler, RolloutCollector, compute_gae, \
    adam, evaluate_policy, make_actor_critic, make_vec_env, ppo_update
from pagar_bench.algorithms.gail import AdversarialConfig, make_irl, reward_steps, rollout_batch, score
from pagar_bench.errors import PagarBenchError
from pagar_bench.reward import LearnedReward
from pagar_bench.tasks import spec
from pagar_bench.tasks.spec import TaskSpec


POLICY_REWARDS = ("discriminator", "corrected", "log-pi-A")


@dataclass
class PAGARConfig(AdversarialConfig):
    """PPO and discriminator settings plus PAGAR's (defaults: the paper's MiniGrid runs)."""

    irl: str = "gail"
    multiplier: float = 1e-3  # c_0
    delta: float = 1.2  # bound on J_IRL: under GAIL's chance level 2 ln 2 = 1.386
    adaptive: bool = True  # False: c stays at `multiplier`
    c_min: float = 1e-2  # floor of c (see module doc); wins over a smaller c_0
    c_max: float = 0.1  # ceiling of c (see module doc): past it the regret outweighs J_IRL
    ratio_clip: float = 20.0
    off_policy_term: bool = True  # protagonist also learns from B_A (ratio pi_P / pi_A)
    off_policy_dual_clip: float = 3.0  # bound on that term's negative-advantage surrogate (0: none)
    off_policy_entropy: bool = True  # that term pays the entropy bonus too (module doc: twice GAIL's)
    regret_clamp: bool = True  # the regret reads the clamped rewards (module doc: no gradient at the clamp)
    reward_first: bool = True  # the reward step comes before the rollouts are scored, as in our GAIL (module doc)
    regret_slack_grad: bool = False  # let the slack C alpha^2 max|r| move the reward (see module doc)
    policy_reward: str = "corrected"  # "discriminator" | "corrected" | "log-pi-A": what PPO maximises (module doc)

    # fields added after runs were recorded, and the value those runs had (what the sweep
    # compares a record without the field against: pagar_bench.protocol.learner_diff)
    ADDED_FIELDS: ClassVar[dict[str, Any]] = {"off_policy_entropy": True, "regret_clamp": True,
                                              "reward_first": False}

    @classmethod
    def for_task(cls, task: TaskSpec, **overrides: Any) -> "PAGARConfig":
        base = AdversarialConfig.for_task(task).__dict__.copy()
        # f-IRL's reward has no fixed scale (it drifts to the clamp): PPO needs it scaled; on
        # MiniGrid GAIL's and VAIL's discriminator rewards are scaled too (gail.py's docstring)
        base["normalize_reward"] = base["normalize_reward"] or overrides.get("irl") == "firl"
        # the log-prob corrections are read from the authors' MiniGrid code, for a discriminator
        # over (s, a); f-IRL's reward is state-only and Gaussian log-densities are unbounded
        corrected = task.family == "minigrid" and overrides.get("irl", "gail") != "firl"
        base["policy_reward"] = "corrected" if corrected else "discriminator"
        # the reward step first is GAIL's order (ablated for GAIL and VAIL); f-IRL's own loop
        # updates its reward after the policy, and PAGAR over f-IRL keeps that order
        base["reward_first"] = overrides.get("irl", "gail") != "firl"
        base.update(overrides)
        return cls(**base)


def policy_distance(dist_p: torch.Tensor, dist_a: torch.Tensor, discrete: bool) -> torch.Tensor:
    """alpha: batch mean of ||pi_P(.|s) - pi_A(.|s)||_1 over the action probabilities
    (``discrete``), else of the squared distance of the Gaussian means."""
    if discrete:
        return (dist_p - dist_a).abs().sum(-1).mean()
    return (dist_p - dist_a).pow(2).sum(-1).mean()


def regret_estimate(r_p: torch.Tensor, r_a: torch.Tensor, ratio_ap: torch.Tensor, ratio_pa: torch.Tensor,
                    alpha: torch.Tensor, gamma: float, slack_grad: bool = False) -> tuple[torch.Tensor, dict[str, float]]:
    """Regret_hat = R_P + R_A from both sample sets (TRPO-style bounds).

    R_P = E_P[(pi_A/pi_P) r] - E_P[r] - C alpha^2 max|r|   (lower bound, from B_P)
    R_A = E_A[r] - E_A[(pi_P/pi_A) r] + C alpha^2 max|r|   (upper bound, from B_A)
    with C = 4 gamma / (1 - gamma); ratios and alpha are detached: only r moves. Unless
    ``slack_grad``, the slack terms C alpha^2 max|r| enter the value but not the gradient.
    """
    c = 4.0 * gamma / (1.0 - gamma)
    penalty = c * alpha.detach() ** 2
    max_p, max_a = r_p.abs().max(), r_a.abs().max()
    if not slack_grad:
        max_p, max_a = max_p.detach(), max_a.detach()
    r_lower = (ratio_ap.detach() * r_p).mean() - r_p.mean() - penalty * max_p
    r_upper = r_a.mean() - (ratio_pa.detach() * r_a).mean() + penalty * max_a
    regret = r_lower + r_upper
    return regret, {"regret": regret.item(), "regret_lower": r_lower.item(), "regret_upper": r_upper.item(),
                    "alpha": float(alpha)}


class PAGAR(Learner):
    """PAGAR with a PPO protagonist and antagonist over an IRL objective (``irl``).

    ``PAGAR(task, demos, irl="gail" | "vail" | "firl", seed=0, **config)``; see
    :class:`PAGARConfig`. ``.policy`` is the protagonist (an SB3 PPO model);
    ``.antagonist`` the antagonist.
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

    def _setup(self) -> None:
        c = self.config
        if c.irl not in ("gail", "vail", "firl"):
            raise PagarBenchError(f"PAGAR's irl must be 'gail', 'vail' or 'firl', got {c.irl!r}")
        if c.policy_reward not in POLICY_REWARDS:
            raise PagarBenchError(f"PAGAR's policy_reward must be one of {', '.join(POLICY_REWARDS)}, "
                                  f"got {c.policy_reward!r}")
        self.algo = f"pagar-{c.irl}"  # type: ignore[misc]
        self.venv_p = make_vec_env(self.task, c.n_envs, self.seed, stream=0)
        self.venv_a = make_vec_env(self.task, c.n_envs, self.seed, stream=1)
        self.protagonist = make_actor_critic(self.venv_p, c, self.seed)
        self.antagonist = make_actor_critic(self.venv_a, c, self.seed + 1)
        self.collector_p = RolloutCollector(self.venv_p, self.protagonist.policy)
        self.collector_a = RolloutCollector(self.venv_a, self.antagonist.policy)
        spaces_ = (self.venv_p.observation_space, self.venv_p.action_space)
        if c.irl == "firl":
            from pagar_bench.algorithms.f_irl import make_firl_objective

            self.irl = make_firl_objective(spaces_, c, self.algo, self.task.id)
        else:
            self.irl = make_irl(c.irl, spaces_, c, self.algo, self.task.id)
        self.reward_optimizer = adam(self.irl.reward.parameters(), lr=c.reward_lr)
        self.expert = ExpertBuffer(self.demos) if self.demos is not None else None
        self.scaler_p = ReturnScaler(c.n_envs, c.gamma)
        self.scaler_a = ReturnScaler(c.n_envs, c.gamma)
        self.log_c = math.log(c.multiplier) if not c.adaptive else \
            min(math.log(c.c_max), max(math.log(c.c_min), math.log(c.multiplier)))

    @property
    def multiplier(self) -> float:
        return math.exp(self.log_c)

    def _iteration(self) -> dict[str, float]:
        c = self.config
        # 1. roll out pi_P, then pi_A, under the current reward
        roll_p = self.collector_p.collect(c.n_steps)
        roll_a = self.collector_a.collect(c.n_steps)
        if c.reward_first:  # GAIL's order: the reward learns from these rollouts, then scores them
            stats = self._reward_update(roll_p, roll_a)
        rewards_p = raw_p = score(self.irl.reward, roll_p)
        rewards_a = score(self.irl.reward, roll_a)
        if c.policy_reward != "discriminator":
            # D = rho_A / (rho_A + rho_E), so log((1 - D)/D) + log pi_A estimates log pi_E(a|s); the
            # log-probs are the policies' as they collected (pi_A on B_P: before its update)
            bound = self.irl.reward.bounded
            logp_a_on_p = self._antagonist_log_probs(roll_p)
            if c.policy_reward == "corrected":  # r_P = r + log pi_A - log pi_P (~ log pi_E/pi_P); r_A = r
                rewards_p = bound(rewards_p + logp_a_on_p - roll_p.flat("log_probs"))
            else:  # "log-pi-A": r + log pi_A for both
                rewards_p = bound(rewards_p + logp_a_on_p)
                rewards_a = bound(rewards_a + roll_a.flat("log_probs"))
        if c.normalize_reward:
            rewards_p = self.scaler_p(rewards_p.reshape(roll_p.n_steps, -1), roll_p.terminated | roll_p.truncated)
            rewards_a = self.scaler_a(rewards_a.reshape(roll_a.n_steps, -1), roll_a.terminated | roll_a.truncated)
        compute_gae(roll_p, rewards_p, c.gamma, c.gae_lambda)
        compute_gae(roll_a, rewards_a, c.gamma, c.gae_lambda)
        self.finite_advantages(roll_p)
        self.finite_advantages(roll_a)
        # 2. protagonist: PPO on B_P + off-policy clipped term on B_A (ratio pi_P / pi_A)
        batches = [(roll_p, True)] + ([(roll_a, False)] if c.off_policy_term else [])
        ppo_p = ppo_update(self.protagonist.policy, batches, c, self.generator,
                           dual_clip=c.off_policy_dual_clip or None, off_policy_entropy=c.off_policy_entropy)
        # 3. antagonist: PPO on B_A
        ppo_a = ppo_update(self.antagonist.policy, [(roll_a, True)], c, self.generator)
        # 4. reward: J_IRL + c * (-Regret_hat) over B_E, B_A, B_P; then the multiplier
        if not c.reward_first:
            stats = self._reward_update(roll_p, roll_a)
        metrics = {f"reward/{k}": v for k, v in stats.items()}
        metrics.update({f"protagonist/{k}": v for k, v in ppo_p.items()})
        metrics.update({f"antagonist/{k}": v for k, v in ppo_a.items()})
        metrics["reward/mean_learned_reward"] = float(raw_p.mean())
        metrics["reward/mean_policy_reward"] = float(rewards_p.mean())
        metrics.update(self.collector_p.stats.drain())
        metrics.update({k.replace("train/", "train_antagonist/"): v for k, v in self.collector_a.stats.drain().items()})
        return metrics

    @torch.no_grad()
    def _antagonist_log_probs(self, rollout) -> torch.Tensor:
        """log pi_A(a|s) of every step of ``rollout`` (flat, as :func:`score` orders them)."""
        _, logp, _, _ = evaluate_policy(self.antagonist.policy, rollout.flat("obs"), rollout.flat("actions"))
        return logp

    def _reward_update(self, roll_p, roll_a) -> dict[str, float]:
        c = self.config
        batch_p, batch_a = rollout_batch(roll_p), rollout_batch(roll_a)
        pol_p, pol_a = self.protagonist.policy, self.antagonist.policy
        with torch.no_grad():
            # each current policy once over B_P and B_A: its log-probabilities of the taken
            # actions (for pi_A/pi_P on B_P and pi_P/pi_A on B_A) and its action distributions
            # (for alpha)
            obs = torch.cat([batch_p["obs"], batch_a["obs"]])
            acts = torch.cat([batch_p["actions"], batch_a["actions"]])
            n_p = batch_p["obs"].shape[0]
            _, logp_p, _, dist_p = evaluate_policy(pol_p, obs, acts)
            _, logp_a, _, dist_a = evaluate_policy(pol_a, obs, acts)
            ratio_ap = (logp_a[:n_p] - logp_p[:n_p]).exp().clamp(0, c.ratio_clip)
            ratio_pa = (logp_p[n_p:] - logp_a[n_p:]).exp().clamp(0, c.ratio_clip)
            alpha = policy_distance(dist_p, dist_a, isinstance(pol_p.action_space, spaces.Discrete))
        # the reward of B_A is read off the J_IRL pass unless J_IRL sees a subsample of it
        subsampled = bool(c.reward_batch) and c.reward_batch < batch_a["obs"].shape[0]
        extra_batches = (batch_p, batch_a) if subsampled else (batch_p,)

        def neg_regret(r_agent: torch.Tensor, r_extra: list[torch.Tensor]):
            r_p = r_extra[0]
            r_a = r_extra[1] if subsampled else r_agent
            regret, regret_stats = regret_estimate(r_p, r_a, ratio_ap, ratio_pa, alpha, c.gamma, c.regret_slack_grad)
            return -self.multiplier * regret, regret_stats

        stats: dict[str, float] = {}
        for _ in range(c.reward_steps):
            # one step at a time so that c moves after each reward step, as the dual ascent says
            stats = reward_steps(self.irl, self.reward_optimizer, self.expert, batch_a,
                                 _one_step(c), self.generator, extra_loss=neg_regret, learner=self,
                                 extra_batches=extra_batches, clamp_rewards=c.regret_clamp)
            if not math.isfinite(stats["irl_loss"]):
                self.warn("multiplier_update_skipped")  # a NaN J_IRL must not move c
            elif c.adaptive:
                # c <- c * exp(delta - J_IRL): more regret weight while J_IRL is under delta
                self.log_c = min(math.log(c.c_max), max(math.log(c.c_min), self.log_c + c.delta - stats["irl_loss"]))
        stats["multiplier"] = self.multiplier
        return stats

    def _frame_counts(self) -> tuple[int, int]:
        return self.collector_p.frames + self.collector_a.frames, self.collector_p.frames

    @property
    def reward(self) -> LearnedReward:
        return self.irl.reward

    @property
    def policy(self):
        return self.protagonist

    def _modules(self):
        return {"protagonist": self.protagonist.policy, "antagonist": self.antagonist.policy}

    def _optimizers(self):
        opts = {"protagonist": self.protagonist.policy.optimizer, "antagonist": self.antagonist.policy.optimizer,
                "reward": self.reward_optimizer}
        if hasattr(self.irl, "classifier_optimizer"):  # PAGAR-f-IRL's state classifier
            opts["classifier"] = self.irl.classifier_optimizer
        return opts

    def _restore_frame_counts(self, frames: int, protagonist_frames: int) -> None:
        self.collector_p.frames = protagonist_frames
        self.collector_a.frames = frames - protagonist_frames

    def _extra_state(self):
        return {"log_c": self.log_c, "irl": self.irl.state(),
                "return_scalers": [self.scaler_p.state(), self.scaler_a.state()]}

    def _load_extra_state(self, state):
        self.log_c = float(state.get("log_c", self.log_c))
        self.irl.load_state(state.get("irl", {}))
        if "return_scalers" in state:
            self.scaler_p.load_state(state["return_scalers"][0])
            self.scaler_a.load_state(state["return_scalers"][1])


def _policy_actions(policy, actions: torch.Tensor) -> torch.Tensor:
    return actions.long().flatten() if isinstance(policy.action_space, spaces.Discrete) else actions


def _one_step(config: PAGARConfig) -> PAGARConfig:
    import dataclasses

    return dataclasses.replace(config, reward_steps=1)


class PAGARGAIL(PAGAR):
    """PAGAR on GAIL's discriminator loss (the paper's PAGAR-GAIL)."""

    default_irl: ClassVar[str] = "gail"


class PAGARVAIL(PAGAR):
    """PAGAR on VAIL's bottlenecked discriminator loss (the paper's PAGAR-VAIL)."""

    default_irl: ClassVar[str] = "vail"


class PAGARFIRL(PAGAR):
    """PAGAR on f-IRL's state-marginal-matching loss."""

    default_irl: ClassVar[str] = "firl"
