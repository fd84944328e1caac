"""The scripted experts of the continuous family solve their tasks on held-out seeds."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import pagar_bench  # noqa: F401  (registers PAGAR/*)
from pagar_bench.experts import make_expert
from pagar_bench.experts.continuous import (
    FetchReachController,
    PendulumController,
    PointMazeWaypoints,
    _linearised_env_step,
)
from pagar_bench.tasks import eval_seeds

PENDULUM, MAZE, FETCH = "PAGAR/InvertedPendulum-v0", "PAGAR/PointMaze-UMaze-v0", "PAGAR/FetchReach-v0"


def _episode(env, expert, seed=None, noise=0.0, rng=None, options=None, obs=None):
    """Run one episode (from a fresh reset unless ``obs`` is given); return (info, length, actions)."""
    if obs is None:
        obs, _ = env.reset(seed=seed, options=options)
    space = env.action_space
    actions, length = [], 0
    while True:
        action = expert(obs)
        actions.append(action)
        if noise:
            action = np.clip(action + rng.normal(0.0, noise * (space.high - space.low)), space.low, space.high)
            action = action.astype(np.float32)
        obs, _, terminated, truncated, info = env.step(action)
        length += 1
        if terminated or truncated:
            return info, length, actions


@pytest.mark.parametrize(
    "task, cls, episodes",
    [(PENDULUM, PendulumController, 5), (MAZE, PointMazeWaypoints, 10), (FETCH, FetchReachController, 10)],
)
def test_expert_succeeds_on_eval_seeds_with_actions_in_the_box(task, cls, episodes):
    env = gym.make(task)
    expert = make_expert(task, env)
    assert isinstance(expert, cls)
    for seed in eval_seeds(episodes):
        info, length, actions = _episode(env, expert, seed)
        assert info["is_success"], f"{task} seed {seed} failed after {length} steps"
        for action in actions:
            assert action.dtype == np.float32
            assert env.action_space.contains(action)
    env.close()


def test_pendulum_balances_the_whole_horizon_under_action_noise():
    env = gym.make(PENDULUM)
    expert = PendulumController(env)
    rng = np.random.default_rng(0)
    for seed in eval_seeds(3, start=100):
        info, length, _ = _episode(env, expert, seed, noise=0.1, rng=rng)
        assert length == 1000 and info["is_success"]


def test_pendulum_gain_stabilises_the_linearised_env_step():
    env = gym.make(PENDULUM)
    expert = PendulumController(env)
    base = env.unwrapped
    A, B = _linearised_env_step(base.model, base.frame_skip)
    assert np.max(np.abs(np.linalg.eigvals(A))) > 1.0  # upright is unstable on its own
    assert np.max(np.abs(np.linalg.eigvals(A - B @ expert.gain))) < 0.99
    # Pole leaning right (positive angle): push the cart right, under it.
    env.reset(seed=0)
    base.set_state(np.array([0.0, 0.1]), np.zeros(2))
    assert expert(None)[0] > 0.5


def test_pointmaze_goes_round_the_u_from_one_arm_to_the_other():
    env = gym.make(MAZE)
    expert = PointMazeWaypoints(env)
    # U-maze cells: (3, 1) bottom-left arm, (1, 1) top-left arm; a wall row between them.
    info, length, _ = _episode(env, expert, seed=7, options={"reset_cell": np.array([3, 1]), "goal_cell": np.array([1, 1])})
    assert info["success"] and info["is_success"]
    assert 20 < length < 300
    # The first move heads along the bottom corridor (+x), not at the wall towards the goal (+y).
    env.reset(seed=7, options={"reset_cell": np.array([3, 1]), "goal_cell": np.array([1, 1])})
    first = expert(None)
    assert first[0] > 0.5 and abs(first[0]) > abs(first[1])


def test_fetchreach_first_action_points_at_the_goal():
    env = gym.make(FETCH)
    expert = FetchReachController(env)
    obs, _ = env.reset(seed=eval_seeds(1)[0])
    gap = obs[3:6] - obs[0:3]  # desired_goal - achieved_goal in the flattened observation
    action = expert(obs)
    assert action[3] == 0.0
    cosine = action[:3] @ gap / (np.linalg.norm(action[:3]) * np.linalg.norm(gap))
    assert cosine > 0.9


@pytest.mark.parametrize("task, cls", [(MAZE, PointMazeWaypoints), (FETCH, FetchReachController), (PENDULUM, PendulumController)])
def test_expert_recovers_after_noisy_steps_and_a_reset_to_another_seed(task, cls):
    env = gym.make(task)
    expert = cls(env)
    rng = np.random.default_rng(1)
    first, second = eval_seeds(2, start=50)
    # Someone else acts for a few steps in one episode, then the env moves to another seed.
    env.reset(seed=first)
    for _ in range(3):
        env.step(env.action_space.sample())
    info, _, _ = _episode(env, expert, second)
    assert info["is_success"]
    # Mid-episode hand-over: random actions first, then the expert takes the same episode over.
    obs, _ = env.reset(seed=first)
    for _ in range(3):
        obs, *_ = env.step(np.clip(rng.normal(0.0, 0.3, env.action_space.shape), -1, 1).astype(np.float32))
    info, _, _ = _episode(env, expert, obs=obs)
    assert info["is_success"]
