"""The networks shared by policies and rewards: the paper's MiniGrid encoder and MLPs.

The same encoder reads the 7x7x3 symbolic egocentric view in the actor, the critic and
the discriminator (the paper's reference settings: ``docs/algorithms/ppo.md``); flat Box
observations (MuJoCo, flattened goal envs) go through 2x100 tanh MLPs. :func:`policy_kwargs_for` hands the
paper's settings to any Stable-Baselines3 algorithm.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from pagar_bench.errors import PagarBenchError, SpaceMismatchError

#: Hidden sizes and activation of the paper's MiniGrid heads (actor, critic, discriminator).
MINIGRID_HIDDEN: tuple[int, ...] = (64,)
#: Hidden sizes of the paper's MuJoCo MLPs.
MUJOCO_HIDDEN: tuple[int, ...] = (100, 100)


class MLP(nn.Sequential):
    """A multi-layer perceptron: ``in_dim -> hidden... -> out_dim`` with ``activation`` between.

    Args:
        in_dim: input features.
        hidden: sizes of the hidden layers (empty: a single linear layer).
        out_dim: output features; ``None`` ends the network on the last hidden layer's
            activation (a feature trunk).
        activation: module class applied after every hidden layer.
    """

    def __init__(
        self,
        in_dim: int,
        hidden: Sequence[int],
        out_dim: int | None = None,
        activation: type[nn.Module] = nn.Tanh,
    ):
        layers: list[nn.Module] = []
        last = in_dim
        for size in hidden:
            layers += [nn.Linear(last, int(size)), activation()]
            last = int(size)
        if out_dim is not None:
            layers.append(nn.Linear(last, out_dim))
            last = out_dim
        super().__init__(*layers)
        self.out_dim = last


class MiniGridEncoder(nn.Module):
    """The paper's encoder of MiniGrid's symbolic egocentric view.

    Conv(3->16, 2x2) ReLU MaxPool(2x2) Conv(16->32, 2x2) ReLU Conv(32->64, 2x2) ReLU, flattened:
    64 features for the 7x7 view. Input: ``(batch, view, view, 3)`` channels-last, as MiniGrid
    and the replay buffers hold it, of any dtype. The values are symbols (object, colour and
    state indices 0..10), so they are cast to float and *not* divided by 255.
    """

    def __init__(self, view_size: int = 7):
        super().__init__()
        if (view_size - 1) // 2 < 3:
            raise PagarBenchError(f"MiniGridEncoder needs a view of at least 7x7, got {view_size}x{view_size}")
        self.view_size = view_size
        self.net = nn.Sequential(
            nn.Conv2d(3, 16, kernel_size=2),
            nn.ReLU(),
            nn.MaxPool2d(2),
            nn.Conv2d(16, 32, kernel_size=2),
            nn.ReLU(),
            nn.Conv2d(32, 64, kernel_size=2),
            nn.ReLU(),
            nn.Flatten(),
        )
        self._channels_last = False
        side = (view_size - 1) // 2 - 2
        self.out_dim = 64 * side * side

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if not self._channels_last:
            # oneDNN's convolutions then take the channels-last input as it comes, without a
            # reorder: about 25% off forward plus backward at these sizes. Done at the first
            # call, after any initialisation (SB3's orthogonal init needs row-major weights).
            self.net.to(memory_format=torch.channels_last)
            self._channels_last = True
        x = obs.float().permute(0, 3, 1, 2)
        if self.out_dim != 64:
            return self.net(x)
        # the 7x7 view: the last convolution sees a 2x2 map and makes one 1x1 output, i.e.
        # it is a linear layer on the flattened map (same weights, same sums), and as such
        # ~15% cheaper than oneDNN's convolution forward plus backward
        net = self.net
        h = net[4](net[3](net[2](net[1](net[0](x)))))
        last = net[5]
        h = h.contiguous().reshape(h.shape[0], -1)
        return torch.relu(torch.nn.functional.linear(h, last.weight.reshape(last.out_channels, -1), last.bias))


class FlattenEncoder(nn.Module):
    """Identity encoder for Box observations: flattens each sample to a float vector."""

    def __init__(self, shape: Sequence[int]):
        super().__init__()
        self.out_dim = int(np.prod(shape)) if len(shape) else 1

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return obs.float().reshape(obs.shape[0], -1)


def is_minigrid_view(observation_space: spaces.Space) -> bool:
    """Whether ``observation_space`` is a MiniGrid symbolic view: a ``(n, n, 3)`` uint8 Box."""
    return (
        isinstance(observation_space, spaces.Box)
        and observation_space.dtype == np.uint8
        and len(observation_space.shape) == 3
        and observation_space.shape[0] == observation_space.shape[1]
        and observation_space.shape[2] == 3
    )


def make_encoder(observation_space: spaces.Space) -> tuple[nn.Module, int]:
    """The encoder for ``observation_space`` and its feature dimension.

    :class:`MiniGridEncoder` for the symbolic view, :class:`FlattenEncoder` for other Boxes.
    """
    if is_minigrid_view(observation_space):
        encoder = MiniGridEncoder(observation_space.shape[0])
        return encoder, encoder.out_dim
    if isinstance(observation_space, spaces.Box):
        flat = FlattenEncoder(observation_space.shape)
        return flat, flat.out_dim
    raise SpaceMismatchError(
        f"no encoder for observation space {observation_space!r}: networks take Box observations; "
        "flatten Dict/Tuple observations with gymnasium.wrappers.FlattenObservation"
    )


class MiniGridFeaturesExtractor(BaseFeaturesExtractor):
    """SB3 features extractor running :class:`MiniGridEncoder` (64 features for the 7x7 view).

    Use with ``normalize_images=False``: :func:`policy_kwargs_for` sets both.
    """

    def __init__(self, observation_space: spaces.Box):
        if not is_minigrid_view(observation_space):
            raise SpaceMismatchError(
                f"MiniGridFeaturesExtractor needs a (n, n, 3) uint8 view, got {observation_space!r}"
            )
        encoder = MiniGridEncoder(observation_space.shape[0])
        super().__init__(observation_space, features_dim=encoder.out_dim)
        self.encoder = encoder

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return self.encoder(observations)


_ON_POLICY = {"ppo", "a2c", "trpo", "recurrentppo", "maskableppo"}
_OFF_POLICY_ACTOR_CRITIC = {"sac", "td3", "ddpg", "tqc", "crossq"}
_VALUE_BASED = {"dqn", "qrdqn"}


def policy_kwargs_for(observation_space: spaces.Space, algorithm: str | type = "PPO") -> dict[str, Any]:
    """SB3 ``policy_kwargs`` with the paper's networks for ``observation_space``.

    MiniGrid view: :class:`MiniGridFeaturesExtractor` then 64-Tanh heads, images not
    normalised. Flat Box: the paper's MuJoCo setting, 2x100 tanh MLPs.

    Args:
        observation_space: the env's observation space.
        algorithm: the SB3 / sb3-contrib algorithm (class or name, e.g. ``"PPO"``, ``SAC``,
            ``"QR-DQN"``); it decides the shape of ``net_arch`` (``pi``/``vf`` heads for
            on-policy actor-critics, ``pi``/``qf`` for SAC/TD3, a list for DQN-likes).
    """
    name = algorithm if isinstance(algorithm, str) else algorithm.__name__
    key = name.lower().replace("-", "").replace("_", "")
    if is_minigrid_view(observation_space):
        hidden = list(MINIGRID_HIDDEN)
        kwargs: dict[str, Any] = {
            "features_extractor_class": MiniGridFeaturesExtractor,
            "normalize_images": False,
        }
    elif isinstance(observation_space, spaces.Box):
        hidden = list(MUJOCO_HIDDEN)
        kwargs = {}
    else:
        raise SpaceMismatchError(
            f"policy_kwargs_for takes Box observations, got {observation_space!r}; "
            "flatten Dict/Tuple observations with gymnasium.wrappers.FlattenObservation"
        )
    if key in _ON_POLICY:
        kwargs["net_arch"] = {"pi": hidden, "vf": list(hidden)}
    elif key in _OFF_POLICY_ACTOR_CRITIC:
        kwargs["net_arch"] = {"pi": hidden, "qf": list(hidden)}
    elif key in _VALUE_BASED:
        kwargs["net_arch"] = hidden
    else:
        known = sorted(_ON_POLICY | _OFF_POLICY_ACTOR_CRITIC | _VALUE_BASED)
        raise PagarBenchError(f"policy_kwargs_for: unknown algorithm {name!r}; known: {', '.join(known)}")
    kwargs["activation_fn"] = nn.Tanh
    return kwargs
