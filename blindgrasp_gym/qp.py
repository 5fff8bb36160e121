"""Dense convex QPs for the controllers and the safety filter (docs/design.md, 'Quadratic
programs').

    minimise ½ xᵀ P x + cᵀ x   s.t.   A x = b,   h_l ≤ G x ≤ h_u,   x_l ≤ x ≤ x_u

The default backend is PIQP called directly — ``setup`` on the first solve, ``update`` after —
because ``qpsolvers``' PIQP backend rebuilds the solver on every call. Any other solver that
``qpsolvers`` knows can be named instead (for comparisons). A status other than *solved* is a
failure: :meth:`DenseQP.solve` returns it and never hands out that solution.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["QPResult", "DenseQP"]


@dataclass
class QPResult:
    x: np.ndarray | None        # the solution, None unless solved
    status: str                 # "solved" or the solver's reason
    y: np.ndarray | None = None     # equality multipliers (PIQP convention)
    z: np.ndarray | None = None     # inequality multipliers z_u − z_l (PIQP convention)

    @property
    def solved(self) -> bool:
        return self.status == "solved"


class DenseQP:
    """A QP of fixed sizes (n variables, p equalities, q inequalities) solved repeatedly.
    ``duals=False`` skips copying PIQP's multipliers into the result (``y``/``z`` are None)."""

    def __init__(self, n: int, p: int, q: int, solver: str = "piqp", max_iter: int = 200,
                 constant: tuple[str, ...] = (), duals: bool = True):
        self.duals = duals
        self.n, self.p, self.q = n, p, q
        unknown = set(constant) - {"P", "c", "A", "b", "G", "h_l", "h_u", "x_l", "x_u"}
        if unknown:
            raise ValueError(f"unknown QP argument(s) {sorted(unknown)} in constant")
        self.constant = frozenset(constant)
        self.solver = solver
        self._piqp = None
        self._max_iter = max_iter
        if solver == "piqp":
            import piqp

            self._piqp_mod = piqp
        else:
            import qpsolvers

            if solver not in qpsolvers.available_solvers:
                raise ValueError(f"QP solver {solver!r} is not installed; available: "
                                 f"{sorted(qpsolvers.available_solvers)}")

    def solve(self, P, c, A, b, G, h_l, h_u, x_l=None, x_u=None) -> QPResult:
        """Solve; box bounds ``x_l``/``x_u`` (optional) go to PIQP's own variable bounds. With
        PIQP, the arguments named in ``constant`` at construction are sent at setup only."""
        if self.solver == "piqp":
            return self._solve_piqp(P, c, A, b, G, h_l, h_u, x_l, x_u)
        if x_l is not None or x_u is not None:
            eye = np.eye(self.n)
            lo = np.full(self.n, -np.inf) if x_l is None else np.asarray(x_l, float)
            hi = np.full(self.n, np.inf) if x_u is None else np.asarray(x_u, float)
            G, h_l, h_u = (np.vstack([G, eye]), np.concatenate([h_l, lo]),
                           np.concatenate([h_u, hi]))
        return self._solve_qpsolvers(P, c, A, b, G, h_l, h_u)

    def _solve_piqp(self, P, c, A, b, G, h_l, h_u, x_l, x_u) -> QPResult:
        piqp = self._piqp_mod
        given = dict(P=P, c=c, A=A, b=b, G=G, h_l=h_l, h_u=h_u, x_l=x_l, x_u=x_u)
        matrices = ("P", "A", "G")
        if self._piqp is None:
            args = {k: (np.asfortranarray(v, dtype=float) if k in matrices
                        else np.asarray(v, dtype=float))
                    for k, v in given.items() if v is not None}
            s = piqp.DenseSolver()
            s.settings.verbose = False
            s.settings.max_iter = self._max_iter
            s.setup(**args)
            self._piqp = s
        else:
            args = {k: (np.asfortranarray(v, dtype=float) if k in matrices
                        else np.asarray(v, dtype=float))
                    for k, v in given.items() if v is not None and k not in self.constant}
            if args:
                self._piqp.update(**args)
        status = self._piqp.solve()
        if status != piqp.PIQP_SOLVED:
            return QPResult(None, str(status).split(".")[-1])
        r = self._piqp.result
        if not self.duals:
            return QPResult(np.array(r.x), "solved")
        return QPResult(np.array(r.x), "solved", np.array(r.y), np.array(r.z_u) - np.array(r.z_l))

    def _solve_qpsolvers(self, P, c, A, b, G, h_l, h_u) -> QPResult:
        import qpsolvers

        fin_u, fin_l = np.isfinite(h_u), np.isfinite(h_l)
        Gq = np.vstack([G[fin_u], -G[fin_l]])
        hq = np.concatenate([h_u[fin_u], -h_l[fin_l]])
        x = qpsolvers.solve_qp(P, c, Gq, hq, A, b, solver=self.solver)
        if x is None:
            return QPResult(None, "failed")
        return QPResult(np.asarray(x), "solved")
