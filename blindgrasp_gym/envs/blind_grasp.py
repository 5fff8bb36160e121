"""``BlindGraspEnv``: a fully actuated hand holds an object it cannot see.

The class docstring is the user manual; :data:`ENV_DOC_TABLES` in the README mirror it.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any, Sequence

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle

from ..grasp.fingertip_surface import surface_coordinates
from ..grasp.task_frame import task_state_floats, virtual_frame_rotation
from ..models.hands import HandSpec, hand_spec
from ..models.objects import OBJECT_PRESETS, ObjectSpec, object_spec
from ..models.scene import OBJECT_BODY, OBJECT_GEOM, SceneOptions, build_scene, tip_site_name
from ..sensing.snapshot import StepSnapshot, check_model, load_kernel
from ..sensing.tactile import TACTILE_FIELDS, TACTILE_WIDTH, TactileReader, TactileSample
from .grasp_init import FingerChain, ray_surface_point, solve_finger_ik
from .tasks import TASKS, Task, make_task

__all__ = ["BlindGraspEnv", "TACTILE_FIELDS", "FAILURE_REASONS"]

FAILURE_REASONS = ("contact_lost", "off_fingertip", "dropped", "unstable")
_WARNINGS = (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS,
             mujoco.mjtWarning.mjWARN_BADQVEL)

_KWARGS: dict[str, tuple[tuple[type, ...], str]] = {
    "hand": ((str,), "HandModel1 | Allegro10x | Allegro"),
    "task": ((str,), " | ".join(TASKS)),
    "object": ((str, dict, ObjectSpec, type(None)),
               "a preset name (" + ", ".join(sorted(OBJECT_PRESETS)) + "), a dict or ObjectSpec"),
    "object_mass": ((int, float, type(None)), "kg > 0"),
    "friction": ((int, float, type(None)), "μ > 0"),
    "delta_r": ((list, tuple, np.ndarray, type(None)), "6 numbers (m, m, m, rad, rad, rad)"),
    "tactile": ((bool,), "True | False"),
    "tactile_noise": ((int, float, dict), "std ≥ 0 or {location, normal, force, force_quantum}"),
    "control_dt": ((int, float), "s, a multiple of physics_dt"),
    "physics_dt": ((int, float), "s"),
    "hand_gravity": ((bool,), "True | False"),
    "joint_damping": ((int, float), "β ≥ 0 (N·m·s/rad)"),
    "joint_friction": ((int, float), "≥ 0 (N·m)"),
    "joint_armature": ((int, float, type(None)), "≥ 0 (kg·m²) or None (the hand's value)"),
    "randomize": ((bool,), "True | False"),
    "horizon_s": ((int, float), "s > 0"),
    "contact_grace_s": ((int, float), "s ≥ 0"),
    "slip_speed": ((int, float, type(None)), "m/s > 0"),
    "task_kwargs": ((dict, type(None)), "dict passed to the task"),
    "render_mode": ((str, type(None)), "None | 'rgb_array' | 'human'"),
    "width": ((int,), "pixels"),
    "height": ((int,), "pixels"),
}


#: μ drawn by ``randomize=True`` (uniform). Its lower end is the friction guess of the robust
#: safety filter (Assumption 5.10: μ̂ is a lower bound on μ).
RANDOM_FRICTION = (0.7, 1.0)


def _check_kwargs(kwargs: dict[str, Any]) -> None:
    """The value types of the env's keyword parameters (unknown names are Python's own
    ``TypeError``, raised by the signature)."""
    for k, v in kwargs.items():
        types, accepted = _KWARGS[k]
        if isinstance(v, bool) and bool not in types:
            raise TypeError(f"{k}={v!r}: expected {accepted}")
        if not isinstance(v, types):
            raise TypeError(f"{k}={v!r} has type {type(v).__name__}; expected {accepted}")


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation matrix taking unit vector a onto unit vector b."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(a @ b)
    if c > 1 - 1e-12:
        return np.eye(3)
    if c < -1 + 1e-12:
        p = np.eye(3)[np.argmin(np.abs(a))]
        k = np.cross(a, p)
        k /= np.linalg.norm(k)
        return 2 * np.outer(k, k) - np.eye(3)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1 + c)


class BlindGraspEnv(gym.Env, EzPickle):
    r"""A fully actuated robotic hand holds an object in a fingertip grasp and must manipulate it
    while sensing only its joints and fingertips (thesis ch. 3–6, tactile-based blind grasping).

    ## Description
    The hand (``HandModel1``: 3 fingers × 3 joints; ``Allegro10x``: index, middle, thumb × 4;
    ``Allegro``: 4 × 4 at real scale, grasping with index, middle, thumb) holds a rigid object
    with hemispherical fingertips (point contacts with Coulomb friction). The task sets a
    reference r(t) for the *task-frame state* x = (p_a, γ_a) of (4.10)–(4.12) — the fingertip
    centroid and the orientation of the fingertip triangle, a function of q only. The policy
    never observes the object: not its pose, velocity, mass, shape or friction. Privileged truth
    is in ``info`` for evaluation.

    ## Action Space
    ``Box(-u_max, u_max, (m,), float32)``: joint torques in N·m, one per joint in
    ``env.unwrapped.joint_names`` order (u_max = 10 for HandModel1, 70 for Allegro10x, 0.70 for
    Allegro). Out-of-range torques are clipped; ``info["action_clipped"]`` says so.
    NaN/inf, a wrong shape or a non-float dtype raise ``ValueError``.

    | index | joint (HandModel1) | min | max | unit |
    |---|---|---|---|---|
    | 3i + 0 | ``f<i>_j0``: base flexion of finger i | −u_max | u_max | N·m |
    | 3i + 1 | ``f<i>_j1``: base abduction | −u_max | u_max | N·m |
    | 3i + 2 | ``f<i>_j2``: flexion between the links | −u_max | u_max | N·m |

    Allegro10x / Allegro: 4i + k is joint ``<finger>_j<k>`` (k = 0 abduction, 1–3 flexion; thumb
    j0 rotation, j1 abduction, j2–j3 flexion) for fingers (index, middle[, ring], thumb).

    ## Observation Space
    ``Box(-inf, inf, (N,), float32)``; ``env.unwrapped.obs_layout`` maps each name to its slice.

    | name | size | meaning | unit |
    |---|---|---|---|
    | ``q`` | m | joint angles | rad |
    | ``qdot`` | m | joint velocities | rad/s |
    | ``<finger>/contact`` | 1 | fingertip touches the object (0/1) | – |
    | ``<finger>/location`` | 3 | contact point in the fingertip frame ℱ_i | m |
    | ``<finger>/xi`` | 2 | fingertip surface coordinates (a, b), §6.5.1 | rad |
    | ``<finger>/normal`` | 3 | contact normal (fingertip → object) in 𝒫 | – |
    | ``<finger>/force`` | 3 | contact force on the object in 𝒫 | N |
    | ``<finger>/force_normal`` | 1 | f_n | N |
    | ``<finger>/force_tangential`` | 1 | ‖f_t‖ | N |
    | ``<finger>/slip`` | 1 | contact sliding (0/1) | – |
    | ``x`` | 6 | task-frame state (p_a, γ_a), (4.10)–(4.12) | m, rad |
    | ``r`` | 6 | reference | m, rad |
    | ``e`` | 6 | error e = x − r | m, rad |

    The tactile rows exist for each grasping finger unless ``tactile=False`` (proprioception-only
    blind grasping). Tactile values are zero when there is no contact. All entries are sampled at
    the start of the final physics substep of the control period (one coherent snapshot).

    ## Rewards
    ``reward = tracking + control + failure``: tracking = −(‖e_p‖ / L + 0.25 ‖e_γ‖) with L the
    hand's length scale (1 m; 0.1 m for the real Allegro), control = −1e-3 ‖u / u_max‖²,
    failure = −10 on the terminating step. ``info["reward_tracking" | "reward_control" |
    "reward_failure"]`` hold the terms. ``info["cost"]`` is 1.0 on any step with a grasp
    constraint violated (slip, joint limit, contact off the fingertip, contact lost) — the
    Safety-Gymnasium convention.

    ## Starting State
    A settled force-closure fingertip grasp: every grasping fingertip in contact, no slip, object
    at rest under gravity. With ``randomize=True`` the object (from the hand's preset list), its
    mass (×U(0.5, 1.5)), friction (U(0.7, 1.0)), centre-of-mass offset and the grasp placement
    are drawn from the seeded ``np_random``.

    ## Episode End
    Termination with ``info["failure"]`` ∈ {``contact_lost`` (a grasping fingertip out of contact
    longer than ``contact_grace_s``), ``off_fingertip`` (contact outside the fingertip
    hemisphere), ``dropped``, ``unstable`` (non-finite or diverging physics)}. Truncation when
    the simulated time reaches ``horizon_s`` (kept in the env so the keyword always applies).

    ## Arguments
    | parameter | type | default | description |
    |---|---|---|---|
    | ``hand`` | str | ``"HandModel1"`` | ``HandModel1``, ``Allegro10x``, ``Allegro`` |
    | ``task`` | str | ``"setpoint"`` | ``setpoint``, ``trajectory``, ``disturbance``, ``twist_and_pull``, ``reorient`` |
    | ``object`` | str / dict / ObjectSpec | hand's default | preset name or object spec |
    | ``object_mass`` | float | preset | object mass (kg); inertia scales with it |
    | ``friction`` | float | preset (0.9) | fingertip–object μ |
    | ``delta_r`` | 6 floats | task default | set-point change Δr (m, rad) |
    | ``tactile`` | bool | True | include the tactile channels |
    | ``tactile_noise`` | float / dict | 0 | Gaussian noise: float s → location s·r, normal s, force s·‖f‖; dict keys ``location`` (m), ``normal``, ``force`` (N), ``force_quantum`` (N) |
    | ``control_dt`` | float | 0.003 | T_s, zero-order hold (s) |
    | ``physics_dt`` | float | 0.0005 | MuJoCo timestep (s) |
    | ``hand_gravity`` | bool | False | gravity on the hand links (off: compensated) |
    | ``joint_damping`` | float | 0 | τ_e = −β q̇ (N·m·s/rad) |
    | ``joint_friction`` | float | 0 | static joint friction (N·m) |
    | ``joint_armature`` | float | hand's | reflected rotor inertia per joint (kg·m²) |
    | ``randomize`` | bool | False | randomise object and grasp on reset |
    | ``horizon_s`` | float | 15 | episode length (s) |
    | ``contact_grace_s`` | float | 0.05 | allowed contact loss before failure (s) |
    | ``slip_speed`` | float | 0.005·L | sliding speed that counts as slip (m/s) |
    | ``task_kwargs`` | dict | {} | extra task parameters (e.g. ``wrench``, ``amplitude``) |
    | ``render_mode`` | str | None | ``rgb_array`` (offscreen) or ``human`` |

    ## Version History
    * v0: initial release.
    * ``Allegro-*-v1``: the real-scale Allegro has a joint armature of 3e-3 kg·m² (an assumption,
      see ``models.hands.ALLEGRO_JOINT_ARMATURE``); ``Allegro-*-v0`` keeps the bare links.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 333}

    def __init__(self, *, hand: str = "HandModel1", task: str = "setpoint",
                 object: str | dict | ObjectSpec | None = None,  # noqa: A002 (the env's word)
                 object_mass: float | None = None, friction: float | None = None,
                 delta_r: Sequence[float] | None = None, tactile: bool = True,
                 tactile_noise: float | dict = 0.0, control_dt: float = 0.003,
                 physics_dt: float = 0.0005, hand_gravity: bool = False,
                 joint_damping: float = 0.0, joint_friction: float = 0.0,
                 joint_armature: float | None = None, randomize: bool = False,
                 horizon_s: float = 15.0, contact_grace_s: float = 0.05,
                 slip_speed: float | None = None, task_kwargs: dict | None = None,
                 render_mode: str | None = None, width: int = 480, height: int = 360):
        # Explicit keyword parameters: Python itself rejects an unknown one with its standard
        # "unexpected keyword argument" TypeError, which libraries (TorchRL's GymEnv) rely on.
        kwargs: dict[str, Any] = dict(
            hand=hand, task=task, object=object, object_mass=object_mass, friction=friction,
            delta_r=delta_r, tactile=tactile, tactile_noise=tactile_noise,
            control_dt=control_dt, physics_dt=physics_dt, hand_gravity=hand_gravity,
            joint_damping=joint_damping, joint_friction=joint_friction,
            joint_armature=joint_armature, randomize=randomize, horizon_s=horizon_s,
            contact_grace_s=contact_grace_s, slip_speed=slip_speed, task_kwargs=task_kwargs,
            render_mode=render_mode, width=width, height=height)
        _check_kwargs(kwargs)
        EzPickle.__init__(self, **kwargs)
        self._renderer = None
        self._viewer = None
        hand = kwargs.get("hand", "HandModel1")
        self.hand: HandSpec = hand_spec(hand)
        task_name = kwargs.get("task", "setpoint")
        if task_name not in TASKS:
            raise ValueError(f"unknown task {task_name!r}; choose one of {sorted(TASKS)}")
        self.control_dt = float(kwargs.get("control_dt", 0.003))
        physics_dt = float(kwargs.get("physics_dt", 0.0005))
        if not (physics_dt > 0 and self.control_dt > 0):
            raise ValueError("control_dt and physics_dt must be positive seconds")
        skip = self.control_dt / physics_dt
        if abs(skip - round(skip)) > 1e-6 or round(skip) < 1:
            raise ValueError(f"control_dt={self.control_dt} must be a whole multiple of "
                             f"physics_dt={physics_dt} (e.g. 0.003 with 0.0005)")
        self.frame_skip = int(round(skip))
        self.horizon_s = float(kwargs.get("horizon_s", 15.0))
        if not self.horizon_s > 0:
            raise ValueError(f"horizon_s must be > 0 s, got {self.horizon_s}")
        self.contact_grace_s = float(kwargs.get("contact_grace_s", 0.05))
        if self.contact_grace_s < 0:
            raise ValueError("contact_grace_s must be ≥ 0 s")
        L = self.hand.length_scale
        self.slip_speed = float(kwargs.get("slip_speed") or 0.005 * L)
        self.tactile = bool(kwargs.get("tactile", True))
        #: whether the tactile force channels measure force (the hardware env's emulated touch
        #: has none); the safety filter's force-based observers need it
        self.force_sensing = self.tactile
        self.randomize = bool(kwargs.get("randomize", False))
        self._noise = self._parse_noise(kwargs.get("tactile_noise", 0.0))
        for k in ("joint_damping", "joint_friction", "joint_armature"):
            if float(kwargs.get(k) or 0.0) < 0:
                raise ValueError(f"{k} must be ≥ 0, got {kwargs[k]}")
        armature = kwargs.get("joint_armature")
        self.options = SceneOptions(timestep=physics_dt,
                                    hand_gravity=bool(kwargs.get("hand_gravity", False)),
                                    joint_damping=float(kwargs.get("joint_damping", 0.0)),
                                    joint_friction=float(kwargs.get("joint_friction", 0.0)),
                                    joint_armature=None if armature is None else float(armature))
        obj = kwargs.get("object")
        self.object_base: ObjectSpec = object_spec(obj if obj is not None
                                                   else self.hand.default_object)
        mass, mu = kwargs.get("object_mass"), kwargs.get("friction")
        if mass is not None:
            if not (np.isfinite(mass) and mass > 0):
                raise ValueError(f"object_mass must be > 0 kg, got {mass}")
            inertia = self.object_base.inertia
            if inertia is not None:
                inertia = tuple(np.asarray(inertia) * mass / self.object_base.mass)
            self.object_base = replace(self.object_base, mass=float(mass), inertia=inertia)
        if mu is not None:
            if not (np.isfinite(mu) and mu > 0):
                raise ValueError(f"friction must be > 0, got {mu}")
            self.object_base = replace(self.object_base, friction=float(mu))
        task_kwargs = dict(kwargs.get("task_kwargs") or {})
        if "wrench" in task_kwargs:
            task_kwargs["wrench_step"] = task_kwargs.pop("wrench")
        if kwargs.get("delta_r") is not None:
            if task_name != "setpoint":
                raise ValueError(f"delta_r applies to task='setpoint' only, not {task_name!r}")
            task_kwargs["delta_r"] = kwargs["delta_r"]
        try:
            self.task: Task = make_task(task_name, L, **task_kwargs)
        except TypeError as exc:
            raise TypeError(f"bad task_kwargs for task {task_name!r}: {exc}") from None

        self.fingers = [f.name for f in self.hand.grasping_fingers]
        self.radii = np.array([f.tip_radius for f in self.hand.grasping_fingers])
        self.joint_names = self.hand.joint_names
        self.n_joints = self.hand.n_joints
        self.u_max = self.hand.torque_limit
        self.q_min, self.q_max = self.hand.q_min, self.hand.q_max
        self._models: dict[str, tuple[mujoco.MjModel, mujoco.MjData]] = {}
        # The compiled step snapshot (sensing/snapshot.py), one per model; None: Python path.
        self._kernel, self._kernel_reason = load_kernel()
        self._snapshots: dict[str, StepSnapshot] = {}
        self._snap: StepSnapshot | None = None
        self._use_model(self.object_base.shape)
        self.R0 = self._nominal_frame_rotation()

        # Observation layout.
        layout: dict[str, slice] = {}
        i = 0
        m = self.n_joints

        def add(name, size):
            nonlocal i
            layout[name] = slice(i, i + size)
            i += size

        add("q", m)
        add("qdot", m)
        if self.tactile:
            for f in self.fingers:
                for field, w in TACTILE_FIELDS:
                    add(f"{f}/{field}", w)
        add("x", 6)
        add("r", 6)
        add("e", 6)
        self.obs_layout = layout
        self.obs_size = i
        self.observation_space = spaces.Box(-np.inf, np.inf, (i,), np.float32)
        self.action_space = spaces.Box(-self.u_max, self.u_max, (m,), np.float32)

        self.render_mode = kwargs.get("render_mode")
        if self.render_mode not in (None, "rgb_array", "human"):
            raise ValueError(f"render_mode={self.render_mode!r}; use None, 'rgb_array' or 'human'")
        self.width = int(kwargs.get("width", 480))
        self.height = int(kwargs.get("height", 360))
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.control_dt))}
        self.time = 0.0
        self._lost = np.zeros(len(self.fingers))
        self._obj_spec = self.object_base
        self._rel0 = (0.0, 0.0, 0.0)
        self._warn_ids = np.array([int(w) for w in _WARNINGS])
        self._warn0 = np.zeros(len(_WARNINGS), dtype=int)
        self._action_shape = (m,)
        self._wrench = None
        self._drop_distance = float(np.max(self.object_base.half_extent()))
        self._R0_list = self.R0.tolist()
        self._q_lo0, self._q_hi0 = self.q_min.tolist(), self.q_max.tolist()
        # Joint-limit violation counts beyond MuJoCo's soft-limit penetration of 1e-3 rad.
        self._q_lo = (self.q_min - 1e-3).tolist()
        self._q_hi = (self.q_max + 1e-3).tolist()
        self._noisy = any(v > 0 for v in self._noise.values())

    # ------------------------------------------------------------------ construction helpers
    @staticmethod
    def _parse_noise(noise) -> dict[str, float]:
        """Noise standard deviations: absolute (``location`` m, ``normal``, ``force`` N), relative
        (``location_rel`` × r, ``force_rel`` × ‖f‖) and the force quantum (N)."""
        out = dict.fromkeys(("location", "location_rel", "normal", "force", "force_rel",
                             "force_quantum"), 0.0)
        if isinstance(noise, dict):
            user = ("location", "normal", "force", "force_quantum")
            bad = set(noise) - set(user)
            if bad:
                raise ValueError(f"tactile_noise keys {sorted(bad)} unknown; use {list(user)}")
            out.update({k: float(v) for k, v in noise.items()})
        else:
            s = float(noise)
            out.update(location_rel=s, normal=s, force_rel=s)
        if any((not np.isfinite(v)) or v < 0 for v in out.values()):
            raise ValueError(f"tactile_noise values must be finite and ≥ 0, got {noise!r}")
        return out

    def _use_model(self, shape: str) -> None:
        if shape not in self._models:
            spec = self.object_base if self.object_base.shape == shape else next(
                object_spec(n) for n in self.hand.random_objects if object_spec(n).shape == shape)
            model = build_scene(self.hand, spec, self.options)
            self._models[shape] = (model, mujoco.MjData(model))
        self.model, self.data = self._models[shape]
        m = self.model
        self._obj_body = m.body(OBJECT_BODY).id
        self._obj_geom = m.geom(OBJECT_GEOM).id
        self._obj_qadr = m.jnt_qposadr[m.body_jntadr[self._obj_body]]
        self._obj_dadr = m.jnt_dofadr[m.body_jntadr[self._obj_body]]
        self._reader = TactileReader(m, self.fingers, self._obj_body)
        fs = self.hand.grasping_fingers
        self._chains = [FingerChain(m, [j.name for j in f.joints], tip_site_name(f.name))
                        for f in fs]
        self._frame_sites = self._reader.site[list(self.hand.frame_order)]
        if self._renderer is not None and self._renderer_model is not m:
            self._renderer.close()
            self._renderer = None

    def _nominal_grasp_targets(self, obj: ObjectSpec, center: np.ndarray, R_obj: np.ndarray,
                               dirs: np.ndarray, squeeze: float) -> tuple[np.ndarray, np.ndarray]:
        tips, normals = [], []
        for f, d in zip(self.hand.grasping_fingers, dirs):
            p, n = ray_surface_point(obj.shape, obj.size, R_obj.T @ d)
            p, n = center + R_obj @ p, R_obj @ n
            tips.append(p + (f.tip_radius - squeeze) * n)
            normals.append(n)
        return np.array(tips), np.array(normals)

    def _object_rotation(self, obj: ObjectSpec) -> np.ndarray:
        if obj.shape == "box" and max(obj.size) > min(obj.size) * 1.01:
            k = int(np.argmax(obj.size))
            return _rotation_between(np.eye(3)[k], np.asarray(self.hand.long_axis, float))
        if obj.shape == "cylinder":
            return _rotation_between(np.array([0.0, 0, 1]),
                                     np.asarray(self.hand.cylinder_axis, float))
        return np.eye(3)

    def _nominal_frame_rotation(self) -> np.ndarray:
        """R0 of :func:`task_state`: the virtual-frame rotation of the hand's nominal grasp."""
        obj = object_spec(self.hand.default_object)
        tips, _ = self._nominal_grasp_targets(obj, np.asarray(self.hand.grasp_center),
                                              self._object_rotation(obj),
                                              np.asarray(self.hand.approach, float), 0.0)
        return virtual_frame_rotation(*tips[list(self.hand.frame_order)])

    # ------------------------------------------------------------------ reset
    def _sample_object(self, rng: np.random.Generator) -> ObjectSpec:
        if not self.randomize:
            return self.object_base
        names = self.hand.random_objects
        base = object_spec(names[int(rng.integers(len(names)))])
        mass = base.mass * rng.uniform(0.5, 1.5)
        inertia = None if base.inertia is None else tuple(np.asarray(base.inertia) * mass / base.mass)
        he = base.half_extent()
        com = tuple(rng.uniform(-0.1, 0.1, 3) * he) if base.shape == "box" else (0.0, 0.0, 0.0)
        return replace(base, mass=mass, inertia=inertia, friction=rng.uniform(*RANDOM_FRICTION),
                       com_offset=com)

    def _apply_object(self, obj: ObjectSpec) -> None:
        m = self.model
        b, g = self._obj_body, self._obj_geom
        m.body_mass[b] = obj.mass
        m.body_inertia[b] = obj.principal_inertia()
        m.body_ipos[b] = obj.com_offset
        m.geom_friction[g, 0] = obj.friction
        if obj.shape == "box":
            m.geom_size[g] = 0.5 * np.asarray(obj.size)
        elif obj.shape == "sphere":
            m.geom_size[g] = [obj.size[0], 0, 0]
        else:
            m.geom_size[g] = [obj.size[0], 0.5 * obj.size[1], 0]
        m.geom_rbound[g] = float(np.linalg.norm(obj.half_extent()))
        m.geom_aabb[g] = np.concatenate([np.zeros(3), obj.half_extent()])
        mujoco.mj_setConst(m, self.data)

    def _try_grasp(self, obj: ObjectSpec, rng: np.random.Generator, jitter: bool) -> str | None:
        """Place hand and object in a settled grasp; return None on success or a reason."""
        m, d = self.model, self.data
        L = self.hand.length_scale
        R_obj = self._object_rotation(obj)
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
        tips, normals = self._nominal_grasp_targets(obj, center, R_obj, dirs, squeeze)
        mujoco.mj_resetData(m, d)
        q_mid = 0.5 * (self.q_min + self.q_max)
        d.qpos[:self.n_joints] = q_mid
        for i, ch in enumerate(self._chains):
            q0 = d.qpos[ch.qadr].copy()
            q, err = solve_finger_ik(m, d, ch, tips[i], rng, q0)
            if err > 1e-3 * L:
                return "ik_unreachable"
            d.qpos[ch.qadr] = q
        mujoco.mj_kinematics(m, d)
        for i, ch in enumerate(self._chains):
            z = d.site_xmat[ch.site_id].reshape(3, 3)[:, 2]
            if float(-normals[i] @ z) < np.cos(np.deg2rad(60)):
                return "contact_near_fingertip_edge"
        # Object pose: geometric centre at `center`, orientation R_obj.
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, R_obj.ravel())
        d.qpos[self._obj_qadr:self._obj_qadr + 3] = center
        d.qpos[self._obj_qadr + 3:self._obj_qadr + 7] = quat
        d.qvel[:] = 0
        mujoco.mj_forward(m, d)
        return self._settle(obj)

    def _settle(self, obj: ObjectSpec) -> str | None:
        """Run the holding controller until the grasp is at rest; None on success.

        Holding forces (privileged, reset only): a squeeze λ along each measured contact normal,
        balanced by the minimum-norm correction G⁺(−w_g − G f) so that the contact forces
        cancel gravity w_g on the object (grasp map (3.3) about the object's COM).
        """
        m, d = self.model, self.data
        n = len(self.fingers)
        g = m.opt.gravity.copy()
        w_g = np.concatenate([obj.mass * g, np.zeros(3)])
        L = self.hand.length_scale
        # Squeeze with at least the object's weight per finger (more when friction is low).
        lam = max(self.hand.squeeze_gain * 0.2 * L,
                  3.0 * obj.mass * np.linalg.norm(g) / (n * min(obj.friction, 1.0)))
        steps = int(round(2.5 / self.control_dt))
        check_every = int(round(0.1 / self.control_dt))
        m_diag = m.dof_M0[:self.n_joints]  # joint-space inertia diagonal at qpos0
        jac = np.zeros((3, m.nv))
        G = np.zeros((6, 3 * n))
        for i in range(n):
            G[:3, 3 * i:3 * i + 3] = np.eye(3)
        snap = self._snapshot_for_model(obj.shape)
        r0, lost = np.zeros(6), np.zeros(n)
        for k in range(steps):
            # Contacts found, normals and points (the compiled snapshot copies the same sensor
            # values the reader returns; it declines when MuJoCo has flagged a warning).
            res = snap.read(d, r0, lost, 0.0) if snap is not None else None
            if res is not None and not res[0]:
                touch = res[10]
                found, normal, point = (touch["contact_found"], touch["contact_normals"],
                                        touch["contact_points"])
            else:
                rd = self._reader.read(d)
                found, normal, point = rd.found, rd.normal, rd.point
            p_t = d.site_xpos[self._reader.site]
            normals = np.where(found[:, None], normal, 0.0)
            # Fingertips not yet touching move towards the fingertip centroid.
            towards = p_t.mean(axis=0) - p_t
            towards /= np.linalg.norm(towards, axis=1, keepdims=True)
            dirs = np.where(found[:, None], normals, towards)
            f = lam * dirs
            com = d.xipos[self._obj_body]
            pc = np.where(found[:, None], point, p_t)
            for i in range(n):
                r_ = pc[i] - com
                G[3:, 3 * i:3 * i + 3] = np.array([[0, -r_[2], r_[1]], [r_[2], 0, -r_[0]],
                                                   [-r_[1], r_[0], 0]])
            f = f.ravel()
            f += np.linalg.lstsq(G, -w_g - G @ f, rcond=None)[0]
            f = f.reshape(n, 3)
            u = np.zeros(m.nu)
            for i, ch in enumerate(self._chains):
                # J_h,i of (3.1): the fingertip's Jacobian at the contact point.
                mujoco.mj_jac(m, d, jac, None, pc[i], self._reader.tip_body[i])
                u[ch.dadr] += jac[:, ch.dadr].T @ f[i]
            # Joint damping (time constant 20 ms) during settling only, to come to rest quickly,
            # and the hand's own gravity when it is not compensated (hand_gravity=True).
            nj = self.n_joints
            u[:nj] -= m_diag / 0.02 * d.qvel[:nj]
            u[:nj] += d.qfrc_bias[:nj] - d.qfrc_gravcomp[:nj]
            d.ctrl[:] = np.minimum(np.maximum(u, -self.u_max), self.u_max)
            mujoco.mj_step(m, d, nstep=self.frame_skip)
            if not math.isfinite(d.qacc.sum()):
                return "unstable"
            if k >= 0.3 / self.control_dt and k % check_every == 0 and self._at_rest(L):
                break
        mujoco.mj_forward(m, d)
        self._u_hold = d.ctrl.copy()
        smp = self._reader.sample(d)
        if not all(smp.found):
            return "contact_missing"
        if not self._at_rest(L):
            return "object_moving"
        if max(smp.slip_speed) > self.slip_speed:
            return "slipping"
        if min(smp.margin) < 0.1:
            return "near_fingertip_edge"
        return None

    def _at_rest(self, L: float) -> bool:
        d = self.data
        v = d.qvel[self._obj_dadr:self._obj_dadr + 6]
        return bool(np.linalg.norm(v[:3]) < 0.002 * L and np.linalg.norm(v[3:]) < 0.05
                    and np.abs(d.qvel[:self.n_joints]).max() < 0.02)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        # The compiled snapshots copy thresholds and limits (slip speed, u_max, joint limits):
        # rebuild them each episode, so that changed attributes apply from the next reset.
        self._snapshots.clear()
        reason = "no attempt"
        for attempt in range(20):
            obj = self._sample_object(rng)
            self._use_model(obj.shape)
            self._apply_object(obj)
            reason = self._try_grasp(obj, rng, jitter=self.randomize or attempt > 0)
            if reason is None:
                break
        else:
            raise RuntimeError(f"could not settle a grasp for {self.hand.name} with object "
                               f"{obj.name!r} after 20 attempts (last: {reason}); check the "
                               "object size/mass against the hand")
        self._obj_spec = obj
        self.time = 0.0
        self._lost = np.zeros(len(self.fingers))
        self._warn0 = self.data.warning.number[self._warn_ids].copy()
        self._wrench = None
        self.data.xfrc_applied[self._obj_body] = 0.0
        x0 = self._task_state()
        self.task.reset(np.array(x0), rng)
        c = self.data.xipos[self._obj_body]
        self._rel0 = tuple(float(c[k] - x0[k]) for k in range(3))
        self._drop_distance = float(np.max(obj.half_extent()))
        self._snap = self._snapshot_for_model(obj.shape)
        if self._snap is not None:
            self._snap.start_episode(self._warn0, self._rel0, self._drop_distance)
            res = self._snap.read(self.data, self.task.reference_point(self.time), self._lost, 0.0)
            obs, info = self._compiled_obs_info(res[9], res[10], failure=None, cost=0.0)
        else:
            obs, smp, _, _ = self._observe()
            info = self._get_info(smp, self._q_list(), failure=None, cost=0.0)
        info["hold_torque"] = self._u_hold.copy()
        # Object mass properties (privileged), for model-based reference controllers.
        info["object_inertia"] = obj.principal_inertia()
        info["object_com_offset"] = np.asarray(obj.com_offset, dtype=float)
        return obs, info

    # ------------------------------------------------------------------ step
    def _validate_action(self, action) -> tuple[np.ndarray, float]:
        """Checked action and max |u_j| (one reduction serves the NaN/inf check and clipping)."""
        a = np.asarray(action)
        if a.dtype.kind != "f":
            raise ValueError(f"action dtype {a.dtype} is not floating point; pass a float32 or "
                             f"float64 array of {self.n_joints} joint torques (N·m)")
        if a.shape != self._action_shape:
            raise ValueError(f"action has shape {a.shape}; expected ({self.n_joints},) joint "
                             f"torques in N·m in the order of env.unwrapped.joint_names")
        peak = float(np.abs(a).max())
        if not math.isfinite(peak):
            bad = np.flatnonzero(~np.isfinite(a)).tolist()
            raise ValueError(f"action contains NaN or inf at index {bad}; every torque must be a "
                             f"finite number of N·m")
        return a, peak

    def step(self, action):
        d, snap = self.data, self._snap
        # The compiled path checks, clips and writes the torques in one call; anything it does
        # not accept (lists, other dtypes, wrong shapes, NaN/inf) goes to the Python validator,
        # which raises the descriptive errors.
        peak = snap.apply_action(d, action) if snap is not None else -1.0
        if peak >= 0.0:
            clipped = peak > self.u_max
            u = None
        else:
            a, peak = self._validate_action(action)
            clipped = peak > self.u_max
            u = np.clip(a, -self.u_max, self.u_max) if clipped else a
            d.ctrl[:] = u
        w = self.task.wrench(self.time)
        if w is not self._wrench:  # tasks return the same array while the wrench is constant
            d.xfrc_applied[self._obj_body] = 0.0 if w is None else w
            self._wrench = w
        mujoco.mj_step(self.model, d, nstep=self.frame_skip)
        self.time += self.control_dt
        if snap is not None:
            return self._step_compiled(snap, clipped)
        # MuJoCo flags non-finite or huge qpos/qvel/qacc with these warnings (and resets).
        if (d.warning.number[self._warn_ids] > self._warn0).any():
            return self._unstable_step(clipped)
        obs, smp, x, r = self._observe()
        n, dt = len(self.fingers), self.control_dt
        lost = self._lost
        for i in range(n):
            lost[i] = 0.0 if smp.found[i] else lost[i] + dt
        off = min(smp.margin) < 0.0
        failure = self._failure(float(lost.max()), off, lambda: self._dropped(x))
        slipping = max(smp.slip_speed) > self.slip_speed
        q = self._q_list()
        joint_violation = any(v < lo or v > hi for v, lo, hi in zip(q, self._q_lo, self._q_hi))
        cost = 1.0 if (slipping or joint_violation or off or not all(smp.found)) else 0.0
        reward, rinfo = self._get_rew(x, r, u, failure)
        info = self._get_info(smp, q, failure, cost)
        info.update(rinfo)
        info["action_clipped"] = clipped
        truncated = failure is None and self.time >= self.horizon_s - 1e-9
        return obs, reward, failure is not None, truncated, info

    def _failure(self, max_lost: float, off: bool, dropped) -> str | None:
        """The terminating failure, in order of precedence: a fingertip out of contact longer
        than ``contact_grace_s``, a contact off the fingertip hemisphere, the object dropped
        (``dropped``: a bool, or a callable evaluated only when needed)."""
        if max_lost > self.contact_grace_s:
            return "contact_lost"
        if off:
            return "off_fingertip"
        if dropped() if callable(dropped) else dropped:
            return "dropped"
        return None

    def _unstable_step(self, clipped: bool):
        info = {"failure": "unstable", "cost": 1.0, "time": self.time,
                "action_clipped": clipped, "reward_tracking": 0.0, "reward_control": 0.0,
                "reward_failure": -10.0}
        return np.zeros(self.obs_size, np.float32), -10.0, True, False, info

    def _step_compiled(self, snap: StepSnapshot, clipped: bool):
        """The rest of :meth:`step` on the compiled snapshot (same logic as the Python path)."""
        (unstable, tracking, control, min_margin, slipping, joint_violation, all_found, dropped,
         max_lost, obs, info) = snap.read(self.data, self.task.reference_point(self.time),
                                          self._lost, self.control_dt)
        if unstable:
            return self._unstable_step(clipped)
        off = min_margin < 0.0
        failure = self._failure(max_lost, off, dropped)
        cost = 1.0 if (slipping or joint_violation or off or not all_found) else 0.0
        fail = -10.0 if failure is not None else 0.0
        obs, info = self._compiled_obs_info(obs, info, failure, cost)
        info["reward_tracking"] = tracking
        info["reward_control"] = control
        info["reward_failure"] = fail
        info["action_clipped"] = clipped
        truncated = failure is None and self.time >= self.horizon_s - 1e-9
        return obs, tracking + control + fail, failure is not None, truncated, info

    def _compiled_obs_info(self, obs: np.ndarray, info: dict, failure: str | None,
                           cost: float) -> tuple[np.ndarray, dict]:
        """Complete the kernel's observation (tactile noise) and info (the scalars)."""
        if self.tactile and self._noisy:
            rows = self._noisy_rows(self._snap.tactile_rows(self._snap.out))
            rows[:, -1] = rows[:, -1] > self.slip_speed
            t0 = self.obs_layout[f"{self.fingers[0]}/contact"].start
            obs[t0:t0 + rows.size] = rows.ravel()
        obj = self._obj_spec
        info["time"] = self.time
        info["failure"] = failure
        info["cost"] = cost
        info["object_mass"] = obj.mass
        info["object_name"] = obj.name
        info["friction"] = obj.friction
        return obs, info

    def _snapshot_for_model(self, shape: str) -> StepSnapshot | None:
        """The compiled snapshot of the current model (built once per model), or None."""
        if self._kernel is None:
            return None
        snap = self._snapshots.get(shape)
        if snap is None:
            m, rd = self.model, self._reader
            tip_geoms = [m.geom(f"{f}_tip_geom").id for f in self.fingers]
            check_model(m, m=self.n_joints, sensor_adr=rd.sensor_adr, tip_sites=rd.site,
                        tip_geoms=tip_geoms, frame_sites=self._frame_sites,
                        obj_body=self._obj_body, obj_qadr=self._obj_qadr,
                        obj_dadr=self._obj_dadr)
            snap = StepSnapshot(
                self._kernel, n=len(self.fingers), m=self.n_joints, obs_size=self.obs_size,
                tactile=self.tactile, obj_body=self._obj_body, obj_qadr=self._obj_qadr,
                obj_dadr=self._obj_dadr, frame_sites=self._frame_sites, warn_ids=self._warn_ids,
                sensor_adr=rd.sensor_adr, tip_sites=rd.site,
                tip_geoms=tip_geoms,
                slip_speed=self.slip_speed, length_scale=self.hand.length_scale,
                u_max=self.u_max, R0=self.R0, radii=rd.radii, q_lo=self._q_lo,
                q_hi=self._q_hi, q_lo0=self._q_lo0, q_hi0=self._q_hi0)
            self._snapshots[shape] = snap
        return snap

    @property
    def snapshot_backend(self) -> str:
        """``"compiled"`` when steps use ``blindgrasp_gym._snapshot``, else ``"python"`` (the
        reason is in :attr:`snapshot_backend_reason`)."""
        return "compiled" if self._kernel is not None else "python"

    @property
    def snapshot_backend_reason(self) -> str:
        return self._kernel_reason

    # ------------------------------------------------------------------ observation
    def _q_list(self) -> list[float]:
        return self.data.sensordata[:self.n_joints].tolist()

    def _task_state(self) -> list[float]:
        p = self.data.site_xpos[self._frame_sites].tolist()
        return task_state_floats(p[0], p[1], p[2], self._R0_list)

    def _dropped(self, x: list[float]) -> bool:
        c = self.data.xipos[self._obj_body].tolist()
        r0 = self._rel0
        return math.dist((c[0] - x[0], c[1] - x[1], c[2] - x[2]), r0) > self._drop_distance

    def _observe(self):
        """(obs, tactile sample, x, r): one pass over the simulator snapshot."""
        d = self.data
        smp = self._reader.sample(d)
        x = self._task_state()
        r = self.task.reference(self.time)[0].tolist()
        parts = d.sensordata[:2 * self.n_joints].tolist()
        if self.tactile:
            rows = smp.rows
            if self._noisy:
                noisy = self._noisy_rows(np.asarray(rows).reshape(len(self.fingers), -1))
                rows = noisy.ravel().tolist()
            thr = self.slip_speed
            w = TACTILE_WIDTH
            for i in range(len(self.fingers)):  # slip speed → 0/1 flag
                rows[w * i + w - 1] = 1.0 if rows[w * i + w - 1] > thr else 0.0
            parts += rows
        parts += x
        parts += r
        parts += [xi - ri for xi, ri in zip(x, r)]
        return np.array(parts, dtype=np.float32), smp, x, r

    def _noisy_rows(self, rows: np.ndarray) -> np.ndarray:
        """Tactile rows (n, 15) with the configured Gaussian noise / force quantisation."""
        rng, s = self.np_random, self._noise
        n = len(self.fingers)
        on = rows[:, 0:1]
        loc = rows[:, 1:4] + on * rng.normal(0, 1, (n, 3)) * (
            s["location"] + s["location_rel"] * self.radii[:, None])
        normal = rows[:, 6:9] + on * rng.normal(0, s["normal"], (n, 3))
        nn = np.linalg.norm(normal, axis=1, keepdims=True)
        normal = np.where(on > 0, normal / np.where(nn > 0, nn, 1), 0.0)
        force = rows[:, 9:12]
        fmag = np.linalg.norm(force, axis=1, keepdims=True)
        force = force + on * rng.normal(0, 1, (n, 3)) * (s["force"] + s["force_rel"] * fmag)
        if s["force_quantum"] > 0:
            force = np.round(force / s["force_quantum"]) * s["force_quantum"]
        fn = np.einsum("ij,ij->i", force, normal)
        ft = np.linalg.norm(force - fn[:, None] * normal, axis=1)
        xi = surface_coordinates(loc, 1.0) * on
        return np.concatenate([on, loc, xi, normal, force, fn[:, None], ft[:, None],
                               rows[:, 14:15]], axis=1)

    def _get_rew(self, x: list[float], r: list[float], u: np.ndarray, failure: str | None):
        e = [xi - ri for xi, ri in zip(x, r)]
        tracking = -(math.hypot(e[0], e[1], e[2]) / self.hand.length_scale
                     + 0.25 * math.hypot(e[3], e[4], e[5]))
        un = u * (1.0 / self.u_max)
        control = -1e-3 * float(un @ un)
        fail = -10.0 if failure is not None else 0.0
        return tracking + control + fail, {"reward_tracking": tracking,
                                           "reward_control": control, "reward_failure": fail}

    def _get_info(self, smp: TactileSample, q: list[float], failure: str | None,
                  cost: float) -> dict[str, Any]:
        d = self.data
        n = len(self.fingers)
        a, da, b = self._obj_qadr, self._obj_dadr, self._obj_body
        v = d.qvel[da:da + 6]
        # β_i = ‖f_t‖ / f_n (3.2); 0 without contact.
        beta = [ft / fn if fn > 0 else (math.inf if ft > 0 else 0.0)
                for fn, ft in zip(smp.force_n, smp.force_t)]
        thr = self.slip_speed
        return {
            "time": self.time,
            "failure": failure,
            "cost": cost,
            "object_pos": d.xpos[b].copy(),
            "object_com": d.xipos[b].copy(),
            "object_quat": d.qpos[a + 3:a + 7].copy(),
            "object_linvel": v[:3].copy(),
            "object_angvel": d.xmat[b].reshape(3, 3) @ v[3:],  # free joint: body-frame ω
            "object_mass": self._obj_spec.mass,
            "object_name": self._obj_spec.name,
            "friction": self._obj_spec.friction,
            "contact_found": np.array(smp.found),
            "contact_points": np.array(smp.point).reshape(n, 3),
            "contact_normals": np.array(smp.normal).reshape(n, 3),
            "contact_forces": np.array(smp.force).reshape(n, 3),
            "required_friction": np.array(beta),
            "slip": np.array([s > thr for s in smp.slip_speed]),
            "contact_margin": np.array(smp.margin),
            "joint_margin": np.array([min(v_ - lo, hi - v_)
                                      for v_, lo, hi in zip(q, self._q_lo0, self._q_hi0)]),
            "torque": d.ctrl.copy(),  # the applied (clipped) torques, N·m
        }

    # ------------------------------------------------------------------ rendering
    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; pass render_mode='rgb_array'")
            return None
        if self.render_mode == "rgb_array":
            if self._renderer is None:
                self._renderer = mujoco.Renderer(self.model, self.height, self.width)
                self._renderer_model = self.model
                self._camera = mujoco.MjvCamera()
                mujoco.mjv_defaultFreeCamera(self.model, self._camera)
                self._camera.lookat[:] = np.asarray(self.hand.grasp_center)
                self._camera.distance = 6.0 * float(np.max(self.hand.palm_half_size))
                self._camera.azimuth, self._camera.elevation = 135.0, -25.0
            self._renderer.update_scene(self.data, self._camera)
            return self._renderer.render()
        if self._viewer is None:
            import importlib

            viewer = importlib.import_module("mujoco.viewer")
            self._viewer = viewer.launch_passive(self.model, self.data)
        self._viewer.sync()
        return None

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
