"""The scripted MiniGrid expert: solves every layout, with shortest plans, from any state."""

from __future__ import annotations

import copy
from collections import deque

import gymnasium as gym
import numpy as np
import pytest

import pagar_bench  # noqa: F401  (registers the PAGAR/* ids)
from pagar_bench.errors import PagarBenchError
from pagar_bench.experts import make_expert
from pagar_bench.experts.minigrid import DONE, DROP, LEFT, TOGGLE, MiniGridPlanner
from pagar_bench.tasks import eval_seeds
from pagar_bench.tasks.minigrid import MINIGRID_TASKS

TASKS = [f"PAGAR/{name}-v0" for name in MINIGRID_TASKS]
DOORKEY = ["PAGAR/DoorKey-5x5-v0", "PAGAR/DoorKey-6x6-v0", "PAGAR/DoorKey-8x8-v0"]


def brute_force_shortest(env: gym.Env) -> int | None:
    """Fewest steps to the goal from the env's current state, by BFS over the simulator.

    Independent of the planner's model: it steps a copy of the real MiniGrid env with all
    seven actions (drop and done included) and tells states apart by everything the
    dynamics read (agent pose, carried object, every grid cell, every door's flags).
    """
    sim = copy.deepcopy(env.unwrapped)
    sim.gen_obs = lambda: None  # the observation plays no part in the dynamics
    sim.max_steps = 10**9
    doors = [obj for obj in sim.grid.grid if obj is not None and obj.type == "door"]

    def snapshot():
        pos = tuple(int(c) for c in sim.agent_pos)
        flags = tuple((door.is_open, door.is_locked) for door in doors)
        return pos, int(sim.agent_dir), sim.carrying, tuple(sim.grid.grid), flags

    def restore(state):
        pos, direction, carrying, cells, flags = state
        sim.agent_pos, sim.agent_dir, sim.carrying = pos, direction, carrying
        sim.grid.grid = list(cells)
        for door, (is_open, is_locked) in zip(doors, flags):
            door.is_open, door.is_locked = is_open, is_locked

    start = snapshot()
    seen = {start}
    frontier = deque([(start, 0)])
    while frontier:
        state, dist = frontier.popleft()
        for action in range(7):
            restore(state)
            _, reward, terminated, _, _ = sim.step(action)
            if terminated:
                if reward > 0:  # goal; lava ends the episode with reward 0
                    return dist + 1
                continue
            nxt = snapshot()
            if nxt not in seen:
                seen.add(nxt)
                frontier.append((nxt, dist + 1))
    return None


def run_episode(env: gym.Env, planner, seed: int, rng=None, epsilon: float = 0.0):
    obs, _ = env.reset(seed=seed)
    length = 0
    while True:
        if rng is not None and rng.random() < epsilon:
            action = int(rng.integers(7))
        else:
            action = planner(obs)
        obs, _, terminated, truncated, info = env.step(action)
        length += 1
        if terminated or truncated:
            return bool(info["is_success"]), length


@pytest.mark.parametrize("task", TASKS)
def test_planner_succeeds_on_every_eval_layout(task):
    env = gym.make(task)
    planner = make_expert(task, env)  # one planner, reused across resets to new layouts
    assert isinstance(planner, MiniGridPlanner)
    results = [run_episode(env, planner, seed)[0] for seed in eval_seeds(20)]
    assert results == [True] * 20


@pytest.mark.parametrize("task", TASKS)
def test_episode_length_equals_brute_force_shortest_path(task):
    env = gym.make(task)
    planner = MiniGridPlanner(env)
    n = 6 if task in DOORKEY else 3
    for seed in eval_seeds(n, start=100):
        env.reset(seed=seed)
        shortest = brute_force_shortest(env)
        assert planner.plan()[1] == shortest
        success, length = run_episode(env, planner, seed)
        assert success and length == shortest, (task, seed)


@pytest.mark.parametrize("task", DOORKEY[:2])
def test_plan_is_shortest_from_states_off_the_expert_path(task):
    env = gym.make(task)
    planner = MiniGridPlanner(env)
    rng = np.random.default_rng(0)
    checked = 0
    for seed in eval_seeds(8, start=200):
        env.reset(seed=seed)
        # Mix expert and random actions so the key gets carried, dropped, doors toggled.
        for _ in range(int(rng.integers(3, 15))):
            action = int(rng.integers(7)) if rng.random() < 0.5 else planner(None)
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
        else:
            assert planner.plan()[1] == brute_force_shortest(env), (task, seed)
            checked += 1
    assert checked >= 6


def test_planner_reopens_a_closed_door_and_picks_up_a_dropped_key():
    env = gym.make("PAGAR/DoorKey-6x6-v0")
    planner = MiniGridPlanner(env)
    env.reset(seed=eval_seeds(1, start=300)[0])
    base = env.unwrapped
    door = next(obj for obj in base.grid.grid if obj is not None and obj.type == "door")
    for _ in range(base.max_steps):
        if door.is_open:
            break
        env.step(planner(None))
    assert door.is_open
    env.step(TOGGLE)  # the agent faces the door it just opened: this closes it again
    assert not door.is_open and not door.is_locked
    for action in (LEFT, DROP):
        env.step(action)
    if base.carrying is not None:  # the cell on the left was not empty: try behind
        for action in (LEFT, DROP):
            env.step(action)
    assert base.carrying is None
    assert planner.plan()[1] == brute_force_shortest(env)  # closed, unlocked: the key is not needed
    door.is_locked = True  # locked again: the dropped key is needed to get through
    assert planner.plan()[1] == brute_force_shortest(env)
    picked_up = False
    for _ in range(base.max_steps):
        _, _, terminated, truncated, info = env.step(planner(None))
        picked_up |= base.carrying is not None and base.carrying.type == "key"
        if terminated or truncated:
            break
    assert picked_up and info["is_success"]


@pytest.mark.parametrize("task", TASKS)
def test_planner_recovers_from_30_percent_random_actions(task):
    # Measured with this rng on 200 eval seeds: 100% everywhere but LavaCrossingS9N1
    # (96.5%: a random "forward" facing lava ends the episode; no planner can undo it).
    env = gym.make(task)
    planner = MiniGridPlanner(env)
    rng = np.random.default_rng(0)
    results = [run_episode(env, planner, seed, rng, epsilon=0.3)[0] for seed in eval_seeds(20)]
    assert np.mean(results) >= 0.9


def test_planner_answers_done_when_the_goal_is_unreachable():
    from minigrid.core.world_object import Wall

    env = gym.make("PAGAR/SimpleCrossingS9N1-v0")
    env.reset(seed=eval_seeds(1)[0])
    base = env.unwrapped
    grid = base.grid
    goal = next(i for i, obj in enumerate(grid.grid) if obj is not None and obj.type == "goal")
    gx, gy = goal % grid.width, goal // grid.width
    for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        if grid.get(gx + dx, gy + dy) is None:
            grid.set(gx + dx, gy + dy, Wall())
    assert MiniGridPlanner(env).plan() == (DONE, None)


def test_planner_refuses_a_non_minigrid_env():
    with pytest.raises(PagarBenchError, match="MiniGrid"):
        MiniGridPlanner(gym.make("CartPole-v1"))
