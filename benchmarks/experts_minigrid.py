"""The scripted MiniGrid expert on every MiniGrid task's held-out evaluation seeds.

    python benchmarks/experts_minigrid.py [--episodes 200] [--out benchmarks/results/experts_minigrid.json]

Prints a table (task, success rate, mean episode length, mean return, planner time per
call) and writes the same numbers as JSON, atomically (temp file + ``os.replace``).
"""

from __future__ import annotations

import argparse
import platform
import time
from importlib.metadata import version
from pathlib import Path

import gymnasium as gym
import numpy as np

import pagar_bench  # noqa: F401  (registers the PAGAR/* ids)
from pagar_bench.acceptance import play_episode
from pagar_bench.experts.minigrid import MiniGridPlanner
from pagar_bench.tasks import eval_seeds
from pagar_bench.tasks.minigrid import MINIGRID_TASKS
from pagar_bench.files import write_json_atomic

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "experts_minigrid.json"


def evaluate(task: str, seeds: list[int]) -> dict:
    env = gym.make(task)
    planner = MiniGridPlanner(env)
    successes, lengths, returns = [], [], []
    plan_time, calls = 0.0, 0

    def timed(obs):
        nonlocal plan_time, calls
        t0 = time.perf_counter()
        action = planner(obs)
        plan_time += time.perf_counter() - t0
        calls += 1
        return action

    for seed in seeds:
        ret, length, info = play_episode(env, timed, seed)
        successes.append(bool(info["is_success"]))
        lengths.append(length)
        returns.append(ret)
    env.close()
    return {
        "task": task,
        "episodes": len(seeds),
        "success_rate": float(np.mean(successes)),
        "mean_length": float(np.mean(lengths)),
        "max_length": int(np.max(lengths)),
        "mean_return": float(np.mean(returns)),
        "planner_us_per_call": 1e6 * plan_time / calls,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=200, help="held-out eval seeds per task")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="JSON file to write")
    args = parser.parse_args()

    seeds = eval_seeds(args.episodes)
    start = time.perf_counter()
    rows = []
    header = f"{'task':<32} {'success':>8} {'mean len':>9} {'max len':>8} {'mean return':>12} {'us/call':>8}"
    print(header)
    print("-" * len(header))
    for name in MINIGRID_TASKS:
        row = evaluate(f"PAGAR/{name}-v0", seeds)
        rows.append(row)
        print(
            f"{row['task']:<32} {row['success_rate']:>8.3f} {row['mean_length']:>9.2f} "
            f"{row['max_length']:>8d} {row['mean_return']:>12.4f} {row['planner_us_per_call']:>8.0f}"
        )
    payload = {
        "benchmark": "experts_minigrid",
        "expert": "minigrid-planner",
        "seeds": {"kind": "eval", "first": seeds[0], "count": len(seeds)},
        "results": rows,
        "wall_time_s": time.perf_counter() - start,
        "versions": {
            "pagar-bench": pagar_bench.__version__,
            "minigrid": version("minigrid"),
            "gymnasium": version("gymnasium"),
            "python": platform.python_version(),
        },
    }
    write_json_atomic(args.out, payload)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
