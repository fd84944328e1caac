"""Long check that the fast MiniGrid view is bit-exact with stock MiniGrid, and how fast it is.

Equivalence: for every PAGAR MiniGrid task and many seeds, a stock env
(``gym.make(<MiniGrid id>)``, ``obs["image"]``) and the PAGAR env (``gym.make("PAGAR/...")``)
are stepped in lockstep with the same episode seeds and actions (random, biased toward
pickup, drop and toggle so that keys move and doors change state); every image, reward,
``terminated`` and ``truncated`` is compared. Speed: raw steps/s of each with uniformly
random actions (pre-drawn), resets included, stock and fast timed in alternating rounds
so that load from other processes hits both alike.

    python benchmarks/view_equivalence.py            # >= 100k compared steps, ~1-2 min
    python benchmarks/view_equivalence.py --profile  # also cProfile the fast env's step

Writes ``benchmarks/results/view_equivalence.json`` (atomically).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import platform
import pstats
import statistics
import time
from pathlib import Path

import gymnasium as gym
import minigrid
import numpy as np
from minigrid.core.actions import Actions
from minigrid.core.world_object import Door, Key

import pagar_bench  # noqa: F401  (registers the PAGAR/* ids)
from pagar_bench.tasks.minigrid import MINIGRID_TASKS
from pagar_bench.files import write_json_atomic
from pagar_bench.provenance import git_commit

RESULTS = Path(__file__).parent / "results" / "view_equivalence.json"
_GRID_ACTIONS = [Actions.pickup, Actions.drop, Actions.toggle]


def explorer_action(rng: np.random.Generator, env) -> int:
    """Random, but taking keys and toggling doors when facing them (as the CI test does)."""
    front = env.grid.get(*env.front_pos)
    if isinstance(front, Key) and rng.random() < 0.7:
        return int(Actions.pickup)
    if isinstance(front, Door) and rng.random() < 0.7:
        return int(Actions.toggle)
    if rng.random() < 0.5:
        return int(rng.integers(0, 7))
    if rng.random() < 0.3:
        return int(rng.choice(_GRID_ACTIONS))
    return int(rng.choice([Actions.left, Actions.right, Actions.forward, Actions.forward]))


def compare(name: str, seed: int, steps: int) -> dict:
    """Lockstep ``steps`` steps of stock and fast env; count mismatches (never stop early)."""
    stock = gym.make(MINIGRID_TASKS[name][0])
    fast = gym.make(f"PAGAR/{name}-v0")
    base = stock.unwrapped
    rng = np.random.default_rng(seed)
    episode_seed = seed * 100_000
    out = {"steps": 0, "episodes": 1, "mismatches": 0, "first_mismatch": None,
           "carry_changes": 0, "door_changes": 0}
    obs_stock, _ = stock.reset(seed=episode_seed)
    obs_fast, _ = fast.reset(seed=episode_seed)

    def check(t, what, same):
        if not same:
            out["mismatches"] += 1
            if out["first_mismatch"] is None:
                out["first_mismatch"] = {"step": t, "what": what, "episode_seed": episode_seed}

    check(-1, "reset image", np.array_equal(obs_fast, obs_stock["image"]))
    for t in range(steps):
        action = explorer_action(rng, base)
        front = base.grid.get(*base.front_pos)
        door_before = front.encode() if isinstance(front, Door) else None
        carried_before = base.carrying
        obs_stock, r_s, term_s, trunc_s, _ = stock.step(action)
        obs_fast, r_f, term_f, trunc_f, _ = fast.step(action)
        out["steps"] += 1
        out["carry_changes"] += base.carrying is not carried_before
        out["door_changes"] += door_before is not None and front.encode() != door_before
        check(t, "image", np.array_equal(obs_fast, obs_stock["image"]))
        check(t, "reward/terminated/truncated", (r_f, term_f, trunc_f) == (r_s, term_s, trunc_s))
        if term_s or trunc_s or term_f or trunc_f:
            episode_seed += 1
            out["episodes"] += 1
            obs_stock, _ = stock.reset(seed=episode_seed)
            obs_fast, _ = fast.reset(seed=episode_seed)
            check(t, "reset image", np.array_equal(obs_fast, obs_stock["image"]))
    return out


def step_rate(env: gym.Env, actions: list[int]) -> float:
    """Steps per second over ``actions``, resetting whenever an episode ends."""
    start = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return len(actions) / (time.perf_counter() - start)


def speed(name: str, steps: int, rounds: int, seed: int = 0) -> dict:
    stock = gym.make(MINIGRID_TASKS[name][0])
    fast = gym.make(f"PAGAR/{name}-v0")
    stock.reset(seed=seed)
    fast.reset(seed=seed)
    actions = np.random.default_rng(seed).integers(0, 7, steps).tolist()
    step_rate(stock, actions[: steps // 10])  # warm up (pattern memo, caches)
    step_rate(fast, actions)
    rates_stock, rates_fast = [], []
    for _ in range(rounds):
        rates_stock.append(step_rate(stock, actions[: max(steps // 10, 1)]))
        rates_fast.append(step_rate(fast, actions))
    s, f = statistics.median(rates_stock), statistics.median(rates_fast)
    return {"stock_steps_per_s": round(s), "fast_steps_per_s": round(f), "ratio": round(f / s, 2),
            "ratio_per_round": [round(b / a, 2) for a, b in zip(rates_stock, rates_fast)]}


def layers(name: str, steps: int, rounds: int) -> dict:
    """us per step of each layer of ``gym.make("PAGAR/<name>-v0")``, innermost first.

    Layers are timed in turn within each round (so that load hits all alike), best round kept.
    """
    env = gym.make(f"PAGAR/{name}-v0")
    chain = [env]
    while hasattr(chain[-1], "env"):
        chain.append(chain[-1].env)
    chain.reverse()
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 7, steps // 4).tolist()
    best = [0.0] * len(chain)
    for _ in range(4 * rounds):
        for k, layer in enumerate(chain):
            best[k] = max(best[k], step_rate(layer, actions))
    return {type(layer).__name__: round(1e6 / rate, 2) for layer, rate in zip(chain, best)}


def profile(name: str, steps: int) -> str:
    env = gym.make(f"PAGAR/{name}-v0")
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 7, steps).tolist()
    prof = cProfile.Profile()
    prof.runcall(step_rate, env, actions)
    text = io.StringIO()
    pstats.Stats(prof, stream=text).sort_stats("tottime").print_stats(15)
    return text.getvalue()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=8, help="seeds per task (equivalence)")
    parser.add_argument("--steps", type=int, default=1600, help="steps per seed (equivalence)")
    parser.add_argument("--speed-steps", type=int, default=20_000, help="fast steps per timing round")
    parser.add_argument("--rounds", type=int, default=5, help="alternating timing rounds")
    parser.add_argument("--profile", action="store_true", help="print cProfile of the fast env")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()

    equivalence, total, mismatches = {}, 0, 0
    start = time.perf_counter()
    for name in MINIGRID_TASKS:
        runs = [compare(name, seed, args.steps) for seed in range(args.seeds)]
        summary = {key: sum(r[key] for r in runs) for key in
                   ("steps", "episodes", "mismatches", "carry_changes", "door_changes")}
        summary["first_mismatch"] = next((r["first_mismatch"] for r in runs if r["first_mismatch"]), None)
        equivalence[name] = summary
        total += summary["steps"]
        mismatches += summary["mismatches"]
        print(f"{name:20s} compared {summary['steps']:7d} steps, {summary['episodes']:4d} episodes, "
              f"{summary['carry_changes']:5d} carry and {summary['door_changes']:5d} door changes: "
              f"{summary['mismatches']} mismatches", flush=True)
    print(f"equivalence: {total} steps compared, {mismatches} mismatches "
          f"({time.perf_counter() - start:.0f} s)")

    speeds = {}
    for name in MINIGRID_TASKS:
        speeds[name] = speed(name, args.speed_steps, args.rounds)
        s = speeds[name]
        print(f"{name:20s} stock {s['stock_steps_per_s']:7d} steps/s   fast {s['fast_steps_per_s']:7d} "
              f"steps/s   x{s['ratio']}", flush=True)
    layer_us = layers("DoorKey-6x6", args.speed_steps, args.rounds)
    print("DoorKey-6x6 us/step by layer (innermost first):", layer_us)

    result = {
        "benchmark": "view_equivalence",
        "steps_compared": total,
        "mismatches": mismatches,
        "equivalence": equivalence,
        "speed": speeds,
        "speed_note": "raw random-action steps/s, resets included; median of alternating rounds; "
                      "stock = gym.make(MiniGrid id), fast = gym.make(PAGAR id) with its wrappers",
        "doorkey_6x6_us_per_step_by_layer": layer_us,
        "layer_note": "each entry is the env stepped at that depth, innermost (the bare MiniGrid "
                      "env, whose fast view then lacks the action hint and re-encodes the front "
                      "cell every step) to outermost (what gym.make returns); best of rounds",
        "config": vars(args) | {"out": str(args.out)},
        "versions": {"python": platform.python_version(), "numpy": np.__version__,
                     "gymnasium": gym.__version__, "minigrid": minigrid.__version__},
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                    "load_avg_1min": os.getloadavg()[0]},
        "git_commit": git_commit(),
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    write_json_atomic(args.out, result)
    print(f"wrote {args.out}")
    if args.profile:
        print(profile("DoorKey-6x6", args.speed_steps))
    if mismatches:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
