"""The continuous family: MuJoCo InvertedPendulum, gymnasium-robotics PointMaze and FetchReach.

Goal-conditioned envs have their dict observation flattened into one Box (keys in sorted
order: achieved_goal, desired_goal, observation) so that every SB3 algorithm and every
reward network takes them unchanged.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from pagar_bench.tasks.spec import EpisodeOutcome, TaskSpec


def balanced_whole_horizon(outcome: EpisodeOutcome) -> bool:
    """InvertedPendulum success: never fell (no termination) for the whole horizon."""
    return bool(outcome.truncated and not outcome.terminated and outcome.length >= 1000)


def goal_reached(outcome: EpisodeOutcome) -> bool:
    """Goal-env success: the env's own goal test holds on the episode's last step."""
    info = outcome.info
    flag = info.get("is_success", info.get("success", False))
    return bool(float(flag) > 0.5)


def _robotics(env_id: str, **kwargs: Any) -> gym.Env:
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    return gym.wrappers.FlattenObservation(gym.make(env_id, **kwargs))


def make_inverted_pendulum(**kwargs: Any) -> gym.Env:
    return gym.make("InvertedPendulum-v5", **kwargs)


def make_point_maze(**kwargs: Any) -> gym.Env:
    # continuing_task=False: the episode ends when the goal is reached.
    kwargs.setdefault("continuing_task", False)
    return _robotics("PointMaze_UMaze-v3", **kwargs)


def make_fetch_reach(**kwargs: Any) -> gym.Env:
    return _robotics("FetchReach-v4", **kwargs)


def continuous_specs() -> list[TaskSpec]:
    return [
        TaskSpec(
            id="PAGAR/InvertedPendulum-v0",
            family="mujoco",
            make_base=make_inverted_pendulum,
            success=balanced_whole_horizon,
            success_doc="pole kept up for all 1000 steps",
            horizon=1000,
            acceptance=0.9,
            expert="pendulum-controller",
            budgets={"frames": 200_000},
            description="InvertedPendulum-v5 (MuJoCo)",
        ),
        TaskSpec(
            id="PAGAR/PointMaze-UMaze-v0",
            family="robotics",
            make_base=make_point_maze,
            success=goal_reached,
            success_doc="ball within 0.45 of the goal (episode ends there)",
            horizon=300,
            acceptance=0.9,
            expert="pointmaze-waypoints",
            budgets={"frames": 1_000_000},
            description="PointMaze_UMaze-v3, goal reached ends the episode, flattened observation",
        ),
        TaskSpec(
            id="PAGAR/FetchReach-v0",
            family="robotics",
            make_base=make_fetch_reach,
            success=goal_reached,
            success_doc="gripper within 0.05 of the goal at episode end",
            horizon=50,
            acceptance=0.9,
            expert="fetchreach-controller",
            budgets={"frames": 200_000},
            description="FetchReach-v4, flattened observation",
        ),
    ]
