"""Dense convex QPs for the controllers and the safety filter (DESIGN.md §3).

    minimise ½ xᵀ P x + cᵀ x   s.t.   A x = b,   h_l ≤ G x ≤ h_u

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
    """A QP of fixed sizes (n variables, p equalities, q inequalities) solved repeatedly."""

    def __init__(self, n: int, p: int, q: int, solver: str = "piqp", max_iter: int = 200):
        self.n, self.p, self.q = n, p, q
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

    def solve(self, P, c, A, b, G, h_l, h_u) -> QPResult:
        if self.solver == "piqp":
            return self._solve_piqp(P, c, A, b, G, h_l, h_u)
        return self._solve_qpsolvers(P, c, A, b, G, h_l, h_u)

    def _solve_piqp(self, P, c, A, b, G, h_l, h_u) -> QPResult:
        piqp = self._piqp_mod
        args = dict(P=np.asfortranarray(P), c=np.asarray(c, float), A=np.asfortranarray(A),
                    b=np.asarray(b, float), G=np.asfortranarray(G),
                    h_l=np.asarray(h_l, float), h_u=np.asarray(h_u, float))
        if self._piqp is None:
            s = piqp.DenseSolver()
            s.settings.verbose = False
            s.settings.max_iter = self._max_iter
            s.setup(**args)
            self._piqp = s
        else:
            self._piqp.update(**args)
        status = self._piqp.solve()
        if status != piqp.PIQP_SOLVED:
            return QPResult(None, str(status).split(".")[-1])
        r = self._piqp.result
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
