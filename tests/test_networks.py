"""The shared networks: the paper's MiniGrid encoder and the SB3 policy settings."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import DQN, PPO, SAC
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecTransposeImage
from torch import nn

import pagar_bench  # noqa: F401  (registers PAGAR/*)
from pagar_bench.errors import PagarBenchError
from pagar_bench.networks import (
    FlattenEncoder,
    MiniGridEncoder,
    MiniGridFeaturesExtractor,
    make_encoder,
    policy_kwargs_for,
)

torch.set_num_threads(1)

DOORKEY = "PAGAR/DoorKey-5x5-v0"
PENDULUM = "PAGAR/InvertedPendulum-v0"


def test_minigrid_encoder_has_the_papers_layers_and_64_features():
    encoder = MiniGridEncoder()
    convs = [m for m in encoder.modules() if isinstance(m, nn.Conv2d)]
    layers = [(c.in_channels, c.out_channels, c.kernel_size) for c in convs]
    assert layers == [(3, 16, (2, 2)), (16, 32, (2, 2)), (32, 64, (2, 2))]
    assert sum(p.numel() for p in encoder.parameters()) == 208 + 2080 + 8256
    views = torch.randint(0, 11, (5, 7, 7, 3), dtype=torch.uint8)
    assert encoder(views).shape == (5, 64)


def test_make_encoder_picks_the_view_encoder_or_a_flatten():
    encoder, dim = make_encoder(gym.make(DOORKEY).observation_space)
    assert isinstance(encoder, MiniGridEncoder) and dim == 64
    encoder, dim = make_encoder(gym.spaces.Box(-1, 1, (2, 3)))
    assert isinstance(encoder, FlattenEncoder) and dim == 6
    assert encoder(torch.ones(4, 2, 3, dtype=torch.float64)).dtype == torch.float32


def test_ppo_on_minigrid_gets_the_encoder_and_64_tanh_heads_without_image_scaling():
    env = make_vec_env(DOORKEY, n_envs=1, seed=0)
    policy_kwargs = policy_kwargs_for(env.observation_space, PPO)
    model = PPO("MlpPolicy", env, policy_kwargs=policy_kwargs, n_steps=8, batch_size=8, device="cpu")
    assert not isinstance(model.get_env(), VecTransposeImage)  # symbols stay channels-last
    extractor = model.policy.features_extractor
    assert isinstance(extractor, MiniGridFeaturesExtractor) and extractor.features_dim == 64
    pi = model.policy.mlp_extractor.policy_net
    assert [type(m) for m in pi] == [nn.Linear, nn.Tanh] and pi[0].out_features == 64
    obs = torch.as_tensor(env.reset())
    # normalize_images=False: the policy sees the raw symbols, not symbols / 255
    torch.testing.assert_close(model.policy.extract_features(obs, extractor), extractor.encoder(obs))


def test_policy_kwargs_give_the_mujoco_mlp_for_flat_boxes():
    space = gym.make(PENDULUM).observation_space
    assert policy_kwargs_for(space, "PPO")["net_arch"] == {"pi": [100, 100], "vf": [100, 100]}
    assert policy_kwargs_for(space, SAC)["net_arch"] == {"pi": [100, 100], "qf": [100, 100]}
    assert policy_kwargs_for(space, "QR-DQN")["net_arch"] == [100, 100]
    assert policy_kwargs_for(space)["activation_fn"] is nn.Tanh
    assert "features_extractor_class" not in policy_kwargs_for(space)


def test_dqn_on_minigrid_builds_with_the_policy_kwargs():
    env = make_vec_env(DOORKEY, n_envs=1, seed=0)
    model = DQN("MlpPolicy", env, policy_kwargs=policy_kwargs_for(env.observation_space, DQN), device="cpu")
    q = model.q_net(torch.as_tensor(np.asarray(env.reset())))
    assert q.shape == (1, 7)


def test_policy_kwargs_refuse_an_unknown_algorithm():
    with pytest.raises(PagarBenchError, match="unknown algorithm 'ARS'"):
        policy_kwargs_for(gym.make(PENDULUM).observation_space, "ARS")
