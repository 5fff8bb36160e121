"""The controllers' *nominal* hand model (docs/design.md, 'Nominal model'): MuJoCo
kinematics/dynamics of the hand alone, evaluated at the measured joint state. Controllers never
read the simulator's ``MjData``; they read this.
"""

from __future__ import annotations

import mujoco
import numpy as np

from .hands import HandSpec, hand_spec
from .scene import SceneOptions, build_nominal_hand, tip_site_name

__all__ = ["NominalHand"]


class NominalHand:
    """Nominal hand model of ``hand`` (a name or :class:`HandSpec`).

    ``length_scale``/``mass_scale`` perturb the links (see :func:`build_nominal_hand`).
    Call :meth:`update` with the measured (q, q̇), then read fingertip positions and Jacobians.
    """

    def __init__(self, hand: str | HandSpec, length_scale=1.0, mass_scale=1.0,
                 options: SceneOptions = SceneOptions()):  # noqa: B008 (frozen dataclass)
        self.hand = hand_spec(hand) if isinstance(hand, str) else hand
        self.model = build_nominal_hand(self.hand, options, length_scale, mass_scale)
        self.data = mujoco.MjData(self.model)
        self.fingers = [f.name for f in self.hand.grasping_fingers]
        self.site_ids = np.array([self.model.site(tip_site_name(f)).id for f in self.fingers])
        self.nv = self.model.nv
        self._jac = np.zeros((3, self.nv))
        self._eye = np.eye(self.nv)

    def update(self, q: np.ndarray, qdot: np.ndarray | None = None) -> None:
        """Set the joint state (rad, rad/s) and recompute kinematics."""
        d = self.data
        d.qpos[:] = q
        if qdot is not None:
            d.qvel[:] = qdot
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)

    def gravity_torque(self) -> np.ndarray:
        """τ̂_g(q): joint torques (m,) N·m that gravity exerts on the hand links, at the state of
        the last :meth:`update` (the bias force with q̇ = 0; the gravity compensation of
        (4.46) and ĝ of (5.9))."""
        d = self.data
        qvel = d.qvel.copy()
        d.qvel[:] = 0.0
        mujoco.mj_comVel(self.model, d)
        out = np.zeros(self.nv)
        mujoco.mj_rne(self.model, d, 0, out)
        d.qvel[:] = qvel
        mujoco.mj_comVel(self.model, d)
        return out

    def point_jacobian(self, i: int, point: np.ndarray) -> np.ndarray:
        """(3, m) Jacobian of the fingertip-i material point at ``point`` (m, 𝒫): J_h,i of (3.1)."""
        mujoco.mj_jac(self.model, self.data, self._jac, None, np.asarray(point, dtype=float),
                      int(self.model.site_bodyid[self.site_ids[i]]))
        return self._jac.copy()

    def point_jacobians_and_rates(self, i: int, point: np.ndarray
                                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(J_p, J_r, J̇_p q̇, J̇_r q̇) of fingertip i's body at ``point``: translational and
        rotational Jacobians (3, m) and their drift terms (3,) at the last :meth:`update`
        (which must have set q̇)."""
        m, d = self.model, self.data
        body = int(m.site_bodyid[self.site_ids[i]])
        point = np.asarray(point, dtype=float)
        jp, jr = np.zeros((3, self.nv)), np.zeros((3, self.nv))
        mujoco.mj_jac(m, d, jp, jr, point, body)
        mujoco.mj_comVel(m, d)
        djp, djr = np.zeros((3, self.nv)), np.zeros((3, self.nv))
        mujoco.mj_jacDot(m, d, djp, djr, point, body)
        return jp, jr, djp @ d.qvel, djr @ d.qvel

    def contact_jacobians_and_rates(self, points: np.ndarray
                                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`point_jacobians_and_rates` for every fingertip at once, ``points`` (n, 3) m:
        J_h (3n, m) stacked as in (3.1), J_r (n, 3, m), J̇_h q̇ (3n,), J̇_r q̇ (n, 3)."""
        m, d = self.model, self.data
        n = len(self.fingers)
        jp, jr = np.zeros((n, 3, self.nv)), np.zeros((n, 3, self.nv))
        djp, djr = np.zeros((n, 3, self.nv)), np.zeros((n, 3, self.nv))
        mujoco.mj_comVel(m, d)
        for i in range(n):
            body = int(m.site_bodyid[self.site_ids[i]])
            p = np.asarray(points[i], dtype=float)
            mujoco.mj_jac(m, d, jp[i], jr[i], p, body)
            mujoco.mj_jacDot(m, d, djp[i], djr[i], p, body)
        qd = d.qvel
        return jp.reshape(3 * n, self.nv), jr, (djp @ qd).reshape(3 * n), djr @ qd

    def site_jacobians_and_rates(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(J_p, J_r, J̇_p, J̇_r) of every fingertip site, each (n, 3, m), at the last
        :meth:`update` (which must have set q̇): translational and rotational Jacobians and their
        time derivatives. The arrays are reused by the next call: copy them to keep them."""
        if not hasattr(self, "_site_jac"):
            n = len(self.fingers)
            self._site_jac = tuple(np.zeros((n, 3, self.nv)) for _ in range(4))
            self._site_body = [int(self.model.site_bodyid[s]) for s in self.site_ids]
        jp, jr, djp, djr = self._site_jac
        m, d = self.model, self.data
        mujoco.mj_comVel(m, d)
        xpos = d.site_xpos
        for i, sid in enumerate(self.site_ids.tolist()):
            mujoco.mj_jacSite(m, d, jp[i], jr[i], sid)
            mujoco.mj_jacDot(m, d, djp[i], djr[i], xpos[sid], self._site_body[i])
        return jp, jr, djp, djr

    def mass_matrix(self) -> np.ndarray:
        """M_h(q), (m, m) kg·m², at the last :meth:`update`."""
        mujoco.mj_crb(self.model, self.data)
        M = np.zeros((self.nv, self.nv))
        try:
            mujoco.mj_fullM(self.model, self.data, M)          # MuJoCo 4
        except TypeError:
            mujoco.mj_fullM(self.model, M, self.data.qM)       # MuJoCo 3.x
        return M

    def mass_matrix_inverse(self) -> np.ndarray:
        """M_h(q)⁻¹, (m, m), at the last :meth:`update`, from MuJoCo's sparse LDLᵀ factor
        (``mj_factorM``/``mj_solveM``; several times faster than a dense inverse)."""
        mujoco.mj_crb(self.model, self.data)
        mujoco.mj_factorM(self.model, self.data)
        out = np.empty((self.nv, self.nv))
        mujoco.mj_solveM(self.model, self.data, out, self._eye)
        return out

    def coriolis_torque(self) -> np.ndarray:
        """C_h(q, q̇) q̇, (m,) N·m, at the last :meth:`update` (bias force minus gravity)."""
        mujoco.mj_comVel(self.model, self.data)
        out = np.zeros(self.nv)
        mujoco.mj_rne(self.model, self.data, 0, out)
        return out - self.gravity_torque()

    def tip_positions(self) -> np.ndarray:
        """p_t,i: fingertip-centre positions in 𝒫, (n, 3) m."""
        return self.data.site_xpos[self.site_ids]          # fancy indexing: a new array

    def tip_rotations(self) -> np.ndarray:
        """R_pf,i: fingertip frame ℱ_i → 𝒫 rotations, (n, 3, 3)."""
        return self.data.site_xmat[self.site_ids].reshape(-1, 3, 3)    # a new array

    def tip_jacobians(self) -> np.ndarray:
        """Ĵ_h of (4.18) with p_ft at the fingertip centre, per finger: (n, 3, m)."""
        out = np.empty((len(self.fingers), 3, self.nv))
        for i, sid in enumerate(self.site_ids):
            mujoco.mj_jacSite(self.model, self.data, out[i], None, int(sid))
        return out

    def jacobian_transpose_times(self, forces: np.ndarray) -> np.ndarray:
        """Σ_i Ĵ_iᵀ f_i: joint torques (m,) N·m for fingertip forces ``forces`` (n, 3) N."""
        u = np.zeros(self.nv)
        for i in range(len(self.fingers)):
            u += self.tip_jacobian(i).T @ forces[i]
        return u

    def tip_jacobian(self, i: int) -> np.ndarray:
        """(3, m) positional Jacobian of fingertip centre i (columns for all joints)."""
        mujoco.mj_jacSite(self.model, self.data, self._jac, None, int(self.site_ids[i]))
        return self._jac.copy()
