"""PAGAR's signs and directions on hand-made batches: the regret's gradient, the reward
loss it enters, the protagonist's off-policy term, and the policies' reward."""

import copy
import json
import math

import pytest
import torch

from pagar_bench.algorithms import pagar as pagar_module
from pagar_bench.algorithms import agent as agent_module
from pagar_bench.algorithms.ppo import ppo_update
from pagar_bench.algorithms.rollout import evaluate_policy, score
from pagar_bench.algorithms.pagar import PAGAR, PAGARConfig, regret_estimate
from pagar_bench.tasks import spec
from tiny import tiny

TASK = "PAGAR/DoorKey-5x5-v0"
TINY = tiny("pagar-gail", minibatch_size=64)


def test_regret_gradient_is_the_importance_weight_minus_one_on_each_batch():
    # d Regret / d r = (pi_A/pi_P - 1)/N on B_P and (1 - pi_P/pi_A)/N on B_A: r goes up where
    # the antagonist is the likelier of the two policies and down where the protagonist is
    r_p = torch.tensor([0.5, -1.0, 2.0, 0.0], requires_grad=True)
    r_a = torch.tensor([1.0, 0.3, -0.2], requires_grad=True)
    ratio_ap = torch.tensor([3.0, 1.0, 0.25, 0.5])  # pi_A / pi_P on B_P
    ratio_pa = torch.tensor([0.2, 1.0, 4.0])        # pi_P / pi_A on B_A
    regret, _ = regret_estimate(r_p, r_a, ratio_ap, ratio_pa, torch.tensor(0.3), gamma=0.99)
    regret.backward()
    assert torch.allclose(r_p.grad, (ratio_ap - 1) / 4)
    assert torch.allclose(r_a.grad, (1 - ratio_pa) / 3)


def test_regret_slack_gradient_falls_on_the_largest_reward_with_weight_c_alpha_squared():
    gamma, alpha = 0.9, 0.2
    slack = 4 * gamma / (1 - gamma) * alpha**2
    r_p = torch.tensor([0.5, -3.0], requires_grad=True)
    r_a = torch.tensor([2.0, 0.1], requires_grad=True)
    ones = torch.ones(2)
    regret, _ = regret_estimate(r_p, r_a, ones, ones, torch.tensor(alpha), gamma, slack_grad=True)
    regret.backward()
    # lower bound (B_P) subtracts C alpha^2 max|r|: |r| of the largest sample is pushed down
    assert r_p.grad.tolist() == pytest.approx([0.0, slack])   # d(-slack*|-3|)/dr = +slack
    assert r_a.grad.tolist() == pytest.approx([slack, 0.0])   # upper bound adds it


def _learner(**overrides):
    return PAGAR(TASK, demos=2, seed=0, **{**TINY, **overrides})


def test_reward_loss_is_minus_c_times_regret_with_ratios_of_the_current_policies(monkeypatch):
    learner = _learner(adaptive=False, multiplier=0.5)
    roll_p = learner.protagonist.collector.collect(32)
    roll_a = learner.antagonist.collector.collect(32)
    # make the two policies differ so that the ratios are not all 1
    with torch.no_grad():
        learner.antagonist.policy.action_net.bias.add_(torch.linspace(-2, 2, learner.antagonist.venv.action_space.n))
    captured = {}

    def fake_reward_steps(irl, optimizer, expert, agent, config, generator, step, *, steps, extra_loss,
                          extra_batches, clamp_rewards=True, draw=None):
        r_agent = torch.zeros(agent["obs"].shape[0], requires_grad=True)
        r_extra = [torch.zeros(b["obs"].shape[0], requires_grad=True) for b in extra_batches]
        loss, stats = extra_loss(r_agent, r_extra, {"irl_loss": 1.0})
        loss.backward()
        captured.update(grad_a=r_agent.grad, grad_p=r_extra[0].grad, n_extra=len(extra_batches))
        return {"irl_loss": 1.0, **stats}

    monkeypatch.setattr(pagar_module, "reward_steps", fake_reward_steps)
    learner._reward_update(roll_p, roll_a)
    obs_p, act_p = roll_p.flat("obs"), roll_p.flat("actions")
    obs_a, act_a = roll_a.flat("obs"), roll_a.flat("actions")
    with torch.no_grad():
        logp_pp = evaluate_policy(learner.protagonist.policy, obs_p, act_p)[1]
        logp_ap = evaluate_policy(learner.antagonist.policy, obs_p, act_p)[1]
        logp_pa = evaluate_policy(learner.protagonist.policy, obs_a, act_a)[1]
        logp_aa = evaluate_policy(learner.antagonist.policy, obs_a, act_a)[1]
    ratio_ap = (logp_ap - logp_pp).exp().clamp(0, learner.config.ratio_clip)
    ratio_pa = (logp_pa - logp_aa).exp().clamp(0, learner.config.ratio_clip)
    assert captured["n_extra"] == 1  # B_A's rewards come from the J_IRL pass over the whole B_A
    c, n = 0.5, obs_p.shape[0]
    # loss = -c * Regret: gradient descent moves r by +c (pi_A/pi_P - 1)/N on B_P ...
    assert torch.allclose(captured["grad_p"], -c * (ratio_ap - 1) / n, atol=1e-7)
    # ... and by +c (1 - pi_P/pi_A)/N on B_A
    assert torch.allclose(captured["grad_a"], -c * (1 - ratio_pa) / n, atol=1e-7)
    assert not torch.allclose(ratio_ap, torch.ones_like(ratio_ap))


@pytest.mark.parametrize("irl, output", [("gail", "trunk.2"), ("vail", "head")])
def test_regret_clamp_false_gives_the_regret_the_rewards_beyond_the_clamp_with_their_gradient(irl, output):
    learner = _learner(irl=irl)
    agent = learner.antagonist.collector.collect(32).transitions()
    expert = learner.expert.sample(agent["obs"].shape[0], learner.generator)
    reward = learner.irl.reward
    layer = dict(reward.named_modules())[output]
    with torch.no_grad():
        layer.bias.add_(100.0)  # a saturated discriminator: D ~ 1, r = -logit ~ -100 on every sample
    for clamp in (True, False):
        reward.zero_grad()
        _, _, r_agent, _ = learner.irl.loss_and_rewards(expert, agent, clamp=clamp)
        r_agent.sum().backward()
        if clamp:  # at the clamp: -10, and no gradient for the regret to follow
            assert torch.all(r_agent == -reward.clip) and not layer.bias.grad.abs().sum()
        else:
            assert torch.all(r_agent < -50) and layer.bias.grad.sum().item() == pytest.approx(-agent["obs"].shape[0])


def test_regret_clamp_reaches_the_reward_steps(monkeypatch):
    seen = []
    real = pagar_module.reward_steps
    monkeypatch.setattr(pagar_module, "reward_steps",
                        lambda *a, **k: seen.append(k["clamp_rewards"]) or real(*a, **k))
    for clamp in (True, False):
        learner = _learner(regret_clamp=clamp)
        learner._reward_update(learner.protagonist.collector.collect(32), learner.antagonist.collector.collect(32))
    assert seen == [True, False]


def test_multiplier_grows_under_delta_and_shrinks_over_it(monkeypatch):
    learner = _learner(delta=1.2, c_min=1e-6, c_max=1e6, multiplier=1e-2)
    roll_p, roll_a = learner.protagonist.collector.collect(32), learner.antagonist.collector.collect(32)
    for irl_loss, direction in ((0.7, +1), (1.386, -1)):
        monkeypatch.setattr(pagar_module, "reward_steps", lambda *a, **k: {"irl_loss": irl_loss})
        before = learner.log_c
        learner._reward_update(roll_p, roll_a)
        assert learner.log_c - before == pytest.approx(1.2 - irl_loss)
        assert math.copysign(1, learner.log_c - before) == direction


def _fresh_policy_and_rollouts():
    learner = _learner(ent_coef=0.0, vf_coef=0.0, off_policy_dual_clip=0.0)
    roll_p, roll_a = learner.protagonist.collector.collect(32), learner.antagonist.collector.collect(32)
    for r in (roll_p, roll_a):
        r.returns = r.values.clone()
    roll_p.advantages = torch.zeros_like(roll_p.values)  # only the off-policy term can move pi_P
    return learner, roll_p, roll_a


def _params(policy):
    return torch.cat([p.detach().flatten().clone() for p in policy.parameters()])


def test_off_policy_term_raises_pi_P_of_the_antagonists_good_actions_with_ratio_pi_P_over_pi_A():
    learner, roll_p, roll_a = _fresh_policy_and_rollouts()
    policy = learner.protagonist.policy
    obs_a, act_a = roll_a.flat("obs"), roll_a.flat("actions")
    with torch.no_grad():
        logp_before = evaluate_policy(policy, obs_a, act_a)[1]
    # ratio pi_P / b with b = pi_P itself: 1, inside the clip range, so the term moves pi_P
    roll_a.log_probs = logp_before.reshape(roll_a.log_probs.shape).clone()
    roll_a.advantages = torch.ones_like(roll_a.values)
    ppo_update(policy, [(roll_p, True), (roll_a, False)], learner.config, learner.generator)
    with torch.no_grad():
        logp_after = evaluate_policy(policy, obs_a, act_a)[1]
    assert logp_after.mean() > logp_before.mean()


def test_off_policy_term_is_clipped_on_the_behaviour_log_probs_of_the_antagonists_rollout():
    learner, roll_p, roll_a = _fresh_policy_and_rollouts()
    policy = learner.protagonist.policy
    # b(a|s) = 1e-3: pi_P / b >> 1 + clip, so positive advantages are clipped (no gradient);
    # were the ratio read against pi_P's own old log-probs it would be 1 and pi_P would move
    roll_a.log_probs = torch.full_like(roll_a.log_probs, math.log(1e-3))
    roll_a.advantages = torch.ones_like(roll_a.values)
    before = _params(policy)
    ppo_update(policy, [(roll_p, True), (roll_a, False)], learner.config, learner.generator)
    assert torch.equal(_params(policy), before)


def test_dual_clip_bounds_the_off_policy_term_of_negative_advantages():
    learner, roll_p, roll_a = _fresh_policy_and_rollouts()
    policy = learner.protagonist.policy
    roll_a.log_probs = torch.full_like(roll_a.log_probs, math.log(1e-3))  # ratio >> 3
    roll_a.advantages = -torch.ones_like(roll_a.values)
    before = _params(policy)
    ppo_update(policy, [(roll_p, True), (roll_a, False)], learner.config, learner.generator, dual_clip=3.0)
    assert torch.equal(_params(policy), before)  # bounded at 3 * A: no gradient
    ppo_update(policy, [(roll_p, True), (roll_a, False)], learner.config, learner.generator)
    assert not torch.equal(_params(policy), before)  # without the bound -ratio * A pushes pi_P down


def test_off_policy_entropy_false_pays_the_entropy_bonus_on_the_protagonists_own_samples_only():
    learner, roll_p, roll_a = _fresh_policy_and_rollouts()
    learner.config.ent_coef = 0.5
    learner.config.epochs = 1  # one permutation per rollout: B_P's minibatches are the same either way
    roll_a.advantages = torch.zeros_like(roll_a.values)  # no advantage anywhere: only entropy moves pi_P
    policy = learner.protagonist.policy
    start = copy.deepcopy(policy.state_dict())

    def entropy_on(rollouts, **kw):
        policy.load_state_dict(start)
        ppo_update(policy, rollouts, learner.config, torch.Generator().manual_seed(0), **kw)
        with torch.no_grad():
            return evaluate_policy(policy, roll_a.flat("obs"), roll_a.flat("actions"))[2].mean().item()

    own_only = entropy_on([(roll_p, True)])
    # the B_A term still runs (ratio, clip), but pays no bonus: the update is B_P's alone
    assert entropy_on([(roll_p, True), (roll_a, False)], off_policy_entropy=False) == pytest.approx(own_only, abs=1e-6)
    # with the bonus on B_A as well (the default) entropy on B_A's states rises further (a
    # fresh policy is near the maximum, ln 7, so the step is small but there)
    assert entropy_on([(roll_p, True), (roll_a, False)]) > own_only + 1e-6


@pytest.mark.parametrize("mode", ["corrected", "log-pi-A", "discriminator"])
def test_policies_reward_adds_the_log_prob_corrections_of_each_mode(monkeypatch, mode):
    # the rewards GAE sees, before PPO's return scaling (tested on its own below)
    learner = _learner(policy_reward=mode, normalize_reward=False)
    antagonist = learner.antagonist.policy
    seen = []
    real_gae = agent_module.compute_gae

    def spy(rollout, rewards, gamma, lam, *more):
        # called after both rollouts, before any update: pi_A is the one that collected B_A
        with torch.no_grad():
            logp_a = evaluate_policy(antagonist, rollout.flat("obs"), rollout.flat("actions"))[1]
            seen.append((rewards.clone(), score(learner.irl.reward, rollout), logp_a, rollout.flat("log_probs")))
        real_gae(rollout, rewards, gamma, lam, *more)

    monkeypatch.setattr(agent_module, "compute_gae", spy)
    learner._iteration()
    (rew_p, disc_p, logp_a_on_p, logp_p_on_p), (rew_a, disc_a, logp_a_on_a, behaviour_a) = seen
    assert torch.allclose(logp_a_on_a, behaviour_a, atol=1e-5)  # B_A's log-probs are pi_A's
    clip = learner.config.reward_clip
    if mode == "corrected":
        # protagonist: r + log pi_A - log pi_P (~ log pi_E/pi_P); antagonist: r, as in GAIL
        assert torch.allclose(rew_p, (disc_p + logp_a_on_p - logp_p_on_p).clamp(-clip, clip), atol=1e-5)
        assert torch.equal(rew_a, disc_a)
        # where the two policies agree the correction vanishes; it favours pi_A's likelier actions
        gap = rew_p - disc_p
        assert torch.allclose(gap, logp_a_on_p - logp_p_on_p, atol=1e-5) and not torch.allclose(gap, 0 * gap)
    elif mode == "log-pi-A":
        assert torch.allclose(rew_p, (disc_p + logp_a_on_p).clamp(-clip, clip), atol=1e-5)
        assert torch.allclose(rew_a, (disc_a + behaviour_a).clamp(-clip, clip), atol=1e-5)
        assert bool((rew_p <= disc_p + 1e-6).all())  # log pi_A <= 0: never raises a Discrete reward
    else:
        assert torch.equal(rew_p, disc_p) and torch.equal(rew_a, disc_a)


def test_policy_reward_defaults_to_corrected_for_minigrid_discriminators_only():
    minigrid, mujoco = spec(TASK), spec("PAGAR/InvertedPendulum-v0")
    assert PAGARConfig.for_task(minigrid, irl="gail").policy_reward == "corrected"
    assert PAGARConfig.for_task(minigrid, irl="vail").policy_reward == "corrected"
    assert PAGARConfig.for_task(minigrid, irl="firl").policy_reward == "discriminator"
    assert PAGARConfig.for_task(mujoco, irl="gail").policy_reward == "discriminator"
    assert PAGAR(TASK, demos=1, irl="firl", **TINY).config.policy_reward == "discriminator"


def test_rewards_are_return_normalised_for_ppo_on_minigrid_and_for_firl():
    from pagar_bench.algorithms.gail import GAIL, AdversarialConfig

    minigrid, mujoco = spec(TASK), spec("PAGAR/InvertedPendulum-v0")
    assert AdversarialConfig.for_task(minigrid).normalize_reward
    assert not AdversarialConfig.for_task(mujoco).normalize_reward
    for irl in ("gail", "vail", "firl"):
        assert PAGARConfig.for_task(minigrid, irl=irl).normalize_reward
    assert PAGARConfig.for_task(mujoco, irl="firl").normalize_reward
    assert not PAGARConfig.for_task(mujoco, irl="gail").normalize_reward
    assert not PAGARConfig.for_task(minigrid, irl="gail", normalize_reward=False).normalize_reward
    # the learners build their configs through for_task, and the scaler does scale
    learner = GAIL(TASK, demos=1, **TINY)
    assert learner.config.normalize_reward
    learner.learn(learner.config.n_envs * learner.config.n_steps)
    assert learner.agent.scaler.count > 1 and learner.agent.scaler.var != 1.0


def test_unknown_policy_reward_is_refused():
    from pagar_bench.errors import PagarBenchError

    with pytest.raises(PagarBenchError, match="policy_reward"):
        _learner(policy_reward="logit")


@pytest.mark.parametrize("algo", ["pagar-gail", "gail"])
@pytest.mark.parametrize("reward_first", [False, True])
def test_reward_first_moves_the_reward_step_before_the_rollouts_are_scored(monkeypatch, reward_first, algo):
    from pagar_bench.algorithms.gail import GAIL

    learner = _learner(reward_first=reward_first) if algo == "pagar-gail" else \
        GAIL(TASK, demos=2, seed=0, **tiny("gail", reward_first=reward_first))  # the authors' order for GAIL too
    order = []
    real_update, real_score = learner._reward_update, learner.irl.policy_rewards
    monkeypatch.setattr(learner, "_reward_update", lambda *a: order.append("reward") or real_update(*a))
    monkeypatch.setattr(learner.irl, "policy_rewards", lambda *a, **k: order.append("score") or real_score(*a, **k))
    monkeypatch.setattr(agent_module, "ppo_update", lambda *a, **k: order.append("ppo") or {})
    metrics = learner._iteration()
    scored = ["score", "score", "ppo", "ppo"] if algo == "pagar-gail" else ["score", "ppo"]
    assert order == (["reward"] + scored if reward_first else scored + ["reward"])
    assert "reward/irl_loss" in metrics and ("reward/multiplier" in metrics or algo == "gail")


def test_reward_first_is_the_default_over_discriminators_not_over_firl():
    task = spec(TASK)
    assert PAGARConfig.for_task(task, irl="gail").reward_first and PAGARConfig.for_task(task, irl="vail").reward_first
    assert not PAGARConfig.for_task(task, irl="firl").reward_first  # f-IRL's own order: reward after the policy
    assert not PAGARConfig.for_task(task, irl="gail", reward_first=False).reward_first


# ------------------------------------------------------------ c, J_IRL and the regret's gradient share

def test_the_gradient_shares_are_the_norms_of_each_parts_gradient():
    w = torch.nn.Parameter(torch.tensor([1.0, -2.0]))
    unused = torch.nn.Parameter(torch.zeros(3))  # a reward parameter neither part reaches
    optimizer = torch.optim.SGD([w, unused], lr=0.1)
    regret_part = 4.0 * w[0]             # its gradient (4, 0)
    loss = 3.0 * w.sum() + regret_part   # J_IRL's gradient (3, 3)
    shares = PAGAR._gradient_shares(optimizer, loss, regret_part)
    assert shares["regret_grad_norm"] == pytest.approx(4.0)
    assert shares["irl_grad_norm"] == pytest.approx(3.0 * math.sqrt(2.0))
    assert shares["regret_grad_share"] == pytest.approx(4.0 / (4.0 + 3.0 * math.sqrt(2.0)))
    assert w.grad is None  # the step's own gradient is left to the step
    loss.backward()  # the graph is still there
    assert shares == PAGAR._gradient_shares(optimizer, 3.0 * w.sum() + 4.0 * w[0], 4.0 * w[0])
    assert math.isnan(PAGAR._gradient_shares(optimizer, 0.0 * w.sum(), 0.0 * w[0])["regret_grad_share"])


@pytest.mark.parametrize("irl", ["gail", "vail"])
def test_the_regret_part_of_the_reward_gradient_scales_with_c_and_the_irl_part_does_not(irl):
    # one reward step, taken first: both learners step from the same reward on the same batches,
    # the regret part of the loss is c (-Regret_hat), so its gradient's norm is c's ratio
    metrics = []
    for c in (0.5, 0.05):
        learner = PAGAR(TASK, demos=2, seed=0, irl=irl, **tiny("pagar-gail", adaptive=False, multiplier=c))
        metrics.append(learner._iteration())
    big, small = metrics
    assert big["reward/regret_grad_norm"] == pytest.approx(10.0 * small["reward/regret_grad_norm"], rel=1e-4)
    assert big["reward/irl_grad_norm"] == pytest.approx(small["reward/irl_grad_norm"], rel=1e-5)
    for m in metrics:
        norm_r, norm_i = m["reward/regret_grad_norm"], m["reward/irl_grad_norm"]
        assert norm_r > 0 and norm_i > 0 and m["reward/regret_grad_share"] == pytest.approx(norm_r / (norm_r + norm_i))
    assert big["reward/multiplier"] == pytest.approx(0.5) and small["reward/multiplier"] == pytest.approx(0.05)


def test_measuring_the_gradient_share_leaves_the_training_unchanged(monkeypatch):
    from digests import learner_digest

    def two_iterations():
        learner = _learner(reward_steps=2)
        learner.learn(2 * 128)
        return learner_digest(learner), learner.metrics

    measured, metrics = two_iterations()
    monkeypatch.setattr(PAGAR, "_gradient_shares", staticmethod(lambda *a: {}))
    unmeasured, plain = two_iterations()
    assert measured == unmeasured and "reward/regret_grad_share" in metrics and "reward/regret_grad_share" not in plain


def test_a_run_with_train_curve_records_c_j_irl_and_the_regret_share_at_every_iteration(tmp_path):
    from pagar_bench import training
    from pagar_bench.records import validate_run

    config = tiny("pagar-gail", multiplier=1e-3, c_min=1e-5, c_max=1.0, delta=1.2)
    run = training.RunConfig(algo="pagar-gail", task=TASK, demos=1, frames=4 * 128, seed=0, eval_every=512,
                             eval_episodes=1, final_eval_episodes=1, overrides=config, train_curve=True)
    record = training.train(run, tmp_path / "run", tensorboard=False)
    learner = record.pop("_learner")
    columns = record["learner_curve"]
    assert set(columns) == {"protagonist_frames", "multiplier", "irl_loss", "regret", "regret_grad_share"}
    assert columns["protagonist_frames"] == [p[0] for p in record["train_curve"]] == [64, 128, 192, 256]
    # one reward step an iteration, c moved after it: log c_k = log c_{k-1} + delta - J_IRL_k (within bounds)
    c = 1e-3
    for multiplier, irl_loss in zip(columns["multiplier"], columns["irl_loss"]):
        c = min(1.0, max(1e-5, c * math.exp(1.2 - irl_loss)))
        assert multiplier == pytest.approx(c, rel=1e-4)
    assert len(set(columns["multiplier"])) == 4  # c moved every iteration
    assert all(0 < s < 1 for s in columns["regret_grad_share"])
    last = learner.metrics
    for name in ("multiplier", "irl_loss", "regret", "regret_grad_share"):
        assert columns[name][-1] == pytest.approx(last[f"reward/{name}"], rel=1e-5)
    saved = json.loads((tmp_path / "run" / "run.json").read_text())
    assert saved["learner_curve"] == columns
    validate_run(saved)


def test_the_learner_curve_field_is_checked():
    from synthetic_runs import make_record
    from pagar_bench.records import InvalidRunError, validate_run

    record = make_record(task=TASK, algo="pagar-gail", seed=0, demos=1, frames=4096, protagonist_share=0.5)
    good = {"protagonist_frames": [1024, 2048], "multiplier": [0.1, None], "irl_loss": [1.2, 1.3]}
    validate_run({**record, "learner_curve": good})
    for bad in ({**good, "irl_loss": [1.2]}, {**good, "protagonist_frames": [2048, 1024]},
                {**good, "protagonist_frames": [1024, 10**9]}, {**good, "irl_loss": ["x", 1.0]}):
        with pytest.raises(InvalidRunError, match="learner_curve"):
            validate_run({**record, "learner_curve": bad})


def test_the_checkpoint_keeps_the_learner_curve():
    from pagar_bench.errors import CorruptFileError
    from pagar_bench.training import TrainCurve, _check_learner_curve

    class Learner:
        protagonist_frames = 64
        metrics = {"reward/irl_loss": 1.25, "reward/multiplier": float("inf"), "reward/alpha": 0.1}
        agents = [type("Agent", (), {"stats": type("Stats", (), {"drained": [1.0]})()})()]

    curve = TrainCurve(1)
    curve.add(Learner())
    state = curve.state()["learner_curve"]
    assert state == {"protagonist_frames": [64], "multiplier": [None], "irl_loss": [1.25]}
    _check_learner_curve(state, "state.json")
    resumed = TrainCurve(1, learner_columns=state)
    Learner.protagonist_frames = 128
    resumed.add(Learner())
    assert resumed.learner_columns["protagonist_frames"] == [64, 128]
    for bad in ({"protagonist_frames": [64], "irl_loss": []}, {"alpha": [0.1]}, {"irl_loss": ["x"]}, [1.0]):
        with pytest.raises(CorruptFileError, match="learner_curve"):
            _check_learner_curve(bad, "state.json")
