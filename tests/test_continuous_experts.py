"""The scripted experts of the continuous family solve their tasks on held-out seeds."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import pagar_bench  # noqa: F401  (registers PAGAR/*)
from pagar_bench.errors import PagarBenchError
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


def test_turning_the_ants_observation_is_the_observation_of_the_turned_ant():
    """Ant-v5 with the ant's whole state turned by ``a`` about the vertical: turning its
    observation back by ``a`` gives the observation of the ant before the turn (flat ground
    has no preferred direction). Contact forces unclipped, so they compare exactly."""
    import mujoco

    from pagar_bench.experts.continuous import _quaternion_product, ant_observation_turned

    env = gym.make("Ant-v5", contact_force_range=(-1e9, 1e9))
    base = env.unwrapped
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    while np.abs(obs[27:]).max() == 0:  # a state where a foot pushes on the ground
        obs, *_ = env.step(rng.uniform(-1, 1, 8))
    qpos, qvel = base.data.qpos.copy(), base.data.qvel.copy()

    def observe(qp, qv):
        base.set_state(qp, qv)
        mujoco.mj_rnePostConstraint(base.model, base.data)  # contact wrenches of the new state
        return base._get_obs()

    # (not the step's own observation: its contact wrenches are the step's, before it integrated)
    original = observe(qpos, qvel)
    assert np.abs(original[27:]).max() > 0
    np.testing.assert_array_equal(ant_observation_turned(original, 0.0), original.astype(np.float32))
    for angle in (0.3, np.pi / 2, -2.5):
        c, s = np.cos(angle), np.sin(angle)
        qp, qv = qpos.copy(), qvel.copy()
        qp[:2] = c * qpos[0] - s * qpos[1], s * qpos[0] + c * qpos[1]
        qp[3:7] = _quaternion_product(np.array([np.cos(angle / 2), 0, 0, np.sin(angle / 2)]), qpos[3:7])
        qv[:2] = c * qvel[0] - s * qvel[1], s * qvel[0] + c * qvel[1]
        turned = observe(qp, qv)
        assert np.abs(turned - original).max() > 0.1  # the observation does see the turn
        np.testing.assert_allclose(ant_observation_turned(turned, angle), original, atol=1e-5)
    with pytest.raises(PagarBenchError, match="105 entries"):
        ant_observation_turned(np.zeros(27), 0.0)


def test_a_turned_ant_observation_does_not_care_which_turn_of_the_heading_it_is_given():
    from pagar_bench.experts.continuous import ant_observation_turned

    obs = np.random.default_rng(1).normal(size=105)
    obs[1:5] = [np.cos(1.4), 0.0, 0.0, np.sin(1.4)]  # an ant facing 2.8 rad
    for angle in (2.8, -3.0, 3.1, 0.5):
        turned = ant_observation_turned(obs, angle)
        np.testing.assert_allclose(ant_observation_turned(obs, angle + 2 * np.pi), turned, atol=1e-6)
        np.testing.assert_allclose(ant_observation_turned(obs, angle - 2 * np.pi), turned, atol=1e-6)
        assert turned[1] >= 0  # w >= 0: the hemisphere the actor was trained on
    np.testing.assert_allclose(ant_observation_turned(obs, 2.8)[1:5], [1.0, 0.0, 0.0, 0.0], atol=1e-6)


def _save_ant_actor(folder, weight):
    """A hand-made Ant actor (105 -> 8, tanh of ``weight @ obs``) beside its card, in ``folder``."""
    import hashlib
    import json

    from safetensors.numpy import save_file

    tensors = {"layer0.weight": np.asarray(weight, np.float32), "layer0.bias": np.zeros(8, np.float32)}
    save_file(tensors, str(folder / "ant.safetensors"))
    card = {"format": "pagar-bench-actor/1", "algo": "SAC", "layers": ["layer0"], "obs_dim": 105,
            "action_low": [-1.0] * 8, "action_high": [1.0] * 8, "squash": "tanh",
            "sha256": hashlib.sha256((folder / "ant.safetensors").read_bytes()).hexdigest()}
    (folder / "ant.json").write_text(json.dumps(card))


def test_antmaze_expert_steers_the_shipped_ant_actor_toward_the_planners_target(tmp_path):

    from pagar_bench.experts.continuous import AntMazeWaypoints, ant_observation_turned
    from pagar_bench.experts.locomotion import ExpertNotTrainedError, MLPActor

    env = gym.make("PAGAR/AntMaze-UMaze-v0")
    with pytest.raises(ExpertNotTrainedError, match="scripts/train_locomotion.py train --task PAGAR/Ant-v0"):
        AntMazeWaypoints(env, weights_dir=tmp_path)
    _save_ant_actor(tmp_path, np.random.default_rng(0).normal(size=(8, 105)))
    expert = AntMazeWaypoints(env, weights_dir=tmp_path, turn_rate=0.1)
    actor, _ = MLPActor.load(tmp_path / "ant.safetensors")
    with pytest.raises(PagarBenchError, match="turn_rate"):
        AntMazeWaypoints(env, weights_dir=tmp_path, turn_rate=0.0)
    obs, _ = env.reset(seed=eval_seeds(1)[0])
    far = expert.direction() + 2.0  # from the 2nd call on the target lies 2 rad off: the limit binds
    sent = []
    for step in range(4):
        ant = expert._base.ant_env
        own = np.asarray(ant._get_obs())[2:]
        np.testing.assert_allclose(own, obs[4:], atol=1e-6)  # the flat observation's ant part
        delta = expert.target() - expert.position()
        assert AntMazeWaypoints.direction(expert) == pytest.approx(np.arctan2(delta[1], delta[0]))
        assert expert.torso_height() == ant.data.qpos[2] > 0.3  # upright, a few steps in
        if step == 1:
            expert.direction = lambda: far  # instance attribute: shadows the method
        action = expert(obs)
        np.testing.assert_array_equal(expert(obs), action)  # called again on the same state: no second turn
        sent.append(expert.heading())
        np.testing.assert_allclose(action, actor(ant_observation_turned(own, expert.heading())), atol=1e-6)
        assert env.action_space.contains(action)
        obs, *_ = env.step(action)
    assert sent[0] == pytest.approx(far - 2.0)  # an episode starts on the target's direction
    np.testing.assert_allclose(np.diff(sent), 0.1, atol=1e-9)  # then turns 0.1 a step toward it
    unlimited = AntMazeWaypoints(env, weights_dir=tmp_path)  # the default: no turn limit
    assert unlimited.turn_rate is None
    unlimited(obs)
    unlimited.direction = lambda: far + 1.0
    env.step(np.zeros(8))
    unlimited(obs)
    assert unlimited.heading() == pytest.approx(far + 1.0)  # sent the target's way at once
    # a new episode, after a one-call one, starts on the target's direction again, whatever was sent last
    for seed in eval_seeds(3)[1:]:
        env.reset(seed=seed)
        expert.direction = lambda: sent[-1] + 1.0
        expert(None)
        assert expert.heading() == pytest.approx(sent[-1] + 1.0)
        sent.append(expert.heading())


def test_antmaze_expert_shakes_a_standing_ant_with_noise_seeded_per_episode(tmp_path):
    from pagar_bench.experts.continuous import AntMazeWaypoints

    _save_ant_actor(tmp_path, np.zeros((8, 105)))  # acts 0 always: the ant stands still
    env = gym.make("PAGAR/AntMaze-UMaze-v0")
    expert = AntMazeWaypoints(env, weights_dir=tmp_path, still_speed=0.2, still_steps=5, unstick_noise=0.5)
    episodes, speeds = [], []
    for run, seed in enumerate(eval_seeds(1) * 3):  # the same episode 3 times, the last by a fresh expert
        if run == 2:
            expert = AntMazeWaypoints(env, weights_dir=tmp_path, still_speed=0.2, still_steps=5, unstick_noise=0.5)
        obs, _ = env.reset(seed=seed)
        actions = []
        for _ in range(12):
            speeds.append(np.linalg.norm(expert._base.ant_env.data.qvel[:2]))
            actions.append(expert(obs))
            obs, *_ = env.step(actions[-1])
        episodes.append(np.array(actions))
    first, again, fresh = episodes
    np.testing.assert_array_equal(first, again)  # the noise starts afresh with each episode
    np.testing.assert_array_equal(first, fresh)  # and in any instance (any process)
    still, noisy = 0, []
    for speed in speeds[:12]:  # noise on exactly the calls after 5 still ones in a row
        still = 0 if speed >= 0.2 else still + 1
        noisy.append(still >= 5)
    assert noisy[:4] == [False] * 4 and noisy[4] and not all(noisy)  # the ant moves, the noise stops
    assert [bool(np.any(a != 0)) for a in first] == noisy
    assert np.all(np.abs(first) <= 1.0)
    with pytest.raises(PagarBenchError, match="still_steps"):
        AntMazeWaypoints(env, weights_dir=tmp_path, still_steps=0)
    quiet = AntMazeWaypoints(env, weights_dir=tmp_path, unstick_noise=0.0)
    obs, _ = env.reset(seed=eval_seeds(1)[0])
    for _ in range(15):
        assert np.all(quiet(obs) == 0)
        obs, *_ = env.step(np.zeros(8))
