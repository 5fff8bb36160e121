"""Virtual / task frame of the grasp, thesis (4.10)–(4.12).

The task frame 𝒜 depends on the fingertip positions only (hence on q only): its origin is the
fingertip centroid p_a (4.10) and its axes R_pa come from the fingertip triangle (4.11). The state
x = (p_a, γ_a) uses a local parameterisation γ_a of SO(3) (4.12).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["centroid", "virtual_frame_rotation", "euler_xyz", "rotation_from_euler_xyz",
           "task_state"]


def centroid(p_t: np.ndarray) -> np.ndarray:
    """(4.10) p_a = (1/n) Σ p_t,i. ``p_t``: (n, 3) fingertip points (m) → (3,)."""
    return np.mean(p_t, axis=0)


def virtual_frame_rotation(p_t1: np.ndarray, p_t2: np.ndarray, p_t3: np.ndarray) -> np.ndarray:
    """(4.11) R_pa = [ρ_x, ρ_y, ρ_z] from three fingertip points (m) → (3, 3).

    ρ_y = (p_t1 − p_t2)/‖·‖, ρ_z = (p_t3 − p_t1) × (p_t2 − p_t1)/‖·‖, ρ_x = ρ_y × ρ_z.
    """
    ry = p_t1 - p_t2
    ry = ry / math.sqrt(ry @ ry)
    a, b = p_t3 - p_t1, p_t2 - p_t1
    rz = np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                   a[0] * b[1] - a[1] * b[0]])
    rz = rz / math.sqrt(rz @ rz)
    rx = np.array([ry[1] * rz[2] - ry[2] * rz[1], ry[2] * rz[0] - ry[0] * rz[2],
                   ry[0] * rz[1] - ry[1] * rz[0]])
    return np.array([rx, ry, rz]).T


def euler_xyz(R: np.ndarray) -> np.ndarray:
    """(4.12) γ = (atan2(−ρ_z2, ρ_z3), asin(ρ_z1), atan2(−ρ_y1, ρ_x1)) so R = R_x(γ1) R_y(γ2) R_z(γ3).

    (The thesis prints the middle entry as √(1 − ρ_z1²); the parameterisation whose inverse is
    R_x R_y R_z — the one the other two entries belong to — has asin(ρ_z1).) Singular at
    γ2 = ±π/2. Returns (3,) rad.
    """
    return np.array([
        math.atan2(-R[1, 2], R[2, 2]),
        math.asin(min(1.0, max(-1.0, float(R[0, 2])))),
        math.atan2(-R[0, 1], R[0, 0]),
    ])


def rotation_from_euler_xyz(gamma: np.ndarray) -> np.ndarray:
    """Inverse of :func:`euler_xyz`: R = R_x(γ1) R_y(γ2) R_z(γ3), (3, 3)."""
    a, b, c = gamma
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    Rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    Ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    Rz = np.array([[cc, -sc, 0], [sc, cc, 0], [0, 0, 1]])
    return Rx @ Ry @ Rz


def task_state(p_t: np.ndarray, R0: np.ndarray | None = None) -> np.ndarray:
    """x = (p_a, γ_a) (4.10)–(4.12) from the three frame-defining fingertip points ``p_t`` (3, 3).

    ``R0`` is a fixed reference rotation of the hand (default I): γ_a parameterises R0ᵀ R_pa, which
    keeps the hand's nominal grasp away from the singularity of (4.12). Returns (6,).
    """
    R = virtual_frame_rotation(p_t[0], p_t[1], p_t[2])
    if R0 is not None:
        R = R0.T @ R
    out = np.empty(6)
    out[:3] = (p_t[0] + p_t[1] + p_t[2]) / 3.0
    out[3:] = euler_xyz(R)
    return out
