"""The blind hand–object model of thesis §6.4.2 and the grasp dynamics it implies.

Everything is affine in the joint torque u (N·m) at the sampled state:
contact forces f̂_c = F u + f0 (6.79), joint accelerations q̈ = Q u + q0 (6.86), object
accelerations (v̇_o, ω̇_o) = X u + x0 (3.5) and fingertip angular accelerations. The object is
unknown: its pose and velocity are the virtual frame's (6.104)–(6.105), its mass a guess m̂_o,
its inertia the cuboid (6.103), its surface locally flat (6.106); the contact points and normals
come from touch. The hand terms come from the nominal hand model.

Conventions: f_c is the force of the fingertips on the object (𝒫); M_h q̈ + C_h q̇ =
−J_hᵀ f_c + τ_e + u (3.4); M_o ẍ_o + C_o ẋ_o = G f_c + w_e (3.5). Differentiating the grasp
constraint J_h q̇ = Gᵀ ẋ_o gives B f_c = J M_h⁻¹(u − C_h q̇ + τ_e) + J̇ q̇ − Ġᵀ ẋ_o +
Gᵀ M_o⁻¹ (C_o ẋ_o − w_e), B = J M_h⁻¹ Jᵀ + Gᵀ M_o⁻¹ G (6.78). (6.86) follows with a minus sign
in M_h⁻¹(I − Jᵀ B⁻¹ J M_h⁻¹) u: pressing on a held object slows the fingers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..grasp.grasp_map import grasp_map
from ..grasp.task_frame import virtual_frame_angular_velocity, virtual_frame_rotation
from ..grasp.vec3 import cross3
from ..models.nominal import NominalHand

__all__ = ["BlindObjectModel", "GraspDynamics", "grasp_dynamics", "cuboid_inertia"]


def cuboid_inertia(m: float, h: float, w: float, d: float) -> np.ndarray:
    """(6.103) Î_o of a cuboid of mass m (kg), height h, width w, depth d (m): (3, 3)."""
    return np.diag([m * (h * h + d * d), m * (w * w + d * d), m * (w * w + h * h)]) / 12.0


@dataclass
class BlindObjectModel:
    """Guesses for the unknown object (§6.4.2): mass (kg) and cuboid size (m)."""

    mass: float = 0.11
    size: tuple[float, float, float] = (0.26, 0.26, 0.26)


@dataclass
class ObjectState:
    """The true object (privileged, from ``info``) for the exact-model mode: COM position p_o
    (m), rotation R_po, COM velocity v_o (m/s), angular velocity ω_o (rad/s), mass (kg) and
    principal inertia (kg·m², body frame)."""

    p_o: np.ndarray
    R_po: np.ndarray
    v_o: np.ndarray
    w_o: np.ndarray
    mass: float
    inertia: np.ndarray

    @classmethod
    def from_info(cls, info: dict) -> "ObjectState":
        q = np.asarray(info["object_quat"], dtype=float)
        w, x, y, z = q / np.linalg.norm(q)
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
        p_o = np.asarray(info["object_com"], dtype=float)
        w_o = np.asarray(info["object_angvel"], dtype=float)
        v_o = np.asarray(info["object_linvel"], dtype=float) + np.cross(
            w_o, p_o - np.asarray(info["object_pos"], dtype=float))
        return cls(p_o, R, v_o, w_o, float(info["object_mass"]),
                   np.asarray(info["object_inertia"], dtype=float))


@dataclass
class GraspDynamics:
    F: np.ndarray        # (3n, m) f̂_c = F u + f0
    f0: np.ndarray       # (3n,)
    Q: np.ndarray        # (m, m)  q̈ = Q u + q0
    q0: np.ndarray       # (m,)
    X: np.ndarray        # (6, m)  (v̇_o, ω̇_o) = X u + x0
    x0: np.ndarray       # (6,)
    Jr: np.ndarray       # (n, 3, m) fingertip rotational Jacobians
    dJr_qd: np.ndarray   # (n, 3) J̇_r q̇
    omega_f: np.ndarray  # (n, 3) fingertip angular velocities
    omega_o: np.ndarray  # (3,) virtual-frame (object) angular velocity
    R_pf: np.ndarray     # (n, 3, 3) fingertip frames
    p_c: np.ndarray      # (n, 3) contact points


def grasp_dynamics(nominal: NominalHand, q: np.ndarray, qd: np.ndarray, p_c: np.ndarray,
                   obj: BlindObjectModel, gravity: np.ndarray, order: list[int],
                   joint_damping: float = 0.0, exact: ObjectState | None = None,
                   external_wrench: np.ndarray | None = None) -> GraspDynamics:
    """The affine maps above for the blind model at (q, q̇) with touched points ``p_c`` (n, 3).

    ``nominal`` must already be updated to (q, q̇) (:meth:`NominalHand.update`). With ``exact``
    the true object state replaces the blind guesses (the exact-model mode of §6.5.1)."""
    n = p_c.shape[0]
    m = nominal.nv
    p_t = nominal.tip_positions()
    Jt = nominal.tip_jacobians()
    # Blind object state (6.104)–(6.105): virtual frame and its velocity.
    if exact is None:
        p_o = p_t.mean(axis=0)
        R_po = virtual_frame_rotation(*p_t[order])
        v_t = Jt @ qd
        v_o = v_t.mean(axis=0)
        w_o = virtual_frame_angular_velocity(p_t[order], v_t[order])
        mass = obj.mass
        I_w = R_po @ cuboid_inertia(obj.mass, *obj.size) @ R_po.T
    else:
        p_o, R_po, v_o, w_o, mass = exact.p_o, exact.R_po, exact.v_o, exact.w_o, exact.mass
        I_w = R_po @ np.diag(exact.inertia) @ R_po.T
    Minv_o = np.zeros((6, 6))
    Minv_o[:3, :3] = np.eye(3) / mass                                   # (6.108)
    Minv_o[3:, 3:] = np.linalg.inv(I_w)
    Co_dx = np.concatenate([np.zeros(3), cross3(w_o, I_w @ w_o)])     # (6.109)
    w_e = np.concatenate([mass * gravity, np.zeros(3)])
    if external_wrench is not None:
        w_e = w_e + external_wrench
    G = grasp_map(p_c, p_o)                                             # (6.110)
    J = np.zeros((3 * n, m))
    dJ_qd = np.zeros(3 * n)
    Jr = np.zeros((n, 3, m))
    dJr_qd = np.zeros((n, 3))
    GdT_dx = np.zeros(3 * n)
    for i in range(n):
        jp, jr, djp, djr = nominal.point_jacobians_and_rates(i, p_c[i])
        J[3 * i:3 * i + 3] = jp
        dJ_qd[3 * i:3 * i + 3] = djp
        Jr[i], dJr_qd[i] = jr, djr
        # (6.111): Ġ_iᵀ ẋ_o = −(ṗ_c,i − v_o) × ω_o
        GdT_dx[3 * i:3 * i + 3] = -cross3(jp @ qd - v_o, w_o)
    M = nominal.mass_matrix()
    Minv = np.linalg.inv(M)
    tau_e = -joint_damping * qd
    h = -nominal.coriolis_torque() + tau_e
    B = J @ Minv @ J.T + G.T @ Minv_o @ G                               # B̂_ho
    d = J @ Minv @ h + dJ_qd - GdT_dx + G.T @ Minv_o @ (Co_dx - w_e)
    Binv = np.linalg.inv(B)
    F = Binv @ J @ Minv                                                 # (6.79)
    f0 = Binv @ d
    Q = Minv - Minv @ J.T @ F                                           # (6.86)
    q0 = Minv @ (h - J.T @ f0)
    X = Minv_o @ G @ F                                                  # (3.5)
    x0 = Minv_o @ (-Co_dx + G @ f0 + w_e)
    R_pf = nominal.tip_rotations()
    return GraspDynamics(F, f0, Q, q0, X, x0, Jr, dJr_qd, np.einsum("nij,j->ni", Jr, qd), w_o,
                         R_pf, p_c)
