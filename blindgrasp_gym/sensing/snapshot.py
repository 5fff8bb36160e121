"""The environment's per-step snapshot, compiled: one C call reads everything a step returns.

``BlindGraspEnv.step`` needs, after each control period, the observation (q, q̇, the tactile
rows of :mod:`.tactile`, the task-frame state x of (4.10)–(4.12), r, e), the termination and cost
quantities (contact found, surface margins of §6.5.1, slip, joint limits, drop distance) and the
privileged ``info`` (object state, contact points, forces, β = ‖f_t‖/f_n of (3.2)). In Python
that is ~45 µs a step — as much as MuJoCo's own six substeps. The extension
``blindgrasp_gym._snapshot`` (``blindgrasp_gym/_snapshot.c``) computes the same numbers in a few
microseconds. It takes plain arrays — the MuJoCo bindings' public NumPy views of the state
(:data:`SIM_ARRAYS`) — never the ``mjData`` struct: it is built without MuJoCo's headers and
runs with any MuJoCo the package allows. The indices it uses (sensor addresses and sizes, sites,
bodies, joints) are checked against the compiled model when a snapshot is built
(:func:`check_model`) and against the arrays' lengths on every call.

The Python implementation stays the reference: the env uses it when the extension is not built
(no C compiler at install time) or ``BLINDGRASP_PURE_PYTHON=1`` is set.
``env.unwrapped.snapshot_backend`` says which one runs; ``tests/test_snapshot.py`` checks that
both give the same observations, rewards, terminations and infos.

Array layouts (the C file's ``I_*`` / ``F_*`` enums mirror :data:`ILAYOUT_HEADER` and
:data:`FPARAMS_HEADER`):

* ``ilayout`` (C int, ``np.intc``): the header fields below, then per grasping finger the
  contact-sensor address, the fingertip site id and the fingertip geom id.
* ``fparams`` (float64): the header fields below (``R0`` row-major), then the fingertip radii
  (n), q_lo, q_hi (joint-limit violation bounds, m each) and q_lo0, q_hi0 (the limits, m each).
* ``out`` (float64): the regions of :class:`SnapshotOffsets`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from ..compiled import import_extension

__all__ = ["load_kernel", "SnapshotOffsets", "StepSnapshot", "ILAYOUT_HEADER", "FPARAMS_HEADER",
           "TACTILE_ROW", "SIM_ARRAYS", "CONTACT_SENSOR_DIM", "check_model"]

ILAYOUT_HEADER = ("n", "m", "tactile", "obj_body", "obj_qadr", "obj_dadr",
                  "frame0", "frame1", "frame2", "warn_id0", "warn_id1", "warn_id2",
                  "warn0_0", "warn0_1", "warn0_2",
                  "off_obs", "off_rows", "off_point", "off_margin", "off_beta", "off_found", "off_slip",
                  "off_jmargin", "off_obj", "off_torque", "out_size")
FPARAMS_HEADER = ("slip_speed", "length_scale", "u_max", "drop_distance",
                  "rel0_x", "rel0_y", "rel0_z", *(f"R0_{i}{j}" for i in range(3) for j in range(3)))
TACTILE_ROW = 15
CONTACT_SENSOR_DIM = 17   # found, force (3), torque (3), dist, pos (3), normal (3), tangent (3)
_OBJ = 16  # pos 3, com 3, quat 4, linvel 3, angvel 3
#: The simulator arrays the kernel reads, in the order it takes them: the per-model arrays of
#: ``mjData`` (views bound once per ``MjData``), then the per-step contact arrays.
SIM_ARRAYS = ("sensordata", "site_xpos", "site_xmat", "xpos", "xipos", "xmat", "qpos", "qvel",
              "ctrl", "warning.number", "contact.geom", "contact.efc_address", "efc_vel")


def load_kernel() -> tuple[Any, str]:
    """(the compiled module or None, why not)."""
    return import_extension("_snapshot")


def check_model(model: mujoco.MjModel, *, m: int, sensor_adr, tip_sites, tip_geoms,
                frame_sites, obj_body: int, obj_qadr: int, obj_dadr: int) -> None:
    """Check the indices a snapshot uses against the compiled ``model``; ``ValueError`` names
    the first that does not fit. The kernel reads the first 2m sensor values as q and q̇, a
    17-wide contact sensor at each ``sensor_adr``, the object's free joint at ``obj_qadr`` /
    ``obj_dadr`` and m actuators."""
    def bad(what):
        raise ValueError(f"snapshot layout does not match the compiled model: {what}")

    if model.nu < m:
        bad(f"{m} joints but {model.nu} actuators")
    if int(model.sensor_dim[:2 * m].sum()) != 2 * m or model.nsensordata < 2 * m:
        bad("the first 2m sensors are not the scalar joint position and velocity sensors")
    adr = [int(a) for a in model.sensor_adr]
    for a in sensor_adr:
        if int(a) not in adr:
            bad(f"no sensor starts at sensordata[{int(a)}]")
        k = adr.index(int(a))
        if (int(model.sensor_type[k]) != int(mujoco.mjtSensor.mjSENS_CONTACT)
                or int(model.sensor_dim[k]) != CONTACT_SENSOR_DIM):
            bad(f"sensor {model.sensor(k).name!r} is not a {CONTACT_SENSOR_DIM}-wide contact "
                "sensor")
    for s in (*tip_sites, *frame_sites):
        if not 0 <= int(s) < model.nsite:
            bad(f"site id {int(s)} (the model has {model.nsite})")
    for g in tip_geoms:
        if not 0 <= int(g) < model.ngeom:
            bad(f"geom id {int(g)} (the model has {model.ngeom})")
    if not 0 <= obj_body < model.nbody:
        bad(f"object body {obj_body}")
    jnt = [j for j in range(model.njnt) if int(model.jnt_bodyid[j]) == obj_body]
    if (len(jnt) != 1 or int(model.jnt_type[jnt[0]]) != int(mujoco.mjtJoint.mjJNT_FREE)
            or int(model.jnt_qposadr[jnt[0]]) != obj_qadr
            or int(model.jnt_dofadr[jnt[0]]) != obj_dadr):
        bad("the object body has no free joint at the given qpos/qvel addresses")


@dataclass(frozen=True)
class SnapshotOffsets:
    """Start of each region of ``out`` for n fingers, m joints and an observation of size N."""

    n: int
    m: int
    obs_size: int

    @property
    def obs(self) -> int:
        return 0

    @property
    def rows(self) -> int:        # n × 15 tactile rows, slip as a speed (m/s)
        return self.obs_size

    @property
    def point(self) -> int:       # n × 3 contact points in 𝒫 (m)
        return self.rows + TACTILE_ROW * self.n

    @property
    def margin(self) -> int:      # n surface margins (rad), π without contact
        return self.point + 3 * self.n

    @property
    def beta(self) -> int:        # n required friction ‖f_t‖/f_n (3.2)
        return self.margin + self.n

    @property
    def found(self) -> int:       # n contact flags (0/1), followed by the slip flags
        return self.beta + self.n

    @property
    def slip(self) -> int:        # n slip flags (0/1)
        return self.found + self.n

    @property
    def jmargin(self) -> int:     # m joint-limit margins (rad)
        return self.slip + self.n

    @property
    def obj(self) -> int:         # 16: object pos, COM, quat, linvel, angvel
        return self.jmargin + self.m

    @property
    def torque(self) -> int:      # m applied torques (N·m)
        return self.obj + _OBJ

    @property
    def size(self) -> int:
        return self.torque + self.m


class StepSnapshot:
    """The compiled snapshot of one env model (rebuilt when the env switches models).

    ``read`` fills :attr:`out` and returns (unstable, tracking, control, min_margin, slipping,
    joint_violation, all_found, dropped, max_lost, obs, info): the float32 observation and a
    new dict of the privileged arrays of ``info`` (fresh arrays, built in C). The views of
    ``data``'s fixed arrays are taken once per ``MjData`` (their memory does not move); the
    contact arrays, which change size every step, are taken on each call.
    """

    def __init__(self, kernel, *, n: int, m: int, obs_size: int, tactile: bool,
                 obj_body: int, obj_qadr: int, obj_dadr: int, frame_sites, warn_ids,
                 sensor_adr, tip_sites, tip_geoms, slip_speed: float, length_scale: float,
                 u_max: float, R0: np.ndarray, radii, q_lo, q_hi,
                 q_lo0, q_hi0):
        self.kernel = kernel
        self.off = o = SnapshotOffsets(n, m, obs_size)
        header = dict(n=n, m=m, tactile=int(tactile), obj_body=obj_body, obj_qadr=obj_qadr,
                      obj_dadr=obj_dadr, frame0=frame_sites[0], frame1=frame_sites[1],
                      frame2=frame_sites[2], warn_id0=warn_ids[0], warn_id1=warn_ids[1],
                      warn_id2=warn_ids[2], warn0_0=0, warn0_1=0, warn0_2=0,
                      off_obs=o.obs, off_rows=o.rows, off_point=o.point, off_margin=o.margin,
                      off_beta=o.beta, off_found=o.found, off_slip=o.slip,
                      off_jmargin=o.jmargin, off_obj=o.obj, off_torque=o.torque,
                      out_size=o.size)
        self.ilayout = np.array([header[k] for k in ILAYOUT_HEADER]
                                + list(sensor_adr) + list(tip_sites) + list(tip_geoms),
                                dtype=np.intc)   # C int: buffer format 'i' everywhere
        fh = dict(slip_speed=slip_speed, length_scale=length_scale, u_max=u_max,
                  drop_distance=0.0, rel0_x=0.0, rel0_y=0.0, rel0_z=0.0)
        R0 = np.asarray(R0, dtype=float)
        fh.update({f"R0_{i}{j}": R0[i, j] for i in range(3) for j in range(3)})
        self.fparams = np.concatenate([[fh[k] for k in FPARAMS_HEADER], radii, q_lo, q_hi,
                                       q_lo0, q_hi0]).astype(np.float64)
        self.out = np.zeros(o.size)
        self.u_max = float(u_max)
        self.m = m
        self._rows = slice(o.rows, o.rows + TACTILE_ROW * n)
        self._n = n
        self._r0 = np.zeros(6)
        self._data: mujoco.MjData | None = None
        self._fixed: tuple = ()
        self._ctrl: np.ndarray | None = None

    @classmethod
    def for_scene(cls, kernel, scene: Any, *, obs_size: int, tactile: bool, warn_ids,
                  slip_speed: float, u_max: float, R0: np.ndarray, q_lo, q_hi, q_lo0,
                  q_hi0) -> StepSnapshot:
        """The snapshot of ``scene``'s current model (a
        :class:`~blindgrasp_gym.core.grasp_reset.GraspScene`: its model, tactile reader, sites
        and object ids), its indices checked against the model (:func:`check_model`)."""
        rd = scene.reader
        n = len(scene.fingers)
        check_model(scene.model, m=scene.n_joints, sensor_adr=rd.sensor_adr, tip_sites=rd.site,
                    tip_geoms=scene.tip_geoms, frame_sites=scene.frame_sites,
                    obj_body=scene.obj_body, obj_qadr=scene.obj_qadr, obj_dadr=scene.obj_dadr)
        return cls(kernel, n=n, m=scene.n_joints, obs_size=obs_size, tactile=tactile,
                   obj_body=scene.obj_body, obj_qadr=scene.obj_qadr, obj_dadr=scene.obj_dadr,
                   frame_sites=scene.frame_sites, warn_ids=warn_ids, sensor_adr=rd.sensor_adr,
                   tip_sites=rd.site, tip_geoms=scene.tip_geoms, slip_speed=slip_speed,
                   length_scale=scene.hand.length_scale, u_max=u_max, R0=R0, radii=rd.radii,
                   q_lo=q_lo, q_hi=q_hi, q_lo0=q_lo0, q_hi0=q_hi0)

    def touch(self, data: mujoco.MjData):
        """(contact found, normals, points) of ``data`` now — the sensor values the tactile
        reader returns — or None when MuJoCo has flagged a warning (the reader then decides).
        Settling a reset reads touch this way."""
        res = self.kernel.read(self.arrays(data), self.ilayout, self.fparams, self._r0,
                               np.zeros(self._n), 0.0, self.out)
        if res[0]:
            return None
        t = res[10]
        return t["contact_found"], t["contact_normals"], t["contact_points"]

    def _bind(self, data: mujoco.MjData) -> None:
        self._fixed = (data.sensordata, data.site_xpos, data.site_xmat, data.xpos, data.xipos,
                       data.xmat, data.qpos, data.qvel, data.ctrl, data.warning.number)
        self._ctrl = data.ctrl
        self._data = data

    def arrays(self, data: mujoco.MjData) -> tuple:
        """The kernel's simulator arrays (:data:`SIM_ARRAYS`) of ``data`` now."""
        if data is not self._data:
            self._bind(data)
        c = data.contact
        return self._fixed + (c.geom, c.efc_address, data.efc_vel)

    def start_episode(self, warn0: np.ndarray, rel0, drop_distance: float) -> None:
        """Per-episode values: MuJoCo's warning counters at reset, the COM offset from the
        fingertip centroid (m) and the drop distance (m)."""
        i0 = ILAYOUT_HEADER.index("warn0_0")
        self.ilayout[i0:i0 + 3] = warn0
        self.fparams[FPARAMS_HEADER.index("drop_distance")] = drop_distance
        r0 = FPARAMS_HEADER.index("rel0_x")
        self.fparams[r0:r0 + 3] = rel0

    def apply_action(self, data: mujoco.MjData, action) -> float:
        """max|u| after writing the clipped torques to ``data.ctrl``; −1 or NaN when the action
        needs the Python validator (not a 1-D float32/float64 array of length m, or non-finite)."""
        if data is not self._data:
            self._bind(data)
        return self.kernel.apply_action(self._ctrl, action, self.u_max, self.m)

    def read(self, data: mujoco.MjData, r: np.ndarray, lost: np.ndarray, dt: float) -> tuple:
        return self.kernel.read(self.arrays(data), self.ilayout, self.fparams, r, lost, dt,
                                self.out)

    def tactile_rows(self, out: np.ndarray) -> np.ndarray:
        """(n, 15) tactile rows of ``out`` with slip as a speed (m/s)."""
        return out[self._rows].reshape(self._n, TACTILE_ROW)
