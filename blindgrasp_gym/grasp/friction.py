"""Friction quantities of the point-contact-with-friction model, thesis (3.2)."""

from __future__ import annotations

import numpy as np

__all__ = ["normal_tangential", "required_friction"]


def normal_tangential(f: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split contact forces ``f`` (k, 3) along unit normals ``n`` (k, 3): f_n (k,) and f_t (k, 3)."""
    fn = np.einsum("ij,ij->i", f, n)
    return fn, f - fn[:, None] * n


def required_friction(f: np.ndarray, n: np.ndarray) -> np.ndarray:
    """β_i = ‖f_t‖ / f_n, the friction coefficient contact i needs to stick (3.2); ``inf`` where
    f_n ≤ 0 and the force is non-zero, 0 where there is no force. (k,)."""
    fn, ft = normal_tangential(f, n)
    ftn = np.linalg.norm(ft, axis=1)
    out = np.zeros_like(fn)
    pos = fn > 0
    out[pos] = ftn[pos] / fn[pos]
    out[~pos & (ftn > 0)] = np.inf
    return out
