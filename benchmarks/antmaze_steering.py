"""AntMaze's expert (the maze planner steering the Ant expert) with each Ant actor snapshot.

AntMaze-UMaze's expert (:class:`pagar_bench.experts.continuous.AntMazeWaypoints`) is only as
good as the Ant actor it steers. This plays it with every snapshot a locomotion training run
left (``runs/experts/ant/actors/ant-<step>.safetensors``), or the files given, on held-out
AntMaze seeds, and prints success rate, episode length and how many episodes ended with the
ant on its back (torso below 0.3: it cannot get up), for each setting of the expert's turn
limit and its noise on a standing ant (``--turn-rate``, ``--unstick-noise``). JSON to
``benchmarks/results/antmaze_steering.json`` (one row per actor and setting; rows of others kept).

    python benchmarks/antmaze_steering.py                                  # every snapshot of runs/experts/ant
    python benchmarks/antmaze_steering.py runs/experts/ant/actors/ant-150000.safetensors --episodes 50
    python benchmarks/antmaze_steering.py ACTOR --episodes 100 --turn-rate 0.1 none --unstick-noise 0.5 0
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


def measure(actor_path: Path, episodes: int, clearance: float, turn_rate: float | None,
            unstick_noise: float) -> dict:
    """AntMazeWaypoints with the actor in ``actor_path`` on the first ``episodes`` held-out seeds."""
    from pagar_bench.acceptance import play_episode
    from pagar_bench.experts.continuous import AntMazeWaypoints
    from pagar_bench.tasks import eval_seeds, spec

    task = spec("PAGAR/AntMaze-UMaze-v0")
    env = task.make()
    with tempfile.TemporaryDirectory() as weights:  # the actor as the package would ship it
        shutil.copyfile(actor_path, Path(weights) / "ant.safetensors")
        shutil.copyfile(actor_path.with_suffix(".json"), Path(weights) / "ant.json")
        expert = AntMazeWaypoints(env, clearance=clearance, weights_dir=weights, turn_rate=turn_rate,
                                  unstick_noise=unstick_noise)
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
            "episodes": episodes, "clearance": clearance, "turn_rate": turn_rate,
            "unstick_noise": unstick_noise, "still_speed": expert.still_speed, "still_steps": expert.still_steps,
            "success_rate": float(np.mean(successes)),
            "mean_length": float(np.mean(lengths)), "flipped": int(np.sum(flipped)),
            "failed_not_flipped": int(np.sum(~np.array(successes) & ~np.array(flipped))),
            "seconds": round(time.perf_counter() - start, 1)}


def turn_rate(text: str) -> float | None:
    """``--turn-rate`` values: a positive number of radians, or ``none``."""
    if text.lower() == "none":
        return None
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"a turn rate is positive (radians per step) or 'none', got {text}")
    return value


def noise_std(text: str) -> float:
    """``--unstick-noise`` values: a standard deviation, at least 0."""
    value = float(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"a noise standard deviation is at least 0, got {text}")
    return value


def main(argv: list[str] | None = None) -> int:
    from pagar_bench.files import load_json_limited, write_json_atomic
    from pagar_bench.provenance import git_commit

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("actors", nargs="*", type=Path, help="Ant actor files (default: every snapshot of --run)")
    parser.add_argument("--run", type=Path, default=ROOT / "runs" / "experts" / "ant")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--clearance", type=float, default=1.0)
    parser.add_argument("--turn-rate", nargs="+", type=turn_rate, default=[None],
                        help="the most the commanded heading turns per step (radians; 'none': no limit); "
                             "several: each is played")
    parser.add_argument("--unstick-noise", nargs="+", type=noise_std, default=[0.5],
                        help="noise on a standing ant's action (0: none); several: each is played")
    args = parser.parse_args(argv)
    actors = [p.resolve() for p in args.actors] or sorted(
        (args.run / "actors").glob("ant-*.safetensors"), key=lambda p: int(re.search(r"-(\d+)\.", p.name)[1]))
    if not actors:
        print(f"no Ant actors given and none in {args.run / 'actors'}", file=sys.stderr)
        return 2
    previous = load_json_limited(OUT)["rows"] if OUT.is_file() else []
    rows = []
    print(f"{'actor':<48} turn rate  unstick  success  length  flipped  other failures")
    for path in actors:
        for rate in args.turn_rate:
            for noise in args.unstick_noise:
                row = {**measure(path, args.episodes, args.clearance, rate, noise), "git_commit": git_commit()}
                rows.append(row)
                print(f"{row['actor']:<48} {str(rate):>9} {noise:8.2f} {row['success_rate']:8.2f} "
                      f"{row['mean_length']:7.1f} {row['flipped']:8d} {row['failed_not_flipped']:15d}")
    # rows from before a setting was recorded played without it (no turn limit, no noise)
    key = lambda r: (r["actor"], r["episodes"], r["clearance"], r.get("turn_rate"),  # noqa: E731
                     r.get("unstick_noise", 0.0))
    keys = {key(r) for r in rows}
    kept = [r for r in previous if key(r) not in keys]
    write_json_atomic(OUT, {"task": "PAGAR/AntMaze-UMaze-v0", "seeds": "held-out evaluation seeds (eval_seeds)",
                            "rows": kept + rows})
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
