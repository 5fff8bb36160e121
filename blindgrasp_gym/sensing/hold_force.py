"""The force the ideal contact applies to hold each fingertip on the object, and the friction
that force would need (privileged truth of ``contact="ideal"``; never observed).

The ideal contact (Assumption 4.3, the grasp constraint (3.6); ``models.scene.IDEAL_CONTACT``)
is MuJoCo's frictional contact with a friction coefficient no grasp force reaches plus an
adhesion actuator on each grasping fingertip: the actuator pulls the fingertip and the object
together along the contact normal, the contact constraint pushes them apart and carries the
tangential force. What the fingertip exerts on the object is the sum of the two:

    f_i = Σ_k (R_kᵀ f_k − (A_i / c_i) n_k)

over the c_i contacts k of fingertip i with the object, with f_k the contact constraint force
in contact frame k (``mj_contactForce``; frame row 0 is the normal n_k from the fingertip into
the object, the object's surface normal at the contact) and A_i ≥ 0 the fingertip's adhesion
force (``actuator_force``; MuJoCo spreads a body actuator's force evenly over the body's
contacts). Expressed in the contact frame: f_n = f_i · n_i (> 0: the fingertip presses) and
f_t = f_i − f_n n_i, so the friction the grasp needs is the required friction of (3.2) that
§5.4.1 (Fig 5.7) and §6.5.1 (Fig 6.5d) plot,

    β_req,i = ‖f_t‖ / f_n,

the contact slipping in a real grasp wherever β_req,i > μ. Where f_n ≤ 0 the grasp holds the
fingertip on by adhesion alone — a real contact would separate — and β_req,i = inf
(``separating``); a fingertip without contact also reads f = 0, β_req = inf, separating.

Read after ``mj_step``: contacts, constraint forces and actuator forces are those of the last
physics substep's ``mj_forward``, the stage the tactile sensors sample (docs/design.md, 'One
coherent sample per control period'). At rest, Σ_i f_i balances the object's weight and any
applied wrench (``tests/test_ideal_contact.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

__all__ = ["HoldForce", "HoldForceReader"]


@dataclass
class HoldForce:
    """Per grasping fingertip (n of them), in 𝒫 (the world frame of the scene)."""

    force: np.ndarray       # (n, 3) f_i, the fingertip's force on the object (N)
    normal: np.ndarray      # (n, 3) unit object-surface normal n_i, fingertip → object
    force_normal: np.ndarray  # (n,) f_n (N), > 0 pressing
    force_tangential: np.ndarray  # (n,) ‖f_t‖ (N)
    required_friction: np.ndarray  # (n,) β_req = ‖f_t‖ / f_n; inf where f_n ≤ 0
    separating: np.ndarray  # (n,) bool: f_n ≤ 0, the contact would separate (or has)

    def info(self) -> dict[str, np.ndarray]:
        """The ``info`` entries (keys ``ideal_*``)."""
        return {"ideal_contact_force": self.force, "ideal_contact_normal": self.normal,
                "ideal_force_normal": self.force_normal,
                "ideal_force_tangential": self.force_tangential,
                "ideal_required_friction": self.required_friction,
                "ideal_separating": self.separating}


class HoldForceReader:
    """Reads :class:`HoldForce` from a scene model with the ideal contact's adhesion actuators
    (``<finger>_adhesion``) for ``fingers``; ``tip_geoms[i]`` is finger i's fingertip geom and
    ``object_geom`` the object's."""

    def __init__(self, model: mujoco.MjModel, fingers: list[str], tip_geoms: list[int],
                 object_geom: int):
        self.n = len(fingers)
        self._finger_of = {int(g): i for i, g in enumerate(tip_geoms)}
        self._obj = int(object_geom)
        self._adhesion = [model.actuator(f"{f}_adhesion").id for f in fingers]
        self._f6 = np.zeros(6)

    def read(self, model: mujoco.MjModel, data: mujoco.MjData) -> HoldForce:
        n = self.n
        # per fingertip: the constraint force on the object and the sum of the normals, in 𝒫
        acc = [[0.0] * 6 for _ in range(n)]
        count = [0] * n
        ncon = data.ncon
        if ncon:
            con = data.contact
            g1s, g2s = con.geom1.tolist(), con.geom2.tolist()
            adr = con.efc_address.tolist()
            frames = con.frame.tolist()
            f6, fo, obj = self._f6, self._finger_of, self._obj
            for k in range(ncon):
                g1, g2 = g1s[k], g2s[k]
                if g2 == obj and g1 in fo:
                    i, sign = fo[g1], 1.0
                elif g1 == obj and g2 in fo:
                    i, sign = fo[g2], -1.0      # the frame's normal points at the fingertip
                else:
                    continue
                if adr[k] < 0:
                    continue
                # f6[:3]: geom1's force on geom2 in the contact frame (rows n, t1, t2)
                mujoco.mj_contactForce(model, data, k, f6)
                a, b, c = f6[0] * sign, f6[1] * sign, f6[2] * sign
                F, v = frames[k], acc[i]
                for j in range(3):
                    v[j] += a * F[j] + b * F[3 + j] + c * F[6 + j]
                    v[3 + j] += sign * F[j]
                count[i] += 1
        adhesion = data.actuator_force[self._adhesion].tolist()
        force, normal = np.zeros((n, 3)), np.zeros((n, 3))
        fn, ft = np.zeros(n), np.zeros(n)
        beta = np.full(n, math.inf)
        for i in range(n):
            if count[i] == 0:
                continue
            v = acc[i]
            norm = math.sqrt(v[3] * v[3] + v[4] * v[4] + v[5] * v[5]) or 1.0
            nx, ny, nz = v[3] / norm, v[4] / norm, v[5] / norm
            # the adhesion, A_i / c_i along −n_k on the object at each of the c_i contacts
            pull = abs(adhesion[i]) / count[i]
            fx, fy, fz = v[0] - pull * v[3], v[1] - pull * v[4], v[2] - pull * v[5]
            f_n = fx * nx + fy * ny + fz * nz
            tx, ty, tz = fx - f_n * nx, fy - f_n * ny, fz - f_n * nz
            f_t = math.sqrt(tx * tx + ty * ty + tz * tz)
            force[i] = (fx, fy, fz)
            normal[i] = (nx, ny, nz)
            fn[i], ft[i] = f_n, f_t
            if f_n > 0:
                beta[i] = f_t / f_n
        return HoldForce(force, normal, fn, ft, beta, ~(fn > 0))
