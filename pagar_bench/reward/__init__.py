"""Learned rewards: r(s, a[, s', done]) learned by an IRL method, saved and loaded without pickle.

A learner builds one of the registered kinds, trains it and hands it over::

    disc = StateActionReward(env.observation_space, env.action_space, algorithm="gail", task=task_id)
    ...  # BCE on disc.logits(obs, actions): agent label 1, expert label 0
    disc.save("runs/gail/reward")
    reward = LearnedReward.load("runs/gail/reward", env=env)   # checks the spaces
    env = LearnedRewardWrapper(env, reward)

:mod:`~pagar_bench.reward.base` is the base class and its files, :mod:`~pagar_bench.reward.kinds`
the kinds, :mod:`~pagar_bench.reward.card` the checks of a saved card. How a reward is read
and served: ``docs/learners.md``.
"""

from pagar_bench.reward.base import (ACTIVATIONS, PICKLE_SUFFIXES, REWARD_KINDS, TRANSFORMS, LearnedReward,
                                     make_reward, register_kind, reward_from_logits)
from pagar_bench.reward.card import CONFIG_FILE, FORMAT, FORMAT_VERSION, MAX_ENSEMBLE_MEMBERS, WEIGHTS_FILE
from pagar_bench.reward.kinds import (LOG_STD_BOUNDS, AIRLReward, ContinuousSoftQReward, EnsembleReward, SoftQReward,
                                      SquashedGaussianActor, StateActionReward, StateReward)

__all__ = ["ACTIVATIONS", "CONFIG_FILE", "FORMAT", "FORMAT_VERSION", "LOG_STD_BOUNDS", "MAX_ENSEMBLE_MEMBERS",
           "PICKLE_SUFFIXES", "REWARD_KINDS", "TRANSFORMS", "WEIGHTS_FILE", "AIRLReward", "ContinuousSoftQReward",
           "EnsembleReward", "LearnedReward", "SoftQReward", "SquashedGaussianActor", "StateActionReward",
           "StateReward", "make_reward", "register_kind", "reward_from_logits"]
