"""``BlindGraspEnv``: a fully actuated hand holds an object it cannot see. The class docstring is
the user manual (the README's tables mirror it). The env orchestrates; every step path shares
:mod:`blindgrasp_gym.core` (layout, settled reset, a step's failure/cost/reward/info), and the
compiled snapshot (:mod:`blindgrasp_gym.sensing.snapshot`) is the Python step's twin.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle

from ..core import episode
from ..core.grasp_reset import RANDOM_FRICTION, GraspScene, Touch
from ..core.layout import nominal_frame_rotation, observation, observation_layout
from ..grasp.task_frame import task_state_floats
from ..models.hands import HandSpec
from ..models.objects import ObjectSpec
from ..rendering import SceneView
from ..sensing.hold_force import HoldForceReader
from ..sensing.snapshot import StepSnapshot, load_kernel
from ..sensing.tactile import TACTILE_FIELDS, TACTILE_WIDTH, TactileSample
from ..sensing.tactile_noise import noisy_rows
from .arguments import parse_arguments
from .copying import deepcopy_env
from .tasks import Task

__all__ = ["BlindGraspEnv", "TACTILE_FIELDS", "FAILURE_REASONS", "RANDOM_FRICTION"]

FAILURE_REASONS = episode.FAILURE_REASONS
_WARNINGS = (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS,
             mujoco.mjtWarning.mjWARN_BADQVEL)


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
    is in ``info`` for evaluation. With ``contact="ideal"`` it also holds the force the ideal
    contact applies to keep each fingertip on the object and the friction that force needs,
    β_req,i = ‖f_t‖ / f_n (inf where f_n ≤ 0, the contact would separate): ``ideal_contact_force``,
    ``ideal_contact_normal``, ``ideal_force_normal``, ``ideal_force_tangential``,
    ``ideal_required_friction``, ``ideal_separating`` (:mod:`blindgrasp_gym.sensing.hold_force`).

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
    | ``contact`` | str | ``"physical"`` | ``"ideal"``: Assumption 4.3, rolling without slip or separation |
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
                 render_mode: str | None = None, width: int = 480, height: int = 360,
                 contact: str = "physical"):
        # Explicit parameters: Python rejects an unknown one with its standard TypeError.
        kwargs: dict[str, Any] = dict(
            hand=hand, task=task, object=object, object_mass=object_mass, friction=friction,
            delta_r=delta_r, tactile=tactile, tactile_noise=tactile_noise,
            control_dt=control_dt, physics_dt=physics_dt, hand_gravity=hand_gravity,
            joint_damping=joint_damping, joint_friction=joint_friction,
            joint_armature=joint_armature, randomize=randomize, horizon_s=horizon_s,
            contact_grace_s=contact_grace_s, slip_speed=slip_speed, task_kwargs=task_kwargs,
            render_mode=render_mode, width=width, height=height, contact=contact)
        EzPickle.__init__(self, **kwargs)
        a = parse_arguments(kwargs)
        self._view: SceneView | None = None
        self.hand: HandSpec = a.hand
        self.task: Task = a.task
        self.control_dt, self.frame_skip = a.control_dt, a.frame_skip
        self.horizon_s, self.contact_grace_s = a.horizon_s, a.contact_grace_s
        self.slip_speed, self.tactile, self.randomize = a.slip_speed, a.tactile, a.randomize
        self.force_sensing, self._noise = self.tactile, a.noise  # touch measures force (filter)
        self.options, self.object_base = a.options, a.object_base
        self.scene = sc = GraspScene(self.hand, self.options, self.object_base)
        self.fingers, self.radii, self.joint_names = sc.fingers, sc.radii, self.hand.joint_names
        self.n_joints = m = sc.n_joints
        self.u_max, self.q_min, self.q_max = sc.u_max, sc.q_min, sc.q_max
        # The compiled step snapshot (sensing/snapshot.py), one per model; None: Python path.
        self._kernel, self._kernel_reason = load_kernel()
        self._snapshots: dict[str, StepSnapshot] = {}
        self._snap: StepSnapshot | None = None
        self.R0 = nominal_frame_rotation(self.hand)
        self.obs_layout, self.obs_size = observation_layout(self.hand, self.tactile)
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.obs_size,), np.float32)
        self.action_space = spaces.Box(-self.u_max, self.u_max, (m,), np.float32)
        self.render_mode, self.width, self.height = a.render_mode, a.width, a.height
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.control_dt))}
        self.time, self._rel0 = 0.0, (0.0, 0.0, 0.0)
        self._wrench: np.ndarray | None = None   # the external wrench applied now (N, N·m)
        self._lost, self._obj_spec = np.zeros(len(self.fingers)), self.object_base
        self._warn_ids = np.array([int(w) for w in _WARNINGS])
        self._warn0 = np.zeros(len(_WARNINGS), dtype=int)
        self._drop_distance = float(np.max(self.object_base.half_extent()))
        self._R0_list = self.R0.tolist()
        self._q_lo0, self._q_hi0 = self.q_min.tolist(), self.q_max.tolist()
        # Joint-limit violation counts beyond MuJoCo's soft-limit penetration of 1e-3 rad.
        self._q_lo, self._q_hi = (self.q_min - 1e-3).tolist(), (self.q_max + 1e-3).tolist()
        self._noisy = any(v > 0 for v in self._noise.values())
        # The ideal contact's holding force per fingertip (privileged, sensing/hold_force.py),
        # one reader per model; None in the physical contact.
        self._hold_readers: dict[str, HoldForceReader] = {}
        self._hold: HoldForceReader | None = None

    # ------------------------------------------------------------------ the scene
    # The current model and its ids are the scene's (core.grasp_reset.GraspScene).
    model = property(lambda self: self.scene.model)
    data = property(lambda self: self.scene.data)
    _obj_body = property(lambda self: self.scene.obj_body)
    _obj_geom = property(lambda self: self.scene.obj_geom)
    _obj_qadr = property(lambda self: self.scene.obj_qadr)
    _obj_dadr = property(lambda self: self.scene.obj_dadr)
    _reader = property(lambda self: self.scene.reader)
    _chains = property(lambda self: self.scene.chains)
    _frame_sites = property(lambda self: self.scene.frame_sites)

    def _touch_for(self, shape: str) -> Touch | None:
        """Settling's touch: the compiled snapshot's (the reader's values) or None (the reader)."""
        snap = self._snapshot_for_model(shape)
        return snap.touch if snap is not None else None

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        rng = self.np_random
        # The snapshots copy slip speed, u_max, joint limits: rebuilt each reset, so changes apply.
        self._snapshots.clear()
        self.scene.u_max = self.u_max
        obj = self.scene.reset(rng, self.randomize, control_dt=self.control_dt,
                               frame_skip=self.frame_skip, slip_speed=self.slip_speed,
                               touch_for=self._touch_for)
        self._obj_spec, self.time, self._wrench = obj, 0.0, None
        self._lost = np.zeros(len(self.fingers))
        self._warn0 = self.data.warning.number[self._warn_ids].copy()
        self.data.xfrc_applied[self._obj_body] = 0.0
        x0 = self._task_state()
        self.task.reset(np.array(x0), rng)
        c = self.data.xipos[self._obj_body]
        self._rel0 = (float(c[0] - x0[0]), float(c[1] - x0[1]), float(c[2] - x0[2]))
        self._drop_distance = float(np.max(obj.half_extent()))
        self._snap = self._snapshot_for_model(obj.shape)
        self._hold = self._hold_reader_for_model(obj.shape)
        if self._snap is not None:
            self._snap.start_episode(self._warn0, self._rel0, self._drop_distance)
            res = self._snap.read(self.data, self.task.reference_point(self.time), self._lost, 0.0)
            obs, info = self._compiled_obs_info(self._snap, res[9], res[10], failure=None, cost=0.0)
        else:
            obs, smp, _, _ = self._observe()
            info = self._get_info(smp, self._q_list(), failure=None, cost=0.0)
        info["hold_torque"] = self.scene.u_hold.copy()
        # Object mass properties (privileged), for model-based reference controllers.
        info["object_inertia"] = obj.principal_inertia()
        info["object_com_offset"] = np.asarray(obj.com_offset, dtype=float)
        return obs, info

    # ------------------------------------------------------------------ step
    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        d, snap = self.data, self._snap
        # The kernel checks, clips and writes the torques; anything else gets the clear errors.
        peak = snap.apply_action(d, action) if snap is not None else -1.0
        if peak >= 0.0:
            clipped = peak > self.u_max  # the kernel wrote d.ctrl (u below is the Python path's)
        else:
            a, peak = episode.validate_action(action, self.n_joints)
            clipped = peak > self.u_max
            u = np.clip(a, -self.u_max, self.u_max) if clipped else a
            d.ctrl[:self.n_joints] = u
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
            return episode.unstable_step(self.obs_size, self.time, clipped)
        obs, smp, x, r = self._observe()
        dt, lost = self.control_dt, self._lost
        for i in range(len(self.fingers)):
            lost[i] = 0.0 if smp.found[i] else lost[i] + dt
        off = min(smp.margin) < 0.0
        failure = episode.failure(float(lost.max()), self.contact_grace_s, off,
                                  lambda: self._dropped(x))
        slipping = max(smp.slip_speed) > self.slip_speed
        q = self._q_list()
        joint_violation = any(v < lo or v > hi for v, lo, hi in zip(q, self._q_lo, self._q_hi))
        cost = episode.cost(slipping, joint_violation, off, all(smp.found))
        reward, rinfo = episode.reward(x, r, u, self.u_max, self.hand.length_scale, failure)
        info = self._get_info(smp, q, failure, cost)
        info.update(rinfo)
        info["action_clipped"] = clipped
        truncated = failure is None and self.time >= self.horizon_s - 1e-9
        return obs, reward, failure is not None, truncated, info

    def _step_compiled(self, snap: StepSnapshot,
                       clipped: bool) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """The rest of :meth:`step` on the compiled snapshot (same logic as the Python path)."""
        (unstable, tracking, control, min_margin, slipping, joint_violation, all_found, dropped,
         max_lost, obs, info) = snap.read(self.data, self.task.reference_point(self.time),
                                          self._lost, self.control_dt)
        if unstable:
            return episode.unstable_step(self.obs_size, self.time, clipped)
        off = min_margin < 0.0
        failure = episode.failure(max_lost, self.contact_grace_s, off, dropped)
        cost = episode.cost(slipping, joint_violation, off, all_found)
        fail = episode.FAILURE_REWARD if failure is not None else 0.0
        obs, info = self._compiled_obs_info(snap, obs, info, failure, cost)
        info["reward_tracking"] = tracking
        info["reward_control"] = control
        info["reward_failure"] = fail
        info["action_clipped"] = clipped
        truncated = failure is None and self.time >= self.horizon_s - 1e-9
        return obs, tracking + control + fail, failure is not None, truncated, info

    def _compiled_obs_info(self, snap: StepSnapshot, obs: np.ndarray, info: dict,
                           failure: str | None, cost: float) -> tuple[np.ndarray, dict]:
        """Complete the kernel's observation (tactile noise) and info (the scalars)."""
        if self.tactile and self._noisy:
            rows = self._noisy_rows(snap.tactile_rows(snap.out))
            rows[:, -1] = rows[:, -1] > self.slip_speed
            t0 = self.obs_layout[f"{self.fingers[0]}/contact"].start
            obs[t0:t0 + rows.size] = rows.ravel()
        info = episode.task_info(info, self.time, failure, cost, self._obj_spec)
        if self._hold is not None:
            info.update(self._hold.read(self.model, self.data).info())
        return obs, info

    def _hold_reader_for_model(self, shape: str) -> HoldForceReader | None:
        """The ideal contact's holding-force reader of the current model, or None (physical)."""
        if self.options.contact != "ideal":
            return None
        if shape not in self._hold_readers:
            sc = self.scene
            self._hold_readers[shape] = HoldForceReader(self.model, sc.fingers, sc.tip_geoms,
                                                        sc.obj_geom)
        return self._hold_readers[shape]

    def _snapshot_for_model(self, shape: str) -> StepSnapshot | None:
        """The compiled snapshot of the current model (built once per model), or None."""
        if self._kernel is None:
            return None
        if shape not in self._snapshots:
            self._snapshots[shape] = StepSnapshot.for_scene(
                self._kernel, self.scene, obs_size=self.obs_size, tactile=self.tactile,
                warn_ids=self._warn_ids, slip_speed=self.slip_speed, u_max=self.u_max,
                R0=self.R0, q_lo=self._q_lo, q_hi=self._q_hi, q_lo0=self._q_lo0,
                q_hi0=self._q_hi0)
        return self._snapshots[shape]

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
        return episode.dropped(self.data.xipos[self._obj_body].tolist(), x, self._rel0,
                               self._drop_distance)

    def _observe(self) -> tuple[np.ndarray, TactileSample, list[float], list[float]]:
        """(obs, tactile sample, x, r): one pass over the simulator snapshot (the Python path)."""
        d = self.data
        smp = self._reader.sample(d)
        x = self._task_state()
        r = self.task.reference(self.time)[0].tolist()
        rows = None
        if self.tactile:
            rows = smp.rows
            if self._noisy:
                rows = self._noisy_rows(np.asarray(rows).reshape(len(self.fingers), -1))
                rows = rows.ravel().tolist()
            thr, w = self.slip_speed, TACTILE_WIDTH
            for i in range(len(self.fingers)):  # slip speed → 0/1 flag
                rows[w * i + w - 1] = 1.0 if rows[w * i + w - 1] > thr else 0.0
        obs = observation(d.sensordata[:2 * self.n_joints].tolist(), rows, x, r)
        return obs, smp, x, r

    def _noisy_rows(self, rows: np.ndarray) -> np.ndarray:
        return noisy_rows(rows, self._noise, self.radii, self.np_random)

    def _get_info(self, smp: TactileSample, q: list[float], failure: str | None,
                  cost: float) -> dict[str, Any]:
        info = episode.privileged_info(
            time=self.time, fail=failure, step_cost=cost, obj=self._obj_spec,
            object_state=self.scene.object_state(), smp=smp, q=q, q_lo=self._q_lo0,
            q_hi=self._q_hi0, slip_speed=self.slip_speed,
            torque=self.data.ctrl[:self.n_joints].copy())  # the applied torques, N·m
        if self._hold is not None:
            info.update(self._hold.read(self.model, self.data).info())
        return info

    # ------------------------------------------------------------------ rendering
    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; pass render_mode='rgb_array'")
            return None
        if self._view is None:
            self._view = SceneView(self.render_mode, self.hand, self.width, self.height)
        return self._view.render(self.model, self.data)

    def __deepcopy__(self, memo: dict[int, Any]) -> BlindGraspEnv:  # a copy that steps alike
        return deepcopy_env(self, memo)

    def close(self) -> None:
        if self._view is not None:
            self._view.close()
