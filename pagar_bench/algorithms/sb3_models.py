"""SB3 models that run our networks: what ``.policy`` is for a learner whose policy is a soft-Q.

IQ-Learn's policy is its Q-function's soft-greedy policy. So that a user gets an SB3 model
back (``predict``, ``save``) as from every other learner, these build a ``DQN`` whose policy
samples softmax(Q/alpha) on ``predict(deterministic=False)`` (SB3's DQN would act greedily
there, its epsilon being 0 outside ``learn``) and acts greedily on ``deterministic=True``, and
for Box actions a ``SAC`` model whose actor and single critic are ours. The modules are
shared, never copied. Sampling uses torch's global RNG.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from stable_baselines3 import DQN, SAC
from stable_baselines3.dqn.policies import DQNPolicy, QNetwork

from pagar_bench.errors import PagarBenchError
from pagar_bench.networks import MiniGridFeaturesExtractor, policy_kwargs_for
from pagar_bench.reward import ACTIVATIONS, ContinuousSoftQReward, SoftQReward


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


def make_sac_model(venv, reward: ContinuousSoftQReward, target: ContinuousSoftQReward) -> SAC:
    """An SB3 ``SAC`` whose actor and (single) critic are the reward's modules."""
    hidden = list(reward.hidden)
    kwargs = dict(net_arch={"pi": hidden, "qf": hidden}, activation_fn=ACTIVATIONS[reward.activation], n_critics=1)
    model = SAC("MlpPolicy", venv, buffer_size=1, learning_starts=0, gamma=reward.gamma, policy_kwargs=kwargs,
                device="cpu", verbose=0)
    actor = model.policy.actor
    actor.latent_pi, actor.mu, actor.log_std = reward.actor.latent_pi, reward.actor.mu, reward.actor.log_std
    for critic, source in ((model.policy.critic, reward), (model.policy.critic_target, target)):
        critic.qf0 = source.q_net
        critic.q_networks[0] = source.q_net
    return model


