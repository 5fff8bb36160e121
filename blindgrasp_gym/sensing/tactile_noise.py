"""Tactile measurement noise: Gaussian noise on the contact location, normal and force, and
force quantisation (the env's ``tactile_noise``). Applied to the tactile rows of
:mod:`.tactile` (``TACTILE_WIDTH`` = 15 values per finger, slip as a speed) before the
observation is built; the derived channels (ξ, f_n, ‖f_t‖) follow from the noisy values.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..grasp.fingertip_surface import surface_coordinates

__all__ = ["parse_noise", "noisy_rows"]

_USER_KEYS = ("location", "normal", "force", "force_quantum")


def parse_noise(noise: Any) -> dict[str, float]:
    """Noise standard deviations from the env's ``tactile_noise``: absolute (``location`` m,
    ``normal``, ``force`` N), relative (``location_rel`` × r, ``force_rel`` × ‖f‖) and the force
    quantum (N). A float s means location s·r, normal s, force s·‖f‖."""
    out = dict.fromkeys(("location", "location_rel", "normal", "force", "force_rel",
                         "force_quantum"), 0.0)
    if isinstance(noise, dict):
        bad = set(noise) - set(_USER_KEYS)
        if bad:
            raise ValueError(f"tactile_noise keys {sorted(bad)} unknown; use {list(_USER_KEYS)}")
        out.update({k: float(v) for k, v in noise.items()})
    else:
        s = float(noise)
        out.update(location_rel=s, normal=s, force_rel=s)
    if any((not np.isfinite(v)) or v < 0 for v in out.values()):
        raise ValueError(f"tactile_noise values must be finite and ≥ 0, got {noise!r}")
    return out


def noisy_rows(rows: np.ndarray, noise: dict[str, float], radii: np.ndarray,
               rng: np.random.Generator) -> np.ndarray:
    """Tactile rows (n, 15) with the noise of :func:`parse_noise` (on touching fingers only)."""
    s = noise
    n = rows.shape[0]
    on = rows[:, 0:1]
    loc = rows[:, 1:4] + on * rng.normal(0, 1, (n, 3)) * (
        s["location"] + s["location_rel"] * radii[:, None])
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
