"""What an adversarial learner keeps of its past, for a reward that trains a fresh agent.

- :class:`RolloutReplay` (``disc_replay``): the transitions of the last few rollouts; the
  agent half of the discriminator's batches draws from them and the current rollout
  together (IRL++'s policy buffer, Sapora et al., ICML 2024, "EvIL"), so that D is not fit
  to the last policy alone.
- :class:`RewardSnapshots` (``reward_ensemble``): copies of the reward taken every few
  iterations; the saved reward is the mean of the last K
  (:class:`pagar_bench.reward.EnsembleReward`).

:class:`AdversarialMemory` holds both for a learner (GAIL, VAIL, AIRL, PAGAR) and answers
what the learner saves and loads of them.

Both are off by default; their settings, sources and measurements: ``docs/algorithms/gail.md``
("Remedies for transfer").
"""

from __future__ import annotations

from collections import deque
from typing import Any

import torch

from pagar_bench.errors import CorruptFileError
from pagar_bench.reward import EnsembleReward, LearnedReward

#: the transition fields a replay keeps
REPLAY_KEYS = ("obs", "actions", "next_obs", "terminated")


class RolloutReplay:
    """The flat transitions of the last ``size`` rollouts, oldest first."""

    def __init__(self, size: int):
        self.size = size
        self.batches: deque[dict[str, torch.Tensor]] = deque(maxlen=size)

    def push(self, batch: dict[str, torch.Tensor]) -> None:
        """Keep ``batch`` (a rollout's transitions); the oldest goes once ``size`` are kept."""
        self.batches.append({k: batch[k] for k in REPLAY_KEYS})

    def union(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """``batch`` followed by every rollout kept, one transition batch."""
        return {k: torch.cat([batch[k], *(b[k] for b in self.batches)]) for k in REPLAY_KEYS}

    def tensors(self) -> dict[str, torch.Tensor]:
        """The rollouts kept, for a checkpoint (``disc_replay.<i>.<field>``, oldest first)."""
        return {f"disc_replay.{i}.{k}": v.contiguous() for i, b in enumerate(self.batches) for k, v in b.items()}

    def load_tensors(self, tensors: dict[str, torch.Tensor]) -> None:
        """The rollouts of a checkpoint (:meth:`tensors`); other keys are left alone."""
        mine = {k: v for k, v in tensors.items() if k.startswith("disc_replay.")}
        count = len(mine) // len(REPLAY_KEYS)
        expected = {f"disc_replay.{i}.{k}" for i in range(count) for k in REPLAY_KEYS}
        if set(mine) != expected or count > self.size:
            raise ValueError(f"the checkpoint's disc_replay tensors are not {self.size} rollouts at most "
                             f"of {', '.join(REPLAY_KEYS)}")
        self.batches.clear()
        for i in range(count):
            self.batches.append({k: mine[f"disc_replay.{i}.{k}"] for k in REPLAY_KEYS})


class RewardSnapshots:
    """Snapshots of ``reward`` at the end of every ``every``-th iteration, the last ``members`` kept.

    :meth:`ensemble` is the reward a run saves: the mean of the snapshots kept, or the reward
    as it is while none has been taken.
    """

    def __init__(self, reward: LearnedReward, members: int, every: int = 1):
        self.reward = reward
        self.members = members
        self.every = every
        self.states: deque[dict[str, torch.Tensor]] = deque(maxlen=members)

    def after_iteration(self, iteration: int) -> None:
        """Take a snapshot if iteration number ``iteration`` (from 1) ends a period."""
        if iteration % self.every == 0:
            self.states.append({k: v.detach().clone() for k, v in self.reward.state_dict().items()})

    def ensemble(self) -> EnsembleReward:
        """The mean of the snapshots kept (of the reward now while there are none)."""
        states = list(self.states) or [self.reward.state_dict()]
        return EnsembleReward.of_states(self.reward, states)

    def restore(self, saved: LearnedReward) -> None:
        """The snapshots of a saved :meth:`ensemble`: its members (:meth:`keep` then says how
        many of them were snapshots)."""
        if not isinstance(saved, EnsembleReward) or saved.base_kind != self.reward.kind:
            raise CorruptFileError(f"the learner's saved reward is not an ensemble of {self.reward.kind!r} "
                                   f"rewards (reward_ensemble={self.members}); it is a {saved.kind!r} one")
        states = [{k: v.detach().clone() for k, v in m.state_dict().items()} for m in saved.members]
        if len(states) > self.members:
            raise CorruptFileError(f"the learner's saved reward holds {len(states)} snapshots; "
                                   f"reward_ensemble={self.members} keeps at most that many")
        expected = self.reward.state_dict()
        for state in states:
            if set(state) != set(expected) or any(state[k].shape != expected[k].shape for k in state):
                raise CorruptFileError("the learner's saved ensemble does not fit its reward's architecture")
        self.states = deque(states, maxlen=self.members)

    def keep(self, count: int) -> None:
        """Keep the last ``count`` snapshots: 0 when the saved ensemble was the reward itself
        (saved before the first snapshot)."""
        if not (isinstance(count, int) and 0 <= count <= len(self.states)) or (count == 0 and len(self.states) > 1):
            raise ValueError(f"reward_snapshots {count!r} does not fit the {len(self.states)} saved")
        self.states = deque(list(self.states)[len(self.states) - count:], maxlen=self.members)


class AdversarialMemory:
    """A learner's :class:`RolloutReplay` (``disc_replay`` > 0) and :class:`RewardSnapshots` of its
    trained ``reward`` (``reward_ensemble`` > 1), each None when off; with both off every method
    does what the learner did without them."""

    def __init__(self, config: Any, reward: LearnedReward):
        self.reward = reward
        self.replay = RolloutReplay(config.disc_replay) if config.disc_replay else None
        self.snapshots = RewardSnapshots(reward, config.reward_ensemble, config.reward_ensemble_every) \
            if config.reward_ensemble > 1 else None

    def after_iteration(self, iteration: int) -> None:
        """At the end of iteration number ``iteration`` (from 1): a snapshot where one is due."""
        if self.snapshots is not None:
            self.snapshots.after_iteration(iteration)

    def modules(self) -> dict[str, torch.nn.Module]:
        """What the learner saves among its weights besides: the trained reward, where the saved
        reward is the ensemble."""
        return {"irl_reward": self.reward} if self.snapshots is not None else {}

    def export(self) -> LearnedReward:
        """The reward a run saves: the ensemble of the snapshots, or the trained reward."""
        return self.snapshots.ensemble() if self.snapshots is not None else self.reward

    def load_reward(self, saved: LearnedReward) -> None:
        """Take back what :meth:`export` saved."""
        if self.snapshots is None:
            self.reward.load_state_dict(saved.state_dict(), strict=True)
        else:
            self.snapshots.restore(saved)

    def state(self) -> dict[str, Any]:
        return {"reward_snapshots": len(self.snapshots.states)} if self.snapshots is not None else {}

    def load_state(self, state: dict[str, Any]) -> None:
        if self.snapshots is not None and "reward_snapshots" in state:
            self.snapshots.keep(state["reward_snapshots"])

    def tensors(self) -> dict[str, torch.Tensor]:
        return self.replay.tensors() if self.replay is not None else {}

    def load_tensors(self, tensors: dict[str, torch.Tensor]) -> None:
        if self.replay is not None:
            self.replay.load_tensors(tensors)
