"""Is IQ-Learn's weakness its reward or its policy? Train IQ-Learn, then a fresh PPO on its reward.

For each (demonstrations, seed): one IQ-Learn run (``training.train``, into
``benchmarks/results/iq_learn_diagnosis/runs/<name>/``: its record and reward) and then a
fresh SB3 PPO with the paper's MiniGrid settings trained on that reward alone
(``retrain.retrain``), once on the raw reward and once on the reward normalised for it (the
transfer metric's protocol 2), all judged on the same 100 held-out episodes. If PPO solves the task
from IQ-Learn's reward where IQ-Learn's own soft-greedy policy does not, the reward is fine
and the policy read from Q is the bottleneck.

    python benchmarks/iq_learn_diagnosis.py                                     # DoorKey-6x6, seeds 100-101
    python benchmarks/iq_learn_diagnosis.py --demos 10 --seeds 100 --set alpha=0.1 --name alpha0.1
    python benchmarks/iq_learn_diagnosis.py --summary                           # the table of every run so far
    python benchmarks/iq_learn_diagnosis.py --backfill --jobs 2                 # the normalised fresh PPO where missing

Seeds 100 and up: the leaderboard never uses them. Each run is its own process (one torch
thread); ``--jobs 2`` runs two at a time; a run that finished is not run again. Each run's row
lands in its folder (``row.json``) as it finishes; ``--summary`` tabulates every row there is,
by setting (mean over seeds of the final success, the best checkpoint and the curve's mean),
into ``benchmarks/results/iq_learn_diagnosis/summary.json`` and plots their curves
(``curves.png``).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "iq_learn_diagnosis"
DEFAULT_TASK = "PAGAR/DoorKey-6x6-v0"


def one(task: str, demos: int, seed: int, frames: int, retrain_frames: int, overrides: dict, name: str) -> dict:
    import torch

    torch.set_num_threads(1)
    from pagar_bench import training
    from pagar_bench.retrain import retrain
    from pagar_bench.tasks.suites import suite

    grid = suite("minigrid")
    frames = frames or grid.tasks[task]
    retrain_frames = retrain_frames or frames // 2
    run = training.RunConfig(algo="iq-learn", task=task, demos=demos, frames=frames, seed=seed,
                             eval_every=grid.eval_every(frames), eval_episodes=grid.eval_episodes,
                             final_eval_episodes=100, overrides=overrides)
    folder = OUT / "runs" / f"{name}__{task.split('/')[-1]}__{demos}demos__seed{seed}"
    if (folder / "row.json").is_file():  # done: only a measurement it lacks is made
        row = json.loads((folder / "row.json").read_text())
        if (row["overrides"], row["frames"] >= frames, row["fresh_ppo_frames"] >= retrain_frames) != (overrides, True, True):
            raise SystemExit(f"{folder} holds a run of other settings (overrides {row['overrides']}, {row['frames']} "
                             f"frames, a fresh PPO of {row['fresh_ppo_frames']}): give it another --name")
        return backfill(str(folder))
    start = time.perf_counter()
    record = training.train(run, folder, tensorboard=False, resume=True)
    trained = time.perf_counter() - start
    greedy = None
    learner = record.pop("_learner", None)
    if learner is not None:
        from pagar_bench.acceptance import evaluate

        greedy = evaluate(learner.policy, task, episodes=100, deterministic=True).success_rate
    # the raw reward, as every row of the table was made (the transfer metric's protocol 1)
    fresh = retrain(folder / "reward", task, algo="ppo", frames=retrain_frames, seed=seed, eval_episodes=100,
                    out=folder / "retrain", normalize_reward=False)
    fresh.pop("_model", None)
    row = {"task": task, "demos": demos, "seed": seed, "frames": record["frames"], "overrides": overrides,
            "iq_learn_success": record["final"]["success_rate"], "iq_learn_greedy_success": greedy,
            "iq_learn_curve": [(p["frames"], p["success_rate"]) for p in record["curve"]],
            "fresh_ppo_frames": fresh["frames"], "fresh_ppo_success": fresh["final"]["success_rate"],
            "name": name, "train_s": round(trained, 1)}
    from pagar_bench.files import write_json_atomic

    write_json_atomic(folder / "row.json", row)
    return backfill(str(folder))


def backfill(folder: str) -> dict:
    """A finished run's row with its fresh PPO on the normalised reward too (the transfer
    metric's protocol 2: ``retrain``'s MiniGrid default), measured once into
    ``retrain-normalised/`` if the row lacks it; the row, written back."""
    import torch

    torch.set_num_threads(1)
    from pagar_bench.files import write_json_atomic
    from pagar_bench.retrain import retrain

    folder_ = Path(folder)
    row = json.loads((folder_ / "row.json").read_text())
    if row.get("fresh_ppo_normalised_success") is None:
        fresh = retrain(folder_ / "reward", row["task"], algo="ppo", frames=row["fresh_ppo_frames"], seed=row["seed"],
                        eval_episodes=100, out=folder_ / "retrain-normalised", normalize_reward=True)
        row["fresh_ppo_normalised_success"] = fresh["final"]["success_rate"]
        write_json_atomic(folder_ / "row.json", row)
    return row


def summary() -> list[dict]:
    """Every finished run's row, grouped by setting name and demonstrations."""
    rows = [json.loads(p.read_text()) for p in sorted((OUT / "runs").glob("*/row.json"))]
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["name"], r["task"], r["demos"]), []).append(r)
    out = []
    # by task, more demonstrations first, the defaults first
    for (name, task, demos), rs in sorted(groups.items(), key=lambda g: (g[0][1], -g[0][2], g[0][0] != "default", g[0][0])):
        curves = [[s for _, s in r["iq_learn_curve"][1:]] for r in rs]
        out.append({"name": name, "task": task, "demos": demos, "seeds": [r["seed"] for r in rs],
                    "overrides": rs[0]["overrides"],
                    "final": [r["iq_learn_success"] for r in rs], "best": [max(c) for c in curves],
                    "curve_mean": [round(sum(c) / len(c), 3) for c in curves],
                    "fresh_ppo": [r["fresh_ppo_success"] for r in rs],
                    # None where a row has no such measurement yet (--backfill)
                    "fresh_ppo_normalised": [r.get("fresh_ppo_normalised_success") for r in rs],
                    "curve_frames": [f for f, _ in rs[0]["iq_learn_curve"]],
                    "curve": [round(sum(r["iq_learn_curve"][i][1] for r in rs) / len(rs), 3)
                              for i in range(min(len(r["iq_learn_curve"]) for r in rs))]})
    return out


def plot(table: list[dict], path: Path) -> None:
    """Held-out success against frames, one panel per task and demonstrations, one line per
    setting (the mean over its seeds)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = sorted({(t["task"], t["demos"]) for t in table})
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4), squeeze=False)
    for ax, (task, demos) in zip(axes[0], panels):
        for t in (t for t in table if (t["task"], t["demos"]) == (task, demos)):
            frames = t["curve_frames"][:len(t["curve"])]
            ax.plot([f / 1e3 for f in frames], t["curve"], marker=".",
                    label=f"{t['name']} ({len(t['seeds'])} seed{'s' if len(t['seeds']) > 1 else ''})")
        ax.set(title=f"{task.split('/')[-1]}, {demos} demo{'s' if demos > 1 else ''}", xlabel="env frames (k)",
               ylabel="held-out success (mean over seeds)", ylim=(-0.02, 1.02))
        ax.axhline(0.9, color="grey", lw=0.8, ls="--")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default=DEFAULT_TASK)
    parser.add_argument("--demos", type=int, nargs="+", default=[10, 1])
    parser.add_argument("--seeds", type=int, nargs="+", default=[100, 101])
    parser.add_argument("--frames", type=int, help="IQ-Learn's frames (default: the minigrid board's budget for the task)")
    parser.add_argument("--retrain-frames", type=int,
                        help="the fresh PPO's frames (default: half the task's budget, 300k on DoorKey-6x6)")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")
    parser.add_argument("--name", default="default")
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--summary", action="store_true", help="tabulate the finished runs and stop")
    parser.add_argument("--backfill", action="store_true",
                        help="measure the fresh PPO on the normalised reward for every finished run that lacks it")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    from pagar_bench.files import write_json_atomic

    if args.summary:
        table = summary()
        print(f"{'setting':<22} {'demos':>5} {'seeds':<10} {'final (mean)':>12} {'best (mean)':>11} "
              f"{'curve mean':>10} {'fresh PPO':>9}")
        for t in table:
            mean = lambda xs: sum(xs) / len(xs)  # noqa: E731
            print(f"{t['name']:<22} {t['demos']:>5} {','.join(map(str, t['seeds'])):<10} {mean(t['final']):>12.2f} "
                  f"{mean(t['best']):>11.2f} {mean(t['curve_mean']):>10.2f} {mean(t['fresh_ppo']):>9.2f}")
        write_json_atomic(OUT / "summary.json", {"benchmark": "iq_learn_diagnosis", "rows": table})
        plot(table, OUT / "curves.png")
        print(f"wrote {OUT / 'summary.json'} and {OUT / 'curves.png'}")
        return 0
    if args.backfill:
        todo = [str(p.parent) for p in sorted((OUT / "runs").glob("*/row.json"))
                if json.loads(p.read_text()).get("fresh_ppo_normalised_success") is None]
        print(f"{len(todo)} run(s) without the normalised fresh PPO, {args.jobs} at a time", flush=True)
        with mp.get_context("spawn").Pool(args.jobs, maxtasksperchild=1) as pool:
            for row in pool.imap_unordered(backfill, todo):
                print(f"{row['name']} {row['task']} {row['demos']} demos seed {row['seed']}: fresh PPO raw "
                      f"{row['fresh_ppo_success']:.2f}, normalised {row['fresh_ppo_normalised_success']:.2f}", flush=True)
        return 0
    from pagar_bench.cli import _parse_overrides

    overrides = _parse_overrides(args.set, "iq-learn")  # typed by IQLearnConfig
    jobs = [(args.task, d, s, args.frames, args.retrain_frames, overrides, args.name)
            for d in args.demos for s in args.seeds]
    with mp.get_context("spawn").Pool(args.jobs, maxtasksperchild=1) as pool:
        rows = pool.starmap(one, jobs)
    print(f"{'demos':>5} {'seed':>5} {'IQ-Learn (sampled)':>18} {'IQ-Learn (greedy)':>17} {'fresh PPO':>10}")
    for r in rows:
        print(f"{r['demos']:>5} {r['seed']:>5} {r['iq_learn_success']:>18.2f} "
              f"{r['iq_learn_greedy_success'] if r['iq_learn_greedy_success'] is not None else float('nan'):>17.2f} "
              f"{r['fresh_ppo_success']:>10.2f}")
    from pagar_bench.provenance import git_commit, versions

    # one log per invocation; another task's beside the default task's, not over it
    task_part = "" if args.task == DEFAULT_TASK else f"__{args.task.split('/')[-1]}"
    out = OUT / f"{args.name}{task_part}.json"
    write_json_atomic(out, {"benchmark": "iq_learn_diagnosis", "config": vars(args), "rows": rows,
                            "git_commit": git_commit(), "versions": versions()})
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
