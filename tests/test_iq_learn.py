"""IQ-Learn: the chi^2 objective's terms by hand, the online replay's termination flags, a tiny
DoorKey run (frames, save/load, policies), and the continuous variant's reward."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import pagar_bench  # noqa: F401  (registers PAGAR/*)
from pagar_bench import demos as demos_module
from pagar_bench.algorithms import learner_class
from pagar_bench.algorithms.learner import Learner
from pagar_bench.algorithms.iq_learn import IQLearn, IQLearnConfig, discrete_iq_loss, iq_loss
from pagar_bench.errors import PagarBenchError
from pagar_bench.reward import ContinuousSoftQReward, LearnedReward, SoftQReward
from pagar_bench.tasks import spec

torch.set_num_threads(1)

DOORKEY = "PAGAR/DoorKey-5x5-v0"
PENDULUM = "PAGAR/InvertedPendulum-v0"

# a tiny Q-table over 3 states and 2 actions; observations are the state index
Q_TABLE = torch.tensor([[1.0, 2.0], [0.0, 3.0], [4.0, 1.0]])


def table_q(obs: torch.Tensor) -> torch.Tensor:
    return Q_TABLE[obs.long().reshape(-1)]


def hand_v(s: int, alpha: float) -> float:
    return alpha * math.log(sum(math.exp(q / alpha) for q in Q_TABLE[s].tolist()))


def tiny_batch(terminated: list[bool]) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    # row 0: online (s=1, a=0, s'=2); row 1: expert (s=0, a=1, s'=1)
    batch = {"obs": torch.tensor([1, 0]), "actions": torch.tensor([0, 1]), "next_obs": torch.tensor([2, 1]),
             "terminated": torch.tensor(terminated)}
    return batch, torch.tensor([False, True])


def hand_loss(terminated: list[bool], gamma: float, alpha: float, alpha_chi: float, v_absorbing: float = 0.0) -> float:
    """The objective written out for the two rows of :func:`tiny_batch`."""
    y_online = gamma * (v_absorbing if terminated[0] else hand_v(2, alpha))
    y_expert = gamma * (v_absorbing if terminated[1] else hand_v(1, alpha))
    r_online = 0.0 - y_online  # Q(1, 0) = 0
    r_expert = 2.0 - y_expert  # Q(0, 1) = 2
    softq = -r_expert
    value = ((hand_v(1, alpha) - y_online) + (hand_v(0, alpha) - y_expert)) / 2
    chi2 = (r_online**2 + r_expert**2) / 2 / (4 * alpha_chi)
    return softq + value + chi2


@pytest.mark.parametrize("terminated", [[True, True], [False, False], [True, False]],
                         ids=["terminated", "truncated", "mixed"])
def test_iq_loss_matches_the_hand_computation(terminated):
    gamma, alpha, alpha_chi = 0.9, 0.5, 0.5
    batch, is_expert = tiny_batch(terminated)
    loss, terms = discrete_iq_loss(table_q, None, batch, is_expert, alpha=alpha, gamma=gamma, alpha_chi=alpha_chi)
    assert loss.item() == pytest.approx(hand_loss(terminated, gamma, alpha, alpha_chi), rel=1e-6)
    # the expert's implicit reward r = Q(s, a) - gamma (1 - d) V(s')
    expected_r = 2.0 - (0.0 if terminated[1] else gamma * hand_v(1, alpha))
    assert terms["expert_reward"].item() == pytest.approx(expected_r, rel=1e-6)


def test_termination_removes_the_bootstrap_and_truncation_keeps_it():
    gamma, alpha, alpha_chi = 0.9, 0.5, 0.5
    batch, is_expert = tiny_batch([True, True])
    done_loss, done_terms = discrete_iq_loss(table_q, None, batch, is_expert, alpha=alpha, gamma=gamma,
                                             alpha_chi=alpha_chi)
    # with d = 1 nothing of V(s') is left: -Q_E + mean V(s) + mean Q^2 / (4 alpha_chi)
    v0, v1 = hand_v(0, alpha), hand_v(1, alpha)
    assert done_loss.item() == pytest.approx(-2.0 + (v1 + v0) / 2 + (0.0 + 4.0) / 2 / 2.0, rel=1e-6)
    assert done_terms["expert_reward"].item() == pytest.approx(2.0)
    batch, is_expert = tiny_batch([False, False])
    _, cut_terms = discrete_iq_loss(table_q, None, batch, is_expert, alpha=alpha, gamma=gamma, alpha_chi=alpha_chi)
    assert cut_terms["expert_reward"].item() == pytest.approx(2.0 - gamma * v1, rel=1e-6)


def test_target_network_gives_v_next_without_gradient():
    q = torch.nn.Parameter(Q_TABLE.clone())
    target = Q_TABLE + 1.0
    batch, is_expert = tiny_batch([False, False])
    loss, _ = discrete_iq_loss(lambda o: q[o.long()], lambda o: target[o.long()], batch, is_expert,
                               alpha=0.5, gamma=0.9, alpha_chi=0.5)
    loss.backward()
    # state 2 only appears as s' (online row): with a target network it gets no gradient
    assert q.grad[2].abs().sum().item() == 0.0
    # V_target(s) = V(s) + 1
    v_next = torch.tensor([hand_v(2, 0.5) + 1.0, hand_v(1, 0.5) + 1.0])
    r = torch.tensor([0.0, 2.0]) - 0.9 * v_next
    v_s = torch.tensor([hand_v(1, 0.5), hand_v(0, 0.5)])
    expected = -r[1] + (v_s - 0.9 * v_next).mean() + (r**2).mean() / 2.0
    assert loss.item() == pytest.approx(expected.item(), rel=1e-6)


@pytest.mark.parametrize("terminated", [[True, True], [False, False], [True, False]],
                         ids=["terminated", "truncated", "mixed"])
def test_absorbing_min_bootstraps_lsiq_lowest_value_after_termination_only(terminated):
    gamma, alpha, alpha_chi = 0.9, 0.5, 0.5
    v_a = IQLearnConfig(absorbing="min", gamma=gamma, alpha_chi=alpha_chi).absorbing_value()
    # r_min = -4 alpha_chi = -2, earned forever: V(s_A) = -2 / (1 - 0.9) = -20
    assert v_a == pytest.approx(-20.0)
    assert IQLearnConfig().absorbing_value() == 0.0
    batch, is_expert = tiny_batch(terminated)
    loss, terms = discrete_iq_loss(table_q, None, batch, is_expert, alpha=alpha, gamma=gamma, alpha_chi=alpha_chi,
                                   v_absorbing=v_a)
    assert loss.item() == pytest.approx(hand_loss(terminated, gamma, alpha, alpha_chi, v_a), rel=1e-6)
    # a terminal online row: r = Q(1, 0) - gamma V(s_A) = 0 + 18; a truncated one bootstraps V(s')
    expected_policy_r = 18.0 if terminated[0] else -gamma * hand_v(2, alpha)
    assert terms["policy_reward"].item() == pytest.approx(expected_policy_r, rel=1e-6)


def test_absorbing_repeat_weights_the_chi2_of_terminal_rows_by_one_minus_gamma():
    gamma, alpha, alpha_chi = 0.9, 0.5, 0.5
    config = IQLearnConfig(absorbing="repeat", gamma=gamma, alpha_chi=alpha_chi)
    assert config.absorbing_value() == 0.0 and config.terminal_chi2_weight() == pytest.approx(0.1)
    # online row truncated (bootstraps), expert row terminal: r_E = Q(0, 1) = 2, penalised 0.1 r_E^2
    batch, is_expert = tiny_batch([False, True])
    loss, terms = discrete_iq_loss(table_q, None, batch, is_expert, alpha=alpha, gamma=gamma, alpha_chi=alpha_chi,
                                   terminal_chi2_weight=config.terminal_chi2_weight())
    r_online = 0.0 - gamma * hand_v(2, alpha)
    assert terms["chi2_loss"].item() == pytest.approx((r_online**2 + 0.1 * 2.0**2) / 2 / (4 * alpha_chi), rel=1e-6)
    _, plain = discrete_iq_loss(table_q, None, batch, is_expert, alpha=alpha, gamma=gamma, alpha_chi=alpha_chi)
    assert terms["softq_loss"].item() == pytest.approx(plain["softq_loss"].item())
    assert terms["value_loss"].item() == pytest.approx(plain["value_loss"].item())


def test_v0_loss_is_one_minus_gamma_times_the_expert_states_value():
    gamma, alpha, alpha_chi = 0.9, 0.5, 0.5
    batch, is_expert = tiny_batch([False, True])
    _, terms = discrete_iq_loss(table_q, None, batch, is_expert, alpha=alpha, gamma=gamma, alpha_chi=alpha_chi,
                                value_loss="v0")
    # the expert row is s = 0; the online row's V(s) = V(1) is not in the term
    assert terms["value_loss"].item() == pytest.approx((1 - gamma) * hand_v(0, alpha), rel=1e-6)
    # the other terms are those of the "value" loss
    _, value_terms = discrete_iq_loss(table_q, None, batch, is_expert, alpha=alpha, gamma=gamma, alpha_chi=alpha_chi)
    for key in ("softq_loss", "chi2_loss"):
        assert terms[key].item() == pytest.approx(value_terms[key].item())


def test_the_authors_atari_recipe_sees_the_expert_rows_only():
    """value_loss="value_expert" with chi2_rows="expert": every term on the expert's rows,
    so Q(2, .), which only the online row reaches (its s'), gets no gradient."""
    gamma, alpha, alpha_chi = 0.9, 0.5, 0.5
    batch, is_expert = tiny_batch([False, False])
    q = Q_TABLE.clone().requires_grad_(True)
    loss, terms = discrete_iq_loss(lambda obs: q[obs.long().reshape(-1)], None, batch, is_expert, alpha=alpha,
                                   gamma=gamma, alpha_chi=alpha_chi, value_loss="value_expert", chi2_rows="expert")
    y_expert = gamma * hand_v(1, alpha)
    r_expert = 2.0 - y_expert
    assert terms["value_loss"].item() == pytest.approx(hand_v(0, alpha) - y_expert, rel=1e-6)
    assert terms["chi2_loss"].item() == pytest.approx(r_expert**2 / (4 * alpha_chi), rel=1e-6)
    assert loss.item() == pytest.approx(-r_expert + hand_v(0, alpha) - y_expert + r_expert**2 / (4 * alpha_chi),
                                        rel=1e-6)
    loss.backward()
    assert q.grad[2].abs().sum().item() == 0.0 and q.grad[0].abs().sum().item() > 0
    with pytest.raises(PagarBenchError, match="chi2_rows must be one of all, expert"):
        IQLearnConfig(chi2_rows="online")
    from pagar_bench.validation import check_config_values

    with pytest.raises(PagarBenchError, match="chi2_rows"):  # refused when a run is planned, not when it starts
        check_config_values(IQLearnConfig, {"chi2_rows": "online"}, "--set")
    # each option alone: the other term stays the "value" loss's
    _, alone = discrete_iq_loss(table_q, None, batch, is_expert, alpha=alpha, gamma=gamma, alpha_chi=alpha_chi,
                                chi2_rows="expert")
    _, plain = discrete_iq_loss(table_q, None, batch, is_expert, alpha=alpha, gamma=gamma, alpha_chi=alpha_chi)
    assert alone["chi2_loss"].item() == pytest.approx(terms["chi2_loss"].item())
    assert alone["value_loss"].item() == pytest.approx(plain["value_loss"].item())
    _, alone = discrete_iq_loss(table_q, None, batch, is_expert, alpha=alpha, gamma=gamma, alpha_chi=alpha_chi,
                                value_loss="value_expert")
    assert alone["value_loss"].item() == pytest.approx(terms["value_loss"].item())
    assert alone["chi2_loss"].item() == pytest.approx(plain["chi2_loss"].item())
    # and the learner passes them on
    assert IQLearnConfig(value_loss="value_expert", chi2_rows="expert").loss_options() == {
        "v_absorbing": 0.0, "terminal_chi2_weight": 1.0, "value_loss": "value_expert", "chi2_rows": "expert"}


def test_iq_loss_terms_sum_to_the_loss():
    torch.manual_seed(0)
    q_sa, v_s, v_next = torch.randn(8), torch.randn(8), torch.randn(8)
    terminated = torch.tensor([0, 1, 0, 0, 1, 0, 0, 0], dtype=torch.bool)
    is_expert = torch.arange(8) >= 4
    loss, terms = iq_loss(q_sa, v_s, v_next, terminated, is_expert, 0.99, 0.5)
    assert loss.item() == pytest.approx((terms["softq_loss"] + terms["value_loss"] + terms["chi2_loss"]).item())


def test_config_defaults_per_family_and_validation():
    discrete = IQLearn.default_config(spec(DOORKEY))
    continuous = IQLearn.default_config(spec(PENDULUM))
    assert (discrete.alpha, discrete.alpha_chi, discrete.gamma, discrete.lr) == (0.01, 0.5, 0.99, 1e-4)
    assert (continuous.batch_size, continuous.use_target, continuous.tau) == (256, True, 0.005)
    assert continuous.hidden == (256, 256)
    with pytest.raises(PagarBenchError, match="batch_size"):
        IQLearnConfig(batch_size=0)
    with pytest.raises(PagarBenchError, match="absorbing"):
        IQLearnConfig(absorbing="learned")
    with pytest.raises(PagarBenchError, match="value_loss"):
        IQLearnConfig(value_loss="v1")
    for absorbing in ("min", "repeat"):
        with pytest.raises(PagarBenchError, match="gamma < 1"):
            IQLearnConfig(absorbing=absorbing, gamma=1.0)
    with pytest.raises(PagarBenchError, match="preset"):
        IQLearnConfig.for_task(spec(DOORKEY), preset="slow")
    assert learner_class("iq-learn") is IQLearn


def test_minigrid_default_is_the_fast_preset_and_the_authors_one_stays_available():
    fast = IQLearn.default_config(spec(DOORKEY))
    # 16 envs, one update of 128 + 128 per vec-env step
    assert (fast.n_envs, fast.batch_size, fast.train_freq, fast.gradient_steps) == (16, 128, 1, 1)
    authors = IQLearnConfig.for_task(spec(DOORKEY), preset="authors")
    # one env, one update of 32 + 32 per frame: the dataclass defaults
    assert authors == IQLearnConfig()
    assert (authors.n_envs, authors.batch_size, authors.use_target) == (1, 32, True)
    assert IQLearnConfig.for_task(spec(PENDULUM), preset="authors").absorbing == "zero"
    # MuJoCo: 4 envs, one update of 256 + 256 per vec-env step, LS-IQ's V(s_A) after a fall
    continuous = IQLearn.default_config(spec(PENDULUM))
    assert (continuous.n_envs, continuous.batch_size, continuous.absorbing) == (4, 256, "min")
    assert continuous.absorbing_value() == pytest.approx(-200.0)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny DoorKey run with the default (fast) settings: 2000 frames asked, updates from the 500th."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("PAGAR_BENCH_CACHE", str(tmp_path_factory.mktemp("cache")))
        demos = demos_module.load(DOORKEY, episodes=3)
    learner = IQLearn(DOORKEY, demos, seed=0, learning_starts=500)
    learner.learn(2000)
    return learner, demos


def test_tiny_run_counts_every_frame(trained):
    learner, _ = trained
    # iterations of 256 frames: 2000 asked, 2048 run, every one counted and stored
    assert learner.frames == learner.protagonist_frames == learner.replay.size == 2048
    assert learner.iterations == 8
    # 128 vec-env steps of 16 envs; one update per step from the 32nd (512 >= 500 stored)
    assert learner.updates == 128 - 32 + 1
    assert np.isfinite(learner.metrics["reward/irl_loss"])


def test_authors_preset_updates_once_per_frame(tmp_path, monkeypatch):
    monkeypatch.setenv("PAGAR_BENCH_CACHE", str(tmp_path / "cache"))
    demos = demos_module.load(DOORKEY, episodes=1)
    config = IQLearnConfig.for_task(spec(DOORKEY), preset="authors", learning_starts=100, iteration_frames=100)
    learner = IQLearn(DOORKEY, demos, seed=0, config=config)
    learner.learn(300)
    assert learner.frames == learner.replay.size == 300 and learner.iterations == 3
    assert learner.updates == 300 - 100 + 1


def test_rewards_after_training_are_finite_and_load_identically(trained, tmp_path):
    learner, demos = trained
    tr = demos.transitions()
    batch = (tr.observations, tr.actions, tr.next_observations, tr.terminated)
    rewards = learner.reward.reward(*batch)
    assert rewards.shape == (len(tr),) and np.isfinite(rewards).all()
    # IQ-Learn's implicit reward ranks the expert's transitions above the policy's average
    online = learner.replay.sample(256, torch.Generator().manual_seed(1))
    policy_rewards = learner.reward.reward(online["obs"].numpy(), online["actions"].numpy(),
                                           online["next_obs"].numpy(), online["terminated"].numpy())
    assert np.isfinite(policy_rewards).all()
    assert rewards.mean() > policy_rewards.mean()
    learner.reward.save(tmp_path / "reward")
    loaded = LearnedReward.load(tmp_path / "reward")
    assert isinstance(loaded, SoftQReward) and loaded.algorithm == "iq-learn"
    np.testing.assert_array_equal(loaded.reward(*batch), rewards)


def test_policies_run_the_q_network_and_survive_save_and_load(trained, tmp_path):
    learner, demos = trained
    obs = demos.transitions().observations
    greedy, _ = learner.policy.predict(obs, deterministic=True)
    q = learner.reward.q_values(torch.as_tensor(obs))
    np.testing.assert_array_equal(greedy, q.argmax(1).numpy())
    learner.save(tmp_path / "learner")
    loaded = Learner.load(tmp_path / "learner")
    assert isinstance(loaded, IQLearn) and loaded.frames == 2048
    np.testing.assert_array_equal(loaded.policy.predict(obs, deterministic=True)[0], greedy)
    torch.testing.assert_close(loaded.q_target.q_values(torch.as_tensor(obs)),
                               learner.q_target.q_values(torch.as_tensor(obs)), rtol=0, atol=0)
    with pytest.raises(PagarBenchError, match="no demonstrations"):
        loaded.learn(4000)


def test_stochastic_predict_samples_softmax_of_q_over_alpha():
    learner = IQLearn(DOORKEY, None, seed=0, alpha=0.05)
    obs = np.repeat(learner.collector.obs[:1], 4000, axis=0)
    torch.manual_seed(0)
    actions, _ = learner.policy.predict(obs, deterministic=False)
    freq = np.bincount(actions, minlength=7) / len(actions)
    probs = torch.softmax(learner.reward.q_values(torch.as_tensor(obs[:1])) / 0.05, 1)[0].detach().numpy()
    np.testing.assert_allclose(freq, probs, atol=0.03)


def test_time_limits_are_stored_as_not_terminal():
    # a near-uniform policy (large alpha) on DoorKey: episodes end by the 250-step time limit
    learner = IQLearn(DOORKEY, None, seed=0, alpha=100.0, n_envs=2)
    for _ in range(600):
        learner.collector.step()
    ended = len(learner.collector.stats.returns)
    assert ended >= 4
    # MiniGrid terminates only on reaching the goal: every other episode end is a truncation
    assert int(learner.replay.terminated.sum()) == sum(learner.collector.stats.successes)
    assert learner.collector.frames == 1200


def test_continuous_iq_learn_trains_and_exports_a_soft_q_continuous_reward(tmp_path, monkeypatch):
    monkeypatch.setenv("PAGAR_BENCH_CACHE", str(tmp_path / "cache"))
    demos = demos_module.load(PENDULUM, episodes=1)
    learner = IQLearn(PENDULUM, demos, seed=0, n_envs=1, learning_starts=100, batch_size=32, hidden=(32, 32),
                      iteration_frames=100)
    learner.learn(300)
    assert learner.frames == 300 and learner.updates == 201
    tr = demos.transitions()
    batch = (tr.observations[:64], tr.actions[:64], tr.next_observations[:64], tr.terminated[:64])
    reward = learner.reward
    assert isinstance(reward, ContinuousSoftQReward)
    out = reward.reward(*batch)
    assert np.isfinite(out).all()
    # a transition scores the same alone as in a batch (V(s') uses fixed noise)
    np.testing.assert_allclose(reward.reward(*(x[3:4] for x in batch)), out[3:4], rtol=1e-5, atol=1e-6)
    # termination drops gamma V(s'): the reward is Q(s, a) itself, the absorbing state's value
    # (-200 by default, LS-IQ's) inside it, received at the last step
    assert learner.config.absorbing_value() == pytest.approx(-200.0)
    obs_t = torch.as_tensor(batch[0], dtype=torch.float32)
    q = reward.q_value(obs_t, reward.normalise_actions(torch.as_tensor(batch[1]))).detach().numpy()
    np.testing.assert_allclose(reward.reward(*batch[:3], np.ones(64, dtype=bool)), np.clip(q, -10, 10),
                               rtol=1e-5, atol=1e-6)
    # the SAC model acts with our actor: its greedy action is tanh(mu) rescaled to [-3, 3]
    action, _ = learner.policy.predict(batch[0], deterministic=True)
    mode = reward.env_actions(reward.actor.mode(reward.features(obs_t))).detach().numpy()
    np.testing.assert_allclose(action, mode, rtol=1e-5, atol=1e-6)
    reward.save(tmp_path / "reward")
    np.testing.assert_array_equal(LearnedReward.load(tmp_path / "reward").reward(*batch), out)
    learner.save(tmp_path / "learner")
    loaded = Learner.load(tmp_path / "learner")
    np.testing.assert_array_equal(loaded.policy.predict(batch[0], deterministic=True)[0], action)


def test_soft_q_continuous_refuses_unbounded_or_discrete_actions():
    from gymnasium import spaces

    obs = spaces.Box(-1, 1, (3,))
    with pytest.raises(PagarBenchError, match="bounded Box"):
        ContinuousSoftQReward(obs, spaces.Box(-np.inf, np.inf, (1,)))
    with pytest.raises(PagarBenchError, match="bounded Box"):
        ContinuousSoftQReward(obs, spaces.Discrete(3))


def test_auto_alpha_falls_while_the_policy_is_too_random_and_rises_when_too_greedy(tmp_path):
    learner = IQLearn(DOORKEY, 2, seed=0, auto_alpha=True, alpha=0.1, target_entropy=0.5)
    obs = torch.as_tensor(learner.collector.obs)
    assert learner.target_entropy == pytest.approx(0.5 * np.log(7))
    with torch.no_grad():
        learner.q.q_net[-1].weight.zero_()
        learner.q.q_net[-1].bias.zero_()  # Q(s, .) flat: softmax(Q/alpha) uniform, entropy log 7 > target
    before = learner.alpha
    terms = learner._alpha_step(obs)
    assert learner.alpha < before and terms["policy_entropy"].item() == pytest.approx(np.log(7), rel=1e-5)
    with torch.no_grad():
        learner.q.q_net[-1].bias.copy_(torch.arange(7.0) * 10.0)  # one action far ahead: entropy ~0 < target
    low = learner.alpha
    learner._alpha_step(obs)
    assert learner.alpha > low
    # every reader of alpha follows it: the exported reward's V(s'), the SB3 policy's softmax
    assert learner.q.alpha == learner.q_target.alpha == learner.model.policy.q_net.alpha == learner.alpha
    learner.save(tmp_path / "l", training_state=True)
    back = Learner.load(tmp_path / "l", demos=learner.demos)
    assert back.alpha == learner.alpha and back.model.policy.q_net.alpha == learner.alpha
    assert "alpha" in back._optimizers() and back._extra_state()["log_alpha"] == learner._extra_state()["log_alpha"]
    from pagar_bench.reward import LearnedReward

    assert LearnedReward.load(tmp_path / "l" / "reward").alpha == pytest.approx(learner.alpha)


def test_a_fixed_alpha_keeps_no_temperature_state():
    learner = IQLearn(DOORKEY, 2, seed=0)
    assert learner.log_alpha is None and "alpha" not in learner._optimizers()
    assert "log_alpha" not in learner._extra_state() and learner.alpha == learner.config.alpha
