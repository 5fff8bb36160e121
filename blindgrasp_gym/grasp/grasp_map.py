"""Grasp maps, thesis (3.3), (4.19) and (5.11)."""

from __future__ import annotations

import numpy as np

__all__ = ["skew", "grasp_map"]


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
    points = np.asarray(points, dtype=float)
    n = points.shape[0]
    G = np.zeros((6, 3 * n))
    for i in range(n):
        G[:3, 3 * i:3 * i + 3] = np.eye(3)
        G[3:, 3 * i:3 * i + 3] = skew(points[i] - reference)
    return G
