"""The base of every learner: SB3's shape (``learn``, ``policy``, ``reward``, ``save``, ``load``).

A learner owns its config, demonstrations (as an :class:`ExpertBuffer`), RNG streams, frame
accounting (every env frame of every agent counted; the protagonist's apart) and numerical
fault counters. A method subclasses :class:`Learner` once and writes :meth:`Learner._build`
and :meth:`Learner._iteration`; saving and loading are :mod:`pagar_bench.algorithms.persistence`.
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path
from typing import Any, Callable, ClassVar, Sequence

import gymnasium as gym
import numpy as np
import torch

from pagar_bench.algorithms import persistence
from pagar_bench.algorithms.ppo import clip_gradients
from pagar_bench.demos import Demonstrations, load as load_demos
from pagar_bench.errors import DivergedError, PagarBenchError
from pagar_bench.tasks import spec
from pagar_bench.tasks.spec import TaskSpec
from pagar_bench.validation import check_config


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


def adam(params, lr: float, **kwargs: Any) -> torch.optim.Adam:
    """Adam with the fused kernel (one C++ pass over all parameters: ~4x faster than the
    default per-tensor loop on these small CPU networks; the same update rule)."""
    return torch.optim.Adam(params, lr=lr, fused=True, **kwargs)


def finite_step(optimizer: torch.optim.Optimizer, loss: torch.Tensor, key: str,
                warn: Callable[[str], None] | None = None, max_norm: float | None = None) -> bool:
    """``zero_grad``, ``backward``, ``step``, unless the loss or a gradient is NaN/inf (or the
    gradient so large its norm overflows float32, a step that would wreck the weights
    anyway): then the step is skipped (weights untouched) and ``warn`` is called with
    ``key`` and the fault (``{key}_nonfinite_loss``, ``{key}_nonfinite_grad``).
    ``max_norm``: the gradient's norm is clipped to it (after the check) before the step."""
    optimizer.zero_grad()
    if not math.isfinite(float(loss.detach())):
        if warn is not None:
            warn(f"{key}_nonfinite_loss")
        return False
    loss.backward()
    if max_norm is None:
        return checked_step(optimizer, key, warn)

    def clipped(opt: torch.optim.Optimizer) -> None:
        torch.nn.utils.clip_grad_norm_([p for group in opt.param_groups for p in group["params"]], max_norm,
                                       foreach=True)
        opt.step()

    return checked_step(optimizer, key, warn, step=clipped)


def checked_step(optimizer: torch.optim.Optimizer, key: str, warn: Callable[[str], None] | None = None,
                 step: Callable[[torch.optim.Optimizer], None] | None = None) -> bool:
    """``optimizer.step()`` (or ``step(optimizer)``) on the gradients in place, unless one is NaN/inf
    (or their norm overflows float32): then they are cleared, the weights left untouched and
    ``warn`` called with ``{key}_nonfinite_grad``. (:func:`finite_step` after its backward pass;
    SAC's update, which computes its gradients by hand, directly.)"""
    grads = [p.grad for group in optimizer.param_groups for p in group["params"] if p.grad is not None]
    # one fused norm and one sync, not one per tensor (IQ-Learn and SAC step every env step);
    # torch._foreach_norm directly: get_total_norm's grouping by device and dtype costs more
    # Python than the norms (about 0.3 ms a step on two busy cores)
    if grads and not math.isfinite(float(torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads))))):
        optimizer.zero_grad()
        if warn is not None:
            warn(f"{key}_nonfinite_grad")
        return False
    if step is None:
        optimizer.step()
    else:
        step(optimizer)
    return True


def adam_step(optimizer: torch.optim.Adam) -> None:
    """``optimizer.step()`` for a fused Adam from :func:`adam` without the Python around its kernel
    (about 0.3 ms a call on two busy cores; SAC steps every env step): the same kernel on the same
    state, so the same update bit for bit. Anything else, and a first step (Adam makes its state
    then), goes through ``optimizer.step()``."""
    groups = optimizer.param_groups
    if any(not g.get("fused") or g["amsgrad"] or g["maximize"] or g.get("decoupled_weight_decay")
           or isinstance(g["lr"], torch.Tensor) for g in groups):
        optimizer.step()
        return
    todo = []
    for group in groups:
        params = [p for p in group["params"] if p.grad is not None]
        states = [optimizer.state.get(p) for p in params]
        if not all(states):
            optimizer.step()
            return
        todo.append((group, params, states))
    for group, params, states in todo:
        steps = [s["step"] for s in states]
        torch._foreach_add_(steps, 1)
        beta1, beta2 = group["betas"]
        torch._fused_adam_(params, [p.grad for p in params], [s["exp_avg"] for s in states],
                           [s["exp_avg_sq"] for s in states], [], steps, amsgrad=False, lr=group["lr"], beta1=beta1,
                           beta2=beta2, weight_decay=group["weight_decay"], eps=group["eps"], maximize=False,
                           grad_scale=None, found_inf=None)


CheckpointFn = Callable[["Learner"], None]


class Learner:
    """Base class of every learner.

    A subclass sets ``algo`` and ``Config`` and writes :meth:`_build` (its networks, agents
    and optimisers), :meth:`_iteration` (one iteration of the method), the properties
    :attr:`reward`, :attr:`policy` and :attr:`agents`, and what is saved: :meth:`_modules`,
    :meth:`_optimizers` and, where it has more state, :meth:`_extra_state` /
    :meth:`_load_extra_state` (JSON scalars) and :meth:`_extra_tensors` /
    :meth:`_load_extra_tensors` (checkpoints only).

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

    def __init__(self, task: str | TaskSpec, demos: Demonstrations | int | None = 10, seed: int = 0,
                 config: Any = None, **overrides: Any):
        self.task = spec(task)
        if isinstance(demos, int):
            demos = load_demos(self.task, episodes=demos)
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
        check_config(config, f"{type(self).__name__} config")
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
        self.expert = ExpertBuffer(demos) if demos is not None else None
        self._build()

    @classmethod
    def default_config(cls, task: TaskSpec) -> Any:
        return cls.Config()

    # -- what a method writes -----------------------------------------------------------

    def _build(self) -> None:
        """Make the method's agents, networks and optimisers (in an order fixed by the seed)."""
        raise NotImplementedError

    def _iteration(self) -> dict[str, float]:
        """One iteration of the method; returns the metrics to log."""
        raise NotImplementedError

    @property
    def reward(self):
        """The learned reward, a :class:`pagar_bench.reward.LearnedReward`."""
        raise NotImplementedError

    @property
    def policy(self):
        """The trained policy as an SB3 model (``predict``, ``save``)."""
        raise NotImplementedError

    @property
    def agents(self) -> Sequence[Any]:
        """What steps the envs, protagonist first; each counts its env frames in ``.frames``."""
        raise NotImplementedError

    def _modules(self) -> dict[str, torch.nn.Module]:
        """The networks whose weights make up this learner (saved as one safetensors file)."""
        raise NotImplementedError

    def export_reward(self):
        """The reward a run saves (``reward/``, and the learner's own): :attr:`reward`, unless
        the method serves another one (an ensemble of its snapshots, ``reward_ensemble``)."""
        return self.reward

    def _load_reward(self, saved) -> None:
        """Take back the reward :meth:`export_reward` saved (``saved``, loaded as trained)."""
        self.reward.load_state_dict(saved.state_dict(), strict=True)

    def _optimizers(self) -> dict[str, torch.optim.Optimizer]:
        """Every optimiser of the learner, by name (their state is saved with the weights)."""
        return {}

    def _extra_state(self) -> dict[str, Any]:
        """JSON-able scalars to save besides the weights (multipliers, duals, return scalers)."""
        return {}

    def _load_extra_state(self, state: dict[str, Any]) -> None:
        pass

    def _extra_tensors(self) -> dict[str, torch.Tensor]:
        """Tensors only a resumable checkpoint needs (an online replay); see ``save(training_state=True)``."""
        return {}

    def _load_extra_tensors(self, tensors: dict[str, torch.Tensor]) -> None:
        pass

    # -- training ----------------------------------------------------------------------

    def learn(self, total_frames: int, *, checkpoint_every: int | None = None,
              on_checkpoint: CheckpointFn | None = None, on_iteration: CheckpointFn | None = None,
              progress: bool = False) -> "Learner":
        """Train until ``total_frames`` env frames (every interaction counted) are spent.

        ``on_checkpoint(self)`` runs every ``checkpoint_every`` frames (and at the end):
        the hook for held-out evaluation and logging. ``on_iteration(self)`` runs after
        every iteration, after any ``on_checkpoint``: the hook for resumable checkpoints.
        After every iteration the weights are checked (:meth:`check_finite`): NaN or inf
        in any of them stops training with a :class:`DivergedError`.
        """
        if total_frames <= 0:
            raise PagarBenchError(f"total_frames must be positive, got {total_frames}")
        if self.demos is None:
            raise PagarBenchError("this learner has no demonstrations (loaded without them): "
                                  "pass demos= to load() to continue training")
        self.check_finite("before training")
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=total_frames, initial=min(self.frames, total_frames), unit="frame",
                       desc=f"{self.algo} {self.task.id}", dynamic_ncols=True)
        next_checkpoint = (self.frames // checkpoint_every + 1) * checkpoint_every if checkpoint_every else None
        while self.frames < total_frames:
            before = self.frames
            try:
                self.metrics = self._iteration()
            except (ValueError, RuntimeError) as e:
                # NaN weights surface inside torch first (a Categorical over NaN logits): say so
                self.check_finite(f"during iteration {self.iterations + 1}", cause=e)
                raise
            self.iterations += 1
            self.frames, self.protagonist_frames = self._frame_counts()
            self._count_numerical_faults()
            self.check_finite(f"after iteration {self.iterations}")
            if self.logger is not None:
                self.logger.log(self.metrics, self.frames)
            if bar is not None:
                bar.update(min(self.frames, total_frames) - min(before, total_frames))
                shown = {k.split("/")[-1]: f"{v:.3g}" for k, v in self.metrics.items()
                         if k in ("train/success_rate", "reward/irl_loss", "reward/multiplier")}
                bar.set_postfix(shown, refresh=False)
            if next_checkpoint is not None and self.frames >= next_checkpoint and self.frames < total_frames:
                # once, even when the iteration crossed several checkpoints: no repeated curve points
                if on_checkpoint is not None:
                    on_checkpoint(self)
                next_checkpoint = (self.frames // checkpoint_every + 1) * checkpoint_every
            if on_iteration is not None:
                on_iteration(self)
        if bar is not None:
            bar.close()
        if on_checkpoint is not None:
            on_checkpoint(self)
        return self

    def _frame_counts(self) -> tuple[int, int]:
        """(all env frames, protagonist-only frames) so far, from the agents' counters."""
        frames = [agent.frames for agent in self.agents]
        return sum(frames), frames[0]

    def _restore_frame_counts(self, frames: int, protagonist_frames: int) -> None:
        """Set the counters a loaded learner continues from: training after load neither
        loses nor recounts frames."""
        agents = list(self.agents)
        if len(agents) > 2:
            raise PagarBenchError(f"{self.algo}: a saved learner records two frame counters, it has {len(agents)} agents")
        self.frames, self.protagonist_frames = frames, protagonist_frames
        agents[0].frames = protagonist_frames
        if len(agents) == 2:
            agents[1].frames = frames - protagonist_frames

    # -- numerical faults --------------------------------------------------------------

    def warn(self, key: str, count: int = 1) -> None:
        """Count a numerical fault that was clamped (reported in the run record)."""
        if count:
            self.warnings[key] = self.warnings.get(key, 0) + int(count)

    def _all_modules(self) -> dict[str, torch.nn.Module]:
        """:meth:`_modules` and the reward (unless it is one of them, as IQ-Learn's Q)."""
        modules = dict(self._modules())
        if all(m is not self.reward for m in modules.values()):
            modules["reward"] = self.reward
        return modules

    def check_finite(self, when: str = "now", cause: BaseException | None = None) -> None:
        """Raise :class:`DivergedError` if any weight of the learner (reward included) is NaN or inf.

        The clamps (rewards, advantages, skipped non-finite reward steps) keep a saturated
        discriminator from poisoning training; a network whose weights went non-finite
        anyway cannot recover, and continuing would only fill the record with garbage.
        """
        bad = [name for name, module in self._all_modules().items()
               if any(not bool(torch.isfinite(p).all()) for p in module.parameters())]
        if bad:
            raise DivergedError(
                f"{self.algo} on {self.task.id} (seed {self.seed}) diverged {when}, at {self.frames:,} frames: "
                f"NaN or inf in the weights of {', '.join(bad)}; lower the learning rates (--set lr=..., "
                "reward_lr=...) or try another seed") from cause

    def _count_numerical_faults(self) -> None:
        """Fold the faults the guards clamped during the last iteration into :attr:`warnings`."""
        reward = self.reward
        count = getattr(reward, "nonfinite", 0)
        if count:
            self.warn("reward_nonfinite", count)
            reward.nonfinite = 0
        # one key for all metrics: the run record keeps a bounded number of warning kinds
        self.warn("metrics_nonfinite", sum(isinstance(v, float) and not math.isfinite(v) for v in self.metrics.values()))

    def finite_step(self, optimizer: torch.optim.Optimizer, loss: torch.Tensor, key: str,
                    max_norm: float | None = None) -> bool:
        """:func:`finite_step` counting a skipped step in :attr:`warnings`."""
        return finite_step(optimizer, loss, key, self.warn, max_norm=max_norm)

    def clipped_step(self, optimizer: torch.optim.Optimizer, loss: torch.Tensor, key: str, clip: str,
                     max_norm: float) -> bool:
        """A gradient step with the gradient treated as ``clip`` says (a reward's ``reward_grad_clip``):
        ``"none"`` is :meth:`finite_step`; ``"norm"`` the same with the gradient's norm clipped to
        ``max_norm`` before the step; ``"nan_to_num"`` always steps, unclipped, each NaN entry of
        the gradient 0 and +-inf +-1 (the PAGAR authors' ``clip_grad_value``), the steps whose
        gradient was repaired counted under ``key``."""
        if clip in ("none", "norm"):
            return self.finite_step(optimizer, loss, key, max_norm=max_norm if clip == "norm" else None)
        params = [p for group in optimizer.param_groups for p in group["params"]]
        optimizer.zero_grad()
        loss.backward()
        if not all(bool(torch.isfinite(p.grad).all()) for p in params if p.grad is not None):
            self.warn(f"{key}_nonfinite_grad_replaced")
        clip_gradients(params, clip, max_norm)
        optimizer.step()
        return True

    # -- persistence -------------------------------------------------------------------

    def save(self, directory: str | os.PathLike, *, training_state: bool = False) -> Path:
        """Write ``learner.json``, ``weights.safetensors`` (weights and optimiser moments) and
        ``reward/`` into ``directory``, atomically (a half-written learner is never left
        behind). No pickle anywhere.

        ``training_state=True`` adds ``training_state.safetensors``: the RNG streams and any
        replay, so that a loaded learner continues training exactly (checkpoints).
        """
        return persistence.save_learner(self, directory, training_state=training_state)

    @classmethod
    def load(cls, directory: str | os.PathLike, demos: Demonstrations | int | None = None) -> "Learner":
        """Rebuild a saved learner. ``Learner.load`` picks the class from ``learner.json``;
        pass ``demos`` to continue training (without, it can act and score, not learn).

        Nothing is unpickled: a directory (or file) holding a pickle, ``torch.save`` output
        or an SB3 ``.zip`` is refused with :class:`UntrustedFileError`; a malformed
        ``learner.json`` (checked before anything is built), weights of the wrong shapes or
        holding NaN/inf, raise :class:`CorruptFileError`. A learner saved with
        ``training_state=True`` also gets its RNG streams (torch's and numpy's global ones
        included) and replay back.
        """
        return persistence.load_learner(directory, demos, expected=None if cls is Learner else cls)

    def task_spaces(self) -> tuple[gym.Space, gym.Space]:
        env = self.task.make()
        try:
            return env.observation_space, env.action_space
        finally:
            env.close()
