"""One training run, recorded: what ``pagar-bench train`` and the sweeps execute.

A run learns with one algorithm on one task from one set of demonstrations, evaluates the
policy on held-out seeds at fixed frame checkpoints (the learning curve), and writes into
its directory: ``run.json`` (config, seeds, versions, both frame counts, the curve, final
metrics, wall time, peak memory), ``learner/`` (weights, no pickle), ``reward/`` (loadable
by :meth:`LearnedReward.load`) and TensorBoard logs under ``tb/``.

Evaluation samples actions from the policy (``deterministic=False``): Definition 1 is about
the policy itself, and a greedy MiniGrid policy can loop forever where the policy does not.
"""

from __future__ import annotations

import dataclasses
import os
import resource
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pagar_bench import demos as demos_module
from pagar_bench.acceptance import evaluate
from pagar_bench.algorithms import learner_class
from pagar_bench.errors import PagarBenchError
from pagar_bench.files import write_json_atomic
from pagar_bench.provenance import git_commit, machine, versions
from pagar_bench.tasks import spec

RUN_SCHEMA = "pagar-bench-run/1"


@dataclass
class RunConfig:
    """What defines a run (the CLI's ``train`` flags, one to one)."""

    algo: str
    task: str
    demos: int = 10
    demo_quality: str = "optimal"
    demo_task: str | None = None  # transfer: demonstrations of another task
    demo_seed: int = 0
    frames: int = 200_000
    seed: int = 0
    eval_every: int = 25_000
    eval_episodes: int = 20
    final_eval_episodes: int = 100
    eval_deterministic: bool = False
    overrides: dict[str, Any] = dataclasses.field(default_factory=dict)


def peak_memory_mb() -> float:
    """Peak resident memory of this process (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


class _TensorBoard:
    def __init__(self, directory: Path):
        from torch.utils.tensorboard import SummaryWriter

        self.writer = SummaryWriter(str(directory))

    def log(self, metrics: dict[str, float], step: int) -> None:
        for k, v in metrics.items():
            if isinstance(v, (int, float)) and np.isfinite(v):
                self.writer.add_scalar(k, v, step)

    def close(self) -> None:
        self.writer.close()


def train(run: RunConfig, out: str | os.PathLike | None = None, *, progress: bool = False,
          tensorboard: bool = True) -> dict[str, Any]:
    """Execute ``run``; return its record (also written to ``out/run.json`` when ``out`` is given)."""
    torch.set_num_threads(1)
    task = spec(run.task)
    demo_task = spec(run.demo_task) if run.demo_task else task
    klass = learner_class(run.algo)
    if run.frames <= 0 or run.eval_every <= 0:
        raise PagarBenchError("frames and eval_every must be positive")
    out_dir = Path(out) if out is not None else None
    start = time.time()
    demos = demos_module.load(demo_task, episodes=run.demos, quality=run.demo_quality, seed=run.demo_seed)
    learner = klass(task, demos, seed=run.seed, **run.overrides)
    tb = None
    if out_dir is not None and tensorboard:
        out_dir.mkdir(parents=True, exist_ok=True)
        tb = _TensorBoard(out_dir / "tb")
        learner.logger = tb
    curve: list[dict[str, Any]] = []

    def checkpoint(l) -> None:
        episodes = run.final_eval_episodes if l.frames >= run.frames else run.eval_episodes
        result = evaluate(l.policy, task, episodes=episodes, deterministic=run.eval_deterministic)
        point = {
            "frames": l.frames,
            "protagonist_frames": l.protagonist_frames,
            "success_rate": result.success_rate,
            "ci_low": result.ci_low,
            "ci_high": result.ci_high,
            "mean_return": result.mean_return,
            "episodes": result.episodes,
            "wall_time_s": round(time.time() - start, 2),
        }
        curve.append(point)
        if tb is not None:
            tb.log({"eval/success_rate": result.success_rate, "eval/mean_return": result.mean_return}, l.frames)

    checkpoint(learner)  # the untrained policy: the curve starts at frame 0
    learner.learn(run.frames, checkpoint_every=run.eval_every, on_checkpoint=checkpoint, progress=progress)
    final = evaluate(learner.policy, task, episodes=run.final_eval_episodes, deterministic=run.eval_deterministic)
    if tb is not None:
        tb.close()
    record = {
        "schema": RUN_SCHEMA,
        "run": dataclasses.asdict(run),
        "algo": run.algo,
        "task": task.id,
        "demo_task": demo_task.id,
        "seed": run.seed,
        "demos": {"episodes": run.demos, "quality": run.demo_quality, "seed": run.demo_seed,
                  "steps": demos.num_steps, "expert_success": demos.success_rate},
        "learner_config": dataclasses.asdict(learner.config),
        "frames": learner.frames,
        "protagonist_frames": learner.protagonist_frames,
        "iterations": learner.iterations,
        "curve": curve,
        "final": {k: v for k, v in final.to_dict().items() if k != "seeds"},
        "eval": {"deterministic": run.eval_deterministic, "seed_range": "eval_seeds(n) from 1e9",
                 "episodes_per_checkpoint": run.eval_episodes, "final_episodes": run.final_eval_episodes},
        "warnings": dict(learner.warnings),
        "wall_time_s": round(time.time() - start, 2),
        "peak_memory_mb": round(peak_memory_mb(), 1),
        "versions": versions(),
        "git_commit": git_commit(),
        "host": machine(),
    }
    if out_dir is not None:
        learner.save(out_dir / "learner")
        learner.reward.save(out_dir / "reward")
        write_json_atomic(out_dir / "run.json", record, indent=1)
    record["_learner"] = learner
    return record
