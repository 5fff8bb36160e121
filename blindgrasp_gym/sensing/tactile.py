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
start of the final physics substep of a control period (DESIGN.md §3: one coherent sample).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..grasp.vec import cross_rows, norm_rows
from ..models.scene import CONTACT_SENSOR_DIM, tip_site_name

__all__ = ["TactileReading", "TactileReader"]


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


class TactileReader:
    """Reads contact sensors and fingertip frames of ``model`` for the given fingers."""

    def __init__(self, model: mujoco.MjModel, fingers: list[str], object_body: int,
                 radii: np.ndarray | None = None):
        self.n = len(fingers)
        adr = np.array([model.sensor_adr[model.sensor(f"{f}_touch").id] for f in fingers])
        assert CONTACT_SENSOR_DIM == 17
        self._idx = (adr[:, None] + np.arange(17)).ravel()
        self.site = np.array([model.site(tip_site_name(f)).id for f in fingers])
        if radii is None:
            radii = np.array([model.geom_size[model.geom(f"{f}_tip_geom").id, 0] for f in fingers])
        self.radii = np.asarray(radii, dtype=float)
        self._geom_finger = np.full(model.ngeom, -1, dtype=int)
        for i, f in enumerate(fingers):
            self._geom_finger[model.geom(f"{f}_tip_geom").id] = i
        self.tip_body = model.site_bodyid[self.site]
        self.obj_body = object_body

    def read(self, data: mujoco.MjData) -> TactileReading:
        T = data.sensordata[self._idx].reshape(self.n, 17)
        found = T[:, 0] > 0.5
        n = T[:, 11:14]
        t1 = T[:, 14:17]
        t2 = cross_rows(n, t1)
        force = T[:, 1:2] * n + T[:, 2:3] * t1 + T[:, 3:4] * t2
        p = T[:, 8:11]
        R = data.site_xmat[self.site].reshape(self.n, 3, 3)
        v = np.einsum("nji,nj->ni", R, p - data.site_xpos[self.site])
        # A tactile skin reports where on its surface it is pressed: project radially.
        vn = norm_rows(v)
        point_f = v * (self.radii / np.where(vn > 0, vn, 1.0))[:, None]
        # Sliding speed: the tangential rows of MuJoCo's contact constraint velocity (efc_vel,
        # relative velocity in the contact frame) for each fingertip's contact.
        slip = np.zeros(self.n)
        ncon = data.ncon
        if ncon:
            con = data.contact
            g1 = con.geom1[:ncon]
            fi = self._geom_finger[g1]
            fi = np.where(fi >= 0, fi, self._geom_finger[con.geom2[:ncon]])
            adr = con.efc_address[:ncon]
            ok = (fi >= 0) & (adr >= 0)
            if ok.any():
                ev = data.efc_vel
                a = adr[ok]
                slip[fi[ok]] = np.sqrt(ev[a + 1] ** 2 + ev[a + 2] ** 2)
        fn = T[:, 1].copy()
        if not found.all():
            m = ~found
            for a in (force, point_f, slip, fn):
                a[m] = 0.0
            p = p.copy()
            p[m] = 0.0
            n = n.copy()
            n[m] = 0.0
        return TactileReading(found, p, n, force, fn, point_f, slip)
