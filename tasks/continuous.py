"""The continuous family: MuJoCo control and locomotion, gymnasium-robotics mazes and Fetch.

MuJoCo: InvertedPendulum (balanced the whole horizon) and the five locomotion tasks Hopper,
Walker2d, HalfCheetah, Ant, Swimmer (success = episode return at least a stated threshold:
the paper's reduction of an ordinary RL task to its task form; see
:data:`LOCOMOTION_THRESHOLDS` for the rule). gymnasium-robotics: PointMaze UMaze and Medium,
AntMaze UMaze, FetchReach and FetchPush (success = the env's own goal test).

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


class ReturnAtLeast:
    """Success of an ordinary RL task: the episode's return is at least ``threshold``.

    A class rather than a closure so the threshold is readable (``spec(id).success.threshold``)
    and shows in ``repr``.
    """

    def __init__(self, threshold: float):
        self.threshold = float(threshold)

    def __call__(self, outcome: EpisodeOutcome) -> bool:
        return bool(outcome.episode_return >= self.threshold)

    def __repr__(self) -> str:
        return f"ReturnAtLeast({self.threshold:g})"


# The locomotion thresholds, by one rule for all five tasks:
#
#     threshold = random + 0.8 * (reference - random), rounded to an integer,
#
# i.e. 80% of the way from a uniformly random policy to the return the field expects of a
# trained expert after 1M steps. ``random``: mean return of the uniformly random policy on
# the first 100 held-out evaluation seeds (gymnasium v5 envs), the figure
# benchmarks/reference_returns.py wrote into reference_returns.json, rounded to 0.01 (a
# test checks the two agree). ``reference``: the expert returns taken as the field's expectation
# (Hopper 3000, Walker2d 4000, HalfCheetah 5000, Ant 3500) and, for Swimmer, which it does
# not fix, rl-baselines3-zoo's benchmark.md TQC Swimmer-v3 return after 1M steps (339.4,
# rounded to 340). 80% leaves room for an expert's spread (a Hopper that falls once in a
# while) while a policy that only stands still or crawls stays far below; the thresholds
# are fixed here, not recomputed from whatever expert is shipped, so a task never changes
# meaning when an expert is retrained. To be revisited once our trained experts' returns
# are measured (benchmarks/experts_continuous.py).
LOCOMOTION_FRACTION = 0.8
LOCOMOTION_REFERENCES: dict[str, tuple[float, float]] = {
    # task: (random policy's mean return, the field's reference expert return)
    "Hopper": (18.09, 3000.0),
    "Walker2d": (2.37, 4000.0),
    "HalfCheetah": (-283.93, 5000.0),
    "Ant": (-61.44, 3500.0),
    "Swimmer": (3.44, 340.0),
}


# task: the algorithm its shipped expert is trained with (by scripts/train_locomotion.py;
# docs/experts.md says why Ant's is SAC and Swimmer's ARS); also names the expert ("swimmer-ars")
LOCOMOTION_EXPERT_ALGOS: dict[str, str] = {
    "Hopper": "TQC", "Walker2d": "TQC", "HalfCheetah": "TQC", "Ant": "SAC", "Swimmer": "ARS",
}


def locomotion_threshold(name: str) -> float:
    """The success threshold of ``PAGAR/<name>-v0`` by the rule above."""
    random_return, reference = LOCOMOTION_REFERENCES[name]
    return float(round(random_return + LOCOMOTION_FRACTION * (reference - random_return)))


LOCOMOTION_THRESHOLDS = {name: locomotion_threshold(name) for name in LOCOMOTION_REFERENCES}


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


def _maze(env_id: str, name: str):
    """The maker ``name`` of a gymnasium-robotics maze: the episode ends when the goal is reached."""

    def make(**kwargs: Any) -> gym.Env:
        kwargs.setdefault("continuing_task", False)
        return _robotics(env_id, **kwargs)

    make.__name__ = make.__qualname__ = name
    return make


make_point_maze = _maze("PointMaze_UMaze-v3", "make_point_maze")
make_point_maze_medium = _maze("PointMaze_Medium-v3", "make_point_maze_medium")
make_ant_maze = _maze("AntMaze_UMaze-v5", "make_ant_maze")


def make_fetch_reach(**kwargs: Any) -> gym.Env:
    return _robotics("FetchReach-v4", **kwargs)


def make_fetch_push(**kwargs: Any) -> gym.Env:
    return _robotics("FetchPush-v4", **kwargs)


def _mujoco(env_id: str):
    def make(**kwargs: Any) -> gym.Env:
        return gym.make(env_id, **kwargs)

    make.__name__ = f"make_{env_id.split('-')[0].lower()}"
    return make


def locomotion_specs() -> list[TaskSpec]:
    """Hopper, Walker2d, HalfCheetah, Ant, Swimmer (gymnasium v5): return over a threshold."""
    specs = []
    for name in LOCOMOTION_REFERENCES:
        random_return, reference = LOCOMOTION_REFERENCES[name]
        threshold = LOCOMOTION_THRESHOLDS[name]
        specs.append(TaskSpec(
            id=f"PAGAR/{name}-v0",
            family="mujoco",
            make_base=_mujoco(f"{name}-v5"),
            success=ReturnAtLeast(threshold),
            success_doc=(f"episode return >= {threshold:g} (random {random_return:g} + "
                         f"{LOCOMOTION_FRACTION:g} x (reference {reference:g} - random))"),
            horizon=1000,
            acceptance=0.9,
            expert=f"{name.lower()}-{LOCOMOTION_EXPERT_ALGOS[name].lower()}",
            budgets={"frames": 1_000_000},
            description=f"{name}-v5 (MuJoCo); expert: {LOCOMOTION_EXPERT_ALGOS[name]} trained by "
                        "scripts/train_locomotion.py",
        ))
    return specs


def _goal_spec(task_id: str, make_base, env_id: str, success_doc: str, horizon: int, expert: str | None,
               frames: int, note: str = "") -> TaskSpec:
    """A gymnasium-robotics task: the env's own goal test, flattened observation."""
    return TaskSpec(
        id=task_id,
        family="robotics",
        make_base=make_base,
        success=goal_reached,
        success_doc=success_doc,
        horizon=horizon,
        acceptance=0.9,
        expert=expert,
        budgets={"frames": frames},
        description=f"{env_id}, {note}flattened observation" + ("" if expert else "; NO EXPERT YET"),
    )


MAZE_GOAL = "ball within 0.45 of the goal (episode ends there)"
ENDS_AT_GOAL = "goal reached ends the episode, "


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
        _goal_spec("PAGAR/PointMaze-UMaze-v0", make_point_maze, "PointMaze_UMaze-v3", MAZE_GOAL, 300,
                   "pointmaze-waypoints", 1_000_000, ENDS_AT_GOAL),
        _goal_spec("PAGAR/FetchReach-v0", make_fetch_reach, "FetchReach-v4",
                   "gripper within 0.05 of the goal at episode end", 50, "fetchreach-controller", 200_000),
        *locomotion_specs(),
        _goal_spec("PAGAR/PointMaze-Medium-v0", make_point_maze_medium, "PointMaze_Medium-v3", MAZE_GOAL, 600,
                   "pointmaze-waypoints", 2_000_000, ENDS_AT_GOAL),
        # expert: the maze planner steering a trained Ant actor (AntMazeWaypoints: the
        # antmaze-ant snapshot of the Ant run where shipped, else PAGAR/Ant-v0's expert)
        _goal_spec("PAGAR/AntMaze-UMaze-v0", make_ant_maze, "AntMaze_UMaze-v5",
                   "ant's torso within 0.45 of the goal (episode ends there)", 700, "antmaze-waypoints", 5_000_000,
                   ENDS_AT_GOAL + "expert: the maze planner steering an Ant actor (antmaze-ant where "
                   "shipped, else PAGAR/Ant-v0's expert), "),
        _goal_spec("PAGAR/FetchPush-v0", make_fetch_push, "FetchPush-v4",
                   "block within 0.05 of the goal at episode end", 50, "fetchpush-controller", 2_000_000),
    ]
