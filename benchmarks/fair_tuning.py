"""PAGAR with a live regret against its base, each tuned with the same budget on seeds the leaderboard never uses.

Under our defaults PAGAR-GAIL's multiplier sits at its ceiling c_max = 0.1 and the regret
moves the reward little (its share of the reward's gradient, logged in every run's
``learner_curve``, is about 7% on average on DoorKey-6x6): PAGAR is then close to GAIL by
construction. This benchmark gives PAGAR-GAIL settings whose regret shapes the reward (a
wider ceiling on c held there by a delta above chance, the regret read on the unclamped
rewards, the authors' two further pair terms) and gives GAIL as many settings of its own
(the discriminator's learning rate and steps), then runs every setting of both on the same seeds (default 100-101), task
(DoorKey-6x6) and demonstration counts (1 and 10), each run one of the leaderboard's pipeline
(:func:`pagar_bench.training.train`, the ``minigrid`` suite's budget and evaluation schedule,
``train_curve`` on) in ``benchmarks/results/fair_tuning/<demos>demos/<algo>/<setting>__seed<k>/``.
A finished run is not run again, a killed one resumes from its checkpoint.

The choice per algorithm: the setting with the largest mean area under the held-out success
curve over every (demonstrations, seed) cell (sample efficiency and final success both count;
the paper's claim is "a higher return sooner"), ties broken by mean final success; a run that
diverged counts as a failed one (0 for both). A run whose record was made with other settings
than the command's (frames, task, overrides) is left out of the table, with a warning. Printed and
written to ``benchmarks/results/fair_tuning/table.json`` with every setting's final success,
area, and PAGAR's mean multiplier and regret gradient share (is the regret live?).

    python benchmarks/fair_tuning.py --jobs 2          # 2 algorithms x 3 settings x 2 demo counts x 2 seeds
    python benchmarks/fair_tuning.py --table-only      # the table of what landed
"""

from __future__ import annotations

import argparse
import dataclasses
import shlex
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "fair_tuning"
TASK = "PAGAR/DoorKey-6x6-v0"
SUITE = "minigrid"
#: what the regret needs to shape the reward: no clamp on the rewards it reads, the authors'
#: windowed terms 3 and 4 (per sample), and c allowed past our ceiling of 0.1; delta above GAIL's
#: chance level 2 ln 2, because with a live regret J_IRL sits near chance (1.25-1.33 in a probe)
#: and a delta of 1.2 would drive c back to its floor: c climbs to c_max and stays there
LIVE = {"regret_clamp": False, "pair_terms": "1+2+3+4", "delta": 1.5}
#: algorithm -> (setting name, overrides): the same number of settings for each, the
#: defaults among them
SETTINGS: dict[str, tuple[tuple[str, dict], ...]] = {
    "pagar-gail": (("defaults", {}),
                   ("live-c1", {**LIVE, "c_max": 1.0}),
                   ("live-c10", {**LIVE, "c_max": 10.0})),
    "gail": (("defaults", {}),
             ("reward_lr-3e-4", {"reward_lr": 3e-4}),
             ("reward_steps-1", {"reward_steps": 1})),
}


def cells(args: argparse.Namespace) -> list[dict]:
    """Every run: (algorithm, setting, demonstrations, seed) with its overrides and folder."""
    return [{"algo": algo, "setting": name, "overrides": overrides, "demos": n, "seed": seed,
             "path": RESULTS / f"{n}demos" / algo / f"{name}__seed{seed}"}
            for algo, settings in SETTINGS.items() for name, overrides in settings
            for n in args.demos for seed in args.seeds]


def run_config(cell: dict, args: argparse.Namespace):
    from pagar_bench.tasks.suites import SUITES
    from pagar_bench.training import RunConfig

    suite = SUITES[SUITE]
    return RunConfig(algo=cell["algo"], task=args.task, demos=cell["demos"], frames=args.frames, seed=cell["seed"],
                     eval_every=suite.eval_every(args.frames), eval_episodes=suite.eval_episodes,
                     final_eval_episodes=suite.final_eval_episodes, train_curve=True, overrides=cell["overrides"])


def run_cell(cell: dict, args: argparse.Namespace) -> dict:
    """Train (or resume) one cell; a run that diverges is recorded as such (its ``run.json``,
    ``final`` null) and returned, so that the other cells carry on."""
    from pagar_bench.errors import DivergedError
    from pagar_bench.files import load_json_limited
    from pagar_bench.training import train

    try:
        record = train(run_config(cell, args), cell["path"], resume=True, tensorboard=False)
    except DivergedError:
        return load_json_limited(cell["path"] / "run.json")
    record.pop("_learner", None)  # the live learner of a run just trained: not needed, not picklable
    return record


def scores(record: dict) -> tuple[float, float]:
    """(final success, area under the held-out curve) of a run; a diverged run failed: 0 and 0."""
    if record.get("status") == "diverged" or record.get("final") is None:
        return 0.0, 0.0
    return record["final"]["success_rate"], float(np.mean([p["success_rate"] for p in record["curve"]]))


def _mean(xs: list[float]) -> float | None:
    return round(float(np.mean(xs)), 4) if xs else None


def table(args: argparse.Namespace, landed: dict[tuple[str, str], list[dict]], argv: list[str]) -> dict:
    """Per algorithm and setting: final success and area per cell, their means, PAGAR's c and
    regret share; and the chosen setting per algorithm (only once every cell of it landed)."""
    expected = len(args.demos) * len(args.seeds)
    rows = []
    for algo, settings in SETTINGS.items():
        for name, overrides in settings:
            recs = landed.get((algo, name), [])
            finals, areas = [scores(r)[0] for r in recs], [scores(r)[1] for r in recs]
            lc = [r.get("learner_curve") or {} for r in recs]
            rows.append({"algo": algo, "setting": name, "overrides": overrides, "runs": len(recs),
                         "diverged": sum(r.get("status") == "diverged" for r in recs),
                         "complete": len(recs) == expected,
                         "cells": [{"demos": r["run"]["demos"], "seed": r["seed"], "final": f, "area": round(a, 4)}
                                   for r, f, a in zip(recs, finals, areas)],
                         "final_mean": _mean(finals), "area_mean": _mean(areas),
                         "multiplier_mean": _mean([v for c in lc for v in c.get("multiplier", [])]),
                         "regret_grad_share_mean": _mean([v for c in lc for v in c.get("regret_grad_share", [])])})
    chosen = {}
    for algo in SETTINGS:
        mine = [r for r in rows if r["algo"] == algo]
        if all(r["complete"] for r in mine):
            best = max(mine, key=lambda r: (r["area_mean"], r["final_mean"]))
            chosen[algo] = {"setting": best["setting"], "overrides": best["overrides"]}
    return {"benchmark": "fair_tuning", "task": args.task, "frames": args.frames, "seeds": args.seeds,
            "demos": args.demos, "settings_per_algorithm": {a: len(s) for a, s in SETTINGS.items()},
            "rule": "largest mean area under the held-out success curve over every (demos, seed) cell; "
                    "ties: largest mean final success",
            "rows": rows, "chosen": chosen,
            "command": shlex.join(["python", "benchmarks/fair_tuning.py", *(a for a in argv if a != "--table-only")])}


def print_table(result: dict) -> None:
    print(f"{result['task']}, {result['frames']:,} env frames a run, demos {result['demos']}, seeds {result['seeds']}")
    print(f"{'algorithm':<11} {'setting':<16} {'runs':>4} {'final':>6} {'area':>6} {'c':>7} {'regret share':>12}")
    fmt = lambda v, spec: "-" if v is None else format(v, spec)  # noqa: E731
    for r in result["rows"]:
        mark = " <- chosen" if result["chosen"].get(r["algo"], {}).get("setting") == r["setting"] else ""
        print(f"{r['algo']:<11} {r['setting']:<16} {r['runs']:>4} {fmt(r['final_mean'], '.2f'):>6} "
              f"{fmt(r['area_mean'], '.2f'):>6} {fmt(r['multiplier_mean'], '.3f'):>7} "
              f"{fmt(r['regret_grad_share_mean'], '.3f'):>12}{mark}")


def main(argv: list[str] | None = None) -> int:
    from pagar_bench.files import load_json_limited, write_json_atomic

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from ablation import parse_grid, run_all  # the grid runners' parts: one process a run, args.jobs at once

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", default=TASK, help=f"task id (default {TASK})")
    p.add_argument("--demos", default="1,10", help="demonstration counts (default 1,10)")
    p.add_argument("--seeds", default="100-101", help="run seeds (default 100-101: not the leaderboard's)")
    p.add_argument("--frames", type=int, help=f"env frames per run (default: the {SUITE} suite's budget)")
    p.add_argument("--jobs", type=int, default=1, help="runs at once (one torch thread each)")
    p.add_argument("--table-only", action="store_true", help="tabulate the runs that landed, run nothing")
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parse_grid(p, argv, SUITE)
    todo = cells(args)
    if not args.table_only:
        run_all(todo, run_cell, args,
                lambda cell: f"{cell['algo']} {cell['setting']} {cell['demos']} demos seed {cell['seed']}")
    landed: dict[tuple[str, str], list[dict]] = {}
    for cell in todo:
        path = cell["path"] / "run.json"
        if path.is_file():
            record = load_json_limited(path)
            made, wanted = record.get("run", {}), dataclasses.asdict(run_config(cell, args))
            if any(made.get(k) != wanted[k] for k in ("task", "frames", "demos", "seed", "overrides")):
                print(f"left out {path}: made with other settings than this command's", file=sys.stderr)
                continue
            landed.setdefault((cell["algo"], cell["setting"]), []).append(record)
    result = table(args, landed, argv)
    RESULTS.mkdir(parents=True, exist_ok=True)
    write_json_atomic(RESULTS / "table.json", result)
    print_table(result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
