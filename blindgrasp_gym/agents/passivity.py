"""The passivity-based blind-grasping law of [116] as written in thesis (6.120)–(6.126).

u_i = u_s,i + u_x,i + u_r,i                                                       (6.120)
u_r,i = −J_o,iᵀ (J_ρx,iᵀ K_x Δρ_x + J_ρy,iᵀ K_y Δρ_y)                            (6.121)
u_x,i = −(f_rad f_d / (3 Σ f_rad)) J_o,iᵀ (K_px (p_a − r_p) + K_vx ṗ_a)          (6.122)
u_s,i = −(f_d / Σ f_rad) J_o,iᵀ (p_t,i − p_a) − C_i q̇_i                          (6.123)

J_o,i maps q̇_i to the fingertip-centre velocity ṗ_t,i (nominal model). The virtual frame of
(6.124)–(6.126) is the frame of (4.11) with the fingers relabelled, so the (4.11) frame is used;
the desired axes ρ_xd, ρ_yd are those of the reference orientation R0 R(γ_r).

Two departures from the printed equations, both typographical in the source: p_a is the fingertip
*mean* (the text prints a sum) and the velocity term of (6.122) damps (+K_vx ṗ_a inside the
bracket; the text prints −K_vx ṗ_a, which would inject energy).

The squeeze of (6.123) has the gain f_d / Σ f_rad (N/m), tied to the position term's f_d of
(6.122). §4.4.1 runs this law as its conventional control with "the same internal force control"
(4.21) and "k_f = 10 used for both controllers", a squeeze gain in N/m that does not touch
(6.122). ``k_f`` sets that gain alone: u_s,i = −k_f J_o,iᵀ (p_t,i − p_a) − C_i q̇_i. Left as
``None`` the squeeze is (6.123)'s f_d / Σ f_rad.
"""

from __future__ import annotations

import numpy as np

from ..grasp.task_frame import (rotation_from_euler_xyz, virtual_frame_axis_jacobians,
                                virtual_frame_rotation)
from ..models.nominal import NominalHand
from .base import Policy

__all__ = ["PassivityPolicy"]


class PassivityPolicy(Policy):
    """Gains default to §6.5.2: K_x = K_y = K_px = 2.5 I, K_vx = I, C_i = I, f_d = 1.

    ``k_f`` (N/m): the squeeze gain of the internal force (4.21), §4.4.1's k_f, in place of
    (6.123)'s f_d / Σ f_rad; ``None`` (the default) keeps (6.123)."""

    def __init__(self, env, *, K_x=2.5, K_y=2.5, K_px=2.5, K_vx=1.0, C=1.0, f_d=1.0,
                 k_f: float | None = None, nominal: NominalHand | None = None):
        super().__init__(env)
        base = env.unwrapped
        self.K_x, self.K_y, self.K_px, self.K_vx = (float(k) for k in (K_x, K_y, K_px, K_vx))
        self.C, self.f_d = float(C), float(f_d)
        self.k_f = None if k_f is None else float(k_f)
        self.nominal = nominal if nominal is not None else NominalHand(self.hand)
        self.R0 = base.R0
        self.order = list(self.hand.frame_order)
        self.radii = np.array([f.tip_radius for f in self.hand.grasping_fingers])
        # Joints of the grasping fingers (C_i q̇_i damping applies to those).
        names = [j.name for f in self.hand.grasping_fingers for j in f.joints]
        self.grasp_dofs = np.array([self.hand.joint_names.index(n) for n in names])

    def act(self, obs):
        lay = self.layout
        q, qd, r = obs[lay["q"]], obs[lay["qdot"]], obs[lay["r"]]
        nom = self.nominal
        nom.update(q)
        p_t = nom.tip_positions()
        J = nom.tip_jacobians()                     # J_o,i, (n, 3, m)
        p_a = p_t.mean(axis=0)
        dp_a = (J @ qd).mean(axis=0)
        o = self.order
        R = virtual_frame_rotation(*p_t[o])
        R_d = self.R0 @ rotation_from_euler_xyz(r[3:])
        d_rx, d_ry = R[:, 0] - R_d[:, 0], R[:, 1] - R_d[:, 1]
        Jx, Jy = virtual_frame_axis_jacobians(p_t[o])
        sum_r = self.radii.sum()
        f = np.zeros_like(p_t)
        for k, i in enumerate(o):
            f[i] -= Jx[k].T @ (self.K_x * d_rx) + Jy[k].T @ (self.K_y * d_ry)      # (6.121)
        f -= (self.radii[:, None] * self.f_d / (3 * sum_r)) * (
            self.K_px * (p_a - r[:3]) + self.K_vx * dp_a)                         # (6.122)
        k_s = self.f_d / sum_r if self.k_f is None else self.k_f
        f -= k_s * (p_t - p_a)                                           # (6.123) / (4.21)
        u = nom.jacobian_transpose_times(f)
        u[self.grasp_dofs] -= self.C * qd[self.grasp_dofs]
        return u
