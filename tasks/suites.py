"""Benchmark suites: named grids of tasks with their budgets, for ``pagar-bench sweep --suite``.

A suite fixes what makes its runs comparable: the tasks and each one's budget in *total*
env frames (every policy's interactions counted; PAGAR's protagonist sees about half), the
evaluation schedule (curve checkpoints, held-out episodes per checkpoint and at the end)
and the learner settings every algorithm runs with. Algorithms, demonstration counts and
seeds are only defaults: a sweep may narrow or widen them and stay in the suite.

A run record does not name its suite: the publisher files a run under the first suite
that lists its task at exactly its frame budget (:func:`suites_of`) and whose settings it
was made with (:func:`pagar_bench.protocol.record_suite`: evaluation schedule and mode,
demonstration seed and quality, overrides, learner settings). A run made with ``--frames``
or any of those changed, or on a task outside every suite, goes to the ``custom`` board
instead of being compared with runs of another protocol.
"""

from __future__ import annotations

import types
from dataclasses import dataclass, field
from typing import Any, Mapping

from pagar_bench.errors import PagarBenchError
from pagar_bench.tasks.minigrid import MINIGRID_TASKS

CUSTOM = "custom"  # the board of runs that belong to no suite


@dataclass(frozen=True)
class Claim:
    """A published claim a suite's leaderboard checks: ``candidate`` does better than
    ``baseline`` in this setting, as ``source`` reports it (``statement``)."""

    candidate: str
    baseline: str
    statement: str
    tasks: tuple[str, ...]  # the tasks the claim is about: checked on these alone
    source: str = "Zhou & Li (NeurIPS 2024)"
    caveat: str = ""  # what a reader of this pair's verdicts should know, printed under the claim
    # tasks of the suite outside the claim, checked the same way, one row each, marked as not the
    # claim's (never in its row over all tasks; summed up apart): a suite's addition is shown, not hidden
    also_on: tuple[str, ...] = ()


@dataclass(frozen=True)
class Suite:
    """One benchmark suite.

    Attributes:
        name: what ``--suite`` takes.
        tasks: task id -> frame budget of one run (total env frames, all policies).
        algos: algorithms run by default.
        demos: demonstration counts run by default.
        seeds: run seeds by default.
        checkpoints: held-out evaluations along a run (the learning curve), besides frame 0.
        eval_episodes: held-out episodes per checkpoint.
        final_eval_episodes: held-out episodes of the final verdict.
        overrides: learner settings for every algorithm that has them (``--set``).
        eval_deterministic: greedy (True) or sampled (False) evaluation actions; None: the
            run's default for the task.
        claims: what the paper reports for this grid, checked on the leaderboard page.
        description: one line.
        protocol: the learner settings every run starts from (``protocols.PROTOCOLS``), before
            ``overrides``.
        train_curve: the runs record their training episodes' return at every iteration.
        paper_plot: task -> protagonist frames: the board gets the paper's own plot of the
            runs' ``train_curve``, cut there (:func:`pagar_bench.plots.plot_paper`).
    """

    name: str
    tasks: Mapping[str, int]
    algos: tuple[str, ...]
    demos: tuple[int, ...]
    seeds: tuple[int, ...]
    checkpoints: int = 10
    eval_episodes: int = 20
    final_eval_episodes: int = 100
    overrides: Mapping[str, Any] = field(default_factory=dict)
    eval_deterministic: bool | None = None
    demo_tasks: Mapping[str, str] = field(default_factory=dict)  # task -> the task its demonstrations come from
    claims: tuple[Claim, ...] = ()
    description: str = ""
    protocol: str = "ours"
    train_curve: bool = False
    paper_plot: Mapping[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # read-only views: a suite is shared by every sweep of the process
        for name in ("tasks", "overrides", "demo_tasks", "paper_plot"):
            object.__setattr__(self, name, types.MappingProxyType(dict(getattr(self, name))))

    def eval_every(self, frames: int) -> int:
        """Frames between curve checkpoints for a run of ``frames`` frames."""
        return max(frames // self.checkpoints, 1)


def _paper_budget(name: str) -> int:
    return MINIGRID_TASKS[name][2]


ALL_ALGOS = ("pagar-gail", "pagar-vail", "gail", "vail", "iq-learn", "f-irl")

IQ_LEARN_CAVEAT = (
    "On the IQ-Learn rows: the authors' MiniGrid IQ-Learn script as stored in their repository "
    "(minigrid/iq_learn/scripts/train.py of github.com/zwc662/PAGAR, both versions we could read) calls "
    "update_parameters(demos, exps) on a method declared update_parameters(self, exps, demos), so the term of "
    "IQ-Learn's objective meant to raise the implicit reward of the expert's samples raises that of the policy's own; "
    "whether the paper's IQ-Learn curves came from that code we cannot tell. Ours implements the IQ-Learn authors' "
    "objective (github.com/Div99/IQ-Learn; where it departs from their code, why, and the variants tried are in "
    "docs/algorithms/iq_learn.md) and learns DoorKey-5x5 (benchmarks/sanity.py), but it is weak on these "
    "tasks at these budgets too: a verdict here is about PAGAR against our IQ-Learn.")


def _paper_claims(where: str, tasks: tuple[str, ...], also_on: tuple[str, ...] = (), iq_learn: bool = True,
                  caveat: str = "") -> tuple[Claim, ...]:
    """The paper's MiniGrid claim, one pair at a time: PAGAR on GAIL's and on VAIL's loss
    reaches a higher return sooner than its base method and than IQ-Learn, the gap being
    widest with one demonstration (Zhou & Li 2024, Figure 2 and the transfer figure).
    ``iq_learn=False``: the pairs against IQ-Learn left out; ``caveat`` for the others."""
    pairs = (("pagar-gail", "gail"), ("pagar-vail", "vail")) + \
        ((("pagar-gail", "iq-learn"), ("pagar-vail", "iq-learn")) if iq_learn else ())
    return tuple(Claim(cand, base, f"PAGAR-GAIL and PAGAR-VAIL reach a higher return sooner than GAIL, VAIL and "
                                   f"IQ-Learn {where}", tasks,
                       caveat=IQ_LEARN_CAVEAT if base == "iq-learn" else caveat, also_on=also_on)
                 for cand, base in pairs)


#: the paper's Figure 2 as the authors' plot script cuts it, in updates of 2048 frames of one policy
#: (minigrid/plots/draw.py of github.com/zwc662/PAGAR): DoorKey-6x6 146, SimpleCrossingS9N1 500
AUTHORS_UPDATES = {"PAGAR/DoorKey-6x6-v0": 146, "PAGAR/SimpleCrossingS9N1-v0": 500}
AUTHORS_FRAMES_PER_UPDATE = 16 * 128

AUTHORS_CAVEAT = (
    "The authors' protocol: each learner runs with the settings that reproduce the PAGAR authors' MiniGrid code "
    "(pagar_bench/algorithms/protocols.py; each one documented in docs/algorithms/pagar.md and gail.md), "
    "their own slips included. Every run has PAGAR's protagonist's budget of the paper's plots in env frames of "
    "each policy, so a PAGAR run steps the env twice as often as a GAIL or VAIL one of the same budget's "
    "protagonist frames; the claim is read at equal env frames and at equal protagonist frames (the paper's "
    "axis), and the board's paper-style plot cuts every policy at the paper's update count.")

# A few hundred frames per run on learners shrunk to match: a sweep of it takes seconds a run.
TINY_LEARNER = {"n_envs": 2, "n_steps": 32, "minibatch_size": 32, "epochs": 1, "reward_steps": 1}

SUITES: dict[str, Suite] = {
    s.name: s
    for s in (
        Suite(
            name="minigrid",
            tasks={"PAGAR/DoorKey-6x6-v0": _paper_budget("DoorKey-6x6"),
                   "PAGAR/SimpleCrossingS9N1-v0": _paper_budget("SimpleCrossingS9N1")},
            # the doorkey6 suite's evaluation schedule, so its DoorKey-6x6 runs are cells of this grid too
            algos=ALL_ALGOS, demos=(1, 10), seeds=tuple(range(10)), checkpoints=12,
            eval_episodes=30, final_eval_episodes=100,
            claims=_paper_claims("on DoorKey-6x6 and SimpleCrossingS9N1 (Figure 2), most of all with 1 demonstration",
                                 ("PAGAR/DoorKey-6x6-v0", "PAGAR/SimpleCrossingS9N1-v0")),
            description="the paper's Figure 2 tasks (0.3M and 1M protagonist frames for PAGAR), 1 and 10 demos",
        ),
        Suite(
            name="minigrid-transfer",
            tasks={f"PAGAR/{name}-v0": _paper_budget(name) for name in ("SimpleCrossingS9N2", "SimpleCrossingS9N3",
                                                                          "FourRooms")},
            demo_tasks={f"PAGAR/{name}-v0": "PAGAR/SimpleCrossingS9N1-v0"
                        for name in ("SimpleCrossingS9N2", "SimpleCrossingS9N3", "FourRooms")},
            algos=ALL_ALGOS, demos=(10,), seeds=tuple(range(10)), checkpoints=12,
            eval_episodes=30, final_eval_episodes=100,
            claims=_paper_claims("on S9N2 and S9N3 learned from SimpleCrossingS9N1's demonstrations (the paper's "
                                 "transfer plots; FourRooms is our addition and not part of the claim)",
                                 ("PAGAR/SimpleCrossingS9N2-v0", "PAGAR/SimpleCrossingS9N3-v0"),
                                 also_on=("PAGAR/FourRooms-v0",)),
            description="transfer: each learner trains on S9N2, S9N3 or FourRooms from 10 demonstrations of "
                        "SimpleCrossingS9N1 and is judged on the task it trained on (1M, 2M and 2M protagonist frames "
                        "for PAGAR). S9N2 and S9N3 at their budgets "
                        "are the paper's transfer plots; FourRooms, which the authors' plot script "
                        "(minigrid/plots/draw.py of github.com/zwc662/PAGAR) does not draw, is our addition, at "
                        "S9N3's budget",
        ),
        Suite(
            name="minigrid-authors",
            # total env frames: PAGAR's two policies get the paper's update counts each (146 and 500
            # updates of 2048 frames), GAIL's and VAIL's one policy twice as many (see AUTHORS_CAVEAT)
            tasks={t: 2 * n * AUTHORS_FRAMES_PER_UPDATE for t, n in AUTHORS_UPDATES.items()},
            algos=("pagar-gail", "pagar-vail", "gail", "vail"), demos=(1, 10), seeds=tuple(range(10)),
            checkpoints=12, eval_episodes=30, final_eval_episodes=100,
            protocol="authors", train_curve=True,
            paper_plot={t: n * AUTHORS_FRAMES_PER_UPDATE for t, n in AUTHORS_UPDATES.items()},
            claims=_paper_claims("on DoorKey-6x6 and SimpleCrossingS9N1 (Figure 2), most of all with 1 demonstration",
                                 tuple(AUTHORS_UPDATES), iq_learn=False, caveat=AUTHORS_CAVEAT),
            description="the paper's Figure 2 under the authors' protocol (their MiniGrid code's settings): "
                        "DoorKey-6x6 for 146 and SimpleCrossingS9N1 for 500 updates of 2048 frames of each policy "
                        "(299,008 and 1,024,000 protagonist frames for PAGAR), 1 and 10 demos",
        ),
        Suite(
            name="minigrid-small",
            tasks={"PAGAR/DoorKey-6x6-v0": 300_000, "PAGAR/SimpleCrossingS9N1-v0": 300_000},
            algos=("pagar-gail", "gail"), demos=(10,), seeds=(0, 1, 2), checkpoints=10,
            eval_episodes=20, final_eval_episodes=100,
            description="two paper tasks at a few minutes a run: GAIL against PAGAR-GAIL, 3 seeds, 0.3M env frames "
                        "in all (GAIL's policy gets all of them: the paper's 0.3M protagonist frames on DoorKey-6x6, "
                        "under a third of its 1M on S9N1; PAGAR's protagonist gets 0.15M, half the paper's on "
                        "DoorKey-6x6): a quick look, not the paper's setting",
        ),
        Suite(
            name="quality-bar",
            tasks={"PAGAR/DoorKey-5x5-v0": 150_000, "PAGAR/InvertedPendulum-v0": 200_000},
            algos=ALL_ALGOS, demos=(10,), seeds=(0, 1, 2), checkpoints=12,
            # each task's default evaluation: sampled actions on DoorKey-5x5, the mean on InvertedPendulum
            eval_episodes=30, final_eval_episodes=100,
            description="every learner on an easy task of each family (benchmarks/sanity.py)",
        ),
        Suite(
            name="hopper",
            # sized from a probe on this machine (2 busy cores: GAIL/VAIL/PAGAR/f-IRL ~1k frames/s,
            # IQ-Learn, one SAC-style update per frame, ~190); measured at 300k frames with 2
            # workers: ~2.5 min a run for the first, ~20 for IQ-Learn, all 15 + 3 runs in 58 min
            tasks={"PAGAR/Hopper-v0": 300_000},
            algos=ALL_ALGOS, demos=(10,), seeds=(0, 1, 2), checkpoints=10,
            # a Hopper episode is up to 1000 steps: 10 episodes a checkpoint keep evaluation cheap
            eval_episodes=10, final_eval_episodes=100,
            description="every learner on Hopper with 10 demos of the shipped TQC expert (benchmarks/sanity.py)",
        ),
        Suite(
            name="doorkey6",
            tasks={"PAGAR/DoorKey-6x6-v0": 600_000},
            algos=("pagar-gail", "gail"), demos=(1, 10), seeds=(0, 1, 2), checkpoints=12,
            eval_episodes=30, final_eval_episodes=100,
            description="PAGAR-GAIL against GAIL on DoorKey-6x6, 1 and 10 demos (benchmarks/sanity.py)",
        ),
        Suite(
            name="smoke",
            tasks={"PAGAR/DoorKey-5x5-v0": 256},
            algos=("gail", "pagar-gail"), demos=(2,), seeds=(0, 1), checkpoints=2,
            eval_episodes=2, final_eval_episodes=4, overrides=TINY_LEARNER,
            description="seconds a run: checks that the sweep machinery works, measures nothing",
        ),
    )
}


def suite(name: str) -> Suite:
    """The suite called ``name``; a clear error naming the known ones otherwise."""
    if name not in SUITES:
        raise PagarBenchError(f"unknown suite {name!r}; choose one of {', '.join(SUITES)}")
    return SUITES[name]


def suites_of(task: str, frames: int, demo_task: str | None = None) -> list[str]:
    """The suites that list ``task`` with a budget of exactly ``frames`` and the same source
    of demonstrations (``demo_task``: another task's, for transfer), in ``SUITES`` order."""
    return [s.name for s in SUITES.values()
            if s.tasks.get(task) == frames and s.demo_tasks.get(task) == (demo_task if demo_task != task else None)]
