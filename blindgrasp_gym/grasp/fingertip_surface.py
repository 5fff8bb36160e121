"""Hemispherical fingertip surface parameterisation of thesis §6.5.1.

c_f(a, b) = [−R cos a cos b, R sin a, −R cos a sin b]ᵀ in the fingertip frame ℱ (origin at the
sphere centre, +z out of the fingertip), with the admissible workspace −π/2 < a < π/2,
−π < b < 0 (the hemisphere z > 0). The parameterisation is orthogonal (Assumption 6.4).
"""

from __future__ import annotations

import numpy as np

__all__ = ["surface_point", "surface_coordinates", "surface_margin"]


def surface_point(xi: np.ndarray, radius: float) -> np.ndarray:
    """c_f(ξ) for ξ = (a, b) rad (…, 2) → point in ℱ (…, 3) m."""
    xi = np.asarray(xi, dtype=float)
    a, b = xi[..., 0], xi[..., 1]
    return radius * np.stack([-np.cos(a) * np.cos(b), np.sin(a), -np.cos(a) * np.sin(b)], axis=-1)


def surface_coordinates(p: np.ndarray, radius: float) -> np.ndarray:
    """Inverse of :func:`surface_point`: ξ = (asin(y/R), atan2(−z, −x)) for points ``p`` (…, 3)
    in ℱ (m; projected radially onto the sphere) → (…, 2) rad."""
    p = np.asarray(p, dtype=float)
    nrm = np.linalg.norm(p, axis=-1)
    nrm = np.where(nrm > 0, nrm, 1.0)
    a = np.arcsin(np.clip(p[..., 1] / nrm, -1.0, 1.0))
    b = np.arctan2(-p[..., 2], -p[..., 0])
    return np.stack([a, b], axis=-1)


def surface_margin(xi: np.ndarray) -> np.ndarray:
    """Distance (rad) of ξ from the edge of the workspace −π/2 < a < π/2, −π < b < 0 (§6.5.1);
    negative outside. (…, 2) → (…,)."""
    xi = np.asarray(xi, dtype=float)
    a, b = xi[..., 0], xi[..., 1]
    return np.minimum(np.pi / 2 - np.abs(a), np.minimum(-b, b + np.pi))
