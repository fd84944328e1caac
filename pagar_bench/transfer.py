"""Reward transfer as a metric: a fresh agent trained on a run's saved reward alone.

The product's promise is that a learned reward is an env wrapper any SB3 algorithm trains
on. :func:`measure` keeps it honest for one run: a fresh agent (SB3 PPO with the paper's
MiniGrid settings for Discrete actions, the reward normalised for it on MiniGrid; SAC with
SB3's defaults for Box: what :func:`pagar_bench.retrain.retrain` does) trains on the run's reward alone, read as its
card recommends (``serve_as``), for the run's protagonist frames, seeded with the run's
seed, and is judged by the task's own success predicate on :data:`TRANSFER_EPISODES`
held-out episodes. The result is an entry of the record's ``transfer`` list (one per task
retrained on, protocol :data:`~pagar_bench.records.TRANSFER_PROTOCOL`).

:func:`transfer_pass` (``pagar-bench transfer DIR``) measures every record of a results
folder or a leaderboard that has a saved reward beside it (:func:`pagar_bench.store.reward_path`)
and no entry for the task yet, one spawned process per measurement (the sweep's local
backend), and writes each record back atomically as its measurement lands: killed, it
loses the measurements in flight only, and the same command carries on. What the boards
make of the entries: :func:`on_board` and ``docs/benchmarking.md``.
"""

from __future__ import annotations

import sys
import time
from collections import deque
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable

from pagar_bench.errors import PagarBenchError
from pagar_bench.files import directory_lock, write_json_atomic
from pagar_bench.provenance import git_commit, git_dirty
from pagar_bench.records import TRANSFER_PROTOCOL, load_run, record_cell_name, validate_run
from pagar_bench.store import (check_reward, load_records_with_paths, output_lock, reward_path, runs_folder,
                               transfer_key)
from pagar_bench.tasks import spec

#: held-out episodes a fresh agent is judged on
TRANSFER_EPISODES = 100


@lru_cache(maxsize=None)
def default_algo(task: str) -> str:
    """The fresh agent of the protocol on ``task``: ``"sac"`` for Box actions, ``"ppo"`` otherwise."""
    from gymnasium import spaces

    env = spec(task).make()
    try:
        return "sac" if isinstance(env.action_space, spaces.Box) else "ppo"
    finally:
        env.close()


def entry_for(record: dict[str, Any], task: str | None = None, protocol: str = TRANSFER_PROTOCOL
              ) -> dict[str, Any] | None:
    """``record``'s transfer entry on ``task`` (default: its own) of ``protocol``, None if none."""
    key = (spec(task).id if task else record["task"], protocol)
    return next((e for e in record.get("transfer", []) if transfer_key(e) == key), None)


def on_board(record: dict[str, Any]) -> dict[str, Any] | None:
    """The entry the boards show of ``record``: on its own task, made by this protocol as
    :func:`measure` makes it by default (the task's fresh agent, the run's protagonist frames,
    :data:`TRANSFER_EPISODES` episodes); None where it has none (a measurement made with
    ``--frames`` or other episodes stays in the record, off the boards)."""
    entry = entry_for(record)
    if entry is None or entry.get("budget") != record["protagonist_frames"] or entry["episodes"] != TRANSFER_EPISODES:
        return None
    return entry if entry["algo"] == default_algo(record["task"]) else None


def measure(record: dict[str, Any], reward_dir: str | Path, task: str | None = None, *, frames: int | None = None,
            episodes: int = TRANSFER_EPISODES, progress: bool = False, reading: str | None = None) -> dict[str, Any]:
    """Train a fresh agent on the reward in ``reward_dir`` (``record``'s: checked with
    :func:`pagar_bench.store.check_reward`) alone, on ``task`` (default: the run's own),
    for ``frames`` env frames (default: the run's protagonist frames) with the run's seed,
    and judge it on ``episodes`` held-out episodes by the task's own predicate (Box actions:
    the mean action, as runs are evaluated). The reward is read as its card recommends, or
    as ``reading`` (one of its kind's ``READINGS``; the entry says which). Returns the
    ``transfer`` entry to add to the record."""
    from pagar_bench.retrain import retrain  # torch and SB3: only here

    target = spec(task or record["task"]).id
    budget = record["protagonist_frames"] if frames is None else frames
    if not isinstance(budget, int) or isinstance(budget, bool) or budget < 1:
        raise PagarBenchError(f"a fresh agent needs at least one frame; {record_cell_name(record)} has "
                              f"{record['protagonist_frames']} protagonist frames: give frames")
    check_reward(record, Path(reward_dir))
    if reading is None:
        reading = served_reading(Path(reward_dir))
    algo = default_algo(target)
    deterministic = algo == "sac"
    start = time.time()
    result = retrain(reward_dir, target, algo=algo, frames=budget, seed=record["seed"], eval_episodes=episodes,
                     deterministic=deterministic, progress=progress, transform=reading)
    result.pop("_model", None)
    final = result["final"]
    return {"protocol": TRANSFER_PROTOCOL, "task": target, "algo": algo, "frames": result["frames"], "budget": budget,
            "seed": record["seed"], "episodes": final["episodes"], "successes": final["successes"],
            "deterministic": deterministic, "normalize_reward": result["normalize_reward"], "reading": result["reading"],
            "success_rate": final["success_rate"], "ci_low": final["ci_low"], "ci_high": final["ci_high"], "mean_return": final["mean_return"],
            "wall_time_s": round(time.time() - start, 2), "git_commit": git_commit(), "git_dirty": git_dirty()}


def served_reading(reward_dir: Path) -> str | None:
    """The reading the metric serves a saved reward in: its card's ``serve_as``; for a
    discriminator reward saved before the cards named one, the reading a learner of this code
    would recommend for it (:func:`pagar_bench.algorithms.adversarial.serving_reading`: the
    cost log(1-D) on MiniGrid), so that every entry of a board is measured in the same
    reading; None: as trained."""
    from pagar_bench.algorithms.adversarial import serving_reading
    from pagar_bench.reward import CONFIG_FILE, REWARD_KINDS
    from pagar_bench.reward.card import read_config

    card = read_config(Path(reward_dir) / CONFIG_FILE, REWARD_KINDS)  # checked; no network is built
    if card.get("serve_as") is not None or card["kind"] != "state-action" or not card.get("task"):
        return None  # the card's own recommendation (retrain applies it), or a kind with one reading
    return serving_reading(card["task"], card["architecture"]["transform"])


def measure_job(record: dict[str, Any], reward_dir: str, task: str, frames: int | None, episodes: int
                ) -> dict[str, Any]:
    """:func:`measure` as a worker process runs it (one torch thread)."""
    import torch

    torch.set_num_threads(1)
    return measure(record, reward_dir, task, frames=frames, episodes=episodes)


@dataclass
class TransferReport:
    """What a call of :func:`transfer_pass` found and did (cell names)."""

    measured: list[str] = field(default_factory=list)
    already: list[str] = field(default_factory=list)
    no_reward: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    wall_time_s: float = 0.0


def add_entry(path: Path, entry: dict[str, Any]) -> bool:
    """Add ``entry`` to the record at ``path`` and write it back atomically, unless the
    record already has an entry for its task and protocol; True if it was added."""
    record = load_run(path)
    if entry_for(record, entry["task"], entry["protocol"]) is not None:
        return False
    record = validate_run({**record, "transfer": [*record.get("transfer", []), entry]},
                          what=f"{path} with its transfer measurement")
    write_json_atomic(path, record, indent=1)
    return True


def transfer_pass(results: str | Path, *, task: str | None = None, of_task: str | None = None,
                  workers: int | None = None, frames: int | None = None, episodes: int = TRANSFER_EPISODES,
                  progress: bool = True, log: Callable[[str], None] | None = None,
                  job: Callable[..., dict[str, Any]] = measure_job) -> TransferReport:
    """Measure every record of ``results`` (a sweep's results folder, a leaderboard or its
    ``runs/``) that has its saved reward beside it and no entry for ``task`` (default: each
    run's own task) of this protocol; ``of_task``: only the runs learned on that task.
    ``workers`` measurements at a time (default: the core count), each in a fresh process;
    each record written back as its measurement lands (a leaderboard's under its
    :func:`~pagar_bench.store.output_lock`, so that a publish never interleaves with it).
    ``job(record, reward_dir, task, frames, episodes) -> entry`` (importable by name) makes
    one measurement; tests replace it."""
    from tqdm import tqdm

    from pagar_bench.sweep import LocalBackend, Say, cores, drive, duration

    start = time.time()
    runs = runs_folder(results)
    board = runs.parent if (runs.parent / "leaderboard.json").is_file() else None
    target = spec(task).id if task else None
    source = spec(of_task).id if of_task else None
    report = TransferReport()
    say = Say(log)

    busy = f"another transfer pass is measuring the runs of {runs}; wait for it to end"
    with directory_lock(runs, busy=busy):
        found, problems = load_records_with_paths(runs)
        for problem in problems:
            say(f"skipped {problem}")
        todo: list[tuple[str, dict[str, Any], Path, Path]] = []
        for record, path in found:
            if source is not None and record["task"] != source:
                continue
            name = record_cell_name(record)
            reward = reward_path(path)
            if entry_for(record, target) is not None:
                report.already.append(name)
            elif reward is None:
                report.no_reward.append(name)
            else:
                todo.append((name, record, path, reward))
        on = target or "each run's own task"
        say(f"{len(todo)} run(s) to measure on {on} ({len(report.already)} done, {len(report.no_reward)} without "
            f"a saved reward) in {runs}")
        if not todo:
            report.wall_time_s = round(time.time() - start, 2)
            return report
        backend = LocalBackend(max(1, min(workers or cores(), len(todo))))
        by_name = {name: (record, path, reward) for name, record, path, reward in todo}
        say.bar = bar = tqdm(total=len(todo), unit="run", desc="transfer", disable=not progress, dynamic_ncols=True,
                             file=sys.stderr, bar_format="{desc} |{bar}| {n}/{total} measured{postfix}")

        def launch(name: str) -> str:
            record, _, reward = by_name[name]
            backend.submit(name, job, (record, str(reward), target or record["task"], frames, episodes))
            return name

        def land(name: str, status: str, payload: Any, details: str, seconds: float) -> str:
            if status == "ok":
                try:
                    with _writer(board):
                        added = add_entry(by_name[name][1], payload)
                except (PagarBenchError, TypeError, KeyError) as e:  # a bad entry from the job
                    status, payload = "error", f"{type(e).__name__}: {e}"
            if status != "ok":
                report.failed[name] = payload if status == "error" else details
                say(f"FAILED {name}: {report.failed[name]}")
                return "failed"
            report.measured.append(name)
            said = "" if added else " (an entry was there by then; kept)"
            say(f"done   {name} on {payload['task']}: fresh {payload['algo']} success "
                f"{payload['success_rate']:.2f}, {duration(seconds)}{said}")
            return "ok"

        drive(backend, deque(name for name, *_ in todo), launch, land, bar)
    report.wall_time_s = round(time.time() - start, 2)
    return report


def _writer(board: Path | None) -> Any:
    """The lock a record is written back under: a leaderboard's (publish's and submit's), else none."""
    import contextlib

    return output_lock(board) if board is not None else contextlib.nullcontext()

