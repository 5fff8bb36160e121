"""Trivial reference policies for tests, controls and the safety filter: zero, random and the
constant reset hold torque."""

from __future__ import annotations

import numpy as np

from .base import Policy

__all__ = ["ZeroPolicy", "RandomPolicy", "HoldPolicy"]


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


class HoldPolicy(Policy):
    """The constant torque that held the settled grasp at reset (``info["hold_torque"]``): a
    control for the studies, the "do nothing clever" baseline a claim about a controller must
    beat. Privileged: it reads that one entry of the reset ``info``."""

    privileged = True

    def __init__(self, env):
        super().__init__(env)
        self.u = np.zeros(self.n_joints)
        self._fresh = True

    def reset(self) -> None:
        self._fresh = True

    def observe_info(self, info) -> None:
        if self._fresh and "hold_torque" in info:
            self.u = np.asarray(info["hold_torque"], dtype=float).copy()
            self._fresh = False

    def act(self, obs):
        return self.u
