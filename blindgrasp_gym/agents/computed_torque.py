"""Computed-torque manipulation with the exact hand–object model, thesis (6.112)–(6.116).

u = J_hᵀ (G† u_m + u_f) − τ_e                                                       (6.112)
u_m = M_ho P (r̈ + K_p e + K_d ė) + C_ho ẋ_o − w_e,   e = r − x_o                   (6.113)
u_f = k_f (p̄_c − p_c,1, …, p̄_c − p_c,n)                                           (6.114)
M_ho = M_o + G J_h⁻ᵀ M_h J_h⁻¹ Gᵀ                                                  (6.115)
C_ho ẋ_o = C_o ẋ_o + G J_h⁻ᵀ (C_h q̇ + M_h d/dt[J_h⁻¹ Gᵀ] ẋ_o)                       (6.116)

This is the one **privileged** policy: the object pose, velocity, mass, inertia and the true
contact points come from ``info`` (call :meth:`observe_info` with each step's info before
:meth:`predict`; :func:`blindgrasp_gym.evaluation.run_episode` does). x_o = (p_o, γ_o) with the
XYZ Euler angles of the object, r = x_o(0) + Δr(t) with Δr the task's reference change (§6.5.1);
w_e is the object's weight plus the task's external wrench; τ_e = −β q̇ the joint damping.
J_h⁻¹ is the pseudo-inverse for hands with m > 3n; d/dt[J_h⁻¹ Gᵀ] is a backward difference
over the control period.
"""

from __future__ import annotations

import numpy as np

from ..grasp.grasp_map import grasp_map
from ..grasp.task_frame import euler_rate_matrix, euler_xyz, task_velocity_map
from ..grasp.vec3 import cross3
from ..models.nominal import NominalHand
from .base import Policy

__all__ = ["ComputedTorquePolicy"]


def _quat_to_mat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


class ComputedTorquePolicy(Policy):
    """§6.5.1 gains: K_p = 100 I, K_d = 25 I, k_f = 50 N/m."""

    privileged = True

    def __init__(self, env, *, K_p=100.0, K_d=25.0, k_f: float = 50.0):
        super().__init__(env)
        base = env.unwrapped
        self.K_p, self.K_d, self.k_f = float(K_p), float(K_d), float(k_f)
        self.nominal = NominalHand(self.hand, options=base.options)
        self.task = base.task
        self.beta = float(base.options.joint_damping)
        self.gravity = np.asarray(base.model.opt.gravity, dtype=float)
        self.layout_x = base.obs_layout["x"]
        self.info = None
        self.reset()

    def reset(self) -> None:
        self.k = 0
        self.A_prev = None
        self.x_o0 = None
        self.x0 = None

    def observe_info(self, info: dict) -> None:
        """Hand the policy this step's privileged ``info`` (object state and true contacts)."""
        self.info = info

    def act(self, obs):
        info = self.info
        if info is None or "object_com" not in info:
            raise RuntimeError("ComputedTorquePolicy is privileged: call observe_info(info) "
                               "with the env's info before predict()")
        if "object_inertia" in info:
            self.inertia = np.asarray(info["object_inertia"], dtype=float)
            self.com_offset = np.asarray(info["object_com_offset"], dtype=float)
        lay = self.layout
        q, qd = obs[lay["q"]], obs[lay["qdot"]]
        nom = self.nominal
        nom.update(q, qd)
        R = _quat_to_mat(np.asarray(info["object_quat"], dtype=float))
        p_o = np.asarray(info["object_com"], dtype=float)
        w = np.asarray(info["object_angvel"], dtype=float)
        v = np.asarray(info["object_linvel"], dtype=float) + cross3(w, p_o - info["object_pos"])
        g_o = euler_xyz(R)
        x_o = np.concatenate([p_o, g_o])
        dx_o = np.concatenate([v, np.linalg.solve(euler_rate_matrix(g_o), w)])
        if self.x_o0 is None:
            self.x_o0, self.x0 = x_o.copy(), obs[self.layout_x].astype(float)
        t = self.k * self.control_dt
        r_task, dr, ddr = self.task.reference(t)
        r = self.x_o0 + (r_task - self.x0)
        e = r - x_o
        e[3:] = (e[3:] + np.pi) % (2 * np.pi) - np.pi
        de = dr - dx_o
        # Model terms (6.115)-(6.116).
        p_c = np.where(info["contact_found"][:, None], info["contact_points"],
                       nom.tip_positions())
        n = p_c.shape[0]
        G = grasp_map(p_c, p_o)                                             # (3.3)
        Jh = np.concatenate([nom.point_jacobian(i, p_c[i]) for i in range(n)], axis=0)
        A = np.linalg.pinv(Jh) @ G.T                                        # J_h⁻¹ Gᵀ
        dA = np.zeros_like(A) if self.A_prev is None else (A - self.A_prev) / self.control_dt
        self.A_prev = A
        m = float(info["object_mass"])
        I_w = R @ np.diag(self.inertia) @ R.T
        M_o = np.zeros((6, 6))
        M_o[:3, :3] = m * np.eye(3)
        M_o[3:, 3:] = I_w
        Co_dx = np.concatenate([np.zeros(3), cross3(w, I_w @ w)])
        M_h = nom.mass_matrix()
        M_ho = M_o + A.T @ M_h @ A                                          # (6.115)
        twist = np.concatenate([v, w])
        Cho_dx = Co_dx + A.T @ (nom.coriolis_torque() + M_h @ dA @ twist)   # (6.116)
        w_e = np.concatenate([m * self.gravity, np.zeros(3)])
        ext = self.task.wrench(t)
        if ext is not None:
            w_e = w_e + ext
        P = task_velocity_map(g_o)
        u_m = M_ho @ P @ (ddr + self.K_p * e + self.K_d * de) + Cho_dx - w_e  # (6.113)
        u_f = self.k_f * (p_c.mean(axis=0) - p_c)                            # (6.114)
        f = np.linalg.pinv(G) @ u_m + u_f.ravel()
        self.k += 1
        return Jh.T @ f + self.beta * qd                                     # (6.112), −τ_e
