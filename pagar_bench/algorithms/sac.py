"""Soft actor-critic (Haarnoja et al., 2018): the off-policy policy learner for Box actions.

The policy is a = tanh(u), u ~ N(mu(s), sigma(s)) (actions in [-1, 1], rescaled to the env's
bounds); two critics Q_1, Q_2 with targets Q'_1, Q'_2, and a temperature alpha. One gradient
step on a replay batch (s, a, r, s', d), d true termination only, r the caller's (a learned
reward relabelling the batch) or the env's:

    y       = r + gamma (1 - d) (min_j Q'_j(s', a') - alpha log pi(a'|s')),   a' ~ pi(.|s')
    L_Q     = 1/2 sum_j E[(Q_j(s, a) - y)^2]
    L_pi    = E_s[alpha log pi(a~|s) - min_j Q_j(s, a~)],   a~ = tanh(mu + sigma eps), reparameterised
    L_alpha = -E_s[log alpha (log pi(a~|s) + H_target)],    H_target = -|A|
    theta'_j <- (1 - tau) theta'_j + tau theta_j

The three losses are computed from the same parameters (L_pi through the critics' detached
weights) and taken in one backward pass and one fused Adam step, as the original SAC updates
all three at once. :class:`SACAgent` holds the envs, replay, networks and optimiser a learner
acts and learns with; :class:`TwinCritic` computes both critics in one batched matmul per
layer. Settings, decisions and speed: ``docs/algorithms/sac.md``.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import SAC
from torch import nn

from pagar_bench.algorithms.learner import adam, adam_step, checked_step
from pagar_bench.algorithms.replay import OnlineCollector, OnlineReplay
from pagar_bench.algorithms.rollout import CollectingAgent, make_vec_env
from pagar_bench.algorithms.sb3_models import make_twin_sac_model
from pagar_bench.errors import PagarBenchError
from pagar_bench.reward import LOG_STD_BOUNDS, SquashedGaussianActor
from pagar_bench.tasks.spec import TaskSpec
from pagar_bench.validation import check_config, setting

#: choices of :attr:`SACConfig.precision`
PRECISIONS = ("auto", "float32", "bfloat16")

_LOG_SQRT_2PI = 0.5 * math.log(2 * math.pi)


@dataclass
class SACConfig:
    """SAC's settings; the defaults are SB3's SAC with rl-zoo's MuJoCo ``learning_starts``.

    Attributes:
        n_envs: envs stepped side by side (each env step is one frame).
        buffer_size: capacity of the replay.
        learning_starts: frames of uniformly random actions before the policy acts and the
            first update (rl-zoo's MuJoCo setting; SB3's own default is 100).
        batch_size: transitions per gradient step.
        train_freq: vec-env steps per round (a round: ``train_freq`` steps, then
            ``gradient_steps`` updates); 1 and 1 with one env: one update per env step.
        gradient_steps: updates per round.
        lr: Adam's learning rate of the actor, the critics and the temperature.
        gamma: discount.
        tau: the target critics' soft update, theta' <- (1 - tau) theta' + tau theta.
        target_update_interval: updates between target updates.
        hidden: hidden sizes of the actor and of each critic (ReLU between layers).
        alpha: the temperature's starting value (with ``auto_alpha``), else its fixed value.
        auto_alpha: learn the temperature so that the policy's entropy tracks H_target.
        target_entropy: H_target per action dimension (SAC's -1: H_target = -|A|).
        precision: the dtype of the matmuls of the hidden layers in the updates (the
            costly ones): ``"float32"`` (the default), ``"bfloat16"`` (float32 weights,
            optimiser, output layers and Q's sum; fast on CPUs with AMX; not bit-comparable with float32,
            and not yet shown to learn the same), or ``"auto"``: bfloat16 where the CPU has
            AMX. Acting is always float32.
        compile: run the update's gradient computation (:meth:`SACAgent.gradients`) through
            ``torch.compile`` (inductor; it needs a C++ compiler and takes 30-60 s the first
            time in a process): the same equations with the elementwise work fused. Off by
            default.
    """

    n_envs: int = setting(1, low=1, high=256)
    buffer_size: int = setting(1_000_000, low=1, high=10_000_000)
    learning_starts: int = setting(10_000)
    batch_size: int = setting(256, low=1, high=1 << 16)
    train_freq: int = setting(1, low=1, high=10_000)
    gradient_steps: int = setting(1, low=1, high=10_000)
    lr: float = setting(3e-4, positive=True, high=10.0)
    gamma: float = setting(0.99, low=0.0, high=1.0)
    tau: float = setting(0.005, positive=True, high=1.0)
    target_update_interval: int = setting(1, low=1)
    hidden: Sequence[int] = setting((256, 256), layers=True)
    alpha: float = setting(1.0, positive=True)
    auto_alpha: bool = True
    target_entropy: float = setting(-1.0, low=-1e3, high=1e3)
    precision: str = setting("float32", choices=PRECISIONS)
    compile: bool = False

    def __post_init__(self) -> None:
        check_config(self, "SACConfig")
        if not self.hidden:
            raise PagarBenchError("SACConfig.hidden must name at least one hidden layer, e.g. [256, 256]")
        self.hidden = tuple(int(h) for h in self.hidden)


def amx_available() -> bool:
    """Whether this CPU multiplies bfloat16 matrices with AMX tiles (Sapphire Rapids and later)."""
    try:
        return bool(torch.cpu._is_amx_tile_supported())
    except (AttributeError, RuntimeError):
        return False


def compute_dtype(precision: str) -> torch.dtype:
    """The dtype ``precision`` (:attr:`SACConfig.precision`) runs the hidden matmuls in here."""
    if precision == "auto":
        return torch.bfloat16 if amx_available() else torch.float32
    return {"float32": torch.float32, "bfloat16": torch.bfloat16}[precision]


@torch.no_grad()
def update_target(net: nn.Module, target: nn.Module, tau: float) -> None:
    """theta' <- tau theta + (1 - tau) theta' over every parameter in one fused call (a hard copy at tau = 1)."""
    torch._foreach_lerp_(list(target.parameters()), list(net.parameters()), tau)


Params = list[tuple[torch.Tensor, torch.Tensor]]


def _linear(h: torch.Tensor, w: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``h W^T + b``: one matmul, or one batched matmul over stacked ``(n, out, in)`` weights."""
    return torch.baddbmm(b, h, w.transpose(1, 2)) if w.dim() == 3 else torch.addmm(b, h, w.t())


def _cast(params: Params, dtype: torch.dtype) -> Params:
    """``params`` cast to ``dtype`` (the same tensors for float32)."""
    if dtype == torch.float32:
        return params
    return [(w.to(dtype), b.to(dtype)) for w, b in params]


def _q_layer(h: torch.Tensor, w: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """The critics' output layer, ``(n, rows)`` in float32: one batched matmul on float32 features;
    on bfloat16 ones the products summed in float32 (a bfloat16 matmul would round Q itself to 8
    bits, about 1 in a Q of 300), without a float32 copy of the features."""
    if h.dtype == torch.float32:
        return torch.baddbmm(b, h, w.transpose(1, 2)).squeeze(-1)
    return (h * w.to(h.dtype)).sum(-1, dtype=torch.float32) + b.reshape(-1, 1)


def trunk_forward(x: torch.Tensor, params: Params) -> tuple[list[torch.Tensor], torch.Tensor]:
    """The hidden layers, ReLU after each, each in its weights' dtype: ``(inputs, output)``, the
    input of every layer (in that layer's dtype: what its weight gradient needs) and the last
    layer's output. ``x``: ``(rows, in)``; stacked weights broadcast it to ``(n, rows, in)``."""
    inputs, h = [], x
    for w, b in params:
        if h.dtype != w.dtype:
            h = h.to(w.dtype)
        inputs.append(h)
        if w.dim() == 3 and h.dim() == 2:
            h = h.unsqueeze(0).expand(w.shape[0], *h.shape)
        h = _linear(h, w, b).relu_()
    return inputs, h


def trunk_backward(g: torch.Tensor, inputs: list[torch.Tensor], output: torch.Tensor, params: Params,
                   rows: int | None = None) -> tuple[list[tuple[torch.Tensor, torch.Tensor]], torch.Tensor]:
    """Back through :func:`trunk_forward`: ``g`` is dL/d(output). Returns the float32 (dW, db) of
    every layer, taken over the first ``rows`` rows only (all by default), and dL/d(the first
    layer's pre-activation), every row, for the caller's input gradient."""
    grads: list[tuple[torch.Tensor, torch.Tensor]] = []
    outputs = inputs[1:] + [output]
    for i in reversed(range(len(params))):
        w, b = params[i]
        out = outputs[i]
        # ReLU': the gradient where the layer's output is positive
        g = torch.ops.aten.threshold_backward(g.to(out.dtype), out, 0)
        g = g.to(w.dtype)
        x = inputs[i]
        gr = g if rows is None else g[..., :rows, :]
        xr = x if rows is None else x[..., :rows, :]
        if g.dim() == 3:
            if xr.dim() == 2:
                xr = xr.unsqueeze(0).expand(g.shape[0], *xr.shape)
            dw = torch.bmm(gr.transpose(1, 2), xr)
            db = gr.sum(1, keepdim=True, dtype=torch.float32)
        else:
            dw, db = torch.mm(gr.t(), xr), gr.sum(0, dtype=torch.float32)
        grads.append((dw.float(), db))
        if i:
            g = torch.bmm(g, w) if g.dim() == 3 else torch.mm(g, w)
    grads.reverse()
    return grads, g


class TwinCritic(nn.Module):
    """``n`` critics Q_j(s, a) = MLP_j([s, a]), computed together: each layer is one batched
    matmul over the critics' stacked weights, ``weights[i]`` of shape ``(n, out, in)``.

    The critics are initialised as ``n`` separate SB3 critics would be (torch's ``nn.Linear``
    default), one after the other; :meth:`share_with` makes an SB3 ``ContinuousCritic`` read
    these very weights.
    """

    def __init__(self, in_dim: int, hidden: Sequence[int], n: int = 2):
        super().__init__()
        sizes = [in_dim, *hidden, 1]
        nets = [[nn.Linear(a, b) for a, b in zip(sizes[:-1], sizes[1:])] for _ in range(n)]
        self.n = n
        self.weights = nn.ParameterList(
            [nn.Parameter(torch.stack([net[i].weight.detach() for net in nets])) for i in range(len(sizes) - 1)])
        self.biases = nn.ParameterList(
            [nn.Parameter(torch.stack([net[i].bias.detach() for net in nets]).unsqueeze(1))
             for i in range(len(sizes) - 1)])

    def params(self, dtype: torch.dtype = torch.float32) -> Params:
        """(weight, bias) of each layer, the hidden ones cast to ``dtype`` (the output layer stays float32)."""
        layers = list(zip(self.weights, self.biases))
        return _cast(layers[:-1], dtype) + layers[-1:]

    def forward(self, obs: torch.Tensor, actions: torch.Tensor, params: Params | None = None) -> torch.Tensor:
        """Q_j(s, a) of every critic, ``(n, batch)``; ``params`` from :meth:`params` (default: float32)."""
        params = self.params() if params is None else params
        *trunk, (w, b) = params
        _, h = trunk_forward(torch.cat([obs, actions], -1), trunk)
        return _q_layer(h, w, b)

    @torch.no_grad()
    def load_critics(self, critics: Sequence[nn.Module]) -> None:
        """Copy the weights of ``n`` separate critics (each a sequence with ``nn.Linear`` layers) in."""
        for k, net in enumerate(critics):
            for layer, w, b in zip([m for m in net if isinstance(m, nn.Linear)], self.weights, self.biases):
                w[k].copy_(layer.weight)
                b[k, 0].copy_(layer.bias)

    def share_with(self, critic: nn.Module) -> None:
        """Make the ``nn.Linear`` layers of SB3's ``ContinuousCritic`` ``critic`` views of these
        stacked weights: the same memory, so the SB3 model reads (and saves) what is trained here."""
        nets = list(critic.q_networks)
        for k, net in enumerate(nets):
            linears = [m for m in net if isinstance(m, nn.Linear)]
            if len(nets) != self.n or len(linears) != len(self.weights):
                raise PagarBenchError(f"an SB3 critic of {len(nets)} x {len(linears)} layers cannot share the "
                                      f"weights of {self.n} x {len(self.weights)}")
            for layer, w, b in zip(linears, self.weights, self.biases):
                layer.weight = nn.Parameter(w.detach()[k], requires_grad=False)
                layer.bias = nn.Parameter(b.detach()[k, 0], requires_grad=False)


class Temperature(nn.Module):
    """The entropy temperature alpha, learned as log alpha (shape ``(1,)``, as SB3's ``log_ent_coef``)."""

    def __init__(self, alpha: float, learn: bool = True):
        super().__init__()
        self.log_alpha = nn.Parameter(torch.full((1,), math.log(alpha)), requires_grad=learn)

    @property
    def alpha(self) -> torch.Tensor:
        """alpha = exp(log alpha), detached."""
        return self.log_alpha.detach().exp()


def squashed_sample(mu: torch.Tensor, log_std: torch.Tensor, noise: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """a = tanh(mu + sigma eps) and log pi(a|s), as SB3's squashed Gaussian computes them:
    log N(u; mu, sigma) - sum_i log(1 - tanh(u_i)^2 + 1e-6)."""
    action = torch.tanh(mu + log_std.exp() * noise)
    log_prob = (-0.5 * noise.pow(2) - log_std - _LOG_SQRT_2PI).sum(-1)
    return action, log_prob - torch.log(1.0 - action.pow(2) + 1e-6).sum(-1)


class SACAgent(CollectingAgent):
    """One SAC policy and what it acts and learns with: envs, replay, actor, twin critics and
    their targets, temperature, one fused Adam, and an SB3 ``SAC`` model (:attr:`model`) that
    runs the same modules (``predict``, ``save``, evaluation).

    A learner steps it with :meth:`step` (or :meth:`round`), samples :meth:`sample` and calls
    :meth:`update` with its own rewards for the batch (or none: the env's, as stored). What
    it saves: :meth:`modules`, :meth:`optimizers`, :meth:`state` (JSON) and, in checkpoints,
    :meth:`tensors` (the replay).

    Args:
        task: the task whose envs the agent steps (Box actions, bounded).
        config: SAC settings.
        seed: the run seed: the envs' episode stream, the agent's generator and, unless
            ``weight_seed``, the weights.
        stream: which of the run's episode streams the envs draw from (one per agent).
        weight_seed: the seed of the initial weights.
        generator: the ``torch.Generator`` of all the agent's draws (random and policy
            actions, replay batches); default: its own, seeded with ``seed``.
        warn: the owning learner's fault counter, called as ``warn(key)``.
    """

    def __init__(self, task: TaskSpec, config: SACConfig | None = None, seed: int = 0, *, stream: int = 0,
                 weight_seed: int | None = None, generator: torch.Generator | None = None,
                 warn: Callable[[str], None] | None = None):
        self.config = c = config if config is not None else SACConfig()
        self.venv = make_vec_env(task, c.n_envs, seed, stream=stream)
        obs_space, act_space = self.venv.observation_space, self.venv.action_space
        if not isinstance(act_space, spaces.Box) or not (np.all(np.isfinite(act_space.low))
                                                         and np.all(np.isfinite(act_space.high))):
            raise PagarBenchError(f"SAC takes bounded Box actions, got {act_space!r} ({task.id})")
        if not isinstance(obs_space, spaces.Box) or len(obs_space.shape) != 1:
            raise PagarBenchError(f"SAC takes flat Box observations, got {obs_space!r} ({task.id})")
        obs_dim, self.action_dim = int(obs_space.shape[0]), int(np.prod(act_space.shape))
        self.generator = generator if generator is not None else torch.Generator().manual_seed(seed)
        self.dtype = compute_dtype(c.precision)
        torch.manual_seed(seed if weight_seed is None else weight_seed)
        self.actor = SquashedGaussianActor(obs_dim, c.hidden, self.action_dim, nn.ReLU)
        self.critic = TwinCritic(obs_dim + self.action_dim, c.hidden)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.temperature = Temperature(c.alpha, learn=c.auto_alpha)
        # the tensors the update reads, looked up once (nn.Module attribute access is slow)
        self._trunk = [(m.weight, m.bias) for m in self.actor.latent_pi if isinstance(m, nn.Linear)]
        self._heads = [(self.actor.mu.weight, self.actor.mu.bias), (self.actor.log_std.weight, self.actor.log_std.bias)]
        self._critic = list(zip(self.critic.weights, self.critic.biases))
        self._target = list(zip(self.critic_target.weights, self.critic_target.biases))
        self._params = [t for layer in self._trunk + self._heads + self._critic for t in layer]
        if c.auto_alpha:
            self._params.append(self.temperature.log_alpha)
        self._lerp = (list(self.critic_target.parameters()), list(self.critic.parameters()))
        # one group, one fused kernel call per step (the three share SB3's single learning rate)
        self.optimizer = adam(self._params, lr=c.lr)
        self.target_entropy = c.target_entropy * self.action_dim
        self.replay = OnlineReplay(c.buffer_size, obs_space, (self.action_dim,), torch.float32, rewards=True)
        self.collector = OnlineCollector(self.venv, self.replay, self._act)
        self.model: SAC = make_twin_sac_model(self.venv, self.actor, self.critic, self.critic_target,
                                              self.temperature, c.hidden, c.gamma)
        self._low = act_space.low.reshape(-1).astype(np.float32)
        self._scale = (0.5 * (act_space.high - act_space.low)).reshape(-1).astype(np.float32)
        self._action_shape = act_space.shape
        self._warn = warn
        self.updates = 0
        self._compiled: Callable[..., Any] | None = None

    # -- acting ------------------------------------------------------------------------

    @property
    def alpha(self) -> float:
        """The temperature now."""
        return float(self.temperature.alpha)

    def env_actions(self, actions: torch.Tensor) -> np.ndarray:
        """Actions in [-1, 1] as the env takes them, in [low, high] (SB3's ``unscale_action``)."""
        a = self._low + (actions.numpy() + 1.0) * self._scale
        return a.reshape(actions.shape[0], *self._action_shape)

    def normalise_actions(self, actions: torch.Tensor) -> torch.Tensor:
        """Env actions mapped to [-1, 1] (clipped), as the replay holds them (e.g. an expert's)."""
        a = actions.float().reshape(actions.shape[0], -1)
        low, scale = torch.from_numpy(self._low), torch.from_numpy(self._scale)
        return ((a - low) / scale - 1.0).clamp(-1.0, 1.0)

    @torch.no_grad()
    def _act(self, obs: np.ndarray) -> tuple[torch.Tensor, np.ndarray]:
        """Uniform actions for the first ``learning_starts`` frames, then a ~ pi(.|s): (stored, sent)."""
        shape = (obs.shape[0], self.action_dim)
        if self.collector.frames < self.config.learning_starts:
            actions = torch.rand(shape, generator=self.generator) * 2.0 - 1.0
        else:
            mu, log_std = self.actor.distribution(torch.as_tensor(obs, dtype=torch.float32))
            actions = torch.tanh(mu + log_std.exp() * torch.randn(shape, generator=self.generator))
        return actions, self.env_actions(actions)

    def step(self) -> None:
        """One step of every env (``n_envs`` frames), stored in the replay."""
        self.collector.step()

    @property
    def ready(self) -> bool:
        """Whether updates have begun: more than ``learning_starts`` frames stepped (SB3's rule)
        and a replay to sample (a learner loaded without its checkpoint's replay refills it)."""
        return self.collector.frames > self.config.learning_starts and self.replay.size > 0

    def sample(self) -> dict[str, torch.Tensor]:
        """A batch of ``batch_size`` replay transitions (``obs``, ``actions`` in [-1, 1], ``next_obs``,
        ``terminated``, the env's ``rewards``)."""
        return self.replay.sample(self.config.batch_size, self.generator)

    def round(self, rewards: Callable[[dict[str, torch.Tensor]], torch.Tensor] | None = None
              ) -> dict[str, torch.Tensor]:
        """``train_freq`` steps, then (once :attr:`ready`) ``gradient_steps`` updates, each on a fresh
        batch scored by ``rewards(batch)`` (default: the env's rewards). Returns the last update's
        metrics (empty before updates begin)."""
        c = self.config
        for _ in range(c.train_freq):
            self.collector.step()
        metrics: dict[str, torch.Tensor] = {}
        if self.ready:
            for _ in range(c.gradient_steps):
                batch = self.sample()
                metrics = self.update(batch, None if rewards is None else rewards(batch))
        return metrics

    # -- learning ----------------------------------------------------------------------

    def update(self, batch: dict[str, torch.Tensor], rewards: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """One gradient step of the critics, actor and temperature on ``batch`` (module docstring).

        ``rewards``: r of each transition, ``(batch,)`` (a learned reward's); default the env's
        stored in the batch. A step whose loss or gradient is not finite is skipped and
        counted (``warn("sac_nonfinite_loss")`` or ``..._grad``). Returns detached scalars.
        """
        noise = torch.randn((2 * batch["obs"].shape[0], self.action_dim), generator=self.generator)
        if self.config.compile and self._compiled is None:
            self._compiled = torch.compile(self.gradients, dynamic=False)
        losses, grads = (self._compiled or self.gradients)(batch, rewards, noise)
        if math.isfinite(float(losses["critic_loss"] + losses["actor_loss"])):
            for param, grad in zip(self._params, grads):
                param.grad = grad
            checked_step(self.optimizer, "sac", self._warn, step=adam_step)
        elif self._warn is not None:
            self._warn("sac_nonfinite_loss")
        self.updates += 1
        if self.updates % self.config.target_update_interval == 0:
            # theta' <- (1 - tau) theta' + tau theta, every tensor in one call; without grad mode
            # the targets would join the critics' autograd history, a longer chain every update
            with torch.no_grad():
                torch._foreach_lerp_(*self._lerp, self.config.tau)
        return losses

    @torch.no_grad()
    def gradients(self, batch: dict[str, torch.Tensor], rewards: torch.Tensor | None, noise: torch.Tensor
                  ) -> tuple[dict[str, torch.Tensor], list[torch.Tensor]]:
        """The losses of one update and the gradient of L_Q + L_pi + L_alpha, by hand (no autograd
        graph: a third of the operations), one per optimised tensor in the optimiser's order;
        ``noise``: the standard-normal draws, ``(2 batch, |A|)``, of a~ (first half) and a'
        (second half). :func:`sac_losses` is the same for autograd; the tests hold them equal."""
        c, n, d, low = self.config, self.critic.n, self.action_dim, self.dtype
        obs, actions, next_obs = batch["obs"], batch["actions"], batch["next_obs"]
        r = (batch["rewards"] if rewards is None else rewards).reshape(-1).float()
        not_done = (~batch["terminated"].bool()).float()
        m = obs.shape[0]
        log_alpha = self.temperature.log_alpha
        alpha = log_alpha.exp()
        # the actor on s (a~, with gradient) and s' (a', without) in one pass
        trunk = _cast(self._trunk, low)
        (w_mu, b_mu), (w_ls, b_ls) = self._heads
        heads_w, heads_b = torch.cat([w_mu, w_ls]), torch.cat([b_mu, b_ls])
        inputs, h = trunk_forward(torch.cat([obs, next_obs]), trunk)
        hf = h.float()
        out = torch.addmm(heads_b, hf, heads_w.t())
        mu, log_std_raw = out[:, :d], out[:, d:]
        log_std = log_std_raw.clamp(*LOG_STD_BOUNDS)
        std = log_std.exp()
        action = torch.tanh(torch.addcmul(mu, std, noise))
        one_minus_a2 = 1.0 - action * action
        # log pi(a|s) = sum_i [-eps_i^2 / 2 - log sigma_i - log sqrt(2 pi) - log(1 - a_i^2 + 1e-6)]
        log_prob = -(torch.addcmul(log_std, noise, noise, value=0.5) + torch.log(one_minus_a2 + 1e-6)).sum(-1) \
            - d * _LOG_SQRT_2PI
        a_pi, logp = action[:m], log_prob[:m]
        # y = r + gamma (1 - d) (min_j Q'_j(s', a') - alpha log pi(a'|s'))
        *ttrunk, (tw, tb) = self._target
        _, th = trunk_forward(torch.cat([next_obs, action[m:]], -1), _cast(ttrunk, low))
        q_next = _q_layer(th, tw, tb).amin(0)
        y = r + c.gamma * not_done * (q_next - alpha * log_prob[m:])
        # the critics on (s, a) (L_Q) and (s, a~) (L_pi) in one pass
        *ctrunk, (w_out, b_out) = self._critic
        ctrunk = _cast(ctrunk, low)
        x = torch.cat([torch.cat([obs, actions], -1), torch.cat([obs, a_pi], -1)])
        cinputs, ch = trunk_forward(x, ctrunk)
        q_all = _q_layer(ch, w_out, b_out)
        q, q_pi = q_all[:, :m], q_all[:, m:]
        td = q - y
        argmin = q_pi.argmin(0, keepdim=True)
        q_pi_min = q_pi.gather(0, argmin)[0]
        losses = {"critic_loss": 0.5 * td.pow(2).mean(1).sum(), "actor_loss": (alpha * logp - q_pi_min).mean(),
                  "alpha": alpha[0].clone(), "entropy": -logp.mean(), "q": q.mean()}

        # -- dL/dQ: (Q_j - y) / batch on the (s, a) rows, -1/batch at the smaller critic on the (s, a~) rows
        g_q = torch.zeros(n, 2 * m, 1, dtype=ch.dtype)
        g_q[:, :m, 0] = td / m
        g_q[:, m:, 0].scatter_(0, argmin, -1.0 / m)
        # the critics' weights from the (s, a) rows only (L_pi holds them fixed), the input gradient of all
        grads_c, g0 = trunk_backward(g_q * w_out.to(ch.dtype), cinputs, ch, ctrunk, rows=m)
        grads_c.append((torch.bmm(g_q[:, :m].transpose(1, 2), ch[:, :m]).float(),
                        g_q[:, :m].sum(1, keepdim=True, dtype=torch.float32)))
        # dL_pi/da~ = -1/batch dQ_min/da~: the action columns of the input gradient
        g_a = torch.bmm(g0[:, m:], ctrunk[0][0][:, :, obs.shape[1]:]).sum(0, dtype=torch.float32)
        # back through a~ = tanh(mu + sigma eps) and log pi (weight alpha / batch), s rows only
        k = alpha / m
        om = one_minus_a2[:m]
        g_u = (g_a + k * 2.0 * a_pi / (om + 1e-6)) * om
        lo, hi = LOG_STD_BOUNDS
        raw = log_std_raw[:m]
        g_log_std = torch.where((raw >= lo) & (raw <= hi), g_u * std[:m] * noise[:m] - k, 0.0)
        g_out = torch.cat([g_u, g_log_std], -1)
        d_heads_w, d_heads_b = torch.mm(g_out.t(), hf[:m]), g_out.sum(0)
        grads_a, _ = trunk_backward(torch.mm(g_out, heads_w), [t[:m] for t in inputs], h[:m], trunk)
        grads = [t for layer in grads_a for t in layer]
        grads += [d_heads_w[:d], d_heads_b[:d], d_heads_w[d:], d_heads_b[d:]]
        grads += [t for layer in grads_c for t in layer]
        if c.auto_alpha:
            # L_alpha = -E[log alpha (log pi(a~|s) + H_target)]
            losses["alpha_loss"] = -(log_alpha * (logp + self.target_entropy)).mean()
            grads.append(-(logp + self.target_entropy).mean().reshape(1))
        return losses, [g.contiguous() for g in grads]

    # -- what a learner saves ----------------------------------------------------------

    def modules(self) -> dict[str, nn.Module]:
        """The networks (and the temperature) whose weights make up the agent."""
        return {"actor": self.actor, "critic": self.critic, "critic_target": self.critic_target,
                "temperature": self.temperature}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"sac": self.optimizer}

    def state(self) -> dict[str, Any]:
        """JSON scalars besides the weights: the update count (it paces the target updates)."""
        return {"updates": self.updates}

    def load_state(self, state: dict[str, Any]) -> None:
        updates = state.get("updates", 0)
        if not isinstance(updates, int) or isinstance(updates, bool) or updates < 0:
            raise ValueError(f"updates must be a non-negative integer, got {updates!r}")
        self.updates = updates

    def tensors(self) -> dict[str, torch.Tensor]:
        """Checkpoints only: the replay's filled part and where it writes next."""
        return self.replay.tensors()

    def load_tensors(self, tensors: dict[str, torch.Tensor]) -> None:
        self.replay.load_tensors(tensors)


def sac_losses(agent: SACAgent, batch: dict[str, torch.Tensor], rewards: torch.Tensor | None,
               noise: torch.Tensor) -> dict[str, torch.Tensor]:
    """L_Q, L_pi and L_alpha of one update as the module docstring writes them, for autograd, in
    float32: the reference :meth:`SACAgent.gradients` is held equal to (``noise`` as there)."""
    c, m = agent.config, batch["obs"].shape[0]
    obs, actions, next_obs = batch["obs"], batch["actions"], batch["next_obs"]
    r = (batch["rewards"] if rewards is None else rewards).reshape(-1).float()
    alpha = agent.temperature.alpha
    a_pi, logp = squashed_sample(*agent.actor.distribution(obs), noise[:m])
    with torch.no_grad():
        a_next, logp_next = squashed_sample(*agent.actor.distribution(next_obs), noise[m:])
        q_next = agent.critic_target(next_obs, a_next).amin(0) - alpha * logp_next
        y = r + c.gamma * (~batch["terminated"].bool()).float() * q_next
    critic_loss = 0.5 * (agent.critic(obs, actions) - y).pow(2).mean(1).sum()
    fixed = [(w.detach(), b.detach()) for w, b in agent.critic.params()]
    actor_loss = (alpha * logp - agent.critic(obs, a_pi, fixed).amin(0)).mean()
    alpha_loss = -(agent.temperature.log_alpha * (logp.detach() + agent.target_entropy)).mean()
    return {"critic_loss": critic_loss, "actor_loss": actor_loss, "alpha_loss": alpha_loss}


def metrics_of(metrics: dict[str, torch.Tensor], agent: SACAgent) -> dict[str, float]:
    """What a learner logs of its SAC agent: the last update's scalars and the training episodes."""
    out = {f"policy/{k}": float(v) for k, v in metrics.items()}
    out.update(agent.stats.drain())
    return out


def train_env_reward(task: TaskSpec, frames: int, seed: int = 0, config: SACConfig | None = None,
                     on_round: Callable[[SACAgent, dict[str, torch.Tensor]], None] | None = None) -> SACAgent:
    """Plain SAC on the env's own reward (the check of the core) until ``frames`` env frames:
    rounds of :meth:`SACAgent.round`, ``on_round(agent, metrics)`` after each."""
    agent = SACAgent(task, config, seed)
    while agent.frames < frames:
        metrics = agent.round()
        if on_round is not None:
            on_round(agent, metrics)
    return agent
