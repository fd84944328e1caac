"""SB3 models that run our networks: what ``.policy`` is for a learner whose policy is not SB3's.

IQ-Learn's policy is its Q-function's soft-greedy policy. So that a user gets an SB3 model
back (``predict``, ``save``) as from every other learner, these build a ``DQN`` whose policy
samples softmax(Q/alpha) on ``predict(deterministic=False)`` (SB3's DQN would act greedily
there, its epsilon being 0 outside ``learn``) and acts greedily on ``deterministic=True``, and
for Box actions a ``SAC`` model whose actor and single critic are ours. A
:class:`pagar_bench.algorithms.sac.SACAgent` gets a ``SAC`` model over its actor, twin critics
and temperature. The modules are shared, never copied. Sampling uses torch's global RNG.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
import torch.nn.functional as F
from stable_baselines3 import DQN, SAC
from stable_baselines3.dqn.policies import DQNPolicy, QNetwork
from torch import nn

from pagar_bench.errors import PagarBenchError
from pagar_bench.networks import MiniGridFeaturesExtractor, policy_kwargs_for
from pagar_bench.reward import ACTIVATIONS, ContinuousSoftQReward, SoftQReward, SquashedGaussianActor


class SoftQNetwork(QNetwork):
    """SB3's DQN Q-network, acting by sampling softmax(Q/alpha) unless ``deterministic``."""

    def __init__(self, *args: Any, alpha: float = 0.01, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.alpha = alpha

    def _predict(self, observation: torch.Tensor, deterministic: bool = True) -> torch.Tensor:
        q = self(observation)
        if deterministic:
            return q.argmax(dim=1).reshape(-1)
        # pi(a|s) = softmax(Q(s, .) / alpha)
        return torch.multinomial(F.softmax(q / self.alpha, dim=1), 1).reshape(-1)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["alpha"] = self.alpha
        return data


class SoftQPolicy(DQNPolicy):
    """DQN policy over :class:`SoftQNetwork`: ``predict(deterministic=False)`` samples softmax(Q/alpha)."""

    def __init__(self, *args: Any, alpha: float = 0.01, **kwargs: Any):
        self._alpha = alpha  # read by make_q_net during DQNPolicy.__init__
        super().__init__(*args, **kwargs)

    def make_q_net(self) -> SoftQNetwork:
        net_args = self._update_features_extractor(self.net_args, features_extractor=None)
        return SoftQNetwork(**net_args, alpha=self._alpha).to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["alpha"] = self._alpha
        return data


def _share_q(q_net: QNetwork, reward: SoftQReward) -> None:
    """Make SB3's Q-network run the reward's encoder and head (the same module objects)."""
    if isinstance(q_net.features_extractor, MiniGridFeaturesExtractor):
        q_net.features_extractor.encoder = reward.encoder
    elif any(True for _ in reward.encoder.parameters()):
        raise PagarBenchError("IQ-Learn: the reward's encoder has weights SB3's features extractor cannot share")
    q_net.q_net = reward.q_net


def make_soft_q_model(venv, reward: SoftQReward, target: SoftQReward, alpha: float) -> DQN:
    """An SB3 ``DQN`` whose Q-network (and target) are the reward's (and target's) modules."""
    kwargs = policy_kwargs_for(venv.observation_space, "DQN")
    kwargs.update(alpha=alpha, net_arch=list(reward.hidden), activation_fn=ACTIVATIONS[reward.activation])
    model = DQN(SoftQPolicy, venv, buffer_size=1, learning_starts=0, gamma=reward.gamma, policy_kwargs=kwargs,
                device="cpu", verbose=0)
    _share_q(model.policy.q_net, reward)
    _share_q(model.policy.q_net_target, target)
    return model


def _sac_with_actor(venv, actor: SquashedGaussianActor, hidden: list[int], activation_fn: type[nn.Module],
                    gamma: float, n_critics: int) -> SAC:
    """An SB3 ``SAC`` of that layout whose actor runs ``actor``'s modules."""
    kwargs = dict(net_arch={"pi": hidden, "qf": hidden}, activation_fn=activation_fn, n_critics=n_critics)
    model = SAC("MlpPolicy", venv, buffer_size=1, learning_starts=0, gamma=gamma, policy_kwargs=kwargs,
                device="cpu", verbose=0)
    sb3_actor = model.policy.actor
    sb3_actor.latent_pi, sb3_actor.mu, sb3_actor.log_std = actor.latent_pi, actor.mu, actor.log_std
    return model


def make_sac_model(venv, reward: ContinuousSoftQReward, target: ContinuousSoftQReward) -> SAC:
    """An SB3 ``SAC`` whose actor and (single) critic are the reward's modules."""
    model = _sac_with_actor(venv, reward.actor, list(reward.hidden), ACTIVATIONS[reward.activation], reward.gamma, 1)
    for critic, source in ((model.policy.critic, reward), (model.policy.critic_target, target)):
        critic.qf0 = source.q_net
        critic.q_networks[0] = source.q_net
    return model


def make_twin_sac_model(venv, actor: SquashedGaussianActor, critic, critic_target, temperature,
                        hidden: Sequence[int], gamma: float) -> SAC:
    """An SB3 ``SAC`` running a :class:`pagar_bench.algorithms.sac.SACAgent`'s modules: its actor,
    its twin critics and their targets (SB3's layers are views of their stacked weights, see
    ``TwinCritic.share_with``) and its temperature (SB3's ``log_ent_coef``)."""
    model = _sac_with_actor(venv, actor, list(hidden), nn.ReLU, gamma, critic.n)
    critic.share_with(model.policy.critic)
    critic_target.share_with(model.policy.critic_target)
    model.log_ent_coef = temperature.log_alpha
    return model


