"""The ``pagar-bench`` command line.

Every subcommand has ``--help``; flags map one to one onto the Python API's arguments.
Errors from bad input print one line (``pagar-bench: error: ...``) and exit 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Sequence

from pagar_bench.errors import PagarBenchError


def _cmd_tasks(args: argparse.Namespace) -> int:
    from pagar_bench.tasks import all_specs

    rows = [t.summary() for t in all_specs()]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    cols = [("id", "id"), ("family", "family"), ("horizon", "horizon"), ("acceptance", "p"),
            ("expert", "expert"), ("success", "success predicate")]
    table = [[str(r[k]) for k, _ in cols] for r in rows]
    widths = [max(len(h), *(len(row[i]) for row in table)) for i, (_, h) in enumerate(cols)]
    print("  ".join(h.ljust(w) for (_, h), w in zip(cols, widths)))
    print("  ".join("-" * w for w in widths))
    for row in table:
        print("  ".join(c.ljust(w) for c, w in zip(row, widths)))
    return 0


def _cmd_demos(args: argparse.Namespace) -> int:
    from pagar_bench import demos

    if args.out:
        task = demos.spec(args.task)
        probe = task.make()
        eps = demos.noisy_epsilon(probe.action_space) if args.quality == "noisy" else 0.0
        probe.close()
        d = demos.record(task, "expert", episodes=args.episodes, seed=args.seed, epsilon=eps,
                         quality=args.quality, progress=True)
        path = d.save(args.out)
    else:
        d = demos.load(args.task, episodes=args.episodes, quality=args.quality, seed=args.seed)
        path = None
    rate = d.success_rate
    print(f"{d!r}: mean return {d.mean_return:.3f}, success {rate if rate is None else f'{rate:.2f}'}"
          + (f" -> {path}" if path else " (cached)"))
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from pagar_bench.acceptance import evaluate

    result = evaluate(args.policy, args.task, episodes=args.episodes)
    print(json.dumps(result.to_dict() | {"seeds": f"{len(result.seeds)} held-out"}, indent=2)
          if args.json else str(result))
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pagar_bench import demos
    from pagar_bench.acceptance import evaluate
    from pagar_bench.retrain import retrain
    from pagar_bench.training import RunConfig, train

    out = Path(args.out)
    print(f"== pagar-bench demo on {args.task}: {args.demos} expert demos -> PAGAR-GAIL reward -> fresh PPO ==")
    d = demos.load(args.task, episodes=args.demos)
    print(f"demonstrations: {d!r}, expert success {d.success_rate:.2f}, mean return {d.mean_return:.3f}")
    for policy in ("expert", "random"):
        print(f"{policy:>7}: {evaluate(policy, args.task, episodes=args.episodes)}")
    if args.frames <= 0:
        return 0
    run = RunConfig(algo="pagar-gail", task=args.task, demos=args.demos, frames=args.frames,
                    seed=args.seed, eval_every=max(args.frames // 4, 1), eval_episodes=20,
                    final_eval_episodes=args.episodes)
    record = train(run, out / "pagar-gail", progress=True)
    final = record["final"]
    print(f"PAGAR-GAIL protagonist after {record['frames']:,} frames ({record['protagonist_frames']:,} protagonist): "
          f"success {final['success_rate']:.3f} [{final['ci_low']:.3f}, {final['ci_high']:.3f}]; "
          f"reward saved to {out / 'pagar-gail' / 'reward'}")
    if args.retrain_frames > 0:
        again = retrain(out / "pagar-gail" / "reward", args.task, algo="ppo", frames=args.retrain_frames,
                        seed=args.seed, eval_episodes=args.episodes, progress=True, out=out / "retrain-ppo")
        f2 = again["final"]
        print(f"fresh SB3 PPO trained only on the learned reward, {again['frames']:,} frames: "
              f"success {f2['success_rate']:.3f} [{f2['ci_low']:.3f}, {f2['ci_high']:.3f}] under the task's predicate")
    return 0


def _parse_overrides(pairs: Sequence[str], algo: str) -> dict:
    """``--set field=value`` pairs, typed by the learner's config dataclass."""
    import dataclasses

    from pagar_bench.algorithms import learner_class

    fields = {f.name: f for f in dataclasses.fields(learner_class(algo).Config)}
    out = {}
    for pair in pairs:
        if "=" not in pair:
            raise PagarBenchError(f"--set takes field=value, got {pair!r}")
        key, raw = pair.split("=", 1)
        if key not in fields:
            raise PagarBenchError(f"{algo} has no option {key!r}; options: {', '.join(sorted(fields))}")
        default = fields[key].default
        try:
            if isinstance(default, bool):
                if raw.lower() not in ("true", "false", "1", "0"):
                    raise ValueError(raw)
                value = raw.lower() in ("true", "1")
            elif isinstance(default, int):
                value = int(float(raw)) if float(raw).is_integer() else int(raw)
            elif isinstance(default, float):
                value = float(raw)
            else:
                value = raw
        except ValueError:
            raise PagarBenchError(f"--set {key}: {raw!r} is not a valid {type(default).__name__}") from None
        out[key] = value
    return out


def _cmd_train(args: argparse.Namespace) -> int:
    from pagar_bench.training import RunConfig, train

    run = RunConfig(algo=args.algo, task=args.task, demos=args.demos, demo_quality=args.demo_quality,
                    demo_task=args.demo_task, demo_seed=args.demo_seed, frames=args.frames, seed=args.seed,
                    eval_every=args.eval_every, eval_episodes=args.eval_episodes,
                    final_eval_episodes=args.final_eval_episodes,
                    overrides=_parse_overrides(args.set or [], args.algo))
    record = train(run, args.out, progress=not args.no_progress)
    final = record["final"]
    verdict = "acceptable" if final["acceptable"] else "not acceptable"
    print(f"{args.algo} on {record['task']}: success {final['success_rate']:.3f} "
          f"[{final['ci_low']:.3f}, {final['ci_high']:.3f}] over {final['episodes']} held-out episodes -> {verdict}; "
          f"{record['frames']} frames ({record['protagonist_frames']} protagonist), {record['wall_time_s']:.0f} s"
          + (f"; run record in {args.out}/run.json" if args.out else ""))
    return 0


def _cmd_retrain(args: argparse.Namespace) -> int:
    from pagar_bench.retrain import retrain

    record = retrain(args.reward, args.task, algo=args.algo, frames=args.frames, seed=args.seed,
                     eval_episodes=args.eval_episodes, progress=not args.no_progress, out=args.out)
    final = record["final"]
    print(f"{args.algo} retrained on the {record['reward_algorithm']} reward of {record['reward_task']}, "
          f"judged on {record['task']}: success {final['success_rate']:.3f} "
          f"[{final['ci_low']:.3f}, {final['ci_high']:.3f}] over {final['episodes']} held-out episodes "
          f"({record['frames']} frames, {record['wall_time_s']:.0f} s)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pagar-bench",
        description="Task suite, learned-reward wrappers and benchmark for PAGAR and its baselines.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("tasks", help="list the task suite", description="List the registered tasks.")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=_cmd_tasks)

    p = sub.add_parser("demos", help="make expert demonstrations",
                       description="Record expert demonstrations of a task (or fill the cache).")
    p.add_argument("task", help="task id, e.g. PAGAR/DoorKey-6x6-v0")
    p.add_argument("--episodes", type=int, default=10, help="number of episodes (default 10)")
    p.add_argument("--quality", choices=["optimal", "noisy"], default="optimal",
                   help="optimal expert or epsilon-noisy expert (default optimal)")
    p.add_argument("--seed", type=int, default=0, help="demonstration-set seed (default 0)")
    p.add_argument("--out", help="write the demonstrations to this .npz file (default: the cache)")
    p.set_defaults(func=_cmd_demos)

    p = sub.add_parser("evaluate", help="acceptance evaluation of a policy",
                       description="Success rate with a 95%% CI on held-out seeds, and the acceptance verdict.")
    p.add_argument("task", help="task id")
    p.add_argument("--policy", default="expert", choices=["expert", "random"], help="policy to evaluate")
    p.add_argument("--episodes", type=int, default=100, help="held-out episodes (default 100)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_cmd_evaluate)

    from pagar_bench.algorithms import ALGORITHMS
    from pagar_bench.retrain import SB3_ALGOS

    p = sub.add_parser("train", help="learn a reward and a policy from demonstrations",
                       description="Train one algorithm on one task; writes run.json, learner/ and reward/ to --out.")
    p.add_argument("--algo", required=True, choices=list(ALGORITHMS), help="the learner")
    p.add_argument("--task", required=True, help="task id, e.g. PAGAR/DoorKey-6x6-v0")
    p.add_argument("--demos", type=int, default=10, help="expert demonstration episodes (default 10)")
    p.add_argument("--demo-quality", choices=["optimal", "noisy"], default="optimal", help="demonstration quality")
    p.add_argument("--demo-task", help="take the demonstrations from this task instead (transfer)")
    p.add_argument("--demo-seed", type=int, default=0, help="demonstration-set seed (default 0)")
    p.add_argument("--frames", type=int, default=200_000, help="env frames, every interaction counted (default 200000)")
    p.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    p.add_argument("--eval-every", type=int, default=25_000, help="frames between held-out evaluations")
    p.add_argument("--eval-episodes", type=int, default=20, help="held-out episodes per checkpoint (default 20)")
    p.add_argument("--final-eval-episodes", type=int, default=100, help="held-out episodes at the end (default 100)")
    p.add_argument("--set", action="append", metavar="FIELD=VALUE",
                   help="override a field of the learner's config (repeatable), e.g. --set lr=3e-4")
    p.add_argument("--out", help="run directory (run.json, learner/, reward/, tb/)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser("retrain", help="train a fresh SB3 agent on a saved reward",
                       description="Train an SB3 / sb3-contrib algorithm from scratch on a saved learned reward "
                                   "and judge it by the task's own success predicate.")
    p.add_argument("--reward", required=True, help="reward directory (written by train: RUN/reward)")
    p.add_argument("--task", required=True, help="task to train and judge on (the reward's own or another)")
    p.add_argument("--algo", default="ppo", choices=list(SB3_ALGOS), help="SB3 algorithm (default ppo)")
    p.add_argument("--frames", type=int, default=100_000, help="env frames (default 100000)")
    p.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    p.add_argument("--eval-episodes", type=int, default=100, help="held-out episodes (default 100)")
    p.add_argument("--out", help="write retrain.json here")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_retrain)

    p = sub.add_parser("demo", help="quick end-to-end demo on a small task",
                       description="Make demonstrations, learn a PAGAR-GAIL reward from them, save it, "
                                   "train a fresh SB3 PPO on it through the wrapper; print success rates.")
    p.add_argument("--task", default="PAGAR/DoorKey-5x5-v0", help="task id (default PAGAR/DoorKey-5x5-v0)")
    p.add_argument("--demos", type=int, default=10, help="demonstration episodes (default 10)")
    p.add_argument("--episodes", type=int, default=100, help="held-out evaluation episodes (default 100)")
    p.add_argument("--frames", type=int, default=100_000, help="PAGAR-GAIL frames, both policies (default 100000; 0: skip)")
    p.add_argument("--retrain-frames", type=int, default=100_000, help="PPO frames on the learned reward (default 100000; 0: skip)")
    p.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    p.add_argument("--out", default="runs/demo", help="where the run goes (default runs/demo)")
    p.set_defaults(func=_cmd_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except PagarBenchError as e:
        print(f"pagar-bench: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
