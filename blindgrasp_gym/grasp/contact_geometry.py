"""Differential geometry of the contact surfaces and rolling kinematics, thesis §3.2.

For a surface c(ξ), ξ = (a, b), with orthogonal parameterisation (Assumption 6.4):
Gauss frame [ρ1, ρ2, n] = [c_a/‖c_a‖, c_b/‖c_b‖, c_a × c_b/‖·‖]          (3.10)–(3.11)
metric M = diag(‖c_a‖, ‖c_b‖)                                             (3.12)
curvature K = [ρ1ᵀ; ρ2ᵀ] [n_a/‖c_a‖, n_b/‖c_b‖]                            (3.13)
torsion T = ρ2ᵀ [ρ1_a/‖c_a‖, ρ1_b/‖c_b‖]                                  (3.14)
and the rolling equations (3.18)–(3.21). The hemispherical fingertip of §6.5.1 has closed forms
(:func:`hemisphere_geometry`); a locally flat object (§6.4.2) has K = 0, T = 0.
"""

from __future__ import annotations

import math

import numpy as np

from .fingertip_surface import surface_point

__all__ = ["SurfaceGeometry", "hemisphere_geometry", "flat_geometry", "rolling_rates",
           "R_psi", "numeric_geometry", "hemisphere_function"]

_E = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])


class SurfaceGeometry:
    """Frame, metric M (2, 2), curvature K (2, 2) and torsion T (1, 2) at one surface point."""

    def __init__(self, frame: np.ndarray, M: np.ndarray, K: np.ndarray, T: np.ndarray):
        self.frame, self.M, self.K, self.T = frame, M, K, T


def hemisphere_geometry(xi: np.ndarray, radius: float) -> SurfaceGeometry:
    """Closed forms for c(a, b) = R[−cos a cos b, sin a, −cos a sin b] (§6.5.1):
    n = c/R (outward), M = diag(R, R cos a), K = I/R, T = [0, −tan a / R]."""
    a, b = float(xi[0]), float(xi[1])
    R = float(radius)
    ca, sa, cb, sb = math.cos(a), math.sin(a), math.cos(b), math.sin(b)
    rho1 = np.array([sa * cb, ca, sa * sb])
    rho2 = np.array([sb, 0.0, -cb])
    n = np.array([-ca * cb, sa, -ca * sb])
    frame = np.column_stack([rho1, rho2, n])
    return SurfaceGeometry(frame, np.diag([R, R * ca]), np.eye(2) / R,
                           np.array([[0.0, -sa / (ca * R)]]))


def flat_geometry(frame: np.ndarray) -> SurfaceGeometry:
    """A plane with Gauss frame ``frame`` (columns ρ1, ρ2, n) and unit-speed coordinates."""
    return SurfaceGeometry(np.asarray(frame, dtype=float), np.eye(2), np.zeros((2, 2)),
                           np.zeros((1, 2)))


def R_psi(psi: float) -> np.ndarray:
    """(3.20) R_ψ = [[cos ψ, −sin ψ], [−sin ψ, −cos ψ]]."""
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s], [-s, -c]])


def rolling_rates(finger: SurfaceGeometry, obj: SurfaceGeometry, psi: float,
                  R_cp: np.ndarray, omega_rel: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, float]:
    """(3.18)–(3.21): (ξ̇_cf, ξ̇_co, ψ̇) for the relative angular velocity ω_f − ω_o (rad/s, 𝒫).

    ``R_cp`` maps 𝒫 to the contact frame 𝒞 (the fingertip's Gauss frame at the contact).
    """
    Rp = R_psi(psi)
    Kinv = np.linalg.inv(finger.K + Rp @ obj.K @ Rp)
    w = _E @ (R_cp @ np.asarray(omega_rel, dtype=float))
    d_cf = np.linalg.solve(finger.M, Kinv @ w)                       # (3.18)
    d_co = np.linalg.solve(obj.M, Rp @ Kinv @ w)                     # (3.19)
    d_psi = (finger.T @ finger.M @ d_cf + obj.T @ obj.M @ d_co).item()  # (3.21)
    return d_cf, d_co, d_psi


def numeric_geometry(c, xi: np.ndarray, h: float = 1e-5) -> SurfaceGeometry:
    """(3.10)–(3.14) by central differences of a surface function ``c(ξ)`` — an independent
    computation for checking closed forms."""
    xi = np.asarray(xi, dtype=float)

    def partials(f, x):
        ea, eb = np.array([h, 0.0]), np.array([0.0, h])
        return (f(x + ea) - f(x - ea)) / (2 * h), (f(x + eb) - f(x - eb)) / (2 * h)

    def gauss(x):
        ca, cb = partials(c, x)
        n = np.cross(ca, cb)
        return ca, cb, ca / np.linalg.norm(ca), cb / np.linalg.norm(cb), n / np.linalg.norm(n)

    ca, cb, r1, r2, n = gauss(xi)
    na, nb = partials(lambda x: gauss(x)[4], xi)
    r1a, r1b = partials(lambda x: gauss(x)[2], xi)
    la, lb = np.linalg.norm(ca), np.linalg.norm(cb)
    M = np.diag([la, lb])
    K = np.array([r1, r2]) @ np.column_stack([na / la, nb / lb])
    T = (r2 @ np.column_stack([r1a / la, r1b / lb]))[None, :]
    return SurfaceGeometry(np.column_stack([r1, r2, n]), M, K, T)


def hemisphere_function(radius: float):
    """c(ξ) of §6.5.1 as a callable, for :func:`numeric_geometry`."""
    return lambda xi: surface_point(xi, radius)
