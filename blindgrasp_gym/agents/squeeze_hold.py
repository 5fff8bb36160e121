"""The simplest blind grasp: squeeze towards the fingertip centroid, thesis (4.21).

u = Σ_i Ĵ_t,iᵀ k_f (p_a − p_t,i), with p_t,i and Ĵ_t,i from the nominal hand model at the measured
q (proprioception only). It holds the object but has no manipulation term, so under gravity the
grasp sinks (docs/design.md, 'Physics and contact') — a reference point for everything else.
"""

from __future__ import annotations

import numpy as np

from ..models.nominal import NominalHand
from .base import Policy

__all__ = ["SqueezeHoldPolicy", "centroid_squeeze"]


def centroid_squeeze(p_t: np.ndarray, k_f: float) -> np.ndarray:
    """(4.21) u_f = k_f (p_a − p_t,1, …, p_a − p_t,n): (n, 3) → (n, 3) N."""
    return k_f * (p_t.mean(axis=0) - p_t)


class SqueezeHoldPolicy(Policy):
    """``k_f`` in N/m (default: the hand's value)."""

    def __init__(self, env, k_f: float | None = None):
        super().__init__(env)
        self.nominal = NominalHand(self.hand)
        self.k_f = float(self.hand.squeeze_gain if k_f is None else k_f)

    def act(self, obs):
        self.nominal.update(obs[self.layout["q"]])
        f = centroid_squeeze(self.nominal.tip_positions(), self.k_f)
        return self.nominal.jacobian_transpose_times(f)
