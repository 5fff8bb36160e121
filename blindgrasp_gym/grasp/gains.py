"""Single-parameter PID tuning of thesis §4.3.3, (4.43)."""

from __future__ import annotations

import numpy as np

__all__ = ["pid_gains", "gain_matrix"]


def pid_gains(M_hat, K1, K2, eps: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(4.43): K_p = M̂(K1 + K2/ε), K_i = M̂ K1/ε, K_d = M̂(K2 + I/ε). Scalars are taken as
    multiples of I₆. Returns (K_p, K_i, K_d), each (6, 6).

    The thesis's §4.4.1 values M̂ = 0.02 I, K1 = I, K2 = 2.5 I, ε = 0.0005 give
    K_p = 100.02 I, K_i = 40 I, K_d = 40.05 I (the thesis rounds to 100, 40, 40).
    """
    if not eps > 0:
        raise ValueError(f"ε must be > 0, got {eps}")

    def mat(v):
        a = np.asarray(v, dtype=float)
        return a * np.eye(6) if a.ndim == 0 else a

    M, k1, k2 = mat(M_hat), mat(K1), mat(K2)
    return M @ (k1 + k2 / eps), M @ k1 / eps, M @ (k2 + np.eye(6) / eps)


def gain_matrix(v) -> np.ndarray:
    """A gain given as a scalar (× I₆), 6 diagonal entries or a 6×6 matrix → (6, 6)."""
    a = np.asarray(v, dtype=float)
    if a.ndim == 0:
        return a * np.eye(6)
    if a.shape == (6,):
        return np.diag(a)
    if a.shape == (6, 6):
        return a
    raise ValueError(f"a gain must be a scalar, 6 diagonal entries or a 6×6 matrix, got {a.shape}")
