"""Throughput, side by side in one run: raw env steps/s and training frames/s.

Every measurement runs in a fresh process (one torch thread), one at a time, so its peak
resident memory is its own and the two cores are not shared between measurements.

- raw env steps/s with random actions (resets included): stock MiniGrid vs the PAGAR/
  env, and their ratio; stock MiniGrid once more with the actions as Python ints (a numpy
  integer action costs stock MiniGrid ~3 us per comparison with its IntEnum actions; the
  PAGAR/ env converts it), to show which part of the gain that is; the same for
  InvertedPendulum;
- training frames/s, every env interaction counted: plain SB3 PPO on the stock env (SB3's
  MlpPolicy over minigrid's image, DummyVecEnv(8)), SB3 PPO on the PAGAR/ env with the
  paper's encoder, our PPO loop on the env's reward, and our GAIL and PAGAR-GAIL (the
  paper's settings: 16 envs x 128 steps per policy, 4 epochs of minibatch 256, 4
  full-batch reward steps), each also as a ratio to the stock env's raw step rate;
- whole runs as a sweep makes them (``training.train`` into a folder, checkpoints and all) of
  GAIL on PAGAR/Hopper-v0 (the ``hopper`` suite's budget and evaluation schedule) and on
  PAGAR/DoorKey-6x6-v0 (the ``minigrid`` suite's): wall time, the share of it spent in
  held-out evaluation, the episodes played, and the frames/s all in;
- peak resident memory of each.

    python benchmarks/throughput.py            # writes benchmarks/results/throughput.json
    python benchmarks/throughput.py --no-runs  # without the whole runs (minutes each)
    python benchmarks/throughput.py --sac      # only SB3's SAC against ours (throughput_sac.json)

``--sac``: training frames/s of SB3's SAC and of ours (:mod:`pagar_bench.algorithms.sac`) at
the same settings (SB3's SAC defaults, one env, one gradient step per env step), each in its
own process with one torch thread, measured in alternating turns after the random-action
phase so that both see the same load; wall-clock and CPU-time rates and their ratios.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import resource
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def raw_steps(env_id: str, steps: int, python_ints: bool = False) -> dict:
    import gymnasium as gym

    import pagar_bench  # noqa: F401
    import minigrid  # noqa: F401

    env = gym.make(env_id)
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(steps)]
    if python_ints:  # what a numpy action costs stock MiniGrid (see wrappers/minigrid_view.py)
        actions = [int(a) for a in actions]
    start = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    elapsed = time.perf_counter() - start
    return {"steps_per_s": steps / elapsed, "peak_mb": _peak_mb()}


def sb3_ppo(env_id: str, frames: int, stock: bool) -> dict:
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    import pagar_bench  # noqa: F401

    torch.set_num_threads(1)
    if stock:
        from minigrid.wrappers import ImgObsWrapper

        venv = DummyVecEnv([lambda: ImgObsWrapper(gym.make(env_id)) for _ in range(8)])
        model = PPO("MlpPolicy", venv, n_steps=128, batch_size=256, n_epochs=4, device="cpu", seed=0)
    else:
        from pagar_bench.networks import policy_kwargs_for

        venv = DummyVecEnv([lambda: gym.make(env_id) for _ in range(16)])
        model = PPO("MlpPolicy", venv, n_steps=128, batch_size=256, n_epochs=4, learning_rate=1e-3,
                    policy_kwargs=policy_kwargs_for(venv.observation_space, "PPO"), device="cpu", seed=0)
    model.learn(2048)  # warm-up
    start = time.perf_counter()
    model.learn(frames, reset_num_timesteps=False)
    elapsed = time.perf_counter() - start
    return {"frames_per_s": frames / elapsed, "peak_mb": _peak_mb()}


def our_ppo(task: str, frames: int) -> dict:
    """Our training loop (rollouts, GAE, clipped PPO) on the env's own reward: what the
    learners cost without their reward learning."""
    import torch

    from pagar_bench.algorithms.ppo import PPOConfig, compute_gae, make_actor_critic, ppo_update
    from pagar_bench.algorithms.rollout import RolloutCollector, make_vec_env
    from pagar_bench.tasks import spec

    torch.set_num_threads(1)
    t = spec(task)
    config = PPOConfig.for_task(t)
    venv = make_vec_env(t, config.n_envs, 0)
    model = make_actor_critic(venv, config, 0)
    collector = RolloutCollector(venv, model.policy)

    def iteration() -> None:
        rollout = collector.collect(config.n_steps)
        compute_gae(rollout, rollout.env_rewards, config.gamma, config.gae_lambda)
        ppo_update(model.policy, [(rollout, True)], config)

    iteration()  # warm-up
    before = collector.frames
    start = time.perf_counter()
    while collector.frames - before < frames:
        iteration()
    elapsed = time.perf_counter() - start
    return {"frames_per_s": (collector.frames - before) / elapsed, "peak_mb": _peak_mb()}


def learner(algo: str, task: str, frames: int) -> dict:
    import torch

    from pagar_bench.algorithms import learner_class

    torch.set_num_threads(1)
    lrn = learner_class(algo)(task, demos=10, seed=0)
    lrn.learn(lrn.frames + 4096)  # warm-up
    before = lrn.frames
    start = time.perf_counter()
    lrn.learn(before + frames)
    elapsed = time.perf_counter() - start
    return {"frames_per_s": (lrn.frames - before) / elapsed, "peak_mb": _peak_mb()}


def whole_run(algo: str, task: str, suite: str) -> dict:
    """One run at the suite's budget and evaluation schedule, into a folder (checkpoints as a
    sweep writes them); the time spent in held-out evaluation is measured around every call."""
    import tempfile

    import torch

    from pagar_bench import training
    from pagar_bench.tasks.suites import suite as get_suite

    torch.set_num_threads(1)
    s = get_suite(suite)
    frames = s.tasks[task]
    run = training.RunConfig(algo=algo, task=task, demos=10, frames=frames, seed=0, eval_every=s.eval_every(frames),
                             eval_episodes=s.eval_episodes, final_eval_episodes=s.final_eval_episodes)
    spent = {"s": 0.0, "episodes": 0, "steps": 0.0}
    real = training.evaluate

    def timed(*args, **kwargs):
        start = time.perf_counter()
        result = real(*args, **kwargs)
        spent["s"] += time.perf_counter() - start
        spent["episodes"] += result.episodes
        spent["steps"] += result.mean_length * result.episodes
        return result

    training.evaluate = timed
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        record = training.train(run, Path(tmp) / "run", tensorboard=False)
        wall = time.perf_counter() - start
    return {"frames": record["frames"], "wall_s": wall, "eval_s": spent["s"], "eval_share": spent["s"] / wall,
            "eval_episodes_played": spent["episodes"], "eval_steps_played": spent["steps"],
            "eval_steps_per_s": spent["steps"] / max(spent["s"], 1e-9),
            "frames_per_s": record["frames"] / wall, "frames_per_s_without_eval": record["frames"] / (wall - spent["s"]),
            "final_success": record["final"]["success_rate"], "peak_mb": _peak_mb()}


def _sac_model(kind: str, task: str, learning_starts: int):
    """``step(n)``, ``n`` more training frames of SB3's SAC or ours at the same settings (SB3's SAC defaults, one env,
    rl-zoo's ``learning_starts``), after the random-action phase and a short warm-up of updates."""
    import torch

    import pagar_bench  # noqa: F401
    from pagar_bench.algorithms.rollout import make_vec_env
    from pagar_bench.algorithms.sac import SACAgent, SACConfig
    from pagar_bench.tasks import spec

    torch.set_num_threads(1)
    t = spec(task)
    # "ours" runs SACConfig's defaults, "ours:bfloat16" (or ":float32", ":auto") that precision,
    # "ours:PRECISION:compile" with SACConfig.compile (compiled during the warm-up, not timed)
    parts = kind.split(":")
    config = SACConfig(learning_starts=learning_starts, **({"precision": parts[1]} if len(parts) > 1 else {}),
                       compile="compile" in parts[2:])
    if kind == "sb3":
        from stable_baselines3 import SAC

        torch.manual_seed(0)
        # SB3's SAC defaults (256x256 ReLU, batch 256, buffer 1M, lr 3e-4, tau 0.005, gamma 0.99,
        # one gradient step per env step, ent_coef auto), on the same vec env as ours
        model = SAC("MlpPolicy", make_vec_env(t, 1, 0), learning_rate=config.lr, buffer_size=config.buffer_size,
                    learning_starts=config.learning_starts, batch_size=config.batch_size, tau=config.tau,
                    gamma=config.gamma, train_freq=config.train_freq, gradient_steps=config.gradient_steps,
                    policy_kwargs={"net_arch": list(config.hidden)}, device="cpu", verbose=0)
        model.learn(learning_starts + 200)

        def step(n: int) -> None:
            model.learn(n, reset_num_timesteps=False)
    else:
        agent = SACAgent(t, config, 0)
        while agent.frames < learning_starts + 200:
            agent.round()

        def step(n: int) -> None:
            target = agent.frames + n
            while agent.frames < target:
                agent.round()
    return step


def _sac_worker(kind: str, task: str, learning_starts: int, conn) -> None:
    """A measurement process: builds its SAC, then times the steps the parent asks for."""
    step = _sac_model(kind, task, learning_starts)
    conn.send("ready")
    while (n := conn.recv()) is not None:
        wall, cpu = time.perf_counter(), time.process_time()
        step(n)
        conn.send((n, time.perf_counter() - wall, time.process_time() - cpu))
    conn.send(_peak_mb())


def sac_side_by_side(task: str, steps: int, rounds: int, learning_starts: int,
                     kinds: tuple[str, ...] = ("sb3", "ours")) -> dict[str, dict]:
    """Frames/s of SB3's SAC and ours (one process each, one torch thread), measured in turns:
    ``rounds`` rounds of ``steps / rounds`` frames each, one at a time, so that both see the same
    load. Wall-clock and CPU-time rates; the ratio of ours to SB3's."""
    import os

    ctx = mp.get_context("spawn")
    workers = {}
    for kind in kinds:
        parent, child = ctx.Pipe()
        proc = ctx.Process(target=_sac_worker, args=(kind, task, learning_starts, child))
        proc.start()
        workers[kind] = (proc, parent)
    load_before = os.getloadavg()[0]
    totals = {kind: [0, 0.0, 0.0] for kind in kinds}
    try:
        for _, conn in workers.values():
            assert conn.recv() == "ready"
        for _ in range(rounds):
            for kind, (_, conn) in workers.items():
                conn.send(steps // rounds)
                for i, x in enumerate(conn.recv()):
                    totals[kind][i] += x
        peaks = {}
        for kind, (_, conn) in workers.items():
            conn.send(None)
            peaks[kind] = conn.recv()
    finally:
        for proc, _ in workers.values():
            proc.join(timeout=60)
            if proc.is_alive():
                proc.terminate()
    load = (load_before, os.getloadavg()[0])
    rows = {kind: {"frames": n, "wall_s": wall, "cpu_s": cpu, "frames_per_s": n / wall, "frames_per_cpu_s": n / cpu,
                   "peak_mb": peaks[kind], "load_avg_1min": load} for kind, (n, wall, cpu) in totals.items()}
    for kind in kinds:
        rows[kind]["ratio_to_sb3"] = rows[kind]["frames_per_s"] / rows["sb3"]["frames_per_s"]
        rows[kind]["cpu_ratio_to_sb3"] = rows[kind]["frames_per_cpu_s"] / rows["sb3"]["frames_per_cpu_s"]
    return rows


def sac_main(args, write_json_atomic, git_commit, machine, versions) -> int:
    """``--sac``: :func:`sac_side_by_side`, printed and written to ``throughput_sac.json``."""
    if "sb3" not in args.sac_kinds:
        raise SystemExit("--sac-kinds must include sb3 (the rates are relative to it)")
    out = args.out if args.out != ROOT / "benchmarks" / "results" / "throughput.json" \
        else ROOT / "benchmarks" / "results" / "throughput_sac.json"
    rows = sac_side_by_side(args.sac_task, args.sac_frames, args.sac_rounds, args.sac_learning_starts,
                            tuple(args.sac_kinds))
    print(f"{'SAC on ' + args.sac_task:32s} {'frames/s':>10s} {'/ SB3':>7s} {'frames/CPU-s':>13s} {'/ SB3':>7s} "
          f"{'peak MB':>8s}")
    for kind, r in rows.items():
        print(f"{kind:32s} {r['frames_per_s']:10.1f} {r['ratio_to_sb3']:6.2f}x {r['frames_per_cpu_s']:13.1f} "
              f"{r['cpu_ratio_to_sb3']:6.2f}x {r['peak_mb']:8.0f}")
    config = {"task": args.sac_task, "frames": args.sac_frames, "rounds": args.sac_rounds,
              "learning_starts": args.sac_learning_starts, "kinds": list(args.sac_kinds)}
    write_json_atomic(out, {"benchmark": "throughput_sac", "rows": rows, "config": config,
                            "command": "python benchmarks/throughput.py --sac", "versions": versions(),
                            "git_commit": git_commit(), "machine": machine()})
    return 0


def _isolated(fn, *args) -> dict:
    with mp.get_context("spawn").Pool(1, maxtasksperchild=1) as pool:
        return pool.apply(fn, args)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--raw-steps", type=int, default=30_000)
    parser.add_argument("--frames", type=int, default=30_000, help="training frames per measurement")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "throughput.json")
    parser.add_argument("--no-runs", dest="runs", action="store_false", help="leave out the whole runs")
    parser.add_argument("--sac", action="store_true",
                        help="only SAC side by side, SB3's SAC against ours at the same settings (issue 34); writes "
                             "benchmarks/results/throughput_sac.json unless --out")
    parser.add_argument("--sac-task", default="PAGAR/Hopper-v0")
    parser.add_argument("--sac-frames", type=int, default=3000, help="frames measured per implementation")
    parser.add_argument("--sac-rounds", type=int, default=6, help="turns the frames are measured in, alternating")
    parser.add_argument("--sac-learning-starts", type=int, default=10_000,
                        help="random-action frames before the first update (rl-zoo's MuJoCo setting)")
    parser.add_argument("--sac-kinds", nargs="+",
                        default=["sb3", "ours", "ours:bfloat16", "ours:float32:compile", "ours:bfloat16:compile"],
                        help="sb3, ours (SACConfig's defaults), ours:PRECISION, ours:PRECISION:compile")
    args = parser.parse_args(argv)
    from pagar_bench.files import write_json_atomic
    from pagar_bench.provenance import git_commit, machine, versions

    if args.sac:
        return sac_main(args, write_json_atomic, git_commit, machine, versions)

    rows: dict[str, dict] = {}
    dk, pend = "PAGAR/DoorKey-6x6-v0", "PAGAR/InvertedPendulum-v0"
    plan = [
        ("raw: stock MiniGrid-DoorKey-6x6-v0", raw_steps, ("MiniGrid-DoorKey-6x6-v0", args.raw_steps)),
        ("raw: stock, Python-int actions", raw_steps, ("MiniGrid-DoorKey-6x6-v0", args.raw_steps, True)),
        ("raw: PAGAR/DoorKey-6x6-v0", raw_steps, (dk, args.raw_steps)),
        ("train: SB3 PPO, stock env", sb3_ppo, ("MiniGrid-DoorKey-6x6-v0", args.frames, True)),
        ("train: SB3 PPO, PAGAR env", sb3_ppo, (dk, args.frames, False)),
        ("train: our PPO (env reward), PAGAR env", our_ppo, (dk, args.frames)),
        ("train: GAIL, PAGAR env", learner, ("gail", dk, args.frames)),
        ("train: PAGAR-GAIL, PAGAR env", learner, ("pagar-gail", dk, args.frames)),
        ("raw: stock InvertedPendulum-v5", raw_steps, ("InvertedPendulum-v5", args.raw_steps)),
        ("raw: PAGAR/InvertedPendulum-v0", raw_steps, (pend, args.raw_steps)),
        ("train: our PPO (env reward), PAGAR/InvertedPendulum-v0", our_ppo, (pend, args.frames)),
        ("train: GAIL, PAGAR/InvertedPendulum-v0", learner, ("gail", pend, args.frames)),
        ("train: PAGAR-GAIL, PAGAR/InvertedPendulum-v0", learner, ("pagar-gail", pend, args.frames)),
    ]
    if args.runs:
        plan += [("run: GAIL, PAGAR/Hopper-v0, hopper suite (300k frames)", whole_run, ("gail", "PAGAR/Hopper-v0", "hopper")),
                 ("run: GAIL, PAGAR/DoorKey-6x6-v0, minigrid suite (600k frames)", whole_run,
                  ("gail", dk, "minigrid"))]
    for name, fn, fargs in plan:
        rows[name] = _isolated(fn, *fargs)
        print(f"{name:56s} {rows[name]}", flush=True)
    stock = rows["raw: stock MiniGrid-DoorKey-6x6-v0"]["steps_per_s"]
    stock_pend = rows["raw: stock InvertedPendulum-v5"]["steps_per_s"]
    print(f"\n{'measurement':56s} {'per second':>12s} {'/ stock raw':>12s} {'peak MB':>9s}")
    for name, r in rows.items():
        rate = r.get("steps_per_s", r.get("frames_per_s"))
        if name.startswith("run:"):
            print(f"{name:56s} {rate:12,.0f} {'':>12s} {r['peak_mb']:9.0f}")
            print(f"{'  of its wall time, held-out evaluation':56s} {r['eval_share']:12.1%} "
                  f"({r['eval_s']:.1f} of {r['wall_s']:.1f} s, {r['eval_episodes_played']} episodes)")
            continue
        ref = stock_pend if "Pendulum" in name else stock
        r["ratio_to_stock_raw"] = rate / ref
        print(f"{name:56s} {rate:12,.0f} {rate / ref:11.2f}x {r['peak_mb']:9.0f}")
    write_json_atomic(args.out, {"benchmark": "throughput", "rows": rows, "config": vars(args) | {"out": str(args.out)},
                                 "versions": versions(), "git_commit": git_commit(), "machine": machine()})
    return 0


if __name__ == "__main__":
    sys.exit(main())
