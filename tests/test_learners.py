"""The shared learner core, GAIL, VAIL and PAGAR: loss terms on hand-made batches, tiny runs."""

import math

import numpy as np
import pytest
import torch

from pagar_bench.algorithms import learner_class
from pagar_bench.algorithms.f_irl import segment_ids
from pagar_bench.algorithms.learner import Learner
from pagar_bench.algorithms.ppo import compute_gae
from pagar_bench.algorithms.rollout import Rollout
from pagar_bench.algorithms.irl import VAILObjective
from pagar_bench.algorithms.pagar import PAGAR, regret_estimate
from pagar_bench.errors import PagarBenchError
from tiny import PPO_TINY

TASK = "PAGAR/DoorKey-5x5-v0"
TINY = PPO_TINY


def _rollout(rewards, values, next_values, terminated, truncated):
    t = lambda x: torch.tensor(x, dtype=torch.float32)[:, None]
    n = len(rewards)
    return Rollout(obs=torch.zeros(n, 1, 1), actions=torch.zeros(n, 1), log_probs=torch.zeros(n, 1),
                   values=t(values), next_obs=torch.zeros(n, 1, 1), next_values=t(next_values),
                   terminated=torch.tensor(terminated)[:, None], truncated=torch.tensor(truncated)[:, None],
                   env_rewards=t(rewards))


def test_gae_bootstraps_through_truncation_but_not_termination():
    gamma, lam = 0.9, 1.0
    # step 0 ends by time-out (bootstrap V(s') = 5), step 1 ends by termination (no bootstrap)
    r = _rollout(rewards=[1.0, 1.0], values=[0.0, 0.0], next_values=[5.0, 7.0],
                 terminated=[False, True], truncated=[True, False])
    compute_gae(r, r.env_rewards, gamma, lam)
    assert r.advantages[0, 0].item() == pytest.approx(1.0 + gamma * 5.0)  # no leak from step 1
    assert r.advantages[1, 0].item() == pytest.approx(1.0)
    assert torch.equal(r.returns, r.advantages + r.values)


def test_gae_recursion_inside_an_episode():
    gamma, lam = 0.99, 0.95
    r = _rollout(rewards=[0.0, 1.0], values=[0.5, 0.2], next_values=[0.2, 0.3],
                 terminated=[False, False], truncated=[False, False])
    compute_gae(r, r.env_rewards, gamma, lam)
    d1 = 1.0 + gamma * 0.3 - 0.2
    d0 = 0.0 + gamma * 0.2 - 0.5
    assert r.advantages[1, 0].item() == pytest.approx(d1)
    assert r.advantages[0, 0].item() == pytest.approx(d0 + gamma * lam * d1)


def test_segment_ids_split_at_episode_ends():
    r = _rollout([0] * 4, [0] * 4, [0] * 4, [False, True, False, False], [False, False, False, True])
    ids = segment_ids(r).tolist()
    assert ids[0] == ids[1] and ids[2] == ids[3] and ids[1] != ids[2]


def test_regret_is_zero_for_identical_policies():
    r_p, r_a = torch.randn(64), torch.randn(64)
    ones = torch.ones(64)
    regret, stats = regret_estimate(r_p, r_a, ones, ones, torch.tensor(0.0), gamma=0.99)
    assert regret.item() == pytest.approx(0.0, abs=1e-6)


def test_regret_bounds_match_the_formulas_and_sign():
    gamma = 0.9
    c = 4 * gamma / (1 - gamma)
    r_p = torch.tensor([0.0, 1.0])          # protagonist's samples
    r_a = torch.tensor([2.0, 3.0])          # antagonist's samples score higher under r
    ratio_ap = torch.tensor([2.0, 0.5])     # pi_A / pi_P on B_P
    ratio_pa = torch.tensor([0.5, 0.25])    # pi_P / pi_A on B_A
    alpha = torch.tensor(0.1)
    regret, stats = regret_estimate(r_p, r_a, ratio_ap, ratio_pa, alpha, gamma)
    lower = (2.0 * 0.0 + 0.5 * 1.0) / 2 - 0.5 - c * 0.01 * 1.0
    upper = 2.5 - (0.5 * 2.0 + 0.25 * 3.0) / 2 + c * 0.01 * 3.0
    assert stats["regret_lower"] == pytest.approx(lower)
    assert stats["regret_upper"] == pytest.approx(upper)
    assert regret.item() == pytest.approx(lower + upper)
    assert stats["regret_lower"] <= stats["regret_upper"]
    assert regret.item() > 0  # the antagonist does better under r: positive regret


def test_regret_gradient_moves_only_the_reward_and_raises_antagonist_reward():
    r_p = torch.zeros(4, requires_grad=True)
    r_a = torch.zeros(4, requires_grad=True)
    ratio = torch.full((4,), 0.5, requires_grad=True)
    regret, _ = regret_estimate(r_p, r_a, ratio, ratio, torch.tensor(0.2), gamma=0.99)
    regret.backward()
    assert ratio.grad is None or torch.all(ratio.grad == 0)  # ratios are detached
    assert torch.all(r_a.grad > 0) and torch.all(r_p.grad < 0)  # maximising regret: r up on B_A, down on B_P


def test_vail_beta_dual_update_is_projected_ascent():
    from pagar_bench.reward import make_reward
    import gymnasium as gym

    env = gym.make(TASK)
    reward = make_reward("state-action", env.observation_space, env.action_space, bottleneck=4)
    vail = VAILObjective(reward, info_constraint=0.5, beta_lr=0.1, beta=0.05)
    vail.after_step({"kl": 1.5})
    assert vail.beta == pytest.approx(0.05 + 0.1 * 1.0)
    for _ in range(4):  # 0.15 -> 0.10 -> 0.05 -> 0.0 -> stays 0
        vail.after_step({"kl": 0.0})
    assert vail.beta == 0.0  # projected onto beta >= 0, and never reset by the learner


def test_pagar_multiplier_follows_dual_ascent_and_stays_in_bounds():
    learner = PAGAR(TASK, demos=2, seed=0, **TINY, delta=1.2, c_min=1e-8)
    before = learner.log_c
    learner.learn(128)  # one iteration: 64 protagonist + 64 antagonist frames
    irl_loss = learner.metrics["reward/irl_loss"]
    assert learner.log_c == pytest.approx(before + 1.2 - irl_loss)  # c <- c exp(delta - J_IRL)
    fixed = PAGAR(TASK, demos=2, seed=0, **TINY, adaptive=False, multiplier=0.5)
    fixed.learn(128)
    assert fixed.multiplier == pytest.approx(0.5)
    capped = PAGAR(TASK, demos=2, seed=0, **TINY, c_min=1e-4, c_max=2e-3)
    capped.learn(128 * 3)
    assert capped.multiplier <= 2e-3 + 1e-12
    floored = PAGAR(TASK, demos=2, seed=0, **TINY, delta=0.0, c_min=0.05)  # delta 0: c only shrinks
    assert floored.multiplier == pytest.approx(0.05)  # the floor wins over a smaller c_0
    floored.learn(128 * 3)
    assert floored.multiplier == pytest.approx(0.05)


@pytest.mark.parametrize("algo", ["gail", "vail", "pagar-gail", "pagar-vail"])
def test_tiny_run_counts_every_frame_and_reloads_identically(algo, tmp_path):
    learner = learner_class(algo)(TASK, demos=2, seed=0, **TINY)
    learner.learn(200)
    per_iter = 64 * (2 if algo.startswith("pagar") else 1)
    assert learner.frames == math.ceil(200 / per_iter) * per_iter
    assert learner.protagonist_frames == (learner.frames // 2 if algo.startswith("pagar") else learner.frames)
    learner.save(tmp_path / "l")
    back = Learner.load(tmp_path / "l")
    assert type(back) is type(learner) and back.frames == learner.frames
    obs = torch.as_tensor(np.stack([learner.agents[0].venv.reset()[0]] * 3))
    acts = torch.tensor([0, 2, 5])
    with torch.no_grad():
        np.testing.assert_array_equal(learner.reward(obs, acts).numpy(), back.reward(obs, acts).numpy())
        a1, _ = learner.policy.predict(obs.numpy(), deterministic=True)
        a2, _ = back.policy.predict(obs.numpy(), deterministic=True)
    np.testing.assert_array_equal(a1, a2)
    assert np.isfinite(learner.metrics["reward/mean_learned_reward"])


def test_same_seed_gives_the_same_metrics():
    a = learner_class("gail")(TASK, demos=2, seed=3, **TINY).learn(128)
    b = learner_class("gail")(TASK, demos=2, seed=3, **TINY).learn(128)
    assert a.metrics == b.metrics


def test_gail_on_a_continuous_task():
    learner = learner_class("gail")("PAGAR/InvertedPendulum-v0", demos=1, seed=0, **TINY)
    learner.learn(64)
    assert learner.config.transform == "-log(D)"  # termination is failure there: no survival penalty
    assert learner.frames == 64 and np.isfinite(learner.metrics["reward/irl_loss"])


def test_bad_options_are_refused_clearly():
    with pytest.raises(PagarBenchError, match="irl"):
        PAGAR(TASK, demos=1, irl="bc", **TINY)
    with pytest.raises(PagarBenchError, match="unknown algorithm"):
        learner_class("dagger")
    with pytest.raises(TypeError):
        learner_class("gail")(TASK, demos=1, not_an_option=3)


def test_a_loaded_learner_without_demos_cannot_learn(tmp_path):
    learner = learner_class("gail")(TASK, demos=1, seed=0, **TINY)
    learner.save(tmp_path / "l")
    back = Learner.load(tmp_path / "l")
    with pytest.raises(PagarBenchError, match="demos"):
        back.learn(64)
