"""The small core every learner shares.

- :class:`ExpertBuffer`: the expert's transitions as tensors, sampled in batches.
- :class:`RolloutCollector`: steps a vectorised task env with an SB3 actor-critic and
  returns a :class:`Rollout` (observations, actions, log-probs, values, true next
  observations, termination and truncation kept apart). Rewards are *not* taken from the
  env: the learner scores the whole rollout with its current learned reward in one
  forward pass, then :func:`compute_gae` turns them into advantages.
- :func:`ppo_update`: the clipped PPO update over one or several rollouts, each with the
  policy that collected it as the behaviour policy; PAGAR's off-policy protagonist term on
  the antagonist's samples is the same clipped surrogate with ratio pi_P / pi_A.
- :class:`Learner`: the SB3-shaped base class (``learn``, ``reward``, ``policy``,
  ``save``/``load``) with frame accounting and checkpoint callbacks.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, ClassVar, Sequence

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from pagar_bench.demos import Demonstrations
from pagar_bench.errors import PagarBenchError
from pagar_bench.files import atomic_dir
from pagar_bench.networks import policy_kwargs_for
from pagar_bench.spaces import describe as describe_space
from pagar_bench.tasks import spec, train_seed
from pagar_bench.tasks.spec import TaskSpec


# ---------------------------------------------------------------------------------------
# configuration


@dataclass
class PPOConfig:
    """PPO settings; the defaults are the authors' MiniGrid runs (ALGORITHMS.md)."""

    n_envs: int = 16
    n_steps: int = 128
    epochs: int = 4
    minibatch_size: int = 256
    lr: float = 1e-3
    gamma: float = 0.99
    gae_lambda: float = 0.95
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    clip: float = 0.2
    max_grad_norm: float = 0.5
    normalize_advantage: bool = False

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


def config_from_dict(cls: type, values: dict[str, Any]) -> Any:
    """Build dataclass ``cls`` from ``values``, refusing unknown keys with a clear message."""
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise PagarBenchError(f"unknown {cls.__name__} option(s) {', '.join(unknown)}; known: {', '.join(sorted(names))}")
    return cls(**values)


# ---------------------------------------------------------------------------------------
# expert data


class ExpertBuffer:
    """The expert's transitions as tensors (obs, actions, next obs, terminated)."""

    def __init__(self, demos: Demonstrations, device: str | torch.device = "cpu"):
        tr = demos.transitions()
        self.observations = torch.as_tensor(tr.observations, device=device)
        self.actions = torch.as_tensor(tr.actions, device=device)
        self.next_observations = torch.as_tensor(tr.next_observations, device=device)
        self.terminated = torch.as_tensor(tr.terminated, device=device)
        self.size = len(tr)

    def sample(self, n: int, generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """``n`` transitions drawn uniformly with replacement."""
        idx = torch.randint(self.size, (n,), generator=generator)
        return {
            "obs": self.observations[idx],
            "actions": self.actions[idx],
            "next_obs": self.next_observations[idx],
            "terminated": self.terminated[idx],
        }

    def all(self) -> dict[str, torch.Tensor]:
        return {"obs": self.observations, "actions": self.actions, "next_obs": self.next_observations,
                "terminated": self.terminated}


# ---------------------------------------------------------------------------------------
# envs, policies, rollouts


def make_vec_env(task: TaskSpec, n_envs: int, seed: int, stream: int = 0) -> VecEnv:
    """``n_envs`` copies of the task's env, seeded from the training range.

    ``stream`` separates the episode streams of several policies of one run (PAGAR's
    protagonist and antagonist each get their own envs).
    """
    venv = DummyVecEnv([task.make for _ in range(n_envs)])
    venv.seed(train_seed(seed, stream * 1000))
    return venv


def make_actor_critic(venv: VecEnv, config: PPOConfig, seed: int) -> PPO:
    """An SB3 ``PPO`` model holding the paper's actor-critic for the env's spaces.

    The learners train ``model.policy`` with their own loops; the model object is what a
    user gets back (``predict``, ``save``), exactly as from SB3. Its weights are drawn
    from ``seed``; SB3's own ``seed=`` is not used because it would also re-seed the envs
    and overwrite their training-range episode seeds.
    """
    torch.manual_seed(seed)
    return PPO(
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
        policy_kwargs=policy_kwargs_for(venv.observation_space, "PPO"),
        device="cpu",
        verbose=0,
    )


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


@dataclass
class EpisodeStats:
    """Returns (the env's own reward) and success flags of the episodes finished in training."""

    returns: list[float] = field(default_factory=list)
    successes: list[bool] = field(default_factory=list)

    def drain(self) -> dict[str, float]:
        out = {}
        if self.returns:
            out = {"train/episode_return": float(np.mean(self.returns)),
                   "train/success_rate": float(np.mean(self.successes)), "train/episodes": len(self.returns)}
        self.returns.clear()
        self.successes.clear()
        return out


class RolloutCollector:
    """Steps ``venv`` with an actor-critic and records :class:`Rollout` s; counts frames."""

    def __init__(self, venv: VecEnv, policy: ActorCriticPolicy):
        self.venv = venv
        self.policy = policy
        self.obs = venv.reset()
        self.frames = 0
        self.stats = EpisodeStats()
        self._ep_return = np.zeros(venv.num_envs)

    @torch.no_grad()
    def collect(self, n_steps: int) -> Rollout:
        n = self.venv.num_envs
        obs_buf, act_buf, logp_buf, val_buf = [], [], [], []
        next_buf, term_buf, trunc_buf, rew_buf = [], [], [], []
        for _ in range(n_steps):
            obs_t = torch.as_tensor(self.obs)
            actions, values, log_probs = self.policy(obs_t)
            env_actions = actions.numpy()
            if isinstance(self.venv.action_space, spaces.Box):
                env_actions = np.clip(env_actions, self.venv.action_space.low, self.venv.action_space.high)
            new_obs, rewards, dones, infos = self.venv.step(env_actions)
            next_obs = new_obs.copy()
            terminated = np.zeros(n, dtype=bool)
            truncated = np.zeros(n, dtype=bool)
            self._ep_return += rewards
            for i in np.flatnonzero(dones):
                info = infos[i]
                next_obs[i] = info["terminal_observation"]
                truncated[i] = bool(info.get("TimeLimit.truncated", False))
                terminated[i] = not truncated[i]
                self.stats.returns.append(float(self._ep_return[i]))
                self.stats.successes.append(bool(info.get("is_success", False)))
                self._ep_return[i] = 0.0
            obs_buf.append(obs_t)
            act_buf.append(actions)
            logp_buf.append(log_probs)
            val_buf.append(values.flatten())
            next_buf.append(torch.as_tensor(next_obs))
            term_buf.append(torch.as_tensor(terminated))
            trunc_buf.append(torch.as_tensor(truncated))
            rew_buf.append(torch.as_tensor(rewards, dtype=torch.float32))
            self.obs = new_obs
        self.frames += n_steps * n
        next_obs_all = torch.stack(next_buf)
        next_values = self.policy.predict_values(next_obs_all.reshape(n_steps * n, *next_obs_all.shape[2:]))
        return Rollout(
            obs=torch.stack(obs_buf),
            actions=torch.stack(act_buf),
            log_probs=torch.stack(logp_buf),
            values=torch.stack(val_buf),
            next_obs=next_obs_all,
            next_values=next_values.reshape(n_steps, n),
            terminated=torch.stack(term_buf),
            truncated=torch.stack(trunc_buf),
            env_rewards=torch.stack(rew_buf),
        )


def compute_gae(rollout: Rollout, rewards: torch.Tensor, gamma: float, lam: float) -> None:
    """Generalised advantage estimation, in place.

    delta_t = r_t + gamma * (1 - terminated_t) * V(s'_t) - V(s_t), where s'_t is the true next
    state (a time-out bootstraps from the value of its final observation); the recursion
    A_t = delta_t + gamma * lam * (1 - done_t) * A_{t+1} stops at every episode end.
    """
    rewards = rewards.reshape(rollout.n_steps, rollout.n_envs).float()
    not_term = 1.0 - rollout.terminated.float()
    not_done = 1.0 - (rollout.terminated | rollout.truncated).float()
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
        return {"mean": self.mean, "var": self.var, "count": self.count, "returns": self.returns.tolist()}

    def load_state(self, state: dict[str, Any]) -> None:
        self.mean, self.var, self.count = float(state["mean"]), float(state["var"]), float(state["count"])
        self.returns = torch.tensor(state["returns"], dtype=torch.float64)


def ppo_update(
    policy: ActorCriticPolicy,
    rollouts: Sequence[tuple[Rollout, bool]],
    config: PPOConfig,
    generator: torch.Generator | None = None,
    dual_clip: float | None = None,
) -> dict[str, float]:
    """Clipped PPO over ``rollouts``; each is ``(rollout, fit_value)``.

    For each rollout the ratio is pi(a|s) / b(a|s) with b the policy that collected it, so a
    rollout of another policy (PAGAR's antagonist) enters as the off-policy clipped term
    with ratio pi_P / pi_A. ``fit_value`` says whether this policy's critic regresses on
    that rollout's returns (only on its own samples). ``dual_clip`` bounds the surrogate
    of negative advantages on the samples of other policies (rollouts with
    ``fit_value=False``).
    """
    flats = []
    for rollout, fit_value in rollouts:
        adv = rollout.flat("advantages")
        if config.normalize_advantage:
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        flats.append((rollout.flat("obs"), rollout.flat("actions"), rollout.flat("log_probs"), adv,
                      rollout.flat("returns"), fit_value))
    size = flats[0][0].shape[0]
    n_mb = max(1, size // config.minibatch_size)
    totals = {"policy_loss": 0.0, "value_loss": 0.0, "entropy": 0.0, "approx_kl": 0.0, "clip_fraction": 0.0}
    count = 0
    for _ in range(config.epochs):
        perms = [torch.randperm(f[0].shape[0], generator=generator) for f in flats]
        for m in range(n_mb):
            loss = torch.zeros(())
            for (obs, act, old_logp, adv, ret, fit_value), perm in zip(flats, perms):
                mb = perm[m * config.minibatch_size:(m + 1) * config.minibatch_size]
                if isinstance(policy.action_space, spaces.Discrete):
                    actions = act[mb].long().flatten()
                else:
                    actions = act[mb]
                values, logp, entropy = policy.evaluate_actions(obs[mb], actions)
                log_ratio = logp - old_logp[mb]
                ratio = log_ratio.exp()
                # L^CLIP = E[min(ratio * A, clip(ratio, 1 - eps, 1 + eps) * A)]
                surrogate = torch.min(ratio * adv[mb], ratio.clamp(1 - config.clip, 1 + config.clip) * adv[mb])
                if not fit_value and dual_clip:
                    # another policy's samples: ratios far from 1 are the rule, so bound the
                    # surrogate of negative advantages too (dual-clip PPO, Ye et al. 2020)
                    surrogate = torch.where(adv[mb] < 0, torch.max(surrogate, dual_clip * adv[mb]), surrogate)
                loss = loss - surrogate.mean() - config.ent_coef * entropy.mean()
                with torch.no_grad():
                    totals["policy_loss"] += -surrogate.mean().item()
                    totals["entropy"] += entropy.mean().item()
                    totals["approx_kl"] += ((ratio - 1) - log_ratio).mean().item()
                    totals["clip_fraction"] += ((ratio - 1).abs() > config.clip).float().mean().item()
                if fit_value:
                    value_loss = (ret[mb] - values.flatten()).pow(2).mean()
                    loss = loss + config.vf_coef * value_loss
                    totals["value_loss"] += value_loss.item()
                count += 1
            policy.optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(policy.parameters(), config.max_grad_norm)
            policy.optimizer.step()
    return {k: v / max(count, 1) for k, v in totals.items()}


# ---------------------------------------------------------------------------------------
# the learner interface


CheckpointFn = Callable[["Learner"], None]


class Learner:
    """Base class of every learner: SB3's shape (``learn``, ``policy``, ``save``, ``load``).

    Subclasses set ``algo`` and ``Config`` and implement :meth:`_setup` and
    :meth:`_iteration` (one iteration of the algorithm; frames are counted by the
    collectors and summed in :attr:`frames`).

    Args:
        task: a task id or spec.
        demos: expert demonstrations (a :class:`Demonstrations`, or an int: that many
            optimal episodes from :func:`pagar_bench.demos.load`; ``None``: none, the
            learner can act and score but not learn).
        seed: seeds torch, numpy, the envs' episode streams.
        config: the algorithm's config dataclass (defaults: the paper's settings).
        **overrides: fields of the config to change.
    """

    algo: ClassVar[str] = "base"
    Config: ClassVar[type]

    def __init__(self, task: str | TaskSpec, demos: Demonstrations | int = 10, seed: int = 0,
                 config: Any = None, **overrides: Any):
        from pagar_bench import demos as demos_module

        self.task = spec(task)
        if isinstance(demos, int):
            demos = demos_module.load(self.task, episodes=demos)
        if demos is not None and not isinstance(demos, Demonstrations):
            raise PagarBenchError(f"demos must be a Demonstrations set or an episode count, got {type(demos).__name__}")
        if demos is not None:
            env = self.task.make()
            try:
                demos.check_spaces(env)
            finally:
                env.close()
        self.demos = demos
        self.seed = int(seed)
        if config is None:
            config = self.default_config(self.task)
        if overrides:
            config = dataclasses.replace(config, **overrides)
        self.config = config
        torch.manual_seed(self.seed)
        np.random.seed(self.seed)
        self.generator = torch.Generator().manual_seed(self.seed)
        self.frames = 0
        self.protagonist_frames = 0
        self.iterations = 0
        self.metrics: dict[str, float] = {}
        self.warnings: dict[str, int] = {}
        self.logger = None
        self._setup()

    @classmethod
    def default_config(cls, task: TaskSpec) -> Any:
        return cls.Config()

    # -- to implement ------------------------------------------------------------------

    def _setup(self) -> None:
        raise NotImplementedError

    def _iteration(self) -> dict[str, float]:
        raise NotImplementedError

    @property
    def reward(self):
        """The learned reward, a :class:`pagar_bench.reward.LearnedReward`."""
        raise NotImplementedError

    @property
    def policy(self):
        """The trained policy as an SB3 model (``predict``, ``save``)."""
        raise NotImplementedError

    def _frame_counts(self) -> tuple[int, int]:
        """(all env frames, protagonist-only frames) so far."""
        raise NotImplementedError

    # -- shared ------------------------------------------------------------------------

    def learn(self, total_frames: int, *, checkpoint_every: int | None = None,
              on_checkpoint: CheckpointFn | None = None, progress: bool = False) -> "Learner":
        """Train until ``total_frames`` env frames (every interaction counted) are spent.

        ``on_checkpoint(self)`` runs every ``checkpoint_every`` frames (and at the end):
        the hook for held-out evaluation and logging.
        """
        if total_frames <= 0:
            raise PagarBenchError(f"total_frames must be positive, got {total_frames}")
        if self.demos is None:
            raise PagarBenchError("this learner has no demonstrations (loaded without them): "
                                  "pass demos= to load() to continue training")
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=total_frames, initial=min(self.frames, total_frames), unit="frame",
                       desc=f"{self.algo} {self.task.id}", dynamic_ncols=True)
        next_checkpoint = (self.frames // checkpoint_every + 1) * checkpoint_every if checkpoint_every else None
        while self.frames < total_frames:
            before = self.frames
            self.metrics = self._iteration()
            self.iterations += 1
            self.frames, self.protagonist_frames = self._frame_counts()
            if self.logger is not None:
                self.logger.log(self.metrics, self.frames)
            if bar is not None:
                bar.update(min(self.frames, total_frames) - min(before, total_frames))
                shown = {k.split("/")[-1]: f"{v:.3g}" for k, v in self.metrics.items()
                         if k in ("train/success_rate", "reward/irl_loss", "reward/multiplier")}
                bar.set_postfix(shown, refresh=False)
            while next_checkpoint is not None and self.frames >= next_checkpoint and self.frames < total_frames:
                if on_checkpoint is not None:
                    on_checkpoint(self)
                next_checkpoint += checkpoint_every
        if bar is not None:
            bar.close()
        if on_checkpoint is not None:
            on_checkpoint(self)
        return self

    def warn(self, key: str, count: int = 1) -> None:
        """Count a numerical fault that was clamped (reported in the run record)."""
        if count:
            self.warnings[key] = self.warnings.get(key, 0) + int(count)

    # -- persistence -------------------------------------------------------------------

    def _modules(self) -> dict[str, torch.nn.Module]:
        """The networks whose weights make up this learner (saved as one safetensors file)."""
        raise NotImplementedError

    def _extra_state(self) -> dict[str, Any]:
        """JSON-able scalars to save besides the weights (multipliers, duals)."""
        return {}

    def _load_extra_state(self, state: dict[str, Any]) -> None:
        pass

    def save(self, directory: str | os.PathLike) -> Path:
        """Write ``learner.json``, ``weights.safetensors`` and ``reward/`` into ``directory``
        (atomically: a half-written learner is never left behind). No pickle anywhere."""
        from safetensors.torch import save_file

        target = Path(directory)
        target.parent.mkdir(parents=True, exist_ok=True)
        with atomic_dir(target) as tmp:
            self.reward.save(tmp / "reward")
            # clone: SB3 shares the features extractor between actor and critic, safetensors
            # refuses aliased tensors
            tensors = {f"{name}.{k}": v.detach().cpu().clone().contiguous()
                       for name, module in self._modules().items() for k, v in module.state_dict().items()}
            save_file(tensors, str(tmp / "weights.safetensors"))
            meta = {
                "format": "pagar-bench-learner",
                "format_version": 1,
                "algo": self.algo,
                "task": self.task.id,
                "seed": self.seed,
                "config": dataclasses.asdict(self.config),
                "frames": self.frames,
                "protagonist_frames": self.protagonist_frames,
                "iterations": self.iterations,
                "state": self._extra_state(),
                "observation_space": describe_space(self.task_spaces()[0]),
                "action_space": describe_space(self.task_spaces()[1]),
            }
            (tmp / "learner.json").write_text(json.dumps(meta, indent=2, sort_keys=True))
        return target

    @classmethod
    def load(cls, directory: str | os.PathLike, demos: Demonstrations | int | None = None) -> "Learner":
        """Rebuild a saved learner. ``Learner.load`` picks the class from ``learner.json``;
        pass ``demos`` to continue training (without, it can act and score, not learn)."""
        from safetensors import SafetensorError
        from safetensors.torch import load_file

        from pagar_bench.algorithms import learner_class
        from pagar_bench.errors import CorruptFileError

        d = Path(directory)
        meta_path = d / "learner.json"
        if not meta_path.is_file():
            raise PagarBenchError(f"no learner at {d} (missing learner.json); save one with learner.save(dir)")
        try:
            meta = json.loads(meta_path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise CorruptFileError(f"{meta_path} is not valid JSON ({e})") from None
        if not isinstance(meta, dict) or meta.get("format") != "pagar-bench-learner":
            raise CorruptFileError(f"{meta_path} is not a pagar-bench learner record")
        klass = learner_class(meta.get("algo")) if cls is Learner else cls
        config = config_from_dict(klass.Config, meta.get("config", {}))
        learner = klass(meta["task"], demos, seed=int(meta.get("seed", 0)), config=config)
        try:
            tensors = load_file(str(d / "weights.safetensors"))
        except (OSError, SafetensorError) as e:
            raise CorruptFileError(f"{d / 'weights.safetensors'} cannot be read ({e})") from None
        for name, module in learner._modules().items():
            prefix = f"{name}."
            state = {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}
            try:
                module.load_state_dict(state, strict=True)
            except RuntimeError as e:
                raise CorruptFileError(f"{d}: weights of '{name}' do not fit the architecture ({str(e)[:200]})") from None
        from pagar_bench.reward import LearnedReward

        saved_reward = LearnedReward.load(d / "reward")
        try:
            learner.reward.load_state_dict(saved_reward.state_dict(), strict=True)
        except RuntimeError as e:
            raise CorruptFileError(f"{d / 'reward'} does not fit the learner's reward ({str(e)[:200]})") from None
        learner._load_extra_state(meta.get("state", {}))
        learner.frames = int(meta.get("frames", 0))
        learner.protagonist_frames = int(meta.get("protagonist_frames", 0))
        learner.iterations = int(meta.get("iterations", 0))
        return learner

    def task_spaces(self) -> tuple[gym.Space, gym.Space]:
        env = self.task.make()
        try:
            return env.observation_space, env.action_space
        finally:
            env.close()


def segment_ids(rollout: Rollout) -> torch.Tensor:
    """Flat ``(n_steps * n_envs,)`` ids of the episode segment each step belongs to.

    A segment is a maximal run of one env's steps within one episode (a rollout cuts
    episodes at its ends); trajectory-level estimators (f-IRL's covariance) use them.
    """
    done = (rollout.terminated | rollout.truncated).long()
    # steps after an episode end start a new segment
    starts = torch.cat([torch.zeros(1, rollout.n_envs, dtype=torch.long), done[:-1]], 0).cumsum(0)
    per_env = starts.max() + 1
    ids = starts + torch.arange(rollout.n_envs)[None, :] * per_env
    return ids.reshape(-1)
