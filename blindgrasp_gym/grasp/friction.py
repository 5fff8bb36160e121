"""Friction quantities of the point-contact-with-friction model, thesis (3.2), (5.22)–(5.24)."""

from __future__ import annotations

import math

import numpy as np

from .vec3 import cross3

__all__ = ["contact_frames", "normal_tangential", "required_friction", "inscribed_pyramid_coefficient",
           "friction_pyramid", "effective_friction", "contact_frame", "aligned_frames"]


def normal_tangential(f: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split contact forces ``f`` (k, 3) along unit normals ``n`` (k, 3): f_n (k,) and f_t (k, 3)."""
    fn = np.einsum("ij,ij->i", f, n)
    return fn, f - fn[:, None] * n


def required_friction(f: np.ndarray, n: np.ndarray) -> np.ndarray:
    """β_i = ‖f_t‖ / f_n, the friction coefficient contact i needs to stick (3.2); ``inf`` where
    f_n ≤ 0 and the force is non-zero, 0 where there is no force. (k,)."""
    fn, ft = normal_tangential(f, n)
    ftn = np.linalg.norm(ft, axis=1)
    out = np.zeros_like(fn)
    pos = fn > 0
    out[pos] = ftn[pos] / fn[pos]
    out[~pos & (ftn > 0)] = np.inf
    return out


def inscribed_pyramid_coefficient(mu: float, l_s: int = 4) -> float:
    """μ' = μ cos(π / l_s): the l_s-faced pyramid with this coefficient is inscribed in the cone of
    μ (§5.3.2; for l_s = 4, μ' = √2/2 μ as in §5.4.1)."""
    if l_s < 3:
        raise ValueError(f"a friction pyramid needs l_s ≥ 3 faces, got {l_s}")
    return float(mu) * float(np.cos(np.pi / l_s))


def friction_pyramid(mu_lin: float, l_s: int = 4, n: int = 1) -> np.ndarray:
    """Λ(μ') of (5.22)–(5.24): (n·l_s, 3n), block diagonal, with Λ z ≻ 0 ⟹ each contact-frame force
    z_i = (f_x, f_y, f_n) lies in the friction cone. Row j of a block:
    μ' f_n − cos θ_j f_x − sin θ_j f_y, θ_j = 2πj / l_s."""
    if l_s < 3:
        raise ValueError(f"a friction pyramid needs l_s ≥ 3 faces, got {l_s}")
    th = 2 * np.pi * np.arange(l_s) / l_s
    block = np.column_stack([-np.cos(th), -np.sin(th), np.full(l_s, float(mu_lin))])
    return np.kron(np.eye(n), block)


def effective_friction(mu_hat: float, alpha: float) -> float:
    """μ̃ = tan(atan μ̂ − α) (§5.3.2): the friction left when a hemispherical fingertip may roll by
    up to α rad between samples. Raises ``ValueError`` when no cone remains (Assumption 5.11)."""
    mu = float(np.tan(np.arctan(mu_hat) - alpha))
    if not mu > 0:
        raise ValueError(f"rolling of α={alpha} rad leaves no friction cone for μ̂={mu_hat} "
                         "(Assumption 5.11); reduce T_s or α")
    return mu


def contact_frame(normal: np.ndarray) -> np.ndarray:
    """R_pc with third column the unit contact normal (fingertip → object) and two tangents,
    from a tactile normal (3,) → (3, 3); maps contact-frame vectors (f_x, f_y, f_n) to 𝒫."""
    n = np.asarray(normal, dtype=float)
    n = n / np.linalg.norm(n)
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = cross3(helper, n)
    t1 /= np.linalg.norm(t1)
    t2 = cross3(n, t1)
    return np.column_stack([t1, t2, n])


def contact_frames(normals: np.ndarray) -> np.ndarray:
    """:func:`contact_frame` for every row of ``normals`` (n, 3) → (n, 3, 3), in plain floats
    (the safety filter builds these every step)."""
    out = []
    for x, y, z in np.asarray(normals, dtype=float).tolist():
        k = 1.0 / math.sqrt(x * x + y * y + z * z)
        x, y, z = x * k, y * k, z * k
        if abs(x) < 0.9:                       # helper e_x: t1 = e_x × n = (0, −z, y)
            t1 = (0.0, -z, y)
        else:                                  # helper e_y: t1 = e_y × n = (z, 0, −x)
            t1 = (z, 0.0, -x)
        k = 1.0 / math.sqrt(t1[0] * t1[0] + t1[1] * t1[1] + t1[2] * t1[2])
        t1 = (t1[0] * k, t1[1] * k, t1[2] * k)
        t2 = (y * t1[2] - z * t1[1], z * t1[0] - x * t1[2], x * t1[1] - y * t1[0])
        out.append([[t1[0], t2[0], x], [t1[1], t2[1], y], [t1[2], t2[2], z]])
    return np.array(out).reshape(-1, 3, 3)


def aligned_frames(frames: np.ndarray, forces: np.ndarray, l_s: int) -> np.ndarray:
    """The contact frames ``frames`` (n, 3, 3; columns t₁, t₂, n) turned about their normals so
    that an edge of each l_s-sided pyramid of (5.22)–(5.24) lies along the tangential part of
    that contact's force ``forces`` (n, 3), a fresh array.

    The faces of :func:`friction_pyramid` have their normals at θ_j = 2πj / l_s from t₁, so its
    edges, where the inscribed pyramid reaches the cone of μ = μ' / cos(π / l_s), lie at
    π / l_s + θ_j. With (f·t₁, f·t₂) = r (cos ψ, sin ψ) the frame turns by φ = ψ − π / l_s:
    t₁' = cos φ t₁ + sin φ t₂, t₂' = cos φ t₂ − sin φ t₁. The pyramid stays inscribed in the
    cone, so every force it admits is still inside the cone of μ; a force leaning in one
    direction gets the cone's full μ there instead of μ cos(π / l_s). A contact keeps its frame
    where its force's tangential part is not finite or r² is not above 1e-290. The operations of ``align_tangents``
    in ``_cbf_rows.c``, in its order (the same bits)."""
    R = np.array(frames, dtype=float)
    f = np.asarray(forces, dtype=float)
    t1 = R[:, :, 0]
    t2 = R[:, :, 1]
    with np.errstate(invalid="ignore", over="ignore"):   # a non-finite force: no turn
        a = (f[:, 0] * t1[:, 0] + f[:, 1] * t1[:, 1]) + f[:, 2] * t1[:, 2]
        b = (f[:, 0] * t2[:, 0] + f[:, 1] * t2[:, 1]) + f[:, 2] * t2[:, 2]
        r2 = a * a + b * b
    # (below 1e-290 the squares lose their precision to underflow: no direction to turn to)
    turn = (r2 > 1e-290) & np.isfinite(r2)
    if not turn.any():
        return R
    r = np.sqrt(np.where(turn, r2, 1.0))
    cp, sp = a / r, b / r
    c0, s0 = math.cos(math.pi / l_s), math.sin(math.pi / l_s)
    c = (cp * c0 + sp * s0)[:, None]
    s = (sp * c0 - cp * s0)[:, None]
    u, v = t1.copy(), t2.copy()
    R[:, :, 0] = np.where(turn[:, None], c * u + s * v, u)
    R[:, :, 1] = np.where(turn[:, None], c * v - s * u, v)
    return R
