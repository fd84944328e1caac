"""SAC (pagar_bench/algorithms/sac.py): the hand-written gradients against autograd, one update
against a plain computation of the docstring's equations, the temperature, persistence, learned
rewards, bad settings. Tiny budgets: small networks and a few hundred frames of Hopper."""

from __future__ import annotations

import copy
import math
import shutil

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from pagar_bench.algorithms.learner import adam, adam_step
from pagar_bench.algorithms.persistence import load_optimizer_state, optimizer_state
from pagar_bench.algorithms.replay import OnlineReplay
from pagar_bench.algorithms.sac import (SACAgent, SACConfig, TwinCritic, compute_dtype, sac_losses, trunk_backward,
                                        trunk_forward)
from pagar_bench.errors import PagarBenchError
from pagar_bench.reward import LOG_STD_BOUNDS
from pagar_bench.tasks import spec

HOPPER = "PAGAR/Hopper-v0"


def tiny(**more) -> SACConfig:
    """Small networks, updates after 64 random frames."""
    return SACConfig(**{"hidden": (32, 24), "batch_size": 16, "learning_starts": 64, "buffer_size": 2048,
                        "precision": "float32", **more})


def filled(config: SACConfig | None = None, frames: int = 96, seed: int = 0) -> SACAgent:
    """An agent that has stepped ``frames`` frames (and updated after ``learning_starts``)."""
    agent = SACAgent(spec(HOPPER), config or tiny(), seed)
    while agent.frames < frames:
        agent.round()
    return agent


def params_of(agent: SACAgent) -> list[torch.Tensor]:
    return [p.detach().clone() for p in agent._params]


# ---------------------------------------------------------------------------------------
# the twin critic and the hand-written backward pass


def test_twin_critic_equals_separate_critics():
    torch.manual_seed(0)
    sizes = [7, 16, 12]
    nets = [torch.nn.Sequential(torch.nn.Linear(7, 16), torch.nn.ReLU(), torch.nn.Linear(16, 12), torch.nn.ReLU(),
                                torch.nn.Linear(12, 1)) for _ in range(2)]
    critic = TwinCritic(sizes[0], sizes[1:])
    critic.load_critics(nets)
    obs, act = torch.randn(9, 5), torch.randn(9, 2)
    q = critic(obs, act)
    assert q.shape == (2, 9)
    for j, net in enumerate(nets):
        torch.testing.assert_close(q[j], net(torch.cat([obs, act], -1)).squeeze(-1), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("stacked", [False, True])
def test_trunk_backward_equals_autograd(stacked):
    torch.manual_seed(1)
    rows, sizes, n = 10, [6, 16, 8], 2
    shape = (lambda o, i: (n, o, i)) if stacked else (lambda o, i: (o, i))
    params = [(torch.randn(*shape(o, i), requires_grad=True), torch.randn(*((n, 1, o) if stacked else (o,)),
                                                                          requires_grad=True))
              for i, o in zip(sizes[:-1], sizes[1:])]
    x = torch.randn(rows, sizes[0], requires_grad=True)
    g_out = torch.randn(*((n,) if stacked else ()), rows, sizes[-1])
    with torch.no_grad():
        inputs, out = trunk_forward(x, [(w.detach(), b.detach()) for w, b in params])
        grads, g0 = trunk_backward(g_out, inputs, out, [(w.detach(), b.detach()) for w, b in params], rows=6)
    # autograd: weight gradients from the first 6 rows, the input gradient of every row
    _, ref_out = trunk_forward(x, params)
    torch.testing.assert_close(out, ref_out.detach(), rtol=0, atol=0)
    (ref_out[..., :6, :] * g_out[..., :6, :]).sum().backward(retain_graph=True)
    for (dw, db), (w, b) in zip(grads, params):
        torch.testing.assert_close(dw, w.grad, rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(db, b.grad, rtol=1e-5, atol=1e-6)
    # dL/d(first pre-activation), every row: its product with W_0 is dL/dx
    x.grad = None
    (ref_out * g_out).sum().backward()
    w0 = params[0][0].detach()
    dx = torch.bmm(g0, w0).sum(0) if stacked else g0 @ w0
    torch.testing.assert_close(dx, x.grad, rtol=1e-5, atol=1e-6)


def test_gradients_equal_autograd():
    """:meth:`SACAgent.gradients` (by hand) against autograd of :func:`sac_losses`, float32."""
    agent = filled()
    batch = agent.sample()
    noise = torch.randn((2 * agent.config.batch_size, agent.action_dim))
    losses, grads = agent.gradients(batch, None, noise)
    ref = sac_losses(agent, batch, None, noise)
    for key in ("critic_loss", "actor_loss", "alpha_loss"):
        torch.testing.assert_close(losses[key], ref[key].detach(), rtol=1e-5, atol=1e-6)
    auto = torch.autograd.grad(ref["critic_loss"] + ref["actor_loss"] + ref["alpha_loss"], agent._params,
                               allow_unused=True)
    assert len(grads) == len(agent._params)
    for g, a, p in zip(grads, auto, agent._params):
        a = torch.zeros_like(p) if a is None else a
        assert g.shape == p.shape and g.dtype == torch.float32
        torch.testing.assert_close(g, a, rtol=1e-4, atol=1e-6)


# ---------------------------------------------------------------------------------------
# one update against the equations, written out plainly


class Reference:
    """The module docstring's equations with plain torch ops on copies of an agent's weights:
    one autograd backward of L_Q + L_pi + L_alpha (L_pi through detached critic weights), one
    step of torch's own (unfused) Adam over all of them (three Adams of the same learning rate
    are the same, Adam being elementwise), then theta' <- (1 - tau) theta' + tau theta."""

    def __init__(self, agent: SACAgent):
        self.config, self.action_dim = agent.config, agent.action_dim
        self.params = [p.detach().clone().requires_grad_(True) for p in agent._params]
        self.target = [(w.detach().clone(), b.detach().clone()) for w, b in agent._target]
        self.n_trunk, self.n_critic = len(agent._trunk), len(agent._critic)
        self.opt = torch.optim.Adam(self.params, lr=agent.config.lr)

    def policy(self, s, eps):
        p, h = self.params, s
        for i in range(self.n_trunk):
            h = F.relu(F.linear(h, p[2 * i], p[2 * i + 1]))
        w_mu, b_mu, w_ls, b_ls = p[2 * self.n_trunk:2 * self.n_trunk + 4]
        mu, log_std = F.linear(h, w_mu, b_mu), F.linear(h, w_ls, b_ls).clamp(*LOG_STD_BOUNDS)
        u = mu + log_std.exp() * eps
        a = torch.tanh(u)
        logp = torch.distributions.Normal(mu, log_std.exp()).log_prob(u).sum(-1) - torch.log(1 - a ** 2 + 1e-6).sum(-1)
        return a, logp

    def critic(self):
        k = 2 * self.n_trunk + 4
        return [(self.params[k + 2 * i], self.params[k + 2 * i + 1]) for i in range(self.n_critic)]

    @staticmethod
    def q(layers, s, a, j):
        h = torch.cat([s, a], -1)
        for i, (w, b) in enumerate(layers):
            h = F.linear(h, w[j], b[j, 0])
            if i < len(layers) - 1:
                h = F.relu(h)
        return h.squeeze(-1)

    def update(self, batch, noise):
        c, m, q = self.config, batch["obs"].shape[0], self.q
        log_alpha = self.params[-1]
        alpha = log_alpha.detach().exp()
        s, s2 = batch["obs"], batch["next_obs"]
        with torch.no_grad():
            a_next, logp_next = self.policy(s2, noise[m:])
            q_next = torch.min(q(self.target, s2, a_next, 0), q(self.target, s2, a_next, 1))
            y = batch["rewards"] + c.gamma * (1 - batch["terminated"].float()) * (q_next - alpha * logp_next)
        critic = self.critic()
        l_q = 0.5 * sum(F.mse_loss(q(critic, s, batch["actions"], j), y) for j in range(2))
        a_pi, logp = self.policy(s, noise[:m])
        fixed = [(w.detach(), b.detach()) for w, b in critic]
        l_pi = (alpha * logp - torch.min(q(fixed, s, a_pi, 0), q(fixed, s, a_pi, 1))).mean()
        l_alpha = -(log_alpha * (logp.detach() - self.action_dim)).mean()
        self.opt.zero_grad()
        (l_q + l_pi + l_alpha).backward()
        self.opt.step()
        self.target = [(tw.lerp(w.detach(), c.tau), tb.lerp(b.detach(), c.tau))
                       for (tw, tb), (w, b) in zip(self.target, critic)]
        return {"critic_loss": l_q.detach(), "actor_loss": l_pi.detach(), "alpha_loss": l_alpha.detach()}


def test_update_equals_reference():
    """Three updates: the losses, the parameter change and the targets equal the plain computation."""
    agent = filled(frames=64)
    assert agent.updates == 0  # the optimiser starts fresh on both sides
    ref = Reference(agent)
    gen = torch.Generator().manual_seed(5)
    for _ in range(3):
        batch = agent.replay.sample(agent.config.batch_size, gen)
        state = agent.generator.get_state()
        noise = torch.randn((2 * agent.config.batch_size, agent.action_dim), generator=agent.generator)
        agent.generator.set_state(state)  # update draws the same noise
        before = params_of(agent)
        ref_losses = ref.update(batch, noise)
        losses = agent.update(batch)
        for key, value in ref_losses.items():
            torch.testing.assert_close(losses[key], value, rtol=1e-5, atol=1e-6)
        for b, p, r in zip(before, agent._params, ref.params):
            torch.testing.assert_close(p.detach() - b, r.detach() - b, rtol=1e-3, atol=1e-8)
        for (tw, tb), (rw, rb) in zip(agent._target, ref.target):
            torch.testing.assert_close(tw, rw, rtol=0, atol=1e-7)
            torch.testing.assert_close(tb, rb, rtol=0, atol=1e-7)
    assert agent.updates == 3
    # the targets stay plain tensors: no gradient, no autograd history
    assert all(not t.requires_grad and t.grad_fn is None for layer in agent._target for t in layer)


def test_adam_step_is_optimizer_step_bit_for_bit():
    torch.manual_seed(0)
    a = [torch.nn.Parameter(torch.randn(5, 3)), torch.nn.Parameter(torch.randn(4))]
    b = [torch.nn.Parameter(p.detach().clone()) for p in a]
    oa, ob = adam(a, lr=1e-2), adam(b, lr=1e-2)
    for _ in range(4):
        grads = [torch.randn_like(p) for p in a]
        for p, q, g in zip(a, b, grads):
            p.grad, q.grad = g.clone(), g.clone()
        oa.step()
        adam_step(ob)
    for p, q in zip(a, b):
        assert torch.equal(p, q)
    for p, q in zip(a, b):
        assert torch.equal(oa.state[p]["exp_avg_sq"], ob.state[q]["exp_avg_sq"])
        assert torch.equal(oa.state[p]["step"], ob.state[q]["step"])


# ---------------------------------------------------------------------------------------
# the temperature


@pytest.mark.parametrize("target, up", [(5.0, True), (-50.0, False)])
def test_temperature_moves_toward_target_entropy(target, up):
    """alpha grows while the policy's entropy is below H_target and shrinks while above."""
    agent = filled(tiny(target_entropy=target), frames=64)
    before = agent.alpha
    for _ in range(5):
        metrics = agent.round()
    assert (float(metrics["entropy"]) < agent.target_entropy) == up
    assert (agent.alpha > before) == up
    # the first Adam step moves log alpha by about lr
    assert abs(math.log(agent.alpha) - math.log(before)) == pytest.approx(5 * agent.config.lr, rel=0.2)


def test_fixed_temperature():
    agent = filled(tiny(auto_alpha=False, alpha=0.2))
    assert agent.alpha == pytest.approx(0.2)
    assert not agent.temperature.log_alpha.requires_grad
    assert "alpha_loss" not in agent.round()


# ---------------------------------------------------------------------------------------
# persistence


def saved(agent: SACAgent) -> dict:
    opt_tensors, opt_meta = optimizer_state(agent.optimizers())
    return {"modules": {k: copy.deepcopy(m.state_dict()) for k, m in agent.modules().items()},
            "opt": (opt_tensors, opt_meta), "state": agent.state(), "tensors": agent.tensors(),
            "generator": agent.generator.get_state(), "frames": agent.frames}


def test_save_load_round_trips_bit_exact(tmp_path):
    agent = filled(frames=100)
    path = tmp_path / "agent"  # only a name for load_optimizer_state's messages: the state stays in memory
    blob = copy.deepcopy(saved(agent))  # (no torch.save/torch.load round trip: that would unpickle)
    other = SACAgent(spec(HOPPER), tiny(), seed=7)  # other weights and draws until loaded
    for k, m in other.modules().items():
        m.load_state_dict(blob["modules"][k])
    load_optimizer_state(other.optimizers(), *blob["opt"], str(path))
    other.load_state(blob["state"])
    other.load_tensors(blob["tensors"])
    other.generator.set_state(blob["generator"])
    for a, b in zip(agent._params + [t for layer in agent._target for t in layer],
                    other._params + [t for layer in other._target for t in layer]):
        assert torch.equal(a, b)
    assert other.updates == agent.updates and other.replay.size == agent.replay.size
    # the same updates from there, bit for bit (batches drawn from the same generator state)
    for _ in range(3):
        la, lb = agent.update(agent.sample()), other.update(other.sample())
        assert all(torch.equal(la[k], lb[k]) for k in la)
    for a, b in zip(agent._params, other._params):
        assert torch.equal(a, b)
    # the SB3 model runs the loaded modules
    obs = torch.randn(4, agent.actor.latent_pi[0].in_features).numpy()
    np.testing.assert_array_equal(agent.model.predict(obs, deterministic=True)[0],
                                  other.model.predict(obs, deterministic=True)[0])


def test_sb3_model_saves_and_loads_the_trained_weights(tmp_path):
    from stable_baselines3 import SAC

    agent = filled(frames=100)
    agent.model.save(tmp_path / "sac.zip")
    loaded = SAC.load(tmp_path / "sac.zip", device="cpu")
    obs = np.random.default_rng(0).standard_normal((5, 11)).astype(np.float32)
    np.testing.assert_allclose(loaded.predict(obs, deterministic=True)[0], agent.model.predict(obs, deterministic=True)[0],
                               rtol=0, atol=0)
    # SB3's critics read the twin critic's stacked weights
    act = torch.rand(5, 3) * 2 - 1
    sb3_q = torch.cat(loaded.critic(torch.as_tensor(obs), act), 1).t()
    torch.testing.assert_close(sb3_q, agent.critic(torch.as_tensor(obs), act).detach(), rtol=1e-6, atol=1e-6)
    assert float(loaded.log_ent_coef.detach()) == float(agent.temperature.log_alpha.detach())


def test_load_state_rejects_bad_updates():
    agent = SACAgent(spec(HOPPER), tiny(), 0)
    with pytest.raises(ValueError, match="updates"):
        agent.load_state({"updates": -1})


# ---------------------------------------------------------------------------------------
# learned rewards and the replay


def test_rewards_callback_relabels_the_batch():
    agent = filled()
    seen = []

    def rewards(batch):
        seen.append(batch)
        return torch.full((batch["obs"].shape[0],), 100.0)

    a, b = copy.deepcopy(agent), copy.deepcopy(agent)
    batch = agent.sample()
    state = agent.generator.get_state()
    for x in (a, b):
        x.generator.set_state(state)
    own = a.update(batch)
    relabelled = b.update(batch, torch.full((len(batch["obs"]),), 100.0))
    # y moved by ~100: the critics' TD errors with it
    assert float(relabelled["critic_loss"]) > float(own["critic_loss"]) + 1000
    # the env's rewards given explicitly are the default
    c = copy.deepcopy(agent)
    c.generator.set_state(state)
    assert torch.equal(c.update(batch, batch["rewards"])["critic_loss"], own["critic_loss"])
    # round() scores every fresh batch with the callback
    before = agent.updates
    agent.round(rewards)
    assert len(seen) == agent.updates - before == 1
    assert set(seen[0]) == {"obs", "actions", "next_obs", "terminated", "rewards"}
    assert seen[0]["obs"].shape == (agent.config.batch_size, 11) and seen[0]["actions"].abs().max() <= 1.0


def test_replay_keeps_rewards_and_round_trips():
    from gymnasium import spaces

    replay = OnlineReplay(5, spaces.Box(-1, 1, (2,)), (1,), torch.float32, rewards=True)
    for i in range(3):  # 6 rows into 5: wraps
        replay.add(np.full((2, 2), i, np.float32), torch.full((2, 1), float(i)), np.zeros((2, 2), np.float32),
                   np.array([False, True]), np.array([i, -i], np.float32))
    assert replay.size == 5 and replay.pos == 1
    assert replay.rewards.tolist() == [-2.0, -0.0, 1.0, -1.0, 2.0]
    other = OnlineReplay(5, spaces.Box(-1, 1, (2,)), (1,), torch.float32, rewards=True)
    other.load_tensors(replay.tensors())
    assert torch.equal(other.rewards, replay.rewards) and other.pos == 1
    plain = OnlineReplay(5, spaces.Box(-1, 1, (2,)), (1,), torch.float32)
    with pytest.raises(ValueError, match="not this replay"):
        plain.load_tensors(replay.tensors())
    assert "rewards" in replay.sample(4) and "rewards" not in plain.sample(1) if plain.size else True


def test_env_actions_round_trip():
    agent = SACAgent(spec(HOPPER), tiny(), 0)
    a = torch.rand(6, 3) * 2 - 1
    back = agent.normalise_actions(torch.as_tensor(agent.env_actions(a)))
    torch.testing.assert_close(back, a, rtol=0, atol=1e-6)


# ---------------------------------------------------------------------------------------
# precision


def test_bfloat16_gradients_close_to_float32():
    """bfloat16 hidden matmuls are not bit-comparable: the losses and gradients stay close."""
    agent = filled()
    batch = agent.sample()
    noise = torch.randn((2 * agent.config.batch_size, agent.action_dim))
    l32, g32 = agent.gradients(batch, None, noise)
    agent.dtype = torch.bfloat16
    l16, g16 = agent.gradients(batch, None, noise)
    for key in ("critic_loss", "actor_loss", "alpha_loss"):
        assert abs(float(l16[key]) - float(l32[key])) <= 0.05 * abs(float(l32[key])) + 1e-2
    for a, b in zip(g16, g32):
        assert float((a - b).norm()) <= 0.1 * float(b.norm()) + 1e-4


def test_precision_choices():
    assert compute_dtype("float32") == torch.float32
    assert compute_dtype("bfloat16") == torch.bfloat16
    assert compute_dtype("auto") in (torch.float32, torch.bfloat16)
    assert SACConfig().precision == "float32"


# ---------------------------------------------------------------------------------------
# bad settings


@pytest.mark.parametrize("field, value, match", [
    ("batch_size", 0, "batch_size"), ("tau", 0.0, "tau"), ("tau", 1.5, "tau"), ("gamma", 1.5, "gamma"),
    ("lr", -1e-3, "lr"), ("precision", "float16", "precision"), ("hidden", [], "hidden"),
    ("buffer_size", 0, "buffer_size"), ("gradient_steps", 0, "gradient_steps"), ("alpha", 0.0, "alpha"),
    ("auto_alpha", 1, "auto_alpha"), ("learning_starts", -1, "learning_starts"),
])
def test_bad_config_raises(field, value, match):
    with pytest.raises(PagarBenchError, match=match):
        SACConfig(**{field: value})


def test_discrete_task_is_refused():
    with pytest.raises(PagarBenchError, match="Box actions"):
        SACAgent(spec("PAGAR/DoorKey-5x5-v0"), tiny(), 0)


@pytest.mark.slow
@pytest.mark.skipif(not any(shutil.which(c) for c in ("c++", "g++", "clang++")),
                    reason="torch.compile on CPU needs a C++ compiler")
def test_compiled_gradients_equal_eager():
    """SACConfig.compile: torch.compile'd gradients equal the eager ones (float32, fused kernels
    sum in another order: a tolerance, not bit for bit)."""
    agent = filled(tiny(compile=True))
    batch = agent.sample()
    noise = torch.randn((2 * agent.config.batch_size, agent.action_dim))
    before = agent.updates
    agent.update(batch)  # compiles
    assert agent._compiled is not None and agent.updates == before + 1
    (l_eager, g_eager), (l_comp, g_comp) = agent.gradients(batch, None, noise), agent._compiled(batch, None, noise)
    for key in ("critic_loss", "actor_loss", "alpha_loss"):
        torch.testing.assert_close(l_comp[key], l_eager[key], rtol=1e-5, atol=1e-6)
    for a, b in zip(g_comp, g_eager):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)
