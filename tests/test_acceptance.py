import pytest

from pagar_bench.acceptance import evaluate, wilson_interval
from pagar_bench.errors import PagarBenchError
from pagar_bench.tasks import demo_seeds, eval_seeds

TASK = "PAGAR/DoorKey-5x5-v0"


def test_wilson_interval_matches_known_values():
    lo, hi = wilson_interval(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-3) and hi == pytest.approx(0.9433, abs=1e-3)
    assert wilson_interval(0, 20)[0] == 0.0 and wilson_interval(20, 20)[1] == 1.0


def test_expert_is_acceptable_and_always_left_is_not():
    good = evaluate("expert", TASK, episodes=20)
    assert good.success_rate == 1.0 and good.acceptable and good.ci_low > 0.8
    bad = evaluate(lambda obs: 0, TASK, episodes=5)
    assert bad.success_rate == 0.0 and not bad.acceptable and bad.mean_return == 0.0
    assert bad.mean_length == 250  # the whole horizon


def test_evaluation_uses_held_out_seeds_by_default():
    r = evaluate("random", TASK, episodes=4)
    assert r.seeds == eval_seeds(4)


def test_training_or_demo_seeds_are_refused_for_evaluation():
    with pytest.raises(PagarBenchError, match="held out"):
        evaluate("random", TASK, seeds=[0, 1])
    with pytest.raises(PagarBenchError, match="held out"):
        evaluate("random", TASK, seeds=demo_seeds(2))


def test_sb3_models_are_evaluated_through_predict():
    class Always:
        calls = 0

        def predict(self, obs, deterministic=True):
            Always.calls += 1
            return 2, None  # forward into the wall

    r = evaluate(Always(), TASK, episodes=2)
    assert r.success_rate == 0.0 and r.episodes == 2
    assert Always.calls == r.mean_length * 2 > 0  # every step of both episodes went through predict


def test_a_raw_env_gets_the_tasks_success_predicate():
    import gymnasium as gym

    from pagar_bench.tasks import spec

    raw = spec(TASK).make_base()  # no SuccessInfo wrapper
    r = evaluate("expert", TASK, episodes=3, env=raw)
    assert r.success_rate == 1.0
    assert isinstance(raw, gym.Env)


def test_result_prints_verdict_and_serialises():
    r = evaluate("random", TASK, episodes=3)
    assert ("not acceptable" in str(r)) == (not r.acceptable) and "acceptable" in str(r)
    d = r.to_dict()
    assert d["episodes"] == 3 and d["threshold"] == 0.9 and len(d["seeds"]) == 3


def test_batched_evaluation_of_an_sb3_model_matches_one_env_at_a_time():
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO

    torch.manual_seed(0)
    model = PPO("MlpPolicy", gym.make(TASK), n_steps=64, device="cpu")
    one = evaluate(model, TASK, episodes=12, n_envs=1, deterministic=True)
    many = evaluate(model, TASK, episodes=12, n_envs=5, deterministic=True)
    assert one.to_dict() == many.to_dict()
    assert one.mean_length > 0


def test_play_episode_keeps_a_trace_that_matches_its_return():
    import numpy as np

    from pagar_bench.acceptance import EpisodeTrace, play_episode
    from pagar_bench.policy import as_action_fn
    from pagar_bench.tasks import spec

    task = spec(TASK)
    env = task.make()
    act = as_action_fn("expert", env, task, deterministic=True, rng=np.random.default_rng(0))
    trace = EpisodeTrace()
    total, length, info = play_episode(env, act, 7, trace)
    assert info["is_success"] and trace.terminated and not trace.truncated
    assert len(trace.actions) == len(trace.rewards) == length == len(trace.observations) - 1
    assert sum(trace.rewards) == pytest.approx(total) and total > 0
    again = play_episode(env, act, 7)  # no trace: the same episode
    assert again[:2] == (total, length)
    first, _ = env.reset(seed=7)
    assert np.array_equal(trace.observations[0]["image"] if isinstance(first, dict) else trace.observations[0],
                          first["image"] if isinstance(first, dict) else first)
    env.close()


@pytest.mark.parametrize("task_id", ["PAGAR/InvertedPendulum-v0", "PAGAR/Hopper-v0"])
def test_the_greedy_gaussian_actor_takes_the_actions_sb3_predict_takes(task_id, monkeypatch):
    import numpy as np
    import torch

    from pagar_bench.algorithms import rollout
    from pagar_bench.algorithms.ppo import PPOConfig, make_actor_critic
    from pagar_bench.tasks import spec

    task = spec(task_id)
    venv = rollout.make_vec_env(task, 2, seed=0)
    model = make_actor_critic(venv, PPOConfig.for_task(task), seed=3)
    with torch.no_grad():  # some means beyond the box: the clip must match too
        bias = model.policy.action_net.bias
        bias.add_(torch.linspace(-2.0, 2.0, bias.numel()) * float(venv.action_space.high.max()))
        model.policy.action_net.weight.mul_(100.0)
    obs = np.random.default_rng(0).normal(size=(64, *venv.observation_space.shape))
    fast = rollout.greedy_gaussian_actor(model)
    expected, _ = model.predict(obs, deterministic=True)
    assert fast is not None and fast(obs).dtype == expected.dtype and np.array_equal(fast(obs), expected)
    assert (np.abs(expected) == venv.action_space.high).any()  # the clip was exercised
    # whole evaluations, the fast actor against SB3's predict: the same episodes, bit for bit
    quick = evaluate(model, task, episodes=6, deterministic=True)
    monkeypatch.setattr(rollout, "greedy_gaussian_actor", lambda model: None)
    slow = evaluate(model, task, episodes=6, deterministic=True)
    assert quick.to_dict() == slow.to_dict()


def test_the_greedy_gaussian_actor_leaves_other_models_to_predict():
    import gymnasium as gym
    from stable_baselines3 import PPO

    from pagar_bench.algorithms.rollout import greedy_gaussian_actor

    assert greedy_gaussian_actor(PPO("MlpPolicy", gym.make(TASK), n_steps=64, device="cpu")) is None  # Discrete
    assert greedy_gaussian_actor(object()) is None
