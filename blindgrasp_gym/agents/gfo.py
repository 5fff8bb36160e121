"""Discrete-time grasp force optimisation for slip prevention, thesis §5.3, (5.26)–(5.27).

u_k = Ĵ_hᵀ R_pc z*_k + ĝ_k                                                            (5.26)
z*_k = argmin zᵀ Q_k z  s.t.  Pᵀ Ĝ R_pc z = u_m,k;  Λ(μ̃') z ≻ ε;  τ_min < Ĵ_hᵀ R_pc z + ĝ < τ_max   (5.27)

z stacks the contact forces in the contact frames (f_x, f_y, f_n), built from the *tactile*
normals (:func:`~blindgrasp_gym.grasp.friction.contact_frame`); Ĝ is (5.11) with the tactile
contact points; u_m is the sampled PID (5.14) on the nominal task state; μ̃' is the inscribed
pyramid coefficient of μ̃ = tan(atan μ̂ − α) (§5.3.2). ĝ = τ̂_g(q), the nominal links'
gravity torque, when the env has ``hand_gravity=True`` (it also shifts the torque bounds of
(5.25)); 0 otherwise, the simulated links being gravity-compensated. Q = R_pcᵀ Ĵ_h Ĵ_hᵀ R_pc ("torque", §5.4.1) or I.
``margin`` = ε = 0 gives the *conventional GFO* of §5.4.1.

When the QP is not solved (infeasible, iteration limit, numerics) the previous solution is
reused — never the failed one — and ``qp_failures`` counts it.
"""

from __future__ import annotations

import numpy as np

from ..grasp.friction import contact_frame, effective_friction, friction_pyramid, \
    inscribed_pyramid_coefficient
from ..grasp.gains import pid_gains
from ..grasp.grasp_map import grasp_map
from ..grasp.task_frame import task_velocity_map
from ..models.nominal import NominalHand
from ..qp import DenseQP
from .base import Policy
from ..grasp.gains import gain_matrix as _gain
from .blind_state import blind_state, task_error

__all__ = ["GraspForcePolicy"]


class GraspForcePolicy(Policy):
    """Defaults: table 5.1 (K_p = 10.02, K_i = 4, K_d = 4.05 via M̂ = 0.02, ε = 0.005; μ̂ = 0.9,
    4-sided pyramid); ``margin`` ε in N (default 0.01·u_max numerically, i.e. 0.1 N for Hand
    Model 1 — the thesis gives no value)."""

    def __init__(self, env, *, M_hat=0.02, K1=1.0, K2=2.5, eps: float = 0.005,
                 K_p=None, K_i=None, K_d=None, mu_hat: float = 0.9, alpha: float = 0.0,
                 l_s: int = 4, margin: float | None = None, cost: str = "torque",
                 solver: str = "piqp", nominal: NominalHand | None = None,
                 integral_tol: list[float] | None = None):
        super().__init__(env)
        base = env.unwrapped
        if not base.tactile:
            raise ValueError("the GFO needs tactile normals: make the env with tactile=True")
        if cost not in ("torque", "identity"):
            raise ValueError(f"cost must be 'torque' or 'identity', got {cost!r}")
        Kp, Ki, Kd = pid_gains(M_hat, K1, K2, eps)
        self.K_p = Kp if K_p is None else _gain(K_p)
        self.K_i = Ki if K_i is None else _gain(K_i)
        self.K_d = Kd if K_d is None else _gain(K_d)
        self.mu_lin = inscribed_pyramid_coefficient(effective_friction(mu_hat, alpha), l_s)
        self.l_s = l_s
        self.margin = float(0.01 * self.u_max if margin is None else margin)
        if self.margin < 0:
            raise ValueError(f"margin must be ≥ 0 N, got {self.margin}")
        self.cost = cost
        # §5.4.2: the sum of (5.14) stops while every |e_j| < tol_j (v_p, v_o); None: never
        self.integral_tol = None if integral_tol is None else np.asarray(integral_tol, float)
        self.nominal = nominal if nominal is not None else NominalHand(self.hand)
        # ĝ of (5.26): the links' gravity when the env does not compensate it
        self.gravity = (NominalHand(self.hand, options=base.options)
                        if base.options.hand_gravity else None)
        self.R0 = base.R0
        self.order = list(self.hand.frame_order)
        n = len(base.fingers)
        self.n = n
        self.loc = [self.layout[f"{f}/location"] for f in base.fingers]
        self.nrm = [self.layout[f"{f}/normal"] for f in base.fingers]
        self.touch = [self.layout[f"{f}/contact"].start for f in base.fingers]
        self.Lambda = friction_pyramid(self.mu_lin, l_s, n)
        self.qp = DenseQP(3 * n, 6, l_s * n + self.n_joints, solver=solver)
        self.reset()

    def reset(self) -> None:
        self.integral = np.zeros(6)
        self.z_prev = None
        self.qp_failures = 0
        self.last = None      # the last QPResult
        self.problem = None   # (P, c, A, b, G, h_l, h_u) of the last QP, for inspection

    def act(self, obs):
        s = blind_state(self.nominal, obs, self.layout, self.order, self.R0)
        p_t, J, x, de = s.p_t, s.J, s.x, s.dx
        Rf = self.nominal.tip_rotations()
        e = task_error(x, obs[self.layout["r"]])
        if self.integral_tol is None or np.any(np.abs(e) >= self.integral_tol):
            self.integral += e * self.control_dt
        u_m = -self.K_p @ e - self.K_i @ self.integral - self.K_d @ de      # (5.14)
        p_a = p_t.mean(axis=0)
        n = self.n
        p_c = p_t.copy()
        R_pc = np.zeros((3 * n, 3 * n))
        for i in range(n):
            if obs[self.touch[i]] > 0.5:
                p_c[i] = p_t[i] + Rf[i] @ obs[self.loc[i]]
                normal = obs[self.nrm[i]]
            else:  # no touch: push towards the fingertip centroid
                normal = p_a - p_t[i]
            R_pc[3 * i:3 * i + 3, 3 * i:3 * i + 3] = contact_frame(normal)
        G = grasp_map(p_c, p_a)                                            # (5.11)
        P = task_velocity_map(x[3:], self.R0)
        Jh = np.concatenate(list(J), axis=0)                               # (3n, m), (4.18)
        B = Jh.T @ R_pc                                                    # τ = B z
        Q = B.T @ B if self.cost == "torque" else np.eye(3 * n)
        Q = 2.0 * Q + 1e-9 * np.eye(3 * n)
        A = P.T @ G @ R_pc
        Gin = np.vstack([self.Lambda, B])
        g = np.zeros(self.n_joints)
        if self.gravity is not None:
            self.gravity.update(obs[self.layout["q"]])
            g = self.gravity.gravity_torque()
        lo = np.concatenate([np.full(self.l_s * n, self.margin),
                             np.full(self.n_joints, -self.u_max) - g])             # (5.25)
        hi = np.concatenate([np.full(self.l_s * n, np.inf), np.full(self.n_joints, self.u_max) - g])
        self.problem = (Q, np.zeros(3 * n), A, u_m, Gin, lo, hi)
        res = self.qp.solve(*self.problem)                                 # (5.27)
        self.last = res
        if res.solved:
            self.z_prev = res.x
        else:
            self.qp_failures += 1
            if self.z_prev is None:
                return g
        return B @ self.z_prev + g                                         # (5.26)
