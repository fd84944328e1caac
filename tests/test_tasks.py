import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import pagar_bench  # noqa: F401  (registers PAGAR/*)
from pagar_bench import tasks
from pagar_bench.errors import PagarBenchError, UnknownTaskError

SUITE = [t.id for t in tasks.all_specs()]
MINIGRID = [t.id for t in tasks.all_specs() if t.family == "minigrid"]


def test_suite_has_the_papers_minigrid_and_continuous_tasks():
    for name in ["DoorKey-5x5", "DoorKey-6x6", "DoorKey-8x8", "SimpleCrossingS9N1", "SimpleCrossingS9N2",
                 "SimpleCrossingS9N3", "LavaCrossingS9N1", "FourRooms", "InvertedPendulum", "PointMaze-UMaze",
                 "FetchReach"]:
        assert f"PAGAR/{name}-v0" in SUITE


@pytest.mark.parametrize("task_id", SUITE)
def test_registered_env_passes_gymnasium_and_sb3_checkers(task_id):
    env = gym.make(task_id)
    gym_check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=False)
    env.close()


@pytest.mark.parametrize("task_id", MINIGRID)
def test_minigrid_observation_is_the_7x7x3_symbolic_view(task_id):
    env = gym.make(task_id)
    obs, _ = env.reset(seed=3)
    assert obs.shape == (7, 7, 3) and obs.dtype == np.uint8
    assert env.observation_space.contains(obs)
    # the view holds symbols, not pixels: the bounds are the largest symbol per channel
    assert env.observation_space.high[0, 0].tolist() == [10, 5, 2]
    assert env.action_space == gym.spaces.Discrete(7)


def test_is_success_only_on_last_step_and_false_for_random_timeouts():
    env = gym.make("PAGAR/DoorKey-5x5-v0")
    env.reset(seed=0)
    done, steps = False, 0
    while not done:
        _, reward, terminated, truncated, info = env.step(0)  # turning left forever: a time-out
        done = terminated or truncated
        steps += 1
        if not done:
            assert "is_success" not in info
    assert truncated and not terminated and steps == tasks.spec("PAGAR/DoorKey-5x5-v0").horizon
    assert info["is_success"] is False


def test_spec_names_predicate_horizon_threshold_and_expert():
    s = tasks.spec("PAGAR/DoorKey-6x6-v0")
    assert s.horizon == 360 and s.acceptance == 0.9 and s.expert == "minigrid-planner"
    assert "goal" in s.success_doc
    summary = s.summary()
    assert summary["id"] == "PAGAR/DoorKey-6x6-v0" and summary["horizon"] == 360


def test_short_and_case_insensitive_task_names_resolve():
    assert tasks.spec("DoorKey-6x6").id == "PAGAR/DoorKey-6x6-v0"
    assert tasks.spec("pagar/doorkey-6x6-v0").id == "PAGAR/DoorKey-6x6-v0"


def test_unknown_task_names_the_closest_ids():
    with pytest.raises(UnknownTaskError, match="did you mean PAGAR/DoorKey-6x6-v0"):
        tasks.spec("PAGAR/DoorKey-6x7-v0")
    with pytest.raises(PagarBenchError, match="pagar-bench tasks"):
        tasks.spec("Nope")


def test_gym_make_with_module_prefix_registers_after_bare_gymnasium():
    env = gym.make("pagar_bench:PAGAR/DoorKey-5x5-v0")
    assert env.observation_space.shape == (7, 7, 3)


def test_make_task_turns_a_users_env_into_a_task():
    def cart_survives(outcome):
        return outcome.length >= 20

    task = tasks.make_task("CartPole-v1", success=cart_survives, acceptance=0.5)
    assert task.horizon == 500 and task.family == "custom"
    env = task.make()
    env.reset(seed=0)
    done = False
    while not done:
        _, _, terminated, truncated, info = env.step(1)  # pushing right: falls fast
        done = terminated or truncated
    assert info["is_success"] is False


def test_make_task_register_as_makes_gym_make_work():
    task = tasks.make_task("CartPole-v1", success=lambda o: o.truncated, register_as="custom/CartPoleBalance-v0")
    assert tasks.spec("custom/CartPoleBalance-v0") is task
    env = gym.make("custom/CartPoleBalance-v0")
    env.reset(seed=0)
    _, _, terminated, truncated, info = env.step(0)
    assert "is_success" not in info


def test_make_task_from_an_instance_refuses_a_second_copy():
    task = tasks.make_task(gym.make("CartPole-v1"), success=lambda o: True)
    task.make()
    with pytest.raises(PagarBenchError, match="factory"):
        task.make()


def test_make_task_requires_a_callable_predicate_and_a_horizon():
    with pytest.raises(PagarBenchError, match="callable"):
        tasks.make_task("CartPole-v1", success=0.5)
    with pytest.raises(PagarBenchError, match="horizon"):
        tasks.make_task(lambda: gym.make("CartPole-v1").unwrapped, success=lambda o: True)


def test_seed_ranges_are_disjoint():
    from pagar_bench.tasks.seeds import kind_of

    assert {kind_of(s) for s in tasks.eval_seeds(50)} == {"eval"}
    assert {kind_of(s) for s in tasks.demo_seeds(50, seed=3)} == {"demo"}
    assert kind_of(tasks.train_seed(9, 7)) == "train"
    assert not set(tasks.eval_seeds(1000)) & set(tasks.demo_seeds(1000))
