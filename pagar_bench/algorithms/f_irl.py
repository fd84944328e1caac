"""f-IRL (Ni et al., CoRL 2020): inverse RL by matching the expert's state marginal.

The reward is state-only, r_theta(s). One iteration: train the policy under r_theta
(``policy_updates`` PPO iterations); fit a state classifier, expert (label 1) against the
agent's last rollout, whose logit estimates log u(s) = log rho_E(s) / rho_theta(s); step the
reward along the analytic gradient of D_f(rho_E || rho_theta) (their Theorem 4.1),

    grad_theta D_f = Cov_tau( sum_t h_f(u(s_t)), sum_t grad r_theta(s_t) ) / T,
    FKL h = -u,   RKL h = -log u,   JS h = -log(1 + u).

:class:`FIRLObjective` packs the last two steps behind :class:`IRLObjective`, so the same
loss is PAGAR's IRL part. Decisions (absorbing state, scaling): ``docs/algorithms/f_irl.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
import torch.nn.functional as F
from torch import nn

from pagar_bench.algorithms.agent import PPOAgent, iteration_metrics
from pagar_bench.algorithms.irl import IRLObjective
from pagar_bench.algorithms.learner import Learner, adam
from pagar_bench.algorithms.ppo import PPOConfig
from pagar_bench.algorithms.rollout import Rollout, score
from pagar_bench.algorithms.sac import SACAgent, SACConfig, metrics_of
from pagar_bench.errors import PagarBenchError
from pagar_bench.networks import MINIGRID_HIDDEN, MLP, MUJOCO_HIDDEN, is_minigrid_view, make_encoder
from pagar_bench.reward import LearnedReward, make_reward
from pagar_bench.tasks.spec import TaskSpec
from pagar_bench.validation import setting

DIVERGENCES = ("fkl", "rkl", "js")
#: choices of :attr:`FIRLConfig.policy_learner`
POLICY_LEARNERS = ("ppo", "sac")


@dataclass
class FIRLConfig(PPOConfig):
    """PPO settings (the inner policy learner) plus f-IRL's reward and classifier settings.

    Reward: Adam with L2 weight decay 1e-3 and clamp +-10 (the authors'); lr 1e-3 and 3 steps
    per 2048 frames where the authors take one step of lr 1e-4 per 5000 SAC steps over
    200-600 iterations, which a 300k-frame budget (~150 iterations) cannot afford.
    Classifier: Adam lr 3e-4, weight decay 1e-4 (the authors'), warm-started, 20 steps of
    256 + 256 states per reward step (the authors: 1200 steps of 800).
    """

    divergence: str = setting("fkl", choices=DIVERGENCES)
    reward_lr: float = setting(1e-3, low=0.0, high=10.0)
    reward_weight_decay: float = setting(1e-3, low=0.0, high=1e3)
    reward_steps: int = setting(3, low=1, high=10_000)  # reward gradient steps per iteration
    reward_clip: float = setting(10.0, positive=True)
    policy_updates: int = setting(1, low=1, high=1000)  # PPO iterations (rollout + update) per reward update
    classifier_lr: float = setting(3e-4, low=0.0, high=10.0)
    classifier_weight_decay: float = setting(1e-4, low=0.0, high=1e3)
    classifier_steps: int = setting(20, low=0, high=100_000)  # per reward step
    classifier_batch: int = setting(256, low=1, high=1 << 16)  # per class
    log_ratio_clip: float = setting(10.0, low=0.0, high=100.0)
    expert_trajectories: int = setting(10, low=0, high=10_000)  # resampled expert episodes in the covariance batch
    absorbing: bool = True  # marginals over S + an absorbing state after termination (docs)
    center_h: bool = True  # without episode lengths: h - E_rho_theta[h] (docs)
    normalize_reward: bool = True  # PPO sees r / std(discounted return); the learned reward is r
    # the policy learner: PPO (the default), or SAC (Box actions) on the learned reward
    # relabelling its replay batches, n_steps * n_envs SAC steps an iteration (docs)
    policy_learner: str = setting("ppo", choices=POLICY_LEARNERS)
    sac_learning_starts: int = setting(10_000)  # SACConfig's (rl-zoo's MuJoCo setting)
    sac_buffer_size: int = setting(1_000_000, low=1, high=10_000_000)
    sac_batch_size: int = setting(256, low=1, high=1 << 16)

    # fields added after runs were recorded, and the value those runs had (what the sweep
    # compares a record without the field against: pagar_bench.protocol.learner_diff)
    ADDED_FIELDS: ClassVar[dict[str, Any]] = {**PPOConfig.ADDED_FIELDS, "policy_learner": "ppo",
                                              "sac_learning_starts": 10_000, "sac_buffer_size": 1_000_000,
                                              "sac_batch_size": 256}

    def sac_config(self) -> SACConfig:
        """The settings of the SAC policy learner: SACConfig's (SB3's SAC, one env) with this
        config's discount and ``sac_*`` fields."""
        return SACConfig(gamma=self.gamma, learning_starts=self.sac_learning_starts, buffer_size=self.sac_buffer_size,
                         batch_size=self.sac_batch_size)

    @classmethod
    def for_task(cls, task: TaskSpec, **overrides: Any) -> "FIRLConfig":
        """The MiniGrid defaults, or the MuJoCo PPO settings for continuous families."""
        base = PPOConfig.for_task(task).__dict__.copy()
        base.update(overrides)
        return cls(**base)


# ---------------------------------------------------------------------------------------
# the f-divergence gradient


def h_function(divergence: str, log_ratio: torch.Tensor) -> torch.Tensor:
    """h_f(u) = f(u) - u f'(u) at u = rho_E / rho_theta, from log u: FKL -u, RKL -log u, JS -log(1 + u)."""
    if divergence == "fkl":
        return -log_ratio.exp()
    if divergence == "rkl":
        return -log_ratio
    if divergence == "js":
        return -F.softplus(log_ratio)  # -log(1 + u), stable
    raise PagarBenchError(f"unknown divergence {divergence!r}; choose one of {', '.join(DIVERGENCES)}")


def covariance_surrogate(h: torch.Tensor, r: torch.Tensor, segments: torch.Tensor) -> torch.Tensor:
    """L = mean_tau[(H_tau - mean H) R(tau)] / T with H_tau = sum h, R(tau) = sum r over each segment.

    grad L = Cov_tau(H, grad R) / T (Theorem 4.1 of f-IRL, alpha folded into the step size);
    ``h`` is treated as a constant. ``segments``: the trajectory id of each state (any
    integers); T is the mean trajectory length, so L divides by the number of states.
    """
    _, ids = torch.unique(segments, return_inverse=True)
    n = int(ids.max()) + 1
    H = torch.zeros(n, dtype=r.dtype).index_add(0, ids, h.detach().to(r.dtype))
    R = torch.zeros(n, dtype=r.dtype).index_add(0, ids, r)
    # Cov(H, grad R) / T = sum_tau (H_tau - mean H) grad R_tau / (n_tau * T), n_tau * T = #states
    return ((H - H.mean()) * R).sum() / r.shape[0]


def absorbing_log_ratios(log_ratio: torch.Tensor, length_agent: float, length_expert: float, horizon: float,
                         clip: float = 10.0) -> tuple[torch.Tensor, torch.Tensor]:
    """log u over the states and the absorbing state, from the classifier's normalised log-ratio.

    With eta(s) = rho(s) L / T and eta(abs) = 1 - L / T: log u(s) = log(rho_E / rho_theta)(s)
    + log(L_E / L_theta) and log u_abs = log(T - L_E) - log(T - L_theta), both clamped to +-clip.
    """
    log_u = (log_ratio + math.log(length_expert / length_agent)).clamp(-clip, clip)
    log_u_abs = math.log(max(horizon - length_expert, 1e-6)) - math.log(max(horizon - length_agent, 1e-6))
    return log_u, torch.tensor(log_u_abs, dtype=log_ratio.dtype).clamp(-clip, clip)


def divergence_estimate(divergence: str, log_ratio_expert: torch.Tensor, log_ratio_agent: torch.Tensor) -> float:
    """A plug-in estimate of D_f(rho_E || rho_theta) from the classifier's log-ratios.

    FKL = E_E[log u]; RKL = E_agent[-log u]; JS (as 2 JSD) = E_E[log(2u/(1+u))] + E_agent[log(2/(1+u))].
    """
    if divergence == "fkl":
        return float(log_ratio_expert.mean())
    if divergence == "rkl":
        return float(-log_ratio_agent.mean())
    log2 = math.log(2.0)
    return float((log2 - F.softplus(-log_ratio_expert)).mean() + (log2 - F.softplus(log_ratio_agent)).mean())


class StateClassifier(nn.Module):
    """Expert-vs-agent classifier on states; logit = log rho_E(s) / rho_theta(s) at the BCE optimum.

    ``make_encoder(obs_space)`` (the paper's MiniGrid conv encoder, or a flatten for Box
    observations) then an MLP to one logit; expert states are label 1.
    """

    def __init__(self, observation_space, hidden: tuple[int, ...] | None = None):
        super().__init__()
        if hidden is None:
            hidden = MINIGRID_HIDDEN if is_minigrid_view(observation_space) else MUJOCO_HIDDEN
        self.encoder, dim = make_encoder(observation_space)
        self.head = MLP(dim, hidden, 1, nn.Tanh)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.encoder(obs)).squeeze(-1)


class FIRLObjective(IRLObjective):
    """f-IRL's reward loss: the covariance surrogate of grad D_f(rho_E || rho_theta).

    Each :meth:`loss` call first fits the state classifier for ``classifier_steps`` steps
    (its own Adam) on the given expert and agent states, then returns the surrogate over
    the agent's trajectories (plus ``expert_trajectories`` of the expert's).

    Batches may carry a ``"segment"`` key (the trajectory id of each transition). Without
    it, as in PAGAR's flat transition batches, each transition is its own trajectory and the
    loss is the per-state covariance Cov_s(h(s), r(s)). With an ``"episode_length"`` (mean
    episode length, a scalar) in both batches and ``horizon`` set, h is taken on the
    marginals with an absorbing state (:func:`absorbing_log_ratios`); otherwise, with
    ``center_h``, h - E_agent[h].

    ``stats["irl_loss"]`` is J_IRL = D_f(rho_E || rho_agent), the plug-in estimate of
    :func:`divergence_estimate` from the classifier (FKL: E_E[log u]): what the reward's
    step decreases, 0 when the agent's states match the expert's. As PAGAR's J_IRL, its
    constraint J_IRL <= delta reads "the antagonist's state marginal is within delta (nats,
    for FKL/RKL; 2 JSD <= 2 ln 2 for JS) of the expert's". The classifier's BCE (GAIL's
    scale: chance 2 ln 2 = 1.386) is ``stats["classifier_bce"]``; it is not J_IRL, since a
    *low* BCE means the agent is *far* from the expert.

    Args:
        reward: a ``"state"`` :class:`LearnedReward`.
        classifier: a :class:`StateClassifier` on the same observations.
        divergence: "fkl", "rkl" or "js".
        classifier_lr, classifier_weight_decay, classifier_steps, classifier_batch: its training.
        log_ratio_clip: the classifier's log-ratio is clamped to +- this before h.
        center_h: without episode lengths, subtract the agent batch's mean h.
        expert_trajectories: expert trajectories in the covariance batch (the authors' code;
            0: the agent's alone); see :meth:`_expert_batch`.
        horizon: the task's T, for the absorbing state (``None``: no absorbing state).
        weight_decay: L2 on the reward's weights, in the loss so that any optimizer (PAGAR's
            too) applies it: (wd / 2) ||theta||^2, the gradient Adam's weight_decay adds.
    """

    name = "firl"

    def __init__(self, reward: LearnedReward, classifier: StateClassifier, divergence: str = "fkl", *,
                 classifier_lr: float = 3e-4, classifier_weight_decay: float = 1e-4, classifier_steps: int = 20,
                 classifier_batch: int = 256, log_ratio_clip: float = 10.0, center_h: bool = True,
                 expert_trajectories: int = 10, horizon: int | None = None, weight_decay: float = 0.0,
                 generator: torch.Generator | None = None):
        super().__init__(reward)
        if divergence not in DIVERGENCES:
            raise PagarBenchError(f"unknown divergence {divergence!r}; choose one of {', '.join(DIVERGENCES)}")
        self.classifier = classifier
        self.divergence = divergence
        self.classifier_optimizer = adam(classifier.parameters(), lr=classifier_lr,
                                         weight_decay=classifier_weight_decay)
        self.classifier_steps = classifier_steps
        self.classifier_batch = classifier_batch
        self.log_ratio_clip = log_ratio_clip
        self.center_h = center_h
        self.expert_trajectories = expert_trajectories
        self.horizon = horizon
        self.weight_decay = weight_decay
        self.generator = generator

    def fit_classifier(self, expert_obs: torch.Tensor, agent_obs: torch.Tensor) -> float:
        """``classifier_steps`` BCE steps, expert label 1, agent label 0; the last step's loss."""
        loss = torch.zeros(())
        for _ in range(self.classifier_steps):
            e = expert_obs[torch.randint(expert_obs.shape[0], (self.classifier_batch,), generator=self.generator)]
            a = agent_obs[torch.randint(agent_obs.shape[0], (self.classifier_batch,), generator=self.generator)]
            # BCE = E_E[-log D] + E_agent[-log(1 - D)], D = sigmoid(logit) = P(expert | s)
            loss = F.softplus(-self.classifier(e)).mean() + F.softplus(self.classifier(a)).mean()
            self.classifier_optimizer.zero_grad()
            loss.backward()
            self.classifier_optimizer.step()
        return loss.item()

    @torch.no_grad()
    def log_density_ratio(self, obs: torch.Tensor) -> torch.Tensor:
        """log rho_E(s) / rho_theta(s) as the classifier estimates it, clamped."""
        return self.classifier(obs).clamp(-self.log_ratio_clip, self.log_ratio_clip)

    def _expert_batch(self, expert: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """The expert states of the covariance batch and their trajectory ids.

        With ``"segment"``: ``expert_trajectories`` whole episodes drawn with replacement (the
        authors' ``resample_episodes``); without: every given transition, one trajectory each.
        """
        if "segment" not in expert:
            return expert["obs"], torch.arange(expert["obs"].shape[0])
        _, ids = torch.unique(expert["segment"], return_inverse=True)
        picks = torch.randint(int(ids.max()) + 1, (self.expert_trajectories,), generator=self.generator)
        rows = [torch.nonzero(ids == p).flatten() for p in picks.tolist()]
        seg = torch.cat([torch.full((len(r),), i, dtype=torch.long) for i, r in enumerate(rows)])
        return expert["obs"][torch.cat(rows)], seg

    def loss(self, expert, agent):
        classifier_loss = self.fit_classifier(expert["obs"], agent["obs"])
        log_u_agent = self.log_density_ratio(agent["obs"])
        log_u_expert = self.log_density_ratio(expert["obs"])
        n_agent = agent["obs"].shape[0]
        obs, log_u = agent["obs"], log_u_agent
        seg = agent["segment"] if "segment" in agent else torch.arange(n_agent)
        if self.expert_trajectories > 0:
            obs_e, seg_e = self._expert_batch(expert)
            obs = torch.cat([obs, obs_e])
            log_u = torch.cat([log_u, self.log_density_ratio(obs_e)])
            seg = torch.cat([seg, seg_e + seg.max() + 1])  # ids after the agent's: no mixed trajectory
        if self.horizon and "episode_length" in agent and "episode_length" in expert:
            log_u, log_u_abs = absorbing_log_ratios(log_u, float(agent["episode_length"]),
                                                    float(expert["episode_length"]), self.horizon, self.log_ratio_clip)
            # H_tau = sum_t [h(u(s_t)) - h(u_abs)]: marginals with the absorbing state, r = 0 there
            h = h_function(self.divergence, log_u) - h_function(self.divergence, log_u_abs)
        else:
            h = h_function(self.divergence, log_u)
            if self.center_h:
                h = h - h[:n_agent].mean()  # h - E_rho_theta[h]: normalised marginals, variable lengths
        r = self.reward(obs, torch.zeros(obs.shape[0], dtype=torch.long))  # clamped r(s); actions unused
        # grad L = Cov_tau(sum_t h(s_t), sum_t grad r(s_t)) / T: minimising L descends D_f
        loss = covariance_surrogate(h, r, seg)
        if self.weight_decay:
            loss = loss + 0.5 * self.weight_decay * sum(p.pow(2).sum() for p in self.reward.parameters())
        stats = {
            "irl_loss": divergence_estimate(self.divergence, log_u_expert, log_u_agent),
            "classifier_bce": float(F.softplus(-log_u_expert).mean() + F.softplus(log_u_agent).mean()),
            "classifier_loss": classifier_loss,
            "surrogate": loss.item(),
            "classifier_expert_acc": float((log_u_expert > 0).float().mean()),
            "classifier_agent_acc": float((log_u_agent < 0).float().mean()),
            "reward_agent": r[:n_agent].mean().item(),
        }
        if self.expert_trajectories > 0:
            stats["reward_expert"] = r[n_agent:].mean().item()
        return loss, stats


def make_firl_objective(spaces_: tuple, config: Any, algorithm: str, task_id: str,
                        generator: torch.Generator | None = None) -> FIRLObjective:
    """An :class:`FIRLObjective` with a fresh ``"state"`` reward and classifier.

    ``config`` is an :class:`FIRLConfig` or any config with some of its fields (PAGAR's):
    missing ones take :class:`FIRLConfig`'s defaults.
    """
    obs_space, act_space = spaces_
    defaults = FIRLConfig()

    def get(name: str):
        return getattr(config, name, getattr(defaults, name))

    reward = make_reward("state", obs_space, act_space, clip=get("reward_clip"), gamma=get("gamma"),
                         algorithm=algorithm, task=task_id)
    return FIRLObjective(
        reward, StateClassifier(obs_space), get("divergence"),
        classifier_lr=get("classifier_lr"), classifier_weight_decay=get("classifier_weight_decay"),
        classifier_steps=get("classifier_steps"), classifier_batch=get("classifier_batch"),
        log_ratio_clip=get("log_ratio_clip"), center_h=get("center_h"),
        expert_trajectories=get("expert_trajectories"), weight_decay=get("reward_weight_decay"),
        generator=generator,
    )


# ---------------------------------------------------------------------------------------
# the learner


def segment_ids(rollout: Rollout) -> torch.Tensor:
    """Flat ``(n_steps * n_envs,)`` ids of the episode segment each step belongs to.

    A segment is a maximal run of one env's steps within one episode (a rollout cuts
    episodes at its ends): the trajectories of f-IRL's covariance.
    """
    done = rollout.done().long()
    # steps after an episode end start a new segment
    starts = torch.cat([torch.zeros(1, rollout.n_envs, dtype=torch.long), done[:-1]], 0).cumsum(0)
    per_env = starts.max() + 1
    ids = starts + torch.arange(rollout.n_envs)[None, :] * per_env
    return ids.reshape(-1)


class FIRL(Learner):
    """f-IRL with a PPO (or SAC) policy learner and a state-only reward r_theta(s).

    ``FIRL(task, demos, seed=0, **config)``: see :class:`FIRLConfig`. ``.reward`` is the
    ``"state"`` :class:`LearnedReward`; ``.policy`` the SB3 PPO model trained under it (with
    ``policy_learner="sac"``: the SB3 SAC model of a :class:`SACAgent`).
    """

    algo: ClassVar[str] = "f-irl"
    Config: ClassVar[type] = FIRLConfig

    @classmethod
    def default_config(cls, task: TaskSpec) -> FIRLConfig:
        return FIRLConfig.for_task(task)

    @property
    def sac(self) -> bool:
        """Whether the policy learner is SAC (``policy_learner="sac"``)."""
        return self.config.policy_learner == "sac"

    def _build(self) -> None:
        c = self.config
        if self.sac:
            # every draw of the agent (random and policy actions, batches) from the learner's
            # generator, which a training checkpoint saves
            self.agent = SACAgent(self.task, c.sac_config(), self.seed, generator=self.generator, warn=self.warn)
        else:
            self.agent = PPOAgent(self.task, c, self.seed, warn=self.warn)
        self.irl = make_firl_objective((self.agent.venv.observation_space, self.agent.venv.action_space), c,
                                       self.algo, self.task.id, self.generator)
        self.irl.horizon = self.task.horizon if c.absorbing else None  # PAGAR's batches: never
        # the weight decay is in the objective's loss (so PAGAR's optimizer applies it too)
        self.reward_optimizer = adam(self.irl.reward.parameters(), lr=c.reward_lr)
        if self.demos is not None:
            ends = torch.as_tensor(self.demos.transitions().episode_end)
            # episode id of every expert transition
            self.expert_states = {"obs": self.expert.observations,
                                  "segment": torch.cat([torch.zeros(1, dtype=torch.long), ends[:-1].long()]).cumsum(0),
                                  "episode_length": torch.tensor(len(ends) / float(ends.sum()))}

    def _iteration(self) -> dict[str, float]:
        if self.sac:
            return self._sac_iteration()
        c = self.config
        # 1. train the policy under the current r_theta
        for _ in range(c.policy_updates):
            rollout = self.agent.collect()
            rewards = score(self.irl.reward, rollout)
            self.agent.compute_advantages(rollout, rewards, c.normalize_reward)
            ppo = self.agent.update([(rollout, True)], self.generator)
        agent = rollout.transitions()
        agent["segment"] = segment_ids(rollout)
        if c.absorbing:
            # renewal estimate of the mean episode length: steps per episode end, at most T
            ends = int(rollout.done().sum())
            agent["episode_length"] = torch.tensor(min(float(self.task.horizon), len(agent["obs"]) / max(ends, 1)))
        # 2-3. fit the classifier on expert vs the last rollout, then step r_theta along -grad D_f
        stats: dict[str, float] = {}
        for _ in range(c.reward_steps):
            loss, stats = self.irl.loss(self.expert_states, agent)
            self.finite_step(self.reward_optimizer, loss, "reward")
        return iteration_metrics(stats, ppo, rewards, self.agent)

    def _relabel(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """r_theta of a SAC replay batch, as it is now."""
        with torch.no_grad():
            return self.irl.reward(batch["obs"], batch["actions"], batch["next_obs"], batch["terminated"])

    def _sac_iteration(self) -> dict[str, float]:
        """``policy_updates`` x ``n_steps * n_envs`` SAC steps on the current r_theta (each
        replay batch relabelled with it), then the classifier and reward steps on the states
        of the latest ``n_steps * n_envs`` of them, one trajectory each (the per-state
        covariance, as PAGAR's flat batches)."""
        c, agent = self.config, self.agent
        frames = c.n_steps * c.n_envs
        start, ends = agent.frames, len(agent.stats.returns)
        sac: dict[str, torch.Tensor] = {}
        for _ in range(c.policy_updates):
            target = agent.frames + frames
            while agent.frames < target:
                sac = agent.round(self._relabel) or sac
        latest = agent.replay.latest(min(frames, agent.frames - start))
        states = {"obs": latest["obs"]}
        if c.absorbing:
            # renewal estimate of the mean episode length over this iteration, at most T
            ends = len(agent.stats.returns) - ends
            states["episode_length"] = torch.tensor(min(float(self.task.horizon), (agent.frames - start) / max(ends, 1)))
        stats: dict[str, float] = {}
        for _ in range(c.reward_steps):
            loss, stats = self.irl.loss(self.expert_states, states)
            self.finite_step(self.reward_optimizer, loss, "reward")
        metrics = {f"reward/{k}": v for k, v in stats.items()}
        metrics["reward/mean_learned_reward"] = float(self._relabel(latest).mean())
        metrics.update(metrics_of(sac, agent))
        return metrics

    @property
    def reward(self):
        return self.irl.reward

    @property
    def policy(self):
        return self.agent.model

    @property
    def agents(self):
        return (self.agent,)

    def _modules(self):
        # the reward is saved and restored by the base class (reward/)
        if self.sac:
            return {**{f"sac_{k}": m for k, m in self.agent.modules().items()}, "classifier": self.irl.classifier}
        return {"policy": self.agent.policy, "classifier": self.irl.classifier}

    def _optimizers(self):
        policy = self.agent.optimizer if self.sac else self.agent.policy.optimizer
        return {"policy": policy, "reward": self.reward_optimizer, "classifier": self.irl.classifier_optimizer}

    def _extra_state(self):
        return {"sac": self.agent.state()} if self.sac else {"return_scaler": self.agent.scaler.state()}

    def _load_extra_state(self, state):
        if self.sac:
            self.agent.load_state(state.get("sac", {}))
        elif "return_scaler" in state:
            self.agent.scaler.load_state(state["return_scaler"])

    def _extra_tensors(self):
        # checkpoints only: SAC's replay
        return self.agent.tensors() if self.sac else {}

    def _load_extra_tensors(self, tensors):
        if self.sac:
            self.agent.load_tensors(tensors)
