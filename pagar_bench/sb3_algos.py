"""The Stable-Baselines3 and sb3-contrib algorithms a fresh agent on a learned reward can be.

What ``pagar-bench retrain --algo`` takes (:func:`pagar_bench.retrain.retrain`); a table of
names, so reading it imports neither torch nor SB3.
"""

from __future__ import annotations

# name -> (module, class, policy, on-policy)
SB3_ALGOS: dict[str, tuple[str, str, str, bool]] = {
    "ppo": ("stable_baselines3", "PPO", "MlpPolicy", True),
    "a2c": ("stable_baselines3", "A2C", "MlpPolicy", True),
    "dqn": ("stable_baselines3", "DQN", "MlpPolicy", False),
    "sac": ("stable_baselines3", "SAC", "MlpPolicy", False),
    "td3": ("stable_baselines3", "TD3", "MlpPolicy", False),
    "ddpg": ("stable_baselines3", "DDPG", "MlpPolicy", False),
    "qrdqn": ("sb3_contrib", "QRDQN", "MlpPolicy", False),
    "trpo": ("sb3_contrib", "TRPO", "MlpPolicy", True),
    "tqc": ("sb3_contrib", "TQC", "MlpPolicy", False),
    "recurrentppo": ("sb3_contrib", "RecurrentPPO", "MlpLstmPolicy", True),
}
