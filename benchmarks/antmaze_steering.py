"""AntMaze's expert (the maze planner steering the Ant expert) with each Ant actor snapshot.

AntMaze-UMaze's expert (:class:`pagar_bench.experts.continuous.AntMazeWaypoints`) is only as
good as the Ant actor it steers. This plays it with every snapshot a locomotion training run
left (``runs/experts/ant/actors/ant-<step>.safetensors``), or the files given, on held-out
AntMaze seeds, and prints success rate, episode length and how many episodes ended with the
ant on its back (torso below 0.3: it cannot get up). JSON to
``benchmarks/results/antmaze_steering.json`` (one row per actor; rows of other actors kept).

    python benchmarks/antmaze_steering.py                                  # every snapshot of runs/experts/ant
    python benchmarks/antmaze_steering.py runs/experts/ant/actors/ant-150000.safetensors --episodes 50
"""

from __future__ import annotations

import argparse
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "antmaze_steering.json"
FLIPPED_BELOW = 0.3  # torso height (m): an ant this low after its last step lies on its back


def measure(actor_path: Path, episodes: int, clearance: float) -> dict:
    """AntMazeWaypoints with the actor in ``actor_path`` on the first ``episodes`` held-out seeds."""
    from pagar_bench.acceptance import play_episode
    from pagar_bench.experts.continuous import AntMazeWaypoints
    from pagar_bench.tasks import eval_seeds, spec

    task = spec("PAGAR/AntMaze-UMaze-v0")
    env = task.make()
    with tempfile.TemporaryDirectory() as weights:  # the actor as the package would ship it
        shutil.copyfile(actor_path, Path(weights) / "ant.safetensors")
        shutil.copyfile(actor_path.with_suffix(".json"), Path(weights) / "ant.json")
        expert = AntMazeWaypoints(env, clearance=clearance, weights_dir=weights)
    successes, lengths, flipped = [], [], []
    start = time.perf_counter()
    for seed in eval_seeds(episodes):
        _, length, info = play_episode(env, expert, seed)
        successes.append(bool(float(info.get("success", 0.0)) > 0.5))
        lengths.append(length)
        flipped.append(bool(expert.torso_height() < FLIPPED_BELOW))
    env.close()
    step = re.search(r"-(\d+)\.safetensors$", actor_path.name)
    return {"actor": str(actor_path.relative_to(ROOT) if actor_path.is_relative_to(ROOT) else actor_path),
            "ant_training_step": int(step[1]) if step else None,
            "ant_card_final_eval": expert.card.get("training", {}).get("evals", [{}])[-1].get("mean_return"),
            "episodes": episodes, "clearance": clearance, "success_rate": float(np.mean(successes)),
            "mean_length": float(np.mean(lengths)), "flipped": int(np.sum(flipped)),
            "failed_not_flipped": int(np.sum(~np.array(successes) & ~np.array(flipped))),
            "seconds": round(time.perf_counter() - start, 1)}


def main(argv: list[str] | None = None) -> int:
    from pagar_bench.files import load_json_limited, write_json_atomic
    from pagar_bench.provenance import git_commit

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("actors", nargs="*", type=Path, help="Ant actor files (default: every snapshot of --run)")
    parser.add_argument("--run", type=Path, default=ROOT / "runs" / "experts" / "ant")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--clearance", type=float, default=1.0)
    args = parser.parse_args(argv)
    actors = [p.resolve() for p in args.actors] or sorted(
        (args.run / "actors").glob("ant-*.safetensors"), key=lambda p: int(re.search(r"-(\d+)\.", p.name)[1]))
    if not actors:
        print(f"no Ant actors given and none in {args.run / 'actors'}", file=sys.stderr)
        return 2
    previous = load_json_limited(OUT)["rows"] if OUT.is_file() else []
    rows = []
    print(f"{'actor':<48} success  length  flipped  other failures")
    for path in actors:
        row = {**measure(path, args.episodes, args.clearance), "git_commit": git_commit()}
        rows.append(row)
        print(f"{row['actor']:<48} {row['success_rate']:7.2f} {row['mean_length']:7.1f} {row['flipped']:8d} "
              f"{row['failed_not_flipped']:15d}")
    keys = {(r["actor"], r["episodes"], r["clearance"]) for r in rows}
    kept = [r for r in previous if (r["actor"], r["episodes"], r["clearance"]) not in keys]
    write_json_atomic(OUT, {"task": "PAGAR/AntMaze-UMaze-v0", "seeds": "held-out evaluation seeds (eval_seeds)",
                            "rows": kept + rows})
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
