"""Robust PID set-point manipulation for tactile-based blind grasping, thesis §4.3.

u = Ĵ_hᵀ ((Pᵀ Ĝ)† u_m + u_f)                                  (4.16)
u_m = −K_p e − K_i T_s Σ e − K_d ė                              (4.17), sampled as (5.14)
u_f = k_f (p_a − p_t,1, …, p_a − p_t,n)                         (4.21)

Ĵ_h (4.18) and Ĝ (4.19) come from the nominal hand model at the measured q; x = (p_a, γ_a) and ẋ
are recomputed from the nominal fingertip positions and velocities (4.10)–(4.14). With
``tactile=True`` the touched points p_c (from the tactile location and the nominal fingertip
frame) replace p_t in Ĝ and in the squeeze: Ĝ of (5.11) and u_f of (5.15) — the chapter-5
"conventional-centroid" controller (5.13)–(5.15). Gains by (4.43)
from (M̂, K1, K2, ε) unless K_p, K_i, K_d are given. Options: integral saturation (6.119 uses a
saturated integrator) and stopping the integrator inside a tolerance, and the extras of (4.46):

u = Ĵ_hᵀ((Pᵀ Ĝ)† u_m + u_f) + τ̂_g(q) + d(t) + Ĵ_hᵀ (Pᵀ Ĝ)† m̂_o g                (4.46)

with τ̂_g the nominal hand-gravity torque (``gravity_compensation``), d_j(t) = a sin(2π f t) + b
a dither against static friction (``dither=(a, f, b)``, (4.45); off inside ``integral_tol`` like
the integrator) and m̂_o g the weight of a guessed object mass (``object_mass_guess``, kg).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..grasp.gains import gain_matrix as _gain
from ..grasp.gains import pid_gains
from ..grasp.grasp_map import grasp_map, min_norm_solve
from ..grasp.task_frame import euler_rate_matrix
from ..compiled import import_extension
from ..models.nominal import NominalHand
from .base import Policy
from .blind_state import BlindState, blind_state, blind_state_from_terms, task_error

__all__ = ["RobustPIDPolicy", "compiled"]

_ext, _why_not = import_extension("_robust_pid")


def compiled():
    """The compiled law's module (``blindgrasp_gym._robust_pid``), or None
    (:func:`..compiled.import_extension`'s reasons)."""
    return _ext


class RobustPIDPolicy(Policy):
    """The chapter-4 law. Defaults are the §4.6 Hand Model 1 values (M̂ = 0.01 I, K1 = I,
    K2 = 2.5 I, ε = 0.001, k_f = 10 N/m).

    integral_limit  |T_s Σ e_j| ≤ limit per component (None: no saturation)
    integral_tol    the integrator (and the dither) stop while ‖e‖ < tol, or, given 6 values,
                    while every |e_j| < tol_j (the thesis's per-component reference tolerances,
                    e.g. ±0.008 m and ±0.06 rad); None: never stops
    nominal         a :class:`NominalHand` (e.g. perturbed); default: the exact hand
    error_limit     (p_max, γ_max): the error the law acts on, e of (4.17) and its integral,
                    is e_p scaled to ‖e_p‖ ≤ p_max (m) and e_γ to ‖e_γ‖ ≤ γ_max (rad), a
                    saturated error in the spirit of (6.119)'s saturated integrator: far from r
                    the law pulls towards it with the force of an error p_max, not K_p ‖e_p‖
                    (a backup taking over a grasp that drifted centimetres); None: the thesis
                    law
    """

    def __init__(self, env, *, M_hat=0.01, K1=1.0, K2=2.5, eps: float = 0.001,
                 K_p=None, K_i=None, K_d=None, k_f: float | None = None,
                 integral_limit: float | None = None, integral_tol: float | None = None,
                 tactile: bool = False, gravity_compensation: bool = False,
                 object_mass_guess: float = 0.0,
                 dither: tuple[float, float, float] | None = None,
                 nominal: NominalHand | None = None,
                 error_limit: tuple[float, float] | None = None):
        super().__init__(env)
        if error_limit is not None:
            lim = np.asarray(error_limit, dtype=float)
            if lim.shape != (2,) or not np.all(np.isfinite(lim)) or np.any(lim <= 0):
                raise ValueError(f"robust-pid error_limit={error_limit!r}: must be None or "
                                 "(p_max, γ_max), two finite numbers > 0 (m, rad)")
            error_limit = (float(lim[0]), float(lim[1]))
        self.error_limit = error_limit
        base = env.unwrapped
        Kp, Ki, Kd = pid_gains(M_hat, K1, K2, eps)
        self.K_p = Kp if K_p is None else _gain(K_p)
        self.K_i = Ki if K_i is None else _gain(K_i)
        self.K_d = Kd if K_d is None else _gain(K_d)
        self.k_f = float(self.hand.squeeze_gain if k_f is None else k_f)
        self.integral_limit = integral_limit
        self.integral_tol = integral_tol
        self.nominal = nominal if nominal is not None else NominalHand(self.hand)
        self.R0 = base.R0
        self.order = list(self.hand.frame_order)
        self.integral = np.zeros(6)
        self.gravity_compensation = bool(gravity_compensation)
        self.object_mass_guess = float(object_mass_guess)
        # d_j(t) = a_j sin(2π f t) + b_j: a and b per joint (Table 4.2) or one value for all
        self.dither = (None if dither is None else
                       (np.asarray(dither[0], dtype=float), float(dither[1]),
                        np.asarray(dither[2], dtype=float)))
        g = np.asarray(self.hand.gravity_dir, dtype=float) * 9.81
        self._weight = np.concatenate([-self.object_mass_guess * g, np.zeros(3)])  # holds m̂_o g
        self.k = 0
        self.tactile = bool(tactile)
        self.hand_joints = int(base.action_space.shape[0])
        self._iqd, self._ir = self.layout["qdot"], self.layout["r"]
        self._kernel: tuple[Any, ...] | None = None     # act_from_terms' constants, key
        if _ext is not None and self.terms_supported() is None:
            self._kernel = (*self._kernel_constants(), self._kernel_key())
        if self.tactile:
            if not base.tactile:
                raise ValueError("tactile=True needs an environment with tactile=True")
            self.loc = [self.layout[f"{f}/location"] for f in base.fingers]
            self.touch = [self.layout[f"{f}/contact"].start for f in base.fingers]

    def reset(self) -> None:
        self.integral[:] = 0.0
        self.k = 0

    def act(self, obs):
        return self._law(obs, blind_state(self.nominal, obs, self.layout, self.order, self.R0))

    def terms_supported(self) -> str | None:
        """Why :meth:`act_from_terms` cannot take this law's terms (None: it can): the tactile
        and gravity-compensated variants read their own nominal model beyond p_t and J."""
        if self.tactile:
            return "tactile=True reads the nominal fingertip rotations"
        if self.gravity_compensation:
            return "gravity_compensation=True reads the nominal gravity torque"
        return None

    def act_from_terms(self, obs, p_t: np.ndarray, J: np.ndarray, *,
                       compiled: bool = True) -> np.ndarray:
        """:meth:`act` with the nominal hand's fingertip centres ``p_t`` (n, 3) and Jacobians
        ``J`` (n, 3, m) at the observed q given by the caller (the safety filter's backup: the
        terms it computed this step), instead of from this law's own model. ``compiled``: the
        law by its compiled twin (``blindgrasp_gym._robust_pid``, the same torque to rounding)
        where built; else, or with ``compiled=False``, the reference :meth:`_law`, which on the
        same p_t and J gives :meth:`act`'s bits. Needs :meth:`terms_supported` to be None."""
        why = self.terms_supported()
        if why is not None:
            raise ValueError(f"robust-pid act_from_terms: {why}; call act(obs) instead")
        if compiled and _ext is not None:
            k = self._kernel
            if k is None or k[2] != self._kernel_key():   # (made again after a gain is set)
                k = self._kernel = (*self._kernel_constants(), self._kernel_key())
            u = np.empty(self.hand_joints)
            o = np.asarray(obs, dtype=float)
            outside = _ext.law(k[0], k[1], np.ascontiguousarray(p_t, dtype=float),
                               np.ascontiguousarray(J, dtype=float), o[self._iqd], o[self._ir],
                               self.integral, u)
            if outside is None:
                raise np.linalg.LinAlgError("robust-pid: P^T G is rank-deficient")
            self._advance(u, outside)
            return u
        return self._law(obs, blind_state_from_terms(obs, self.layout, self.order, self.R0,
                                                     p_t, J))

    def _kernel_key(self) -> tuple[Any, ...]:
        """What the compiled law's constants are made of (the gain arrays by identity: set a
        gain anew, not in place, for the compiled law to see it)."""
        tol = self.integral_tol
        tol_key = (None if tol is None else float(tol) if np.ndim(tol) == 0
                   else tuple(np.asarray(tol, dtype=float).ravel().tolist()))
        return (id(self.K_p), id(self.K_i), id(self.K_d), self.k_f, self.error_limit, tol_key,
                self.integral_limit, id(self._weight), id(self.R0))

    def _kernel_constants(self) -> tuple[np.ndarray, np.ndarray]:
        """The compiled law's (ints, consts) of its module docstring, from this law's gains."""
        lim = (0.0, 0.0) if self.error_limit is None else self.error_limit
        tol = self.integral_tol
        if tol is None:
            mode, tv = 0.0, np.zeros(6)
        elif np.ndim(tol) == 0:
            mode, tv = 1.0, np.full(6, float(tol))
        else:
            mode, tv = 2.0, np.broadcast_to(np.asarray(tol, dtype=float), (6,))
        R0 = np.eye(3) if self.R0 is None else np.asarray(self.R0, dtype=float)
        il = 0.0 if self.integral_limit is None else float(self.integral_limit)
        consts = np.concatenate([
            self.K_p.ravel(), self.K_i.ravel(), self.K_d.ravel(), self._weight, R0.ravel(),
            [self.k_f, self.control_dt, lim[0], lim[1], il, mode], tv,
            [0.0 if self.R0 is None else 1.0]]).astype(float)
        ints = np.array([len(self.nominal.site_ids), self.hand_joints, *self.order], dtype=np.int32)
        return ints, np.ascontiguousarray(consts)

    def _advance(self, u: np.ndarray, outside: bool) -> None:
        """The end of a step of the law: the dither d(t) (4.45) added to ``u`` outside the
        tolerance, and the step counter t = k T_s advanced."""
        t = self.k * self.control_dt
        self.k += 1
        if self.dither is not None and outside:
            a, freq, b = self.dither
            u += a * np.sin(2 * np.pi * freq * t) + b                      # d(t), (4.45)

    def _law(self, obs, s: BlindState) -> np.ndarray:
        """The law (4.16)–(4.17), (4.21), (4.46) on the blind state ``s`` at obs's q."""
        nom, p_t, x = self.nominal, s.p_t, s.x
        e = task_error(x, obs[self.layout["r"]])
        if self.error_limit is not None:
            for part, lim in zip((slice(0, 3), slice(3, 6)), self.error_limit):
                norm = float(np.linalg.norm(e[part]))
                if norm > lim:
                    e[part] *= lim / norm
        de = s.dx  # set point: ṙ = 0
        tol = self.integral_tol
        if tol is None:
            outside = True
        elif np.ndim(tol) == 0:
            outside = bool(np.linalg.norm(e) >= tol)
        else:
            outside = bool(np.any(np.abs(e) >= np.asarray(tol, dtype=float)))
        if outside:
            self.integral += e * self.control_dt                    # T_s Σ e_j, (5.14)
        if self.integral_limit is not None:
            np.clip(self.integral, -self.integral_limit, self.integral_limit, out=self.integral)
        u_m = -self.K_p @ e - self.K_i @ self.integral - self.K_d @ de      # (4.17)
        p_g = self._contact_points(obs, p_t) if self.tactile else p_t
        p_a = x[:3]                                  # the centroid of the three fingertips
        G = grasp_map(p_g, p_a)                                 # (4.19), or (5.11) with touch
        PtG = G                                                 # Pᵀ Ĝ with P = diag(I, S) (4.14)
        PtG[3:] = euler_rate_matrix(x[3:], self.R0).T @ G[3:]
        f_m = min_norm_solve(PtG, u_m + self._weight)                      # (4.46) m̂_o g
        f = f_m.reshape(-1, 3) + self.k_f * (p_a - p_g)                    # (4.21) / (5.15)
        u = np.einsum("nij,ni->j", s.J, f)                                 # (4.16) Ĵ_hᵀ f
        if self.gravity_compensation:
            u += nom.gravity_torque()                                      # τ̂_g(q)
        self._advance(u, outside)
        return u

    def _contact_points(self, obs, p_t):
        """p_c,i = p_t,i + R_pf,i p_fc,i from the tactile location; p_t,i without contact."""
        R = self.nominal.tip_rotations()
        p = p_t.copy()
        for i, (sl, c) in enumerate(zip(self.loc, self.touch)):
            if obs[c] > 0.5:
                p[i] = p_t[i] + R[i] @ obs[sl]
        return p
