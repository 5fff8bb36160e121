"""Dense convex QPs for the controllers and the safety filter (docs/design.md, 'Quadratic
programs').

    minimise ½ xᵀ P x + cᵀ x   s.t.   A x = b,   h_l ≤ G x ≤ h_u,   x_l ≤ x ≤ x_u

Backends (``solver=``), each called directly with its workspace kept between solves:

* ``"piqp"`` (the default here and the GFO's) — PIQP's ``DenseSolver``: ``setup`` on the first
  solve, ``update`` after (``qpsolvers``' PIQP backend rebuilds the solver on every call). An
  interior-point method: it stops within its tolerances (a duality gap of 1e-8), which leaves a
  solution up to ~1e-4 from the exact optimum of a filter QP.
* ``"daqp"`` — DAQP's ``Model`` (a dual active-set method): ``setup`` on the first solve,
  ``update`` after, warm-started from the previous solve's active set (DAQP keeps it when the
  ``sense`` flags are not sent). A solve that fails warm is retried from the empty active set;
  one that fails (or an infeasible one) leaves the next solve cold. Its solutions are the exact
  optimum of the active set it ends on (KKT to ~1e-12).
* ``"gi"`` — this package's Goldfarb–Idnani dual active-set solver (:mod:`blindgrasp_gym.gi_qp`,
  compiled, its NumPy reference where the extension is not built), for a positive definite P:
  it starts each solve from the unconstrained minimum (no warm start) and adds the most
  violated constraint at a time, ending on the exact optimum of its active set. P's inverse
  Cholesky factor is kept while P is unchanged. No equality rows (p = 0), no duals.
* any other solver that ``qpsolvers`` knows, or ``"qpsolvers:NAME"`` for any of them including
  PIQP and DAQP (the comparison path: ``qpsolvers.solve_qp`` rebuilds the solver each call).

A status other than *solved* is a failure: :meth:`DenseQP.solve` returns it and never hands out
that solution. The statuses are the same words for every backend: ``"solved"``,
``"primal_infeasible"``, ``"dual_infeasible"``, ``"max_iter_reached"``, ``"numerics"``, …
(:data:`PIQP_STATUS`, :data:`DAQP_STATUS`; ``"failed"`` through ``qpsolvers``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

__all__ = ["QPResult", "DenseQP", "BACKENDS", "DAQP_STATUS", "PIQP_STATUS"]

#: The backends :class:`DenseQP` calls directly (any other name goes through ``qpsolvers``).
BACKENDS = ("piqp", "daqp", "gi")

#: DAQP's exit flags (daqp/include/constants.h) → the statuses of :class:`QPResult`.
DAQP_STATUS = {1: "solved", 2: "solved", -1: "primal_infeasible", -2: "cycling",
               -3: "dual_infeasible", -4: "max_iter_reached", -5: "nonconvex",
               -6: "overdetermined_initial_active_set", -7: "time_limit_reached"}


def _piqp_status(status: Any) -> str:
    """PIQP's ``Status.PIQP_PRIMAL_INFEASIBLE`` → ``"primal_infeasible"`` (and so on)."""
    name = str(status).split(".")[-1]
    return "solved" if name == "PIQP_SOLVED" else name.removeprefix("PIQP_").lower()


#: PIQP's statuses → the statuses of :class:`QPResult` (for reference; :func:`_piqp_status`).
PIQP_STATUS = {f"PIQP_{s.upper()}": s for s in
               ("solved", "primal_infeasible", "dual_infeasible", "max_iter_reached",
                "numerics", "unsolved", "invalid_settings")}


@dataclass
class QPResult:
    x: np.ndarray | None        # the solution, None unless solved
    status: str                 # "solved" or the reason (the same words for every backend)
    y: np.ndarray | None = None     # equality multipliers (PIQP convention)
    z: np.ndarray | None = None     # inequality multipliers z_u − z_l (PIQP convention)

    @property
    def solved(self) -> bool:
        return self.status == "solved"


_ARGS = frozenset({"P", "c", "A", "b", "G", "h_l", "h_u", "x_l", "x_u"})


class DenseQP:
    """A QP of fixed sizes (n variables, p equalities, q inequalities) solved repeatedly.
    ``duals=False`` skips copying the multipliers into the result (``y``/``z`` are None).
    ``max_iter`` is PIQP's iteration limit; DAQP's active-set iterations (one constraint in or
    out each) are limited to ``daqp_iter_limit``.

    :attr:`piqp_settings` / :attr:`daqp_settings` (class defaults, empty: the solvers' own)
    are applied when a solver is set up, e.g. PIQP's ``eps_duality_gap_abs``.

    ``soft`` (DAQP only): the q inequality rows softened, ``soft[j]`` > 0 the weight w_j of
    row j's squared violation s_j. The QP becomes

        minimise ½ xᵀ P x + cᵀ x + Σ_j w_j s_j²   s.t.   h_l − s ≤ G x ≤ h_u + s,   s ≥ 0

    (the equalities and the simple bounds stay hard), solved by DAQP's soft constraints: in its
    dual, without the slacks as variables (DAQP's reciprocal weight is 1/(2 w_j)). The same
    optimum as the QP in (x, s) with the slacks as variables, to rounding."""

    piqp_settings: ClassVar[dict[str, Any]] = {}
    daqp_settings: ClassVar[dict[str, Any]] = {}

    def __init__(self, n: int, p: int, q: int, solver: str = "piqp", max_iter: int = 200,
                 constant: tuple[str, ...] = (), duals: bool = True,
                 daqp_iter_limit: int = 1000, soft: np.ndarray | None = None):
        self.duals = duals
        self._soft: np.ndarray | None = None
        if soft is not None:
            w = np.asarray(soft, dtype=float)
            if solver != "daqp":
                raise ValueError(f"soft rows need solver='daqp' (DAQP's soft constraints), got "
                                 f"solver={solver!r}")
            if w.shape != (q,) or not np.all(np.isfinite(w)) or np.any(w <= 0):
                raise ValueError(f"soft: expected {q} finite weights > 0, one per inequality "
                                 f"row, got shape {w.shape}")
            # DAQP's reciprocal quadratic weights, one per constraint (simple bounds, A, G);
            # only the rows marked soft read theirs
            self._soft = np.concatenate([np.ones(n + p), 0.5 / w])
        self.n, self.p, self.q = n, p, q
        unknown = set(constant) - _ARGS
        if unknown:
            raise ValueError(f"unknown QP argument(s) {sorted(unknown)} in constant")
        self.constant = frozenset(constant)
        # which DAQP arrays each update sends (all of them at setup)
        self._daqp_sends = ("P" not in self.constant, "c" not in self.constant,
                            not {"A", "G"} <= self.constant,
                            not {"b", "h_l", "h_u", "x_l", "x_u"} <= self.constant)
        self.solver = solver
        self._piqp: Any = None
        self._daqp: Any = None
        self._max_iter = max_iter
        self._daqp_iter_limit = daqp_iter_limit
        self._daqp_warm = False        # the next DAQP solve starts from the last active set
        self.warm_retries = 0          # DAQP solves that failed warm and were redone cold
        if solver == "piqp":
            import piqp

            self._piqp_mod = piqp
        elif solver == "daqp":
            import daqp

            self._daqp_mod = daqp
            # the sense flags of a cold start: inequalities, then the equalities (5: active and
            # immutable), in DAQP's order (simple bounds, A, G)
            self._daqp_sense = np.zeros(n + p + q, dtype=np.intc)
            self._daqp_sense[n:n + p] = 5
            if self._soft is not None:
                self._daqp_sense[n + p:] = 8         # DAQP_SOFT
        elif solver == "gi":
            from . import gi_qp

            if p:
                raise ValueError("the 'gi' QP backend takes no equality rows (p = 0); use "
                                 "'piqp' or 'daqp' for a QP with equalities")
            self._gi_mod = gi_qp
            self._gi_solve = gi_qp.compiled()
            self._gi_P: np.ndarray | None = None      # the P that _gi_J0 factors
            self._gi_J0 = np.empty((n, n))
            self._gi_inf = np.full(n, np.inf)
            self._gi_ninf = np.full(n, -np.inf)
        else:
            import qpsolvers

            self._qpsolvers_name = solver.removeprefix("qpsolvers:")
            if self._qpsolvers_name not in qpsolvers.available_solvers:
                raise ValueError(f"QP solver {solver!r} is not installed; available: "
                                 f"{', '.join(BACKENDS)} (called directly), "
                                 f"{sorted(qpsolvers.available_solvers)} through qpsolvers")

    def cold_start(self) -> None:
        """Forget the last active set: the next DAQP solve starts cold (an episode's solves
        then do not depend on the episode before). PIQP keeps no warm start."""
        self._daqp_warm = False

    def solve(self, P: np.ndarray, c: np.ndarray, A: np.ndarray, b: np.ndarray,
              G: np.ndarray, h_l: np.ndarray, h_u: np.ndarray, x_l: np.ndarray | None = None,
              x_u: np.ndarray | None = None) -> QPResult:
        """Solve; box bounds ``x_l``/``x_u`` (optional) go to PIQP's own variable bounds (DAQP's
        simple bounds). With PIQP and DAQP, the arguments named in ``constant`` at
        construction are sent at setup only."""
        if self.solver == "piqp":
            return self._solve_piqp(P, c, A, b, G, h_l, h_u, x_l, x_u)
        if self.solver == "daqp":
            return self._solve_daqp(P, c, A, b, G, h_l, h_u, x_l, x_u)
        if self.solver == "gi":
            return self._solve_gi(P, c, G, h_l, h_u, x_l, x_u)
        if x_l is not None or x_u is not None:
            eye = np.eye(self.n)
            lo = np.full(self.n, -np.inf) if x_l is None else np.asarray(x_l, float)
            hi = np.full(self.n, np.inf) if x_u is None else np.asarray(x_u, float)
            G, h_l, h_u = (np.vstack([G, eye]), np.concatenate([h_l, lo]),
                           np.concatenate([h_u, hi]))
        return self._solve_qpsolvers(P, c, A, b, G, h_l, h_u)

    def _solve_piqp(self, P: np.ndarray, c: np.ndarray, A: np.ndarray, b: np.ndarray,
                    G: np.ndarray, h_l: np.ndarray, h_u: np.ndarray, x_l: np.ndarray | None,
                    x_u: np.ndarray | None) -> QPResult:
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
            for k, v in self.piqp_settings.items():
                setattr(s.settings, k, v)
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
            return QPResult(None, _piqp_status(status))
        r = self._piqp.result
        if not self.duals:
            return QPResult(np.array(r.x), "solved")
        return QPResult(np.array(r.x), "solved", np.array(r.y), np.array(r.z_u) - np.array(r.z_l))

    def _solve_daqp(self, P: np.ndarray, c: np.ndarray, A: np.ndarray, b: np.ndarray,
                    G: np.ndarray, h_l: np.ndarray, h_u: np.ndarray, x_l: np.ndarray | None,
                    x_u: np.ndarray | None) -> QPResult:
        """DAQP's layout: simple bounds on all n variables first (±inf where not given), then
        the rows [A; G] with the equality rows' sense 5. DAQP keeps references to the arrays
        it is given (it does not copy C-contiguous float arrays): every matrix and vector sent
        here is a fresh one or one the caller passes again each time it changes (a C-ordered
        float64 [A; G] is sent as it is, no copy); the bounds are written into two arrays of
        this object's, which are sent again at every update (the parts named in ``constant``
        written at setup only)."""
        n, p = self.n, self.p
        model = self._daqp
        send_P, send_c, send_A, send_b = self._daqp_sends
        H = np.ascontiguousarray(P, dtype=float) if model is None or send_P else None
        f = np.ascontiguousarray(c, dtype=float) if model is None or send_c else None
        if model is None or send_A:
            M = (np.ascontiguousarray(G, dtype=float) if p == 0
                 else np.ascontiguousarray(np.vstack([A, G]), dtype=float))
        else:
            M = None
        bu: np.ndarray | None = None
        bl: np.ndarray | None = None
        if model is None or send_b:
            if model is None:
                self._daqp_upper = np.empty(n + p + self.q)
                self._daqp_lower = np.empty(n + p + self.q)
            bu, bl = self._daqp_upper, self._daqp_lower
            if x_u is None:
                bu[:n] = np.inf
            else:
                bu[:n] = x_u
            if x_l is None:
                bl[:n] = -np.inf
            else:
                bl[:n] = x_l
            # a constant part is written at setup only (the solver keeps what setup sent)
            const = self.constant if model is not None else frozenset()
            if p and "b" not in const:
                bu[n:n + p] = b
                bl[n:n + p] = b
            if "h_u" not in const:
                bu[n + p:] = h_u
            if "h_l" not in const:
                bl[n + p:] = h_l
        if model is None:
            model = self._daqp_mod.Model()
            model.settings = {"iter_limit": self._daqp_iter_limit, **self.daqp_settings}
            flag, _ = model.setup(H, f, M, bu, bl, self._daqp_sense)
            if flag < 0:
                return QPResult(None, DAQP_STATUS.get(flag, f"daqp_setup_exitflag_{flag}"))
            if self._soft is not None:
                model.soft_weights(rho_l=self._soft, rho_u=self._soft)
            self._daqp = model
        else:
            # cold: the empty active set (warm: DAQP keeps the last one when no sense is sent)
            sense = None if self._daqp_warm else self._daqp_sense
            if not (H is None and f is None and M is None and bu is None and sense is None):
                model.update(H=H, f=f, A=M, bupper=bu, blower=bl, sense=sense)
        x, _, flag, info = model.solve()
        if flag != 1 and flag != 2 and flag != -1 and self._daqp_warm:
            # failed from the last active set: once more from the empty one
            self.warm_retries += 1
            model.update(sense=self._daqp_sense)
            x, _, flag, info = model.solve()
        if flag == 1 or flag == 2:
            self._daqp_warm = True
            if not self.duals:
                return QPResult(x, "solved")
            lam = info["lam"]        # Hx + f + [I; A; G]ᵀ λ = 0: the PIQP signs
            return QPResult(x, "solved", lam[n:n + p].copy(), lam[n + p:].copy())
        self._daqp_warm = False
        return QPResult(None, DAQP_STATUS.get(flag, f"daqp_exitflag_{flag}"))

    def _solve_gi(self, P: np.ndarray, c: np.ndarray, G: np.ndarray, h_l: np.ndarray,
                  h_u: np.ndarray, x_l: np.ndarray | None, x_u: np.ndarray | None) -> QPResult:
        """The ``"gi"`` backend: J₀ = L⁻ᵀ of P (factored again only when P changes; a P that
        is not positive definite is the status ``"nonconvex"``), then one solve."""
        last = self._gi_P
        if last is None or ("P" not in self.constant and not np.array_equal(last, P)):
            try:
                self._gi_J0 = self._gi_mod.inverse_cholesky(P)
            except np.linalg.LinAlgError:
                self._gi_P = None
                return QPResult(None, "nonconvex")
            self._gi_P = np.array(P, dtype=float)
        f = np.ascontiguousarray
        args = (self._gi_J0, f(c, dtype=float), f(G, dtype=float), f(h_l, dtype=float),
                f(h_u, dtype=float), self._gi_ninf if x_l is None else f(x_l, dtype=float),
                self._gi_inf if x_u is None else f(x_u, dtype=float))
        if self._gi_solve is not None:
            x = np.empty(self.n)
            code, _ = self._gi_solve(*args, x)
        else:
            x, code, _ = self._gi_mod.solve(*args)
        if code != 0:
            return QPResult(None, self._gi_mod.STATUS[code])
        return QPResult(x, "solved")

    def _solve_qpsolvers(self, P: np.ndarray, c: np.ndarray, A: np.ndarray, b: np.ndarray,
                         G: np.ndarray, h_l: np.ndarray, h_u: np.ndarray) -> QPResult:
        import qpsolvers

        fin_u, fin_l = np.isfinite(h_u), np.isfinite(h_l)
        Gq = np.vstack([G[fin_u], -G[fin_l]])
        hq = np.concatenate([h_u[fin_u], -h_l[fin_l]])
        x = qpsolvers.solve_qp(P, c, Gq, hq, A, b, solver=self._qpsolvers_name)
        if x is None:
            return QPResult(None, "failed")
        return QPResult(np.asarray(x), "solved")
