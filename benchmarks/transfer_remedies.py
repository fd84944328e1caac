"""Which remedy makes a saved reward train a fresh agent? Each variant trains, then a fresh PPO on its reward.

A variant is an algorithm and settings with a name (``--algo pagar-gail --set reward_ensemble=5
--name pagar-gail_ens5``). For each seed: one run (``training.train`` with the ``minigrid``
suite's budget and evaluation schedule for the task, into ``<out>/runs/<name>__<task>__<demos>demos__seed<seed>/``:
its record, learner and reward), then the transfer metric on its saved reward
(``transfer.measure``: a fresh SB3 PPO with the paper's MiniGrid settings on the reward alone,
for the run's protagonist frames, judged on 100 held-out episodes), once in the reading the
reward's card recommends and once in each other reading of its kind (a discriminator's three
transforms, AIRL's ``g`` and ``f``; an ensemble's are its base kind's). The remedies and their
settings: ``docs/algorithms/gail.md`` ("Remedies for transfer") and ``docs/algorithms/airl.md``.

    python benchmarks/transfer_remedies.py --algo pagar-gail --name pagar-gail                  # the baseline
    python benchmarks/transfer_remedies.py --algo pagar-gail --set reward_ensemble=5 --name pagar-gail_ens5
    python benchmarks/transfer_remedies.py --algo pagar-gail --set disc_replay=8 --name pagar-gail_replay8
    python benchmarks/transfer_remedies.py --algo pagar-airl --name pagar-airl --jobs 2
    python benchmarks/transfer_remedies.py --summary                                         # the table so far

Defaults: PAGAR/DoorKey-6x6-v0, 10 demonstrations, seeds 100-104 (the leaderboard never uses
them). Each run is its own process (one torch thread), ``--jobs`` at a time. Resumable: a run
whose folder holds ``row.json`` is done and not run again; a killed run continues from its
checkpoint, and each reading's measurement is kept as it lands (``transfer-v<N>_<reading>.json``
under the transfer protocol N, ``transfer_<reading>.json`` for protocol 1's; a row of an older
protocol is kept as ``row-v<N>.json`` when its readings are measured again).
``--summary`` tabulates every row under ``<out>/runs/`` by variant (means over seeds), with what
each saved reward pays a step on the expert's demonstrations and on a random policy's steps
(:func:`reward_profile`), and writes ``<out>/summary.json``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import re
import sys
import time
from pathlib import Path

from pagar_bench.records import FIRST_TRANSFER_PROTOCOL, TRANSFER_PROTOCOL

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "transfer_remedies"


def run_folder(out: Path, name: str, task: str, demos: int, seed: int) -> Path:
    return out / "runs" / f"{name}__{task.split('/')[-1]}__{demos}demos__seed{seed}"


def reading_slug(reading: str) -> str:
    """A reading as a file-name part: ``log(1-D)-log(D)`` -> ``log_1-D_-log_D_``."""
    return re.sub(r"[^A-Za-z0-9-]", "_", reading)


#: a discriminator reward's cost reading
COST = "log(1-D)"
def entry_path(folder: Path, reading: str, protocol: str) -> Path:
    """A reading's measurement: ``transfer_<reading>.json`` under the first protocol (the
    files made then keep their names), ``transfer-v<N>_<reading>.json`` under protocol N."""
    version = protocol.rsplit("/", 1)[-1]
    tag = "" if protocol == FIRST_TRANSFER_PROTOCOL else f"-v{version}"
    return folder / f"transfer{tag}_{reading_slug(reading)}.json"


def readings_of(reward_dir: Path) -> tuple[str, list[str]]:
    """(the reading the reward's card recommends, every reading of its kind, that one first)."""
    from pagar_bench.reward import LearnedReward

    reward = LearnedReward.load(reward_dir)
    default = reward.reading
    return default, [default, *(r for r in reward.READINGS if r != default)]


def one(job: dict) -> dict:
    """Train one variant on one seed, then measure every reading of its reward; the row."""
    import torch

    torch.set_num_threads(1)
    from pagar_bench import training, transfer
    from pagar_bench.files import write_json_atomic
    from pagar_bench.tasks.suites import suite

    folder = Path(job["folder"])
    old_row = None
    if (folder / "row.json").is_file():
        old_row = json.loads((folder / "row.json").read_text())
        if old_row.get("transfer_protocol", FIRST_TRANSFER_PROTOCOL) == TRANSFER_PROTOCOL:
            return old_row
        # a row of an older protocol: kept beside as row-v<N>.json; its run stands (resumed: done),
        # its readings are measured again under this protocol
        old_version = old_row.get("transfer_protocol", FIRST_TRANSFER_PROTOCOL).rsplit("/", 1)[-1]
        write_json_atomic(folder / f"row-v{old_version}.json", old_row)
    grid = suite("minigrid")
    task = job["task"]
    frames = job["frames"] or grid.tasks[task]
    run = training.RunConfig(algo=job["algo"], task=task, demos=job["demos"], frames=frames, seed=job["seed"],
                             eval_every=grid.eval_every(frames),
                             eval_episodes=job["eval_episodes"] or grid.eval_episodes,
                             final_eval_episodes=job["final_eval_episodes"] or grid.final_eval_episodes,
                             eval_deterministic=grid.eval_deterministic, overrides=job["overrides"])
    start = time.perf_counter()
    record = training.train(run, folder, tensorboard=False, resume=True)
    record.pop("_learner", None)
    record = json.loads((folder / "run.json").read_text())  # as written (a resumed run's too)
    trained = time.perf_counter() - start
    default, readings = readings_of(folder / "reward")
    if job.get("readings"):  # the card's reading always, then those asked for
        readings = [r for r in readings if r == default or r in job["readings"]]
    entries = {}
    for reading in readings:
        path = entry_path(folder, reading, TRANSFER_PROTOCOL)
        if not path.is_file():
            entry = transfer.measure(record, folder / "reward", frames=job["transfer_frames"],
                                     episodes=job["episodes"], reading=None if reading == default else reading)
            write_json_atomic(path, entry)
        entries[reading] = json.loads(path.read_text())
    row = {"name": job["name"], "algo": job["algo"], "task": task, "demos": job["demos"], "seed": job["seed"],
           "overrides": job["overrides"], "frames": record["frames"],
           "protagonist_frames": record["protagonist_frames"], "success": record["final"]["success_rate"],
           "default_reading": default, "transfer_protocol": TRANSFER_PROTOCOL,
           "transfer": {r: e["success_rate"] for r, e in entries.items()},
           "transfer_frames": {r: e["frames"] for r, e in entries.items()},
           # a run trained before (an older protocol's row): its training time, not the resume's
           "train_s": old_row["train_s"] if old_row else round(trained, 1),
           "transfer_s": round(sum(e["wall_time_s"] for e in entries.values()), 1),
           "git_commit": record.get("git_commit"), "git_dirty": record.get("git_dirty")}
    write_json_atomic(folder / "row.json", row)
    return row


def reward_profile(reward_dir: Path, task: str, demos: int, episodes: int = 8) -> tuple[dict, dict | None]:
    """What the saved reward pays per step, in its card's reading and (a discriminator's) read
    as the cost ``log(1-D)`` (None for a kind without that reading): on the expert's
    demonstrations (``demos`` episodes; and at their final, goal-reaching step) and on
    ``episodes`` episodes of a uniformly random policy (``demos.record``, seed 0), with the
    random steps' best pay; the expert episodes' mean return under it, and the env's time
    limit. A positive reward on expert-like states with no larger pay at the goal makes staying
    beat finishing for a fresh agent (``time_limit`` steps of it against one episode's return);
    under a cost, a random step that costs much less than the expert's average does the same
    once discounted (staying there forever costs best / (1 - gamma))."""
    from pagar_bench import demos as demo_sets
    from pagar_bench.reward import LearnedReward
    from pagar_bench.tasks import spec

    reward = LearnedReward.load(reward_dir)
    t = demo_sets.load(task, episodes=demos).transitions()
    r = demo_sets.record(task, policy="random", episodes=episodes, seed=0).transitions()
    ends = t.terminated.astype(bool)

    def profile() -> dict:  # in the reading the reward is read in now
        expert = reward.reward(t.observations, t.actions, t.next_observations, t.terminated)
        random = reward.reward(r.observations, r.actions, r.next_observations, r.terminated)
        return {"reading": reward.reading, "expert_step": round(float(expert.mean()), 4),
                "expert_final_step": round(float(expert[ends].mean()), 4) if ends.any() else None,
                "random_step": round(float(random.mean()), 4), "random_best_step": round(float(random.max()), 4),
                "expert_return": round(float(expert.sum()) / max(int(t.episode_end.sum()), 1), 4),
                "time_limit": spec(task).horizon}

    card = profile()
    if COST not in reward.READINGS:
        return card, None
    reward.read_as(COST)
    return card, profile()


def summary(out: Path) -> list[dict]:
    """Every finished run's row, grouped by variant, task and demonstrations (means over seeds)."""
    rows = [json.loads(p.read_text()) for p in sorted((out / "runs").glob("*/row.json"))]
    groups: dict[tuple, list[dict]] = {}
    for r in rows:  # rows of two transfer protocols never share a line
        protocol = r.get("transfer_protocol", FIRST_TRANSFER_PROTOCOL)
        groups.setdefault((r["name"], r["task"], r["demos"], protocol), []).append(r)
    table = []
    for (name, task, demos, protocol), rs in sorted(groups.items()):
        # the card's reading first (a row's JSON keeps its keys sorted)
        readings = list(dict.fromkeys([rs[0]["default_reading"], *(k for r in rs for k in sorted(r["transfer"]))]))
        mean = lambda xs: round(sum(xs) / len(xs), 3) if xs else None  # noqa: E731
        rewards = [run_folder(out, name, task, demos, r["seed"]) / "reward" for r in rs]
        # each reward in its card's reading, and a discriminator's read as the cost too (what the
        # metric serves it in on MiniGrid)
        profiles = [reward_profile(d, task, demos) for d in rewards if d.is_dir()]

        def averaged(which: list[dict | None], keys: tuple[str, ...]) -> dict | None:
            found = [p for p in which if p is not None]
            return {k: mean([p[k] for p in found if p[k] is not None]) for k in keys} if found else None

        table.append({"name": name, "algo": rs[0]["algo"], "task": task, "demos": demos, "overrides": rs[0]["overrides"],
                      "transfer_protocol": protocol,
                      "reward_profile": averaged([card for card, _ in profiles], ("expert_step", "expert_final_step",
                                                                                "random_step", "random_best_step",
                                                                                "expert_return")),
                      "cost_profile": averaged([cost for _, cost in profiles], ("expert_step", "random_step",
                                                                              "random_best_step", "expert_return")),
                      "seeds": [r["seed"] for r in rs], "default_reading": rs[0]["default_reading"],
                      "success": mean([r["success"] for r in rs]),
                      "transfer": {k: mean([r["transfer"][k] for r in rs if k in r["transfer"]]) for k in readings},
                      "per_seed": {str(r["seed"]): {"success": r["success"], "transfer": r["transfer"]} for r in rs},
                      "frames": rs[0]["frames"], "protagonist_frames": rs[0]["protagonist_frames"],
                      "wall_s": round(sum(r["train_s"] + r["transfer_s"] for r in rs), 1)})
    return table


def print_table(table: list[dict]) -> None:
    print(f"{'variant':<24} {'task':<14} {'demos':>5} {'seeds':<16} {'protagonist':>11}  transfer by reading "
          "(* the card's)")
    for t in table:
        shown = ", ".join(f"{'*' if k == t['default_reading'] else ''}{k} {v:.2f}" for k, v in t["transfer"].items())
        p = t.get("reward_profile")
        profile = (f"  [reward a step: expert {p['expert_step']:+.2f}, random {p['random_step']:+.2f}]" if p else "")
        print(f"{t['name']:<24} {t['task'].split('/')[-1]:<14} {t['demos']:>5} {','.join(map(str, t['seeds'])):<16} "
              f"{t['success']:>11.2f}  {shown}{profile}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--algo", default="pagar-gail")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="a learner setting")
    parser.add_argument("--name", help="the variant's name (default: the algorithm)")
    parser.add_argument("--task", default="PAGAR/DoorKey-6x6-v0")
    parser.add_argument("--demos", type=int, default=10)
    parser.add_argument("--seeds", type=int, nargs="+", default=[100, 101, 102, 103, 104])
    parser.add_argument("--frames", type=int, help="the run's frames (default: the minigrid suite's budget)")
    parser.add_argument("--eval-episodes", type=int, help="per checkpoint (default: the suite's)")
    parser.add_argument("--final-eval-episodes", type=int, help="default: the suite's")
    parser.add_argument("--transfer-frames", type=int, help="the fresh PPO's (default: the run's protagonist frames)")
    parser.add_argument("--episodes", type=int, default=100, help="held-out episodes the fresh PPO is judged on")
    parser.add_argument("--readings", nargs="+", metavar="READING",
                        help="measure the card's reading and these only (default: every reading of the kind)")
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--summary", action="store_true", help="tabulate the finished runs and stop")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    from pagar_bench.files import write_json_atomic

    if args.summary:
        table = summary(args.out)
        print_table(table)
        write_json_atomic(args.out / "summary.json", {"benchmark": "transfer_remedies", "rows": table})
        print(f"wrote {args.out / 'summary.json'}")
        return 0
    from pagar_bench.algorithms import learner_class
    from pagar_bench.cli import _parse_overrides
    from pagar_bench.tasks import spec

    learner_class(args.algo)  # an unknown algorithm fails here, not in a worker
    task = spec(args.task).id
    overrides = _parse_overrides(args.set, args.algo) if args.set else {}
    name = args.name or args.algo
    jobs = [{"folder": str(run_folder(args.out, name, task, args.demos, seed)), "name": name, "algo": args.algo,
             "task": task, "demos": args.demos, "seed": seed, "frames": args.frames, "overrides": overrides,
             "eval_episodes": args.eval_episodes, "final_eval_episodes": args.final_eval_episodes,
             "transfer_frames": args.transfer_frames, "episodes": args.episodes, "readings": args.readings}
            for seed in args.seeds]
    with mp.get_context("spawn").Pool(max(1, args.jobs), maxtasksperchild=1) as pool:
        rows = pool.map(one, jobs, chunksize=1)
    print_table(summary(args.out))
    print(f"{len(rows)} run(s) of {name} in {args.out / 'runs'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
