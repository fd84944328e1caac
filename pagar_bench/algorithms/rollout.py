"""Rollouts of an SB3 actor-critic in a vectorised task env, without SB3's per-step overhead.

A :class:`RolloutCollector` steps ``n_envs`` copies of a task with a policy and returns a
:class:`Rollout`: observations, actions, log-probs, values, the true next observations,
and termination and truncation kept apart. Rewards are *not* taken from the env: a
learner scores the whole rollout with its learned reward in one forward pass
(:func:`score`). The design and its measurements: ``docs/performance.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.distributions import CategoricalDistribution, DiagGaussianDistribution
from stable_baselines3.common.policies import ActorCriticPolicy, BasePolicy
from stable_baselines3.common.vec_env import VecEnv

from pagar_bench.tasks import train_seed
from pagar_bench.tasks.spec import TaskSpec
from pagar_bench.vec_env import TaskVecEnv, make_task_vec_env

if TYPE_CHECKING:
    from pagar_bench.reward import LearnedReward


def make_vec_env(task: TaskSpec, n_envs: int, seed: int, stream: int = 0) -> VecEnv:
    """``n_envs`` copies of the task's env, seeded from the training range.

    ``stream`` separates the episode streams of several policies of one run (PAGAR's
    protagonist and antagonist each get their own envs).
    """
    venv = make_task_vec_env([task.make for _ in range(n_envs)])
    venv.seed(train_seed(seed, stream * 1000))
    return venv


@dataclass
class Rollout:
    """``n_steps x n_envs`` steps of one policy. Rewards and advantages are filled in later."""

    obs: torch.Tensor
    actions: torch.Tensor
    log_probs: torch.Tensor
    values: torch.Tensor
    next_obs: torch.Tensor
    next_values: torch.Tensor
    terminated: torch.Tensor
    truncated: torch.Tensor
    env_rewards: torch.Tensor
    rewards: torch.Tensor | None = None
    advantages: torch.Tensor | None = None
    returns: torch.Tensor | None = None

    @property
    def n_steps(self) -> int:
        return self.obs.shape[0]

    @property
    def n_envs(self) -> int:
        return self.obs.shape[1]

    def flat(self, name: str) -> torch.Tensor:
        x = getattr(self, name)
        return x.reshape(self.n_steps * self.n_envs, *x.shape[2:])

    def transitions(self) -> dict[str, torch.Tensor]:
        """The rollout as a flat transition batch (``obs``, ``actions``, ``next_obs``, ``terminated``)."""
        return {"obs": self.flat("obs"), "actions": self.flat("actions"), "next_obs": self.flat("next_obs"),
                "terminated": self.flat("terminated")}

    def done(self) -> torch.Tensor:
        """``(n_steps, n_envs)``: where an episode ended, by termination or truncation."""
        return self.terminated | self.truncated


@torch.no_grad()
def score(reward: "LearnedReward", rollout: Rollout) -> torch.Tensor:
    """The learned reward of every step of ``rollout`` (flat), in one forward pass."""
    b = rollout.transitions()
    return reward(b["obs"], b["actions"], b["next_obs"], b["terminated"])


@dataclass
class EpisodeStats:
    """Returns (the env's own reward) and success flags of the episodes finished in training."""

    returns: list[float] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)
    successes: list[bool] = field(default_factory=list)
    drained: list[float] = field(default_factory=list)  # the returns the last drain() summed up

    def drain(self) -> dict[str, float]:
        self.drained = list(self.returns)
        out = {}
        if self.returns:
            out = {"train/episode_return": float(np.mean(self.returns)),
                   "train/success_rate": float(np.mean(self.successes)), "train/episodes": len(self.returns)}
            if self.lengths:
                out["train/episode_length"] = float(np.mean(self.lengths))
        self.returns.clear()
        self.lengths.clear()
        self.successes.clear()
        return out


class CollectingAgent:
    """The frame count and training episodes of an agent that steps its envs through
    ``self.collector`` (a :class:`RolloutCollector` or a ``replay.OnlineCollector``)."""

    collector: Any

    @property
    def frames(self) -> int:
        """Env frames this agent has stepped."""
        return self.collector.frames

    @frames.setter
    def frames(self, value: int) -> None:
        self.collector.frames = value

    @property
    def stats(self) -> EpisodeStats:
        """The training episodes finished since the last :meth:`EpisodeStats.drain`."""
        return self.collector.stats


# ---------------------------------------------------------------------------------------
# the policy's heads, without SB3's per-call distribution objects
#
# SB3's ``policy(obs)`` and ``evaluate_actions`` build a torch ``Distribution`` (with its
# argument checks) on every call; on MiniGrid batches of 16 that costs as much as the
# network. For the two distributions the learners use (Categorical for Discrete actions,
# a diagonal Gaussian with a learned state-independent log-std for Box actions) these
# functions compute the same quantities from the heads directly; any other policy
# (gSDE, squashed, multi-discrete) goes through SB3's own methods.


def _lean_kind(policy: ActorCriticPolicy) -> str | None:
    dist = policy.action_dist
    if type(dist) is CategoricalDistribution:
        return "categorical"
    if type(dist) is DiagGaussianDistribution and not policy.squash_output and not policy.use_sde:
        return "gaussian"
    return None


def _heads(policy: ActorCriticPolicy, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(action head output: logits or means, values ``(batch,)``) in one pass through the network."""
    features = policy.extract_features(obs)
    if policy.share_features_extractor:
        latent_pi, latent_vf = policy.mlp_extractor(features)
    else:
        pi_features, vf_features = features
        latent_pi = policy.mlp_extractor.forward_actor(pi_features)
        latent_vf = policy.mlp_extractor.forward_critic(vf_features)
    return policy.action_net(latent_pi), policy.value_net(latent_vf).flatten()


_LOG_SQRT_2PI = 0.5 * math.log(2 * math.pi)


def _gaussian_log_prob(mean: torch.Tensor, log_std: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    return (-0.5 * ((actions - mean) / log_std.exp()).pow(2) - log_std - _LOG_SQRT_2PI).sum(-1)


def mean_actions(policy: ActorCriticPolicy, obs: torch.Tensor) -> torch.Tensor:
    """The deterministic actions of a diagonal-Gaussian policy (its means), as SB3's
    ``get_distribution(obs).mode()`` computes them, without building the distribution."""
    features = BasePolicy.extract_features(policy, obs, policy.pi_features_extractor)
    return policy.action_net(policy.mlp_extractor.forward_actor(features))


def greedy_gaussian_actor(model: Any) -> Callable[[np.ndarray], np.ndarray] | None:
    """``obs batch -> actions`` giving the same actions as ``model.predict(obs, deterministic=True)``
    for an SB3 actor-critic with an unsquashed diagonal-Gaussian policy (PPO, A2C on Box
    actions), at a fraction of its cost (no distribution object, no per-call mode switch);
    ``None`` for any other model."""
    policy = getattr(model, "policy", None)
    if not isinstance(policy, ActorCriticPolicy) or _lean_kind(policy) != "gaussian":
        return None
    space, shape = policy.action_space, policy.observation_space.shape
    policy.set_training_mode(False)  # what predict() does on every call

    @torch.no_grad()
    def act(obs: np.ndarray) -> np.ndarray:
        actions = mean_actions(policy, torch.as_tensor(np.asarray(obs).reshape((-1, *shape))))
        return np.clip(actions.numpy().reshape((-1, *space.shape)), space.low, space.high)

    return act


def sample_actions(policy: ActorCriticPolicy, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(actions, values, log_probs)`` of a batch, as SB3's ``policy(obs)`` returns them."""
    kind = _lean_kind(policy)
    if kind is None:
        actions, values, log_probs = policy(obs)
        return actions, values.flatten(), log_probs
    out, values = _heads(policy, obs)
    if kind == "categorical":
        log_p = torch.log_softmax(out, -1)
        actions = torch.multinomial(log_p.exp(), 1)
        return actions.squeeze(1), values, log_p.gather(1, actions).squeeze(1)
    actions = out + policy.log_std.exp() * torch.randn_like(out)
    return actions, values, _gaussian_log_prob(out, policy.log_std, actions)


def evaluate_policy(policy: ActorCriticPolicy, obs: torch.Tensor, actions: torch.Tensor):
    """``(values, log_probs, entropy, dist)`` of ``actions`` in ``obs``, one forward pass.

    ``dist`` is what PAGAR's policy distance compares: the action probabilities for
    Discrete actions, the Gaussian means for Box actions. ``actions``: as the rollout
    stores them (``(batch,)`` or ``(batch, 1)`` ints for Discrete).
    """
    kind = _lean_kind(policy)
    if kind is None:
        discrete = isinstance(policy.action_space, spaces.Discrete)
        if discrete:
            actions = actions.long().flatten()
        values, log_probs, entropy = policy.evaluate_actions(obs, actions)
        d = policy.get_distribution(obs).distribution
        return values.flatten(), log_probs, entropy, d.probs if discrete else d.mean
    out, values = _heads(policy, obs)
    if kind == "categorical":
        log_p = torch.log_softmax(out, -1)
        p = log_p.exp()
        log_probs = log_p.gather(1, actions.long().reshape(-1, 1)).squeeze(1)
        return values, log_probs, -(p * log_p).sum(-1), p
    log_std = policy.log_std
    entropy = (0.5 + _LOG_SQRT_2PI + log_std).sum().expand(out.shape[0])
    return values, _gaussian_log_prob(out, log_std, actions), entropy, out


class RolloutCollector:
    """Steps ``venv`` with an actor-critic and records :class:`Rollout` s; counts frames.

    V(s'_t) comes from the values already computed for the next step (the policy does
    not change during a rollout); only the final observations of finished episodes and
    the observation after the last step need a forward pass of their own.
    """

    def __init__(self, venv: VecEnv, policy: ActorCriticPolicy):
        self.venv = venv
        self.policy = policy
        self.obs = venv.reset()
        self.frames = 0
        self.stats = EpisodeStats()
        self._ep_return = np.zeros(venv.num_envs)
        self._ep_length = np.zeros(venv.num_envs, dtype=np.int64)
        self._box = isinstance(venv.action_space, spaces.Box)

    @torch.no_grad()
    def collect(self, n_steps: int) -> Rollout:
        n, venv = self.venv.num_envs, self.venv
        fast = isinstance(venv, TaskVecEnv)
        obs_buf = torch.empty((n_steps + 1, n, *self.obs.shape[1:]), dtype=torch.as_tensor(self.obs[:1]).dtype)
        next_np = np.empty((n_steps, *self.obs.shape), dtype=self.obs.dtype)
        act_buf, logp_buf, val_buf = [], [], []
        term_np = np.zeros((n_steps, n), dtype=bool)
        trunc_np = np.zeros((n_steps, n), dtype=bool)
        rew_np = np.zeros((n_steps, n), dtype=np.float32)
        finals: list[tuple[int, int]] = []
        obs_buf[0] = torch.as_tensor(self.obs)
        for t in range(n_steps):
            actions, values, log_probs = sample_actions(self.policy, obs_buf[t])
            env_actions = actions.numpy()
            if self._box:
                env_actions = np.clip(env_actions, venv.action_space.low, venv.action_space.high)
            new_obs, rewards, dones, infos = venv.step(env_actions)
            next_np[t] = new_obs
            rew_np[t] = rewards
            if fast:
                term_np[t], trunc_np[t] = venv.last_terminated, venv.last_truncated
            self._ep_return += rewards
            self._ep_length += 1
            for i in np.flatnonzero(dones):
                info = infos[i]
                next_np[t, i] = info["terminal_observation"]
                if not fast:
                    trunc_np[t, i] = bool(info.get("TimeLimit.truncated", False))
                    term_np[t, i] = not trunc_np[t, i]
                finals.append((t, i))
                self.stats.returns.append(float(self._ep_return[i]))
                self.stats.lengths.append(int(self._ep_length[i]))
                self.stats.successes.append(bool(info.get("is_success", False)))
                self._ep_return[i] = 0.0
                self._ep_length[i] = 0
            obs_buf[t + 1] = torch.as_tensor(new_obs)
            act_buf.append(actions)
            logp_buf.append(log_probs)
            val_buf.append(values)
            self.obs = new_obs
        self.frames += n_steps * n
        values_all = torch.stack(val_buf)
        next_obs = torch.as_tensor(next_np)
        # V(s'_t) = V(s_{t+1}) except where an episode ended (s' is its final observation)
        # and after the last step: those in one batch
        last = [(n_steps - 1, i) for i in range(n)]
        todo = sorted(set(finals) | set(last))
        rows = torch.tensor([t for t, _ in todo], dtype=torch.long)
        cols = torch.tensor([i for _, i in todo], dtype=torch.long)
        next_values = torch.empty_like(values_all)
        next_values[:-1] = values_all[1:]
        _, extra_values = _heads(self.policy, next_obs[rows, cols]) if _lean_kind(self.policy) else \
            (None, self.policy.predict_values(next_obs[rows, cols]).flatten())
        next_values[rows, cols] = extra_values
        return Rollout(
            obs=obs_buf[:-1],
            actions=torch.stack(act_buf),
            log_probs=torch.stack(logp_buf),
            values=values_all,
            next_obs=next_obs,
            next_values=next_values,
            terminated=torch.as_tensor(term_np),
            truncated=torch.as_tensor(trunc_np),
            env_rewards=torch.as_tensor(rew_np),
        )
