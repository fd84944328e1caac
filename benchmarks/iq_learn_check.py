"""IQ-Learn's quality check: held-out success against frames from 10 optimal demos.

    python benchmarks/iq_learn_check.py                                  # DoorKey-5x5, seed 0
    python benchmarks/iq_learn_check.py --seeds 0 1 2 --jobs 3           # one process per seed
    python benchmarks/iq_learn_check.py --set use_target=true --set tau=0.005 --set target_update_interval=1
    python benchmarks/iq_learn_check.py --task PAGAR/InvertedPendulum-v0 --frames 10000 25000 50000

Each seed trains one ``IQLearn(task, demos=10, seed=k, **overrides)`` and, at every frame
count of ``--frames``, evaluates ``learner.policy`` on held-out seeds with
``deterministic=False`` (softmax(Q/alpha) sampling, as the run pipeline evaluates) and,
for reference, greedily. Prints a table (frames x seed, mean) and writes the numbers as
JSON, atomically.
"""

from __future__ import annotations

import argparse
import platform
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "iq_learn_check.json"


def run_seed(task: str, seed: int, frames: list[int], episodes: int, demos: int,
             overrides: dict[str, Any]) -> dict[str, Any]:
    """Train one learner and evaluate it at each frame count."""
    import torch

    torch.set_num_threads(1)
    import pagar_bench  # noqa: F401  (registers PAGAR/*)
    from pagar_bench.acceptance import evaluate
    from pagar_bench.algorithms.iq_learn import IQLearn

    start = time.perf_counter()
    learner = IQLearn(task, demos=demos, seed=seed, **overrides)
    curve = []
    for target in frames:
        learner.learn(target)
        train_s = time.perf_counter() - start
        sampled = evaluate(learner.policy, task, episodes=episodes, deterministic=False)
        greedy = evaluate(learner.policy, task, episodes=episodes, deterministic=True)
        curve.append({"frames": learner.frames, "success": sampled.success_rate, "ci_low": sampled.ci_low,
                      "ci_high": sampled.ci_high, "mean_length": sampled.mean_length,
                      "mean_return": sampled.mean_return, "greedy_success": greedy.success_rate,
                      "wall_s": round(time.perf_counter() - start, 1), "train_wall_s": round(train_s, 1),
                      "metrics": learner.metrics})
        print(f"seed {seed} frames {learner.frames}: success {sampled.success_rate:.2f} "
              f"(greedy {greedy.success_rate:.2f}), {curve[-1]['wall_s']} s", flush=True)
    import dataclasses

    return {"seed": seed, "config": dataclasses.asdict(learner.config), "curve": curve}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="PAGAR/DoorKey-5x5-v0")
    parser.add_argument("--frames", type=int, nargs="+", default=[25_000, 50_000, 100_000, 150_000])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--episodes", type=int, default=50, help="held-out episodes per evaluation")
    parser.add_argument("--demos", type=int, default=10, help="optimal demonstration episodes")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="IQLearnConfig override, typed by its field, repeatable")
    parser.add_argument("--jobs", type=int, default=1, help="seeds trained at once (one process each)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="JSON file to write")
    args = parser.parse_args()
    from pagar_bench.cli import _parse_overrides

    overrides = _parse_overrides(args.set, "iq-learn")  # typed by IQLearnConfig
    frames = sorted(args.frames)

    start = time.perf_counter()
    jobs = [(args.task, s, frames, args.episodes, args.demos, overrides) for s in args.seeds]
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as pool:
            runs = list(pool.map(run_seed, *zip(*jobs)))
    else:
        runs = [run_seed(*job) for job in jobs]

    print(f"\nIQ-Learn on {args.task}, {args.demos} optimal demos, held-out success over {args.episodes} "
          "episodes (softmax(Q/alpha) sampling; greedy in brackets)"
          + (f", overrides {overrides}" if overrides else ""))
    header = f"{'frames':>8} " + " ".join(f"{'seed ' + str(r['seed']):>14}" for r in runs) + f" {'mean':>6}"
    print(header)
    print("-" * len(header))
    for i, f in enumerate(frames):
        cells = [f"{r['curve'][i]['success']:.2f} ({r['curve'][i]['greedy_success']:.2f})" for r in runs]
        mean = np.mean([r["curve"][i]["success"] for r in runs])
        print(f"{f:>8} " + " ".join(f"{c:>14}" for c in cells) + f" {mean:>6.2f}")

    from pagar_bench.files import write_json_atomic

    write_json_atomic(args.out, {
        "task": args.task, "demos": args.demos, "episodes": args.episodes, "overrides": overrides,
        "frames": frames, "runs": runs, "wall_s": round(time.perf_counter() - start, 1),
        "host": {"machine": platform.machine(), "python": platform.python_version()},
    })
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
