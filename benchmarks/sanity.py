"""The learners' quality bar: every algorithm on DoorKey-5x5 and InvertedPendulum.

Runs the grid of the suite (``pagar_bench.tasks.suites``: ``quality-bar``, or
``doorkey6`` / ``hopper`` with ``--preset``) as a sweep (:mod:`pagar_bench.sweep`: one torch
thread per run, two runs at a time by default, resumable) into
``benchmarks/results/sanity/``: one record per run in ``runs/<task>__<algo>__<demos>demos__seed<k>.json``,
the learners' weights and rewards in ``artifacts/`` (not committed). A run whose record is
there is not run again, so the script can be stopped and restarted at will. Then it prints
a table of held-out success rate against frames and plots the curves.

    python benchmarks/sanity.py                       # the quality bar (hours on 2 cores)
    python benchmarks/sanity.py --preset doorkey6     # PAGAR-GAIL vs GAIL on DoorKey-6x6, 1 and 10 demos
    python benchmarks/sanity.py --preset hopper       # every learner on Hopper, 300k frames, 3 seeds
    python benchmarks/sanity.py --table-only          # just aggregate what has landed
    python benchmarks/sanity.py --preset doorkey6 --import-from runs/minigrid --table-only

``--import-from DIR`` copies the finished runs of the preset's grid from another sweep's
results folder (the leaderboard's: doorkey6's cells are cells of its DoorKey-6x6 stage) when
they were made with the settings the preset would use; a cell recorded here already is
replaced by the imported run only when they differ.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "sanity"
PRESETS = {"bar": "quality-bar", "doorkey6": "doorkey6", "hopper": "hopper"}  # preset -> suite


def run_name(task: str, algo: str, demos: int, seed: int) -> str:
    from pagar_bench.records import cell_name

    return cell_name(task, algo, demos, seed)


def load_records() -> list[dict]:
    from pagar_bench.records import load_runs

    records, problems = load_runs(RESULTS / "runs")
    for problem in problems:
        print(f"skipping {problem}", file=sys.stderr)
    return records


def import_runs(source: Path, cells: list, dest: Path = RESULTS) -> int:
    """Copy the records of ``cells`` that ``source/runs`` holds, finished with the cells'
    settings (:func:`pagar_bench.sweep.plan`; a record made otherwise raises), into
    ``dest/runs`` where they are missing or differ; the number copied."""
    from pagar_bench.errors import PagarBenchError
    from pagar_bench.files import atomic_file
    from pagar_bench.sweep import SettingsConflictError, plan, sweep_lock

    try:
        _, done, damaged = plan(source, cells, log=lambda message: None, move=False)
    except SettingsConflictError as err:  # the sweep's advice does not fit an import
        raise PagarBenchError(f"nothing imported from {source}: {err.found}") from None
    for name in damaged:
        print(f"not imported (damaged): {name}", file=sys.stderr)
    copied = 0
    with sweep_lock(Path(dest)):  # not while a sanity sweep writes there
        for cell in done:
            data = (Path(source) / "runs" / f"{cell.name}.json").read_bytes()
            target = Path(dest) / "runs" / f"{cell.name}.json"
            if target.is_file():
                if target.read_bytes() == data:
                    continue
                print(f"replaced by {source}'s run of the same settings: {cell.name}", file=sys.stderr)
            with atomic_file(target) as tmp:
                tmp.write_bytes(data)
            copied += 1
    return copied


def _short(value: float) -> str:
    """A return at its scale: 0.93 on MiniGrid, 2715 on Hopper."""
    return f"{value:.2f}" if abs(value) < 10 else f"{value:.0f}"


def table(records: list[dict]) -> str:
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        groups.setdefault((r["task"], r["algo"], r["demos"]["episodes"]), []).append(r)
    from pagar_bench.tasks.references import normalised_return

    lines = ["| task | algorithm | demos | seeds | frames (all) | protagonist frames | success at 1/4 | at 1/2 | "
             "final (100 ep) | acceptable runs | final return | normalised return |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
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
        returns = [r["final"]["mean_return"] for r in rs]
        # random 0, expert 1 (tasks/reference_returns.json); a task without references: none
        normalised = [normalised_return(task, v) for v in returns]
        norm = "–" if None in normalised else f"{np.mean(normalised):.2f} ± {np.std(normalised):.2f}"
        lines.append(f"| {task} | {algo} | {n_demos} | {len(rs)} | {rs[0]['frames']:,} | {rs[0]['protagonist_frames']:,} | "
                     f"{at(0.25)} | {at(0.5)} | {np.mean(final):.2f} ± {np.std(final):.2f} | {accepted}/{len(rs)} | "
                     f"{_short(float(np.mean(returns)))} | {norm} |")
    return "\n".join(lines)


def plot(records: list[dict], path: Path) -> None:
    """Held-out success against frames: one column per (task, demos), mean over seeds with
    the min-max band; top row all env frames, bottom row protagonist frames only."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    from pagar_bench.tasks.references import normalised_return, reference_returns

    panels = sorted({(r["task"], r["demos"]["episodes"]) for r in records})
    if not panels:
        return
    # a third row, normalised return against env frames, where the tasks have reference returns
    # (a return threshold's success rate hides how far below it a locomotion policy is)
    with_return = all(reference_returns(task) is not None for task, _ in panels)
    rows = 3 if with_return else 2
    fig, axes = plt.subplots(rows, len(panels), figsize=(4.2 * len(panels), 3.2 * rows), squeeze=False)
    algos = sorted({r["algo"] for r in records})
    colors = {a: f"C{i}" for i, a in enumerate(algos)}
    for col, (task, n_demos) in enumerate(panels):
        for algo in algos:
            rs = [r for r in records if r["task"] == task and r["algo"] == algo and r["demos"]["episodes"] == n_demos]
            if not rs:
                continue
            length = min(len(r["curve"]) for r in rs)
            ys = np.array([[p["success_rate"] for p in r["curve"][:length]] for r in rs])
            series = [("frames", ys), ("protagonist_frames", ys)]
            if with_return:
                series.append(("frames", np.array([[normalised_return(task, p["mean_return"]) for p in r["curve"][:length]]
                                                   for r in rs])))
            for row, (key, values) in enumerate(series):
                xs = np.array([p[key] for p in rs[0]["curve"][:length]])
                ax = axes[row][col]
                ax.plot(xs, values.mean(0), color=colors[algo], label=f"{algo} ({len(rs)} seeds)")
                ax.fill_between(xs, values.min(0), values.max(0), color=colors[algo], alpha=0.15)
        for row in range(rows):
            axes[row][col].xaxis.set_major_formatter(
                matplotlib.ticker.FuncFormatter(lambda x, _: f"{x / 1e6:g}M" if x >= 1e6 else f"{x / 1e3:g}k"))
        axes[0][col].set_title(f"{task.split('/')[-1]}, {n_demos} demo{'s' if n_demos > 1 else ''}")
        axes[0][col].set_xlabel("env frames (all policies)")
        axes[1][col].set_xlabel("protagonist frames")
        for row in (0, 1):
            axes[row][col].set_ylim(-0.05, 1.05)
        if with_return:
            axes[2][col].set_xlabel("env frames (all policies)")
    for row in axes[:2]:
        row[0].set_ylabel("held-out success rate")
    if with_return:
        axes[2][0].set_ylabel("normalised return (random 0, expert 1)")
    axes[0][0].legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    from pagar_bench.files import atomic_file

    with atomic_file(path) as tmp:
        fig.savefig(tmp, format="png", dpi=90, metadata={"Software": None})
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    from pagar_bench.protocol import SweepConfig, grid, parse_int_list
    from pagar_bench.sweep import sweep
    from pagar_bench.tasks.suites import suite

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--preset", choices=list(PRESETS), default="bar")
    parser.add_argument("--algos", help="comma-separated subset of the preset's algorithms")
    parser.add_argument("--tasks", help="comma-separated subset of the preset's tasks")
    parser.add_argument("--seeds", help="seeds, e.g. 0-2 (default: the preset's)")
    parser.add_argument("--frames", type=int, help="override every task's frame budget")
    parser.add_argument("--workers", type=int, default=2, help="runs at once (default 2, one per core)")
    parser.add_argument("--table-only", action="store_true", help="aggregate the records that landed, run nothing")
    parser.add_argument("--import-from", type=Path, metavar="DIR",
                        help="first copy the preset's finished runs from this sweep results folder (same settings)")
    args = parser.parse_args(argv)
    preset = suite(PRESETS[args.preset])
    config = SweepConfig(results=str(RESULTS), suite=preset.name, tasks=args.tasks.split(",") if args.tasks else None,
                         algos=args.algos.split(",") if args.algos else None,
                         seeds=parse_int_list(args.seeds, "--seeds") if args.seeds else None, frames=args.frames,
                         workers=args.workers)
    if args.import_from:
        print(f"imported {import_runs(args.import_from, grid(config))} run(s) from {args.import_from}")
    if not args.table_only:
        sweep(config)
    # the table and plot cover every recorded run of the preset, not just this call's subset
    records = [r for r in load_records() if r["task"] in preset.tasks and r["algo"] in preset.algos]
    text = table(records)
    print(text)
    plot(records, ROOT / "benchmarks" / "results" / f"sanity_{args.preset}.png")
    from pagar_bench.files import write_json_atomic

    write_json_atomic(ROOT / "benchmarks" / "results" / f"sanity_{args.preset}.json",
                      {"preset": args.preset, "table_markdown": text, "eval_episodes": preset.eval_episodes,
                       "final_eval_episodes": preset.final_eval_episodes, "runs": [run_name(r["task"], r["algo"],
                       r["demos"]["episodes"], r["seed"]) for r in records]})
    return 0


if __name__ == "__main__":
    sys.exit(main())
