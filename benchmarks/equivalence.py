"""Before/after check for changes that must not change a number (refactors, speed-ups).

Trains every registered algorithm with its default settings on PAGAR/DoorKey-5x5-v0 and
PAGAR/InvertedPendulum-v0 from a fixed seed (a few iterations each, with curve points,
a final evaluation and the saved learner), and each with some non-default settings
(:data:`VARIANTS`), and writes for each run its record without
what measures the machine (wall times, memory, host, commit) plus a sha256 of every
weight the learner ends with and of every file it saves. Run it at the commit before a
change and at the commit after, then compare:

    python benchmarks/equivalence.py --out /tmp/before.json          # at the old commit
    python benchmarks/equivalence.py --out /tmp/after.json           # at the new one
    python benchmarks/equivalence.py --compare /tmp/before.json /tmp/after.json

Equal means byte for byte: the same curve, final metrics, frame and iteration counts,
learner config, weights and saved files. Each run is its own process with one torch thread.
A learner setting added since BEFORE was made is not a difference when AFTER has it at the
value the runs before it had (its config's ``ADDED_FIELDS``): the compare leaves it out of the
record's ``learner_config`` and of ``learner/learner.json`` (whose content AFTER keeps for
this), and names it.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import multiprocessing as mp
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TASKS = ("PAGAR/DoorKey-5x5-v0", "PAGAR/InvertedPendulum-v0")
FRAMES = 8192
#: non-default settings, so that the branches the defaults skip are compared too (DoorKey-5x5
#: unless a task is named)
VARIANTS: tuple[tuple[str, str, dict], ...] = (
    ("pagar-gail", "", dict(reward_first=False, regret_clamp=False, policy_reward="log-pi-A")),
    ("pagar-gail", "", dict(policy_reward="discriminator", adaptive=False, reward_batch=512,
                            off_policy_entropy=False, regret_slack_grad=True, normalize_reward=False)),
    ("pagar-vail", "", dict(reward_first=False, off_policy_term=False, off_policy_dual_clip=0.0)),
    ("gail", "", dict(transform="-log(D)", normalize_reward=False, reward_batch=256)),
    ("gail", "PAGAR/InvertedPendulum-v0", dict(grad_penalty=1.0, transform="log(1-D)")),
    ("iq-learn", "", dict(use_target=False, absorbing="repeat", value_loss="v0")),
    ("iq-learn", "", dict(chi2_rows="expert", value_loss="value_expert", absorbing="min", tau=1.0,
                          target_update_interval=4)),
    ("iq-learn", "PAGAR/InvertedPendulum-v0", dict(absorbing="zero", value_loss="v0", use_target=False)),
    ("f-irl", "", dict(divergence="rkl", absorbing=False, expert_trajectories=0)),
    ("f-irl", "", dict(divergence="js", center_h=False, policy_updates=2)),
)
VARIANT_FRAMES = 4096
MACHINE_FIELDS = {"wall_time_s", "peak_memory_mb", "host", "git_commit", "git_dirty", "versions"}
LEARNER_JSON = "learner/learner.json"


def _digest_files(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and "tb" not in p.relative_to(folder).parts}


def one_run(algo: str, task: str, overrides: dict, queue) -> None:
    import torch

    torch.set_num_threads(1)
    from pagar_bench import training
    from pagar_bench.algorithms.persistence import weights_digest

    frames = VARIANT_FRAMES if overrides else FRAMES
    run = training.RunConfig(algo=algo, task=task, demos=5, frames=frames, seed=3, eval_every=frames // 2,
                             eval_episodes=5, final_eval_episodes=10, overrides=overrides)
    with tempfile.TemporaryDirectory() as tmp:
        record = training.train(run, Path(tmp) / "run", tensorboard=False)
        files = _digest_files(Path(tmp) / "run")
        learner_json = json.loads((Path(tmp) / "run" / LEARNER_JSON).read_text())
    learner = record.pop("_learner")
    comparable = {k: v for k, v in record.items() if k not in MACHINE_FIELDS}
    comparable["curve"] = [{k: v for k, v in p.items() if k != "wall_time_s"} for p in record["curve"]]
    files.pop("run.json", None)  # holds the wall times; its content is compared above
    queue.put({"algo": algo, "task": task, "overrides": overrides, "record": json.loads(json.dumps(comparable)),
               "weights": weights_digest(learner), "files": files, "learner_json": learner_json})


def _key(run: dict) -> tuple[str, str, str]:
    return run["algo"], run["task"], json.dumps(run.get("overrides", {}), sort_keys=True)


def collect(algos: list[str]) -> list[dict]:
    ctx = mp.get_context("spawn")
    jobs = [(algo, task, {}) for task in TASKS for algo in algos]
    jobs += [(algo, task or TASKS[0], overrides) for algo, task, overrides in VARIANTS if algo in algos]
    out = []
    for algo, task, overrides in jobs:
        queue = ctx.Queue()
        proc = ctx.Process(target=one_run, args=(algo, task, overrides, queue))
        proc.start()
        result = queue.get()
        proc.join()
        final = result["record"].get("final", {})
        print(f"{algo:<12} {task:<28} {'variant' if overrides else 'default':<8} frames {result['record']['frames']:>6} final success "
                f"{final.get('success_rate', float('nan')):.2f}  weights {result['weights'][:12]}", flush=True)
        out.append(result)
    return out


def _differences(a, b, path: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{path}.{k}: only in {'after' if k not in a else 'before'}")
            else:
                out += _differences(a[k], b[k], f"{path}.{k}")
        return out
    if a != b:
        return [f"{path}: {str(a)[:60]} != {str(b)[:60]}"]
    return []


def without_added(before: dict, after: dict) -> tuple[dict, list[str]]:
    """``after`` without the learner settings added since ``before`` was made at the value the
    runs before had (the config's ``ADDED_FIELDS``), in its record and its ``learner.json``
    digest; and their names."""
    from pagar_bench.algorithms import learner_class

    added = getattr(learner_class(after["algo"]).Config, "ADDED_FIELDS", {})
    had, has = before["record"].get("learner_config", {}), after["record"].get("learner_config", {})
    names = sorted(k for k, v in has.items() if k not in had and k in added and added[k] == v)
    if not names:
        return after, []
    record = {**after["record"], "learner_config": {k: v for k, v in has.items() if k not in names}}
    files = dict(after["files"])
    if "learner_json" in after:  # the file as the learner writes it (persistence.save_learner), without them
        meta = {**after["learner_json"], "config": {k: v for k, v in after["learner_json"]["config"].items()
                                                    if k not in names}}
        text = json.dumps(meta, indent=2, sort_keys=True, allow_nan=False)
        files[LEARNER_JSON] = hashlib.sha256(text.encode()).hexdigest()
    return {**after, "record": record, "files": files}, names


def compare(before: Path, after: Path) -> int:
    sys.path.insert(0, str(ROOT))
    a = {_key(r): r for r in json.loads(before.read_text())["runs"]}
    b = {_key(r): r for r in json.loads(after.read_text())["runs"]}
    failures = 0
    print(f"{'algo':<12} {'task':<28} {'overrides':<40} {'record':<8} {'weights':<8} files")
    for key in sorted(set(a) | set(b)):
        if key not in a or key not in b:
            print(f"{key[0]:<12} {key[1]:<28} only in {'after' if key not in a else 'before'}")
            failures += 1
            continue
        now, added = without_added(a[key], b[key])
        rec = _differences(a[key]["record"], now["record"])
        weights = a[key]["weights"] == now["weights"]
        files = _differences(a[key]["files"], now["files"])
        ok = not rec and weights and not files
        failures += not ok
        print(f"{key[0]:<12} {key[1]:<28} {key[2][:40]:<40} {'same' if not rec else 'DIFFERS':<8} {'same' if weights else 'DIFFER':<8} "
              f"{'same' if not files else 'DIFFER'}")
        if added:
            print(f"    settings added since, at the value the runs before had: {', '.join(added)}")
        for line in (rec + files)[:10]:
            print(f"    {line}")
    print("identical" if not failures else f"{failures} run(s) differ")
    return 1 if failures else 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, help="write the runs' comparable records here (JSON)")
    parser.add_argument("--compare", nargs=2, type=Path, metavar=("BEFORE", "AFTER"))
    parser.add_argument("--algos", nargs="*", help="a subset of the registered algorithms")
    args = parser.parse_args(argv)
    if args.compare:
        return compare(*args.compare)
    if args.out is None:
        parser.error("give --out FILE (or --compare BEFORE AFTER)")
    sys.path.insert(0, str(ROOT))
    from pagar_bench.algorithms import ALGORITHMS

    algos = args.algos or list(ALGORITHMS)
    runs = collect(algos)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"frames": FRAMES, "tasks": list(TASKS), "runs": runs}, indent=1, sort_keys=True))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
