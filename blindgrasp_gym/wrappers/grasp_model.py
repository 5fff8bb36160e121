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

from dataclasses import dataclass, field

import numpy as np

from ..grasp.grasp_map import grasp_map
from ..grasp.vec3 import cross3
from ..grasp.task_frame import virtual_frame_angular_velocity_floats, virtual_frame_rotation
from ..models.nominal import NominalHand

__all__ = ["BlindObjectModel", "GraspDynamics", "grasp_dynamics", "cuboid_inertia"]


def cuboid_inertia(m: float, h: float, w: float, d: float) -> np.ndarray:
    """(6.103) Î_o of a cuboid of mass m (kg), height h, width w, depth d (m): (3, 3)."""
    return np.diag([m * (h * h + d * d), m * (w * w + d * d), m * (w * w + h * h)]) / 12.0


@dataclass
class BlindObjectModel:
    """Guesses for the unknown object (§6.4.2): mass (kg), cuboid size (m), and the external
    moment about the virtual frame (N·m, the 𝒫 frame; zero in the thesis's model, whose
    object has its centre of mass at the virtual frame: ``moment_observer_s`` estimates it)."""

    mass: float = 0.11
    size: tuple[float, float, float] = (0.26, 0.26, 0.26)
    moment: np.ndarray = field(default_factory=lambda: np.zeros(3),
                               compare=False)   # (an array: == would be ambiguous)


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
    def from_info(cls, info: dict) -> ObjectState:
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
    p_t = nominal.tip_positions()
    # Blind object state (6.104)–(6.105): virtual frame and its velocity.
    if exact is None:
        Jt = nominal.tip_jacobians()
        v_t = Jt @ qd
        pl, vl = p_t.tolist(), v_t.tolist()
        p_o = np.array([sum(c) / n for c in zip(*pl)])
        v_o = np.array([sum(c) / n for c in zip(*vl)])
        po, vo = [pl[k] for k in order], [vl[k] for k in order]
        R_po = virtual_frame_rotation(*po)
        w_o = np.array(virtual_frame_angular_velocity_floats(*po, *vo))
        mass = obj.mass
        h_, w_, d_ = obj.size                                           # (6.103)
        I_body = np.array([h_ * h_ + d_ * d_, w_ * w_ + d_ * d_, w_ * w_ + h_ * h_]) * (mass / 12)
    else:
        p_o, R_po, v_o, w_o, mass = exact.p_o, exact.R_po, exact.v_o, exact.w_o, exact.mass
        I_body = np.asarray(exact.inertia, dtype=float)
    I_w = (R_po * I_body) @ R_po.T                                      # R diag(I) Rᵀ
    Iinv_w = (R_po / I_body) @ R_po.T
    Minv_o = np.zeros((6, 6))
    Minv_o[0, 0] = Minv_o[1, 1] = Minv_o[2, 2] = 1.0 / mass             # (6.108)
    Minv_o[3:, 3:] = Iinv_w
    Co_dx = np.zeros(6)                                                 # (6.109)
    Co_dx[3:] = cross3(w_o, I_w @ w_o)
    w_e = np.zeros(6)
    w_e[:3] = mass * gravity
    if exact is None:
        w_e[3:] = obj.moment        # the blind model's external moment (moment_observer_s)
    if external_wrench is not None:
        w_e = w_e + external_wrench
    G = grasp_map(p_c, p_o)                                             # (6.110)
    J, Jr, dJ_qd, dJr_qd = nominal.contact_jacobians_and_rates(p_c)
    # (6.111): Ġ_iᵀ ẋ_o = −(ṗ_c,i − v_o) × ω_o
    wx, wy, wz = w_o.tolist()
    rel = ((J @ qd).reshape(n, 3) - v_o).tolist()
    GdT_dx = np.array([c for x, y, z in rel
                       for c in (wy * z - wz * y, wz * x - wx * z, wx * y - wy * x)])
    Minv = nominal.mass_matrix_inverse()
    h = -nominal.coriolis_torque() - joint_damping * qd                 # −C_h q̇ + τ_e
    JMinv = J @ Minv
    MoG = Minv_o @ G
    B = JMinv @ J.T + G.T @ MoG                                         # B̂_ho
    d = JMinv @ h + dJ_qd - GdT_dx + MoG.T @ (Co_dx - w_e)
    Binv = np.linalg.inv(B)
    F = Binv @ JMinv                                                    # (6.79)
    f0 = Binv @ d
    Q = Minv - JMinv.T @ F                                              # (6.86)
    q0 = Minv @ h - JMinv.T @ f0
    X = MoG @ F                                                         # (3.5)
    x0 = Minv_o @ (w_e - Co_dx) + MoG @ f0
    R_pf = nominal.tip_rotations()
    return GraspDynamics(F, f0, Q, q0, X, x0, Jr, dJr_qd, Jr @ qd, w_o, R_pf, p_c)
