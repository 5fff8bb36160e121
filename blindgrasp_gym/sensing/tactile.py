"""Fingertip tactile readout from MuJoCo's ``contact`` sensors.

One 17-wide contact sensor per grasping fingertip (``geom1`` = fingertip sphere, ``geom2`` = the
object, reduce = min-distance, one contact; fields found, force, torque, dist, pos, normal, tangent).
MuJoCo's conventions, which this module converts to the package's:

* sensor ``normal`` is a unit vector from geom1 to geom2: from the fingertip into the object —
  the direction the fingertip pushes. It is the package's contact normal n_i (frame 𝒫).
* sensor ``force`` is (f_n, f_t1, f_t2) in the contact frame (n, t1, n × t1): the force the
  fingertip applies to the object. The package reports it in 𝒫: f_i = f_n n + f_t1 t1 + f_t2 t2.
* sensor ``pos`` is the contact point in 𝒫 (midway through MuJoCo's small penetration). The
  package reports where the fingertip *surface* is pressed: the radial projection of
  R_pfᵀ (p_c − p_f) onto the sphere of radius r, p_fc,i in ℱ_i, and its surface coordinates
  ξ_i = (a, b) of §6.5.1.

Everything read here comes from the simulator's last ``mj_forward`` stage, i.e. the state at the
start of the final physics substep of a control period (docs/design.md, 'One coherent sample per control period').
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from ..models.scene import CONTACT_SENSOR_DIM, tip_site_name

__all__ = ["TactileReading", "TactileSample", "TactileReader", "TACTILE_FIELDS", "TACTILE_WIDTH"]

# Per-fingertip tactile channels, in observation order, and their widths.
TACTILE_FIELDS = (
    ("contact", 1),     # 1.0 if the fingertip touches the object
    ("location", 3),    # pressed point on the fingertip surface, fingertip frame ℱ_i (m)
    ("xi", 2),          # surface coordinates (a, b) of §6.5.1 (rad)
    ("normal", 3),      # unit contact normal, fingertip → object, palm frame 𝒫
    ("force", 3),       # force of the fingertip on the object, 𝒫 (N)
    ("force_normal", 1),  # normal component f_n (N)
    ("force_tangential", 1),  # ‖f_t‖ (N)
    ("slip", 1),        # 1.0 if the contact slides faster than the env's slip_speed
)
TACTILE_WIDTH = sum(w for _, w in TACTILE_FIELDS)
_HALF_PI = 0.5 * math.pi


@dataclass
class TactileReading:
    """Per-fingertip contact data, all arrays (n, ·); zeros where ``found`` is False."""

    found: np.ndarray      # (n,) bool
    point: np.ndarray      # (n, 3) contact point in 𝒫 (m)
    normal: np.ndarray     # (n, 3) unit normal, fingertip → object, 𝒫
    force: np.ndarray      # (n, 3) force of the fingertip on the object, 𝒫 (N)
    force_n: np.ndarray    # (n,) normal component (N), > 0 when pressing
    point_f: np.ndarray    # (n, 3) contact point on the fingertip surface, frame ℱ_i (m)
    slip_speed: np.ndarray  # (n,) tangential sliding speed at the contact (m/s)


@dataclass
class TactileSample:
    """The same data as plain Python lists, for the environment's step (n fingers).

    ``rows`` is the tactile part of the observation, ``TACTILE_WIDTH`` values per finger with
    slip still as a speed (m/s) in the last slot; ``margin`` is the surface margin of
    :func:`~blindgrasp_gym.grasp.fingertip_surface.surface_margin` (π where no contact).
    """

    found: list[bool]
    rows: list[float]
    point: list[float]     # 3n, contact points in 𝒫
    normal: list[float]    # 3n
    force: list[float]     # 3n
    force_n: list[float]   # n
    force_t: list[float]   # n, ‖f_t‖
    margin: list[float]    # n
    slip_speed: list[float]  # n


class TactileReader:
    """Reads contact sensors and fingertip frames of ``model`` for the given fingers."""

    def __init__(self, model: mujoco.MjModel, fingers: list[str], object_body: int,
                 radii: np.ndarray | None = None):
        self.n = len(fingers)
        adr = np.array([model.sensor_adr[model.sensor(f"{f}_touch").id] for f in fingers])
        assert CONTACT_SENSOR_DIM == 17
        self.sensor_adr = adr  # sensordata address of each fingertip's contact sensor
        self._idx = (adr[:, None] + np.arange(17)).ravel()
        self.site = np.array([model.site(tip_site_name(f)).id for f in fingers])
        if radii is None:
            radii = np.array([model.geom_size[model.geom(f"{f}_tip_geom").id, 0] for f in fingers])
        self.radii = np.asarray(radii, dtype=float)
        self._radii = self.radii.tolist()
        self._geom_finger = {int(model.geom(f"{f}_tip_geom").id): i for i, f in enumerate(fingers)}
        self.tip_body = model.site_bodyid[self.site]
        self.obj_body = object_body

    def _slip_speeds(self, data: mujoco.MjData) -> list[float]:
        """Tangential rows of MuJoCo's contact-constraint velocity (``efc_vel``: relative velocity
        in the contact frame; normal row first for elliptic cones) per fingertip, m/s."""
        slip = [0.0] * self.n
        ncon = data.ncon
        if ncon:
            con = data.contact
            g1, g2 = con.geom1.tolist(), con.geom2.tolist()
            adr = con.efc_address.tolist()
            ev = data.efc_vel
            gf = self._geom_finger
            for k in range(ncon):
                i = gf.get(g1[k], gf.get(g2[k], -1))
                a = adr[k]
                if i >= 0 and a >= 0:
                    slip[i] = math.hypot(ev[a + 1], ev[a + 2])
        return slip

    def sample(self, data: mujoco.MjData) -> TactileSample:
        """One pass over the snapshot in plain floats (the env's hot path; n is 3 or 4, where
        Python arithmetic beats NumPy's per-call overhead)."""
        S = data.sensordata[self._idx].tolist()
        X = data.site_xmat[self.site].tolist()
        P = data.site_xpos[self.site].tolist()
        slip = self._slip_speeds(data)
        found, rows, point, normal, force, fns, fts, margin = [], [], [], [], [], [], [], []
        for i in range(self.n):
            b = 17 * i
            if S[b] < 0.5:
                found.append(False)
                rows.extend((0.0,) * TACTILE_WIDTH)
                point.extend((0.0, 0.0, 0.0))
                normal.extend((0.0, 0.0, 0.0))
                force.extend((0.0, 0.0, 0.0))
                fns.append(0.0)
                fts.append(0.0)
                margin.append(math.pi)
                slip[i] = 0.0
                continue
            fn, f1, f2 = S[b + 1], S[b + 2], S[b + 3]
            px, py, pz = S[b + 8], S[b + 9], S[b + 10]
            nx, ny, nz = S[b + 11], S[b + 12], S[b + 13]
            ax, ay, az = S[b + 14], S[b + 15], S[b + 16]
            # Second tangent t2 = n × t1; force of the fingertip on the object in 𝒫.
            bx, by, bz = ny * az - nz * ay, nz * ax - nx * az, nx * ay - ny * ax
            fx = fn * nx + f1 * ax + f2 * bx
            fy = fn * ny + f1 * ay + f2 * by
            fz = fn * nz + f1 * az + f2 * bz
            # Contact point in ℱ_i, R_pfᵀ (p − p_f), projected radially onto the sphere.
            R, q = X[i], P[i]
            dx, dy, dz = px - q[0], py - q[1], pz - q[2]
            vx = R[0] * dx + R[3] * dy + R[6] * dz
            vy = R[1] * dx + R[4] * dy + R[7] * dz
            vz = R[2] * dx + R[5] * dy + R[8] * dz
            vn = math.sqrt(vx * vx + vy * vy + vz * vz) or 1.0
            k = self._radii[i] / vn
            # ξ = (asin(y/R), atan2(−z, −x)), §6.5.1, and its distance to the workspace edge.
            xa = math.asin(max(-1.0, min(1.0, vy / vn)))
            xb = math.atan2(-vz, -vx)
            ft = math.hypot(f1, f2)
            found.append(True)
            rows.extend((1.0, vx * k, vy * k, vz * k, xa, xb, nx, ny, nz, fx, fy, fz, fn, ft,
                         slip[i]))
            point.extend((px, py, pz))
            normal.extend((nx, ny, nz))
            force.extend((fx, fy, fz))
            fns.append(fn)
            fts.append(ft)
            margin.append(min(_HALF_PI - abs(xa), -xb, xb + math.pi))
        return TactileSample(found, rows, point, normal, force, fns, fts, margin, slip)

    def read(self, data: mujoco.MjData) -> TactileReading:
        """The same sample as NumPy arrays."""
        s = self.sample(data)
        n = self.n
        rows = np.asarray(s.rows).reshape(n, TACTILE_WIDTH)
        return TactileReading(
            found=np.asarray(s.found, dtype=bool),
            point=np.asarray(s.point).reshape(n, 3),
            normal=np.asarray(s.normal).reshape(n, 3),
            force=np.asarray(s.force).reshape(n, 3),
            force_n=np.asarray(s.force_n),
            point_f=rows[:, 1:4].copy(),
            slip_speed=np.asarray(s.slip_speed),
        )
