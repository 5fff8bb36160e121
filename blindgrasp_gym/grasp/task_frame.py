"""Virtual / task frame of the grasp, thesis (4.10)–(4.12).

The task frame 𝒜 depends on the fingertip positions only (hence on q only): its origin is the
fingertip centroid p_a (4.10) and its axes R_pa come from the fingertip triangle (4.11). The state
x = (p_a, γ_a) uses a local parameterisation γ_a of SO(3) (4.12).
"""

from __future__ import annotations

import math

import numpy as np

from .grasp_map import skew
from .vec3 import cross3

__all__ = ["centroid", "virtual_frame_rotation", "euler_xyz", "rotation_from_euler_xyz",
           "task_state", "task_state_floats", "euler_rate_matrix", "virtual_frame_angular_velocity",
           "task_state_rate", "task_velocity_map", "virtual_frame_axis_rates",
           "virtual_frame_axis_jacobians", "virtual_frame_angular_velocity_floats",
           "task_state_and_rate_floats"]


def centroid(p_t: np.ndarray) -> np.ndarray:
    """(4.10) p_a = (1/n) Σ p_t,i. ``p_t``: (n, 3) fingertip points (m) → (3,)."""
    return np.mean(p_t, axis=0)


def virtual_frame_rotation(p_t1: np.ndarray, p_t2: np.ndarray, p_t3: np.ndarray) -> np.ndarray:
    """(4.11) R_pa = [ρ_x, ρ_y, ρ_z] from three fingertip points (m) → (3, 3).

    ρ_y = (p_t1 − p_t2)/‖·‖, ρ_z = (p_t3 − p_t1) × (p_t2 − p_t1)/‖·‖, ρ_x = ρ_y × ρ_z.
    """
    rx, ry, rz = _frame_axes_floats(*(np.asarray(p, dtype=float).tolist()
                                      for p in (p_t1, p_t2, p_t3)))
    return np.array([[rx[0], ry[0], rz[0]], [rx[1], ry[1], rz[1]], [rx[2], ry[2], rz[2]]])


def _frame_axes_floats(p1, p2, p3):
    """(ρ_x, ρ_y, ρ_z) of (4.11) as 3-tuples of floats from three 3-sequences (m):
    ρ_y = (p_t1 − p_t2)/‖·‖, ρ_z = (p_t3 − p_t1) × (p_t2 − p_t1)/‖·‖, ρ_x = ρ_y × ρ_z."""
    (x1, y1, z1), (x2, y2, z2), (x3, y3, z3) = p1, p2, p3
    uy = (x1 - x2, y1 - y2, z1 - z2)
    k = 1.0 / math.sqrt(uy[0] * uy[0] + uy[1] * uy[1] + uy[2] * uy[2])
    ry = (uy[0] * k, uy[1] * k, uy[2] * k)
    a = (x3 - x1, y3 - y1, z3 - z1)
    b = (x2 - x1, y2 - y1, z2 - z1)
    uz = (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
    k = 1.0 / math.sqrt(uz[0] * uz[0] + uz[1] * uz[1] + uz[2] * uz[2])
    rz = (uz[0] * k, uz[1] * k, uz[2] * k)
    rx = (ry[1] * rz[2] - ry[2] * rz[1], ry[2] * rz[0] - ry[0] * rz[2],
          ry[0] * rz[1] - ry[1] * rz[0])
    return rx, ry, rz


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


def task_state_floats(p1, p2, p3, R0=None) -> list[float]:
    """:func:`task_state` on plain floats (the env's hot path): fingertip points p1, p2, p3 as
    3-sequences (m), ``R0`` a 3×3 nested sequence or None. Returns [p_a, γ_a] (6 floats)."""
    x1, y1, z1 = p1
    x2, y2, z2 = p2
    x3, y3, z3 = p3
    rx, ry, rz = _frame_axes_floats(p1, p2, p3)                                        # (4.11)
    if R0 is None:
        m00, m01, m02, m12, m22 = rx[0], ry[0], rz[0], rz[1], rz[2]
    else:
        # M = R0ᵀ R_pa: M[i, j] = (column i of R0) · (column j of R_pa).
        c = [(R0[0][i], R0[1][i], R0[2][i]) for i in range(3)]

        def dot(u, v):
            return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]

        m00, m01, m02 = dot(c[0], rx), dot(c[0], ry), dot(c[0], rz)
        m12, m22 = dot(c[1], rz), dot(c[2], rz)
    # (4.12), see euler_xyz
    return [(x1 + x2 + x3) / 3.0, (y1 + y2 + y3) / 3.0, (z1 + z2 + z3) / 3.0,
            math.atan2(-m12, m22), math.asin(min(1.0, max(-1.0, m02))), math.atan2(-m01, m00)]


def task_state(p_t: np.ndarray, R0: np.ndarray | None = None) -> np.ndarray:
    """x = (p_a, γ_a) (4.10)–(4.12) from the three frame-defining fingertip points ``p_t`` (3, 3).

    ``R0`` is a fixed reference rotation of the hand (default I): γ_a parameterises R0ᵀ R_pa, which
    keeps the hand's nominal grasp away from the singularity of (4.12). Returns (6,).
    """
    p = np.asarray(p_t, dtype=float).tolist()
    return np.array(task_state_floats(p[0], p[1], p[2],
                                      None if R0 is None else np.asarray(R0).tolist()))


def euler_rate_matrix(gamma: np.ndarray, R0: np.ndarray | None = None) -> np.ndarray:
    """(4.13) S(γ) with ω_a = S(γ) γ̇ for R_pa = R0 R_x(γ1) R_y(γ2) R_z(γ3); (3, 3).

    ω = R0 (e_x γ̇1 + R_x(γ1) e_y γ̇2 + R_x(γ1) R_y(γ2) e_z γ̇3), ω in 𝒫 (rad/s).
    Singular at cos γ2 = 0.
    """
    a, b = gamma[0], gamma[1]
    S = np.array([[1.0, 0.0, math.sin(b)],
                  [0.0, math.cos(a), -math.sin(a) * math.cos(b)],
                  [0.0, math.sin(a), math.cos(a) * math.cos(b)]])
    return S if R0 is None else R0 @ S


def virtual_frame_axis_rates(p_t: np.ndarray, v_t: np.ndarray
                             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Time derivatives (ρ̇_x, ρ̇_y, ρ̇_z) of the axes of (4.11) when the points ``p_t`` (3, 3) move
    with ``v_t`` (3, 3); linear in ``v_t``. A normalised vector ρ = u/‖u‖ has
    ρ̇ = (I − ρρᵀ) u̇ / ‖u‖."""
    p1, p2, p3 = p_t
    v1, v2, v3 = v_t
    uy = p1 - p2
    ny = np.linalg.norm(uy)
    ry = uy / ny
    dry = (v1 - v2 - ry * (ry @ (v1 - v2))) / ny
    a, b = p3 - p1, p2 - p1
    uz = cross3(a, b)
    nz = np.linalg.norm(uz)
    rz = uz / nz
    duz = cross3(v3 - v1, b) + cross3(a, v2 - v1)
    drz = (duz - rz * (rz @ duz)) / nz
    drx = cross3(dry, rz) + cross3(ry, drz)
    return drx, dry, drz


def virtual_frame_axis_jacobians(p_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """J_ρx, J_ρy: ∂ρ_x/∂p_t and ∂ρ_y/∂p_t of (4.11) as (3, 3, 3) arrays [finger i] (3 × 3 each),
    the Jacobians of (6.121). Exact, in closed form: with P = I − ρρᵀ,
    ∂ρ_y/∂p_1 = P_y/‖u_y‖ = −∂ρ_y/∂p_2; u_z = a × b (a = p_3 − p_1, b = p_2 − p_1) gives
    ∂ρ_z/∂p = P_z ∂u_z/∂p /‖u_z‖ with ∂u_z/∂(p_1, p_2, p_3) = ([b]× − [a]×, [a]×, −[b]×); and
    ρ_x = ρ_y × ρ_z gives ∂ρ_x = −[ρ_z]× ∂ρ_y + [ρ_y]× ∂ρ_z."""
    p1, p2, p3 = np.asarray(p_t, dtype=float)
    uy = p1 - p2
    ny = math.sqrt(float(uy @ uy))
    ry = uy / ny
    a, b = p3 - p1, p2 - p1
    uz = cross3(a, b)
    nz = math.sqrt(float(uz @ uz))
    rz = uz / nz
    eye = np.eye(3)
    Py = (eye - np.outer(ry, ry)) / ny
    Pz = (eye - np.outer(rz, rz)) / nz
    A, B = skew(a), skew(b)
    Jy = np.stack([Py, -Py, np.zeros((3, 3))])
    Jz = np.stack([Pz @ (B - A), Pz @ A, -(Pz @ B)])
    Jx = -skew(rz) @ Jy + skew(ry) @ Jz
    return Jx, Jy


def virtual_frame_angular_velocity_floats(p1, p2, p3, v1, v2, v3) -> list[float]:
    """ω_a = ½ Σ_k ρ_k × ρ̇_k of the frame (4.11) in plain floats (points and velocities as
    3-tuples); see :func:`virtual_frame_angular_velocity`."""
    (x1, y1, z1), (x2, y2, z2), (x3, y3, z3) = p1, p2, p3
    (a1, b1, c1), (a2, b2, c2), (a3, b3, c3) = v1, v2, v3

    def cr(u, v):
        return (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])

    def dot(u, v):
        return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]

    def unit_rate(u, du):
        n = math.sqrt(dot(u, u))
        r = (u[0] / n, u[1] / n, u[2] / n)
        k = dot(r, du)
        return r, ((du[0] - r[0] * k) / n, (du[1] - r[1] * k) / n, (du[2] - r[2] * k) / n)

    ry, dry = unit_rate((x1 - x2, y1 - y2, z1 - z2), (a1 - a2, b1 - b2, c1 - c2))
    ea, eb = (x3 - x1, y3 - y1, z3 - z1), (x2 - x1, y2 - y1, z2 - z1)
    dea, deb = (a3 - a1, b3 - b1, c3 - c1), (a2 - a1, b2 - b1, c2 - c1)
    p, q = cr(dea, eb), cr(ea, deb)
    rz, drz = unit_rate(cr(ea, eb), (p[0] + q[0], p[1] + q[1], p[2] + q[2]))
    rx = cr(ry, rz)
    u, v = cr(dry, rz), cr(ry, drz)
    drx = (u[0] + v[0], u[1] + v[1], u[2] + v[2])
    wx, wy, wz = cr(rx, drx), cr(ry, dry), cr(rz, drz)
    return [0.5 * (wx[k] + wy[k] + wz[k]) for k in range(3)]


def virtual_frame_angular_velocity(p_t: np.ndarray, v_t: np.ndarray) -> np.ndarray:
    """ω_a of the frame (4.11) when the three points ``p_t`` (3, 3) move with ``v_t`` (3, 3), m/s.

    From Ṙ Rᵀ = ω×: ω = ½ Σ_k ρ_k × ρ̇_k. Returns (3,) rad/s in 𝒫.
    """
    p, v = np.asarray(p_t, dtype=float).tolist(), np.asarray(v_t, dtype=float).tolist()
    return np.array(virtual_frame_angular_velocity_floats(*p, *v))


def task_state_and_rate_floats(p, v, R0=None) -> tuple[list[float], list[float]]:
    """x = (p_a, γ_a) (4.10)–(4.12) and ẋ (4.13)–(4.14) in one pass of plain floats: fingertip
    points ``p`` and velocities ``v`` as three 3-sequences each (m, m/s), ``R0`` a 3×3 nested
    sequence or None. ω_a = ½ Σ_k ρ_k × ρ̇_k, then S(γ) γ̇ = R0ᵀ ω_a solved in closed form."""
    w = virtual_frame_angular_velocity_floats(p[0], p[1], p[2], v[0], v[1], v[2])
    if R0 is not None:
        w = [R0[0][k] * w[0] + R0[1][k] * w[1] + R0[2][k] * w[2] for k in range(3)]
    g = task_state_floats(p[0], p[1], p[2], R0)
    ca, sa = math.cos(g[3]), math.sin(g[3])
    cb, sb = math.cos(g[4]), math.sin(g[4])
    dg2 = ca * w[1] + sa * w[2]
    dg3 = (-sa * w[1] + ca * w[2]) / cb
    dg1 = w[0] - sb * dg3
    (a1, b1, c1), (a2, b2, c2), (a3, b3, c3) = v
    return g, [(a1 + a2 + a3) / 3.0, (b1 + b2 + b3) / 3.0, (c1 + c2 + c3) / 3.0, dg1, dg2, dg3]


def task_state_rate(p_t: np.ndarray, v_t: np.ndarray, R0: np.ndarray | None = None
                    ) -> np.ndarray:
    """ẋ = (ṗ_a, γ̇_a) from fingertip positions (3, 3) and velocities (3, 3), via (4.10) and
    ω_a = R0 S(γ) γ̇ (4.13)–(4.14). Returns (6,) in m/s, rad/s.

    Plain floats (a controller evaluates this every step), see
    :func:`task_state_and_rate_floats`.
    """
    _, dx = task_state_and_rate_floats(np.asarray(p_t, dtype=float).tolist(),
                                       np.asarray(v_t, dtype=float).tolist(),
                                       None if R0 is None else np.asarray(R0, float).tolist())
    return np.array(dx)


def task_velocity_map(gamma: np.ndarray, R0: np.ndarray | None = None) -> np.ndarray:
    """(4.14) P = diag(I, S(γ)) with (ṗ_a, ω_a) = P ẋ; (6, 6)."""
    P = np.zeros((6, 6))
    P[0, 0] = P[1, 1] = P[2, 2] = 1.0
    P[3:, 3:] = euler_rate_matrix(gamma, R0)
    return P
