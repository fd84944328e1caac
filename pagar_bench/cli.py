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
    from pagar_bench import demos
    from pagar_bench.acceptance import evaluate

    print(f"== pagar-bench quick demo on {args.task} ==")
    d = demos.load(args.task, episodes=args.demos)
    print(f"demonstrations: {d!r}, expert success {d.success_rate:.2f}, mean return {d.mean_return:.3f}")
    for policy in ("expert", "random"):
        print(f"{policy:>7}: {evaluate(policy, args.task, episodes=args.episodes)}")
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

    p = sub.add_parser("demo", help="quick end-to-end demo on a small task",
                       description="Make demonstrations and evaluate the expert and a random policy.")
    p.add_argument("--task", default="PAGAR/DoorKey-5x5-v0", help="task id (default PAGAR/DoorKey-5x5-v0)")
    p.add_argument("--demos", type=int, default=10, help="demonstration episodes (default 10)")
    p.add_argument("--episodes", type=int, default=100, help="held-out evaluation episodes (default 100)")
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
