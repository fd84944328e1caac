"""The PAGAR authors' MiniGrid code as settings of our learners (``--protocol authors``): each
setting changes the quantity it names the way their code computes it (gradients, the
multiplier, the pair losses against their code's lines, the rewards, the order, PPO's pieces,
VAIL's discriminator), the preset maps each algorithm and task to them, the suite and the
record field that go with it, and the paper's plot."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import torch

from pagar_bench.algorithms import agent as agent_module
from pagar_bench.algorithms import pagar as pagar_module
from pagar_bench.algorithms.gail import GAIL, VAIL
from pagar_bench.algorithms.pagar import PAGAR, LOG_FLOOR, Outer, regret_estimate, window_terms
from pagar_bench.algorithms.ppo import PPOConfig, clip_gradients, compute_gae, make_actor_critic, ppo_update
from pagar_bench.algorithms.protocols import FACTORS, PROTOCOLS, authors, protocol_overrides, switched_to_ours
from pagar_bench.algorithms.rollout import Rollout, evaluate_policy, make_vec_env
from pagar_bench.errors import PagarBenchError
from pagar_bench.tasks import spec
from tiny import shrink_runs, tiny

TASK = "PAGAR/DoorKey-5x5-v0"
DOORKEY6, CROSSING, FOURROOMS = "PAGAR/DoorKey-6x6-v0", "PAGAR/SimpleCrossingS9N1-v0", "PAGAR/FourRooms-v0"


def _pagar(irl: str = "gail", **overrides) -> PAGAR:
    return PAGAR(TASK, demos=2, seed=0, irl=irl, **tiny("pagar-gail", minibatch_size=64, **overrides))


def _apart(learner: PAGAR) -> None:
    """Make the two policies differ, so that the ratios are not all 1."""
    with torch.no_grad():
        learner.antagonist.policy.action_net.bias.add_(torch.linspace(-2, 2, learner.antagonist.venv.action_space.n))


# ------------------------------------------------------------------------- gradient clipping

def _with_grads(*grads: list[float]) -> list[torch.nn.Parameter]:
    params = [torch.nn.Parameter(torch.zeros(len(g))) for g in grads]
    for p, g in zip(params, grads):
        p.grad = torch.tensor(g)
    return params


def test_nan_to_num_clips_nothing_and_replaces_nan_and_inf_as_the_authors_clip_grad_value():
    params = _with_grads([float("nan"), float("inf"), -float("inf"), 250.0], [-3.0])
    clip_gradients(params, "nan_to_num", 0.5)
    assert params[0].grad.tolist() == [0.0, 1.0, -1.0, 250.0] and params[1].grad.tolist() == [-3.0]
    params = _with_grads([3.0, 4.0])
    clip_gradients(params, "norm", 0.5)
    assert float(params[0].grad.norm()) == pytest.approx(0.5)


def _step_norms(grad_clip: str) -> list[float]:
    """The gradient norms ``ppo_update`` steps with (max_grad_norm 1e-3)."""
    config = PPOConfig(n_envs=2, n_steps=32, minibatch_size=64, epochs=1, max_grad_norm=1e-3, grad_clip=grad_clip)
    venv = make_vec_env(spec(TASK), 2, 0)
    model = make_actor_critic(venv, config, 0)
    from pagar_bench.algorithms.rollout import RolloutCollector

    rollout = RolloutCollector(venv, model.policy).collect(32)
    compute_gae(rollout, torch.randn(64), 0.99, 0.95)
    norms = []
    real_step = model.policy.optimizer.step

    def step(*a, **k):
        norms.append(float(torch.nn.utils.get_total_norm([p.grad for p in model.policy.parameters()
                                                          if p.grad is not None])))
        return real_step(*a, **k)

    model.policy.optimizer.step = step
    ppo_update(model.policy, [(rollout, True)], config, torch.Generator().manual_seed(0))
    return norms


def test_the_policys_gradient_is_clipped_to_max_grad_norm_unless_nan_to_num():
    assert _step_norms("norm")[0] == pytest.approx(1e-3, rel=1e-3)
    assert _step_norms("nan_to_num")[0] > 1e-2  # the unclipped gradient


def test_a_reward_step_with_a_nan_gradient_is_taken_repaired_under_nan_to_num_and_skipped_otherwise():
    learner = _pagar()
    param = torch.nn.Parameter(torch.tensor([1.0, 2.0]))
    optimizer = torch.optim.SGD([param], lr=1.0)
    # d/dp of p0 * nan = nan, of p1 * 3 = 3
    loss = lambda: param[0] * torch.tensor(float("nan")) + 3 * param[1]  # noqa: E731
    assert not learner.clipped_step(optimizer, loss(), "reward", "none", 0.5)
    assert param.tolist() == [1.0, 2.0] and learner.warnings["reward_nonfinite_loss"] == 1
    assert learner.clipped_step(optimizer, loss(), "reward", "nan_to_num", 0.5)
    assert param.tolist() == [1.0, -1.0]  # nan -> 0, 3 unclipped
    assert learner.warnings["reward_nonfinite_grad_replaced"] == 1
    learner.clipped_step(optimizer, 3 * param[1] + 4 * param[0], "reward", "norm", 0.5)
    assert param.tolist() == pytest.approx([1.0 - 0.4, -1.0 - 0.3])  # (4, 3) clipped to norm 0.5


def test_the_reward_steps_of_gail_take_the_norm_clip_they_are_given(monkeypatch):
    learner = GAIL(TASK, demos=2, seed=0, **tiny("gail", reward_grad_clip="norm", max_grad_norm=1e-3))
    seen = []
    real = torch.nn.utils.clip_grad_norm_

    def spy(params, max_norm, **kw):
        seen.append(max_norm)
        return real(params, max_norm, **kw)

    monkeypatch.setattr(torch.nn.utils, "clip_grad_norm_", spy)
    learner.learn(64)
    assert seen.count(1e-3) >= 2  # the policy's step and the discriminator's


# ------------------------------------------------------------------------------- multiplier

def _multipliers_used(monkeypatch, learner: PAGAR, irl_losses: list[float]) -> list[float]:
    """The c each of the reward steps of one update uses, each step reporting the next J_IRL."""
    used, losses = [], iter(irl_losses)

    def fake_reward_steps(irl, optimizer, expert, agent, config, generator, step, *, steps, extra_loss,
                          extra_batches, clamp_rewards=True, draw=None):
        stats = {"irl_loss": next(losses)}
        r_agent = torch.zeros(agent["obs"].shape[0], requires_grad=True)
        r_extra = [torch.zeros(b["obs"].shape[0], requires_grad=True) for b in extra_batches]
        extra_loss(r_agent, r_extra, stats)
        used.append(learner.multiplier)
        return stats

    monkeypatch.setattr(pagar_module, "reward_steps", fake_reward_steps)
    roll_p, roll_a = learner.protagonist.collect(), learner.antagonist.collect()
    learner._reward_update(roll_p, roll_a)
    return used


def test_before_step_moves_c_on_the_steps_own_j_irl_before_the_step_and_unbounded_it_leaves_the_bounds(monkeypatch):
    j = [1.5, 1.0, 0.2, 3.0]
    learner = _pagar(reward_steps=4, multiplier_bounds=False, multiplier_update="before_step", delta=0.5)
    assert learner.multiplier == pytest.approx(1e-3)  # c_0, not raised to c_min
    used = _multipliers_used(monkeypatch, learner, j)
    expected, c = [], 1e-3
    for loss in j:
        c *= math.exp(0.5 - loss)
        expected.append(c)
    assert used == pytest.approx(expected)  # step k uses c_k = c_{k-1} exp(delta - J_k)
    assert learner.multiplier == pytest.approx(expected[-1]) and expected[-1] < 1e-2  # under c_min
    # ours: each step uses the c before it, moved after it within [c_min, c_max]
    learner = _pagar(reward_steps=4, delta=0.5)
    used = _multipliers_used(monkeypatch, learner, j)
    c, expected = 1e-2, []
    for loss in j:
        expected.append(c)
        c = min(0.1, max(1e-2, c * math.exp(0.5 - loss)))
    assert used == pytest.approx(expected) and learner.multiplier == pytest.approx(c)


def test_an_unbounded_c_stays_a_float(monkeypatch):
    learner = _pagar(reward_steps=2, multiplier_bounds=False, delta=0.5)
    _multipliers_used(monkeypatch, learner, [-1e4, -1e4])
    assert math.isfinite(learner.multiplier) and learner.warnings["multiplier_at_float_limit"] == 2


# ------------------------------------------------------------------------------ pair losses

def authors_pair_loss(g_p, g_a, lp_pp, lp_ap, lp_aa, lp_pa, probs_pp, probs_ap, probs_pa, probs_aa, *, gamma, clip,
                      terms, outer, floor):
    """The authors' pgail.py lines 327-366 (pvail.py 364 for ``floor``), written out as they are,
    on D = sigmoid(-g) (g = log(1 - D) - log D). B_P: ``lp_pp`` = log pi_P (their log_prob),
    ``lp_ap`` = log pi_A (log_prob_); B_A: ``lp_aa`` = log pi_A, ``lp_pa`` = log pi_P; probs:
    the action distributions (their logits.exp()). ``outer``: D of shape (N, 1) as their model returns it."""
    d_p, d_a = torch.sigmoid(-g_p), torch.sigmoid(-g_a)
    if outer:
        d_p, d_a = d_p.unsqueeze(-1), d_a.unsqueeze(-1)
    big_c = 4 * gamma / (1 - gamma)
    pair_r1 = -((lp_ap.exp() / d_p - lp_ap.exp()).log())
    pair_ratio1 = torch.exp(lp_ap - lp_pp).detach()
    pair_loss1 = pair_r1 * pair_ratio1
    pair_loss1 = pair_loss1[torch.isfinite(pair_loss1)].mean()
    pair_tv1 = torch.square((probs_pp - probs_ap).abs().sum(dim=1).mean()).detach().item()
    pair_loss1 = pair_loss1 + pair_tv1 * big_c * torch.abs(pair_r1.flatten()).max()
    pair_loss1 = pair_loss1 - pair_r1[torch.isfinite(pair_r1)].mean()
    if floor:
        pair_r2 = torch.clamp(lp_pa.exp() / d_a - lp_pa.exp(), min=1e-6).log()
    else:
        pair_r2 = (lp_pa.exp() / d_a - lp_pa.exp()).log()
    pair_ratio2 = torch.exp(lp_pa - lp_aa).detach()
    pair_loss2 = pair_r2 * pair_ratio2
    pair_loss2 = pair_loss2[torch.isfinite(pair_loss2)].mean()
    pair_tv2 = torch.square((probs_aa - probs_pa).abs().sum(dim=1).mean()).detach().item()
    pair_loss2 = pair_loss2 - pair_tv2 * big_c * torch.abs(pair_r2.flatten()).max()
    pair_loss2 = pair_loss2 - pair_r2[torch.isfinite(pair_r2)].mean()
    pair_loss = pair_loss1 + pair_loss2
    if terms == "1+2":
        return pair_loss
    pair_ratio3 = torch.exp(pair_r2 - lp_aa.detach())
    pair_ids3 = (pair_ratio3 <= 1. + clip).float() * (pair_ratio3 >= 1. - clip).float()
    pair_loss3 = -(pair_r2 * pair_ratio3 * pair_ids3.detach())
    pair_loss3 = pair_loss3[torch.isfinite(pair_loss3)].sum() / pair_ids3[torch.isfinite(pair_loss3)].sum()
    pair_loss3 = pair_loss3 - pair_r1[torch.isfinite(pair_r1)].mean()
    pair_ratio4 = torch.exp(- pair_r1 - lp_pp.detach())
    pair_ids4 = (pair_ratio4 <= 1. + clip).float() * (pair_ratio4 >= 1. - clip).float()
    pair_loss4 = - (pair_r1 * pair_ratio4 * pair_ids4.detach())
    pair_loss4 = pair_loss4[torch.isfinite(pair_loss4)].sum() / pair_ids4[torch.isfinite(pair_loss4)].sum()
    pair_loss4 = pair_loss4 - pair_r2[torch.isfinite(pair_r2)].mean()
    return (pair_loss + (pair_loss3 if torch.isfinite(pair_loss3).all() else 0.)
            + (pair_loss4 if torch.isfinite(pair_loss4).all() else 0.))


AUTHORS_REGRET = dict(regret_reward="log-pi", regret_clamp=False, regret_slack_grad=True, alpha_per_batch=True,
                      ratio_clamp=False, adaptive=False, multiplier=0.5)


@pytest.mark.parametrize("terms, floor", [("1+2+3+4", False), ("1+2", True)])
@pytest.mark.parametrize("broadcast", ["outer", "per_sample"])
def test_the_pair_losses_are_the_authors_code_on_the_same_batch_value_and_gradient(monkeypatch, terms, floor,
                                                                                   broadcast):
    learner = _pagar(pair_terms=terms, regret_floor=floor, pair_broadcast=broadcast, **AUTHORS_REGRET)
    _apart(learner)
    roll_p, roll_a = learner.protagonist.collect(), learner.antagonist.collect()
    n = roll_p.flat("obs").shape[0]
    gen = torch.Generator().manual_seed(3)
    g_p0, g_a0 = 0.3 * torch.randn(n, generator=gen), 0.3 * torch.randn(n, generator=gen) - 2.0
    ours = {}

    def fake_reward_steps(irl, optimizer, expert, agent, config, generator, step, *, steps, extra_loss,
                          extra_batches, clamp_rewards=True, draw=None):
        assert not clamp_rewards
        g_a, g_p = g_a0.clone().requires_grad_(True), g_p0.clone().requires_grad_(True)
        loss, stats = extra_loss(g_a, [g_p], {"irl_loss": 1.0})
        loss.backward()
        ours.update(loss=loss.item(), grad_p=g_p.grad, grad_a=g_a.grad, stats=stats)
        return {"irl_loss": 1.0, **stats}

    monkeypatch.setattr(pagar_module, "reward_steps", fake_reward_steps)
    learner._reward_update(roll_p, roll_a)
    with torch.no_grad():
        _, lp_pp, _, probs_pp = evaluate_policy(learner.protagonist.policy, roll_p.flat("obs"), roll_p.flat("actions"))
        _, lp_ap, _, probs_ap = evaluate_policy(learner.antagonist.policy, roll_p.flat("obs"), roll_p.flat("actions"))
        _, lp_pa, _, probs_pa = evaluate_policy(learner.protagonist.policy, roll_a.flat("obs"), roll_a.flat("actions"))
        _, lp_aa, _, probs_aa = evaluate_policy(learner.antagonist.policy, roll_a.flat("obs"), roll_a.flat("actions"))
    g_p, g_a = g_p0.double().requires_grad_(True), g_a0.double().requires_grad_(True)
    theirs = 0.5 * authors_pair_loss(g_p, g_a, *(x.double() for x in (lp_pp, lp_ap, lp_aa, lp_pa, probs_pp, probs_ap,
                                                                        probs_pa, probs_aa)),
                                     gamma=0.99, clip=learner.config.clip, terms=terms, outer=broadcast == "outer",
                                     floor=floor)
    theirs.backward()
    assert ours["loss"] == pytest.approx(theirs.item(), rel=1e-4, abs=1e-4)
    assert torch.allclose(ours["grad_p"].double(), g_p.grad, rtol=1e-3, atol=1e-6)
    assert torch.allclose(ours["grad_a"].double(), g_a.grad, rtol=1e-3, atol=1e-6)
    if terms == "1+2+3+4":
        assert ours["stats"]["pair_window_antagonist"] + ours["stats"]["pair_window_protagonist"] > 0


def test_the_outer_product_pairs_the_mean_reward_with_the_mean_weight():
    # per the authors' shapes, l1 = (1 - mean w) mean g + slack + const: E[w g] becomes E[w] E[g]
    g = torch.tensor([0.5, -1.0, 2.0])
    w = torch.tensor([3.0, 1.0, 0.25])
    zero = torch.zeros(3)
    outer, _ = regret_estimate(g[:, None], zero[:, None], w[None, :], torch.ones(1, 3), torch.tensor(0.0), 0.99)
    per_sample, _ = regret_estimate(g, zero, w, torch.ones(3), torch.tensor(0.0), 0.99)
    assert outer.item() == pytest.approx(float(w.mean() * g.mean() - g.mean()))
    assert per_sample.item() == pytest.approx(float((w * g).mean() - g.mean()))


def _outer_inputs(seed: int, n: int = 40, m: int = 30):
    """g (n), l (m) and the weights (m) for r_ij = g_i + l_j: log-probs near the rewards so that
    about half the w_ij = exp(r_ij - own_j) fall inside a window of 0.2."""
    gen = torch.Generator().manual_seed(seed)
    g = 0.5 * torch.randn(n, generator=gen, dtype=torch.float64) - 1.0
    l = -torch.rand(m, generator=gen, dtype=torch.float64) * 2.0
    own = g.mean() + l + 0.1 * torch.randn(m, generator=gen, dtype=torch.float64)
    ratio = torch.rand(m, generator=gen, dtype=torch.float64) * 3.0
    return g, l, own, ratio


def _explicit(g: torch.Tensor, l: torch.Tensor, floor: float | None) -> torch.Tensor:
    r = g[:, None] + l[None, :]
    return r.clamp(min=floor) if floor is not None else r


# a floor at the median of r_ij = g_i + l_j: half the entries floored (their gradient is 0)
# Outer makes the matrix a block of rows at a time: one block, or blocks of 2 rows (60 entries)
BLOCKS = pytest.mark.parametrize("block", [1 << 16, 60])


@BLOCKS
@pytest.mark.parametrize("floor", [None, "median"])
@pytest.mark.parametrize("slack_grad", [False, True])
def test_outer_is_the_explicit_broadcast_in_regret_estimate_value_and_gradient(monkeypatch, floor, slack_grad, block):
    monkeypatch.setattr(pagar_module, "OUTER_BLOCK", block)
    g_p, l_p, _, ratio_ap = _outer_inputs(0)
    g_a, l_a, _, ratio_pa = _outer_inputs(1, n=25, m=35)
    floor_a = float(_explicit(g_a, l_a, None).median()) if floor else None
    alpha, alpha_a = torch.tensor(0.05, dtype=torch.float64), torch.tensor(0.08, dtype=torch.float64)
    grads, values = [], []
    for outer in (True, False):
        gp, ga = g_p.clone().requires_grad_(True), g_a.clone().requires_grad_(True)
        if outer:
            r_p, r_a = Outer(gp, l_p), Outer(ga, l_a, floor_a)
            w_ap, w_pa = ratio_ap, ratio_pa
        else:  # the authors' tensors: (N, M) rewards, (1, M) weights
            r_p, r_a = _explicit(gp, l_p, None), _explicit(ga, l_a, floor_a)
            w_ap, w_pa = ratio_ap[None, :], ratio_pa[None, :]
        regret, stats = regret_estimate(r_p, r_a, w_ap, w_pa, alpha, 0.99, slack_grad, alpha_a)
        regret.backward()
        values.append((regret.item(), stats["regret_lower"], stats["regret_upper"]))
        grads.append((gp.grad, ga.grad))
    assert values[0] == pytest.approx(values[1], rel=1e-12, abs=1e-12)
    assert torch.allclose(grads[0][0], grads[1][0], rtol=1e-10, atol=1e-14)
    assert torch.allclose(grads[0][1], grads[1][1], rtol=1e-10, atol=1e-14)
    if floor:  # the floor binds: some rows lose part of their gradient
        assert (_explicit(g_a, l_a, None) < floor_a).any() and (grads[0][1] != 0).all()
    if slack_grad:  # the slack C alpha^2 max|r| moves one reward of each batch
        assert grads[0][0].abs().max() > 0


@BLOCKS
@pytest.mark.parametrize("floor", [None, "median"])
def test_outer_is_the_explicit_broadcast_in_window_terms_value_and_gradient(monkeypatch, floor, block):
    monkeypatch.setattr(pagar_module, "OUTER_BLOCK", block)
    g_p, l_p, own_p, _ = _outer_inputs(2)
    g_a, l_a, own_a, _ = _outer_inputs(3, n=25, m=35)
    floor_a = float(_explicit(g_a, l_a, None).median()) if floor else None
    out = []
    for outer in (True, False):
        gp, ga = g_p.clone().requires_grad_(True), g_a.clone().requires_grad_(True)
        if outer:
            r_p, r_a, op, oa = Outer(gp, l_p), Outer(ga, l_a, floor_a), own_p, own_a
        else:
            r_p, r_a = _explicit(gp, l_p, None), _explicit(ga, l_a, floor_a)
            op, oa = own_p[None, :], own_a[None, :]
        l3, l4, stats = window_terms(r_p, r_a, op, oa, clip=0.2)
        (l3 + 2.0 * l4).backward()  # both terms, told apart
        out.append((l3.item(), l4.item(), stats, gp.grad, ga.grad))
    (l3_o, l4_o, stats_o, gp_o, ga_o), (l3_e, l4_e, stats_e, gp_e, ga_e) = out
    assert stats_o == stats_e and min(stats_o.values()) > 20  # the windows hold samples
    assert (l3_o, l4_o) == pytest.approx((l3_e, l4_e), rel=1e-12, abs=1e-12)
    assert torch.allclose(gp_o, gp_e, rtol=1e-10, atol=1e-14) and torch.allclose(ga_o, ga_e, rtol=1e-10, atol=1e-14)
    assert gp_o.abs().min() > 0


@pytest.mark.parametrize("block", [1 << 16, 3])  # one block, or a row a block (only the bad one's slow)
@pytest.mark.parametrize("bad", [-math.inf, 800.0])
@pytest.mark.parametrize("where", ["log-prob", "reward"])
def test_outer_leaves_non_finite_entries_out_of_the_window_terms_with_their_gradient(monkeypatch, bad, where, block):
    # -inf in a log-prob or a reward makes a column or row of r_ij = -inf, 800 one of w_ij =
    # exp(r - own) = inf: the broadcast leaves their products out of the values, but its gradient
    # is NaN (0 * inf through exp); Outer's values are the broadcast's and its gradient that of
    # the finite products alone
    monkeypatch.setattr(pagar_module, "OUTER_BLOCK", block)
    g = torch.tensor([0.5, -1.0, 2.0 if where == "log-prob" else bad], dtype=torch.float64)
    l = torch.tensor([0.0, -0.3, bad if where == "log-prob" else 0.2], dtype=torch.float64)
    own = torch.tensor([0.4, 0.1, 0.0], dtype=torch.float64)
    out = []
    for outer in (True, False):
        gg = g.clone().requires_grad_(True)
        r, logp = (Outer(gg, l), own) if outer else (_explicit(gg, l, None), own[None, :])
        l3, l4, _ = window_terms(r, r, logp, logp, clip=0.5)
        (l3 + 2.0 * l4).backward()  # with r_P = r_A: the window's mean minus the finite entries' mean
        out.append((l3.item(), l4.item(), gg.grad))
    gg = g.clone().requires_grad_(True)
    r, own_ij = _explicit(gg, l, None), own[None, :].expand(3, 3)
    with torch.no_grad():
        w = torch.exp(r - own_ij)
        counted = (w <= 1.5) & (w >= 0.5) & torch.isfinite(r * w)
    inside = r[counted]  # the finite products alone, indexed before exp
    (inside * torch.exp(inside - own_ij[counted])).sum().div(counted.sum()).sub(r[torch.isfinite(r)].mean()).backward()
    (outer, broadcast) = out
    assert outer[:2] == pytest.approx(broadcast[:2]) and torch.isnan(broadcast[2]).any()
    assert torch.allclose(outer[2], gg.grad) and torch.isfinite(outer[2]).all()


def test_outer_keeps_the_n_by_n_products_out_of_the_graph():
    g = torch.randn(64, requires_grad=True)
    regret, _ = regret_estimate(Outer(g, torch.randn(64)), Outer(g * 1.0, torch.randn(64), LOG_FLOOR),
                                torch.rand(64), torch.rand(64), torch.tensor(0.1), 0.99, slack_grad=True)
    seen, stack = set(), [regret.grad_fn]
    while stack:  # every tensor the graph saved has at most 64 entries
        fn = stack.pop()
        if fn is None or fn in seen:
            continue
        seen.add(fn)
        saved = [getattr(fn, name) for name in dir(fn) if name.startswith("_saved_")]
        saved += list(getattr(fn, "saved_tensors", ()))  # a custom Function's
        assert all(t.numel() <= 64 for t in saved if isinstance(t, torch.Tensor)), fn
        stack.extend(f for f, _ in fn.next_functions)


def test_window_terms_drop_the_samples_outside_the_window_and_keep_the_weights_gradient():
    r_p = torch.tensor([0.0, math.log(1.1), 5.0], requires_grad=True)  # w4 = exp(r) / pi_P with pi_P = 1
    r_a = torch.tensor([math.log(0.5), 0.0], requires_grad=True)      # w3 = exp(r) / pi_A with pi_A = 1
    l3, l4, stats = window_terms(r_p, r_a, torch.zeros(3), torch.zeros(2), clip=0.2)
    assert stats == {"pair_window_antagonist": 1, "pair_window_protagonist": 2}
    assert l3.item() == pytest.approx(-(0.0 * 1.0) / 1 + r_p.mean().item())
    assert l4.item() == pytest.approx((0.0 + math.log(1.1) * 1.1) / 2 - r_a.mean().item())
    (l3 + l4).backward()
    # d/dr (r e^r) = (1 + r) e^r inside the window, over the count; the trailing means' 1/n
    assert r_p.grad.tolist() == pytest.approx([1 / 2 + 1 / 3, (1 + math.log(1.1)) * 1.1 / 2 + 1 / 3, 1 / 3])
    assert r_a.grad.tolist() == pytest.approx([-1 / 2, -1.0 - 1 / 2])


def test_a_window_term_with_no_sample_in_its_window_is_left_out_and_counted(monkeypatch):
    learner = _pagar(pair_terms="1+2+3+4", clip=1e-9, **AUTHORS_REGRET)
    _apart(learner)
    learner._reward_update(learner.protagonist.collect(), learner.antagonist.collect())
    assert learner.warnings.get("pair_loss3_left_out") == 1 and learner.warnings.get("pair_loss4_left_out") == 1


def test_regret_policies_collection_reads_the_policies_before_the_ppo_updates(monkeypatch):
    learner = _pagar(reward_first=False, regret_policies="collection")
    seen = {}
    real = learner._reward_update

    def spy(roll_p, roll_a, inputs=None):
        seen["inputs"] = inputs
        return real(roll_p, roll_a, inputs)

    monkeypatch.setattr(learner, "_reward_update", spy)
    learner._iteration()
    assert seen["inputs"] is not None  # computed before the PPO updates, passed through
    learner = _pagar(reward_first=False)
    monkeypatch.setattr(learner, "_reward_update", spy)
    learner._iteration()
    assert seen["inputs"] is None  # ours: read off the policies when the reward steps


# ------------------------------------------------------------------------------ the rewards

def _policy_rewards(monkeypatch, learner, g: float):
    """The rewards each agent's GAE gets in one iteration, with every discriminator reward ``g``."""
    seen = []
    real_gae = agent_module.compute_gae
    monkeypatch.setattr(learner.irl, "policy_rewards",
                        lambda batch, clamp=True: torch.full((batch["obs"].shape[0],), g) if not clamp
                        else torch.full((batch["obs"].shape[0],), g).clamp(-10, 10))

    def spy(rollout, rewards, gamma, lam, *more):
        seen.append((rewards.clone(), rollout.flat("log_probs").clone()))
        real_gae(rollout, rewards, gamma, lam, *more)

    monkeypatch.setattr(agent_module, "compute_gae", spy)
    learner._iteration()
    return seen


@pytest.mark.parametrize("mode", ["corrected", "log-pi-A"])
def test_the_protagonists_reward_is_floored_at_log_1e6_before_log_pi_p_and_nothing_is_clamped(monkeypatch, mode):
    learner = _pagar(policy_reward=mode, protagonist_reward_floor=True, reward_clamp=False, normalize_reward=False,
                     reward_first=False)
    (r_p, logp_p), (r_a, logp_a) = _policy_rewards(monkeypatch, learner, -40.0)
    floored = torch.full_like(r_p, LOG_FLOOR)  # -40 + log pi_A is under log 1e-6
    assert torch.allclose(r_p, floored - logp_p if mode == "corrected" else floored)
    assert torch.allclose(r_a, torch.full_like(r_a, -40.0) + (logp_a if mode == "log-pi-A" else 0.0))
    # ours: clamped to +-10, no floor
    learner = _pagar(policy_reward=mode, normalize_reward=False)
    (r_p, _), (r_a, _) = _policy_rewards(monkeypatch, learner, -40.0)
    assert float(r_p.min()) >= -10.0 and float(r_a.min()) == -10.0


def test_gails_log_pi_reward_adds_the_behaviour_policys_log_prob_unclamped(monkeypatch):
    learner = GAIL(TASK, demos=2, seed=0, **tiny("gail", log_pi_reward=True, reward_clamp=False,
                                                 normalize_reward=False))
    ((rewards, logp),) = _policy_rewards(monkeypatch, learner, 15.0)
    assert torch.allclose(rewards, 15.0 + logp)


def test_pagar_refuses_gails_log_pi_reward():
    with pytest.raises(PagarBenchError, match="policy_reward"):
        _pagar(log_pi_reward=True)


# ----------------------------------------------------------------------- PPO and the rest

def _hand_rollout(terminated: list[bool], truncated: list[bool]) -> Rollout:
    n = len(terminated)
    z = torch.zeros(n, 1)
    return Rollout(obs=z, actions=z, log_probs=z, values=torch.zeros(n, 1), next_obs=z,
                   next_values=torch.full((n, 1), 10.0), terminated=torch.tensor(terminated)[:, None],
                   truncated=torch.tensor(truncated)[:, None], env_rewards=z)


def test_bootstrap_timeouts_false_ends_a_return_at_a_time_out_as_at_a_termination():
    for bootstrap, expected in ((True, 1.0 + 0.5 * 10.0), (False, 1.0)):
        rollout = _hand_rollout([False], [True])
        compute_gae(rollout, torch.ones(1), 0.5, 0.9, bootstrap_timeouts=bootstrap)
        assert rollout.returns.item() == pytest.approx(expected)


def test_clip_value_loss_takes_the_larger_of_the_plain_and_the_clipped_error(monkeypatch):
    import pagar_bench.algorithms.ppo as ppo_module

    config = PPOConfig(n_envs=1, n_steps=2, minibatch_size=2, epochs=1, clip_value_loss=0.2, vf_coef=1.0,
                       ent_coef=0.0)
    values = torch.tensor([0.5, 0.0], requires_grad=True)
    monkeypatch.setattr(ppo_module, "evaluate_policy",
                        lambda policy, obs, act: (values, torch.zeros(2), torch.zeros(2), None))

    class Policy(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.w = torch.nn.Parameter(torch.zeros(1))
            self.optimizer = torch.optim.SGD([self.w], lr=0.0)

    rollout = _hand_rollout([False, False], [False, False])
    rollout.values = torch.tensor([[0.0], [0.0]])
    rollout.advantages, rollout.returns = torch.zeros(2, 1), torch.ones(2, 1)
    stats = ppo_update(Policy(), [(rollout, True)], config)
    # v 0.5 (old 0) clipped to 0.2: max(0.25, 0.64); v 0: max(1, 1)
    assert stats["value_loss"] == pytest.approx((0.64 + 1.0) / 2)
    stats = ppo_update(Policy(), [(rollout, True)], dataclasses.replace(config, clip_value_loss=0.0))
    assert stats["value_loss"] == pytest.approx((0.25 + 1.0) / 2)


def test_adam_eps_and_torch_ac_init_reach_the_policy_and_the_discriminator():
    learner = GAIL(TASK, demos=2, seed=0, **tiny("gail", adam_eps=1e-8, init="torch-ac"))
    assert learner.agent.policy.optimizer.param_groups[0]["eps"] == 1e-8
    for module in (learner.agent.policy, learner.reward):
        linears = [m for m in module.modules() if isinstance(m, torch.nn.Linear)]
        assert linears and all(torch.allclose(m.weight.norm(dim=1), torch.ones(m.out_features)) for m in linears)
        assert all(float(m.bias.detach().abs().max()) == 0.0 for m in linears)
    assert GAIL(TASK, demos=2, seed=0, **tiny("gail")).agent.policy.optimizer.param_groups[0]["eps"] == 1e-5


def test_the_discriminator_takes_the_action_index_and_every_expert_frame(monkeypatch):
    learner = GAIL(TASK, demos=2, seed=0, **tiny("gail", disc_action_encoding="index", expert_batch="all"))
    reward = learner.reward
    assert reward.encode_actions(torch.tensor([0, 3, 6])).tolist() == [[0.0], [3.0], [6.0]]
    assert reward.trunk[0].in_features == reward.feature_dim + 1
    assert reward.config()["architecture"]["action_encoding"] == "index"
    sizes = []
    real = learner.irl.loss
    monkeypatch.setattr(learner.irl, "loss", lambda e, a: sizes.append(e["obs"].shape[0]) or real(e, a))
    learner.learn(64)
    assert sizes == [learner.expert.size]
    # ours: one-hot, and the card as it was
    default = GAIL(TASK, demos=2, seed=0, **tiny("gail")).reward
    assert "action_encoding" not in default.config()["architecture"]


def test_the_authors_vail_discriminator_is_softmax_over_actions_on_a_sampled_code():
    learner = VAIL(TASK, demos=2, seed=0, **tiny("vail", bottleneck=4, vail_head="categorical",
                                                 vail_reward_z="sample"))
    reward = learner.reward
    z, actions = torch.randn(5, 4), torch.tensor([0, 1, 2, 3, 4])
    probs = torch.softmax(reward.head(z), -1).gather(1, actions[:, None]).squeeze(1)
    assert torch.allclose(torch.sigmoid(reward.discriminate(z, actions)), probs, atol=1e-6)
    roll = learner.agent.collect()
    batch = roll.transitions()
    first, second = learner.irl.policy_rewards(batch), learner.irl.policy_rewards(batch)
    assert not torch.equal(first, second)  # a fresh code each time
    assert torch.equal(reward(batch["obs"], batch["actions"]), reward(batch["obs"], batch["actions"]))  # the card's: the mean
    loaded_arch = reward.config()["architecture"]
    assert loaded_arch["vail_head"] == "categorical" and loaded_arch["bottleneck"] == 4


def test_vails_beta_is_reset_each_iteration_and_moves_before_each_step():
    learner = VAIL(TASK, demos=2, seed=0, **tiny("vail", reward_steps=2, beta_reset=True, beta_update="before_step",
                                                 beta_lr=1.0, info_constraint=0.0))
    learner.irl.beta = 5.0
    roll = learner.agent.collect()
    betas = []
    real = learner.irl.loss_and_rewards

    def spy(*a, **k):
        out = real(*a, **k)
        betas.append((learner.irl.beta, out[1]["kl"]))
        return out

    learner.irl.loss_and_rewards = spy
    learner.irl.loss = lambda e, a: spy(e, a, need_rewards=False)[:2]
    learner._reward_update(roll)
    (b1, kl1), (b2, kl2) = betas
    assert b1 == pytest.approx(kl1) and b2 == pytest.approx(kl1 + kl2)  # from 0, before each step


def test_the_off_policy_term_can_take_b_ps_minibatch_positions(monkeypatch):
    perms = []
    real = torch.randperm
    monkeypatch.setattr(torch, "randperm", lambda *a, **k: perms.append(a[0]) or real(*a, **k))
    learner = _pagar()
    rollouts = [(learner.protagonist.collect(), True), (learner.antagonist.collect(), False)]
    for rollout, _ in rollouts:
        compute_gae(rollout, torch.zeros(rollout.n_steps * rollout.n_envs), 0.99, 0.95)
    perms.clear()
    learner.protagonist.update(rollouts, learner.generator, same_indices=True)
    assert len(perms) == 1  # one permutation for both rollouts, each epoch
    perms.clear()
    learner.protagonist.update(rollouts, learner.generator)
    assert len(perms) == 2


def test_antagonist_stream_same_gives_both_policies_the_same_episodes():
    same, own = _pagar(antagonist_stream="same"), _pagar()
    assert np.array_equal(same.protagonist.collector.obs, same.antagonist.collector.obs)
    assert not np.array_equal(own.protagonist.collector.obs, own.antagonist.collector.obs)


# ---------------------------------------------------------------------------- the preset

def test_the_authors_preset_per_algorithm_and_task():
    assert PROTOCOLS["ours"]("pagar-gail", DOORKEY6) == {}
    for task in (DOORKEY6, CROSSING, FOURROOMS):
        p = authors("pagar-gail", task)
        assert p["delta"] == 0.5 and p["pair_terms"] == "1+2+3+4" and p["grad_clip"] == "nan_to_num"
        assert p["reward_grad_clip"] == "nan_to_num" and p["multiplier_bounds"] is False
        assert p["pair_broadcast"] == "outer" and p["normalize_reward"] is False and p["reward_first"] is False
        assert p["policy_reward"] == ("log-pi-A" if task == DOORKEY6 else "corrected")
        g = authors("gail", task)
        assert "grad_clip" not in g and g["reward_grad_clip"] == "norm" and g["log_pi_reward"] == (task == DOORKEY6)
        assert "delta" not in g and "vail_head" not in g
    v = {t: authors("pagar-vail", t) for t in (DOORKEY6, CROSSING, FOURROOMS)}
    assert v[DOORKEY6]["adaptive"] is False and "delta" not in v[DOORKEY6]
    assert v[CROSSING]["delta"] == 1.0 and v[FOURROOMS]["delta"] == 0.8
    assert all(x["pair_terms"] == "1+2" and x["regret_floor"] and x["vail_head"] == "categorical"
               and x["bottleneck"] == 4 for x in v.values())
    assert authors("vail", CROSSING)["beta_reset"] is True and authors("vail", CROSSING)["log_pi_reward"] is False
    for bad, message in ((("iq-learn", DOORKEY6), "has gail"), (("gail", "PAGAR/Hopper-v0"), "MiniGrid")):
        with pytest.raises(PagarBenchError, match=message):
            authors(*bad)
    with pytest.raises(PagarBenchError, match="unknown protocol"):
        protocol_overrides("theirs", "gail", DOORKEY6)


def test_every_setting_of_the_preset_is_a_valid_value_and_a_changed_one():
    from pagar_bench.algorithms import learner_class
    from pagar_bench.validation import check_config_values

    for algo in ("gail", "vail", "pagar-gail", "pagar-vail"):
        for task in (DOORKEY6, CROSSING):
            config = learner_class(algo).default_config(spec(task))
            overrides = authors(algo, task)
            check_config_values(type(config), overrides, algo)
            same = {k for k, v in overrides.items() if getattr(config, k) == v}
            # said for every task, ours already on some: the --entropy flag's readings, PAGAR-VAIL's terms
            assert same <= {"log_pi_reward", "policy_reward", "pair_terms"}, (algo, task, same)


def test_each_factor_switches_its_settings_back_to_ours_only():
    for factor in FACTORS:
        switched = switched_to_ours("pagar-gail", DOORKEY6, factor)
        assert switched and set(switched) <= set(FACTORS[factor])
    assert switched_to_ours("gail", DOORKEY6, "delta") == {}
    assert switched_to_ours("pagar-gail", DOORKEY6, "reward order") == {"reward_first": True}


def test_set_wins_over_the_protocol_and_the_record_names_the_protocol(tmp_path):
    from pagar_bench.cli import main

    out = tmp_path / "run"
    argv = ["train", "--algo", "pagar-gail", "--task", TASK, "--demos", "1", "--frames", "256", "--protocol",
            "authors", "--train-curve", "--eval-every", "256", "--eval-episodes", "1", "--final-eval-episodes", "1",
            "--out", str(out), "--no-progress", "--set", "delta=0.7"]
    for key, value in tiny("pagar-gail").items():
        argv += ["--set", f"{key}={value}"]
    assert main(argv) == 0
    record = json.loads((out / "run.json").read_text())
    assert record["run"]["protocol"] == "authors" and record["run"]["train_curve"] is True
    assert record["learner_config"]["delta"] == 0.7 and record["learner_config"]["pair_broadcast"] == "outer"
    assert "--protocol authors" in record["reproduce"]["command"]
    assert [p[0] for p in record["train_curve"]] == [64, 128]  # one point an iteration, protagonist frames
    from pagar_bench.protocol import learner_diff
    from pagar_bench.training import RunConfig

    run = RunConfig(**record["run"])
    assert learner_diff(record, run) == {}  # the recipe: protocol, then --set
    assert set(learner_diff(record, dataclasses.replace(run, protocol="ours"))) >= {"learner.pair_broadcast"}


def test_a_default_run_records_neither_protocol_nor_train_curve():
    from pagar_bench.training import RunConfig

    recorded = RunConfig(algo="gail", task=TASK).recorded()
    assert "protocol" not in recorded and "train_curve" not in recorded
    assert RunConfig(algo="gail", task=TASK, protocol="authors").recorded()["protocol"] == "authors"


def test_sweep_protocol_reaches_every_cell_and_the_suite_has_its_own():
    from pagar_bench.protocol import SweepConfig, grid

    cells = grid(SweepConfig(results="", suite="minigrid-authors", seeds=[0], demos=[1]))
    assert {c.run.protocol for c in cells} == {"authors"} and all(c.run.train_curve for c in cells)
    assert {c.run.frames for c in cells} == {598_016, 2_048_000}
    cells = grid(SweepConfig(results="", suite="doorkey6", seeds=[0], demos=[1], protocol="authors"))
    assert {c.run.protocol for c in cells} == {"authors"}
    with pytest.raises(PagarBenchError, match="has gail"):
        grid(SweepConfig(results="", tasks=[DOORKEY6], algos=["f-irl"], protocol="authors"))


# ------------------------------------------------------------------------ the suite's board

def _authors_record(algo: str, task: str, seed: int = 0, protocol: str = "authors", curve: int = 0) -> dict:
    from synthetic_runs import make_record
    from pagar_bench.tasks.suites import SUITES

    frames = SUITES["minigrid-authors"].tasks[task]
    share = 0.5 if algo.startswith("pagar") else 1.0
    record = make_record(task=task, algo=algo, seed=seed, demos=1, frames=frames, protagonist_share=share)
    record["run"]["protocol"] = protocol
    if curve:
        step = 2048
        record["train_curve"] = [[step * (i + 1), float(i % 7) / 10] for i in range(curve)]
        record["protagonist_frames"] = max(record["protagonist_frames"], step * curve)
        record["curve"][-1]["protagonist_frames"] = record["protagonist_frames"]
    return record


def test_runs_of_the_authors_protocol_publish_on_their_own_board_only():
    from pagar_bench.protocol import record_placement
    from pagar_bench.records import validate_run

    record = validate_run(_authors_record("pagar-gail", DOORKEY6))
    assert record_placement(record)[0] == "minigrid-authors"
    ours = _authors_record("pagar-gail", DOORKEY6, protocol="ours")
    board, why = record_placement(ours)
    assert board == "custom" and "protocol='ours'" in why
    from synthetic_runs import make_record

    theirs_on_minigrid = make_record(task=DOORKEY6, algo="gail", demos=1, frames=600_000)
    assert record_placement(theirs_on_minigrid)[0] == "minigrid"
    theirs_on_minigrid["run"]["protocol"] = "authors"
    assert record_placement(theirs_on_minigrid)[0] == "custom"


def test_the_train_curve_field_is_checked():
    from pagar_bench.records import InvalidRunError, validate_run

    record = _authors_record("gail", DOORKEY6, curve=3)
    validate_run(record)
    for bad in ([[4096, 0.1], [2048, 0.2]], [[2048, "x"]], [[2048]], [[10**12, 0.0]]):
        with pytest.raises(InvalidRunError, match="train_curve"):
            validate_run({**record, "train_curve": bad})


def test_train_curve_pads_with_the_latest_episodes_to_one_per_env():
    from pagar_bench.training import TrainCurve

    class Stats:
        drained: list

    class Learner:
        protagonist_frames = 0
        agents = [type("Agent", (), {"stats": Stats()})()]

    learner, curve = Learner(), TrainCurve(4)
    for frames, returns in ((8, [1.0]), (16, [0.5, 0.5, 0.5, 0.5, 1.0]), (24, [])):
        learner.protagonist_frames = frames
        learner.agents[0].stats.drained = returns
        curve.add(learner)
    # 1 episode: with the three zeros; 5 >= 4: their own mean; none: the latest 4
    assert curve.points == [[8, 0.25], [16, 0.6], [24, pytest.approx(0.625)]]


def test_paper_curves_are_rolling_mean_and_std_over_30_updates_cut_at_the_papers_update_count():
    import pandas as pd
    from pagar_bench.leaderboard import paper_curves

    records = [_authors_record("gail", DOORKEY6, seed=s, curve=200) for s in (0, 1, 2)]
    curves = paper_curves("minigrid-authors", records)
    d = curves[DOORKEY6]["gail"]
    assert d["seed"] == 1 and d["frames"][-1] == 146 * 2048 and len(d["frames"]) == 146
    series = pd.Series([p[1] for p in records[1]["train_curve"][:146]])
    assert d["mean"] == pytest.approx(series.rolling(30, min_periods=1).mean().tolist(), abs=1e-6)
    std = series.rolling(30, min_periods=1).std().tolist()
    assert d["std"][0] is None and d["std"][1:] == pytest.approx(std[1:], abs=1e-6)
    assert paper_curves("minigrid", records) == {}


def test_the_paper_plot_renders_with_the_board_and_the_same_bytes_twice(tmp_path):
    from pagar_bench.leaderboard import analyse
    from pagar_bench.plots import board_plots, draw_plots

    records = [_authors_record(a, t, seed=s, curve=40) for a in ("gail", "pagar-gail") for t in (DOORKEY6, CROSSING)
               for s in (0, 1)]
    (board,) = analyse(records, reps=50)
    assert board["suite"] == "minigrid-authors" and set(board["paper_curves"]) == {DOORKEY6, CROSSING}
    rels = [rel for rel, _ in board_plots(board)]
    assert "plots/minigrid-authors-1demos-paper.png" in rels
    draw_plots(board, tmp_path / "a")
    draw_plots(board, tmp_path / "b")
    first = (tmp_path / "a" / "plots" / "minigrid-authors-1demos-paper.png").read_bytes()
    assert first[:8] == b"\x89PNG\r\n\x1a\n"
    assert first == (tmp_path / "b" / "plots" / "minigrid-authors-1demos-paper.png").read_bytes()
    # a board of runs without train curves has no such plot, nor the field
    (plain,) = analyse([{k: v for k, v in r.items() if k != "train_curve"} for r in records], reps=50)
    assert "paper_curves" not in plain and not any(rel.endswith("-paper.png") for rel, _ in board_plots(plain))


# ------------------------------------------------------------------------------ the runner

@pytest.mark.slow
def test_the_factor_runner_runs_each_variant_once_and_tabulates_what_landed(tmp_path, monkeypatch, capsys):
    from script_modules import load_script
    from pagar_bench.algorithms import protocols

    module = load_script("benchmarks/authors_factors.py")
    monkeypatch.setattr(module, "RESULTS", tmp_path)
    monkeypatch.setattr(protocols, "FACTORS", {"delta": FACTORS["delta"], "normalisation": FACTORS["normalisation"]})
    shrink_runs(module, monkeypatch)
    argv = ["--seeds", "100", "--demos", "1", "--frames", "128", "--reps", "50"]
    assert module.main(argv) == 0
    runs = sorted(p.parent.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("run.json"))
    # GAIL has no delta: its run for that row is the authors' one
    assert runs == ["1demos/authors/gail__seed100", "1demos/authors/pagar-gail__seed100",
                    "1demos/ours-delta/pagar-gail__seed100", "1demos/ours-normalisation/gail__seed100",
                    "1demos/ours-normalisation/pagar-gail__seed100"]
    record = json.loads((tmp_path / "1demos/ours-delta/pagar-gail__seed100/run.json").read_text())
    assert record["run"]["protocol"] == "authors" and record["run"]["overrides"]["delta"] == 1.2
    table = json.loads((tmp_path / "table.json").read_text())
    assert [(r["demos"], r["variant"]) for r in table["rows"]] == [(1, "authors"), (1, "delta"), (1, "normalisation")]
    assert all(len(r["matched_area"]) == 3 and r["runs"] == {"pagar-gail": 1, "gail": 1} for r in table["rows"])
    assert "P(PAGAR-GAIL > GAIL)" in capsys.readouterr().out
    import pagar_bench.training

    monkeypatch.setattr(pagar_bench.training, "learner_class",
                        lambda algo: (_ for _ in ()).throw(AssertionError("a finished run was trained again")))
    assert module.main(argv + ["--table-only"]) == 0
    assert json.loads((tmp_path / "table.json").read_text()) == table
