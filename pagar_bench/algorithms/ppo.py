"""The PPO pieces every policy learner here uses (Schulman et al., 2017), top to bottom.

:class:`PPOConfig` (the paper's MiniGrid settings, or its MuJoCo ones), the SB3 actor-critic
the learners train (:func:`make_actor_critic`), generalised advantage estimation
(:func:`compute_gae`), PPO's return scaling (:class:`ReturnScaler`) and the clipped update
(:func:`ppo_update`), which also takes the rollouts of another policy as an off-policy term
(PAGAR's protagonist learning from the antagonist's samples). See ``docs/algorithms/ppo.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar, Sequence

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.vec_env import VecEnv

from pagar_bench.algorithms.rollout import Rollout, evaluate_policy
from pagar_bench.networks import policy_kwargs_for
from pagar_bench.tasks.spec import TaskSpec
from pagar_bench.validation import check_config, setting


GRAD_CLIPS = ("norm", "nan_to_num")
INITS = ("sb3", "torch-ac")


@dataclass
class PPOConfig:
    """PPO settings; the defaults are the paper's MiniGrid runs (:meth:`for_task`: its MuJoCo ones)."""

    n_envs: int = setting(16, low=1, high=256)
    n_steps: int = setting(128, low=1, high=65536)
    epochs: int = setting(4, low=1, high=1000)
    minibatch_size: int = setting(256, low=1, high=1 << 20)
    lr: float = setting(1e-3, low=0.0, high=10.0)
    gamma: float = setting(0.99, low=0.0, high=1.0)
    gae_lambda: float = setting(0.95, low=0.0, high=1.0)
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    clip: float = setting(0.2, low=0.0, high=1e6)
    max_grad_norm: float = setting(0.5, low=0.0)
    normalize_advantage: bool = False
    # "norm": the gradient's norm clipped to max_grad_norm; "nan_to_num": not clipped, NaN
    # entries 0 and +-inf +-1 (the PAGAR authors' clip_grad_value, which ignores its bound)
    grad_clip: str = setting("norm", choices=GRAD_CLIPS)
    clip_value_loss: float = setting(0.0, low=0.0, high=1e6)  # > 0: PPO2's clipped value loss, this range
    bootstrap_timeouts: bool = True  # False: a time-out ends the return as a termination does
    adam_eps: float = setting(1e-5, positive=True)  # the policy's Adam eps (SB3's; torch-ac's is 1e-8)
    init: str = setting("sb3", choices=INITS)  # the policy's initial weights (docs/algorithms/ppo.md)

    # fields added after runs were recorded, and the value those runs had (what the sweep
    # compares a record without the field against: pagar_bench.protocol.learner_diff)
    ADDED_FIELDS: ClassVar[dict[str, Any]] = {"grad_clip": "norm", "clip_value_loss": 0.0,
                                              "bootstrap_timeouts": True, "adam_eps": 1e-5, "init": "sb3"}

    def __post_init__(self) -> None:
        check_config(self, type(self).__name__)  # every field against its declaration, at construction

    @classmethod
    def for_task(cls, task: TaskSpec, **overrides: Any) -> "PPOConfig":
        """The paper's settings for the task's family: MiniGrid defaults, or its MuJoCo ones."""
        base: dict[str, Any] = {}
        if task.family != "minigrid":
            # 2048 samples per policy per iteration, 10 epochs of minibatch 64, lr 3e-4, lambda 0.98
            base = dict(n_envs=4, n_steps=512, epochs=10, minibatch_size=64, lr=3e-4, gae_lambda=0.98,
                        ent_coef=0.0)
        base.update(overrides)
        return cls(**base)


def make_actor_critic(venv: VecEnv, config: PPOConfig, seed: int) -> PPO:
    """An SB3 ``PPO`` model holding the paper's actor-critic for the env's spaces.

    The learners train ``model.policy`` with their own loops; the model object is what a
    user gets back (``predict``, ``save``), exactly as from SB3. Its weights are drawn
    from ``seed``; SB3's own ``seed=`` is not used because it would also re-seed the envs
    and overwrite their training-range episode seeds.
    """
    torch.manual_seed(seed)
    model = PPO(
        "MlpPolicy",
        venv,
        learning_rate=config.lr,
        n_steps=config.n_steps,
        batch_size=config.minibatch_size,
        n_epochs=config.epochs,
        gamma=config.gamma,
        gae_lambda=config.gae_lambda,
        clip_range=config.clip,
        ent_coef=config.ent_coef,
        vf_coef=config.vf_coef,
        max_grad_norm=config.max_grad_norm,
        normalize_advantage=config.normalize_advantage,
        # SB3's own Adam setting (eps 1e-5 unless adam_eps), with the fused kernel (one C++ pass over all parameters)
        policy_kwargs={**policy_kwargs_for(venv.observation_space, "PPO"),
                       "optimizer_kwargs": {"eps": config.adam_eps, "fused": True}},
        device="cpu",
        verbose=0,
    )
    if config.init == "torch-ac":
        torch_ac_init(model.policy)
    return model


@torch.no_grad()
def torch_ac_init(module: torch.nn.Module) -> None:
    """torch-ac's ``init_params`` (the PAGAR authors' MiniGrid networks), in place: every
    Linear layer's weights drawn N(0, 1) with each row scaled to unit norm, its bias 0;
    convolutions at PyTorch's default initialisation (torch-ac leaves them as built)."""
    for m in module.modules():
        if isinstance(m, torch.nn.Linear):
            m.weight.normal_(0.0, 1.0)
            m.weight.mul_(1.0 / m.weight.pow(2).sum(1, keepdim=True).sqrt())
            if m.bias is not None:
                m.bias.zero_()
        elif isinstance(m, torch.nn.Conv2d):
            m.reset_parameters()


def clip_gradients(parameters: Sequence[torch.nn.Parameter], mode: str, max_norm: float) -> None:
    """A policy's or a discriminator's gradients before its step: ``"norm"`` clips their joint
    norm to ``max_norm``; ``"nan_to_num"`` clips nothing and replaces each NaN entry by 0,
    +inf by 1 and -inf by -1 (what the PAGAR authors' ``clip_grad_value`` does)."""
    if mode == "norm":
        torch.nn.utils.clip_grad_norm_(parameters, max_norm, foreach=True)
    elif mode == "nan_to_num":
        for p in parameters:
            if p.grad is not None:
                torch.nan_to_num_(p.grad, nan=0.0, posinf=1.0, neginf=-1.0)
    else:
        raise ValueError(mode)


def compute_gae(rollout: Rollout, rewards: torch.Tensor, gamma: float, lam: float,
                bootstrap_timeouts: bool = True) -> None:
    """Generalised advantage estimation, in place.

    delta_t = r_t + gamma * (1 - terminated_t) * V(s'_t) - V(s_t), where s'_t is the true next
    state (a time-out bootstraps from the value of its final observation, unless
    ``bootstrap_timeouts=False``: then it ends the return as a termination does); the recursion
    A_t = delta_t + gamma * lam * (1 - done_t) * A_{t+1} stops at every episode end.
    """
    rewards = rewards.reshape(rollout.n_steps, rollout.n_envs).float()
    done = rollout.terminated | rollout.truncated
    not_term = 1.0 - (rollout.terminated if bootstrap_timeouts else done).float()
    not_done = 1.0 - done.float()
    deltas = rewards + gamma * not_term * rollout.next_values - rollout.values
    adv = torch.zeros_like(deltas)
    last = torch.zeros(rollout.n_envs)
    for t in reversed(range(rollout.n_steps)):
        last = deltas[t] + gamma * lam * not_done[t] * last
        adv[t] = last
    rollout.rewards = rewards
    rollout.advantages = adv
    rollout.returns = adv + rollout.values


class ReturnScaler:
    """PPO's reward scaling (as SB3's ``VecNormalize(norm_reward=True)``): rewards divided by
    the running standard deviation of the discounted return. A positive scale leaves the
    optimal policy unchanged; it keeps the critic's targets O(1) whatever the reward's scale."""

    def __init__(self, n_envs: int, gamma: float, eps: float = 1e-8):
        self.gamma, self.eps = gamma, eps
        self.returns = torch.zeros(n_envs, dtype=torch.float64)
        self.mean, self.var, self.count = 0.0, 1.0, 1e-4

    def __call__(self, rewards: torch.Tensor, dones: torch.Tensor) -> torch.Tensor:
        seen = []
        for t in range(rewards.shape[0]):
            self.returns = self.returns * self.gamma + rewards[t].double()
            seen.append(self.returns.clone())
            self.returns[dones[t]] = 0.0
        batch = torch.cat(seen)
        n, mean, var = batch.numel(), float(batch.mean()), float(batch.var(unbiased=False))
        total = self.count + n
        delta = mean - self.mean
        # Chan et al.'s parallel update of the running mean and variance
        self.var = (self.var * self.count + var * n + delta**2 * self.count * n / total) / total
        self.mean += delta * n / total
        self.count = total
        return rewards / math.sqrt(self.var + self.eps)

    def state(self) -> dict[str, Any]:
        """The running statistics. Not the per-env discounted returns: a resumed run starts every
        env on a fresh episode (pagar_bench.training), whose return starts at 0, as SB3's
        ``VecNormalize.set_venv`` resets them."""
        return {"mean": self.mean, "var": self.var, "count": self.count}

    def load_state(self, state: dict[str, Any]) -> None:
        # a checkpoint from before may hold "returns": those of episodes that are not resumed
        self.mean, self.var, self.count = float(state["mean"]), float(state["var"]), float(state["count"])
        self.returns = torch.zeros_like(self.returns)


def ppo_update(
    policy: ActorCriticPolicy,
    rollouts: Sequence[tuple[Rollout, bool]],
    config: PPOConfig,
    generator: torch.Generator | None = None,
    dual_clip: float | None = None,
    off_policy_entropy: bool = True,
    same_indices: bool = False,
) -> dict[str, float]:
    """Clipped PPO over ``rollouts``; each is ``(rollout, fit_value)``.

    For each rollout the ratio is pi(a|s) / b(a|s) with b the policy that collected it, so a
    rollout of another policy (PAGAR's antagonist) enters as the off-policy clipped term
    with ratio pi_P / pi_A. ``fit_value`` says whether this policy's critic regresses on
    that rollout's returns (only on its own samples). ``dual_clip`` bounds the surrogate
    of negative advantages on the samples of other policies (rollouts with
    ``fit_value=False``). ``off_policy_entropy=False`` leaves the entropy bonus out of those
    rollouts' terms, so the bonus is paid once, on the policy's own samples.
    ``same_indices=True`` draws one permutation for all rollouts (of one size), so each
    minibatch takes the same (step, env) positions of every rollout (the PAGAR authors'
    code); otherwise each rollout gets its own. ``config.clip_value_loss`` > 0 clips the
    value loss as PPO2 does; ``config.grad_clip`` says what happens to the gradient
    (:func:`clip_gradients`).
    """
    flats = []
    for rollout, fit_value in rollouts:
        adv = rollout.flat("advantages")
        if config.normalize_advantage:
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        flats.append((rollout.flat("obs"), rollout.flat("actions"), rollout.flat("log_probs"), adv,
                      rollout.flat("returns"), fit_value, rollout.flat("values")))
    size = flats[0][0].shape[0]
    n_mb = max(1, size // config.minibatch_size)
    totals = {"policy_loss": 0.0, "value_loss": 0.0, "entropy": 0.0, "approx_kl": 0.0, "clip_fraction": 0.0}
    count = 0
    for _ in range(config.epochs):
        if same_indices and len({f[0].shape[0] for f in flats}) == 1:
            perm = torch.randperm(size, generator=generator)
            perms = [perm for _ in flats]
        else:
            perms = [torch.randperm(f[0].shape[0], generator=generator) for f in flats]
        for m in range(n_mb):
            mbs = [perm[m * config.minibatch_size:(m + 1) * config.minibatch_size] for perm in perms]
            # every rollout's minibatch through the network in one pass, then split
            obs_mb = torch.cat([f[0][mb] for f, mb in zip(flats, mbs)]) if len(flats) > 1 else flats[0][0][mbs[0]]
            act_mb = torch.cat([f[1][mb] for f, mb in zip(flats, mbs)]) if len(flats) > 1 else flats[0][1][mbs[0]]
            values_all, logp_all, entropy_all, _ = evaluate_policy(policy, obs_mb, act_mb)
            loss = torch.zeros(())
            offset = 0
            stats = []
            for (_, _, old_logp, adv, ret, fit_value, old_values), mb in zip(flats, mbs):
                part = slice(offset, offset + mb.shape[0])
                offset += mb.shape[0]
                values, logp, entropy = values_all[part], logp_all[part], entropy_all[part]
                a = adv[mb]
                log_ratio = logp - old_logp[mb]
                ratio = log_ratio.exp()
                # L^CLIP = E[min(ratio * A, clip(ratio, 1 - eps, 1 + eps) * A)]
                surrogate = torch.min(ratio * a, ratio.clamp(1 - config.clip, 1 + config.clip) * a)
                if not fit_value and dual_clip:
                    # another policy's samples: ratios far from 1 are the rule, so bound the
                    # surrogate of negative advantages too (dual-clip PPO, Ye et al. 2020)
                    surrogate = torch.where(a < 0, torch.max(surrogate, dual_clip * a), surrogate)
                policy_loss = -surrogate.mean()
                entropy_mean = entropy.mean()
                loss = loss + policy_loss
                if fit_value or off_policy_entropy:
                    loss = loss - config.ent_coef * entropy_mean
                part_stats = [policy_loss, entropy_mean, ((ratio - 1) - log_ratio).mean(),
                              ((ratio - 1).abs() > config.clip).float().mean()]
                if fit_value:
                    if config.clip_value_loss > 0:  # PPO2: max of the plain and the clipped error
                        old = old_values[mb]
                        clipped = old + (values - old).clamp(-config.clip_value_loss, config.clip_value_loss)
                        value_loss = torch.max((values - ret[mb]).pow(2), (clipped - ret[mb]).pow(2)).mean()
                    else:
                        value_loss = (ret[mb] - values).pow(2).mean()
                    loss = loss + config.vf_coef * value_loss
                    part_stats.append(value_loss)
                stats.append(part_stats)
                count += 1
            policy.optimizer.zero_grad()
            loss.backward()
            clip_gradients(list(policy.parameters()), config.grad_clip, config.max_grad_norm)
            policy.optimizer.step()
            # one sync of the logged scalars per minibatch
            for part_stats in stats:
                values_ = torch.stack([x.detach() for x in part_stats]).tolist()
                for key, v in zip(("policy_loss", "entropy", "approx_kl", "clip_fraction", "value_loss"), values_):
                    totals[key] += v
    return {k: v / max(count, 1) for k, v in totals.items()}
