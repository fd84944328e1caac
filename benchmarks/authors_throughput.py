"""Throughput under the authors' protocol, and what the minigrid-authors suite and the factor table cost.

For each of GAIL, VAIL, PAGAR-GAIL and PAGAR-VAIL under ``--protocol authors``
(``pagar_bench/algorithms/protocols.py``) on PAGAR/DoorKey-6x6-v0 and
PAGAR/SimpleCrossingS9N1-v0, 10 demonstrations, seed 0: one iteration as a warm-up, then
``--frames`` env frames (every policy's) of training, timed; PAGAR's time in its reward update
and in measuring the regret's gradient share (``PAGAR._gradient_shares``) is timed around the
calls. Then the trained policy plays ``--eval-episodes`` held-out episodes the way the suite
evaluates (sampled actions, 16 envs), timed: seconds per episode (a policy this early fails
most episodes and plays them to the time limit, so this is the expensive end). Each
measurement is its own process with one torch thread (``throughput._isolated``), one at a time.

The plan: every run of the ``minigrid-authors`` suite (its tasks' budgets, algorithms,
demonstration counts and seeds) and every distinct run of ``benchmarks/authors_factors.py``
(its default cells: a variant that changes nothing of GAIL shares the authors' GAIL run),
each costing its frames at the measured frames/s of its algorithm and task plus its
evaluations (the suite's ``eval_episodes`` at each of its ``checkpoints`` and its
``final_eval_episodes`` twice: the curve's last point and the final verdict, drawn again with
sampled actions) at the measured seconds per episode. Core-hours are the sum; wall hours with
``--workers`` runs at once assume the runs pack evenly and the cores run as fast as in the
measurement (they were shared with other work: ``machine.load_avg_1min``). A factor-table
variant is costed at its algorithm's authors'-protocol rate (the factors switch settings, not
the amount of work). The load on the cores is calibrated too: our default GAIL on
DoorKey-6x6 (``throughput.learner``, the row ``train: GAIL, PAGAR env`` of
``benchmarks/results/throughput.json``) is measured again in the same session, and the plan
also gives the hours scaled by its rate now (the mean of before and after the measurements)
over its rate in that file (measured at the load
that file records): what the plan costs on cores as free as they were then.

    python benchmarks/authors_throughput.py     # writes benchmarks/results/authors_throughput.json
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TASKS = ("PAGAR/DoorKey-6x6-v0", "PAGAR/SimpleCrossingS9N1-v0")
ALGOS = ("gail", "vail", "pagar-gail", "pagar-vail")
SUITE = "minigrid-authors"


def measure(algo: str, task: str, frames: int, eval_episodes: int) -> dict:
    """Training frames/s of ``algo`` on ``task`` under the authors' protocol, after one warm-up
    iteration; PAGAR's reward-update and gradient-share seconds; evaluation seconds per episode."""
    import torch

    from pagar_bench import training
    from pagar_bench.algorithms import learner_class
    from pagar_bench.algorithms import pagar as pagar_module
    from pagar_bench.tasks.suites import SUITES
    from throughput import _peak_mb

    torch.set_num_threads(1)
    spent = {"reward_update_s": 0.0, "grad_share_s": 0.0}

    def timed(name, fn):
        def wrapper(*args, **kwargs):
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[name] += time.perf_counter() - start
        return wrapper

    pagar_module.PAGAR._reward_update = timed("reward_update_s", pagar_module.PAGAR._reward_update)
    pagar_module.PAGAR._gradient_shares = staticmethod(timed("grad_share_s", pagar_module.PAGAR._gradient_shares))
    run = training.RunConfig(algo=algo, task=task, demos=10, protocol="authors")
    learner = learner_class(algo)(task, demos=10, seed=0, **training.learner_overrides(run))
    learner.learn(learner.frames + 1)  # one iteration: the warm-up
    spent.update(reward_update_s=0.0, grad_share_s=0.0)
    before, iterations = learner.frames, learner.iterations
    start = time.perf_counter()
    learner.learn(before + frames)
    elapsed = time.perf_counter() - start
    suite = SUITES[SUITE]
    start = time.perf_counter()
    result = training.evaluate(learner.policy, task, episodes=eval_episodes, deterministic=run.eval_deterministic)
    eval_s = time.perf_counter() - start
    out = {"frames": learner.frames - before, "iterations": learner.iterations - iterations, "train_s": elapsed,
           "frames_per_s": (learner.frames - before) / elapsed, "eval_episodes": result.episodes,
           "eval_s_per_episode": eval_s / result.episodes, "eval_mean_length": result.mean_length,
           "eval_success": result.success_rate, "eval_deterministic": run.eval_deterministic,
           "suite_eval_episodes": suite.eval_episodes, "peak_mb": _peak_mb()}
    if algo.startswith("pagar-"):
        out["reward_update_share"] = spent["reward_update_s"] / elapsed
        out["grad_share_measurement_share"] = spent["grad_share_s"] / elapsed
    return out


def run_cost(rate: dict, frames: int, suite) -> float:
    """Seconds of one run of ``frames`` frames at ``rate`` (a :func:`measure` row), evaluations included."""
    episodes = suite.eval_episodes * suite.checkpoints + 2 * suite.final_eval_episodes
    return frames / rate["frames_per_s"] + episodes * rate["eval_s_per_episode"]


def calibration(frames: int, before: float) -> dict:
    """Our default GAIL's frames/s on DoorKey-6x6 ``before`` the measurements and after them (now),
    against throughput.json's measurement of it."""
    import json

    reference = json.loads((ROOT / "benchmarks" / "results" / "throughput.json").read_text())
    then = reference["rows"]["train: GAIL, PAGAR env"]["frames_per_s"]
    after = _reference_rate(frames)
    now = (before + after) / 2
    return {"row": "train: GAIL, PAGAR env", "frames_per_s_before": before, "frames_per_s_after": after,
            "frames_per_s_now": now, "frames_per_s_then": then,
            "then_load_avg_1min": reference["machine"]["load_avg_1min"], "then_git_commit": reference["git_commit"],
            "slowdown": then / now}


def _reference_rate(frames: int) -> float:
    from throughput import _isolated, learner

    return _isolated(learner, "gail", "PAGAR/DoorKey-6x6-v0", frames)["frames_per_s"]


def plan(rows: dict[str, dict], workers: int, slowdown: float = 1.0) -> dict:
    """The core-hours and wall hours of the suite and of the factor table at the measured rates."""
    from authors_factors import TASK as FACTOR_TASK
    from authors_factors import cells as factor_cells

    from pagar_bench.tasks.suites import SUITES

    suite = SUITES[SUITE]
    out = {}
    runs = [(algo, task, frames) for task, frames in suite.tasks.items() for algo in suite.algos
            for _ in suite.demos for _ in suite.seeds]
    factor_args = argparse.Namespace(demos=[1, 10], seeds=list(range(100, 110)), task=FACTOR_TASK)
    unique = {str(c["path"]): c for c in factor_cells(factor_args)}
    factor_runs = [(c["algo"], FACTOR_TASK, suite.tasks[FACTOR_TASK]) for c in unique.values()]
    for name, todo, what in (("suite", runs, f"{SUITE}: {len(suite.algos)} algorithms x {len(suite.tasks)} tasks x "
                                              f"demos {list(suite.demos)} x {len(suite.seeds)} seeds"),
                             ("factor_table", factor_runs, "benchmarks/authors_factors.py defaults: 7 variants x "
                                                           "(pagar-gail, gail) x demos [1, 10] x seeds 100-109, "
                                                           "the distinct runs")):
        cells: dict[str, dict] = {}
        for algo, task, frames in todo:
            cell = cells.setdefault(f"{algo} {task}", {"algo": algo, "task": task, "frames_per_run": frames, "runs": 0})
            cell["runs"] += 1
        for cell in cells.values():
            rate = rows[f"{cell['algo']} {cell['task']}"]
            cell["hours_per_run"] = run_cost(rate, cell["frames_per_run"], suite) / 3600
            cell["core_hours"] = cell["hours_per_run"] * cell["runs"]
        core = sum(c["core_hours"] for c in cells.values())
        out[name] = {"what": what, "runs": len(todo), "env_frames": sum(f for _, _, f in todo),
                     "cells": list(cells.values()), "core_hours": core, "workers": workers,
                     "wall_hours": core / workers,
                     "longest_run_hours": max(c["hours_per_run"] for c in cells.values()),
                     # on cores as free as throughput.json's (the calibration)
                     "core_hours_at_reference_load": core / slowdown,
                     "wall_hours_at_reference_load": core / slowdown / workers}
    return out


def markdown(result: dict) -> str:
    lines = ["| algo | task | frames/s | eval s/episode | reward update share | share measurement |",
             "| --- | --- | ---: | ---: | ---: | ---: |"]
    for row in result["rows"].values():
        shares = (f"{row['reward_update_share']:.0%} | {row['grad_share_measurement_share']:.1%}"
                  if "reward_update_share" in row else "- | -")
        lines.append(f"| {row['algo']} | {row['task'].removeprefix('PAGAR/')} | {row['frames_per_s']:.0f} | "
                     f"{row['eval_s_per_episode']:.3f} | {shares} |")
    cal = result["calibration"]
    box = result["machine"]
    lines += ["", f"load: {box['cpus']} cores, 1-minute load average {box['load_avg_1min']:.1f} "
                  f"at the end; our default GAIL on DoorKey-6x6 ran at {cal['frames_per_s_before']:.0f} and "
                  f"{cal['frames_per_s_after']:.0f} frames/s before and after, "
                  f"{cal['frames_per_s_then']:.0f} in benchmarks/results/throughput.json (load "
                  f"{cal['then_load_avg_1min']:.1f}): {cal['slowdown']:.2f}x slower now"]
    for name, p in result["plan"].items():
        lines += ["", f"{name}: {p['what']}: {p['runs']} runs, {p['env_frames']:,} env frames, "
                      f"{p['core_hours']:.1f} core-hours, {p['wall_hours']:.1f} wall hours with {p['workers']} "
                      f"workers (longest run {p['longest_run_hours']:.2f} h); at throughput.json's load "
                      f"{p['core_hours_at_reference_load']:.1f} core-hours, {p['wall_hours_at_reference_load']:.1f} "
                      f"wall hours",
                  "", "| algo | task | runs | frames a run | hours a run | core-hours |",
                  "| --- | --- | ---: | ---: | ---: | ---: |"]
        for c in p["cells"]:
            lines.append(f"| {c['algo']} | {c['task'].removeprefix('PAGAR/')} | {c['runs']} | "
                         f"{c['frames_per_run']:,} | "
                         f"{c['hours_per_run']:.3f} | {c['core_hours']:.1f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=40_960, help="timed training frames per measurement")
    parser.add_argument("--eval-episodes", type=int, default=32, help="held-out episodes timed per measurement")
    parser.add_argument("--workers", type=int, default=2, help="runs at once in the plan's wall hours")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "authors_throughput.json")
    parser.add_argument("--markdown", type=Path, help="also write the table and the plan as Markdown here")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from throughput import _isolated

    from pagar_bench.files import write_json_atomic
    from pagar_bench.provenance import git_commit, git_dirty, machine, versions

    before = _reference_rate(30_000)
    rows = {}
    for task in TASKS:
        for algo in ALGOS:
            row = _isolated(measure, algo, task, args.frames, args.eval_episodes)
            rows[f"{algo} {task}"] = {"algo": algo, "task": task, **row}
            print(f"{algo:<11} {task:<28} {row['frames_per_s']:7.0f} frames/s  "
                  f"eval {row['eval_s_per_episode']:.3f} s/episode", flush=True)
    cal = calibration(30_000, before)
    print(f"calibration: default GAIL on DoorKey-6x6 {cal['frames_per_s_now']:.0f} frames/s "
          f"({cal['slowdown']:.2f}x slower than throughput.json)", flush=True)
    result = {"benchmark": "authors_throughput", "config": {k: str(v) for k, v in vars(args).items()},
              "rows": rows, "calibration": cal, "plan": plan(rows, args.workers, cal["slowdown"]),
              "git_commit": git_commit(), "git_dirty": git_dirty(),
              "machine": machine(), "versions": versions(),
              "command": "python benchmarks/authors_throughput.py " + " ".join(argv or sys.argv[1:])}
    write_json_atomic(args.out, result)
    text = markdown(result)
    print(text)
    if args.markdown:
        args.markdown.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
