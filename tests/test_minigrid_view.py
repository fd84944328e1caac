"""The fast egocentric view is bit-exact with stock MiniGrid's ``gen_obs()["image"]``.

Each test steps a stock MiniGrid env and the fast one in lockstep, same seeds and same
actions, and compares every observation, reward and end flag, through resets.
"""

from __future__ import annotations

import gymnasium as gym
import minigrid  # noqa: F401  (registers the MiniGrid-* ids)
import numpy as np
import pytest
from minigrid.core.actions import Actions
from minigrid.core.world_object import Door, Key
from minigrid.minigrid_env import MiniGridEnv

import pagar_bench  # noqa: F401  (registers the PAGAR/* ids)
from pagar_bench.tasks.minigrid import MINIGRID_TASKS
from pagar_bench.wrappers.minigrid_view import EgocentricView, PaddedGridView, view_space

STEPS_PER_TASK = 3000
_GRID_ACTIONS = [Actions.pickup, Actions.drop, Actions.toggle]


def _action(rng: np.random.Generator, env: MiniGridEnv) -> int:
    # Uniform half the time; else forward-heavy walking, taking keys and toggling doors
    # when facing them and dropping and toggling at random, so that keys move and doors
    # unlock, open and close many times.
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


def _lockstep(stock: gym.Env, fast: gym.Env, steps: int, seed: int) -> dict[str, int]:
    """Step both envs with the same actions; assert identical outputs; count events."""
    rng = np.random.default_rng(seed)
    episode_seed = seed * 10_000
    counts = {"steps": 0, "episodes": 1, "carry_changes": 0, "door_changes": 0, "truncations": 0}
    obs_stock, _ = stock.reset(seed=episode_seed)
    obs_fast, _ = fast.reset(seed=episode_seed)
    base = stock.unwrapped
    for t in range(steps):
        np.testing.assert_array_equal(obs_fast, obs_stock["image"], err_msg=f"step {t}")
        action = _action(rng, base)
        front = base.grid.get(*base.front_pos)
        door_before = front.encode() if isinstance(front, Door) else None
        carried_before = base.carrying
        obs_stock, r_stock, term_stock, trunc_stock, _ = stock.step(action)
        obs_fast, r_fast, term_fast, trunc_fast, _ = fast.step(action)
        assert (r_fast, term_fast, trunc_fast) == (r_stock, term_stock, trunc_stock), f"step {t}"
        counts["steps"] += 1
        counts["carry_changes"] += base.carrying is not carried_before
        counts["door_changes"] += door_before is not None and front.encode() != door_before
        if term_stock or trunc_stock:
            np.testing.assert_array_equal(obs_fast, obs_stock["image"], err_msg=f"last step {t}")
            counts["truncations"] += bool(trunc_stock)
            counts["episodes"] += 1
            episode_seed += 1
            obs_stock, _ = stock.reset(seed=episode_seed)
            obs_fast, _ = fast.reset(seed=episode_seed)
    print(counts)
    return counts


@pytest.mark.parametrize("name", list(MINIGRID_TASKS))
def test_fast_view_matches_stock_minigrid_on_every_step(name):
    minigrid_id = MINIGRID_TASKS[name][0]
    stock = gym.make(minigrid_id)
    fast = gym.make(f"PAGAR/{name}-v0")
    counts = _lockstep(stock, fast, STEPS_PER_TASK, seed=len(name))
    assert counts["episodes"] >= 3 and counts["truncations"] >= 1
    if name.startswith("DoorKey"):
        # The comparison must have seen keys picked up and dropped and doors change state.
        assert counts["carry_changes"] >= 20, counts
        assert counts["door_changes"] >= 20, counts


def test_fast_view_is_installed_on_the_pagar_tasks():
    env = gym.make("PAGAR/DoorKey-6x6-v0")
    base = env.unwrapped
    assert isinstance(base.gen_obs.__self__, PaddedGridView)
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.uint8 and obs.shape == (7, 7, 3) and obs.flags.c_contiguous
    assert env.observation_space == view_space(7)
    assert env.observation_space.contains(obs)


def test_base_gen_obs_still_returns_minigrid_dict():
    fast = EgocentricView(gym.make("MiniGrid-DoorKey-5x5-v0").unwrapped)
    stock = gym.make("MiniGrid-DoorKey-5x5-v0").unwrapped
    fast.reset(seed=3)
    stock.reset(seed=3)
    ours, theirs = fast.unwrapped.gen_obs(), stock.gen_obs()
    assert ours.keys() == theirs.keys()
    np.testing.assert_array_equal(ours["image"], theirs["image"])
    assert (ours["direction"], ours["mission"]) == (theirs["direction"], theirs["mission"])


def test_fast_view_matches_stock_when_seeing_through_walls():
    stock = gym.make("MiniGrid-DoorKey-8x8-v0", see_through_walls=True)
    fast = EgocentricView(gym.make("MiniGrid-DoorKey-8x8-v0", see_through_walls=True).unwrapped)
    assert fast.unwrapped.see_through_walls
    counts = _lockstep(stock, fast, 1500, seed=11)
    assert counts["episodes"] >= 3 and counts["carry_changes"] >= 20 and counts["door_changes"] >= 20, counts


def test_fast_view_matches_stock_with_a_larger_view():
    stock = gym.make("MiniGrid-FourRooms-v0", agent_view_size=9)
    fast = EgocentricView(gym.make("MiniGrid-FourRooms-v0", agent_view_size=9).unwrapped)
    assert fast.observation_space.shape == (9, 9, 3)
    counts = _lockstep(stock, fast, 800, seed=12)
    assert counts["episodes"] >= 3 and counts["truncations"] >= 1, counts


def test_env_overriding_step_gets_full_reencode_and_stays_exact():
    # Dynamic obstacles move balls anywhere in step: the incremental update must not be used.
    stock = gym.make("MiniGrid-Dynamic-Obstacles-6x6-v0")
    fast = EgocentricView(gym.make("MiniGrid-Dynamic-Obstacles-6x6-v0").unwrapped)
    assert not fast.unwrapped.gen_obs.__self__.incremental
    counts = _lockstep(stock, fast, 600, seed=13)
    assert counts["episodes"] >= 10, counts  # collisions with the moving balls end episodes


def test_base_step_called_directly_is_still_exact():
    # Bypassing the wrapper leaves the view without the action hint: it must assume a change.
    fast = EgocentricView(gym.make("MiniGrid-DoorKey-5x5-v0").unwrapped)
    stock = gym.make("MiniGrid-DoorKey-5x5-v0").unwrapped
    fast.reset(seed=5)
    stock.reset(seed=5)
    rng = np.random.default_rng(5)
    for t in range(1000):
        action = _action(rng, stock)
        ours = fast.unwrapped.step(action)
        theirs = stock.step(action)
        np.testing.assert_array_equal(ours[0]["image"], theirs[0]["image"], err_msg=f"step {t}")
        if theirs[2] or theirs[3]:
            fast.reset(seed=5 + t)
            stock.reset(seed=5 + t)


def test_resync_picks_up_a_grid_edited_by_hand():
    env = EgocentricView(gym.make("MiniGrid-Empty-8x8-v0").unwrapped)
    base = env.unwrapped
    env.reset(seed=0)
    env.step(Actions.left)
    env.step(Actions.right)  # facing right from (1, 1): (3, 1) is two cells ahead, in view
    base.grid.set(3, 1, Key("red"))
    stale = base.gen_obs()["image"]
    expected = MiniGridEnv.gen_obs(base)["image"]
    assert not np.array_equal(stale, expected)  # hand edits are invisible without resync
    env.resync()
    np.testing.assert_array_equal(base.gen_obs()["image"], expected)


def test_fast_false_keeps_minigrid_gen_obs():
    env = EgocentricView(gym.make("MiniGrid-DoorKey-5x5-v0").unwrapped, fast=False)
    assert "gen_obs" not in vars(env.unwrapped)
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs, MiniGridEnv.gen_obs(env.unwrapped)["image"])
