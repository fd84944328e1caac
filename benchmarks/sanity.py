"""The learners' quality bar: every algorithm on DoorKey-5x5 and InvertedPendulum.

Runs the grid (task x algorithm x seed, 10 optimal demos) with ``pagar_bench.training``,
two runs at a time (one torch thread each), and prints a table of held-out success rate
against frames. Each finished run's record is written atomically to
``benchmarks/results/sanity/<task>__<algo>__<demos>demos__seed<k>.json``; a run whose
record is there is not run again, so the script can be stopped and restarted at will.
The learners' weights and rewards go to ``runs/sanity/`` (not committed).

    python benchmarks/sanity.py                       # the quality bar (hours on 2 cores)
    python benchmarks/sanity.py --preset doorkey6     # PAGAR-GAIL vs GAIL on DoorKey-6x6, 1 and 10 demos
    python benchmarks/sanity.py --table-only          # just aggregate what has landed
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "sanity"
RUNS = ROOT / "runs" / "sanity"

PRESETS = {
    "bar": {
        "algos": ["pagar-gail", "pagar-vail", "gail", "vail", "iq-learn", "f-irl"],
        "tasks": {"PAGAR/DoorKey-5x5-v0": 150_000, "PAGAR/InvertedPendulum-v0": 200_000},
        "demos": [10],
        "seeds": [0, 1, 2],
    },
    "doorkey6": {
        "algos": ["pagar-gail", "gail"],
        "tasks": {"PAGAR/DoorKey-6x6-v0": 600_000},
        "demos": [1, 10],
        "seeds": [0, 1, 2],
    },
}


def run_name(task: str, algo: str, demos: int, seed: int) -> str:
    return f"{task.split('/')[-1]}__{algo}__{demos}demos__seed{seed}"


def _run_one(task: str, algo: str, demos: int, seed: int, frames: int) -> str:
    import torch

    from pagar_bench.files import write_json_atomic
    from pagar_bench.training import RunConfig, train

    torch.set_num_threads(1)
    name = run_name(task, algo, demos, seed)
    run = RunConfig(algo=algo, task=task, demos=demos, frames=frames, seed=seed,
                    eval_every=max(frames // 12, 1), eval_episodes=30, final_eval_episodes=100)
    record = train(run, RUNS / name, tensorboard=False)
    record.pop("_learner", None)
    write_json_atomic(RESULTS / f"{name}.json", record, indent=1)
    return name


def load_records() -> list[dict]:
    out = []
    for path in sorted(RESULTS.glob("*.json")):
        try:
            out.append(json.loads(path.read_text()))
        except json.JSONDecodeError:
            print(f"skipping unreadable {path}", file=sys.stderr)
    return out


def table(records: list[dict]) -> str:
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        groups.setdefault((r["task"], r["algo"], r["demos"]["episodes"]), []).append(r)
    lines = ["| task | algorithm | demos | seeds | frames (all) | protagonist frames | success at 1/4 | at 1/2 | final (100 ep) | acceptable runs |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for (task, algo, n_demos), rs in sorted(groups.items()):
        def at(frac: float) -> str:
            vals = []
            for r in rs:
                target = frac * r["run"]["frames"]
                point = min(r["curve"], key=lambda p: abs(p["frames"] - target))
                vals.append(point["success_rate"])
            return f"{np.mean(vals):.2f}"
        final = [r["final"]["success_rate"] for r in rs]
        accepted = sum(r["final"]["acceptable"] for r in rs)
        lines.append(f"| {task} | {algo} | {n_demos} | {len(rs)} | {rs[0]['frames']:,} | {rs[0]['protagonist_frames']:,} | "
                     f"{at(0.25)} | {at(0.5)} | {np.mean(final):.2f} ± {np.std(final):.2f} | {accepted}/{len(rs)} |")
    return "\n".join(lines)


def plot(records: list[dict], path: Path) -> None:
    """Held-out success against frames: one column per (task, demos), mean over seeds with
    the min-max band; top row all env frames, bottom row protagonist frames only."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    panels = sorted({(r["task"], r["demos"]["episodes"]) for r in records})
    if not panels:
        return
    fig, axes = plt.subplots(2, len(panels), figsize=(4.2 * len(panels), 6.4), squeeze=False, sharey=True)
    algos = sorted({r["algo"] for r in records})
    colors = {a: f"C{i}" for i, a in enumerate(algos)}
    for col, (task, n_demos) in enumerate(panels):
        for algo in algos:
            rs = [r for r in records if r["task"] == task and r["algo"] == algo and r["demos"]["episodes"] == n_demos]
            if not rs:
                continue
            length = min(len(r["curve"]) for r in rs)
            ys = np.array([[p["success_rate"] for p in r["curve"][:length]] for r in rs])
            for row, key in enumerate(("frames", "protagonist_frames")):
                xs = np.array([p[key] for p in rs[0]["curve"][:length]])
                ax = axes[row][col]
                ax.plot(xs, ys.mean(0), color=colors[algo], label=f"{algo} ({len(rs)} seeds)")
                ax.fill_between(xs, ys.min(0), ys.max(0), color=colors[algo], alpha=0.15)
        for row in (0, 1):
            axes[row][col].xaxis.set_major_formatter(
                matplotlib.ticker.FuncFormatter(lambda x, _: f"{x / 1e6:g}M" if x >= 1e6 else f"{x / 1e3:g}k"))
        axes[0][col].set_title(f"{task.split('/')[-1]}, {n_demos} demo{'s' if n_demos > 1 else ''}")
        axes[0][col].set_xlabel("env frames (all policies)")
        axes[1][col].set_xlabel("protagonist frames")
    for row in axes:
        row[0].set_ylabel("held-out success rate")
    axes[0][0].legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    from pagar_bench.files import atomic_file

    with atomic_file(path) as tmp:
        fig.savefig(tmp, format="png", dpi=90, metadata={"Software": None})
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--preset", choices=list(PRESETS), default="bar")
    parser.add_argument("--algos", help="comma-separated subset of the preset's algorithms")
    parser.add_argument("--tasks", help="comma-separated subset of the preset's tasks")
    parser.add_argument("--seeds", help="comma-separated seeds (default: the preset's)")
    parser.add_argument("--frames", type=int, help="override every task's frame budget")
    parser.add_argument("--workers", type=int, default=2, help="runs at once (default 2, one per core)")
    parser.add_argument("--table-only", action="store_true", help="aggregate the records that landed, run nothing")
    args = parser.parse_args(argv)
    preset = PRESETS[args.preset]
    algos = args.algos.split(",") if args.algos else preset["algos"]
    seeds = [int(s) for s in args.seeds.split(",")] if args.seeds else preset["seeds"]
    todo = []
    tasks = {t: f for t, f in preset["tasks"].items() if not args.tasks or t in args.tasks.split(",")}
    for task, frames in tasks.items():
        for algo in algos:
            for n_demos in preset["demos"]:
                for seed in seeds:
                    if not (RESULTS / f"{run_name(task, algo, n_demos, seed)}.json").is_file():
                        todo.append((task, algo, n_demos, seed, args.frames or frames))
    if not args.table_only and todo:
        print(f"{len(todo)} runs to do, {args.workers} at a time", flush=True)
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            futures = {pool.submit(_run_one, *job): job for job in todo}
            for i, fut in enumerate(as_completed(futures), 1):
                job = futures[fut]
                try:
                    print(f"[{i}/{len(todo)}] done {fut.result()}", flush=True)
                except Exception as e:  # one failed run must not lose the others
                    print(f"[{i}/{len(todo)}] FAILED {job}: {type(e).__name__}: {e}", flush=True)
    # the table and plot cover every recorded run of the preset, not just this call's subset
    records = [r for r in load_records() if r["task"] in preset["tasks"] and r["algo"] in preset["algos"]]
    text = table(records)
    print(text)
    plot(records, ROOT / "benchmarks" / "results" / f"sanity_{args.preset}.png")
    from pagar_bench.files import write_json_atomic

    write_json_atomic(ROOT / "benchmarks" / "results" / f"sanity_{args.preset}.json",
                      {"preset": args.preset, "table_markdown": text, "runs": [run_name(r["task"], r["algo"],
                       r["demos"]["episodes"], r["seed"]) for r in records]})
    return 0


if __name__ == "__main__":
    sys.exit(main())
