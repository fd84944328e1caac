"""The MiniGrid observation the paper's agents see: the 7x7x3 symbolic egocentric view."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from minigrid.core.constants import COLOR_TO_IDX, OBJECT_TO_IDX, STATE_TO_IDX

# Tight bounds per channel (object type, colour, state): the view holds symbols, not
# pixels, so SB3 must not treat it as an image and divide it by 255.
VIEW_HIGH = np.array(
    [max(OBJECT_TO_IDX.values()), max(COLOR_TO_IDX.values()), max(STATE_TO_IDX.values())],
    dtype=np.uint8,
)


def view_space(view_size: int = 7) -> spaces.Box:
    """The observation space of the egocentric view."""
    high = np.broadcast_to(VIEW_HIGH, (view_size, view_size, 3)).copy()
    return spaces.Box(low=0, high=high, dtype=np.uint8)


class EgocentricView(gym.ObservationWrapper):
    """Replaces MiniGrid's dict observation with its ``image``: the symbolic egocentric view."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.observation_space = view_space(env.unwrapped.agent_view_size)

    def observation(self, observation):
        return observation["image"]
