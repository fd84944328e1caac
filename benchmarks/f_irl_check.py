"""f-IRL's quality check: held-out success on DoorKey-5x5 with 10 optimal demos.

    python benchmarks/f_irl_check.py [--frames 300000] [--every 50000] [--seed 0]
        [--set divergence=rkl --set policy_updates=2 ...] [--out benchmarks/results/f_irl_check.json]

Trains ``FIRL`` with its default config (``--set`` overrides fields of FIRLConfig), and at
every ``--every`` frames evaluates the policy on 50 held-out episodes, stochastic actions
(``evaluate(policy, task, episodes=50, deterministic=False)``). The bar is >= 0.9 success.
Prints the table and writes it as JSON, atomically, with versions, commit and machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path

import torch

import pagar_bench  # noqa: F401  (registers the PAGAR/* ids)
from pagar_bench.acceptance import evaluate
from pagar_bench.algorithms.f_irl import FIRL
from pagar_bench.files import write_json_atomic
from pagar_bench.provenance import git_commit, machine, versions

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "f_irl_check.json"
TASK = "PAGAR/DoorKey-5x5-v0"


def parse_override(text: str) -> tuple[str, object]:
    """``name=value`` with value read as JSON when it parses (numbers, true/false), else a string."""
    name, _, raw = text.partition("=")
    try:
        return name, json.loads(raw)
    except json.JSONDecodeError:
        return name, raw


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300_000)
    parser.add_argument("--every", type=int, default=50_000, help="evaluate every this many frames")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--demos", type=int, default=10)
    parser.add_argument("--episodes", type=int, default=50, help="held-out episodes per evaluation")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="FIRLConfig override")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args()
    torch.set_num_threads(1)

    overrides = dict(parse_override(s) for s in args.set)
    learner = FIRL(TASK, demos=args.demos, seed=args.seed, **overrides)
    rows: list[dict] = []
    start = time.perf_counter()
    header = (f"{'frames':>8} {'success':>8} {'95% CI':>14} {'mean len':>9} {'train succ':>10} {'J_IRL':>8} "
              f"{'wall s':>7}")
    print(header)
    print("-" * len(header))

    def checkpoint(l: FIRL) -> None:
        result = evaluate(l.policy, TASK, episodes=args.episodes, deterministic=False)
        row = {"frames": l.frames, "success_rate": result.success_rate, "ci_low": result.ci_low,
               "ci_high": result.ci_high, "mean_length": result.mean_length,
               "train_success_rate": l.metrics.get("train/success_rate"),  # None: no episode ended
               "irl_loss": l.metrics.get("reward/irl_loss"),
               "wall_s": time.perf_counter() - start}
        rows.append(row)
        shown = {k: math.nan if row[k] is None else row[k] for k in ("train_success_rate", "irl_loss")}
        print(f"{row['frames']:>8d} {row['success_rate']:>8.2f} [{row['ci_low']:.2f}, {row['ci_high']:.2f}] "
              f"{row['mean_length']:>9.1f} {shown['train_success_rate']:>10.2f} {shown['irl_loss']:>8.3f} "
              f"{row['wall_s']:>7.0f}", flush=True)

    learner.learn(args.frames, checkpoint_every=args.every, on_checkpoint=checkpoint)
    payload = {
        "benchmark": "f_irl_check",
        "task": TASK,
        "demos": args.demos,
        "seed": args.seed,
        "eval": {"episodes": args.episodes, "deterministic": False},
        "config": dataclasses.asdict(learner.config),
        "results": rows,
        "bar": 0.9,
        "passed": bool(rows and rows[-1]["success_rate"] >= 0.9),
        "wall_time_s": time.perf_counter() - start,
        "versions": versions(),
        "commit": git_commit(),
        "machine": machine(),
    }
    write_json_atomic(args.out, payload)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
