"""f-IRL: the covariance gradient against finite differences of D_f, h, the classifier, tiny runs."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from gymnasium import spaces

import pagar_bench  # noqa: F401  (registers PAGAR/*)
from pagar_bench.algorithms.learner import Learner
from pagar_bench.algorithms.ppo import ReturnScaler
from pagar_bench.algorithms.f_irl import (
    DIVERGENCES,
    FIRL,
    FIRLObjective,
    StateClassifier,
    absorbing_log_ratios,
    covariance_surrogate,
    h_function,
    make_firl_objective,
)
from pagar_bench.errors import PagarBenchError
from pagar_bench.reward import LearnedReward, StateReward, make_reward

torch.set_num_threads(1)

DOORKEY = "PAGAR/DoorKey-5x5-v0"

# --- a hand-made MaxEnt world ------------------------------------------------------------
# Six fixed-length trajectories over the 1-D states {0, 1, 2, 3}; p_theta(tau) ∝ exp(R_theta(tau))
# with the linear reward r_theta(s) = theta . (s, s^2). The expert's state marginal is rho_E.
TRAJS = torch.tensor([[0, 0, 1], [0, 1, 2], [1, 2, 3], [2, 3, 3], [0, 2, 3], [3, 3, 3]])
T = TRAJS.shape[1]
N_STATES = 4
RHO_E = torch.tensor([0.1, 0.2, 0.3, 0.4], dtype=torch.float64)
THETA = torch.tensor([0.3, -0.2], dtype=torch.float64)


def features(s: torch.Tensor) -> torch.Tensor:
    s = s.to(torch.float64)
    return torch.stack([s, s**2], -1)


def traj_probs(theta: torch.Tensor) -> torch.Tensor:
    returns = (features(TRAJS) @ theta).sum(1)
    return torch.softmax(returns, 0)


def agent_marginal(theta: torch.Tensor) -> torch.Tensor:
    counts = torch.stack([(TRAJS == s).sum(1) for s in range(N_STATES)], 1).to(torch.float64) / T
    return traj_probs(theta) @ counts


def f_divergence(name: str, theta: torch.Tensor) -> float:
    """D_f(rho_E || rho_theta) = sum_s rho_theta f(rho_E / rho_theta), exactly."""
    q, p = agent_marginal(theta), RHO_E
    if name == "fkl":
        return float((p * (p / q).log()).sum())
    if name == "rkl":
        return float((q * (q / p).log()).sum())
    m = 0.5 * (p + q)
    return float((p * (p / m).log() + q * (q / m).log()).sum())  # 2 JSD


def finite_difference(name: str, theta: torch.Tensor, eps: float = 1e-5) -> torch.Tensor:
    grad = torch.zeros_like(theta)
    for i in range(theta.numel()):
        step = torch.zeros_like(theta)
        step[i] = eps
        grad[i] = (f_divergence(name, theta + step) - f_divergence(name, theta - step)) / (2 * eps)
    return grad


def exact_log_ratio(theta: torch.Tensor) -> torch.Tensor:
    return (RHO_E / agent_marginal(theta)).log()


def surrogate_gradient(name: str, theta: torch.Tensor, traj_index: torch.Tensor) -> torch.Tensor:
    """Autograd gradient of covariance_surrogate over the sampled trajectories ``traj_index``."""
    theta = theta.clone().requires_grad_(True)
    states = TRAJS[traj_index].reshape(-1)
    segments = torch.arange(len(traj_index)).repeat_interleave(T)
    h = h_function(name, exact_log_ratio(THETA)[states])
    r = features(states) @ theta
    covariance_surrogate(h, r, segments).backward()
    return theta.grad


@pytest.mark.parametrize("name", DIVERGENCES)
def test_exact_covariance_formula_matches_finite_difference_of_the_divergence(name):
    # Theorem 4.1 with exact expectations: grad D_f = Cov_p(H, grad R) / T
    p = traj_probs(THETA)
    h = h_function(name, exact_log_ratio(THETA))
    H = h[TRAJS].sum(1)
    dR = features(TRAJS).sum(1)  # grad_theta R(tau) for the linear reward
    cov = (p[:, None] * (H - (p * H).sum())[:, None] * (dR - (p[:, None] * dR).sum(0))).sum(0) / T
    torch.testing.assert_close(cov, finite_difference(name, THETA), rtol=1e-5, atol=1e-8)


@pytest.mark.parametrize("name", DIVERGENCES)
def test_surrogate_gradient_on_sampled_trajectories_matches_finite_difference(name):
    gen = torch.Generator().manual_seed(0)
    sample = torch.multinomial(traj_probs(THETA), 200_000, replacement=True, generator=gen)
    grad = surrogate_gradient(name, THETA, sample)
    fd = finite_difference(name, THETA)
    assert torch.linalg.norm(grad - fd) < 0.03 * torch.linalg.norm(fd)


@pytest.mark.parametrize("name", DIVERGENCES)
def test_step_against_the_gradient_decreases_divergence_and_raises_expert_reward(name):
    grad = finite_difference(name, THETA)
    sample = torch.multinomial(traj_probs(THETA), 50_000, replacement=True, generator=torch.Generator().manual_seed(1))
    step = 0.02 * surrogate_gradient(name, THETA, sample)
    theta_new = THETA - step
    # at least half the first-order decrease grad . step
    before = f_divergence(name, THETA)
    assert f_divergence(name, theta_new) < before - 0.5 * float(grad @ step) < before
    # rho_E puts most mass on state 3, rho_theta the least: r(3) - r(0) must grow
    gap = lambda th: float((features(torch.tensor([3])) - features(torch.tensor([0]))) @ th)
    assert gap(theta_new) > gap(THETA)


def test_surrogate_gradient_is_the_sample_covariance_over_variable_length_segments():
    # three trajectories of lengths 2, 1, 3; r(s) = theta * s, so grad R = sum of s
    s = torch.tensor([1.0, 2.0, 0.5, 3.0, -1.0, 2.0])
    seg = torch.tensor([7, 7, 2, 5, 5, 5])  # arbitrary ids
    h = torch.tensor([0.3, -1.0, 2.0, 0.1, 0.4, -0.2])
    theta = torch.tensor(0.7, requires_grad=True)
    covariance_surrogate(h, theta * s, seg).backward()
    H = torch.tensor([-0.7, 2.0, 0.3])
    dR = torch.tensor([3.0, 0.5, 4.0])
    expected = ((H * dR).mean() - H.mean() * dR.mean()) / (6 / 3)  # Cov / mean length
    assert theta.grad.item() == pytest.approx(expected.item(), rel=1e-6)


def test_h_from_a_known_density_ratio():
    u = torch.tensor([0.5, 1.0, 2.0, 4.0])
    torch.testing.assert_close(h_function("fkl", u.log()), -u)
    torch.testing.assert_close(h_function("rkl", u.log()), -u.log())
    torch.testing.assert_close(h_function("js", u.log()), -(1 + u).log())
    with pytest.raises(Exception, match="unknown divergence"):
        h_function("tv", u.log())


# --- variable-length episodes: the same MaxEnt world, trajectories of lengths 1..4, horizon 5
VAR_TRAJS = [[0, 0, 1], [0, 1], [1, 2, 3, 3], [2], [0, 2, 3], [3, 3]]
HORIZON = 5
L_EXPERT = 2.0  # eta_E(s) = rho_E(s) L_E / T, eta_E(abs) = 1 - L_E / T


def var_stats(theta: torch.Tensor):
    """p(tau), sum_t grad r per trajectory, visit counts per state, lengths."""
    returns = torch.stack([(features(torch.tensor(t)) @ theta).sum() for t in VAR_TRAJS])
    p = torch.softmax(returns, 0)
    d_r = torch.stack([features(torch.tensor(t)).sum(0) for t in VAR_TRAJS])
    counts = torch.tensor([[t.count(s) for s in range(N_STATES)] for t in VAR_TRAJS], dtype=torch.float64)
    lengths = counts.sum(1)
    return p, d_r, counts, lengths


def var_divergence(name: str, theta: torch.Tensor, absorbing: bool) -> float:
    p, _, counts, lengths = var_stats(theta)
    if absorbing:  # over S + {abs}, total mass 1
        q = torch.cat([p @ counts / HORIZON, (1 - (p @ lengths) / HORIZON)[None]])
        e = torch.cat([RHO_E * L_EXPERT / HORIZON, torch.tensor([1 - L_EXPERT / HORIZON], dtype=torch.float64)])
    else:  # normalised marginals over S
        q, e = p @ counts / (p @ lengths), RHO_E
    f = {"fkl": lambda u: u * u.log(), "rkl": lambda u: -u.log(),
         "js": lambda u: u * u.log() - (1 + u) * ((1 + u) / 2).log()}[name]
    return float((q * f(e / q)).sum())


@pytest.mark.parametrize("name", DIVERGENCES)
@pytest.mark.parametrize("absorbing", [True, False])
def test_variable_length_gradient_with_absorbing_state_or_centred_h_matches_finite_difference(name, absorbing):
    p, d_r, counts, lengths = var_stats(THETA)
    rho_theta = p @ counts / (p @ lengths)
    log_ratio = (RHO_E / rho_theta).log()  # what the classifier estimates: normalised marginals
    if absorbing:
        log_u, log_u_abs = absorbing_log_ratios(log_ratio, float(p @ lengths), L_EXPERT, HORIZON)
        h_paper = h_function(name, log_u)
        h = h_paper - h_function(name, log_u_abs)
        scale = HORIZON
    else:
        h_paper = h_function(name, log_ratio)
        h = h_paper - (rho_theta * h_paper).sum()  # h - E_rho_theta[h]
        scale = float(p @ lengths)
    H = counts @ h

    def cov(H):
        return (p[:, None] * (H - p @ H)[:, None] * (d_r - p @ d_r)).sum(0)

    fd = torch.zeros(2, dtype=torch.float64)
    for i in range(2):
        step = torch.zeros(2, dtype=torch.float64)
        step[i] = 1e-5
        fd[i] = (var_divergence(name, THETA + step, absorbing) - var_divergence(name, THETA - step, absorbing)) / 2e-5
    torch.testing.assert_close(cov(H) / scale, fd, rtol=1e-5, atol=1e-8)
    # the paper's FKL h = -u (h(1) = -1) is wrong here: the constant in h matters once lengths vary
    H_paper = counts @ h_paper
    if name == "fkl":
        assert torch.linalg.norm(cov(H_paper) / scale - fd) > 0.05 * torch.linalg.norm(fd)


def test_objective_loss_is_the_covariance_surrogate_on_absorbing_h():
    torch.manual_seed(0)
    space = spaces.Box(-1.0, 2.0, (1,), np.float32)
    objective = FIRLObjective(make_reward("state", space, spaces.Discrete(2)), StateClassifier(space), "rkl",
                              classifier_steps=0, expert_trajectories=0, horizon=10)
    agent = {"obs": torch.rand(12, 1), "segment": torch.tensor([0] * 5 + [1] * 3 + [2] * 4),
             "episode_length": torch.tensor(4.0)}
    expert = {"obs": torch.rand(6, 1), "episode_length": torch.tensor(3.0)}
    loss, stats = objective.loss(expert, agent)
    log_u, log_u_abs = absorbing_log_ratios(objective.log_density_ratio(agent["obs"]), 4.0, 3.0, 10)
    h = h_function("rkl", log_u) - h_function("rkl", log_u_abs)
    expected = covariance_surrogate(h, objective.reward.state_reward(agent["obs"]), agent["segment"])
    assert loss.item() == pytest.approx(expected.item(), rel=1e-5)
    # log u_abs = log(10 - 3) - log(10 - 4): the agent is absorbed less often than the expert
    assert log_u_abs.item() == pytest.approx(math.log(7 / 6))
    assert stats["irl_loss"] == pytest.approx(-log_u.mean().item() + math.log(3 / 4), abs=1e-5)  # RKL plug-in


def test_return_scaler_makes_ppo_rewards_scale_free():
    gen = torch.Generator().manual_seed(0)
    rewards = torch.randn(64, 4, generator=gen) - 0.5
    dones = torch.rand(64, 4, generator=gen) < 0.05
    a, b = ReturnScaler(4, 0.99), ReturnScaler(4, 0.99)
    torch.testing.assert_close(a(rewards, dones), b(100.0 * rewards, dones), rtol=1e-4, atol=1e-6)
    # the scale is the std of the discounted returns r_t + gamma r_{t-1} + ..., reset at episode ends
    returns, ret = [], torch.zeros(4, dtype=torch.float64)
    for t in range(64):
        ret = 0.99 * ret + rewards[t]
        returns.append(ret.clone())
        ret[dones[t]] = 0.0
    std = torch.cat(returns).std(unbiased=False)
    torch.testing.assert_close(ReturnScaler(4, 0.99)(rewards, dones), (rewards / std).float(),
                               rtol=1e-3, atol=1e-5)


def test_classifier_logit_estimates_the_log_density_ratio():
    torch.manual_seed(0)
    space = spaces.Box(-1.0, 2.0, (1,), np.float32)
    reward = make_reward("state", space, spaces.Discrete(2))
    objective = FIRLObjective(reward, StateClassifier(space), classifier_lr=3e-3, classifier_steps=200,
                              classifier_batch=2048, classifier_weight_decay=0.0,
                              generator=torch.Generator().manual_seed(0))
    # expert: 3/4 of its states at 0, 1/4 at 1; agent: the reverse -> log u = +-log 3
    expert = torch.tensor([[0.0]] * 3 + [[1.0]])
    agent = torch.tensor([[0.0]] + [[1.0]] * 3)
    objective.fit_classifier(expert, agent)
    log_u = objective.log_density_ratio(torch.tensor([[0.0], [1.0]]))
    torch.testing.assert_close(log_u, torch.tensor([math.log(3), -math.log(3)]), atol=0.15, rtol=0)
    loss, stats = objective.loss({"obs": expert}, {"obs": agent})
    # BCE at the optimum is 2 ln 2 - 2 JSD; here both halves are H(1/4) = 0.5623
    assert stats["classifier_bce"] == pytest.approx(2 * 0.5623, abs=0.02)
    # J_IRL = FKL(rho_E || rho_agent) = 3/4 log 3 + 1/4 log(1/3) = 0.5493
    assert stats["irl_loss"] == pytest.approx(0.5 * math.log(3), abs=0.05)
    assert torch.isfinite(loss)


def test_tiny_firl_run_counts_frames_and_its_reward_saves_and_loads(tmp_path):
    learner = FIRL(DOORKEY, demos=2, seed=0, n_envs=4, n_steps=64, classifier_steps=2, classifier_batch=32,
                   minibatch_size=64)
    before = {k: v.clone() for k, v in learner.reward.state_dict().items()}
    learner.learn(2048)
    assert learner.frames == 2048 and learner.protagonist_frames == 2048 and learner.iterations == 8
    assert all(math.isfinite(v) for k, v in learner.metrics.items() if k.startswith("reward/"))
    assert -1.0 < learner.metrics["reward/irl_loss"] < 10.0 and 0.0 < learner.metrics["reward/classifier_bce"] < 2.0
    assert any(not torch.equal(before[k], v) for k, v in learner.reward.state_dict().items())
    reward = learner.reward
    assert isinstance(reward, StateReward) and reward.algorithm == "f-irl" and reward.task == DOORKEY
    obs = learner.expert.observations[:16]
    acts = learner.expert.actions[:16]
    values = reward.reward(obs.numpy(), acts.numpy())
    assert np.isfinite(values).all() and np.abs(values).max() <= learner.config.reward_clip
    reward.save(tmp_path / "reward")
    np.testing.assert_array_equal(LearnedReward.load(tmp_path / "reward").reward(obs.numpy(), acts.numpy()), values)
    learner.save(tmp_path / "learner")
    loaded = Learner.load(tmp_path / "learner")
    assert isinstance(loaded, FIRL) and loaded.frames == 2048
    np.testing.assert_array_equal(loaded.reward.reward(obs.numpy(), acts.numpy()), values)
    actions, _ = learner.policy.predict(obs.numpy(), deterministic=True)
    np.testing.assert_array_equal(loaded.policy.predict(obs.numpy(), deterministic=True)[0], actions)


def test_firl_runs_on_a_continuous_task_with_ppo():
    learner = FIRL("PAGAR/InvertedPendulum-v0", demos=1, seed=0, n_envs=2, n_steps=64, minibatch_size=64,
                   classifier_steps=2, classifier_batch=32)
    assert learner.config.epochs == 10 and learner.config.lr == 3e-4  # the MuJoCo PPO settings
    learner.learn(128)
    assert learner.frames == 128
    assert all(math.isfinite(v) for k, v in learner.metrics.items() if k.startswith("reward/"))


def test_pagar_on_firl_runs_one_learn():
    from pagar_bench.algorithms.pagar import PAGAR

    learner = PAGAR(DOORKEY, demos=2, irl="firl", n_envs=2, n_steps=32)
    learner.learn(256)
    assert learner.frames >= 256 and learner.name == "pagar-firl"
    assert isinstance(learner.irl, FIRLObjective) and isinstance(learner.reward, StateReward)
    assert math.isfinite(learner.metrics["reward/irl_loss"]) and math.isfinite(learner.metrics["reward/regret"])
    assert 0 < learner.metrics["reward/multiplier"] < math.inf


def test_make_firl_objective_reads_fields_from_another_config():
    from pagar_bench.algorithms.pagar import PAGARConfig

    obs_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
    objective = make_firl_objective((obs_space, spaces.Discrete(2)), PAGARConfig(reward_clip=5.0), "pagar-firl", "t")
    assert objective.reward.clip == 5.0 and objective.divergence == "fkl" and objective.center_h
    # PAGAR's flat batches have no "segment": each transition is its own trajectory
    loss, stats = objective.loss({"obs": torch.rand(8, 3)}, {"obs": torch.rand(8, 3)})
    assert torch.isfinite(loss) and set(stats) >= {"irl_loss", "classifier_bce", "classifier_loss"}


def test_return_scaler_resumes_its_statistics_and_starts_each_env_on_a_fresh_return():
    gen = torch.Generator().manual_seed(1)
    rewards = torch.randn(32, 3, generator=gen)
    dones = torch.zeros(32, 3, dtype=torch.bool)  # episodes still running at the checkpoint
    scaler = ReturnScaler(3, 0.99)
    scaler(rewards, dones)
    assert scaler.returns.abs().min() > 0
    state = scaler.state()
    assert set(state) == {"mean", "var", "count"}
    # a resumed run's envs start fresh episodes: the same as a scaler whose episodes just ended
    resumed, ended = ReturnScaler(3, 0.99), ReturnScaler(3, 0.99)
    resumed.load_state({**state, "returns": [5.0, 5.0, 5.0]})  # an older checkpoint's field: not used
    ended.load_state(state)
    assert torch.equal(resumed.returns, torch.zeros(3, dtype=torch.float64))
    more = torch.randn(8, 3, generator=gen)
    torch.testing.assert_close(resumed(more, dones[:8]), ended(more, dones[:8]))
    assert (resumed.mean, resumed.var, resumed.count) == (ended.mean, ended.var, ended.count)
    assert resumed.count == pytest.approx(scaler.count + 24)


def test_firl_with_a_sac_policy_learner_runs_saves_and_reloads(tmp_path):
    """policy_learner="sac": the policy is a SACAgent trained on r_theta relabelling its replay
    batches; the learner saves (with and without its replay) and reloads."""
    from pagar_bench.algorithms.sac import SACAgent

    tiny = dict(n_envs=2, n_steps=32, classifier_steps=2, classifier_batch=32, policy_learner="sac",
                sac_learning_starts=32, sac_buffer_size=1024, sac_batch_size=32)
    learner = FIRL("PAGAR/InvertedPendulum-v0", demos=1, seed=0, **tiny)
    assert isinstance(learner.agent, SACAgent) and learner.config.sac_config().gamma == learner.config.gamma
    before = {k: v.clone() for k, v in learner.reward.state_dict().items()}
    seen = []
    relabel = learner._relabel
    learner._relabel = lambda batch: seen.append(batch) or relabel(batch)
    learner.learn(128)  # 2 iterations of 64 SAC steps, updates from frame 33
    assert learner.frames == 128 and learner.iterations == 2 and learner.agent.updates == 128 - 32
    # every replay batch scored by the learned reward, and the latest states once an iteration
    assert len(seen) == learner.agent.updates + learner.iterations
    assert any(not torch.equal(before[k], v) for k, v in learner.reward.state_dict().items())
    assert all(math.isfinite(v) for k, v in learner.metrics.items() if isinstance(v, float))
    assert "policy/critic_loss" in learner.metrics and "reward/irl_loss" in learner.metrics
    obs = learner.expert.observations[:8].numpy()
    actions = learner.policy.predict(obs, deterministic=True)[0]
    learner.save(tmp_path / "plain")
    learner.save(tmp_path / "checkpoint", training_state=True)
    loaded = Learner.load(tmp_path / "plain")
    assert isinstance(loaded, FIRL) and loaded.sac and loaded.frames == 128 and loaded.agent.updates == 96
    np.testing.assert_array_equal(loaded.policy.predict(obs, deterministic=True)[0], actions)
    for a, b in zip(learner.agent._params, loaded.agent._params):
        assert torch.equal(a, b)
    resumed = Learner.load(tmp_path / "checkpoint", demos=1)
    assert resumed.agent.replay.size == 128 and torch.equal(resumed.agent.replay.obs[:128], learner.agent.replay.obs[:128])
    resumed.learn(192)
    assert resumed.frames == 192 and resumed.agent.updates == 96 + 64
    # the default is still PPO
    assert FIRL.Config().policy_learner == "ppo"


def test_firl_sac_policy_learner_refuses_discrete_actions():
    with pytest.raises(PagarBenchError, match="Box actions"):
        FIRL(DOORKEY, demos=1, seed=0, policy_learner="sac", n_envs=2, n_steps=32)
