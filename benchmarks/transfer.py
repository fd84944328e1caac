"""Reward transfer: does a fresh SB3 PPO learn the task from a saved learned reward alone?

For every reward the quality-bar runs saved (``python benchmarks/sanity.py --preset bar``
writes them to ``benchmarks/results/sanity/artifacts/<run>/reward``) on one task, train SB3 PPO from scratch on
that reward for a fixed budget and judge it by the task's own success predicate on
held-out seeds. Discriminator rewards (GAIL, VAIL, PAGAR-GAIL, PAGAR-VAIL) are retrained
twice: read as trained (the logit, ``log(1-D)-log(D)``) and read as the cost
``log(1-D)`` (see :func:`pagar_bench.retrain.retrain`).

Two controls make the numbers mean something: the task's own (sparse) reward, and a
constant cost of -1 per step, which on a goal task teaches "end the episode" and nothing
else. A learned reward is only informative where it beats the constant cost.

    python benchmarks/transfer.py                      # DoorKey-5x5, 100k frames, 3 seeds
    python benchmarks/transfer.py --table-only         # aggregate what has landed
    # the leaderboard's own rewards (a sweep's artifacts), e.g. DoorKey-6x6's PAGAR ones:
    python benchmarks/transfer.py --task PAGAR/DoorKey-6x6-v0 --artifacts runs/minigrid/artifacts \
        --sources pagar-gail,pagar-vail,constant-cost,env-reward --seeds 2,3,4 --frames 300000

One JSON per retrain in ``benchmarks/results/transfer/`` (finished ones are skipped; one made
with other settings than the command's is refused, not mixed into its table), the
table in ``benchmarks/results/transfer.json`` for DoorKey-5x5 (docs/results.md's first) and in
``transfer_<task>.json`` for any other task. Rewards learned from another demonstration count
than 10 (``--demos 1``) have their own retrains (``..__1demos__..``) and table
(``transfer_<task>_1demos.json``); the two controls use no demonstrations and serve every count.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
SOURCES = ["gail", "vail", "pagar-gail", "pagar-vail", "f-irl", "iq-learn"]
DISCRIMINATORS = {"gail", "vail", "pagar-gail", "pagar-vail"}
CONTROLS = ["env-reward", "constant-cost"]


def _reward_dir(task: str, algo: str, demos: int, seed: int, artifacts: Path | None = None) -> Path:
    """The saved reward of a run: in ``artifacts`` (a sweep's artifacts folder) if given, else
    the quality-bar sweep's artifacts or the older runs/sanity/."""
    name = f"{task.split('/')[-1]}__{algo}__{demos}demos__seed{seed}"
    if artifacts is not None:
        return artifacts / name / "reward"
    for base in (RESULTS / "sanity" / "artifacts", ROOT / "runs" / "sanity"):
        if (base / name / "reward").is_dir():
            return base / name / "reward"
    return RESULTS / "sanity" / "artifacts" / name / "reward"


def plan(task: str, demos: int, seeds: list[int], sources: list[str] | None = None) -> list[dict]:
    cells = []
    for seed in seeds:
        for algo in (SOURCES if sources is None else [a for a in SOURCES if a in sources]):
            for transform in ([None, "log(1-D)"] if algo in DISCRIMINATORS else [None]):
                cells.append({"source": algo, "transform": transform, "seed": seed})
        for control in (CONTROLS if sources is None else [c for c in CONTROLS if c in sources]):
            cells.append({"source": control, "transform": None, "seed": seed})
    return cells


DEFAULT_DEMOS = 10  # the demonstration count the names leave unsaid
CONTROL_UNUSED = ("demos", "artifacts")  # settings a control retrain does not use


def cell_settings(cell: dict, settings: dict) -> dict:
    """The command's settings that apply to ``cell``: a control learns from no demonstrations
    and no saved reward."""
    return {k: v for k, v in settings.items() if not (cell["source"] in CONTROLS and k in CONTROL_UNUSED)}


def cell_name(task: str, cell: dict, demos: int = DEFAULT_DEMOS, normalised: bool = False) -> str:
    """A retrain's file name; a learned reward's says its demonstration count unless it is 10
    (the controls learn from none), and ``__normalised`` where the agent learned from the
    normalised reward."""
    reading = {None: "as-trained", "log(1-D)": "cost"}[cell["transform"]]
    count = "" if cell["source"] in CONTROLS or demos == DEFAULT_DEMOS else f"__{demos}demos"
    return f"{task.split('/')[-1]}__{cell['source']}{count}__{reading}{'__normalised' * normalised}__seed{cell['seed']}"


def table_path(results: Path, task: str, demos: int = DEFAULT_DEMOS, normalised: bool = False) -> Path:
    """Where a task's table goes: ``transfer.json`` for docs/results.md's DoorKey-5x5 (10 demos),
    ``transfer_<task>.json`` otherwise, ``_<n>demos`` added for another count, ``_normalised``
    for an agent that learned from the normalised reward."""
    short = task.split("/")[-1]
    tail = "_normalised" * normalised
    if demos != DEFAULT_DEMOS:
        return results / f"transfer_{short}_{demos}demos{tail}.json"
    return results / (f"transfer{tail}.json" if short == "DoorKey-5x5-v0" else f"transfer_{short}{tail}.json")


def run_cell(task: str, demos: int, frames: int, episodes: int, cell: dict, artifacts: Path | None = None,
             normalize_reward: bool = False) -> dict:
    import gymnasium as gym
    import torch

    from pagar_bench.acceptance import evaluate
    from pagar_bench.retrain import make_sb3_model, normalised_rewards, retrain
    from pagar_bench.tasks import spec, train_seed
    from pagar_bench.vec_env import make_task_vec_env

    torch.set_num_threads(1)
    seed, source = cell["seed"], cell["source"]
    start = time.time()
    if source in CONTROLS:
        t = spec(task)

        class ConstantCost(gym.RewardWrapper):
            def reward(self, reward):
                return -1.0

        make = t.make if source == "env-reward" else (lambda: ConstantCost(t.make()))
        venv = make_task_vec_env([make for _ in range(16)])
        venv.seed(train_seed(seed, 500))  # the stream retrain() uses
        if normalize_reward:  # as retrain() wraps a learned reward
            venv = normalised_rewards(venv)
        model = make_sb3_model("ppo", venv, t, seed)
        model.learn(total_timesteps=frames)
        final = evaluate(model, t, episodes=episodes).to_dict()
        record = {"frames": int(model.num_timesteps), "final": {k: v for k, v in final.items() if k != "seeds"}}
    else:
        source_dir = _reward_dir(task, source, demos, seed, artifacts)
        if not source_dir.is_dir():
            hint = "" if artifacts else ": run `python benchmarks/sanity.py --preset bar` first"
            raise FileNotFoundError(f"{source_dir} is missing{hint}")
        record = retrain(source_dir, task, algo="ppo", frames=frames, seed=seed, eval_episodes=episodes,
                         transform=cell["transform"], normalize_reward=normalize_reward)
        record.pop("_model", None)
        where = source_dir.resolve()
        record["reward"] = str(where.relative_to(ROOT) if where.is_relative_to(ROOT) else where)
    record.update({"task": task, "cell": cell, "wall_time_s": round(time.time() - start, 1)})
    return record


def aggregate(task: str, out_dir: Path, seeds: list[int], demos: int = DEFAULT_DEMOS, normalised: bool = False) -> dict:
    rows = {}
    for cell in plan(task, demos, seeds):
        path = out_dir / f"{cell_name(task, cell, demos, normalised)}.json"
        if not path.is_file():
            continue
        rec = json.loads(path.read_text())
        key = (cell["source"], {None: "as trained", "log(1-D)": "cost log(1-D)"}[cell["transform"]])
        rows.setdefault(key, []).append(rec["final"]["success_rate"])
    table = [{"reward": src, "read as": reading, "seeds": len(v), "success_mean": float(np.mean(v)),
              "success_std": float(np.std(v)), "per_seed": v} for (src, reading), v in rows.items()]
    return {"benchmark": "transfer", "task": task, "rows": table}


def clashes(task: str, out_dir: Path, seeds: list[int], settings: dict) -> list[str]:
    """The finished retrains of the table's cells made with other settings than ``settings``
    (frames, episodes, demos, the rewards' folder; the controls use neither reward nor
    demonstrations): a table of them would mix experiments under one caption."""
    out = []
    for cell in plan(task, settings["demos"], seeds):
        path = out_dir / f"{cell_name(task, cell, settings['demos'], settings['normalize_reward'])}.json"
        if path.is_file():
            # a retrain made before the setting existed learned from the raw reward
            made = {"artifacts": None, "normalize_reward": False, **json.loads(path.read_text()).get("config", {})}
            wanted = cell_settings(cell, settings)
            if any(made.get(k) != v for k, v in wanted.items()):
                out.append(f"{path.name} ({', '.join(f'{k}={made.get(k)!r}' for k in wanted)})")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", default="PAGAR/DoorKey-5x5-v0")
    parser.add_argument("--demos", type=int, default=DEFAULT_DEMOS, help="the demonstration count behind the rewards")
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--frames", type=int, default=100_000, help="PPO frames per retrain")
    parser.add_argument("--episodes", type=int, default=100, help="held-out episodes per retrain")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--sources", help=f"comma-separated subset of {', '.join(SOURCES + CONTROLS)}")
    parser.add_argument("--artifacts", type=Path, help="take the rewards from this sweep artifacts folder "
                        "(e.g. runs/minigrid/artifacts) instead of the quality-bar runs'")
    parser.add_argument("--normalize-reward", action=argparse.BooleanOptionalAction, default=False,
                        help="the fresh agent (and the controls') learns from the reward normalised by its "
                             "discounted return's running std (SB3's VecNormalize, as the transfer metric's "
                             "protocol 2 on MiniGrid); default off, as the tables of docs/results.md were made")
    parser.add_argument("--table-only", action="store_true")
    parser.add_argument("--results", type=Path, default=RESULTS, help="where the JSONs go")
    args = parser.parse_args(argv)
    if args.demos < 1:
        parser.error(f"--demos must be at least 1, got {args.demos}")
    from pagar_bench.files import write_json_atomic

    seeds = [int(s) for s in args.seeds.split(",")]
    out_dir = args.results / "transfer"
    out_dir.mkdir(parents=True, exist_ok=True)
    sources = args.sources.split(",") if args.sources else None
    settings = {"frames": args.frames, "episodes": args.episodes, "demos": args.demos,
                "artifacts": str(args.artifacts) if args.artifacts else None, "normalize_reward": args.normalize_reward}
    clash = clashes(args.task, out_dir, seeds, settings)
    if clash:
        print(f"{out_dir} holds retrains of this table made with other settings than "
              f"{', '.join(f'{k}={v!r}' for k, v in settings.items())}: {'; '.join(clash)}. "
              "Give the settings they were made with, or another --results folder.", file=sys.stderr)
        return 2
    def name(cell: dict) -> str:
        return cell_name(args.task, cell, args.demos, args.normalize_reward)

    todo = [c for c in plan(args.task, args.demos, seeds, sources) if not (out_dir / f"{name(c)}.json").is_file()]
    if not args.table_only and todo:
        print(f"{len(todo)} retrains to do, {args.workers} at a time", flush=True)
        with ProcessPoolExecutor(args.workers) as pool:
            futures = {pool.submit(run_cell, args.task, args.demos, args.frames, args.episodes, c, args.artifacts,
                                   args.normalize_reward): c for c in todo}
            for fut in as_completed(futures):
                cell = futures[fut]
                try:
                    rec = fut.result()
                except FileNotFoundError as e:
                    print(f"skipped {name(cell)}: {e}", flush=True)
                    continue
                rec["config"] = cell_settings(cell, settings)
                write_json_atomic(out_dir / f"{name(cell)}.json", rec, indent=1)
                print(f"{name(cell)}: success {rec['final']['success_rate']:.2f} "
                      f"({rec['wall_time_s']:.0f} s)", flush=True)
    result = aggregate(args.task, out_dir, seeds, args.demos, args.normalize_reward)
    result["config"] = {"frames": args.frames, "episodes": args.episodes, "demos": args.demos, "seeds": seeds,
                        "rewards": str(args.artifacts) if args.artifacts else "the quality-bar runs'",
                        "normalize_reward": args.normalize_reward,
                        "retrainer": "SB3 PPO, pagar_bench.retrain defaults (16 envs, the paper's MiniGrid settings)"
                                     + (", the reward normalised" if args.normalize_reward else ", the raw reward")}
    write_json_atomic(table_path(args.results, args.task, args.demos, args.normalize_reward), result, indent=1)
    print(f"\nfresh SB3 PPO, {args.frames:,} frames on the reward alone, {args.task}; held-out success, mean +- std")
    print(f"{'reward':16s} {'read as':16s} {'success':>14s} {'seeds':>6s}")
    for row in result["rows"]:
        print(f"{row['reward']:16s} {row['read as']:16s} {row['success_mean']:7.2f} +- {row['success_std']:.2f} "
              f"{row['seeds']:6d}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
