"""Build MuJoCo models with ``mujoco.MjSpec`` from :mod:`hands` and :mod:`objects` data.

Two products:

* :func:`build_scene` — hand + free object, the simulator the environment steps.
* :func:`build_nominal_hand` — the hand alone, optionally with perturbed link lengths and masses:
  the *nominal* model controllers and the safety filter compute J_h, M_h, C_h q̇ and gravity from
  (docs/design.md, 'Nominal model'). It has the same joint order and fingertip sites as the scene.

Contact (docs/design.md, 'Physics and contact'; thesis §3.1): point contact with Coulomb
friction — ``condim=3``, elliptic cone, high ``impratio`` so sticking contacts do not creep. Only
fingertip–object pairs collide.
Hand link gravity is compensated (``gravcomp``) unless ``hand_gravity=True``; τ_e = −β q̇ is the
joint ``damping``; static joint friction is ``frictionloss``.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from .hands import HandSpec
from .objects import ObjectSpec

__all__ = ["SceneOptions", "IDEAL_CONTACT", "CONTACT_MODES", "build_scene", "build_nominal_hand", "tip_site_name", "tip_geom_name",
           "OBJECT_BODY", "OBJECT_GEOM"]

OBJECT_BODY = "object"
OBJECT_GEOM = "object_geom"
_TIP_CONTYPE, _OBJ_CONTYPE = 2, 1


def tip_site_name(finger: str) -> str:
    return f"{finger}_tip"


def tip_geom_name(finger: str) -> str:
    return f"{finger}_tip_geom"


@dataclass(frozen=True)
class SceneOptions:
    """Physics options.

    timestep        physics step (s).
    hand_gravity    ``False`` compensates hand-link gravity (the thesis simulations).
    joint_damping   β in τ_e = −β q̇ (N·m·s/rad).
    joint_friction  static joint friction (N·m), MuJoCo ``frictionloss``.
    joint_armature  reflected rotor inertia added to every joint (kg·m²), MuJoCo ``armature``;
                    None: the hand's own value (:attr:`HandSpec.joint_armature`).
    impratio        frictional-to-normal impedance ratio; high values stop sticking contacts
                    from creeping.
    gravity         m/s², along the hand's gravity direction.
    contact         ``"physical"`` (Coulomb friction with the object's μ; fingertips may slip
                    and let go) or ``"ideal"``: the chapter-4 contact of Assumption 4.3 —
                    fingertips roll on the object but neither slip nor lose contact, so the
                    grasp constraint (3.6) holds. Built from MuJoCo's parts
                    (:data:`IDEAL_CONTACT`): a friction coefficient no grasp force reaches, the
                    no-slip solver, and an adhesion actuator on each grasping fingertip that
                    holds it on the surface (``docs/reproductions.md`` measures how well (3.6)
                    holds and what it costs).
    """

    timestep: float = 0.0005
    hand_gravity: bool = False
    joint_damping: float = 0.0
    joint_friction: float = 0.0
    joint_armature: float | None = None
    impratio: float = 50.0
    gravity: float = 9.81
    contact: str = "physical"


#: The ideal (Assumption 4.3) contact's parts: the friction coefficient of the fingertip–object
#: contact, MuJoCo's no-slip solver iterations, and each fingertip's adhesion force as a multiple
#: of the largest fingertip force the hand's torques make (u_max / length scale).
IDEAL_CONTACT = {"friction": 20.0, "noslip_iterations": 20, "adhesion_gain": 3.0}
CONTACT_MODES = ("physical", "ideal")


def _quat_z_to(v: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) rotating +z onto the direction of ``v``."""
    v = np.asarray(v, dtype=float)
    v = v / np.linalg.norm(v)
    z = np.array([0.0, 0.0, 1.0])
    c = float(z @ v)
    if c < -1.0 + 1e-12:
        return np.array([0.0, 1.0, 0.0, 0.0])
    axis = np.cross(z, v)
    q = np.array([1.0 + c, *axis])
    return q / np.linalg.norm(q)


def _mat_to_quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).ravel())
    return q


def _new_spec(hand: HandSpec, options: SceneOptions) -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.modelname = hand.name
    spec.compiler.degree = False  # every angle in this package is in radians
    spec.compiler.autolimits = True
    opt = spec.option
    opt.timestep = options.timestep
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    opt.impratio = options.impratio
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
    opt.gravity = options.gravity * np.asarray(hand.gravity_dir, dtype=float)
    if options.contact not in CONTACT_MODES:
        raise ValueError(f"contact={options.contact!r}; choose one of {CONTACT_MODES}")
    if options.contact == "ideal":
        opt.noslip_iterations = IDEAL_CONTACT["noslip_iterations"]
    return spec


def _add_hand(spec: mujoco.MjSpec, hand: HandSpec, options: SceneOptions) -> None:
    world = spec.worldbody
    palm = world.add_body(name="palm", pos=list(hand.palm_pos))
    palm.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=list(hand.palm_half_size),
                  contype=0, conaffinity=0, mass=0, rgba=[0.35, 0.35, 0.4, 1.0])
    gravcomp = 0.0 if options.hand_gravity else 1.0
    for finger in hand.fingers:
        R = np.asarray(finger.base_rot, dtype=float)
        parent = world.add_body(name=f"{finger.name}_base", pos=list(finger.base_pos),
                                quat=list(_mat_to_quat(R)))
        for k, seg in enumerate(finger.segments):
            body = parent.add_body(name=f"{finger.name}_seg{k}")
            if k > 0:
                body.pos = list(finger.segments[k - 1].offset)
            for j in seg.joints:
                body.add_joint(name=j.name, type=mujoco.mjtJoint.mjJNT_HINGE, axis=list(j.axis),
                               range=list(j.range), limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                               damping=options.joint_damping,
                               frictionloss=options.joint_friction,
                               armature=(hand.joint_armature if options.joint_armature is None
                                         else options.joint_armature))
            off = np.asarray(seg.offset, dtype=float)
            body.mass = seg.mass
            body.ipos = list(0.5 * off)
            body.iquat = list(_quat_z_to(off))
            body.inertia = list(seg.principal_inertia())
            body.explicitinertial = True
            body.gravcomp = gravcomp
            half = 0.5 * seg.width
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.9 * half, 0, 0],
                          fromto=[0, 0, 0, *off], contype=0, conaffinity=0, mass=0,
                          rgba=[0.75, 0.75, 0.8, 1.0])
            parent = body
        # Fingertip: a body at the end of the last link carrying the hemisphere and the frame ℱ_i.
        last = finger.segments[-1]
        tip = parent.add_body(name=f"{finger.name}_tip_body", pos=list(last.offset),
                              quat=list(_quat_z_to(last.offset)))
        # A small mass keeps the fingertip body well defined (docs/design.md, 'Physics and
        # contact': every moving body needs positive mass); the link mass of table 3.x already
        # includes the fingertip.
        tip.mass = 1e-3 * last.mass
        tip.inertia = [1e-9, 1e-9, 1e-9]
        tip.explicitinertial = True
        tip.gravcomp = gravcomp
        r = finger.tip_radius
        tip.add_geom(name=tip_geom_name(finger.name), type=mujoco.mjtGeom.mjGEOM_SPHERE,
                     size=[r, 0, 0], contype=_TIP_CONTYPE if finger.grasping else 0,
                     conaffinity=0, condim=3, friction=[0.0, 0.0, 0.0], mass=0,
                     solref=[0.002, 1.0], solimp=[0.95, 0.99, r / 60.0, 0.5, 2.0],
                     rgba=[0.9, 0.55, 0.2, 1.0] if finger.grasping else [0.6, 0.6, 0.6, 1.0])
        tip.add_site(name=tip_site_name(finger.name), size=[0.1 * r, 0, 0],
                     rgba=[0.1, 0.1, 0.1, 1.0])
    for finger in hand.fingers:
        for j in finger.joints:
            spec.add_actuator(name=j.name, target=j.name,
                              trntype=mujoco.mjtTrn.mjTRN_JOINT,
                              ctrlrange=[-hand.torque_limit, hand.torque_limit],
                              ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE, gear=[1, 0, 0, 0, 0, 0])
        for j in finger.joints:
            spec.add_sensor(name=f"{j.name}_pos", type=mujoco.mjtSensor.mjSENS_JOINTPOS,
                            objtype=mujoco.mjtObj.mjOBJ_JOINT, objname=j.name)
    for finger in hand.fingers:
        for j in finger.joints:
            spec.add_sensor(name=f"{j.name}_vel", type=mujoco.mjtSensor.mjSENS_JOINTVEL,
                            objtype=mujoco.mjtObj.mjOBJ_JOINT, objname=j.name)


# Bit mask of the contact sensor's data fields: found, force, torque, dist, pos, normal, tangent.
CONTACT_SENSOR_FIELDS = ("found", "force", "torque", "dist", "pos", "normal", "tangent")
CONTACT_SENSOR_DIM = 17


def _add_object(spec: mujoco.MjSpec, obj: ObjectSpec, pos: np.ndarray, tip_radius: float) -> None:
    body = spec.worldbody.add_body(name=OBJECT_BODY, pos=list(pos))
    body.add_freejoint(name="object_free")
    body.simple = False  # the COM offset is changed in place on reset (mj_setConst)
    body.mass = obj.mass
    body.ipos = list(obj.com_offset)
    body.inertia = list(obj.principal_inertia())
    body.explicitinertial = True
    if obj.shape == "box":
        gtype, size = mujoco.mjtGeom.mjGEOM_BOX, list(0.5 * np.asarray(obj.size))
    elif obj.shape == "sphere":
        gtype, size = mujoco.mjtGeom.mjGEOM_SPHERE, [obj.size[0], 0, 0]
    else:
        gtype, size = mujoco.mjtGeom.mjGEOM_CYLINDER, [obj.size[0], 0.5 * obj.size[1], 0]
    body.add_geom(name=OBJECT_GEOM, type=gtype, size=size, contype=_OBJ_CONTYPE,
                  conaffinity=_TIP_CONTYPE, condim=3, priority=1,
                  friction=[obj.friction, 0.005, 0.0001], mass=0,
                  # The higher-priority geom's contact parameters are used: stiff, with the
                  # impedance width scaled to the fingertip (r/60) so penetration stays ≪ r.
                  solref=[0.002, 1.0], solimp=[0.95, 0.99, tip_radius / 60.0, 0.5, 2.0],
                  rgba=[0.2, 0.5, 0.85, 0.6])


def build_scene(hand: HandSpec, obj: ObjectSpec, options: SceneOptions = SceneOptions(),
                object_pos: np.ndarray | None = None) -> mujoco.MjModel:
    """Compile the hand + object model.

    Joint order: the hand's joints in :attr:`HandSpec.joint_names` order, then the object's free
    joint (qpos[m:m+7] = position, quaternion). ``sensordata`` holds q (m), q̇ (m), then one
    17-wide contact sensor per grasping fingertip (fields :data:`CONTACT_SENSOR_FIELDS`).
    """
    spec = _new_spec(hand, options)
    _add_hand(spec, hand, options)
    r_tip = min(f.tip_radius for f in hand.grasping_fingers)
    _add_object(spec, obj, np.zeros(3) if object_pos is None else object_pos, r_tip)
    if options.contact == "ideal":
        # After the m joint motors: ctrl[m:] are the fingertips' adhesion, held at 1.
        gain = IDEAL_CONTACT["adhesion_gain"] * hand.torque_limit / hand.length_scale
        for finger in hand.grasping_fingers:
            spec.add_actuator(name=f"{finger.name}_adhesion", target=f"{finger.name}_tip_body",
                              trntype=mujoco.mjtTrn.mjTRN_BODY,
                              gaintype=mujoco.mjtGain.mjGAIN_FIXED,
                              biastype=mujoco.mjtBias.mjBIAS_NONE,
                              gainprm=[gain] + [0.0] * 9, ctrlrange=[0.0, 1.0],
                              ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE)
    mask = sum(1 << i for i in range(len(CONTACT_SENSOR_FIELDS)))
    for finger in hand.grasping_fingers:
        spec.add_sensor(name=f"{finger.name}_touch", type=mujoco.mjtSensor.mjSENS_CONTACT,
                        objtype=mujoco.mjtObj.mjOBJ_GEOM, objname=tip_geom_name(finger.name),
                        reftype=mujoco.mjtObj.mjOBJ_GEOM, refname=OBJECT_GEOM,
                        intprm=[mask, 1, 1] + [0] * (len(spec.sensors[0].intprm) - 3))
    # Lights and a camera for rendering.
    extent = float(np.max(np.abs(hand.palm_half_size))) * 4
    spec.worldbody.add_light(pos=[0, -extent, 2 * extent], dir=[0, 0.5, -1.0])
    spec.worldbody.add_light(pos=[extent, extent, 2 * extent], dir=[-0.5, -0.5, -1.0])
    spec.visual.global_.offwidth = 640
    spec.visual.global_.offheight = 480
    return spec.compile()


def build_nominal_hand(hand: HandSpec, options: SceneOptions = SceneOptions(),
                       length_scale: np.ndarray | float = 1.0,
                       mass_scale: np.ndarray | float = 1.0) -> mujoco.MjModel:
    """The hand alone, for model-based controllers (docs/design.md, 'Nominal model').

    ``length_scale`` / ``mass_scale`` multiply each segment's length / mass (a scalar or one
    factor per segment in finger order), e.g. ``1 + 0.05 * rng.standard_normal(n)`` for a
    perturbed nominal model.
    """
    n = hand.n_segments
    ls = np.broadcast_to(np.asarray(length_scale, dtype=float), (n,))
    ms = np.broadcast_to(np.asarray(mass_scale, dtype=float), (n,))
    nominal = hand.scaled_links(ls, ms)
    spec = _new_spec(nominal, options)
    spec.modelname = f"{hand.name}_nominal"
    _add_hand(spec, nominal, options)
    return spec.compile()
