"""Named observations: the flat BlindGrasp vector as a ``Dict`` space, one key per layout entry."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

__all__ = ["ObservationDict"]


class ObservationDict(gym.ObservationWrapper):
    """``obs["q"]``, ``obs["f0/force"]``, … instead of slices of a flat vector.

    Works with SB3's ``MultiInputPolicy``. The keys and widths are the env's ``obs_layout``.
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        layout = getattr(env.unwrapped, "obs_layout", None)
        if layout is None:
            raise TypeError("ObservationDict needs a BlindGrasp environment (one with "
                            "`obs_layout`); got " + type(env.unwrapped).__name__)
        self.layout = dict(layout)
        self.observation_space = spaces.Dict({
            k: spaces.Box(-np.inf, np.inf, (s.stop - s.start,), np.float32)
            for k, s in self.layout.items()})

    def observation(self, observation: np.ndarray) -> dict[str, np.ndarray]:
        return {k: np.asarray(observation[s], dtype=np.float32) for k, s in self.layout.items()}
