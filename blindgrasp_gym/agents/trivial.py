"""Trivial reference policies for tests and for the safety filter: zero and random torques."""

from __future__ import annotations

import numpy as np

from .base import Policy

__all__ = ["ZeroPolicy", "RandomPolicy"]


class ZeroPolicy(Policy):
    """u = 0."""

    def act(self, obs):
        return np.zeros(self.n_joints)


class RandomPolicy(Policy):
    """u ~ U(−scale·u_max, scale·u_max) per joint, from a seeded generator.

    ``reset()`` does not re-seed: episodes continue one stream. The runners call
    :meth:`seed_episode` with each episode's seed, so an episode's torques depend on its seed
    alone (``seed`` is the stream's seed before any episode seed is given)."""

    def __init__(self, env, *, seed: int | None = 0, scale: float = 1.0):
        super().__init__(env)
        if not 0 < scale <= 1:
            raise ValueError(f"scale must be in (0, 1], got {scale}")
        self.seed, self.scale = seed, float(scale)
        self.rng = np.random.default_rng(seed)

    def seed_episode(self, seed: int | None) -> None:
        self.rng = np.random.default_rng(self.seed if seed is None else seed)

    def act(self, obs):
        return self.rng.uniform(-1, 1, self.n_joints) * self.scale * self.u_max
