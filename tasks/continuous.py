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


class FlatGoalEnv(gym.Env):
    """A goal-conditioned env seen as an ordinary one with a flat Box observation.

    The observation is ``concat(achieved_goal, desired_goal, observation)``. The env no
    longer offers ``compute_reward`` (its observation is not the goal-env dict any more, so
    tools such as SB3's checker and HER must not treat it as one); every other attribute of
    the goal env (``maze``, ``data``, ``model``, ...) reads through, so experts can see the
    true state via ``env.unwrapped``.
    """

    def __init__(self, goal_env: gym.Env):
        self.goal_env = goal_env
        self._flat = gym.wrappers.FlattenObservation(goal_env)
        self.observation_space = self._flat.observation_space
        self.action_space = goal_env.action_space
        self.metadata = goal_env.metadata
        self.render_mode = goal_env.render_mode

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        return self._flat.reset(seed=seed, options=options)

    def step(self, action):
        obs, reward, terminated, truncated, info = self._flat.step(action)
        # gymnasium-robotics returns numpy scalars; Gymnasium's contract is a Python float.
        return obs, float(reward), bool(terminated), bool(truncated), info

    def render(self):
        return self.goal_env.render()

    def close(self):
        self._flat.close()

    def __getattr__(self, name: str):
        if name in ("goal_env", "_flat", "compute_reward") or name.startswith("__"):
            raise AttributeError(name)
        return getattr(self.goal_env.unwrapped, name)


def _robotics(env_id: str, **kwargs: Any) -> gym.Env:
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    return FlatGoalEnv(gym.make(env_id, **kwargs))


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
