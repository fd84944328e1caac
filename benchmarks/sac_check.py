"""SAC's learning check (issue 34): SB3's SAC against ours at identical settings, env reward.

    python benchmarks/sac_check.py                                   # Hopper, 300k steps, seeds 0 1 2
    python benchmarks/sac_check.py --jobs 2                          # two runs at once (one process each)
    python benchmarks/sac_check.py --impls sb3 ours ours:bfloat16    # also ours with bfloat16 matmuls
    python benchmarks/sac_check.py --steps 5000 --seeds 0 --eval-every 2500 --set learning_starts=1000 \
        --out /tmp/sac_check                                         # a smoke test

Each run trains one implementation on one seed for ``--steps`` env steps (one env, one
gradient step per env step) with SB3's SAC defaults (256x256 ReLU, batch 256, buffer 1M, lr
3e-4, tau 0.005, gamma 0.99, automatic entropy with target -|A|) and rl-zoo's MuJoCo
``learning_starts`` (``SACConfig``'s defaults, which both sides are built from), and every
``--eval-every`` steps plays ``--eval-episodes`` held-out episodes with the deterministic
action (tanh of the mean). A run's final return is the mean of the last ``--final-evals`` x
``--eval-episodes`` evaluation episodes. ``--set FIELD=VALUE`` changes a ``SACConfig``
setting on both sides. Implementations: ``sb3`` (stable_baselines3.SAC),
``ours`` (``pagar_bench.algorithms.sac.SACAgent`` at its defaults), ``ours:PRECISION`` (with
``SACConfig.precision``), ``ours:PRECISION:compile`` (and ``SACConfig.compile``).

Resumable per run: each finished run is written to ``OUT/runs/<impl>-seed<k>-<steps>.json``
(atomically) and skipped when the script is run again with the same settings; a run stopped
midway starts over. The table (final return per seed, mean and std over seeds, ours minus
SB3 with its standard error) is printed and written to ``OUT/summary.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "benchmarks" / "results" / "sac_check"


def sac_config(impl: str, overrides: dict[str, Any] | None = None):
    """The ``SACConfig`` of implementation ``impl`` with ``overrides`` (``sb3`` reads the same settings)."""
    from pagar_bench.algorithms.sac import SACConfig

    parts = impl.split(":")
    if parts[0] not in ("sb3", "ours") or (parts[0] == "sb3" and len(parts) > 1) or len(parts) > 3 \
            or (len(parts) == 3 and parts[2] != "compile"):
        raise SystemExit(f"unknown implementation {impl!r}: sb3, ours, ours:PRECISION or ours:PRECISION:compile")
    return SACConfig(**{**(overrides or {}), **({"precision": parts[1]} if len(parts) > 1 else {}),
                        "compile": len(parts) == 3})


def settings_of(args: argparse.Namespace, impl: str) -> dict[str, Any]:
    """What a run's result depends on (a finished run with other settings is not reused)."""
    settings = {"task": args.task, "impl": impl, "steps": args.steps, "eval_every": args.eval_every,
                "eval_episodes": args.eval_episodes, "final_evals": args.final_evals,
                "sac": dataclasses.asdict(sac_config(impl, args.overrides))}
    return json.loads(json.dumps(settings))  # as a run file holds them (tuples as lists)


def run(settings: dict[str, Any], seed: int, path: str) -> dict[str, Any]:
    """Train one implementation on one seed, evaluating as it goes; write the run to ``path``."""
    import numpy as np
    import torch

    torch.set_num_threads(1)
    import pagar_bench  # noqa: F401  (registers PAGAR/*)
    from pagar_bench.acceptance import evaluate
    from pagar_bench.algorithms.rollout import make_vec_env
    from pagar_bench.algorithms.sac import SACAgent
    from pagar_bench.files import write_json_atomic
    from pagar_bench.provenance import git_commit, machine, versions
    from pagar_bench.tasks import spec

    task, impl, steps, every = spec(settings["task"]), settings["impl"], settings["steps"], settings["eval_every"]
    config = sac_config(impl, {k: v for k, v in settings["sac"].items() if k not in ("precision", "compile")})
    start = time.perf_counter()
    if impl == "sb3":
        from stable_baselines3 import SAC

        venv = make_vec_env(task, config.n_envs, seed)
        action_dim = int(np.prod(venv.action_space.shape))
        # every SACConfig setting as SB3 names it (alpha: the start of "auto", or the fixed value)
        model = SAC("MlpPolicy", venv, learning_rate=config.lr, buffer_size=config.buffer_size,
                    learning_starts=config.learning_starts, batch_size=config.batch_size, tau=config.tau,
                    gamma=config.gamma, train_freq=config.train_freq, gradient_steps=config.gradient_steps,
                    target_update_interval=config.target_update_interval,
                    ent_coef=f"auto_{config.alpha}" if config.auto_alpha else config.alpha,
                    target_entropy=config.target_entropy * action_dim,
                    policy_kwargs={"net_arch": list(config.hidden)}, seed=seed, device="cpu", verbose=0)
        done = 0

        def train_to(target: int) -> None:
            nonlocal done
            model.learn(target - done, reset_num_timesteps=done == 0)
            done = target

        def frames() -> int:
            return model.num_timesteps

        policy = model
    else:
        agent = SACAgent(task, config, seed)

        def train_to(target: int) -> None:
            while agent.frames < target:
                agent.round()

        def frames() -> int:
            return agent.frames

        policy = agent.model
    curve = []
    targets = list(range(every, steps, every)) + [steps]
    for target in targets:
        train_to(target)
        result = evaluate(policy, task, episodes=settings["eval_episodes"], deterministic=True)
        curve.append({"steps": frames(), "mean_return": result.mean_return, "std_return": result.std_return,
                      "mean_length": result.mean_length, "wall_s": round(time.perf_counter() - start, 1)})
        print(f"{impl} seed {seed} step {frames()}: return {result.mean_return:.1f} "
              f"({curve[-1]['wall_s']} s)", flush=True)
    last = curve[-settings["final_evals"]:]
    final = sum(p["mean_return"] for p in last) / len(last)  # every evaluation plays as many episodes
    record = {"settings": settings, "seed": seed, "curve": curve, "final_return": final,
              "final_episodes": len(last) * settings["eval_episodes"], "wall_s": round(time.perf_counter() - start, 1),
              "frames_per_s": steps / (time.perf_counter() - start), "versions": versions(),
              "git_commit": git_commit(), "machine": machine()}
    write_json_atomic(Path(path), record)
    return record


def summarise(impls: list[str], records: dict[tuple[str, int], dict], seeds: list[int]) -> dict[str, Any]:
    """Final return per seed, mean and std over seeds, and each ``ours*`` minus ``sb3``."""
    rows = {}
    for impl in impls:
        finals = [records[impl, s]["final_return"] for s in seeds if (impl, s) in records]
        mean = sum(finals) / len(finals) if finals else math.nan
        std = math.sqrt(sum((x - mean) ** 2 for x in finals) / (len(finals) - 1)) if len(finals) > 1 else math.nan
        rows[impl] = {"final_returns": finals, "seeds": [s for s in seeds if (impl, s) in records], "mean": mean,
                      "std": std, "frames_per_s": [records[impl, s]["frames_per_s"] for s in seeds
                                                   if (impl, s) in records]}
    base = rows.get("sb3")
    for impl, row in rows.items():
        if impl == "sb3" or not base or not row["final_returns"] or not base["final_returns"]:
            continue
        # the difference of the means and its standard error (Welch); "within noise": |diff| <= 2 SE
        se2 = sum((r["std"] ** 2 / len(r["final_returns"])) if len(r["final_returns"]) > 1 else math.nan
                  for r in (row, base))
        row["minus_sb3"] = row["mean"] - base["mean"]
        row["se"] = math.sqrt(se2) if se2 == se2 else math.nan
        row["within_noise"] = bool(abs(row["minus_sb3"]) <= 2 * row["se"]) if row["se"] == row["se"] else None
    return rows


def json_rows(rows: dict[str, Any]) -> dict[str, Any]:
    """``rows`` with NaN (a statistic of too few seeds) as null, for standard JSON."""
    return {impl: {k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in row.items()}
            for impl, row in rows.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="PAGAR/Hopper-v0")
    parser.add_argument("--steps", type=int, default=300_000, help="env steps per run")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--impls", nargs="+", default=["sb3", "ours"],
                        help="sb3, ours, ours:PRECISION, ours:PRECISION:compile")
    parser.add_argument("--eval-every", type=int, default=10_000, help="steps between evaluations")
    parser.add_argument("--eval-episodes", type=int, default=10, help="held-out episodes per evaluation")
    parser.add_argument("--final-evals", type=int, default=5,
                        help="the final return averages the episodes of the last this many evaluations")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help="SACConfig override for every implementation (JSON value), e.g. learning_starts=1000")
    parser.add_argument("--jobs", type=int, default=1, help="runs trained at once (one process each)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="folder of the runs and the summary")
    args = parser.parse_args(argv)
    args.overrides = {}
    for item in args.set:
        key, _, value = item.partition("=")
        try:
            args.overrides[key] = json.loads(value)
        except json.JSONDecodeError:
            args.overrides[key] = value
    if {"precision", "compile"} & set(args.overrides):
        parser.error("precision and compile are part of an implementation's name (ours:bfloat16:compile), not --set")
    if min(args.steps, args.eval_every, args.eval_episodes, args.final_evals, args.jobs) < 1:
        parser.error("--steps, --eval-every, --eval-episodes, --final-evals and --jobs must be positive")
    for impl in args.impls:
        sac_config(impl, args.overrides)
    from pagar_bench.files import write_json_atomic
    from pagar_bench.provenance import git_commit, machine, versions

    runs_dir = args.out / "runs"
    records: dict[tuple[str, int], dict] = {}
    todo = []
    for impl in args.impls:
        settings = settings_of(args, impl)
        for seed in args.seeds:
            path = runs_dir / f"{impl.replace(':', '_')}-seed{seed}-{args.steps}.json"
            if path.is_file():
                old = json.loads(path.read_text())
                if old.get("settings") == settings:
                    records[impl, seed] = old
                    print(f"{impl} seed {seed}: done before ({path.name}), final return {old['final_return']:.1f}")
                    continue
                raise SystemExit(f"{path} holds a run with other settings; move it or pass another --out")
            todo.append((settings, seed, str(path)))
    if args.jobs > 1 and len(todo) > 1:
        with ProcessPoolExecutor(min(args.jobs, len(todo))) as pool:
            for (settings, seed, _), record in zip(todo, pool.map(run, *zip(*todo))):
                records[settings["impl"], seed] = record
    else:
        for settings, seed, path in todo:
            records[settings["impl"], seed] = run(settings, seed, path)

    rows = summarise(args.impls, records, args.seeds)
    episodes = args.final_evals * args.eval_episodes
    print(f"\nSAC on {args.task}, {args.steps:,} steps, final return: the mean of the last {episodes} "
          "evaluation episodes (deterministic action)")
    header = f"{'implementation':24s} " + " ".join(f"{'seed ' + str(s):>9s}" for s in args.seeds) \
        + f" {'mean':>9s} {'std':>8s} {'- sb3':>9s} {'± SE':>8s} {'frames/s':>9s}"
    print(header)
    print("-" * len(header))
    for impl, row in rows.items():
        cells = dict(zip(row["seeds"], row["final_returns"]))
        diff = f"{row['minus_sb3']:9.1f} {row['se']:8.1f}" if "minus_sb3" in row else f"{'':9s} {'':8s}"
        fps = sum(row["frames_per_s"]) / len(row["frames_per_s"]) if row["frames_per_s"] else math.nan
        print(f"{impl:24s} " + " ".join(f"{cells[s]:9.1f}" if s in cells else f"{'-':>9s}" for s in args.seeds)
              + f" {row['mean']:9.1f} {row['std']:8.1f} {diff} {fps:9.1f}")
    write_json_atomic(args.out / "summary.json", {
        "benchmark": "sac_check", "task": args.task, "steps": args.steps, "seeds": args.seeds,
        "eval": {"every": args.eval_every, "episodes": args.eval_episodes, "final_evals": args.final_evals,
                 "deterministic": True},
        "rows": json_rows(rows), "command": "python benchmarks/sac_check.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "versions": versions(), "git_commit": git_commit(), "machine": machine()})
    print(f"\nwrote {args.out / 'summary.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
