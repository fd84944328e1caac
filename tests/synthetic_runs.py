"""Valid run records made without training, and stand-in sweep jobs, for the sweep,
statistics and publishing tests (imported by them; spawned sweep workers import it too)."""

from __future__ import annotations

import dataclasses
import os
import signal
import time
from pathlib import Path

from pagar_bench.tasks import spec


def make_record(task: str = "PAGAR/DoorKey-5x5-v0", algo: str = "gail", seed: int = 0, demos: int = 10,
                frames: int = 256, success: float = 0.5, mean_return: float | None = None, episodes: int = 20,
                protagonist_share: float = 1.0, run: dict | None = None) -> dict:
    """A record that passes the schema and checks: final success ``success`` (rounded to the
    episodes), a three-point curve rising to it."""
    task = spec(task).id
    successes = round(success * episodes)
    rate = successes / episodes
    if mean_return is None:
        mean_return = 0.9 * rate
    if run is None:
        run = _run_settings(task, algo, seed, demos, frames, episodes)
    total = run["frames"]
    curve = [{"frames": f, "protagonist_frames": int(f * protagonist_share), "success_rate": r, "mean_return": r,
              "episodes": episodes, "ci_low": 0.0, "ci_high": 1.0, "wall_time_s": 0.1}
             for f, r in ((0, 0.0), (total // 2, rate / 2), (total, rate))]
    threshold = spec(task).acceptance
    return {
        "schema": "pagar-bench-run/1", "run": run, "algo": run["algo"], "task": task, "demo_task": task,
        "seed": run["seed"], "demos": {"episodes": run["demos"], "quality": "optimal", "seed": 0, "steps": 100,
                                       "expert_success": 1.0},
        "learner_config": {}, "frames": total, "protagonist_frames": int(total * protagonist_share),
        "iterations": 2, "curve": curve,
        "final": {"task": task, "episodes": episodes, "successes": successes, "success_rate": rate,
                  "ci_low": 0.0, "ci_high": 1.0, "mean_return": mean_return, "std_return": 0.0,
                  "mean_length": 10.0, "threshold": threshold, "acceptable": rate >= threshold},
        "eval": {}, "warnings": {}, "wall_time_s": 1.0, "peak_memory_mb": 1.0, "versions": {}, "git_commit": None,
        "host": {},
    }


def _run_settings(task: str, algo: str, seed: int, demos: int, frames: int, episodes: int) -> dict:
    """The run settings of a synthetic record: a suite's cell where ``task`` at ``frames``
    is one (so the record is ranked on that suite's board), else two checkpoints of
    ``episodes`` held-out episodes (the custom board)."""
    from pagar_bench.algorithms import ALGORITHMS  # only here: spawned fake workers would pay for torch
    from pagar_bench.protocol import suite_cell
    from pagar_bench.tasks.suites import SUITES, suites_of
    from pagar_bench.training import RunConfig

    suites = suites_of(task, frames)
    if suites:  # an algorithm of somebody else's follows the protocol of one of ours
        ours = algo if algo in ALGORITHMS else SUITES[suites[0]].algos[0]
        cell = suite_cell(suites[0], task, ours, demos, seed)
        return {**dataclasses.asdict(cell.run), "algo": algo, **({} if algo in ALGORITHMS else {"overrides": {}})}
    return dataclasses.asdict(RunConfig(algo=algo, task=task, demos=demos, frames=frames, seed=seed,
                                        eval_every=max(frames // 2, 1), eval_episodes=episodes,
                                        final_eval_episodes=episodes))


def fake_job(run: dict, artifacts: bool = True) -> dict:
    """A sweep job that trains nothing: its success rate is a function of the seed.

    With ``$SYNTHETIC_SLEEP`` it takes that long; with ``$SYNTHETIC_KILL_ONCE`` (a folder)
    its process kills itself with SIGKILL the first time each cell runs; with
    ``$SYNTHETIC_FAIL`` (an algorithm name) that algorithm's runs raise.
    """
    time.sleep(float(os.environ.get("SYNTHETIC_SLEEP", "0")))
    if os.environ.get("SYNTHETIC_FAIL") == run["algo"]:
        raise RuntimeError(f"{run['algo']} is set to fail")
    marker_dir = os.environ.get("SYNTHETIC_KILL_ONCE")
    if marker_dir:
        marker = Path(marker_dir) / f"{run['algo']}-{run['seed']}-{run['demos']}"
        if not marker.exists():
            marker.touch()
            os.kill(os.getpid(), signal.SIGKILL)
    record = make_record(run=run, success=(run["seed"] % 5) / 4, episodes=run["final_eval_episodes"])
    # a stand-in artifact: not a reward (publish would refuse one that is no saved reward)
    return {"record": record, "files": {"learner/learner.json": b"{}"} if artifacts else {}}


def with_transfer(record: dict, success: float, task: str | None = None, episodes: int = 100, **more) -> dict:
    """``record`` with a transfer entry (a fresh agent's held-out ``success`` on ``task``,
    default the run's own) as :func:`pagar_bench.transfer.measure` makes it by default."""
    from pagar_bench.records import TRANSFER_PROTOCOL

    successes = round(success * episodes)
    entry = {"protocol": TRANSFER_PROTOCOL, "task": spec(task or record["task"]).id, "algo": "ppo",
             "frames": record["protagonist_frames"], "budget": record["protagonist_frames"], "seed": record["seed"],
             "episodes": episodes, "successes": successes, "deterministic": False, "normalize_reward": True, "reading": "log(1-D)-log(D)",
             "success_rate": successes / episodes, "ci_low": 0.0, "ci_high": 1.0, "mean_return": 0.5,
             "wall_time_s": 1.0, "git_commit": None, "git_dirty": False, **more}
    return {**record, "transfer": [*record.get("transfer", []), entry]}


def fake_transfer_job(record: dict, reward_dir: str, task: str, frames: int | None, episodes: int) -> dict:
    """A transfer job that trains nothing: the entry :func:`with_transfer` makes, its success a
    function of the seed. ``$SYNTHETIC_SLEEP``: it takes that long; ``$SYNTHETIC_CALLS`` (a
    folder): each call leaves a file there; ``$SYNTHETIC_FAIL`` (a seed): that seed's runs raise."""
    calls = os.environ.get("SYNTHETIC_CALLS")
    if calls:
        Path(calls, f"{record['task'].split('/')[-1]}-{record['algo']}-{record['seed']}-{time.time_ns()}").touch()
    time.sleep(float(os.environ.get("SYNTHETIC_SLEEP", "0")))
    if os.environ.get("SYNTHETIC_FAIL") == str(record["seed"]):
        raise RuntimeError(f"seed {record['seed']} is set to fail")
    entry = with_transfer(record, (record["seed"] % 5) / 4, task, episodes)["transfer"][-1]
    return {**entry, "budget": frames or record["protagonist_frames"]}
