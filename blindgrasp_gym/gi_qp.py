"""A dual active-set QP solver (Goldfarb and Idnani's method) for small dense strictly convex QPs,
the safety filter's projection in particular:

    minimise ½ xᵀ P x + cᵀ x   s.t.   h_l ≤ G x ≤ h_u,   x_l ≤ x ≤ x_u      (P ≻ 0)

The filter's QP (6.101) is the projection min ‖u − u_nom‖² on the rows Â u ≥ b̂ and the torque
box: 16 variables, ~60–90 one-sided rows, of which a handful are active. A dual method starts
from the unconstrained minimum (u_nom itself) and adds the most violated constraint one at a
time, keeping the KKT conditions of the constraints taken so far, so it needs as many
iterations as there are active constraints and ends on the exact optimum of its active set
(KKT to rounding). What it keeps between iterations (Goldfarb and Idnani, *A numerically stable
dual method for solving strictly convex quadratic programs*, Math. Programming 27, 1983):

* J, an n × n matrix with J Jᵀ = P⁻¹ (at the start L⁻ᵀ, P = L Lᵀ), whose first q columns span
  the active normals N in the P⁻¹ metric: Jᵀ N = [R; 0] with R upper triangular (q × q);
* for a violated constraint nᵀx ≥ β: d = Jᵀ n, the primal direction z = J₂ d₂ (J's columns q…n−1),
  the dual direction r = R⁻¹ d₁; the full step t₂ = −(nᵀx − β) / ‖d₂‖² makes it active; the
  partial step t₁ = min u_j / r_j over r_j > 0 drops the active constraint whose multiplier
  would turn negative; neither (d₂ = 0 and r ≤ 0) means the QP is infeasible;
* a constraint is added by Givens rotations that fold d₂ into its first entry (J's columns
  rotated alike) and dropped by rotations that make R triangular again.

Each one-sided constraint is a row (a side of h_l ≤ G x ≤ h_u, or of the box; an infinite
bound is none). The most violated one is the one with the most negative slack per unit of its
row's norm; a slack above −``feas_tol`` (in those units) counts as met.

:func:`solve` is the NumPy reference; ``blindgrasp_gym._gi_qp.solve`` its compiled twin (the
same steps in the same order, on plain arrays), which :class:`~blindgrasp_gym.qp.DenseQP` calls
as the ``"gi"`` backend. ``tests/test_gi_qp.py`` compares the two with each other and with DAQP
and PIQP.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .compiled import import_extension

__all__ = ["solve", "inverse_cholesky", "STATUS", "FEAS_TOL", "compiled"]

#: Exit codes of :func:`solve` (and of the compiled twin) → the statuses of ``QPResult``.
STATUS = {0: "solved", 1: "primal_infeasible", 2: "max_iter_reached", 3: "non_finite"}

#: A one-sided constraint counts as met when its slack per unit row norm is above −FEAS_TOL.
FEAS_TOL = 1e-10
#: d₂ counts as zero (the new normal lies in the span of the active ones) when
#: ‖d₂‖² ≤ DEP_TOL ‖d‖².
DEP_TOL = 1e-14


def inverse_cholesky(P: np.ndarray) -> np.ndarray:
    """J₀ = L⁻ᵀ for P = L Lᵀ (upper triangular, J₀ J₀ᵀ = P⁻¹), C-ordered: the solver's start.
    Raises ``np.linalg.LinAlgError`` when P is not positive definite."""
    L = np.linalg.cholesky(np.asarray(P, dtype=float))
    n = L.shape[0]
    return np.ascontiguousarray(np.linalg.solve(L, np.eye(n)).T)


def _constraint(k: int, G: np.ndarray, q: int) -> tuple[np.ndarray, float]:
    """Normal n_k and sign of one-sided constraint k: rows 2i (lower), 2i + 1 (upper) of G for
    i < q, then the box: 2q + 2i (x_i ≥ x_l,i), 2q + 2i + 1 (x_i ≤ x_u,i)."""
    if k < 2 * q:
        g = G[k // 2]
    else:
        g = np.zeros(G.shape[1])
        g[(k - 2 * q) // 2] = 1.0
    return (g, 1.0) if k % 2 == 0 else (g, -1.0)


def solve(J0: np.ndarray, c: np.ndarray, G: np.ndarray, h_l: np.ndarray, h_u: np.ndarray,
          x_l: np.ndarray, x_u: np.ndarray, max_iter: int = 1000, feas_tol: float = FEAS_TOL
          ) -> tuple[np.ndarray, int, int]:
    """(x, exit code, iterations) of the QP above, with J₀ = :func:`inverse_cholesky` (P).
    The exit code is a key of :data:`STATUS`; x is the last iterate (the solution when 0)."""
    J = np.array(J0, dtype=float)
    n = J.shape[0]
    G = np.asarray(G, dtype=float).reshape(-1, n)
    q_rows = G.shape[0]
    c = np.asarray(c, dtype=float)
    lo = np.concatenate([np.asarray(h_l, float), np.asarray(x_l, float)])
    hi = np.concatenate([np.asarray(h_u, float), np.asarray(x_u, float)])
    norms = np.concatenate([np.sqrt(np.einsum("ij,ij->i", G, G)), np.ones(n)])
    scale = np.where(norms > 0.0, 1.0 / np.where(norms > 0.0, norms, 1.0), 1.0)
    x = -(J @ (J.T @ c))                     # the unconstrained minimum −P⁻¹ c
    R = np.zeros((n, n))
    active: list[int] = []                    # one-sided constraint ids
    u = np.zeros(n + 1)                       # their multipliers (and the new one's, at q)
    it = 0
    while True:
        # step 1: the most violated constraint, per unit of its row's norm
        v = np.concatenate([G @ x, x])
        worst, p = -feas_tol, -1
        for i in range(q_rows + n):
            for side in (0, 1):
                k = 2 * i + side
                if k in active:
                    continue
                bound = lo[i] if side == 0 else hi[i]
                if not math.isfinite(bound):
                    if math.isnan(bound):
                        return x, 3, it
                    continue
                s = (v[i] - bound) if side == 0 else (bound - v[i])
                s *= scale[i]
                if s != s:                    # a NaN in c, G or x: no answer to give
                    return x, 3, it
                if s < worst:
                    worst, p = s, k
        if p < 0:
            return x, (0 if bool(np.isfinite(x).all()) else 3), it
        g, sg = _constraint(p, G, q_rows)
        npv = sg * g
        beta = sg * (lo[p // 2] if p % 2 == 0 else hi[p // 2])
        u[len(active)] = 0.0
        while True:                           # step 2, until p is added
            it += 1
            if it > max_iter:
                return x, 2, it
            qa = len(active)
            d = J.T @ npv
            d2 = d[qa:]
            zn = float(d2 @ d2)
            dd = float(d @ d)
            full = zn > DEP_TOL * dd
            z = J[:, qa:] @ d2
            r = _back_substitute(R, d, qa)
            t1, drop = math.inf, -1
            for j in range(qa):
                if r[j] > 0.0:
                    tj = u[j] / r[j]
                    if tj < t1:
                        t1, drop = tj, j
            s_p = float(npv @ x) - beta
            t2 = -s_p / zn if full else math.inf
            t = min(t1, t2)
            if math.isinf(t):
                return x, 1, it
            if full:
                x = x + t * z
            u[:qa] -= t * r[:qa]
            u[qa] += t
            if full and t2 <= t1:             # a full step: add p
                _add(J, R, d, qa)
                active.append(p)
                break
            _drop(J, R, u, drop, qa)          # a partial step: drop one, try p again
            del active[drop]


def _back_substitute(R: np.ndarray, d: np.ndarray, qa: int) -> np.ndarray:
    """r = R⁻¹ d₁ (R upper triangular, its first qa columns)."""
    r = np.zeros(max(qa, 1))
    for i in range(qa - 1, -1, -1):
        acc = d[i]
        for j in range(i + 1, qa):
            acc -= R[i, j] * r[j]
        r[i] = acc / R[i, i]
    return r


def _givens(a: float, b: float) -> tuple[float, float, float]:
    """(c, s, ρ) with [c s; −s c] (a, b) = (ρ, 0)."""
    rho = math.sqrt(a * a + b * b)
    if rho == 0.0:
        return 1.0, 0.0, 0.0
    return a / rho, b / rho, rho


def _add(J: np.ndarray, R: np.ndarray, d: np.ndarray, qa: int) -> None:
    """Fold d's entries qa…n−1 into entry qa (J's columns rotated alike); R's column qa ← d₀…d_qa."""
    n = J.shape[0]
    d = d.copy()
    for j in range(n - 1, qa, -1):
        c, s, rho = _givens(d[j - 1], d[j])
        if s == 0.0:
            continue
        d[j - 1], d[j] = rho, 0.0
        a, b = J[:, j - 1].copy(), J[:, j].copy()
        J[:, j - 1] = c * a + s * b
        J[:, j] = -s * a + c * b
    R[:qa + 1, qa] = d[:qa + 1]


def _drop(J: np.ndarray, R: np.ndarray, u: np.ndarray, k: int, qa: int) -> None:
    """Remove active constraint k of qa: R's column k out, R made triangular again by rotations of
    its rows (J's columns rotated alike); multipliers shifted (the new one's, at qa, too)."""
    for j in range(k, qa - 1):
        R[:, j] = R[:, j + 1]
    R[:, qa - 1] = 0.0
    for j in range(k, qa - 1):
        c, s, rho = _givens(R[j, j], R[j + 1, j])
        if s == 0.0:
            continue
        R[j, j], R[j + 1, j] = rho, 0.0
        for i in range(j + 1, qa - 1):
            a, b = R[j, i], R[j + 1, i]
            R[j, i] = c * a + s * b
            R[j + 1, i] = -s * a + c * b
        a, b = J[:, j].copy(), J[:, j + 1].copy()
        J[:, j] = c * a + s * b
        J[:, j + 1] = -s * a + c * b
    u[k:qa] = u[k + 1:qa + 1]
    u[qa] = 0.0


def compiled() -> Callable[..., tuple[int, int]] | None:
    """The compiled twin's ``solve``, or None when the extension was not built (or
    ``BLINDGRASP_PURE_PYTHON`` is set: :func:`~blindgrasp_gym.compiled.import_extension`)."""
    module, _ = import_extension("_gi_qp")
    return None if module is None else module.solve
