"""The ``pagar-bench`` command line.

Every subcommand has ``--help``; flags map one to one onto the Python API's arguments.
Errors from bad input print one line (``pagar-bench: error: ...``) and exit 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Sequence

from pagar_bench import __version__, demos
from pagar_bench.acceptance import evaluate
from pagar_bench.algorithms import ALGORITHMS, learner_class
from pagar_bench.algorithms.protocols import PROTOCOLS
from pagar_bench.demos import QUALITIES
from pagar_bench.errors import PagarBenchError
from pagar_bench.files import parse_json_limited
from pagar_bench.leaderboard import analyse
from pagar_bench.protocol import BACKENDS, SweepConfig, grid, parse_int_list
from pagar_bench.publish import publish
from pagar_bench.report import format_report
from pagar_bench.sb3_algos import SB3_ALGOS
from pagar_bench.stats import DEFAULT_REPS, IMPROVEMENT_REPS
from pagar_bench.store import PUBLISH_COMMAND, load_records, runs_folder, submit
from pagar_bench.sweep import plan, sweep
from pagar_bench.tasks import all_specs
from pagar_bench.tasks.suites import SUITES, suite

# training and retraining import torch and Stable-Baselines3: only the commands that train load them


def _cmd_tasks(args: argparse.Namespace) -> int:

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

    if args.out:
        d = demos.generate(args.task, episodes=args.episodes, quality=args.quality, seed=args.seed, progress=True)
        path = d.save(args.out)
    else:
        d = demos.load(args.task, episodes=args.episodes, quality=args.quality, seed=args.seed)
        path = None
    rate = d.success_rate
    print(f"{d!r}: mean return {d.mean_return:.3f}, success {rate if rate is None else f'{rate:.2f}'}"
          + (f" -> {path}" if path else " (cached)"))
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:

    result = evaluate(args.policy, args.task, episodes=args.episodes)
    print(json.dumps(result.to_dict() | {"seeds": f"{len(result.seeds)} held-out"}, indent=2)
          if args.json else str(result))
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:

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
        # the reward as it was trained (the logit), for comparison, then as its card serves it (on
        # MiniGrid the cost log(1 - D)), the demo's last line: see retrain() and docs/algorithms/gail.md
        for as_trained, folder in ((True, "retrain-ppo-as-trained"), (False, "retrain-ppo")):
            again = retrain(out / "pagar-gail" / "reward", args.task, algo="ppo", frames=args.retrain_frames,
                            seed=args.seed, eval_episodes=args.episodes, progress=True, as_trained=as_trained,
                            out=out / folder)
            f2 = again["final"]
            name = f"as trained, {again['reading']}" if as_trained else f"its default reading, {again['reading']}"
            scaled = ", normalised for the agent" if again["normalize_reward"] else ""
            print(f"fresh SB3 PPO trained only on the learned reward ({name}{scaled}), {again['frames']:,} frames: "
                  f"success {f2['success_rate']:.3f} [{f2['ci_low']:.3f}, {f2['ci_high']:.3f}] under the task's predicate")
    return 0


def _parse_overrides(pairs: Sequence[str], algo: str) -> dict:
    """``--set field=value`` pairs, typed by the learner's config dataclass."""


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
            elif default is None or isinstance(default, (list, tuple)):  # e.g. hidden=[64,64] or null

                value = parse_json_limited(raw, 4096, 4, what=f"--set {key}")
            else:
                value = raw
        except PagarBenchError:
            raise
        except ValueError:
            raise PagarBenchError(f"--set {key}: {raw!r} is not a valid {type(default).__name__}") from None
        out[key] = value
    return out


def _cmd_train(args: argparse.Namespace) -> int:
    from pagar_bench.training import RunConfig, resume, train

    if args.resume:
        given = [flag for flag, value in (("--algo", args.algo), ("--task", args.task), ("--out", args.out),
                                          ("--set", args.set), ("--protocol", args.protocol),
                                          ("--train-curve", args.train_curve)) if value]
        if given:
            raise PagarBenchError(f"--resume DIR takes the run's settings from DIR; drop {', '.join(given)}")
        record = resume(args.resume, progress=not args.no_progress)
        args.out = args.resume
    else:
        if not args.algo or not args.task:
            raise PagarBenchError("train needs --algo and --task (or --resume DIR to continue a run)")
        run = RunConfig(algo=args.algo, task=args.task, demos=args.demos, demo_quality=args.demo_quality,
                        demo_task=args.demo_task, demo_seed=args.demo_seed, frames=args.frames, seed=args.seed,
                        eval_every=args.eval_every, eval_episodes=args.eval_episodes,
                        final_eval_episodes=args.final_eval_episodes, eval_deterministic=args.eval_deterministic,
                        overrides=_parse_overrides(args.set or [], args.algo), checkpoint_every=args.checkpoint_every,
                        protocol=args.protocol or "ours", train_curve=args.train_curve)
        record = train(run, args.out, progress=not args.no_progress)
    final = record["final"]
    verdict = "acceptable" if final["acceptable"] else "not acceptable"
    if args.resume and "_learner" not in record:
        print(f"the run in {args.resume} had already finished; nothing to resume")
    print(f"{record['algo']} on {record['task']}: success {final['success_rate']:.3f} "
          f"[{final['ci_low']:.3f}, {final['ci_high']:.3f}] over {final['episodes']} held-out episodes -> {verdict}; "
          f"{record['frames']} frames ({record['protagonist_frames']} protagonist), {record['wall_time_s']:.0f} s"
          + (f"; run record in {args.out}/run.json" if args.out else ""))
    return 0


def _cmd_retrain(args: argparse.Namespace) -> int:
    from pagar_bench.retrain import retrain

    record = retrain(args.reward, args.task, algo=args.algo, frames=args.frames, seed=args.seed,
                     eval_episodes=args.eval_episodes, progress=not args.no_progress, out=args.out,
                     transform=args.transform, as_trained=args.as_trained, normalize_reward=args.normalize_reward)
    final = record["final"]
    print(f"{args.algo} retrained on the {record['reward_algorithm']} reward of {record['reward_task']} "
          f"(read {record['reading']}{', normalised' if record['normalize_reward'] else ''}), "
          f"judged on {record['task']}: success {final['success_rate']:.3f} "
          f"[{final['ci_low']:.3f}, {final['ci_high']:.3f}] over {final['episodes']} held-out episodes "
          f"({record['frames']} frames, {record['wall_time_s']:.0f} s)")
    return 0


def _typed_overrides(pairs: Sequence[str], algos: Sequence[str]) -> dict:
    """``--set`` pairs for a sweep: each typed by the first algorithm that has the field."""


    out: dict = {}
    for pair in pairs:
        key = pair.split("=", 1)[0]
        owner = next((a for a in algos if key in {f.name for f in dataclasses.fields(learner_class(a).Config)}), None)
        if owner is None:
            raise PagarBenchError(f"--set {key}: no algorithm of this sweep ({', '.join(algos)}) has that option")
        out.update(_parse_overrides([pair], owner))
    return out


def _cmd_sweep(args: argparse.Namespace) -> int:

    algos = args.algos.split(",") if args.algos else None
    config = SweepConfig(
        results=args.results, suite=args.suite, tasks=args.tasks.split(",") if args.tasks else None, algos=algos,
        demos=parse_int_list(args.demos, "--demos") if args.demos else None,
        seeds=parse_int_list(args.seeds, "--seeds") if args.seeds else None, frames=args.frames,
        checkpoints=args.checkpoints, eval_episodes=args.eval_episodes, final_eval_episodes=args.final_eval_episodes,
        demo_quality=args.demo_quality, demo_task=args.demo_task, protocol=args.protocol,
        overrides=_typed_overrides(args.set or [], algos or (suite(args.suite).algos if args.suite else [])),
        backend=args.backend, workers=args.workers, ray_address=args.ray_address, artifacts=not args.no_artifacts,
        publish_to=args.publish_to, transfer=args.transfer)
    if args.dry_run:

        todo, done, damaged = plan(args.results, grid(config), move=False)
        for cell in todo:
            print(f"{'damaged' if cell.name in damaged else 'missing'}  {cell.name} ({cell.run.frames:,} frames)")
        print(f"{len(done)} done, {len(todo)} to run")
        return 0
    try:
        report = sweep(config, progress=not args.no_progress)
    except KeyboardInterrupt:
        print(f"\npagar-bench: sweep interrupted; finished runs are kept in {args.results}/runs, "
              "the same command resumes it", file=sys.stderr)
        return 130
    print(f"sweep: {report.already_done + len(report.completed)}/{report.total} runs done "
          f"({len(report.completed)} this time, {report.wall_time_s:.0f} s) in {args.results}/runs")
    if report.failed:
        print(f"pagar-bench: {len(report.failed)} run(s) failed (errors in {args.results}/failures/); "
              "running the same sweep again retries them", file=sys.stderr)
        return 1
    return 0


def _cmd_stats(args: argparse.Namespace) -> int:

    records, problems = load_records(runs_folder(args.results))
    for problem in problems:
        print(f"skipped {problem}", file=sys.stderr)
    boards = analyse(records, reps=args.reps, seed=args.seed)
    print(json.dumps(boards, indent=1, sort_keys=True) if args.json else format_report(boards))
    return 0


def _cmd_publish(args: argparse.Namespace) -> int:

    data = publish(args.results, args.out, reps=args.reps, seed=args.seed,
                   warn=lambda message: print(message, file=sys.stderr))
    print(f"published {data['runs']} runs on {len(data['boards'])} board(s) into {args.out}: "
          f"{len(data['files'])} files ({args.out}/index.html, {args.out}/README.md)")
    return 0


def _cmd_transfer(args: argparse.Namespace) -> int:
    from pagar_bench.transfer import transfer_pass

    try:
        report = transfer_pass(args.results, task=args.task, of_task=args.of_task, workers=args.workers,
                               frames=args.frames, episodes=args.episodes, progress=not args.no_progress)
    except KeyboardInterrupt:
        print("\npagar-bench: transfer interrupted; the measurements that landed are in their records, "
              "the same command carries on", file=sys.stderr)
        return 130
    print(f"transfer: {len(report.measured)} run(s) measured this time, {len(report.already)} measured before, "
          f"{len(report.no_reward)} without a saved reward ({report.wall_time_s:.0f} s)")
    if report.failed:
        print(f"pagar-bench: {len(report.failed)} measurement(s) failed; running the same command again retries them",
              file=sys.stderr)
        return 1
    if report.measured and any((Path(args.results) / up / "leaderboard.json").is_file() for up in (".", "..")):
        print(f"regenerate the leaderboards with: {PUBLISH_COMMAND}")
    return 0


def _cmd_submit(args: argparse.Namespace) -> int:

    added, present, boards, updated, rewards = submit(args.results, args.into, reward=args.reward)
    print(f"{len(added)} run(s) added to {args.into}/runs" + (f", {len(present)} already there" if present else "")
          + (f", {len(updated)} given newer transfer measurements" if updated else "")
          + (f"; the reward of {', '.join(rewards)} published beside its record" if rewards else ""))
    for name in added:
        board, why = boards[name]
        print(f"  {name}: board {board}" + (f" ({why})" if why else ""))
    if args.publish:
        publish(args.into, args.into, reps=args.reps)
        print(f"regenerated {args.into}")
    elif added or updated:
        print(f"regenerate the leaderboards with: {PUBLISH_COMMAND}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pagar-bench",
        description="Task suite, learned-reward wrappers and benchmark for PAGAR and its baselines.",
    )

    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("tasks", help="list the task suite", description="List the registered tasks.")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=_cmd_tasks)

    p = sub.add_parser("demos", help="make expert demonstrations",
                       description="Record expert demonstrations of a task (or fill the cache).")
    p.add_argument("task", help="task id, e.g. PAGAR/DoorKey-6x6-v0")
    p.add_argument("--episodes", type=int, default=10, help="number of episodes (default 10)")
    p.add_argument("--quality", choices=QUALITIES, default="optimal",
                   help="the expert's episodes (optimal, the default), with action noise (noisy), or only those "
                        "the task counts as successes (successful)")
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


    p = sub.add_parser("train", help="learn a reward and a policy from demonstrations",
                       description="Train one algorithm on one task; writes run.json, learner/ and reward/ to --out.")
    p.add_argument("--algo", choices=list(ALGORITHMS), help="the learner (required unless --resume)")
    p.add_argument("--task", help="task id, e.g. PAGAR/DoorKey-6x6-v0 (required unless --resume)")
    p.add_argument("--demos", type=int, default=10, help="expert demonstration episodes (default 10)")
    p.add_argument("--demo-quality", choices=QUALITIES, default="optimal", help="demonstration quality")
    p.add_argument("--demo-task", help="take the demonstrations from this task instead (transfer)")
    p.add_argument("--demo-seed", type=int, default=0, help="demonstration-set seed (default 0)")
    p.add_argument("--frames", type=int, default=200_000, help="env frames, every interaction counted (default 200000)")
    p.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    p.add_argument("--eval-every", type=int, default=25_000, help="frames between held-out evaluations")
    p.add_argument("--eval-episodes", type=int, default=20, help="held-out episodes per checkpoint (default 20)")
    p.add_argument("--final-eval-episodes", type=int, default=100, help="held-out episodes at the end (default 100)")
    evaluation = p.add_mutually_exclusive_group()
    evaluation.add_argument("--eval-deterministic", action="store_true", default=None,
                            help="evaluate the greedy / mean action (default for Box actions)")
    evaluation.add_argument("--eval-sampled", dest="eval_deterministic", action="store_false",
                            help="evaluate actions sampled from the policy (default for Discrete actions)")
    p.add_argument("--checkpoint-every", type=int, metavar="FRAMES",
                   help="frames between resumable checkpoints in OUT/checkpoint/ (default: every evaluation; 0: none)")
    p.add_argument("--resume", metavar="DIR",
                   help="continue the killed run in DIR from its last checkpoint to its final frame count")
    p.add_argument("--protocol", choices=list(PROTOCOLS),
                   help="the learner settings to start from (default ours, the learners' defaults; authors: the "
                        "PAGAR authors' MiniGrid code as settings); --set goes on top")
    p.add_argument("--train-curve", action="store_true",
                   help="record the training episodes' return at every iteration (train_curve: the paper's plot) "
                        "and the learner's c, J_IRL and regret gradient share (learner_curve)")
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
    reading = p.add_mutually_exclusive_group()
    reading.add_argument("--transform", choices=["log(1-D)", "-log(D)", "log(1-D)-log(D)", "g", "f"],
                         help="read a discriminator reward this way (default: the reading its card recommends, "
                              "serve_as, else as trained); log(1-D) is a cost (pays only for ending episodes well), "
                              "-log(D) a bonus; an AIRL reward reads as g (state-only) or f (shaped)")
    reading.add_argument("--as-trained", action="store_true",
                         help="read the reward as it was trained, whatever reading its card recommends")
    p.add_argument("--normalize-reward", action=argparse.BooleanOptionalAction, default=None,
                   help="the agent learns from the reward over its discounted return's running std (SB3's "
                        "VecNormalize, rewards only; default: on for MiniGrid tasks, off otherwise)")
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


    p = sub.add_parser("sweep", help="run a grid of (task, algorithm, demos, seed), resumably",
                       description="Run every missing cell of a grid of runs into RESULTS/runs/<cell>.json; "
                                   "killed and started again, it runs only what is missing.")
    p.add_argument("--suite", choices=list(SUITES), help="a suite: its tasks, budgets and evaluation schedule "
                                                        "(flags below narrow or override it)")
    p.add_argument("--tasks", help="comma-separated task ids")
    p.add_argument("--algos", help="comma-separated algorithms (" + ", ".join(ALGORITHMS) + ")")
    p.add_argument("--demos", help="demonstration counts, e.g. 1,10")
    p.add_argument("--seeds", help="run seeds, e.g. 0-9 or 0,3,5-7")
    p.add_argument("--frames", type=int, help="frames per run, every interaction counted (default: the suite's "
                                              "or the task's budget)")
    p.add_argument("--checkpoints", type=int, help="held-out evaluations along each run (default: the suite's, or 10)")
    p.add_argument("--eval-episodes", type=int, help="held-out episodes per checkpoint")
    p.add_argument("--final-eval-episodes", type=int, help="held-out episodes at the end")
    p.add_argument("--demo-quality", choices=QUALITIES, default="optimal", help="demonstration quality")
    p.add_argument("--demo-task", help="transfer: every task learns from this task's demonstrations "
                                       "(default: the suite's, else each task's own)")
    p.add_argument("--protocol", choices=list(PROTOCOLS),
                   help="the learner settings every run starts from (default: the suite's, else ours); --set goes "
                        "on top (a protocol other than the suite's puts the runs on another board)")
    p.add_argument("--set", action="append", metavar="FIELD=VALUE",
                   help="learner option for every algorithm that has it (repeatable)")
    p.add_argument("--results", required=True, help="results folder (runs/, artifacts/, failures/)")
    p.add_argument("--backend", choices=list(BACKENDS), default="local",
                   help="local process pool (default) or Ray (pip install 'pagar-bench[ray]')")
    p.add_argument("--workers", type=int, help="runs at once (default: the core count; Ray: the cluster's CPUs)")
    p.add_argument("--ray-address", help="Ray cluster address for ray.init (default: start a local Ray)")
    p.add_argument("--no-artifacts", action="store_true", help="keep only the run records, not learner/ and reward/")
    p.add_argument("--publish-to", metavar="LEADERBOARDS",
                   help="publish the finished runs into this leaderboards folder after each one lands")
    p.add_argument("--transfer", action="store_true",
                   help="after each run, train a fresh agent on its saved reward alone for the run's protagonist "
                        "frames and add the result to its record (the transfer metric; `pagar-bench transfer` "
                        "measures runs that lack it)")
    p.add_argument("--dry-run", action="store_true", help="list the cells still to run, run nothing")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_sweep)

    for name, helptext, func in (("stats", "aggregate statistics of run records (rliable)", _cmd_stats),
                                 ("publish", "regenerate leaderboards from run records", _cmd_publish)):
        p = sub.add_parser(name, help=helptext, description=helptext[0].upper() + helptext[1:] + ": IQM and mean "
                           "with stratified-bootstrap 95%% CIs, optimality gap, probability of improvement, "
                           "acceptable runs, per board (suite x demonstrations).")
        p.add_argument("results", help="a results folder (with runs/) or a folder of run JSON files")
        p.add_argument("--reps", type=int, default=None,
                       help=f"bootstrap resamples of every interval (default {DEFAULT_REPS:,}, "
                            f"{IMPROVEMENT_REPS:,} for P(X > Y))")
        p.add_argument("--seed", type=int, default=0, help="bootstrap seed (default 0)")
        p.set_defaults(func=func)
        if name == "stats":
            p.add_argument("--json", action="store_true", help="print the numbers as JSON")
        else:
            p.add_argument("--out", default="leaderboards", help="leaderboard folder (default leaderboards)")

    p = sub.add_parser("transfer", help="a fresh agent on each run's saved reward alone (the transfer metric)",
                       description="For every record of RESULTS with its saved reward beside it (a sweep's "
                                   "artifacts/<cell>/reward/, a leaderboard's runs/<suite>/<cell>.reward/) and no "
                                   "measurement on the task yet: train a fresh SB3 agent (PPO with the paper's MiniGrid "
                                   "settings for Discrete actions, SAC for Box) on that reward alone for the run's "
                                   "protagonist frames, judge it on 100 held-out episodes by the task's own predicate, "
                                   "and add the result to the record's transfer list. Resumable: killed and started "
                                   "again, it measures only what is missing.")
    p.add_argument("results", help="a sweep's results folder, a leaderboards folder or its runs/")
    p.add_argument("--task", help="train and judge the fresh agents on this task (default: each run's own)")
    p.add_argument("--of-task", metavar="TASK", help="only the runs learned on this task (e.g. SimpleCrossingS9N1 "
                                                     "with --task SimpleCrossingS9N2)")
    p.add_argument("--workers", type=int, help="measurements at once, one process each (default: the core count)")
    p.add_argument("--frames", type=int, help="the fresh agent's frames (default: each run's protagonist frames; "
                                              "other budgets are kept in the record but not shown on the boards)")
    p.add_argument("--episodes", type=int, default=100, help="held-out episodes (default 100, what the boards show)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_transfer)

    p = sub.add_parser("submit", help="validate external results and add them to the leaderboards",
                       description="Validate a run record (or a JSON list of them) against the published schema "
                                   "(pagar_bench/schemas/run.schema.json) and add it to INTO/runs.")
    p.add_argument("results", help="RESULTS.json: one run record or a list of them")
    p.add_argument("--into", default="leaderboards", help="leaderboard folder (default leaderboards)")
    p.add_argument("--reward", metavar="DIR",
                   help="the run's saved reward (config.json + model.safetensors), published beside its record; "
                        "one-run submissions only (default: RESULTS.reward/ beside RESULTS.json, if there)")
    p.add_argument("--publish", action="store_true", help="regenerate the leaderboards afterwards")
    p.add_argument("--reps", type=int, default=None, help="bootstrap resamples when publishing (default: publish's)")
    p.set_defaults(func=_cmd_submit)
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
