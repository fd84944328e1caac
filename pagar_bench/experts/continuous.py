"""Scripted experts of the continuous family: InvertedPendulum, PointMaze, FetchReach, FetchPush,
and AntMaze's (a waypoint planner steering a trained Ant actor).

Each is built on one env instance and reads the env's true state (``env.unwrapped``) on
every call: an expert is a function of the current state, so it is correct after any
``reset`` (new episode, new goal) and after someone else has acted in between (the demo
recorder's noisy steps). One exception: AntMaze's also remembers the heading it last sent
the ant and how long the ant has stood still (:class:`AntMazeWaypoints` says how it tells a
new episode and what a call out of turn does).
"""

from __future__ import annotations

from collections import deque
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from pagar_bench.errors import PagarBenchError
from pagar_bench.experts.locomotion import AntExpert, ExpertNotTrainedError, SteeredAnt


def _unwrapped_with(env: gym.Env, attribute: str, expert: str) -> Any:
    base = env.unwrapped
    if not hasattr(base, attribute):
        raise PagarBenchError(
            f"{expert} needs an env whose unwrapped form has `{attribute}` "
            f"(got {type(base).__name__}); build it on the task's own env: gym.make(task_id)"
        )
    return base


def _box_clip(space: gym.spaces.Box, action: np.ndarray) -> np.ndarray:
    return np.clip(action, space.low, space.high).astype(np.float32)


def _saturate(vector: np.ndarray, limit: float = 1.0) -> np.ndarray:
    """``vector`` scaled down so no entry exceeds ``limit``: the direction is kept.

    Clipping each entry on its own would turn a mostly-sideways command diagonal and
    steer a ball into the wall it is moving along.
    """
    peak = float(np.max(np.abs(vector), initial=0.0))
    return vector * (limit / peak) if peak > limit else vector


def _discrete_lqr_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """K with u = -K x minimising sum x'Qx + u'Ru for x' = Ax + Bu (Riccati fixed point)."""
    P = Q.copy()
    for _ in range(100_000):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P_next = Q + A.T @ P @ (A - B @ K)
        converged = np.max(np.abs(P_next - P)) <= 1e-10 * max(1.0, np.max(np.abs(P)))
        P = P_next
        if converged:
            return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    raise PagarBenchError("LQR: the Riccati iteration did not converge (is the linearised system stabilisable?)")


def _linearised_env_step(model: Any, frame_skip: int, eps: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of one env step about the rest state qpos = qvel = ctrl = 0.

    Central differences over ``frame_skip`` calls of ``mj_step`` with the control held,
    on a private ``MjData``: works with any integrator (InvertedPendulum uses RK4, which
    ``mjd_transitionFD`` refuses).
    """
    data = mujoco.MjData(model)
    nq, nv, nu = model.nq, model.nv, model.nu

    def step(state: np.ndarray, ctrl: np.ndarray) -> np.ndarray:
        mujoco.mj_resetData(model, data)
        data.qpos[:], data.qvel[:], data.ctrl[:] = state[:nq], state[nq:], ctrl
        for _ in range(frame_skip):
            mujoco.mj_step(model, data)
        return np.concatenate([data.qpos, data.qvel])

    x0, u0 = np.zeros(nq + nv), np.zeros(nu)
    A = np.zeros((nq + nv, nq + nv))
    B = np.zeros((nq + nv, nu))
    for i in range(nq + nv):
        dx = np.zeros(nq + nv)
        dx[i] = eps
        A[:, i] = (step(x0 + dx, u0) - step(x0 - dx, u0)) / (2 * eps)
    for j in range(nu):
        du = np.zeros(nu)
        du[j] = eps
        B[:, j] = (step(x0, u0 + du) - step(x0, u0 - du)) / (2 * eps)
    return A, B


class PendulumController:
    """LQR state feedback for MuJoCo InvertedPendulum (``PAGAR/InvertedPendulum-v0``).

    The gain is computed once from the env's own model: a finite-difference linearisation
    of one env step (``frame_skip`` physics steps under the same control) about the
    upright rest state, then the discrete Riccati equation. The
    state is read from ``env.unwrapped.data`` as ``[qpos, qvel]``, the order of the
    observation.

    Args:
        env: an InvertedPendulum env (any wrapping).
        state_cost: diagonal of Q over ``[cart pos, pole angle, cart vel, pole ang vel]``.
        action_cost: R, the cost of one unit of control squared.
    """

    def __init__(
        self,
        env: gym.Env,
        state_cost: tuple[float, float, float, float] = (0.1, 100.0, 0.1, 0.1),
        action_cost: float = 0.1,
    ):
        self._base = _unwrapped_with(env, "data", "PendulumController")
        self.action_space = env.action_space
        model = self._base.model
        if model.nq != 2 or model.nv != 2 or model.nu != 1:
            raise PagarBenchError(
                f"PendulumController expects the cart-pole model (nq=2, nv=2, nu=1), got "
                f"nq={model.nq}, nv={model.nv}, nu={model.nu}"
            )
        frame_skip = int(getattr(self._base, "frame_skip", 1))
        A, B = _linearised_env_step(model, frame_skip)
        self.gain = _discrete_lqr_gain(A, B, np.diag(state_cost), np.array([[action_cost]]))

    def __call__(self, obs: Any) -> np.ndarray:
        data = self._base.data
        state = np.concatenate([data.qpos, data.qvel])
        return _box_clip(self.action_space, -self.gain @ state)


class MazeWaypoints:
    """The waypoint planner of the gymnasium-robotics mazes (PointMaze, AntMaze).

    :meth:`target`: breadth-first search over the maze's free cells from the agent's cell
    to the goal's cell; the target is the farthest cell centre on that path that the agent
    can reach in a straight line keeping ``clearance`` from every wall (the exact goal once
    it is in sight). Subclasses name the env of the moving body (``BODY``: its ``data.qpos[:2]``
    is the agent's position) and turn the target into an action.

    Raises :class:`PagarBenchError` when the goal's cell cannot be reached from the agent's.
    """

    BODY = ""

    def __init__(self, env: gym.Env, clearance: float):
        self._base = _unwrapped_with(env, "maze", type(self).__name__)
        self.action_space = env.action_space
        self.clearance = clearance
        maze = self._base.maze
        self._free = np.array([[cell != 1 for cell in row] for row in maze.maze_map], dtype=bool)
        walls = np.argwhere(~self._free)
        self._wall_centres = np.array([maze.cell_rowcol_to_xy(cell) for cell in walls], dtype=float).reshape(-1, 2)
        self._half_cell = 0.5 * float(maze.maze_size_scaling)

    def _cell(self, xy: np.ndarray) -> tuple[int, int]:
        row, col = self._base.maze.cell_xy_to_rowcol(xy)
        return int(row), int(col)

    def _is_free(self, cell: tuple[int, int]) -> bool:
        row, col = cell
        rows, cols = self._free.shape
        return 0 <= row < rows and 0 <= col < cols and bool(self._free[row, col])

    def _nearest_free(self, xy: np.ndarray) -> tuple[int, int]:
        # The ball can sit a hair inside a wall cell's boundary (contact margin).
        cells = np.argwhere(self._free)
        centres = np.array([self._base.maze.cell_rowcol_to_xy(c) for c in cells])
        row, col = cells[int(np.argmin(np.linalg.norm(centres - xy, axis=1)))]
        return int(row), int(col)

    def _path(self, start: tuple[int, int], goal: tuple[int, int]) -> list[tuple[int, int]]:
        parent: dict[tuple[int, int], tuple[int, int] | None] = {start: None}
        frontier = deque([start])
        while frontier:
            cell = frontier.popleft()
            if cell == goal:
                break
            row, col = cell
            for step in ((row - 1, col), (row + 1, col), (row, col - 1), (row, col + 1)):
                if step not in parent and self._is_free(step):
                    parent[step] = cell
                    frontier.append(step)
        if goal not in parent:
            raise PagarBenchError(f"{type(self).__name__}: no path from cell {start} to the goal's cell {goal}")
        path = [goal]
        while parent[path[-1]] is not None:
            path.append(parent[path[-1]])
        return path[::-1]

    def _wall_distance(self, points: np.ndarray) -> np.ndarray:
        """Distance from each point (n, 2) to the nearest wall cell (0 inside one)."""
        gap = np.abs(points[:, None, :] - self._wall_centres[None, :, :]) - self._half_cell
        return np.linalg.norm(np.maximum(gap, 0.0), axis=2).min(axis=1, initial=np.inf)

    def _clear_line(self, start: np.ndarray, end: np.ndarray) -> bool:
        """Whether the straight move start -> end keeps ``clearance`` from every wall.

        A ball already closer to a wall than that (sliding along it) only has to get no
        closer, or nothing would ever be in sight from there.
        """
        n = max(2, int(np.ceil(np.linalg.norm(end - start) / (0.1 * self._half_cell))) + 1)
        points = start + np.linspace(0.0, 1.0, n)[:, None] * (end - start)
        distance = self._wall_distance(points)
        return bool(np.all(distance >= min(self.clearance, distance[0]) - 1e-9))

    def _body(self) -> Any:
        return getattr(self._base, self.BODY)

    def position(self) -> np.ndarray:
        """The agent's (x, y)."""
        return np.array(self._body().data.qpos[:2], dtype=float)

    def target(self) -> np.ndarray:
        """Where the agent is steered now (x, y)."""
        base = self._base
        position = self.position()
        goal = np.array(base.goal, dtype=float)
        start = self._cell(position)
        if not self._is_free(start):
            start = self._nearest_free(position)
        goal_cell = self._cell(goal)
        if not self._is_free(goal_cell):
            goal_cell = self._nearest_free(goal)
        path = self._path(start, goal_cell)
        waypoints = [np.asarray(base.maze.cell_rowcol_to_xy(np.array(cell)), dtype=float) for cell in path[1:-1]]
        waypoints.append(goal)
        for point in reversed(waypoints):
            if self._clear_line(position, point):
                return point
        # Nothing in sight (a corner in the way): the next cell's centre, or the goal.
        return waypoints[0]


class PointMazeWaypoints(MazeWaypoints):
    """Waypoint controller for gymnasium-robotics PointMaze (``PAGAR/PointMaze-UMaze-v0``).

    Every call: the :class:`MazeWaypoints` target, then a PD force toward it, scaled down as
    a whole (direction kept) into the action box.

    Args:
        env: a PointMaze env (any wrapping; the maze need not be the U-maze).
        kp: proportional gain, force per metre of distance to the target.
        kd: derivative gain, force per m/s of ball velocity.
        clearance: distance (metres) a straight move keeps from wall cells; more than the
            ball's radius (0.1), so cutting a corner never snags on it.
    """

    BODY = "point_env"

    def __init__(self, env: gym.Env, kp: float = 10.0, kd: float = 1.0, clearance: float = 0.2):
        super().__init__(env, clearance)
        self.kp, self.kd = kp, kd

    def __call__(self, obs: Any) -> np.ndarray:
        velocity = np.array(self._body().data.qvel[:2], dtype=float)
        force = self.kp * (self.target() - self.position()) - self.kd * velocity
        return _box_clip(self.action_space, _saturate(force))


def _wrapped(angle: float) -> float:
    """``angle`` (radians) brought into [-pi, pi)."""
    return float((angle + np.pi) % (2 * np.pi) - np.pi)


def _quaternion_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions (w, x, y, z), MuJoCo's order."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def ant_observation_turned(obs: np.ndarray, angle: float) -> np.ndarray:
    """Ant-v5's observation (105: qpos[2:], qvel, cfrc_ext[1:]) of the same ant in a world
    turned by ``-angle`` about the vertical: the torso's orientation quaternion, its linear
    velocity (world frame) and every body's contact wrench (world frame) are turned; heights,
    joint angles and velocities and the free joint's angular velocity (body frame) are not.

    Flat ground does not care which way the ant faces, so a policy trained to run along +x,
    fed the ant turned by ``-angle``, runs along ``angle``: the forward-running expert
    becomes one that runs in any commanded direction. The turned quaternion is given with
    w >= 0 (``angle`` and ``angle + 2 pi`` turn alike): a heading wrapped to (-pi, pi] would
    otherwise hand the actor a sign it never saw, and AntMaze's expert does wrap its heading.
    """
    o = np.array(obs, dtype=np.float64)
    if o.shape != (105,):
        raise PagarBenchError(f"an Ant-v5 observation has 105 entries, got shape {o.shape}")
    c, s = np.cos(angle), np.sin(angle)
    o[1:5] = _quaternion_product(np.array([np.cos(angle / 2), 0.0, 0.0, -np.sin(angle / 2)]), o[1:5])
    if o[1] < 0:  # q and -q are one orientation; the actor only ever saw w >= 0 (an ant near upright, facing +x)
        o[1:5] = -o[1:5]
    # vectors whose x, y turn: the torso's linear velocity, then torque and force of 13 bodies
    vectors = np.concatenate([o[13:16][None], o[27:].reshape(26, 3)])
    x, y = vectors[:, 0].copy(), vectors[:, 1].copy()
    vectors[:, 0], vectors[:, 1] = c * x + s * y, -s * x + c * y
    o[13:16], o[27:] = vectors[0], vectors[1:].reshape(-1)
    return o.astype(np.float32)


class AntMazeWaypoints(MazeWaypoints):
    """Expert of gymnasium-robotics AntMaze (``PAGAR/AntMaze-UMaze-v0``): an Ant actor trained
    to run along +x, steered: ``antmaze-ant.safetensors`` where it is shipped (a snapshot of
    the Ant run chosen for how it turns: ``python scripts/train_locomotion.py export RUN --install
    --step N --as antmaze-ant``), else the Ant locomotion expert (``PAGAR/Ant-v0``'s).

    Every call: the :class:`MazeWaypoints` target and the direction from the ant's torso to
    it, the commanded heading (that direction, or with ``turn_rate`` a heading that turns
    toward it by at most that much per step, starting each episode on it); the ant's own
    Ant-v5 observation turned by minus the heading (:func:`ant_observation_turned`), so the
    forward-running actor runs along it. The actor never learnt to stand still: in some poses
    its deterministic action holds the ant standing, so an ant that has stood still (torso
    slower than ``still_speed``) for ``still_steps`` steps gets Gaussian noise
    (``unstick_noise``) on its action until it moves again. On 100 held-out seeds
    (``benchmarks/antmaze_steering.py``, ``benchmarks/results/antmaze_steering.json``) the
    noise took the 250k-step Ant actor from 0.70 to 0.80 and the 350k one from 0.51 to 0.77;
    a turn limit of 0.1 rad a step did not help either (0.78 and 0.64), so it is off by
    default. It had helped before the turned quaternion kept its sign (commit e83b72a's
    rows: 0.35 to 0.61), by keeping the heading from jumping across +-pi. AntMaze's ant is Ant-v5's (same
    model, gears, frame skip and 105-entry observation), so the actor takes it unchanged.
    It has no expert before the Ant one is shipped:
    :class:`~pagar_bench.experts.locomotion.ExpertNotTrainedError` names its training command.

    It stays a plain ``obs -> action`` callable, called once per step: a call at the same
    simulation time and state as the last one returns the same action (nothing turns or
    counts twice); a call at an earlier or equal time in another state starts a new episode
    (``reset`` zeroes the clock); a later call goes on from the heading it last sent, even
    when someone else acted in between (the demo recorder's noisy steps). The noise is drawn
    from a generator seeded with 0 at each new episode, so the same episode gets the same
    actions in any process.

    Args:
        env: an AntMaze env (any wrapping).
        clearance: distance (metres) a straight run keeps from wall cells: the ant's legs
            reach about 0.6 from its torso.
        weights_dir: where the Ant actors are read (default: the package's weights).
        turn_rate: the most the commanded heading turns in one step (radians); ``None``
            (default): the heading is the target's direction at once.
        still_speed, still_steps, unstick_noise: when an ant counts as standing still (m/s of
            its torso's horizontal speed, for that many steps) and the standard deviation of
            the noise that moves it; ``unstick_noise=0`` turns this off.
    """

    BODY = "ant_env"

    def __init__(self, env: gym.Env, clearance: float = 1.0, weights_dir: Any = None,
                 turn_rate: float | None = None, still_speed: float = 0.2, still_steps: int = 10,
                 unstick_noise: float = 0.5):

        super().__init__(env, clearance)
        if turn_rate is not None and not turn_rate > 0:
            raise PagarBenchError(f"turn_rate must be positive (radians per step) or None, got {turn_rate!r}")
        if not (still_speed >= 0 and still_steps >= 1 and unstick_noise >= 0):
            raise PagarBenchError("still_speed and unstick_noise must be at least 0 and still_steps at least 1, got "
                                  f"{still_speed!r}, {unstick_noise!r}, {still_steps!r}")
        self.turn_rate = turn_rate
        self.still_speed, self.still_steps, self.unstick_noise = float(still_speed), int(still_steps), unstick_noise
        self._heading: float | None = None  # the commanded heading; None: a new episode
        self._last: tuple[float, bytes, np.ndarray] | None = None  # (time, qpos, action) of the last call
        self._still = 0  # steps the ant has stood still
        self._rng = np.random.default_rng(0)
        steered = self._steered(weights_dir)
        try:
            self.actor, self.card = steered.load_actor(weights_dir)
        except ExpertNotTrainedError as err:
            raise ExpertNotTrainedError(f"AntMaze's expert steers the Ant expert, and {err}") from None
        if self.actor.obs_dim != 105:
            raise PagarBenchError(f"{steered.NAME}.safetensors takes {self.actor.obs_dim} "
                                  "observations; AntMaze's ant gives 105")

    @staticmethod
    def _steered(weights_dir: Any = None) -> type:
        """The actor class read: AntMaze's own steered ant where shipped, else the Ant expert."""

        return SteeredAnt if SteeredAnt.weights_path(weights_dir).is_file() else AntExpert

    @classmethod
    def available(cls) -> bool:
        return cls._steered().available()

    @classmethod
    def weights_fingerprint(cls) -> str:
        return cls._steered().weights_fingerprint()

    def torso_height(self) -> float:
        """The height (z) of the ant's torso now: how a benchmark tells an ant on its back."""
        return float(self._body().data.qpos[2])

    def direction(self) -> float:
        """The direction (radians from +x) from the ant's torso to the planner's target now."""
        delta = self.target() - self.position()
        return float(np.arctan2(delta[1], delta[0]))

    def heading(self) -> float | None:
        """The heading the ant was last sent along (radians; None before its first step)."""
        return self._heading

    def _turn_heading(self) -> float:
        want = self.direction()
        if self._heading is None or self.turn_rate is None:
            self._heading = want
        else:
            delta = _wrapped(want - self._heading)
            self._heading = _wrapped(self._heading + float(np.clip(delta, -self.turn_rate, self.turn_rate)))
        return self._heading

    def __call__(self, obs: Any) -> np.ndarray:
        ant = self._body()
        now, qpos = float(ant.data.time), ant.data.qpos.tobytes()
        if self._last is not None and now == self._last[0] and qpos == self._last[1]:
            return self._last[2].copy()  # called again on the same state
        if self._last is None or now <= self._last[0]:  # the clock went back: a new episode
            self._heading, self._still, self._rng = None, 0, np.random.default_rng(0)
        heading = self._turn_heading()
        # AntMaze's ant env keeps x, y in its observation (the maze's achieved goal); Ant-v5's does not
        own = np.asarray(ant._get_obs(), dtype=np.float64)[2:]
        action = self.actor(ant_observation_turned(own, heading))
        moving = np.linalg.norm(ant.data.qvel[:2]) >= self.still_speed
        self._still = 0 if moving else self._still + 1
        if self._still >= self.still_steps and self.unstick_noise > 0:
            action = action + self.unstick_noise * self._rng.standard_normal(np.shape(action))
        action = _box_clip(self.action_space, action)
        self._last = (now, qpos, action)
        return action.copy()


class FetchReachController:
    """Proportional controller for gymnasium-robotics FetchReach (``PAGAR/FetchReach-v0``).

    The action's first three entries move the gripper's mocap target by
    ``0.05 * action`` metres; the controller asks for ``gain * (goal - gripper)``, scaled
    down as a whole (direction kept) into the action box, with the gripper command at 0.

    Args:
        env: a FetchReach env (any wrapping).
        gain: action per metre of error. The default ``1 / 0.05 = 20`` asks for the whole
            gap in one step; the arm's lag makes that a quick, overshoot-free approach, and
            a high gain keeps a caller's action noise from piling up (gain 10 lost 5% of
            episodes to noise of std 0.2 * range, gain 20 lost 0.5%).
    """

    def __init__(self, env: gym.Env, gain: float = 20.0):
        self._base = _unwrapped_with(env, "_utils", "FetchReachController")
        self.action_space = env.action_space
        self.gain = gain

    def __call__(self, obs: Any) -> np.ndarray:
        base = self._base
        gripper = base._utils.get_site_xpos(base.model, base.data, "robot0:grip")
        action = np.zeros(self.action_space.shape, dtype=float)
        action[:3] = _saturate(self.gain * (np.asarray(base.goal) - gripper))
        return _box_clip(self.action_space, action)


class FetchPushController:
    """Scripted pusher for gymnasium-robotics FetchPush (``PAGAR/FetchPush-v0``).

    Re-planned on every call from the true state (gripper, block, goal), so a block that
    drifts or turns sideways is simply approached again. With ``d`` the direction block ->
    goal:

    1. gripper low and on the line behind the block (the far side from the goal): **push**,
       steering the gripper to ``contact`` behind the block's centre moved ahead along
       ``d`` (``push_step``, less near the goal), so it follows the block and corrects
       sideways drift as it goes; within ``done`` of the goal it stops and lifts off
       (**hold**), and a block it is not pushing is left alone within ``settled``;
    2. otherwise, low near the block: **rise** straight up to ``clearance`` above it;
    3. above the table: **fly** to above the approach point (``approach`` behind the block),
       then **descend** there, onto the table behind it.

    The gripper is blocked closed on FetchPush (``action[3]`` is ignored; sent as 0). The
    motion is ``gain * (target - gripper)``, scaled down as a whole into the action box,
    as :class:`FetchReachController` does.

    Args:
        env: a FetchPush env (any wrapping).
        contact: distance (m) from the block's centre to the gripper's when touching it
            from behind (half the block, 0.025, plus the finger's half-width and a margin).
        approach: distance (m) behind the block's centre at which the gripper comes down,
            more than ``contact`` so that an imprecise descent lands on the table, not the block.
        push_step: how far ahead of the contact point the gripper is steered while pushing
            (m per step, about): small enough not to kick the block past the goal.
        clearance: height (m) above the block's centre at which the gripper flies.
        done: block-to-goal distance (m) at which the controller stops and holds still,
            well inside the env's success radius (0.05): the block slides on a little.
        settled: block-to-goal distance (m) under which a block the gripper is not pushing
            is left where it is.
    """

    def __init__(self, env: gym.Env, gain: float = 20.0, contact: float = 0.05, approach: float = 0.07,
                 push_step: float = 0.04, clearance: float = 0.08, done: float = 0.015,
                 settled: float = 0.035):
        self._base = _unwrapped_with(env, "_utils", "FetchPushController")
        self.action_space = env.action_space
        self.gain, self.contact, self.push_step, self.clearance = gain, contact, push_step, clearance
        self.done, self.settled, self.approach = done, settled, approach

    def _positions(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        base = self._base
        gripper = np.asarray(base._utils.get_site_xpos(base.model, base.data, "robot0:grip"), dtype=float)
        block = np.asarray(base._utils.get_site_xpos(base.model, base.data, "object0"), dtype=float)
        return gripper, block, np.asarray(base.goal, dtype=float)

    def phase_and_target(self) -> tuple[str, np.ndarray]:
        """The current phase (``push``, ``rise``, ``fly``, ``descend``, ``hold``) and the
        gripper's target position."""
        gripper, block, goal = self._positions()
        to_goal = goal[:2] - block[:2]
        distance = float(np.linalg.norm(to_goal))
        push_z, fly_z = block[2], block[2] + self.clearance
        if distance < 1e-6:
            return "hold", np.array([gripper[0], gripper[1], fly_z])
        d = to_goal / distance
        contact = block[:2] - self.contact * d
        offset = gripper[:2] - block[:2]
        along = float(offset @ d)  # < 0: behind the block
        lateral = float(np.linalg.norm(offset - along * d))
        low = gripper[2] < block[2] + 0.025  # at the block's height: a sideways move would hit it
        pushing = low and -self.approach - 0.03 < along < -0.02 and lateral < 0.03
        # Stop pushing close to the goal (``done``) and lift off; a block that then slides
        # on a little is left alone while it stays safely inside the success radius
        # (``settled``): going back for it risks knocking it out (a noisy demo's jitter).
        if distance < (self.done if pushing else self.settled):
            return "hold", np.array([gripper[0], gripper[1], fly_z])
        if pushing:
            ahead = contact + min(self.push_step, 0.5 * distance) * d
            return "push", np.array([ahead[0], ahead[1], push_z])
        # descend well behind the contact point: a finger landing on the block's edge
        # would flip it when the push starts
        approach = block[:2] - self.approach * d
        if float(np.linalg.norm(gripper[:2] - approach)) < 0.015:
            return "descend", np.array([approach[0], approach[1], push_z])
        if gripper[2] < fly_z - 0.015 and float(np.linalg.norm(offset)) < 0.1:
            # near the block and below flying height: straight up first, never across it
            return "rise", np.array([gripper[0], gripper[1], fly_z])
        return "fly", np.array([approach[0], approach[1], fly_z])

    def __call__(self, obs: Any) -> np.ndarray:
        gripper, _, _ = self._positions()
        _, target = self.phase_and_target()
        action = np.zeros(self.action_space.shape, dtype=float)
        action[:3] = _saturate(self.gain * (target - gripper))
        return _box_clip(self.action_space, action)
