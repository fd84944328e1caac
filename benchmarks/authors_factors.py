"""Which of the differences between the PAGAR authors' protocol and ours carry PAGAR-GAIL's gap to GAIL.

From the authors' protocol (``--protocol authors``: their MiniGrid code as settings of our
learners, ``pagar_bench/algorithms/protocols.py``), each factor of
:data:`pagar_bench.algorithms.protocols.FACTORS` (gradient clipping, delta, multiplier bounds,
reward form and clamp, normalisation, reward order) is switched back to ours, one at a time,
for PAGAR-GAIL and for GAIL, on DoorKey-6x6 with 1 and 10 demonstrations, N seeds each
(default 100-109: not the leaderboard's 0-9, so that nothing is chosen on the runs it reports).
A factor that is not one of GAIL's (delta, the multiplier) leaves GAIL's run the authors' one.

Each (variant, algorithm, demonstrations, seed) is one run of the leaderboard's pipeline
(:func:`pagar_bench.training.train`, the ``minigrid-authors`` suite's budget and evaluation
schedule) in ``benchmarks/results/authors_factors/<demos>demos/<variant>/<algo>__seed<k>/``:
a finished run is not run again, a killed one resumes from its checkpoint. Then it prints and
writes (``benchmarks/results/authors_factors/table.json``) P(PAGAR-GAIL > GAIL) with its 95%
CI per variant and demonstration count, read as the leaderboard reads the paper's claims
(:func:`pagar_bench.leaderboard.check_claim`): on the area under the held-out success curve at
equal protagonist frames (the paper's axis), and at equal env frames (ours: the "axis"
factor is the difference between the two columns), and on the final success.

    python benchmarks/authors_factors.py --jobs 2                 # 2 x 7 variants x 2 algorithms x 10 seeds
    python benchmarks/authors_factors.py --table-only             # the table of what landed
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "authors_factors"
TASK = "PAGAR/DoorKey-6x6-v0"
SUITE = "minigrid-authors"
PAIR = ("pagar-gail", "gail")
#: the readings of the table: P(PAGAR-GAIL > GAIL) on ...
READINGS = {"matched_area": "area, equal protagonist frames", "area": "area, equal env frames",
            "final": "final success"}


def variant_slug(name: str) -> str:
    return "authors" if name == "authors" else "ours-" + name.replace(" ", "-")


def cells(args: argparse.Namespace) -> list[dict]:
    """Every run of the table: (variant, algorithm, demonstrations, seed) with its overrides; a
    variant that changes nothing of an algorithm's shares the authors' run (``folder``)."""
    from pagar_bench.algorithms.protocols import FACTORS, switched_to_ours

    out = []
    for n in args.demos:
        for variant in ("authors", *FACTORS):
            for algo in PAIR:
                overrides = {} if variant == "authors" else switched_to_ours(algo, args.task, variant)
                folder = variant_slug(variant if overrides else "authors")
                for seed in args.seeds:
                    out.append({"variant": variant, "algo": algo, "demos": n, "seed": seed, "overrides": overrides,
                                "path": RESULTS / f"{n}demos" / folder / f"{algo}__seed{seed}"})
    return out


def run_config(cell: dict, args: argparse.Namespace):
    from pagar_bench.tasks.suites import SUITES
    from pagar_bench.training import RunConfig

    suite = SUITES[SUITE]
    return RunConfig(algo=cell["algo"], task=args.task, demos=cell["demos"], frames=args.frames, seed=cell["seed"],
                     eval_every=suite.eval_every(args.frames), eval_episodes=suite.eval_episodes,
                     final_eval_episodes=suite.final_eval_episodes, protocol="authors", train_curve=True,
                     overrides=cell["overrides"])


def run_cell(cell: dict, args: argparse.Namespace) -> dict:
    from pagar_bench.training import train

    record = train(run_config(cell, args), cell["path"], resume=True, tensorboard=False)
    record.pop("_learner", None)  # the live learner of a run just trained: not needed, not picklable
    return record


def table(args: argparse.Namespace, records: dict[tuple[int, str], dict], argv: list[str]) -> dict:
    """Per demonstration count and variant: P(PAGAR-GAIL > GAIL) with its CI on each reading."""
    from pagar_bench.leaderboard import check_claim
    from pagar_bench.stats import IMPROVEMENT_REPS
    from pagar_bench.tasks.suites import Claim

    claim = Claim(PAIR[0], PAIR[1], "PAGAR-GAIL reaches a higher success sooner than GAIL", (args.task,),
                  source="the authors' protocol, one factor switched to ours")
    rows = []
    for (n, variant), landed in records.items():
        by_algo = landed["runs"]
        runs = {a: len(by_algo.get(a, {}).get(args.task, [])) for a in PAIR}
        row = {"demos": n, "variant": variant, "runs": runs, "switched": landed["switched"]}
        if all(runs.values()):
            checked = check_claim(claim, by_algo, [args.task], reps=args.reps, seed=0)
            row.update({k: checked[k] for k in READINGS})
            row["matched_protagonist_frames"] = checked["matched_protagonist_frames"][0]
        rows.append(row)
    return {"benchmark": "authors_factors", "task": args.task, "frames": args.frames, "seeds": args.seeds,
            "demos": args.demos, "pair": list(PAIR), "reps": args.reps or IMPROVEMENT_REPS,
            "readings": READINGS, "rows": rows,
            # the command that makes these runs (--table-only only reads them)
            "command": shlex.join(["python", "benchmarks/authors_factors.py",
                                   *(a for a in argv if a != "--table-only")])}


def print_table(result: dict) -> None:
    print(f"P(PAGAR-GAIL > GAIL) on {result['task']}, {result['frames']:,} env frames a run, seeds "
          f"{result['seeds'][0]}-{result['seeds'][-1]}; each row: the authors' protocol with one factor switched to ours")
    head = "".join(f"  {label:<30}" for label in result["readings"].values())
    print(f"{'demos':>5}  {'variant':<24} {'runs':>7}{head}")
    for row in result["rows"]:
        cells_ = "".join(f"  {row[k][0]:.2f} [{row[k][1]:.2f}, {row[k][2]:.2f}]".ljust(32) if k in row else
                         f"  {'-':<30}" for k in result["readings"])
        runs = "/".join(str(row["runs"][a]) for a in result["pair"])
        print(f"{row['demos']:>5}  {row['variant']:<24} {runs:>7}{cells_}")


def main(argv: list[str] | None = None) -> int:
    from pagar_bench.files import load_json_limited, write_json_atomic

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from ablation import parse_grid, run_all  # the grid runners' parts: one process a run, args.jobs at once

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", default=TASK, help=f"task id (default {TASK})")
    p.add_argument("--demos", default="1,10", help="demonstration counts (default 1,10)")
    p.add_argument("--seeds", default="100-109", help="run seeds (default 100-109: not the leaderboard's)")
    p.add_argument("--frames", type=int, help="env frames per run, every policy's (default: the minigrid-authors "
                                              "suite's budget for the task)")
    p.add_argument("--reps", type=int, default=None, help="bootstrap resamples (default: the leaderboard's)")
    p.add_argument("--jobs", type=int, default=1, help="runs at once (one torch thread each)")
    p.add_argument("--table-only", action="store_true", help="tabulate the runs that landed, run nothing")
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parse_grid(p, argv, SUITE)
    todo = cells(args)
    unique = list({str(c["path"]): c for c in todo}.values())  # runs shared by variants, once
    if not args.table_only:
        run_all(unique, run_cell, args,
                lambda cell: f"{cell['demos']} demos {cell['variant']} {cell['algo']} seed {cell['seed']}")
    records: dict[tuple[int, str], dict] = {}  # (demos, variant) -> the settings switched, the runs that landed
    for cell in todo:
        landed = records.setdefault((cell["demos"], cell["variant"]), {"switched": {}, "runs": {}})
        landed["switched"][cell["algo"]] = cell["overrides"]
        path = cell["path"] / "run.json"
        if path.is_file():
            record = load_json_limited(path)
            landed["runs"].setdefault(cell["algo"], {}).setdefault(record["task"], []).append(record)
    result = table(args, records, argv)
    RESULTS.mkdir(parents=True, exist_ok=True)
    write_json_atomic(RESULTS / "table.json", result)
    print_table(result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
