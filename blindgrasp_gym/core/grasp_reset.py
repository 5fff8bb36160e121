"""The simulated scene and the settled grasp every episode starts from.

:class:`GraspScene` owns the MuJoCo models of one hand (one per object shape, built on first
use), the object's ids and the fingertip readers, and resets to a settled force-closure grasp:
sample the object (``randomize``), place it, solve the finger IK (:mod:`.grasp_init`) and run a
holding controller until everything is at rest. This is reset machinery and reads the simulator
freely; what a policy observes is built elsewhere (:mod:`.layout`). The simulated env and the
simulated CAN device (:mod:`blindgrasp_gym.hardware.sim_device`) both start from it.
"""

from __future__ import annotations

import math
from dataclasses import replace
from collections.abc import Callable

import mujoco
import numpy as np

from ..models.hands import HandSpec
from ..models.objects import ObjectSpec, object_spec
from ..models.scene import (IDEAL_CONTACT, OBJECT_BODY, OBJECT_GEOM, SceneOptions, build_scene,
                            tip_site_name)
from ..sensing.tactile import TactileReader
from .grasp_init import FingerChain, solve_finger_ik
from .layout import grasp_targets, object_rotation

__all__ = ["GraspScene", "RANDOM_FRICTION", "Touch", "object_with"]

#: μ drawn by ``randomize=True`` (uniform). Its lower end is the friction guess of the robust
#: safety filter (Assumption 5.10: μ̂ is a lower bound on μ).
RANDOM_FRICTION = (0.7, 1.0)

#: data → (contact found (n,), normals (n, 3), points (n, 3)): how settling reads touch.
Touch = Callable[[mujoco.MjData], "tuple[np.ndarray, np.ndarray, np.ndarray] | None"]


def object_with(base: ObjectSpec, mass: float | None = None,
                friction: float | None = None) -> ObjectSpec:
    """``base`` with another mass (kg; the inertia scales with it) and/or friction μ; a bad
    value is a ``ValueError`` naming it."""
    if mass is not None:
        if not (np.isfinite(mass) and mass > 0):
            raise ValueError(f"object_mass must be > 0 kg, got {mass}")
        inertia = base.inertia
        if inertia is not None:
            inertia = tuple(np.asarray(inertia) * mass / base.mass)
        base = replace(base, mass=float(mass), inertia=inertia)
    if friction is not None:
        if not (np.isfinite(friction) and friction > 0):
            raise ValueError(f"friction must be > 0, got {friction}")
        base = replace(base, friction=float(friction))
    return base


class GraspScene:
    """The simulated hand and object (``model``/``data`` of the current object shape)."""

    def __init__(self, hand: HandSpec, options: SceneOptions, object_base: ObjectSpec):
        self.hand = hand
        self.options = options
        self.object_base = object_base
        self.fingers = [f.name for f in hand.grasping_fingers]
        self.radii = np.array([f.tip_radius for f in hand.grasping_fingers])
        self.n_joints = hand.n_joints
        self.u_max = hand.torque_limit
        self.q_min, self.q_max = hand.q_min, hand.q_max
        self._models: dict[str, tuple[mujoco.MjModel, mujoco.MjData]] = {}
        #: the torque that holds the settled grasp (N·m), after :meth:`try_grasp`
        self.u_hold = np.zeros(hand.n_joints)
        self.use_model(object_base.shape)

    # ------------------------------------------------------------------ models
    def use_model(self, shape: str) -> None:
        """Switch to the model of object shape ``shape`` (built once)."""
        if shape not in self._models:
            spec = self.object_base if self.object_base.shape == shape else next(
                object_spec(n) for n in self.hand.random_objects if object_spec(n).shape == shape)
            model = build_scene(self.hand, spec, self.options)
            self._models[shape] = (model, mujoco.MjData(model))
        self.model, self.data = self._models[shape]
        m = self.model
        self.obj_body = m.body(OBJECT_BODY).id
        self.obj_geom = m.geom(OBJECT_GEOM).id
        self.obj_qadr = int(m.jnt_qposadr[m.body_jntadr[self.obj_body]])
        self.obj_dadr = int(m.jnt_dofadr[m.body_jntadr[self.obj_body]])
        self.reader = TactileReader(m, self.fingers, self.obj_body)
        self.chains = [FingerChain(m, [j.name for j in f.joints], tip_site_name(f.name))
                       for f in self.hand.grasping_fingers]
        self.frame_sites = self.reader.site[list(self.hand.frame_order)]
        self.tip_geoms = [m.geom(f"{f}_tip_geom").id for f in self.fingers]

    # ------------------------------------------------------------------ objects
    def sample_object(self, rng: np.random.Generator, randomize: bool) -> ObjectSpec:
        """The episode's object: the base object, or with ``randomize`` a preset of the hand's
        list with mass ×U(0.5, 1.5), friction U(:data:`RANDOM_FRICTION`) and (boxes) a COM
        offset of up to 10 % of the half-extents."""
        if not randomize:
            return self.object_base
        names = self.hand.random_objects
        base = object_spec(names[int(rng.integers(len(names)))])
        mass = base.mass * rng.uniform(0.5, 1.5)
        inertia = None if base.inertia is None else tuple(np.asarray(base.inertia) * mass / base.mass)
        he = base.half_extent()
        com = tuple(rng.uniform(-0.1, 0.1, 3) * he) if base.shape == "box" else (0.0, 0.0, 0.0)
        return replace(base, mass=mass, inertia=inertia, friction=rng.uniform(*RANDOM_FRICTION),
                       com_offset=com)

    def apply_object(self, obj: ObjectSpec) -> None:
        """Write ``obj``'s mass properties, friction and size into the current model."""
        m = self.model
        b, g = self.obj_body, self.obj_geom
        m.body_mass[b] = obj.mass
        m.body_inertia[b] = obj.principal_inertia()
        m.body_ipos[b] = obj.com_offset
        # The ideal contact (Assumption 4.3) does not slip: a μ no grasp force reaches.
        m.geom_friction[g, 0] = (IDEAL_CONTACT["friction"] if self.options.contact == "ideal"
                                 else obj.friction)
        if obj.shape == "box":
            m.geom_size[g] = 0.5 * np.asarray(obj.size)
        elif obj.shape == "sphere":
            m.geom_size[g] = [obj.size[0], 0, 0]
        else:
            m.geom_size[g] = [obj.size[0], 0.5 * obj.size[1], 0]
        m.geom_rbound[g] = float(np.linalg.norm(obj.half_extent()))
        m.geom_aabb[g] = np.concatenate([np.zeros(3), obj.half_extent()])
        mujoco.mj_setConst(m, self.data)

    # ------------------------------------------------------------------ the grasp
    def try_grasp(self, obj: ObjectSpec, rng: np.random.Generator, jitter: bool, *,
                  control_dt: float, frame_skip: int, slip_speed: float,
                  touch: Touch | None = None) -> str | None:
        """Place hand and object in a settled grasp; None on success, else the reason.

        1. The object at the hand's grasp centre (jittered: ±2 % L, ±0.1 rad about gravity).
        2. Per grasping finger, a ray from the object centre along its (jittered) approach
           direction; the fingertip-centre target is where it leaves the surface, p_c + (r − δ) n.
        3. Finger IK within the joint limits; the contact must lie well inside the hemisphere.
        4. :meth:`settle`.
        """
        m, d = self.model, self.data
        L = self.hand.length_scale
        R_obj = object_rotation(self.hand, obj)
        center = np.asarray(self.hand.grasp_center, float).copy()
        dirs = np.asarray(self.hand.approach, float).copy()
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        if jitter:
            center += rng.uniform(-0.02, 0.02, 3) * L
            ang = rng.uniform(-0.1, 0.1)
            g = -np.asarray(self.hand.gravity_dir, float)
            K = np.array([[0, -g[2], g[1]], [g[2], 0, -g[0]], [-g[1], g[0], 0]])
            R_obj = (np.eye(3) + np.sin(ang) * K + (1 - np.cos(ang)) * K @ K) @ R_obj
            dirs = dirs + rng.uniform(-0.08, 0.08, dirs.shape)
            dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        squeeze = 0.005 * self.radii.min()
        tips, normals = grasp_targets(self.hand, obj, center, R_obj, dirs, squeeze)
        mujoco.mj_resetData(m, d)
        d.ctrl[self.n_joints:] = 1.0      # the ideal contact's adhesion (none when physical)
        q_mid = 0.5 * (self.q_min + self.q_max)
        d.qpos[:self.n_joints] = q_mid
        for i, ch in enumerate(self.chains):
            q0 = d.qpos[ch.qadr].copy()
            q, err = solve_finger_ik(m, d, ch, tips[i], rng, q0)
            if err > 1e-3 * L:
                return "ik_unreachable"
            d.qpos[ch.qadr] = q
        mujoco.mj_kinematics(m, d)
        for i, ch in enumerate(self.chains):
            z = d.site_xmat[ch.site_id].reshape(3, 3)[:, 2]
            if float(-normals[i] @ z) < np.cos(np.deg2rad(60)):
                return "contact_near_fingertip_edge"
        # Object pose: geometric centre at `center`, orientation R_obj.
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, R_obj.ravel())
        d.qpos[self.obj_qadr:self.obj_qadr + 3] = center
        d.qpos[self.obj_qadr + 3:self.obj_qadr + 7] = quat
        d.qvel[:] = 0
        mujoco.mj_forward(m, d)
        return self.settle(obj, control_dt=control_dt, frame_skip=frame_skip,
                           slip_speed=slip_speed, touch=touch)

    def settle(self, obj: ObjectSpec, *, control_dt: float, frame_skip: int, slip_speed: float,
               touch: Touch | None = None) -> str | None:
        """Run the holding controller until the grasp is at rest; None on success.

        Holding forces (privileged, reset only): a squeeze λ along each measured contact normal,
        balanced by the minimum-norm correction G⁺(−w_g − G f) so that the contact forces
        cancel gravity w_g on the object (grasp map (3.3) about the object's COM). ``touch``
        reads the contacts (the env passes its compiled snapshot; default: the tactile reader).
        """
        m, d = self.model, self.data
        n = len(self.fingers)
        g = m.opt.gravity.copy()
        w_g = np.concatenate([obj.mass * g, np.zeros(3)])
        L = self.hand.length_scale
        # Squeeze with at least the object's weight per finger (more when friction is low).
        lam = max(self.hand.squeeze_gain * 0.2 * L,
                  3.0 * obj.mass * np.linalg.norm(g) / (n * min(obj.friction, 1.0)))
        steps = int(round(2.5 / control_dt))
        check_every = int(round(0.1 / control_dt))
        m_diag = m.dof_M0[:self.n_joints]  # joint-space inertia diagonal at qpos0
        jac = np.zeros((3, m.nv))
        G = np.zeros((6, 3 * n))
        for i in range(n):
            G[:3, 3 * i:3 * i + 3] = np.eye(3)
        for k in range(steps):
            res = touch(d) if touch is not None else None
            if res is not None:
                found, normal, point = res
            else:
                rd = self.reader.read(d)
                found, normal, point = rd.found, rd.normal, rd.point
            p_t = d.site_xpos[self.reader.site]
            normals = np.where(found[:, None], normal, 0.0)
            # Fingertips not yet touching move towards the fingertip centroid.
            towards = p_t.mean(axis=0) - p_t
            towards /= np.linalg.norm(towards, axis=1, keepdims=True)
            dirs = np.where(found[:, None], normals, towards)
            f = lam * dirs
            com = d.xipos[self.obj_body]
            pc = np.where(found[:, None], point, p_t)
            for i in range(n):
                r_ = pc[i] - com
                G[3:, 3 * i:3 * i + 3] = np.array([[0, -r_[2], r_[1]], [r_[2], 0, -r_[0]],
                                                   [-r_[1], r_[0], 0]])
            f = f.ravel()
            f += np.linalg.lstsq(G, -w_g - G @ f, rcond=None)[0]
            f = f.reshape(n, 3)
            u = np.zeros(self.n_joints)
            for i, ch in enumerate(self.chains):
                # J_h,i of (3.1): the fingertip's Jacobian at the contact point.
                mujoco.mj_jac(m, d, jac, None, pc[i], self.reader.tip_body[i])
                u[ch.dadr] += jac[:, ch.dadr].T @ f[i]
            # Joint damping (time constant 20 ms) during settling only, to come to rest quickly,
            # and the hand's own gravity when it is not compensated (hand_gravity=True).
            nj = self.n_joints
            u[:nj] -= m_diag / 0.02 * d.qvel[:nj]
            u[:nj] += d.qfrc_bias[:nj] - d.qfrc_gravcomp[:nj]
            d.ctrl[:nj] = np.minimum(np.maximum(u, -self.u_max), self.u_max)
            mujoco.mj_step(m, d, nstep=frame_skip)
            if not math.isfinite(d.qacc.sum()):
                return "unstable"
            if k >= 0.3 / control_dt and k % check_every == 0 and self.at_rest():
                break
        mujoco.mj_forward(m, d)
        self.u_hold = d.ctrl[:self.n_joints].copy()
        smp = self.reader.sample(d)
        if not all(smp.found):
            return "contact_missing"
        if not self.at_rest():
            return "object_moving"
        if max(smp.slip_speed) > slip_speed:
            return "slipping"
        if min(smp.margin) < 0.1:
            return "near_fingertip_edge"
        return None

    def object_state(self) -> tuple[np.ndarray, ...]:
        """The object's true state now (privileged): position, COM, quaternion, linear and
        angular velocity (world frame; the free joint's ω is in the body frame)."""
        d, a, da, b = self.data, self.obj_qadr, self.obj_dadr, self.obj_body
        v = d.qvel[da:da + 6]
        return (d.xpos[b].copy(), d.xipos[b].copy(), d.qpos[a + 3:a + 7].copy(), v[:3].copy(),
                d.xmat[b].reshape(3, 3) @ v[3:])

    def at_rest(self) -> bool:
        """Object and fingers still: ‖v‖ < 0.002 L/s, ‖ω‖ < 0.05 rad/s, |q̇| < 0.02 rad/s."""
        d, L = self.data, self.hand.length_scale
        v = d.qvel[self.obj_dadr:self.obj_dadr + 6]
        return bool(np.linalg.norm(v[:3]) < 0.002 * L and np.linalg.norm(v[3:]) < 0.05
                    and np.abs(d.qvel[:self.n_joints]).max() < 0.02)

    def reset(self, rng: np.random.Generator, randomize: bool, *, control_dt: float,
              frame_skip: int, slip_speed: float,
              touch_for: Callable[[str], Touch | None] | None = None) -> ObjectSpec:
        """Sample an object and settle a grasp of it (up to 20 attempts, jittered after the
        first); the settled object. ``touch_for(shape)``: the touch reader for a model."""
        reason = "no attempt"
        for attempt in range(20):
            obj = self.sample_object(rng, randomize)
            self.use_model(obj.shape)
            self.apply_object(obj)
            touch = touch_for(obj.shape) if touch_for is not None else None
            reason = self.try_grasp(obj, rng, jitter=randomize or attempt > 0,
                                    control_dt=control_dt, frame_skip=frame_skip,
                                    slip_speed=slip_speed, touch=touch)
            if reason is None:
                return obj
        raise RuntimeError(f"could not settle a grasp for {self.hand.name} with object "
                           f"{obj.name!r} after 20 attempts (last: {reason}); check the "
                           "object size/mass against the hand")
