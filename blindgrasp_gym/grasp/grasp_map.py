"""Grasp maps, thesis (3.3), (4.19) and (5.11)."""

from __future__ import annotations

import numpy as np

__all__ = ["skew", "grasp_map", "min_norm_solve"]


def skew(v: np.ndarray) -> np.ndarray:
    """(v)× — the matrix with (v)× w = v × w; (3,) → (3, 3)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def grasp_map(points: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """G = [I … I; (p_1 − p)× … (p_n − p)×], (6, 3n), mapping contact forces (N) to the wrench
    about ``reference`` (m).

    With contact points p_c and the object COM p_o this is the true grasp map (3.3); with the
    fingertip centres p_t and the centroid p_a it is the blind estimate Ĝ of (4.19); with the
    tactile contact points p_c and p_a it is Ĝ of (5.11).
    """
    d = (np.asarray(points, dtype=float) - reference).tolist()
    n = len(d)
    G = np.zeros((6, 3 * n))
    for i, (x, y, z) in enumerate(d):
        c = 3 * i
        G[0, c] = G[1, c + 1] = G[2, c + 2] = 1.0
        G[3, c + 1], G[3, c + 2] = -z, y
        G[4, c], G[4, c + 2] = z, -x
        G[5, c], G[5, c + 1] = -y, x
    return G


def min_norm_solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A† b for a full-row-rank A (the (Pᵀ Ĝ)† u_m of (4.16)): Aᵀ (A Aᵀ)⁻¹ b, cheaper than an SVD
    pseudo-inverse for these 6 × 3n maps."""
    return A.T @ np.linalg.solve(A @ A.T, b)
