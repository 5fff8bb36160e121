"""Initial grasps: sample a fingertip grasp, solve the finger inverse kinematics, settle it.

This is the environment's own reset machinery and may read the simulator freely (it is not a
policy). The result is a state in which every grasping fingertip touches the object, nothing
slips and the object is at rest under gravity (docs/design.md, 'Environments': the starting state).

Procedure
1. Place the object at the hand's grasp centre with a (seeded) perturbation of position and yaw.
2. For each grasping finger cast a ray from the object centre along the finger's approach
   direction (jittered); where it leaves the object surface is the contact point p_c with outward
   normal n. The fingertip centre target is p_t = p_c + (r − δ) n (δ: a small initial squeeze).
3. Solve the finger IK for p_t by damped least squares within the joint limits (several seeded
   starts) and require the contact to lie well inside the fingertip hemisphere.
4. Settle: run the physics with a holding torque u = Σ J_iᵀ f_i, f_i = k (p_a − p_t,i) + m g/n
   (a centroid squeeze (4.21) plus each finger's share of the weight), then check contact and rest.
"""

from __future__ import annotations

import mujoco
import numpy as np

__all__ = ["ray_surface_point", "solve_finger_ik", "FingerChain"]


def ray_surface_point(shape: str, size: tuple[float, ...], direction: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Exit point and outward normal of the ray from the object centre along ``direction``.

    Everything in the object frame 𝒪 (geometric centre). Returns ``(point (3,), normal (3,))``.
    """
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    if shape == "sphere":
        r = size[0]
        return r * d, d
    if shape == "box":
        h = 0.5 * np.asarray(size, dtype=float)
        with np.errstate(divide="ignore"):
            t = np.where(np.abs(d) > 1e-12, h / np.abs(d), np.inf)
        k = int(np.argmin(t))
        n = np.zeros(3)
        n[k] = np.sign(d[k])
        return t[k] * d, n
    if shape == "cylinder":
        r, length = size
        radial = np.hypot(d[0], d[1])
        t_side = r / radial if radial > 1e-12 else np.inf
        t_cap = 0.5 * length / abs(d[2]) if abs(d[2]) > 1e-12 else np.inf
        if t_side <= t_cap:
            p = t_side * d
            n = np.array([p[0], p[1], 0.0]) / r
        else:
            p = t_cap * d
            n = np.array([0.0, 0.0, np.sign(d[2])])
        return p, n
    raise ValueError(f"unknown shape {shape!r}")


class FingerChain:
    """Kinematic access to one finger of a compiled model (joint addresses, tip site)."""

    def __init__(self, model: mujoco.MjModel, joint_names: list[str], site_name: str):
        self.model = model
        self.joint_ids = np.array([model.joint(n).id for n in joint_names])
        self.qadr = model.jnt_qposadr[self.joint_ids]
        self.dadr = model.jnt_dofadr[self.joint_ids]
        self.site_id = model.site(site_name).id
        self.lo = model.jnt_range[self.joint_ids, 0].copy()
        self.hi = model.jnt_range[self.joint_ids, 1].copy()

    def jac_pos(self, data: mujoco.MjData) -> np.ndarray:
        """(3, m_i) positional Jacobian of the tip site (kinematics must be current)."""
        jacp = np.zeros((3, self.model.nv))
        mujoco.mj_jacSite(self.model, data, jacp, None, self.site_id)
        return jacp[:, self.dadr]


def solve_finger_ik(model: mujoco.MjModel, data: mujoco.MjData, chain: FingerChain,
                    target: np.ndarray, rng: np.random.Generator, q_init: np.ndarray,
                    starts: int = 6, iters: int = 60, tol: float = 1e-6
                    ) -> tuple[np.ndarray, float]:
    """Joint angles placing the finger's tip site at ``target`` (m, 𝒫), within joint limits.

    Damped least squares from ``q_init`` and ``starts - 1`` random starts; ``data`` is scratch
    (its qpos for this finger is overwritten). Returns ``(q_i, residual_m)``.
    """
    best_q, best_err = q_init.copy(), np.inf
    margin = 0.02 * (chain.hi - chain.lo)
    lo, hi = chain.lo + margin, chain.hi - margin
    for s in range(starts):
        q = q_init.copy() if s == 0 else rng.uniform(lo, hi)
        lam = 1e-2
        for _ in range(iters):
            data.qpos[chain.qadr] = q
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            e = target - data.site_xpos[chain.site_id]
            err = float(np.linalg.norm(e))
            if err < tol:
                break
            J = chain.jac_pos(data)
            dq = J.T @ np.linalg.solve(J @ J.T + lam * lam * np.eye(3), e)
            step = np.linalg.norm(dq)
            if step > 0.3:
                dq *= 0.3 / step
            q = np.clip(q + dq, lo, hi)
        data.qpos[chain.qadr] = q
        mujoco.mj_kinematics(model, data)
        err = float(np.linalg.norm(target - data.site_xpos[chain.site_id]))
        if err < best_err:
            best_q, best_err = q.copy(), err
        if best_err < 1e-5:
            break
    return best_q, best_err
