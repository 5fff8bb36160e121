"""Robust trajectory tracking with a high-gain disturbance observer, thesis §4.5.

u = Ĵ_hᵀ ((Pᵀ Ĝ)† u_m + u_f)                                        (4.47)
u_m = M̂ (r̈ − η̂ − K1 e − K2 ė)                                      (4.48)
η̂ = (w + ė) / ε                                                     (4.49)
ẇ = r̈ − M̂⁻¹ u_m − (w + ė) / ε,   w(0) = −ė(0)                      (4.50)

(4.49) is printed in the thesis as η̂̇ = (w + ė)/ε; the stability analysis (4.57)–(4.60), where
ε ẏ = −M_a⁻¹ M̂ y + ε φ for y = η − η̂, holds for η̂ = (w + ė)/ε — the standard high-gain
disturbance observer — which is what is implemented.

The observer is integrated at the control period T_s with backward Euler in w (the (w + ė)/ε
term is stiff when ε ≪ T_s; explicit Euler diverges for ε < T_s/2):
w_k = (w_{k−1} + T_s (r̈_{k−1} − M̂⁻¹ u_m,k−1) − (T_s/ε) ė_k) / (1 + T_s/ε).

The reference r(t) and its derivatives come from ``reference`` (default: the environment's task,
i.e. the commanded trajectory — not object information); the observation's r is checked
against it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..grasp.grasp_map import grasp_map, min_norm_solve
from ..grasp.task_frame import task_velocity_map
from ..models.nominal import NominalHand
from .base import Policy
from ..grasp.gains import gain_matrix as _gain
from .blind_state import blind_state, task_error

__all__ = ["RobustTrackingPolicy"]


class RobustTrackingPolicy(Policy):
    """§4.6 defaults: M̂ = 0.01 I, K1 = I, K2 = 2.5 I, ε = 0.001, k_f = 10 N/m."""

    def __init__(self, env, *, M_hat=0.01, K1=1.0, K2=2.5, eps: float = 0.001,
                 k_f: float | None = None,
                 reference: Callable[[float], tuple] | None = None,
                 nominal: NominalHand | None = None):
        super().__init__(env)
        base = env.unwrapped
        if not eps > 0:
            raise ValueError(f"ε must be > 0, got {eps}")
        self.M_hat, self.K1, self.K2 = _gain(M_hat), _gain(K1), _gain(K2)
        self.M_inv = np.linalg.inv(self.M_hat)
        self.eps = float(eps)
        self.k_f = float(self.hand.squeeze_gain if k_f is None else k_f)
        self.reference = reference if reference is not None else base.task.reference
        self.nominal = nominal if nominal is not None else NominalHand(self.hand)
        self.R0 = base.R0
        self.order = list(self.hand.frame_order)
        self.reset()

    def reset(self) -> None:
        self.k = 0
        self.eta = np.zeros(6)
        self.w = None
        self._last = None  # (r̈, u_m) of the previous step

    def act(self, obs):
        t = self.k * self.control_dt
        self.k += 1
        r, dr, ddr = self.reference(t)
        s = blind_state(self.nominal, obs, self.layout, self.order, self.R0)
        p_t, x = s.p_t, s.x
        e = task_error(x, r)
        de = s.dx - dr
        a = self.control_dt / self.eps
        if self.w is None:
            self.w = -de.copy()                                             # w(0) = −ė(0)
        else:
            ddr_prev, u_prev = self._last
            self.w = (self.w + self.control_dt * (ddr_prev - self.M_inv @ u_prev)
                      - a * de) / (1.0 + a)                                 # (4.50)
        self.eta = (self.w + de) / self.eps                                 # (4.49)
        u_m = self.M_hat @ (ddr - self.eta - self.K1 @ e - self.K2 @ de)    # (4.48)
        self._last = (ddr, u_m)
        p_a = p_t.mean(axis=0)
        G = grasp_map(p_t, p_a)
        P = task_velocity_map(x[3:], self.R0)
        f = min_norm_solve(P.T @ G, u_m).reshape(-1, 3) + self.k_f * (p_a - p_t)
        return np.einsum("nij,ni->j", s.J, f)                               # (4.47)
