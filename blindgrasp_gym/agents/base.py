"""The policy contract shared by every baseline controller.

Stable-Baselines3's ``predict(observation, state, episode_start, deterministic) -> (action,
state)`` so anything that runs an SB3 model runs these, plus ``reset()`` for controller state
(integrators, observers). Controllers read only the observation and a *nominal* hand model;
``privileged = True`` marks one that also needs ``info`` (none here).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    import gymnasium as gym

__all__ = ["Policy"]


class Policy(ABC):
    """Base class: subclasses implement :meth:`act` (observation (N,) → torque (m,) N·m)."""

    privileged = False

    def __init__(self, env: gym.Env) -> None:
        base: Any = env.unwrapped     # a BlindGrasp env: duck-typed, checked below
        if not hasattr(base, "obs_layout"):
            raise TypeError(f"{type(self).__name__} needs a BlindGrasp environment, got "
                            f"{type(base).__name__}")
        self.layout = base.obs_layout
        self.hand = base.hand
        self.u_max = float(base.u_max)
        self.control_dt = float(base.control_dt)
        self.n_joints = int(base.n_joints)
        self.obs_size = int(base.observation_space.shape[0])

    def reset(self) -> None:
        """Clear controller state at the start of an episode."""

    def seed_episode(self, seed: int | None) -> None:
        """Called by the runners (``evaluate``, the benchmarks) at each episode's start with the
        episode's seed, after :meth:`reset`. Stochastic policies draw that episode's actions
        from it, so N seeded episodes are N different trajectories; deterministic ones ignore
        it."""

    @abstractmethod
    def act(self, obs: np.ndarray) -> np.ndarray:
        """Joint torques (m,) in N·m for one observation."""

    def predict(self, observation: ArrayLike, state: tuple[np.ndarray, ...] | None = None,
                episode_start: np.ndarray | None = None, deterministic: bool = True
                ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        obs = np.asarray(observation, dtype=float)
        if obs.shape != (self.obs_size,):
            raise ValueError(f"{type(self).__name__}.predict expects one observation of shape "
                             f"({self.obs_size},), got {obs.shape}; run one env per policy")
        if episode_start is not None and bool(np.any(episode_start)):
            self.reset()
        u = self.act(obs)
        return np.clip(u, -self.u_max, self.u_max).astype(np.float32), state
