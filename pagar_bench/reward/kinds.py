"""The kinds of learned reward (``REWARD_KINDS``; loading looks the name up and imports nothing).

- ``"state-action"`` (:class:`StateActionReward`): the GAIL/VAIL discriminator, the reward
  read off its logit;
- ``"state"`` (:class:`StateReward`): r(s), f-IRL's;
- ``"soft-q"`` (:class:`SoftQReward`): IQ-Learn's implicit reward
  r(s, a, s') = Q(s, a) - gamma (1 - terminated) V(s'), discrete actions;
- ``"soft-q-continuous"`` (:class:`ContinuousSoftQReward`): the same for Box actions, with
  V(s') from IQ-Learn's SAC actor;
- ``"airl"`` (:class:`AIRLReward`): AIRL's state-only g(s) and shaping h(s), read as g or as
  the shaped f(s, a, s') = g(s) + gamma (1 - terminated) h(s') - h(s);
- ``"ensemble"`` (:class:`EnsembleReward`): the mean of snapshots of one base kind.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from torch import nn

from pagar_bench.errors import PagarBenchError
from pagar_bench.networks import MLP
from pagar_bench.reward.base import (ACTIVATIONS, REWARD_KINDS, TRANSFORMS, LearnedReward, register_kind,
                                     reward_from_logits)
from pagar_bench.reward.card import ENSEMBLE_KIND, MAX_ENSEMBLE_MEMBERS, check_alpha, check_bool, check_choice
from pagar_bench.validation import is_int


@register_kind
class StateActionReward(LearnedReward):
    """GAIL/VAIL discriminator D(s, a) = sigmoid(logit) = P(agent | s, a); the reward is read off the logit.

    ``encoder(s)`` concatenated with the action (one-hot when discrete) goes through an MLP to
    the logit. Train :meth:`logits` with BCE, agent label 1 and expert label 0.

    With ``bottleneck=k`` (VAIL) the MLP outputs the mean and log-variance of a k-dim code
    z (:meth:`encode`) and a linear layer scores z (:meth:`discriminate`); the reward uses
    the mean. ``vail_head="categorical"`` (the PAGAR authors' VAIL) scores z with an
    MLP(k -> 64 tanh -> n_actions) instead and D = softmax(.)[a], a categorical D over the
    Discrete actions. ``action_encoding="index"`` feeds a Discrete action to the MLP as its
    index, one float column (the authors' discriminators), not one-hot.

    Args:
        hidden: hidden sizes (default: 64 for MiniGrid views, 100, 100 for flat Boxes).
        activation: ``"tanh"`` (the paper's), ``"relu"`` or ``"elu"``.
        transform: one of ``TRANSFORMS`` (see :func:`reward_from_logits`): the reading it is
            trained under, saved in its card (``trained_transform``); ``transform`` is the
            reading it is served in now (:meth:`read_as`, or set it).
        bottleneck: VAIL's latent size, or ``None`` for GAIL.
        vail_head: ``"linear"`` or ``"categorical"`` (see above; with a bottleneck only).
        action_encoding: ``"one-hot"`` or ``"index"`` (Discrete actions; see above).
        **common: see :class:`LearnedReward`.
    """

    kind = "state-action"
    READINGS = TRANSFORMS
    VAIL_HEADS = ("linear", "categorical")
    ACTION_ENCODINGS = ("one-hot", "index")

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        *,
        hidden: Sequence[int] | None = None,
        activation: str = "tanh",
        transform: str = "log(1-D)-log(D)",
        bottleneck: int | None = None,
        vail_head: str = "linear",
        action_encoding: str = "one-hot",
        **common: Any,
    ):
        super().__init__(observation_space, action_space, **common)
        self._set_network_options(hidden, activation)
        self.transform = check_choice("transform", transform, TRANSFORMS)
        self.trained_transform = self.transform  # what the card says; ``transform`` may be read another way
        if bottleneck is not None and not (is_int(bottleneck) and bottleneck > 0):
            raise PagarBenchError(f"bottleneck must be a positive integer or None, got {bottleneck!r}")
        self.bottleneck = bottleneck
        self.vail_head = check_choice("vail_head", vail_head, self.VAIL_HEADS)
        self.action_encoding = check_choice("action_encoding", action_encoding, self.ACTION_ENCODINGS)
        discrete = isinstance(action_space, spaces.Discrete)
        if self.vail_head == "categorical" and (bottleneck is None or not discrete):
            raise PagarBenchError("vail_head='categorical' needs a bottleneck (VAIL) and Discrete actions")
        if self.action_encoding == "index" and not discrete:
            raise PagarBenchError("action_encoding='index' is for Discrete actions")
        in_dim = self.feature_dim + (1 if self.action_encoding == "index" else self._action_dim())
        out_dim = 1 if bottleneck is None else 2 * bottleneck
        self.trunk = MLP(in_dim, self.hidden, out_dim, ACTIVATIONS[activation])
        if bottleneck is None:
            self.head = None
        elif self.vail_head == "categorical":
            self.head = MLP(bottleneck, (64,), int(action_space.n), nn.Tanh)
        else:
            self.head = nn.Linear(bottleneck, 1)

    def architecture(self) -> dict[str, Any]:
        return {
            "hidden": list(self.hidden),
            "activation": self.activation,
            "transform": self.trained_transform,
            "bottleneck": self.bottleneck,
            # only where set: the cards of the rewards made before they existed are as they were
            **({"vail_head": self.vail_head} if self.vail_head != "linear" else {}),
            **({"action_encoding": self.action_encoding} if self.action_encoding != "one-hot" else {}),
        }

    def encode_actions(self, actions: torch.Tensor) -> torch.Tensor:
        """The action features: :meth:`LearnedReward.encode_actions`, or a Discrete action's index
        as one float column (``action_encoding="index"``)."""
        if self.action_encoding == "index":
            return self._action_index(actions).float().unsqueeze(1)
        return super().encode_actions(actions)

    @property
    def reading(self) -> str:
        return self.transform

    def read_as(self, reading: str) -> None:
        self.transform = check_choice("reading", reading, TRANSFORMS)

    def encode(self, obs: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """VAIL's encoder E(z | s, a): mean and log-variance, each ``(batch, bottleneck)``."""
        if self.bottleneck is None:
            raise PagarBenchError("encode: this discriminator has no bottleneck (build it with bottleneck=k for VAIL)")
        out = self.trunk(torch.cat([self.features(obs), self.encode_actions(actions)], 1))
        return out[:, : self.bottleneck], out[:, self.bottleneck :]

    def discriminate(self, z: torch.Tensor, actions: torch.Tensor | None = None) -> torch.Tensor:
        """VAIL's discriminator on codes z: logits ``(batch,)``. The categorical head needs the
        ``actions``: D = softmax(h)[a], so logit = log D - log(1 - D) = h_a - logsumexp_{b != a} h_b."""
        if self.head is None:
            raise PagarBenchError(
                "discriminate: this discriminator has no bottleneck (build it with bottleneck=k for VAIL)"
            )
        if self.vail_head == "linear":
            return self.head(z).squeeze(-1)
        if actions is None:
            raise PagarBenchError("discriminate: the categorical head scores the action taken: pass actions")
        h = self.head(z)
        index = self._action_index(actions)[:, None]
        own = h.gather(1, index).squeeze(1)
        others = torch.logsumexp(h.scatter(1, index, float("-inf")), dim=1)
        return own - others

    def logits(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Discriminator logits ``(batch,)``, sigmoid(logit) = P(agent); VAIL uses the code's mean."""
        if self.bottleneck is not None:
            mean, _ = self.encode(obs, actions)
            return self.discriminate(mean, actions)
        return self.trunk(torch.cat([self.features(obs), self.encode_actions(actions)], 1)).squeeze(-1)

    def raw_reward(self, obs, actions, next_obs, terminated):
        return reward_from_logits(self.logits(obs, actions), self.transform)


@register_kind
class StateReward(LearnedReward):
    """A state-only reward r(s) (f-IRL): ``encoder(s)`` through an MLP to a scalar.

    Args:
        hidden: hidden sizes (default: 64 for MiniGrid views, 100, 100 for flat Boxes).
        activation: ``"tanh"``, ``"relu"`` or ``"elu"``.
        use_next_obs: score the state reached, r(s'), instead of the state left, r(s).
        **common: see :class:`LearnedReward`.
    """

    kind = "state"

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        *,
        hidden: Sequence[int] | None = None,
        activation: str = "tanh",
        use_next_obs: bool = False,
        **common: Any,
    ):
        super().__init__(observation_space, action_space, **common)
        self._set_network_options(hidden, activation)
        self.use_next_obs = check_bool("use_next_obs", use_next_obs)
        self.net = MLP(self.feature_dim, self.hidden, 1, ACTIVATIONS[activation])

    def architecture(self) -> dict[str, Any]:
        return {"hidden": list(self.hidden), "activation": self.activation, "use_next_obs": self.use_next_obs}

    def state_reward(self, obs: torch.Tensor) -> torch.Tensor:
        """r(s) of a batch of states, unclamped, ``(batch,)``."""
        return self.net(self.features(obs)).squeeze(-1)

    def raw_reward(self, obs, actions, next_obs, terminated):
        if self.use_next_obs:
            if next_obs is None:
                raise PagarBenchError("this state reward scores r(s'): pass next_obs")
            return self.state_reward(next_obs)
        return self.state_reward(obs)


def inverse_soft_bellman(q: torch.Tensor, next_value: torch.Tensor, terminated: torch.Tensor | None,
                         gamma: float) -> torch.Tensor:
    """r = Q(s, a) - gamma (1 - d) V(s'): IQ-Learn's inverse soft-Bellman operator, ``(batch,)``."""
    done = torch.zeros_like(q) if terminated is None else terminated.to(q.dtype).reshape(q.shape)
    return q - gamma * (1.0 - done) * next_value


@register_kind
class SoftQReward(LearnedReward):
    """IQ-Learn's implicit reward r(s, a, s') = Q(s, a) - gamma (1 - terminated) V(s').

    Discrete actions: V(s) = alpha logsumexp(Q(s, .) / alpha). For Box actions, V comes from
    IQ-Learn's SAC actor: see :class:`ContinuousSoftQReward` (``"soft-q-continuous"``).
    ``terminated`` is true termination only; time-limit truncation bootstraps V(s'). After a
    termination r = Q(s, a): whatever value the learner gave the absorbing state (IQ-Learn
    0, LS-IQ's treatment r_min / (1 - gamma)) is inside Q, so an agent that stops there
    receives it at its last step.

    Args:
        hidden: hidden sizes of the Q network (default: 64 for MiniGrid views, 100, 100 otherwise).
        activation: ``"tanh"``, ``"relu"`` or ``"elu"``.
        alpha: entropy temperature of the soft value.
        **common: see :class:`LearnedReward`; ``gamma`` is the soft-Bellman discount.
    """

    kind = "soft-q"

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        *,
        hidden: Sequence[int] | None = None,
        activation: str = "tanh",
        alpha: float = 0.01,
        **common: Any,
    ):
        if not isinstance(action_space, spaces.Discrete):
            raise PagarBenchError(
                f"the soft-q reward takes Discrete actions, got {action_space!r}; "
                "for Box actions use the 'soft-q-continuous' kind"
            )
        super().__init__(observation_space, action_space, **common)
        check_alpha(alpha)
        self._set_network_options(hidden, activation)
        self.alpha = float(alpha)
        self.q_net = MLP(self.feature_dim, self.hidden, int(action_space.n), ACTIVATIONS[activation])

    def architecture(self) -> dict[str, Any]:
        return {"hidden": list(self.hidden), "activation": self.activation, "alpha": self.alpha}

    def q_values(self, obs: torch.Tensor) -> torch.Tensor:
        """Q(s, .) for every action, ``(batch, n_actions)``."""
        return self.q_net(self.features(obs))

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        """Soft value V(s) = alpha logsumexp(Q(s, .) / alpha), ``(batch,)``."""
        return self.alpha * torch.logsumexp(self.q_values(obs) / self.alpha, dim=-1)

    def raw_reward(self, obs, actions, next_obs, terminated):
        if next_obs is None:
            raise PagarBenchError("the soft-q reward r(s, a, s') needs next_obs")
        q = self.q_values(obs).gather(1, self._action_index(actions)[:, None]).squeeze(1)
        return inverse_soft_bellman(q, self.value(next_obs), terminated, self.gamma)


#: log-std bounds of :class:`SquashedGaussianActor`: Stable-Baselines3's SAC, whose actor can share its weights.
LOG_STD_BOUNDS = (-20.0, 2.0)


class SquashedGaussianActor(nn.Module):
    """SAC's tanh-Gaussian policy on features: a = tanh(u), u ~ N(mu(h), exp(log_std(h))), a in [-1, 1]^d.

    Laid out like Stable-Baselines3's SAC ``Actor`` (``latent_pi``, ``mu``, ``log_std``, log-std
    clamped to :data:`LOG_STD_BOUNDS`), so an SB3 ``SAC`` model can run these very modules.

    Args:
        in_dim: input features.
        hidden: hidden sizes of the trunk ``latent_pi``.
        action_dim: action dimensions.
        activation: module class between layers.
    """

    def __init__(self, in_dim: int, hidden: Sequence[int], action_dim: int, activation: type[nn.Module]):
        super().__init__()
        self.latent_pi = MLP(in_dim, hidden, None, activation)
        self.mu = nn.Linear(self.latent_pi.out_dim, action_dim)
        self.log_std = nn.Linear(self.latent_pi.out_dim, action_dim)

    def distribution(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and clamped log-std of the pre-squash Gaussian, each ``(batch, action_dim)``."""
        h = self.latent_pi(features)
        return self.mu(h), self.log_std(h).clamp(*LOG_STD_BOUNDS)

    def sample(self, features: torch.Tensor, noise: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Reparameterised actions in [-1, 1] and their log-probabilities.

        ``noise``: standard-normal draws broadcastable against ``(batch, action_dim)`` (e.g.
        ``(k, 1, action_dim)`` for k actions per state); fresh ones when ``None``.
        """
        mu, log_std = self.distribution(features)
        if noise is None:
            noise = torch.randn_like(mu)
        u = mu + log_std.exp() * noise
        action = torch.tanh(u)
        # log pi(a|s) = log N(u; mu, std) - sum_i log(1 - tanh(u_i)^2)  (change of variables)
        log_prob = torch.distributions.Normal(mu, log_std.exp()).log_prob(u).sum(-1)
        log_prob = log_prob - torch.log(1.0 - action.pow(2) + 1e-6).sum(-1)
        return action, log_prob

    def mode(self, features: torch.Tensor) -> torch.Tensor:
        """The deterministic action tanh(mu), ``(batch, action_dim)``."""
        return torch.tanh(self.distribution(features)[0])


@register_kind
class ContinuousSoftQReward(LearnedReward):
    """IQ-Learn's implicit reward for Box actions: r(s, a, s') = Q(s, a) - gamma (1 - terminated) V(s').

    Holds the critic Q(s, a) and the SAC actor pi that defines the soft value
    V(s) = E_{a~pi}[Q(s, a) - alpha log pi(a|s)]. Q and pi work on actions rescaled to
    [-1, 1] (:meth:`normalise_actions`); :meth:`reward` takes the env's own actions. To
    make the reward a deterministic function of (s, a, s'), :meth:`value` averages
    ``value_samples`` actions drawn with fixed standard-normal noise (the same for every
    state, so a transition scores the same in any batch).

    Args:
        hidden: hidden sizes of Q and of the actor's trunk (default: 100, 100).
        activation: ``"relu"`` (SAC's and IQ-Learn's), ``"tanh"`` or ``"elu"``.
        alpha: entropy temperature of the soft value.
        value_samples: actions per state in :meth:`value`.
        **common: see :class:`LearnedReward`; ``gamma`` is the soft-Bellman discount.
    """

    kind = "soft-q-continuous"

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        *,
        hidden: Sequence[int] | None = None,
        activation: str = "relu",
        alpha: float = 0.01,
        value_samples: int = 16,
        **common: Any,
    ):
        if not isinstance(action_space, spaces.Box) or not (
            np.all(np.isfinite(action_space.low)) and np.all(np.isfinite(action_space.high))
        ):
            raise PagarBenchError(
                f"the soft-q-continuous reward takes bounded Box actions, got {action_space!r}; "
                "for Discrete actions use the 'soft-q' reward"
            )
        super().__init__(observation_space, action_space, **common)
        check_alpha(alpha)
        if not (is_int(value_samples) and value_samples > 0):
            raise PagarBenchError(f"value_samples must be a positive integer, got {value_samples!r}")
        self._set_network_options(hidden, activation)
        self.alpha = float(alpha)
        self.value_samples = value_samples
        act_dim = self._action_dim()
        self.q_net = MLP(self.feature_dim + act_dim, self.hidden, 1, ACTIVATIONS[activation])
        self.actor = SquashedGaussianActor(self.feature_dim, self.hidden, act_dim, ACTIVATIONS[activation])
        # derived from the space and a fixed seed, so not saved with the weights
        low = torch.as_tensor(action_space.low, dtype=torch.float32).reshape(-1)
        high = torch.as_tensor(action_space.high, dtype=torch.float32).reshape(-1)
        self.register_buffer("action_low", low, persistent=False)
        self.register_buffer("action_high", high, persistent=False)
        noise = torch.randn(value_samples, 1, act_dim, generator=torch.Generator().manual_seed(0))
        self.register_buffer("value_noise", noise, persistent=False)

    def architecture(self) -> dict[str, Any]:
        return {"hidden": list(self.hidden), "activation": self.activation, "alpha": self.alpha,
                "value_samples": self.value_samples}

    def normalise_actions(self, actions: torch.Tensor) -> torch.Tensor:
        """Env actions mapped affinely from [low, high] to [-1, 1] (clipped), ``(batch, action_dim)``."""
        a = actions.float().reshape(actions.shape[0], -1)
        return (2.0 * (a - self.action_low) / (self.action_high - self.action_low) - 1.0).clamp(-1.0, 1.0)

    def env_actions(self, actions: torch.Tensor) -> torch.Tensor:
        """Actions in [-1, 1] mapped back to the env's [low, high] (SB3's ``unscale_action``)."""
        a = self.action_low + 0.5 * (actions + 1.0) * (self.action_high - self.action_low)
        return a.reshape(actions.shape[0], *self.action_space.shape)

    def q_of_features(self, features: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Q on encoder features and [-1, 1] actions; leading dims broadcast, shape ``(..., )``."""
        features = features.expand(*actions.shape[:-1], features.shape[-1])
        return self.q_net(torch.cat([features, actions], -1)).squeeze(-1)

    def q_value(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Q(s, a) for actions in [-1, 1], ``(batch,)``."""
        return self.q_of_features(self.features(obs), actions)

    def sample_actions(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Fresh actions a ~ pi(.|s) in [-1, 1] and log pi(a|s)."""
        return self.actor.sample(self.features(obs))

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        """Soft value V(s) = mean_k [Q(s, a_k) - alpha log pi(a_k|s)], a_k from the fixed noise, ``(batch,)``."""
        f = self.features(obs)
        actions, log_prob = self.actor.sample(f, self.value_noise)
        return (self.q_of_features(f, actions) - self.alpha * log_prob).mean(0)

    def raw_reward(self, obs, actions, next_obs, terminated):
        if next_obs is None:
            raise PagarBenchError("the soft-q-continuous reward r(s, a, s') needs next_obs")
        q = self.q_value(obs, self.normalise_actions(actions))
        return inverse_soft_bellman(q, self.value(next_obs), terminated, self.gamma)




@register_kind
class AIRLReward(LearnedReward):
    """AIRL's reward (Fu, Luo & Levine, 2018): a state-only g(s) and a shaping term h(s).

    Its discriminator (:class:`pagar_bench.algorithms.irl.AIRLObjective`) reads the shaped

        f(s, a, s') = g(s) + gamma (1 - terminated) h(s') - h(s)

    (:meth:`shaped`); ``terminated`` is true termination only, so a terminal transition drops
    h(s'). The reward has two readings (``READINGS``): ``"f"``, the shaped f, as it was trained
    (a fresh reward reads so), and ``"g"``, g(s) alone, which depends on neither the action nor
    the next state (the disentangled reward AIRL exports; the learners recommend it, ``serve_as``).
    g and h are two MLP heads on one encoder of the state.

    Args:
        hidden: hidden sizes of each head (default: 64 for MiniGrid views, 100, 100 for flat Boxes).
        activation: ``"tanh"`` (the paper's), ``"relu"`` or ``"elu"``.
        shaping: with h (default); False: no h, f = g(s).
        **common: see :class:`LearnedReward`; ``gamma`` is f's discount.
    """

    kind = "airl"
    READINGS = ("g", "f")

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        *,
        hidden: Sequence[int] | None = None,
        activation: str = "tanh",
        shaping: bool = True,
        **common: Any,
    ):
        super().__init__(observation_space, action_space, **common)
        self._set_network_options(hidden, activation)
        self.shaping = check_bool("shaping", shaping)
        self.g_net = MLP(self.feature_dim, self.hidden, 1, ACTIVATIONS[activation])
        self.h_net = MLP(self.feature_dim, self.hidden, 1, ACTIVATIONS[activation]) if shaping else None
        self._reading = "f"

    def architecture(self) -> dict[str, Any]:
        return {"hidden": list(self.hidden), "activation": self.activation, "shaping": self.shaping}

    @property
    def reading(self) -> str:
        return self._reading

    def read_as(self, reading: str) -> None:
        self._reading = check_choice("reading", reading, self.READINGS)

    def g(self, obs: torch.Tensor) -> torch.Tensor:
        """g(s) of a batch of states, unclamped, ``(batch,)``."""
        return self.g_net(self.features(obs)).squeeze(-1)

    def h(self, obs: torch.Tensor) -> torch.Tensor:
        """The shaping term h(s), ``(batch,)`` (0 without ``shaping``)."""
        if self.h_net is None:
            return torch.zeros(obs.shape[0], device=obs.device)
        return self.h_net(self.features(obs)).squeeze(-1)

    def shaped(self, obs: torch.Tensor, next_obs: torch.Tensor | None, terminated: torch.Tensor | None
               ) -> torch.Tensor:
        """f(s, a, s') = g(s) + gamma (1 - terminated) h(s') - h(s), unclamped, ``(batch,)``: one
        pass of the encoder over s and s'."""
        if self.h_net is None:
            return self.g(obs)
        if next_obs is None:
            raise PagarBenchError("the shaped AIRL reward f = g(s) + gamma (1 - d) h(s') - h(s) needs next_obs")
        n = obs.shape[0]
        features = self.features(torch.cat([obs, next_obs.to(obs.dtype)]))
        g = self.g_net(features[:n]).squeeze(-1)
        h = self.h_net(features).squeeze(-1)
        done = torch.zeros_like(g) if terminated is None else terminated.to(g.dtype).reshape(n)
        return g + self.gamma * (1.0 - done) * h[n:] - h[:n]

    def raw_reward(self, obs, actions, next_obs, terminated):
        if self._reading == "g":
            return self.g(obs)
        return self.shaped(obs, next_obs, terminated)


@register_kind
class EnsembleReward(LearnedReward):
    """The mean of ``members`` rewards of one kind (``base_kind``, built from ``base_architecture``):
    snapshots of a reward taken as it trained (a learner's ``reward_ensemble``).

    Each member reads its own observations (its encoder and normalisation are its own); the
    reward of a transition is the mean of the members' rewards, each finite and clamped as a
    member alone would serve it. The readings are the base kind's (``READINGS``, ``read_as``
    reads every member so). :meth:`of_states` builds one from a reward and state dicts.

    Args:
        base_kind: a registered kind other than ``"ensemble"``.
        base_architecture: that kind's architecture (its ``architecture()``).
        members: how many, 1 to ``MAX_ENSEMBLE_MEMBERS``.
        **common: see :class:`LearnedReward`; every member gets them (``serve_as`` aside).
    """

    kind = ENSEMBLE_KIND

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        *,
        base_kind: str,
        base_architecture: dict[str, Any],
        members: int,
        **common: Any,
    ):
        if not isinstance(base_kind, str) or base_kind not in REWARD_KINDS or base_kind == ENSEMBLE_KIND:
            known = ", ".join(sorted(k for k in REWARD_KINDS if k != ENSEMBLE_KIND))
            raise PagarBenchError(f"an ensemble's base_kind must be one of {known}; got {base_kind!r}")
        if not (is_int(members) and 1 <= members <= MAX_ENSEMBLE_MEMBERS):
            raise PagarBenchError(f"an ensemble has 1 to {MAX_ENSEMBLE_MEMBERS} members, got {members!r}")
        if not isinstance(base_architecture, dict):
            raise PagarBenchError(f"base_architecture must be a dict, got {type(base_architecture).__name__}")
        serve_as = common.pop("serve_as", None)
        normalize_obs = common.pop("normalize_obs", False)
        base = REWARD_KINDS[base_kind]
        # the members hold the networks and statistics; the ensemble itself has neither
        super().__init__(observation_space, action_space, **common)
        del self.encoder
        self.normalize_obs = normalize_obs
        self.members = nn.ModuleList(base(observation_space, action_space, **base_architecture,
                                          normalize_obs=normalize_obs, **common) for _ in range(members))
        self.base_kind = base_kind
        self.READINGS = base.READINGS  # type: ignore[misc]  # the base kind's, for this instance
        self.serve_as = serve_as

    @classmethod
    def of_states(cls, reward: LearnedReward, states: Sequence[dict[str, torch.Tensor]]) -> "EnsembleReward":
        """An ensemble of ``reward``'s kind, architecture and settings (``serve_as`` included)
        whose members hold ``states`` (state dicts of ``reward``)."""
        common = {"normalize_obs": reward.normalize_obs, "clip": reward.clip, "gamma": reward.gamma,
                  "algorithm": reward.algorithm, "task": reward.task, "serve_as": reward.serve_as}
        ensemble = cls(reward.observation_space, reward.action_space, base_kind=reward.kind,
                       base_architecture=reward.architecture(), members=len(states), **common)
        for member, state in zip(ensemble.members, states):
            member.load_state_dict(state, strict=True)
        return ensemble.to(reward._device())

    def architecture(self) -> dict[str, Any]:
        return {"base_kind": self.base_kind, "base_architecture": self.members[0].architecture(),
                "members": len(self.members)}

    @property
    def reading(self) -> str:
        return self.members[0].reading

    def read_as(self, reading: str) -> None:
        for member in self.members:
            member.read_as(reading)

    def _device(self) -> torch.device:
        return next(self.members.parameters()).device

    def update_obs_stats(self, obs) -> None:
        raise PagarBenchError("an ensemble's members keep their own observation statistics; update a member's")

    def raw_reward(self, obs, actions, next_obs, terminated):
        return torch.stack([member(obs, actions, next_obs, terminated) for member in self.members]).mean(0)
