"""IQ-Learn's training frames/s: the authors' settings against our fast defaults.

Each measurement trains ``IQLearn(task, demos=10, seed=0)`` with one preset in a fresh
process (one torch thread), one at a time: a warm-up past ``learning_starts``, then
``--frames`` timed frames. Both wall-clock and CPU-time rates are reported: on a shared
machine the wall rate says as much about the neighbours as about the code, the CPU rate
(``time.process_time``) is what the run itself spent.

- ``authors``: one env, one update of 32 + 32 (MiniGrid) or 256 + 256 (MuJoCo) per frame;
- ``fast``: the default (``IQLearnConfig.for_task``; see ``docs/algorithms/iq_learn.md``);
- ``--before REF``: the default IQ-Learn of git revision REF (e.g. the commit before the
  speed work), run from a temporary worktree of this repository.

    python benchmarks/iq_learn_throughput.py                    # writes benchmarks/results/iq_learn_throughput.json
    python benchmarks/iq_learn_throughput.py --before 7cbfe34   # adds the old code's default
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "benchmarks" / "results" / "iq_learn_throughput.json"
TASKS = ("PAGAR/DoorKey-6x6-v0", "PAGAR/InvertedPendulum-v0")

# what a measurement runs, in whatever checkout is first on sys.path: (task, preset or None, frames)
_MEASURE = """
import json, sys, time
import torch
torch.set_num_threads(1)
import pagar_bench  # noqa: F401
from pagar_bench.algorithms.iq_learn import IQLearn, IQLearnConfig
from pagar_bench.tasks import spec
task, preset, frames = sys.argv[1], sys.argv[2], int(sys.argv[3])
config = None if preset == "default" else IQLearnConfig.for_task(spec(task), preset=preset)
learner = IQLearn(task, demos=10, seed=0, config=config)
learner.learn(learner.config.learning_starts + 2048)  # warm-up: the replay filled, updates running
before = learner.frames
wall, cpu = time.perf_counter(), time.process_time()
learner.learn(before + frames)
wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
done = learner.frames - before
c = learner.config
print(json.dumps({"frames": done, "wall_s": wall, "cpu_s": cpu, "frames_per_s": done / wall,
                  "frames_per_cpu_s": done / cpu, "n_envs": c.n_envs, "batch_size": c.batch_size,
                  "gradient_steps": c.gradient_steps, "train_freq": c.train_freq}))
"""


def measure(checkout: Path, task: str, preset: str, frames: int) -> dict:
    """One measurement in a fresh interpreter that imports the code of ``checkout``."""
    env = {**os.environ, "PYTHONPATH": str(checkout), "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", _MEASURE, task, preset, str(frames)], cwd=checkout, env=env,
                         capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"{task} {preset} in {checkout} failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--tasks", nargs="+", default=list(TASKS))
    parser.add_argument("--frames", type=int, default=16_384, help="timed frames per MiniGrid measurement")
    parser.add_argument("--continuous-frames", type=int, default=2048, help="timed frames per MuJoCo measurement")
    parser.add_argument("--before", metavar="REF", help="also measure the default IQ-Learn of this git revision")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args(argv)
    from pagar_bench.files import write_json_atomic
    from pagar_bench.provenance import git_commit, machine, versions

    rows: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        checkouts = [("authors", ROOT, "authors"), ("fast (default)", ROOT, "fast")]
        if args.before:
            worktree = Path(tmp) / "before"
            subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(worktree), args.before],
                           check=True, capture_output=True)
            checkouts.insert(0, (f"before ({args.before}, its default)", worktree, "default"))
        try:
            for task in args.tasks:
                frames = args.frames if "DoorKey" in task or "MiniGrid" in task else args.continuous_frames
                for label, checkout, preset in checkouts:
                    name = f"{task} {label}"
                    rows[name] = {"task": task, "preset": label, **measure(checkout, task, preset, frames)}
                    r = rows[name]
                    print(f"{name:60s} {r['frames_per_s']:8,.0f} /s wall {r['frames_per_cpu_s']:8,.0f} /s cpu",
                          flush=True)
        finally:
            if args.before:
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(worktree)],
                               check=False, capture_output=True)
    print(f"\n{'measurement':60s} {'frames/s':>10s} {'per cpu-s':>10s} {'envs':>5s} {'batch':>6s}")
    for name, r in rows.items():
        print(f"{name:60s} {r['frames_per_s']:10,.0f} {r['frames_per_cpu_s']:10,.0f} {r['n_envs']:5d} "
              f"{r['batch_size']:6d}")
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    write_json_atomic(args.out, {"benchmark": "iq_learn_throughput", "rows": rows,
                                 "config": {**vars(args), "out": str(args.out)}, "load_average_after": load,
                                 "versions": versions(), "git_commit": git_commit(), "machine": machine(),
                                 "when": time.strftime("%Y-%m-%dT%H:%M:%S")})
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
