"""Small vector helpers that avoid NumPy's per-call overhead on the env's hot path."""

from __future__ import annotations

import numpy as np

__all__ = ["cross_rows", "norm_rows"]

_I1 = np.array([1, 2, 0])
_I2 = np.array([2, 0, 1])


def cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (k, 3) arrays (same result as ``np.cross``, less overhead)."""
    return a[:, _I1] * b[:, _I2] - a[:, _I2] * b[:, _I1]


def norm_rows(a: np.ndarray) -> np.ndarray:
    """Row-wise Euclidean norm of a (k, 3) array."""
    return np.sqrt(np.einsum("ij,ij->i", a, a))
