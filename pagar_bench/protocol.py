"""A suite's protocol: the cells a sweep of it runs, and which suite a run record follows.

A *cell* is one (task, algorithm, demonstrations, seed) run with every setting fixed: the
budget in total env frames, the evaluation schedule, the demonstrations' source and
quality, the learner's overrides (:func:`grid` builds them from a :class:`SweepConfig`, a
suite's defaults filled in). The same cells decide where a finished record is ranked
(:func:`record_suite`): on the board of the first suite whose cell it was made with, and
on ``custom`` otherwise, with the settings that differ said in words
(:func:`record_placement`). :mod:`pagar_bench.sweep` runs the cells;
:mod:`pagar_bench.leaderboard` and :mod:`pagar_bench.store` ask this module where a
record belongs. It reads the suites (:mod:`pagar_bench.tasks.suites`), the task registry, the
learners' default configs and the run's config (:class:`pagar_bench.training.RunConfig`),
none of which reads a sweep's, the statistics' or a leaderboard's code. :class:`SweepConfig`
also carries how a sweep runs (backend, workers, retries, where to publish): it is the
``sweep`` command's flags, one to one, and :func:`grid` refuses a bad one before anything
runs.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import re
from dataclasses import dataclass, field
from typing import Any, Sequence

from pagar_bench.algorithms import ALGORITHMS, learner_class
from pagar_bench.algorithms.protocols import protocol_overrides
from pagar_bench.errors import PagarBenchError
from pagar_bench.records import cell_name
from pagar_bench.tasks import spec
from pagar_bench.tasks.seeds import MAX_RUN_SEED
from pagar_bench.tasks.suites import CUSTOM, SUITES, suites_of, suite as get_suite

BACKENDS = ("local", "ray")


@dataclass(frozen=True)
class Cell:
    """One grid cell: its file name and the run that fills it."""

    name: str
    run: Any  # pagar_bench.training.RunConfig


@dataclass
class SweepConfig:
    """What a sweep runs and where (the ``sweep`` command's flags, one to one).

    Without ``suite``, ``tasks`` and ``algos`` are required and every other setting has
    the run defaults (``frames``: the task's default budget). With ``suite``, unset fields
    take the suite's values; set ones override them (then a run whose budget, evaluation or
    learner settings differ from the suite's is published on the ``custom`` board, not the
    suite's: :func:`record_suite`).
    """

    results: str
    suite: str | None = None
    tasks: Sequence[str] | None = None
    algos: Sequence[str] | None = None
    demos: Sequence[int] | None = None
    seeds: Sequence[int] | None = None
    frames: int | None = None
    checkpoints: int | None = None
    eval_episodes: int | None = None
    final_eval_episodes: int | None = None
    eval_deterministic: bool | None = None
    demo_quality: str = "optimal"
    demo_task: str | None = None  # transfer: every task learns from this task's demonstrations
    protocol: str | None = None  # the learners' settings before the overrides (protocols.PROTOCOLS; None: the suite's)
    overrides: dict[str, Any] = field(default_factory=dict)
    backend: str = "local"
    workers: int | None = None
    ray_address: str | None = None
    artifacts: bool = True
    retries: int = 1
    publish_to: str | None = None  # a leaderboards folder to publish into after each finished run
    transfer: bool = False  # each run's record also carries the transfer metric (pagar_bench.transfer.measure)


# ---------------------------------------------------------------------------------- the grid

def parse_int_list(text: str, what: str = "value") -> list[int]:
    """``"0-9"``, ``"1,10"`` or ``"0,3,5-7"`` as a sorted list of distinct non-negative ints."""
    out: set[int] = set()
    for part in text.split(","):
        match = re.fullmatch(r"\s*(\d{1,6})\s*(?:-\s*(\d{1,6})\s*)?", part)
        if not match or (match[2] is not None and int(match[2]) < int(match[1])):
            raise PagarBenchError(f"bad {what} list {text!r}: use numbers and ranges, e.g. 0-9 or 1,10")
        out.update(range(int(match[1]), int(match[2] or match[1]) + 1))
    return sorted(out)


def _learner_fields(algo: str) -> set[str]:
    return {f.name for f in dataclasses.fields(learner_class(algo).Config)}


def grid(config: SweepConfig) -> list[Cell]:
    """Every cell of the sweep, seeds outermost; bad names and settings raise here, before anything runs."""
    from pagar_bench.training import RunConfig  # training imports torch; a sweep's driver need not

    s = get_suite(config.suite) if config.suite else None
    tasks = [spec(t).id for t in (config.tasks or (list(s.tasks) if s else []))]
    algos = list(config.algos or (s.algos if s else []))
    if not tasks or not algos:
        raise PagarBenchError("a sweep needs tasks and algorithms: name a --suite, or give --tasks and --algos")
    demos = list(config.demos or (s.demos if s else [RunConfig.demos]))
    seeds = list(config.seeds or (s.seeds if s else [RunConfig.seed]))
    if any(n < 1 for n in demos):
        raise PagarBenchError(f"demonstration counts must be at least 1, got {demos}")
    if any(not 0 <= k <= MAX_RUN_SEED for k in seeds):
        raise PagarBenchError(f"seeds must be in [0, {MAX_RUN_SEED}] (the seed scheme's range), got {seeds}")
    if config.backend not in BACKENDS:
        raise PagarBenchError(f"unknown backend {config.backend!r}; choose one of {', '.join(BACKENDS)}")
    fields = {a: _learner_fields(a) for a in algos}
    overrides = {**(s.overrides if s else {}), **config.overrides}
    unknown = sorted(k for k in config.overrides if not any(k in f for f in fields.values()))
    if unknown:
        raise PagarBenchError(f"no algorithm of this sweep has the option(s) {', '.join(unknown)}")
    checkpoints = config.checkpoints or (s.checkpoints if s else 10)
    eval_episodes = config.eval_episodes or (s.eval_episodes if s else RunConfig.eval_episodes)
    final_episodes = config.final_eval_episodes or (s.final_eval_episodes if s else RunConfig.final_eval_episodes)
    deterministic = config.eval_deterministic if config.eval_deterministic is not None else \
        (s.eval_deterministic if s else None)
    evaluation = {} if deterministic is None else {"eval_deterministic": deterministic}  # None: the run's default
    protocol = config.protocol or (s.protocol if s else "ours")
    train_curve = bool(s and s.train_curve)
    if min(checkpoints, eval_episodes, final_episodes) < 1:
        raise PagarBenchError("checkpoints and evaluation episodes must be positive")
    cells = []
    for seed in seeds:
        for n in demos:
            for task in tasks:
                frames = config.frames or (s.tasks.get(task) if s else None) or spec(task).budgets.get("frames")
                if not frames or frames <= 0:
                    raise PagarBenchError(f"{task} has no default budget: pass --frames")
                demo_task = spec(config.demo_task).id if config.demo_task else (s.demo_tasks.get(task) if s else None)
                if demo_task == task:
                    demo_task = None
                for algo in algos:
                    run = RunConfig(algo=algo, task=task, demos=n, demo_quality=config.demo_quality, frames=frames,
                                    demo_task=demo_task,
                                    seed=seed, eval_every=max(frames // checkpoints, 1), eval_episodes=eval_episodes,
                                    final_eval_episodes=final_episodes, **evaluation, protocol=protocol,
                                    train_curve=train_curve,
                                    overrides={k: v for k, v in overrides.items() if k in fields[algo]})
                    protocol_overrides(protocol, algo, task)  # an unknown protocol, or one without this algorithm or task
                    cells.append(Cell(cell_name(task, algo, n, seed, quality=config.demo_quality, demo_task=demo_task),
                                      run))
    return cells


# ------------------------------------------------------- the settings a record was made with

# run fields that change how a run is kept or what more it records, not what it measures
NOT_SETTINGS = frozenset({"checkpoint_every", "train_curve"})


def settings_diff(recorded: dict[str, Any], wanted: Any) -> dict[str, tuple[Any, Any]]:
    """The run settings on which a recorded run differs from ``wanted`` (a RunConfig).

    A field missing from an older record counts as its default (RunConfig grew since).
    """
    defaults = dataclasses.asdict(type(wanted)(algo=wanted.algo, task=wanted.task))
    want = json.loads(json.dumps(dataclasses.asdict(wanted)))
    diff = {}
    for key, value in want.items():
        if key in NOT_SETTINGS:
            continue
        have = recorded.get(key, defaults.get(key))
        if key in ("task", "demo_task") and isinstance(have, str):
            have = spec(have).id
        if key == "demo_task" and have == want["task"]:  # its own demonstrations, said out loud
            have = None
        if have != value:
            diff[key] = (have, value)
    return diff


def learner_diff(recorded: dict[str, Any], wanted: Any) -> dict[str, tuple[Any, Any]]:
    """The learner settings on which a recorded run differs from what ``wanted`` (a
    RunConfig) would train with now: the learner's defaults for the task with the run's
    protocol's settings and overrides. A default changed since the record was made (a tuned hyperparameter) makes
    the record another experiment, not a finished cell. A field the record does not have
    (the config grew since) is compared with the value the config class says runs had
    before it existed (its ``ADDED_FIELDS``), and not compared when it does not say (nor
    when the record has no learner config at all)."""
    from pagar_bench.training import learner_overrides

    config = learner_class(wanted.algo).default_config(spec(wanted.task))
    overrides = learner_overrides(wanted)  # its protocol's settings, then its own
    if overrides:
        config = dataclasses.replace(config, **overrides)
    want = json.loads(json.dumps(dataclasses.asdict(config)))
    have = recorded.get("learner_config") or {}  # none at all (a synthetic record): nothing to compare
    if have:
        have = {**getattr(type(config), "ADDED_FIELDS", {}), **have}
    return {f"learner.{k}": (have[k], v) for k, v in want.items() if k in have and have[k] != v}


def record_diff(record: dict[str, Any], wanted: Any) -> dict[str, tuple[Any, Any]]:
    """The run and learner settings on which a record differs from the cell ``wanted`` (a
    RunConfig) would make: :func:`settings_diff` and :func:`learner_diff` together."""
    return {**settings_diff(record["run"], wanted), **learner_diff(record, wanted)}


def describe_diff(diff: dict[str, tuple[Any, Any]], wanted_by: str = "this sweep") -> str:
    """``key=recorded (this sweep: wanted), ...`` for a settings diff."""
    return ", ".join(f"{k}={have!r} ({wanted_by}: {want!r})" for k, (have, want) in diff.items())


def suite_cell(suite: str, task: str, algo: str, demos: int, seed: int, demo_quality: str = "optimal") -> Cell:
    """The cell a sweep of ``suite`` makes for one (task, algorithm, demonstrations, seed)."""
    (cell,) = grid(SweepConfig(results="", suite=suite, tasks=[task], algos=[algo], demos=[demos], seeds=[seed],
                               demo_quality=demo_quality))
    return cell


def record_suite(record: dict[str, Any]) -> str:
    """The suite whose protocol a run record follows, else ``custom``: the first suite that
    lists its task at exactly its frame budget and source of demonstrations
    (:func:`~pagar_bench.tasks.suites.suites_of`) and whose cell for it (its algorithm,
    demonstrations and seed) the run was made with: the same evaluation schedule and
    demonstrations and, for our algorithms, the same overrides and learner settings, the
    check :func:`pagar_bench.sweep.plan` makes before it counts a record as a finished
    cell. A run with one of them changed is another experiment: it is ranked on the
    ``custom`` board, not beside the suite's runs. An algorithm of somebody else's (``pagar-bench submit``)
    follows the protocol when the evaluation and demonstration settings it states do (the
    schema leaves them optional). ``checkpoint_every`` is not a setting: it only says how
    often a run saved itself. One consequence: a learner default changed later (a tuned
    hyperparameter) moves the records made before it to the custom board, as it makes a
    sweep run their cells again. :func:`record_placement` also says why."""
    return record_placement(record)[0]


def record_placement(record: dict[str, Any]) -> tuple[str, str]:
    """(board, why): :func:`record_suite`'s answer and, for ``custom``, the reason in words
    (no suite runs the task at that budget, or the settings that differ from each suite's
    cell that does); ``""`` for a suite."""
    key = json.dumps([record["run"], record.get("learner_config")], sort_keys=True)
    return _record_placement(key, record["task"], record["run"].get("demo_task"))


@functools.lru_cache(maxsize=4096)
def _record_placement(key: str, task: str, demo_task: str | None) -> tuple[str, str]:
    run, learner_config = json.loads(key)
    ours = run["algo"] in ALGORITHMS
    task_id, source = spec(task).id, spec(demo_task).id if demo_task else None
    reasons = []
    for name in suites_of(task_id, run["frames"], source):
        algo = run["algo"] if ours else SUITES[name].algos[0]  # theirs: the protocol of any of ours
        try:
            cell = suite_cell(name, task, algo, run["demos"], run["seed"], run.get("demo_quality", "optimal"))
        except PagarBenchError as e:  # no cell of a sweep could be this run (e.g. 0 demonstrations)
            reasons.append(f"{name}: {e}")
            continue
        if ours:
            diff = record_diff({"run": run, "learner_config": learner_config}, cell.run)
        else:  # what a submission leaves out of its settings (the schema lets it) is not held against it
            diff = {k: v for k, v in settings_diff(run, cell.run).items() if k in run and k not in ("algo", "overrides")}
        if not diff:
            return name, ""
        reasons.append(f"{name}: " + describe_diff(diff, "the suite's"))
    if not reasons:
        source_text = f"{source}'s" if source and source != task_id else "its own"
        reasons.append(f"no suite runs {task_id} at {run['frames']:,} frames from {source_text} demonstrations")
    return CUSTOM, "; ".join(reasons)
