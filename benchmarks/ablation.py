"""Ablations: one learner's settings against its defaults, same task, budget and seeds.

Each variant is a name and ``--set``-style overrides of the learner's config; each (variant,
seed) is one run of the leaderboard's pipeline (:func:`pagar_bench.training.train`, the
leaderboard's evaluation settings) in ``benchmarks/results/ablation/<name>/<variant>__seed<k>/``.
A finished run is not run again, a killed one resumes from its checkpoint. Then it prints
held-out success against frames per variant (mean over seeds) and writes the table to
``benchmarks/results/ablation/<name>.json``, atomically. Use seeds the leaderboard does not
(it runs 0-9), so that no setting is chosen on the runs it reports.

    # two of PAGAR-GAIL's known properties (docs/algorithms/pagar.md), with 1 demo:
    python benchmarks/ablation.py --name pagar-gail-doorkey6-1demo --algo pagar-gail \\
        --task PAGAR/DoorKey-6x6-v0 --demos 1 --frames 600000 --seeds 100-104 --variant default \\
        --variant single-entropy:off_policy_entropy=false --variant unclamped-regret:regret_clamp=false \\
        --variant shared-reward:policy_reward=discriminator --variant reward-first:reward_first=true \\
        --reference gail
    python benchmarks/ablation.py --name pagar-gail-doorkey6-1demo ... --table-only   # aggregate what landed

``--reference ALGO`` adds that learner with its defaults on the same seeds (a baseline to read
the variants against).
"""

from __future__ import annotations

import argparse
import shlex
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Callable

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "ablation"


def parse_variant(text: str) -> tuple[str, list[str]]:
    """``name`` or ``name:field=value,field=value`` -> (name, ["field=value", ...])."""
    name, _, rest = text.partition(":")
    if not name or "__" in name or "/" in name:
        raise SystemExit(f"--variant {text!r}: a name (no '/' or '__') then optionally ':field=value,...'")
    return name, [p for p in rest.split(",") if p]


def cells(args: argparse.Namespace) -> list[dict]:
    from pagar_bench.cli import _parse_overrides

    out = []
    for name, pairs in args.variants:
        overrides = _parse_overrides(pairs, args.algo)
        out += [{"variant": name, "algo": args.algo, "overrides": overrides, "seed": s} for s in args.seeds]
    if args.reference:
        out += [{"variant": f"{args.reference} (reference)", "algo": args.reference, "overrides": {}, "seed": s}
                for s in args.seeds]
    return out


def run_config(cell: dict, args: argparse.Namespace):
    from pagar_bench.training import RunConfig

    return RunConfig(algo=cell["algo"], task=args.task, demos=args.demos, frames=args.frames, seed=cell["seed"],
                     eval_every=args.eval_every, eval_episodes=args.eval_episodes, final_eval_episodes=100,
                     overrides=cell["overrides"])


def stale_settings(record: dict, cell: dict, args: argparse.Namespace) -> dict:
    """The learner settings on which a finished run differs from what its cell trains with
    now (a default changed since it was made): ``{"learner.k": (recorded, now)}``."""
    from pagar_bench.protocol import learner_diff

    return learner_diff(record, run_config(cell, args))


def run_cell(cell: dict, args: argparse.Namespace) -> dict:
    from pagar_bench.training import train

    out = RESULTS / args.name / f"{cell['variant'].split(' ')[0]}__seed{cell['seed']}"
    record = train(run_config(cell, args), out, resume=True)
    record.pop("_learner", None)  # the live learner of a run just trained: not needed, not picklable
    return record


def parse_grid(p: argparse.ArgumentParser, argv: list[str], suite: str) -> argparse.Namespace:
    """``argv`` parsed by a grid runner's parser ``p`` (``--task``, ``--demos``, ``--seeds``,
    ``--frames``; ``benchmarks/authors_factors.py`` and ``fair_tuning.py``): the demonstration
    counts and seeds as lists, the frames by default ``suite``'s budget for the task (a usage
    error where it has none)."""
    from pagar_bench.protocol import parse_int_list
    from pagar_bench.tasks.suites import SUITES

    args = p.parse_args(argv)
    args.demos = parse_int_list(args.demos, "--demos")
    args.seeds = parse_int_list(args.seeds, "--seeds")
    args.frames = args.frames or SUITES[suite].tasks.get(args.task)
    if not args.frames:
        p.error(f"--frames: the {suite} suite has no budget for {args.task}")
    return args


def run_all(todo: list[dict], run: Callable[[dict, argparse.Namespace], dict], args: argparse.Namespace,
            label: Callable[[dict], str]) -> None:
    """``run(cell, args)`` for each of ``todo``, ``args.jobs`` at once (processes), printing each
    cell's ``label`` and final success as it lands (``benchmarks/authors_factors.py`` too)."""
    def done(cell: dict, record: dict) -> None:
        final = record.get("final")
        print(f"done {label(cell)}: " + (f"final success {final['success_rate']:.2f}" if final else
                                         f"{record.get('status', 'no final verdict')}"), flush=True)

    if args.jobs == 1:
        for cell in todo:
            done(cell, run(cell, args))
    else:
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            futures = {pool.submit(run, cell, args): cell for cell in todo}
            for future in as_completed(futures):
                done(futures[future], future.result())


def table(args: argparse.Namespace, records: dict[str, list[dict]], argv: list[str],
          stale: dict[str, dict]) -> dict:
    """Per variant: final success per seed, mean success at each evaluation, its area; and
    (``made_with``) the learner settings its runs had where today's defaults differ."""
    rows = []
    for variant, recs in records.items():
        finals = [r["final"]["success_rate"] for r in recs]
        frames = [p["frames"] for p in recs[0]["curve"]] if recs else []
        curve = [float(np.mean([r["curve"][i]["success_rate"] for r in recs if len(r["curve"]) > i]))
                 for i in range(len(frames))]
        rows.append({"variant": variant, "algo": recs[0]["algo"] if recs else None,
                     "overrides": recs[0]["run"]["overrides"] if recs else None,
                     "made_with": {k.removeprefix("learner."): have for k, (have, _) in stale.get(variant, {}).items()},
                     "runs": len(recs), "seeds": [r["seed"] for r in recs],
                     "final_success": finals, "final_mean": float(np.mean(finals)) if finals else None,
                     "curve_frames": frames, "curve_mean_success": curve,
                     "area_under_curve": float(np.mean(curve)) if curve else None,
                     "protagonist_frames": recs[0]["protagonist_frames"] if recs else None})
    return {"benchmark": "ablation", "name": args.name, "algo": args.algo, "task": args.task, "demos": args.demos,
            "frames": args.frames, "seeds": args.seeds, "rows": rows,
            # the command that makes these runs (--table-only only reads them)
            "command": shlex.join(["python", "benchmarks/ablation.py", *(a for a in argv if a != "--table-only")])}


def main(argv: list[str] | None = None) -> int:
    from pagar_bench.files import load_json_limited, write_json_atomic
    from pagar_bench.protocol import parse_int_list

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--name", required=True, help="the ablation's folder and JSON name")
    p.add_argument("--algo", required=True)
    p.add_argument("--task", required=True)
    p.add_argument("--demos", type=int, default=10)
    p.add_argument("--frames", type=int, required=True, help="env frames per run, every interaction counted")
    p.add_argument("--seeds", default="100-104", help="run seeds (default 100-104: not the leaderboard's)")
    p.add_argument("--variant", action="append", dest="variant_texts", default=[],
                   help="name[:field=value,...]; repeat (default: 'default' alone)")
    p.add_argument("--reference", help="another algorithm, with its defaults, on the same seeds")
    p.add_argument("--eval-every", type=int, default=50_000)
    p.add_argument("--eval-episodes", type=int, default=30)
    p.add_argument("--jobs", type=int, default=1, help="runs at once (one torch thread each)")
    p.add_argument("--table-only", action="store_true", help="aggregate the runs that landed, run nothing")
    argv = sys.argv[1:] if argv is None else list(argv)
    args = p.parse_args(argv)
    args.seeds = parse_int_list(args.seeds, "--seeds")
    args.variants = [parse_variant(t) for t in (args.variant_texts or ["default"])]
    todo = cells(args)
    if not args.table_only:
        run_all(todo, run_cell, args, lambda cell: f"{cell['variant']} seed {cell['seed']}")
    records: dict[str, list[dict]] = {}
    stale: dict[str, dict] = {}
    for cell in todo:
        path = RESULTS / args.name / f"{cell['variant'].split(' ')[0]}__seed{cell['seed']}" / "run.json"
        records.setdefault(cell["variant"], [])
        if path.is_file():
            record = load_json_limited(path)
            records[cell["variant"]].append(record)
            # a run made before a default changed: the table says what it was made with
            stale.setdefault(cell["variant"], {}).update(stale_settings(record, cell, args))
    result = table(args, records, argv, stale)
    write_json_atomic(RESULTS / f"{args.name}.json", result)
    print(f"{args.algo} on {args.task}, {args.demos} demos, {args.frames:,} frames, seeds {args.seeds}")
    print(f"{'variant':<28} {'runs':>4} {'final (mean)':>12}  final per seed; mean success at each evaluation")
    for row in result["rows"]:
        if row["made_with"]:
            print(f"  ({row['variant']}: made with {row['made_with']}, today's defaults differ)")
        mean = "-" if row["final_mean"] is None else f"{row['final_mean']:.2f}"
        print(f"{row['variant']:<28} {row['runs']:>4} {mean:>12}  {row['final_success']}; "
              + " ".join(f"{v:.2f}" for v in row["curve_mean_success"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
