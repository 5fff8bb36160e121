"""Tactile emulation for hands without tactile sensors, thesis Algorithms 3.1–3.3.

From the fingertip centres p_pt,i (forward kinematics of the measured q) and the fingertip frames,
estimate each contact normal for a flat or round object (Alg. 3.1), then the contact point on the
spherical fingertip (Alg. 3.2, equivalently r times the normal in the fingertip frame), for all
three grasping fingertips (Alg. 3.3). Normals here point from the fingertip into the object, the
observation's convention: Alg. 3.1's flat-object normals (outward from the object) are negated.
"""

from __future__ import annotations

import numpy as np

__all__ = ["contact_normals", "contact_points"]


def contact_normals(p_pt: np.ndarray, surface: str) -> np.ndarray:
    """(3, 3) unit normals fingertip → object for fingertip centres ``p_pt`` (3, 3) (Alg. 3.1).

    flat: r⊥ = (p_t0t2 · û) û − p_t0t2 with û = p_t0t1/‖p_t0t1‖ (the thesis leaves p_t0t1
    unnormalised, which only scales r⊥ when ‖p_t0t1‖ = 1); fingers 0 and 1 press along −r⊥,
    finger 2 along +r⊥. round: towards the fingertip centroid (the thesis writes a sum for
    the centroid; the mean is meant).
    """
    p = np.asarray(p_pt, dtype=float)
    if surface == "flat":
        d01, d02 = p[1] - p[0], p[2] - p[0]
        u = d01 / np.linalg.norm(d01)
        r_perp = (d02 @ u) * u - d02
        n0 = r_perp / np.linalg.norm(r_perp)      # object's outward normal at fingers 0, 1
        return np.array([-n0, -n0, n0])
    if surface == "round":
        c = p.mean(axis=0)
        d = c - p
        return d / np.linalg.norm(d, axis=1, keepdims=True)
    raise ValueError(f"object_surface must be 'flat' or 'round', got {surface!r}")


def contact_points(normals: np.ndarray, R_pf: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Alg. 3.2: the contact point on each spherical fingertip in its frame ℱ_i, (3, 3) m:
    r_i · R_pf,iᵀ n_i (the sphere point whose outward normal is the contact normal)."""
    return np.asarray(radius)[:, None] * np.einsum("nji,nj->ni", R_pf, normals)
