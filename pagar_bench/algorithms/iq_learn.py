"""IQ-Learn (Garg et al., 2021): inverse soft-Q learning, no adversary, no explicit reward.

One Q-function is learned; the reward is implicit, r(s, a, s') = Q(s, a) - gamma (1 - d) V(s'),
and the policy is Q's soft-greedy policy. Each vec-env step (``n_envs`` frames): act in the
envs, store the transitions in the online replay, then ``gradient_steps`` steps on the chi^2
"value" objective over ``batch_size`` expert plus ``batch_size`` online transitions:

    J(Q) = -E_E[ Q(s,a) - gamma (1-d) V(s') ] + E_{E u pi}[ V(s) - gamma (1-d) V(s') ]
           + 1/(4 alpha_chi) E_{E u pi}[ (Q(s,a) - gamma (1-d) V(s'))^2 ]

with d true termination only. Discrete actions: V(s) = alpha logsumexp(Q(s, .)/alpha), pi =
softmax(Q/alpha). Box actions: a SAC actor, V(s) = Q(s, a~pi) - alpha log pi(a|s).
Presets, decisions and their evidence: ``docs/algorithms/iq_learn.md``.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
import math
from typing import Any, Callable, ClassVar, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from gymnasium import spaces
from torch import nn

from pagar_bench.algorithms.learner import Learner, adam
from pagar_bench.algorithms.replay import OnlineCollector, OnlineReplay
from pagar_bench.algorithms.rollout import make_vec_env
from pagar_bench.algorithms.sac import update_target
from pagar_bench.algorithms.sb3_models import make_sac_model, make_soft_q_model
from pagar_bench.errors import PagarBenchError
from pagar_bench.reward import ACTIVATIONS, LearnedReward, make_reward
from pagar_bench.tasks.spec import TaskSpec
from pagar_bench.validation import check_config, setting

#: choices of :attr:`IQLearnConfig.value_loss` and :attr:`IQLearnConfig.absorbing`
VALUE_LOSSES = ("value", "v0", "value_expert")
ABSORBING = ("zero", "min", "max", "repeat")
CHI2_ROWS = ("all", "expert")

#: :meth:`IQLearnConfig.for_task`'s presets: per family, the fields that differ from the
#: dataclass defaults (which are the authors' discrete settings)
PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "authors": {
        "minigrid": {},
        # the SAC agent of the authors' MuJoCo runs: batch 256 + 256, critic lr 3e-4, actor lr
        # 3e-5, target critic with soft updates every step, 256x2 ReLU networks, 500k replay
        "continuous": dict(buffer_size=500_000, batch_size=256, lr=3e-4, actor_lr=3e-5, hidden=(256, 256),
                           activation="relu"),
    },
    "fast": {
        # 16 envs, one update of 128 + 128 per vec-env step (16 frames): docs/algorithms/iq_learn.md
        "minigrid": dict(n_envs=16, batch_size=128),
        # 4 envs, one update of 256 + 256 per vec-env step (4 frames); LS-IQ's absorbing value
        "continuous": dict(n_envs=4, absorbing="min"),
    },
}


@dataclass
class IQLearnConfig:
    """IQ-Learn's settings. The defaults are the authors' discrete ones (``conf/agent/softq.yaml``,
    ``conf/config.yaml``) unless a comment says otherwise; :meth:`for_task` picks the MiniGrid
    (discrete) or MuJoCo (continuous) set, ours (the learner's default) or the authors'.

    Attributes:
        n_envs: parallel envs the policy acts in (each env step is one frame).
        buffer_size: capacity of the online replay.
        learning_starts: online transitions to collect before the first update.
        batch_size: transitions drawn from *each* of the expert data and the online replay.
        train_freq: vec-env steps per round (a round: ``train_freq`` steps, then
            ``gradient_steps`` updates).
        gradient_steps: updates of Q (and the actor) per round.
        lr: learning rate of Q (Adam).
        actor_lr: learning rate of the SAC actor (Box actions only).
        gamma: discount of the soft Bellman operator.
        alpha: entropy temperature (fixed), or its start with ``auto_alpha``.
        auto_alpha: learn the temperature so that the policy's entropy tracks
            ``target_entropy`` (SAC's automatic temperature; SAC-discrete's for Discrete
            actions): alpha then scales with Q, in V(s) and when acting.
        target_entropy: with ``auto_alpha`` on Discrete actions, the target entropy of
            softmax(Q/alpha) as a fraction of the largest, log |A|; on Box actions SAC's -|A|.
        alpha_lr: learning rate of log alpha (Adam).
        alpha_chi: weight of the chi^2 regulariser, 1/(4 alpha_chi) E[r^2].
        use_target: V(s') from a target network (no gradient) instead of the online Q.
        tau: soft update of the target, theta' <- tau theta + (1 - tau) theta' (1.0: hard copy).
        target_update_interval: updates between target updates.
        hidden: hidden sizes of Q (and actor); ``None``: the paper's heads (64 on the MiniGrid
            encoder, 100, 100 on flat observations).
        activation: ``"tanh"``, ``"relu"`` or ``"elu"``.
        reward_clip: the exported reward is clamped into [-reward_clip, reward_clip].
        value_samples: actions per state when the exported continuous reward estimates V(s').
        value_loss: the objective's second term (the authors' ``method.loss``): ``"value"``,
            E_{E u pi}[V(s) - gamma (1-d) V(s')]; ``"v0"``, (1 - gamma) E_E[V(s)] on the expert's
            states (their MuJoCo runs on envs that terminate: Hopper, Walker2d, Humanoid);
            ``"value_expert"``, E_E[V(s) - gamma (1-d) V(s')] (their Atari runs).
        chi2_rows: the rows the chi^2 penalty averages over: ``"all"`` (expert and online; the
            authors' ``method.regularize``) or ``"expert"`` (their ``method.chi`` without it,
            as in their Atari runs: with ``value_loss="value_expert"`` the loss then sees the
            expert's rows only, i.e. offline IQ-Learn fed by the expert buffer).
        absorbing: what follows a true termination: ``"zero"``, V(s_A) = 0 (IQ-Learn's); ``"min"``,
            V(s_A) = r_min / (1 - gamma) with r_min = -4 alpha_chi, the lowest reward the chi^2
            objective gives (LS-IQ's bound: termination as failure); ``"max"``, r_max / (1 - gamma)
            with r_max = 4 alpha_chi, the highest (termination as the goal); ``"repeat"``, the terminal transition's reward
            repeats forever in s_A, so Q(s, a) of a terminal transition is r / (1 - gamma) and
            its chi^2 penalty, summed over the repeats, is weighted 1 - gamma (LS-IQ's
            ``treat_absorbing_states`` with the IQ-Learn loss).
        iteration_frames: env frames per learner iteration (the unit of the learner's
            bookkeeping: metrics, NaN checks, checkpoints); an iteration repeats rounds of
            ``train_freq`` steps and ``gradient_steps`` updates until it has this many.
    """

    n_envs: int = setting(1, low=1, high=256)
    buffer_size: int = setting(100_000, low=1, high=2_000_000)  # the authors' discrete runs keep 25k
    learning_starts: int = 1280
    batch_size: int = setting(32, low=1, high=1 << 16)
    train_freq: int = setting(1, low=1, high=10_000)
    gradient_steps: int = setting(1, low=1, high=10_000)
    lr: float = setting(1e-4, positive=True, high=10.0)
    actor_lr: float = setting(3e-5, positive=True, high=10.0)
    gamma: float = setting(0.99, low=0.0, high=1.0)
    alpha: float = setting(0.01, positive=True)
    auto_alpha: bool = False
    target_entropy: float = setting(0.5, positive=True, high=1.0)
    alpha_lr: float = setting(3e-4, positive=True, high=10.0)
    alpha_chi: float = setting(0.5, positive=True)
    use_target: bool = True  # the authors' discrete runs: False (docs/algorithms/iq_learn.md)
    tau: float = setting(0.005, positive=True, high=1.0)  # 1.0: a hard copy
    target_update_interval: int = setting(1, low=1)
    hidden: Sequence[int] | None = setting(None, layers=True)
    activation: str = setting("tanh", choices=tuple(ACTIVATIONS))
    reward_clip: float = setting(10.0, positive=True)
    value_samples: int = setting(16, low=1, high=1024)
    value_loss: str = setting("value", choices=VALUE_LOSSES)
    chi2_rows: str = setting("all", choices=CHI2_ROWS)
    absorbing: str = setting("zero", choices=ABSORBING)
    iteration_frames: int = setting(256, low=1, high=1 << 20)  # not the authors': bookkeeping only

    # fields added after runs were recorded, and the value those runs had (what the sweep
    # compares a record without the field against: pagar_bench.protocol.learner_diff)
    ADDED_FIELDS: ClassVar[dict[str, Any]] = {"auto_alpha": False, "target_entropy": 0.5, "alpha_lr": 3e-4}

    @classmethod
    def for_task(cls, task: TaskSpec, preset: str = "fast", **overrides: Any) -> "IQLearnConfig":
        """The settings for the task's family: discrete MiniGrid, or continuous MuJoCo and others.

        ``preset="authors"``: the authors' settings of that family; ``"fast"`` (the default):
        ours, which differ from them where ``docs/algorithms/iq_learn.md`` says so and why.
        """
        if preset not in PRESETS:
            raise PagarBenchError(f"unknown IQ-Learn preset {preset!r}; choose one of {', '.join(PRESETS)}")
        family = "minigrid" if task.family == "minigrid" else "continuous"
        base = {**PRESETS["authors"][family], **PRESETS[preset][family], **overrides}
        return cls(**base)

    def absorbing_value(self) -> float:
        """V(s_A) of the absorbing state: 0, or LS-IQ's bounds r_min / (1 - gamma) (``"min"``) and
        r_max / (1 - gamma) (``"max"``) with r_max = -r_min = 4 alpha_chi.

        With the chi^2 term c E_{E u pi}[r^2], c = 1 / (4 alpha_chi), the optimal implicit reward
        lies in [-1/c, 1/c]: -1/c where only the policy goes, 1/c where only the expert does
        (LS-IQ, Al-Hafez et al. 2023). An absorbing state only the policy reaches (a fall) earns
        the lowest reward forever; one only the expert's episodes end in (a goal) the highest.
        """
        bound = 4.0 * self.alpha_chi / (1.0 - self.gamma)
        return {"min": -bound, "max": bound}.get(self.absorbing, 0.0)

    def loss_options(self) -> dict[str, Any]:
        """:func:`iq_loss`'s keyword options under these settings."""
        return {"v_absorbing": self.absorbing_value(), "terminal_chi2_weight": self.terminal_chi2_weight(),
                "value_loss": self.value_loss, "chi2_rows": self.chi2_rows}

    def terminal_chi2_weight(self) -> float:
        """The chi^2 weight of a terminal transition: 1, or 1 - gamma with ``absorbing="repeat"``."""
        return 1.0 - self.gamma if self.absorbing == "repeat" else 1.0

    def __post_init__(self) -> None:
        if isinstance(self.hidden, str):  # IQLearnConfig(hidden="256,256") from Python
            try:
                self.hidden = tuple(int(h) for h in self.hidden.split(","))
            except ValueError:
                raise PagarBenchError(
                    f"IQLearnConfig.hidden must be layer sizes like 256,256, got {self.hidden!r}") from None
        check_config(self, "IQLearnConfig")  # every field against its declaration
        if self.hidden is not None:
            self.hidden = tuple(self.hidden)
        # what a field alone cannot say
        if self.absorbing != "zero" and not self.gamma < 1.0:
            raise PagarBenchError(f"IQLearnConfig: absorbing={self.absorbing!r} needs gamma < 1 (an absorbing state "
                                  "earns its reward forever)")


# ---------------------------------------------------------------------------------------
# the objective


def iq_loss(q_sa: torch.Tensor, v_s: torch.Tensor, v_next: torch.Tensor, terminated: torch.Tensor,
            is_expert: torch.Tensor, gamma: float, alpha_chi: float, *, v_absorbing: float = 0.0,
            terminal_chi2_weight: float = 1.0, value_loss: str = "value", chi2_rows: str = "all"
            ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """IQ-Learn's chi^2 objective on a mixed batch, to minimise.

    All inputs are ``(batch,)``: Q(s, a), V(s), V(s') (already detached when it comes from
    a target network), true termination, and whether each row is an expert transition.
    After a termination s' is the absorbing state, whose value is ``v_absorbing`` (0 in
    IQ-Learn), and the chi^2 penalty of the row is weighted by ``terminal_chi2_weight``
    (1 in IQ-Learn). ``value_loss`` and ``chi2_rows``: see :class:`IQLearnConfig`.
    Returns the loss and its terms (tensors, for logging).
    """
    # gamma V(s'), with V(s') = V(s_A) after a termination; a truncated step bootstraps
    y = gamma * torch.where(terminated.bool(), torch.full_like(v_next, v_absorbing), v_next)
    # implicit reward r = Q(s, a) - gamma V(s')
    r = q_sa - y
    # -E_E[Q(s, a) - gamma V(s')]
    softq = -r[is_expert].mean()
    if value_loss == "v0":
        # (1 - gamma) E_E[V(s)]: the expert's states stand in for the initial ones
        value = (1.0 - gamma) * v_s[is_expert].mean()
    elif value_loss == "value_expert":
        # E_E[V(s) - gamma V(s')]
        value = (v_s - y)[is_expert].mean()
    else:
        # E_{E u pi}[V(s) - gamma V(s')]
        value = (v_s - y).mean()
    # 1/(4 alpha_chi) E_{E u pi}[r^2] (or E_E[r^2])
    r2 = r.pow(2)
    if terminal_chi2_weight != 1.0:
        r2 = torch.where(terminated.bool(), terminal_chi2_weight * r2, r2)
    chi2 = (r2[is_expert] if chi2_rows == "expert" else r2).mean() / (4.0 * alpha_chi)
    loss = softq + value + chi2
    terms = {"softq_loss": softq, "value_loss": value, "chi2_loss": chi2,
             "expert_reward": r[is_expert].mean(), "policy_reward": r[~is_expert].mean()}
    return loss, terms


def soft_value(q: torch.Tensor, alpha: float) -> torch.Tensor:
    """V(s) = alpha logsumexp(Q(s, .) / alpha) of ``(batch, n_actions)`` Q-values."""
    return alpha * torch.logsumexp(q / alpha, dim=-1)


def discrete_iq_loss(q_fn: Callable[[torch.Tensor], torch.Tensor],
                     target_q_fn: Callable[[torch.Tensor], torch.Tensor] | None,
                     batch: dict[str, torch.Tensor], is_expert: torch.Tensor, *, alpha: float, gamma: float,
                     alpha_chi: float, **options: Any) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """:func:`iq_loss` for discrete actions: ``q_fn(obs)`` gives Q(s, .); V(s') comes from
    ``target_q_fn`` without gradient, or from ``q_fn`` with it when ``target_q_fn`` is None.
    ``options``: :func:`iq_loss`'s keyword options."""
    n = batch["obs"].shape[0]
    if target_q_fn is None:
        # one forward pass over s and s' (the gradient flows through both)
        q_both = q_fn(torch.cat([batch["obs"], batch["next_obs"]]))
        q, q_next = q_both[:n], q_both[n:]
    else:
        q = q_fn(batch["obs"])
        with torch.no_grad():
            q_next = target_q_fn(batch["next_obs"])
    q_sa = q.gather(1, batch["actions"].long().reshape(-1, 1)).squeeze(1)
    v_s = soft_value(q, alpha)
    v_next = soft_value(q_next, alpha)
    return iq_loss(q_sa, v_s, v_next, batch["terminated"], is_expert, gamma, alpha_chi, **options)


# ---------------------------------------------------------------------------------------
# the replay batch


def concat_batches(expert: dict[str, torch.Tensor], online: dict[str, torch.Tensor]) -> tuple[dict, torch.Tensor]:
    """One batch of online then expert rows (in the online replay's dtypes), and the expert-row mask."""
    batch = {k: torch.cat([online[k], expert[k].to(online[k].dtype).reshape(-1, *online[k].shape[1:])])
             for k in ("obs", "actions", "next_obs", "terminated")}
    is_expert = torch.cat([torch.zeros(online["obs"].shape[0], dtype=torch.bool),
                           torch.ones(expert["obs"].shape[0], dtype=torch.bool)])
    return batch, is_expert


# ---------------------------------------------------------------------------------------
# the learner


class IQLearn(Learner):
    """Inverse soft-Q learning: the Q-function is the reward (implicitly) and the policy.

    ``IQLearn(task, demos, seed=0, **config)``: see :class:`IQLearnConfig` for the options.
    ``.reward`` is the implicit reward r = Q(s, a) - gamma (1 - d) V(s') (a ``"soft-q"`` or
    ``"soft-q-continuous"`` :class:`LearnedReward`); ``.policy`` an SB3 ``DQN`` (discrete) or
    ``SAC`` (continuous) model running the same networks.
    """

    algo: ClassVar[str] = "iq-learn"
    Config: ClassVar[type] = IQLearnConfig

    @classmethod
    def default_config(cls, task: TaskSpec) -> IQLearnConfig:
        return IQLearnConfig.for_task(task)

    def _build(self) -> None:
        c = self.config
        self.venv = make_vec_env(self.task, c.n_envs, self.seed)
        obs_space, act_space = self.venv.observation_space, self.venv.action_space
        self.discrete = isinstance(act_space, spaces.Discrete)
        if not self.discrete and not isinstance(act_space, spaces.Box):
            raise PagarBenchError(f"IQ-Learn takes Discrete or Box actions, got {act_space!r}")
        common = dict(hidden=c.hidden, activation=c.activation, alpha=c.alpha, gamma=c.gamma, clip=c.reward_clip,
                      algorithm=self.algo, task=self.task.id)
        if self.discrete:
            self.q = make_reward("soft-q", obs_space, act_space, **common)
        else:
            self.q = make_reward("soft-q-continuous", obs_space, act_space, value_samples=c.value_samples, **common)
        self.q_target = copy.deepcopy(self.q).requires_grad_(False)
        if self.discrete:
            self.model = make_soft_q_model(self.venv, self.q, self.q_target, c.alpha)
            self.critic_optimizer = adam(self.q.parameters(), lr=c.lr)
            self.replay = OnlineReplay(c.buffer_size, obs_space, (), torch.long)
        else:
            self.model = make_sac_model(self.venv, self.q, self.q_target)
            critic_params = list(self.q.encoder.parameters()) + list(self.q.q_net.parameters())
            self.critic_optimizer = adam(critic_params, lr=c.lr)
            self.actor_optimizer = adam(self.q.actor.parameters(), lr=c.actor_lr)
            self.replay = OnlineReplay(c.buffer_size, obs_space, (int(np.prod(act_space.shape)),), torch.float32)
        if self.expert is not None and not self.discrete:
            # the critic and actor work on actions in [-1, 1]
            self.expert.actions = self.q.normalise_actions(self.expert.actions)
        self.collector = OnlineCollector(self.venv, self.replay, self._act)
        self.updates = 0
        self.log_alpha = self.alpha_optimizer = None
        if c.auto_alpha:
            self.log_alpha = torch.tensor(math.log(c.alpha), requires_grad=True)
            self.alpha_optimizer = adam([self.log_alpha], lr=c.alpha_lr)
            n_dims = int(np.prod(act_space.shape)) if not self.discrete else 0
            # the entropy alpha steers toward: a fraction of log |A|, or SAC's -|A| for Box actions
            self.target_entropy = c.target_entropy * math.log(act_space.n) if self.discrete else -float(n_dims)
        self.alpha = c.alpha

    @property
    def alpha(self) -> float:
        """The entropy temperature now: ``config.alpha``, or the learned one with ``auto_alpha``."""
        return self._alpha

    @alpha.setter
    def alpha(self, value: float) -> None:
        # everything that reads alpha: V(s) in the loss (here), the exported reward's V(s'),
        # the SB3 model's softmax(Q/alpha)
        self._alpha = value
        self.q.alpha = self.q_target.alpha = value
        if self.discrete:
            policy = self.model.policy
            policy.q_net.alpha = policy.q_net_target.alpha = policy._alpha = value

    # -- acting ------------------------------------------------------------------------

    @torch.no_grad()
    def _act(self, obs: np.ndarray) -> tuple[torch.Tensor, np.ndarray]:
        """Sampled actions: (as stored in the replay, as sent to the env)."""
        obs_t = torch.as_tensor(obs)
        if self.discrete:
            # a ~ softmax(Q(s, .) / alpha); a saturated Q (inf) must not make the probabilities
            # NaN (NaN weights, true divergence, are caught after the iteration)
            logits = self.q.q_values(obs_t) / self.alpha
            if not bool(torch.isfinite(logits).all()):
                self.warn("q_nonfinite")
                logits = torch.nan_to_num(logits, nan=0.0, posinf=1e30, neginf=-1e30)
            probs = F.softmax(logits, dim=1)
            actions = torch.multinomial(probs, 1, generator=self.generator).reshape(-1)
            return actions, actions.numpy()
        mu, log_std = self.q.actor.distribution(self.q.features(obs_t))
        noise = torch.randn(mu.shape, generator=self.generator)
        # a = tanh(mu + std * eps), sent to the env rescaled to [low, high]
        actions = torch.tanh(mu + log_std.exp() * noise)
        if not bool(torch.isfinite(actions).all()):
            self.warn("actions_nonfinite")
            actions = torch.nan_to_num(actions, nan=0.0)
        return actions, self.q.env_actions(actions).numpy()

    # -- learning ----------------------------------------------------------------------

    def _update(self) -> dict[str, torch.Tensor]:
        c = self.config
        expert = self.expert.sample(c.batch_size, self.generator)
        online = self.replay.sample(c.batch_size, self.generator)
        batch, is_expert = concat_batches(expert, online)
        if self.discrete:
            target = self.q_target.q_values if c.use_target else None
            loss, terms = discrete_iq_loss(self.q.q_values, target, batch, is_expert, alpha=self.alpha,
                                           gamma=c.gamma, alpha_chi=c.alpha_chi, **c.loss_options())
        else:
            loss, terms = self._continuous_loss(batch, is_expert)
        self.finite_step(self.critic_optimizer, loss, "critic")
        if not self.discrete:
            terms.update(self._actor_step(batch["obs"]))
        if c.auto_alpha:
            terms.update(self._alpha_step(batch["obs"]))
        self.updates += 1
        if c.use_target and self.updates % c.target_update_interval == 0:
            update_target(self.q, self.q_target, c.tau)
        terms["irl_loss"] = loss
        return terms

    def _continuous_loss(self, batch: dict[str, torch.Tensor], is_expert: torch.Tensor):
        c = self.config
        f = self.q.features(batch["obs"])
        q_sa = self.q.q_of_features(f, batch["actions"])
        with torch.no_grad():
            a_pi, logp = self.q.actor.sample(f)
            a_next, logp_next = self.q.sample_actions(batch["next_obs"])
        # V(s) = Q(s, a~pi) - alpha log pi(a|s)
        v_s = self.q.q_of_features(f, a_pi) - self.alpha * logp
        # V(s') likewise, from the target critic (no gradient) or from the online one
        with torch.set_grad_enabled(not c.use_target):
            critic = self.q_target if c.use_target else self.q
            v_next = critic.q_value(batch["next_obs"], a_next) - self.alpha * logp_next
        return iq_loss(q_sa, v_s, v_next, batch["terminated"], is_expert, c.gamma, c.alpha_chi, **c.loss_options())

    def _actor_step(self, obs: torch.Tensor) -> dict[str, torch.Tensor]:
        f = self.q.features(obs).detach()
        actions, logp = self.q.actor.sample(f)
        # SAC actor: min E_s[alpha log pi(a|s) - Q(s, a)], a ~ pi reparameterised
        actor_loss = (self.alpha * logp - self.q.q_of_features(f, actions)).mean()
        self.finite_step(self.actor_optimizer, actor_loss, "actor")
        return {"actor_loss": actor_loss, "entropy": -logp.mean()}

    def _alpha_step(self, obs: torch.Tensor) -> dict[str, torch.Tensor]:
        """One step of the automatic temperature: min_alpha E_s[log alpha (H(pi(.|s)) - H_target)],
        so alpha falls while the policy's entropy is above the target and rises below it."""
        with torch.no_grad():
            if self.discrete:
                log_pi = torch.log_softmax(self.q.q_values(obs) / self.alpha, dim=-1)
                entropy = -(log_pi.exp() * log_pi).sum(-1)
            else:
                entropy = -self.q.sample_actions(obs)[1]
        loss = self.log_alpha * (entropy - self.target_entropy).mean()
        if self.finite_step(self.alpha_optimizer, loss, "alpha"):
            self.alpha = float(self.log_alpha.detach().exp())
        return {"alpha": torch.tensor(self.alpha), "policy_entropy": entropy.mean()}

    def _iteration(self) -> dict[str, float]:
        c = self.config
        terms: dict[str, torch.Tensor] = {}
        start = self.collector.frames
        # rounds of (train_freq steps, gradient_steps updates), as many as make iteration_frames:
        # the base class's per-iteration work (weight checks, metrics) is then paid once per
        # iteration, not once per env step
        while self.collector.frames - start < c.iteration_frames:
            for _ in range(c.train_freq):
                self.collector.step()
            if self.replay.size >= c.learning_starts:
                for _ in range(c.gradient_steps):
                    terms = self._update()
        metrics = {f"reward/{k}": float(v.detach()) for k, v in terms.items()}
        metrics.update(self.collector.stats.drain())
        return metrics

    # -- interface ---------------------------------------------------------------------

    @property
    def reward(self) -> LearnedReward:
        return self.q

    @property
    def policy(self):
        return self.model

    @property
    def agents(self):
        return (self.collector,)

    def _modules(self) -> dict[str, nn.Module]:
        return {"q": self.q, "q_target": self.q_target}

    def _optimizers(self) -> dict[str, torch.optim.Optimizer]:
        opts = {"critic": self.critic_optimizer}
        if not self.discrete:
            opts["actor"] = self.actor_optimizer
        if self.alpha_optimizer is not None:
            opts["alpha"] = self.alpha_optimizer
        return opts

    def _extra_state(self) -> dict[str, Any]:
        state: dict[str, Any] = {"updates": self.updates}
        if self.log_alpha is not None:
            state["log_alpha"] = float(self.log_alpha.detach())
        return state

    def _load_extra_state(self, state: dict[str, Any]) -> None:
        updates = state.get("updates", 0)
        if not isinstance(updates, int) or isinstance(updates, bool) or updates < 0:
            raise ValueError(f"updates must be a non-negative integer, got {updates!r}")
        self.updates = updates
        if self.log_alpha is not None and "log_alpha" in state:
            log_alpha = float(state["log_alpha"])
            if not math.isfinite(log_alpha) or abs(log_alpha) > 50:
                raise ValueError(f"log_alpha must be a finite number in [-50, 50], got {log_alpha!r}")
            with torch.no_grad():
                self.log_alpha.fill_(log_alpha)
            self.alpha = float(self.log_alpha.detach().exp())

    def _extra_tensors(self) -> dict[str, torch.Tensor]:
        # checkpoints only: the online replay (its filled part) and where it writes next
        return self.replay.tensors()

    def _load_extra_tensors(self, tensors: dict[str, torch.Tensor]) -> None:
        self.replay.load_tensors(tensors)
