"""The simplest blind grasp: squeeze towards the fingertip centroid, thesis (4.21).

u = Σ_i Ĵ_t,iᵀ k_f (p_a − p_t,i), with p_t,i and Ĵ_t,i from the nominal hand model at the measured
q (proprioception only). It holds the object but has no manipulation term, so under gravity the
object sags (DESIGN.md §3) — a reference point for everything else.
"""

from __future__ import annotations

import numpy as np

from ..models.nominal import NominalHand

__all__ = ["SqueezeHoldPolicy"]


class SqueezeHoldPolicy:
    """``predict(obs) -> (u, None)`` with u in N·m. ``k_f`` in N/m (default: the hand's value)."""

    def __init__(self, env, k_f: float | None = None):
        base = env.unwrapped
        self.layout = base.obs_layout
        self.nominal = NominalHand(base.hand)
        self.k_f = float(base.hand.squeeze_gain if k_f is None else k_f)
        self.u_max = base.u_max

    def reset(self) -> None:
        """No internal state."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation, dtype=float)
        q = obs[self.layout["q"]]
        self.nominal.update(q)
        p_t = self.nominal.tip_positions()
        p_a = p_t.mean(axis=0)  # (4.10)
        u = np.zeros(q.shape[0])
        for i in range(p_t.shape[0]):
            u += self.nominal.tip_jacobian(i).T @ (self.k_f * (p_a - p_t[i]))  # (4.21)
        return np.clip(u, -self.u_max, self.u_max).astype(np.float32), state
