"""The nominal hand's per-step terms on plain arrays: the safety filter's compiled twin of the
MuJoCo calls it makes every step.

At each step the filter evaluates its nominal hand (:class:`.nominal.NominalHand`) at the measured
(q, q̇): the fingertip sites' positions and frames, their Jacobians J_p, J_r and the rates J̇_p,
J̇_r, the mass matrix's inverse M⁻¹ and the bias force (C q̇, plus gravity where the model has
it). Through MuJoCo that is 13 calls on the Allegro (``mj_kinematics``, ``mj_comPos``,
``mj_comVel``, ``mj_jacSite`` and ``mj_jacDot`` per fingertip, ``mj_rne``, ``mj_crb``,
``mj_factorM``, ``mj_solveM``), about 9 µs of a ~50 µs filter step. The hands here are trees of
hinge joints, for which the same terms are a few hundred lines of arithmetic:
``blindgrasp_gym._tree_dynamics.terms`` computes them in one call from the model's constants,
packed once by :class:`TreeDynamics` (the model's public arrays, copied; nothing of MuJoCo's is
read at run time).

The algorithms, in world coordinates about the world origin (a twist (ω, v) moves a point p at
v + ω × p; a hinge of axis a through anchor c has the motion vector S = (a, c × a)):

* forward kinematics in ``mj_kinematics``' order: each body's frame from its parent's and its
  offset, then each of its hinges (anchor and axis from the frame so far, the rotation by
  q − q₀ about the joint's own axis, the frame moved to keep the anchor fixed), the quaternion
  normalised; the sites' and the bodies' centres of mass from the frames;
* the site Jacobians, J_r's column a_j and J_p's a_j × (p − c_j) for each dof on the site's
  path, and their time derivatives ȧ_j = ω_j × a_j and ȧ_j × (p − c_j) + a_j × (ṗ − ċ_j), with
  (ω_j, v_j) the twist of the frame that carries joint j and ċ_j = v_j + ω_j × c_j;
* the bias force by recursive Newton–Euler at q̈ = 0 (gravity as the base's upward acceleration
  (0, −g); Featherstone, *Rigid Body Dynamics Algorithms*, 2008, §5.3), and the gravity torque
  alone by the same pass at q̇ = 0;
* the mass matrix by composite rigid bodies (ibid. §6.2) plus the joints' armature, factored as
  M = Lᵀ D L along the tree without fill-in (the order of ``mj_factorM``), and M⁻¹ by solving
  against each unit vector.

**Tolerance.** The twin and MuJoCo compute the same quantities by different sums (MuJoCo's are
about each subtree's centre of mass, these about the world origin), so they agree to rounding,
not bit for bit: ``tests/test_tree_dynamics.py`` holds every output to 1e-9 relative to its
array's largest entry (M⁻¹ to 1e-9 relative too, its entries reaching ~10⁴ on the real-scale
Allegro's light links), at random states of the three hands, with gravity and without. The
filter's closed loops then move by rounding too: its tests compare the two paths' torques to a
tolerance, not to the last bit.

:meth:`TreeDynamics.unsupported` says why a model is not such a tree (another joint type,
mocap bodies, more than the kernel's fixed sizes); the filter then keeps MuJoCo's calls, as it
does without the extension or with ``BLINDGRASP_PURE_PYTHON=1``.
"""

from __future__ import annotations

from types import ModuleType

import mujoco
import numpy as np

from ..compiled import import_extension

__all__ = ["TreeDynamics", "compiled"]

_ext, _why_not = import_extension("_tree_dynamics")

#: the compiled kernel's fixed sizes (bodies without the world, dofs, sites)
MAX_BODIES, MAX_DOFS, MAX_SITES = 64, 32, 8


def compiled() -> ModuleType | None:
    """The compiled kernel module, or None (:func:`..compiled.import_extension`'s reasons)."""
    return _ext


class TreeDynamics:
    """The constants of ``model`` (an ``MjModel`` of hinge joints) for the compiled twin, and
    :meth:`terms`, which writes the per-step terms of ``site_ids``' sites in place."""

    def __init__(self, model: mujoco.MjModel, site_ids: np.ndarray) -> None:
        why = self.unsupported(model, site_ids)
        if why is not None:
            raise ValueError(f"TreeDynamics: {why}")
        nv = model.nv
        site_ids = np.asarray(site_ids, dtype=int)
        ns = len(site_ids)
        moving, frames = _fold_fixed_bodies(model)
        index = {b: k for k, b in enumerate(moving)}
        nb = len(moving)
        parent = np.array([index.get(frames[b][0], -1) for b in moving])
        pos = np.array([frames[b][1] for b in moving])
        quat = np.array([frames[b][2] for b in moving])
        mass, com, inertia = _folded_inertia(model, moving, frames)
        last = np.array([model.body_dofadr[b] + model.body_dofnum[b] - 1 for b in moving])
        site_frames = []
        for i in site_ids:
            b = int(model.site_bodyid[i])
            # a site on a moving body is placed in it; on a jointless one, in its anchor
            base = _origin(b) if b in index else frames[b]
            site_frames.append(_compose(base, model.site_pos[i], model.site_quat[i]))
        if any(f[0] not in index for f in site_frames):
            raise ValueError("TreeDynamics: a site is fixed to the world (no joint moves it)")
        site_body = [index[f[0]] for f in site_frames]
        dof_body = [index[int(b)] for b in model.dof_bodyid]
        self.ints = np.ascontiguousarray(np.concatenate([
            [nb, nv, ns], parent, [model.body_jntadr[b] for b in moving],
            [model.body_jntnum[b] for b in moving], last, site_body, site_ids, dof_body,
            model.dof_parentid]).astype(np.int32))
        gravity = (np.zeros(3) if model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_GRAVITY
                   else model.opt.gravity)
        self.reals = np.ascontiguousarray(np.concatenate([
            pos.ravel(), quat.ravel(), com.ravel(), mass, inertia.ravel(),
            model.jnt_pos.ravel(), model.jnt_axis.ravel(), model.qpos0, model.dof_armature,
            np.array([f[1] for f in site_frames]).ravel(),
            np.array([f[2] for f in site_frames]).ravel(), gravity]), dtype=float)
        self.bodies = nb
        self.nsite, self.nv, self.n = int(model.nsite), nv, ns
        self.has_gravity = bool(np.any(gravity != 0.0))

    @staticmethod
    def unsupported(model: mujoco.MjModel, site_ids: np.ndarray) -> str | None:
        """Why the twin cannot compute ``model``'s terms (None: it can)."""
        nj = model.njnt
        if nj == 0 or not np.all(model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE):
            return "only trees of hinge joints are supported"
        if not (model.nq == model.nv == nj
                and np.array_equal(model.jnt_qposadr, np.arange(nj))
                and np.array_equal(model.jnt_dofadr, np.arange(nj))):
            return "the joints' qpos and dof addresses must be their indices"
        if np.any(model.body_mocapid >= 0):
            return "mocap bodies are not supported"
        if model.nbody - 1 > MAX_BODIES or model.nv > MAX_DOFS or len(site_ids) > MAX_SITES:
            return (f"at most {MAX_BODIES} bodies, {MAX_DOFS} dofs and {MAX_SITES} sites "
                    f"(the model has {model.nbody - 1}, {model.nv}, {len(site_ids)})")
        if _ext is None:
            return _why_not
        return None

    def buffers(self) -> tuple[np.ndarray, ...]:
        """Fresh output arrays: site_xpos (nsite, 3), site_xmat (nsite, 9), J_p, J_r, J̇_p, J̇_r
        (n, 3, nv), M⁻¹ (nv, nv), the bias force and the gravity torque (nv,)."""
        n, nv = self.n, self.nv
        return (np.zeros((self.nsite, 3)), np.zeros((self.nsite, 9)),
                *(np.zeros((n, 3, nv)) for _ in range(4)), np.zeros((nv, nv)), np.zeros(nv),
                np.zeros(nv))

    def terms(self, q: np.ndarray, qd: np.ndarray, out: tuple[np.ndarray, ...],
              gravity: bool | None = None) -> None:
        """The terms at (q, q̇) into ``out`` (:meth:`buffers`' arrays): the bias force with the
        model's gravity; ``gravity`` (default: whether the model has any) also writes the
        gravity torque alone, else it is zeros."""
        g = self.has_gravity if gravity is None else gravity
        assert _ext is not None      # (a TreeDynamics exists only where unsupported() is None)
        _ext.terms(self.ints, self.reals, q, qd, int(g), self.nsite, *out)


def _compose(frame: tuple[int, np.ndarray, np.ndarray], pos: np.ndarray, quat: np.ndarray
             ) -> tuple[int, np.ndarray, np.ndarray]:
    """A frame given in ``frame``'s body (its anchor body, position, quaternion) expressed in
    the anchor body: (anchor, P + R(Q) pos, Q ⊗ quat)."""
    anchor, P, Q = frame
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, Q)
    out_q = np.zeros(4)
    mujoco.mju_mulQuat(out_q, Q, np.asarray(quat, dtype=float))
    return anchor, P + R.reshape(3, 3) @ pos, out_q


def _fold_fixed_bodies(model: mujoco.MjModel) -> tuple[list[int], dict]:
    """The bodies that joints move (MuJoCo ids, parents first) and every body's frame in the
    nearest such ancestor (or the world, 0), as (anchor, position, quaternion): a body without
    a joint is rigidly fixed to that anchor, so its frame there is constant (a moving body's
    is its placement in its kinematic parent)."""
    frames: dict[int, tuple[int, np.ndarray, np.ndarray]] = {}
    moving: list[int] = []
    for b in range(1, model.nbody):
        p = int(model.body_parentid[b])
        base = _origin(p) if p == 0 or _moves(model, p) else frames[p]
        frames[b] = _compose(base, model.body_pos[b], model.body_quat[b])
        if _moves(model, b):
            moving.append(b)
    return moving, frames


def _moves(model: mujoco.MjModel, b: int) -> bool:
    """Whether a joint moves body ``b`` relative to its parent."""
    return bool(model.body_jntnum[b] > 0)


def _origin(b: int) -> tuple[int, np.ndarray, np.ndarray]:
    """Body ``b``'s own frame, as (anchor, position, quaternion)."""
    return b, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])


def _folded_inertia(model: mujoco.MjModel, moving: list[int], frames: dict
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mass, centre of mass and inertia about it (3×3, in the body's own frame) of each moving
    body with the jointless bodies fixed to it folded in (the parallel-axis theorem); bodies
    fixed to the world are left out: no joint moves them."""
    nb = len(moving)
    index = {b: k for k, b in enumerate(moving)}
    parts: list[list[tuple[float, np.ndarray, np.ndarray]]] = [[] for _ in range(nb)]
    for b in range(1, model.nbody):
        if b in index:
            (_, P, Q), k = _origin(b), index[b]
        else:
            anchor, P, Q = frames[b]
            if anchor == 0:
                continue
            k = index[anchor]
        r9, ri9 = np.zeros(9), np.zeros(9)
        mujoco.mju_quat2Mat(r9, Q)
        mujoco.mju_quat2Mat(ri9, model.body_iquat[b])
        R = r9.reshape(3, 3)
        Rb = R @ ri9.reshape(3, 3)
        I_c = Rb @ np.diag(model.body_inertia[b]) @ Rb.T
        parts[k].append((float(model.body_mass[b]), P + R @ model.body_ipos[b], I_c))
    mass, com, inertia = np.zeros(nb), np.zeros((nb, 3)), np.zeros((nb, 3, 3))
    for k, ps in enumerate(parts):
        m = sum(p[0] for p in ps)
        c = sum(p[0] * p[1] for p in ps) / m if m > 0 else ps[0][1]
        about_c = np.zeros((3, 3))
        for mi, ci, Ii in ps:
            d = ci - c
            about_c += Ii + mi * (d @ d * np.eye(3) - np.outer(d, d))
        mass[k], com[k], inertia[k] = m, c, about_c
    return mass, com, inertia
