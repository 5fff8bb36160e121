"""The dual active-set QP solver (:mod:`blindgrasp_gym.gi_qp`, the ``"gi"`` backend): its compiled
twin against the NumPy reference, both against DAQP and PIQP, and the KKT conditions of what it
returns, on generated QPs with the awkward cases of a filter QP (duplicate and zero rows,
two-sided rows, infinite bounds, infeasible rows)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from blindgrasp_gym import gi_qp
from blindgrasp_gym.qp import DenseQP

TIGHT_PIQP = dict(eps_abs=1e-11, eps_rel=1e-12, eps_duality_gap_abs=1e-13,
                  eps_duality_gap_rel=1e-13)


def _problem(seed, n, q, infeasible=False, two_sided=False, diagonal=False):
    """min ½xᵀPx + cᵀx s.t. h_l ≤ Gx ≤ h_u, −1 ≤ x ≤ 1: feasible by construction (h_l = G x₀ − s
    with x₀ in the box, a third of the rows tight at x₀), with a duplicated row, a zero row
    that is always met and, when asked, upper bounds; ``infeasible`` adds a row x₀ ≥ 2."""
    rng = np.random.default_rng(seed)
    G = rng.normal(size=(q, n))
    if q >= 3:
        G[1] = G[0]                      # a duplicate (linearly dependent) row
        G[2] = 0.0                       # a zero row, met (its bound is below 0)
    x0 = rng.uniform(-0.8, 0.8, size=n)
    s = rng.uniform(0.0, 0.5, size=q) * (rng.uniform(size=q) > 1 / 3)
    h_l = G @ x0 - s
    if q >= 3:
        h_l[2] = -1.0
    h_u = h_l + rng.uniform(0.0, 1.0, size=q) + s if two_sided else np.full(q, np.inf)
    if two_sided:
        h_l[rng.uniform(size=q) < 0.2] = -np.inf      # some rows bounded above only
        if q >= 3:
            h_u[2] = 1.0                              # the zero row met on both sides
    if infeasible:
        G[-1] = 0.0
        G[-1, 0] = 1.0
        h_l[-1], h_u[-1] = 2.0, np.inf
    if diagonal:
        P = np.diag(rng.uniform(0.5, 4.0, size=n))
    else:
        M = rng.normal(size=(n, n))
        P = M @ M.T + n * np.eye(n)
    c = rng.normal(scale=3.0, size=n)
    return P, c, G, h_l, h_u, -np.ones(n), np.ones(n)


def _kkt(P, c, G, h_l, h_u, lo, hi, x, tol=1e-8):
    """x is optimal: feasible, and P x + c = Σ λ_j n_j over the constraints active at x with
    λ ≥ 0 (non-negative least squares on the active normals, the multipliers' only freedom)."""
    from scipy.optimize import nnls

    n = len(x)
    assert np.all(G @ x >= h_l - tol) and np.all(G @ x <= h_u + tol)
    assert np.all(x >= lo - tol) and np.all(x <= hi + tol)
    normals = [G[i] for i in range(len(h_l)) if abs(G[i] @ x - h_l[i]) <= tol]
    normals += [-G[i] for i in range(len(h_u)) if abs(G[i] @ x - h_u[i]) <= tol]
    normals += [np.eye(n)[i] for i in range(n) if abs(x[i] - lo[i]) <= tol]
    normals += [-np.eye(n)[i] for i in range(n) if abs(x[i] - hi[i]) <= tol]
    grad = P @ x + c
    if not normals:
        np.testing.assert_allclose(grad, 0.0, atol=1e-7)
        return
    N = np.array(normals).T
    lam, resid = nnls(N, grad)
    assert resid <= 1e-6 * max(1.0, np.linalg.norm(grad)), resid


@pytest.mark.compiled
@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 20), q=st.integers(0, 60),
       infeasible=st.booleans(), two_sided=st.booleans(), diagonal=st.booleans())
def test_compiled_twin_takes_the_reference_steps(seed, n, q, infeasible, two_sided, diagonal):
    """The C solver and the NumPy reference end with the same exit code and, when solved, at
    the same x (to rounding: the sums run in another order, which can also break a tie between
    two steps differently, so the iteration counts are not compared)."""
    P, c, G, h_l, h_u, lo, hi = _problem(seed, n, q, infeasible and q > 0, two_sided, diagonal)
    J0 = gi_qp.inverse_cholesky(P)
    x_ref, code_ref, _ = gi_qp.solve(J0, c, G, h_l, h_u, lo, hi)
    solve = gi_qp.compiled()
    assert solve is not None
    x = np.empty(n)
    code, _ = solve(J0, c, np.ascontiguousarray(G), h_l, h_u, lo, hi, x)
    assert code == code_ref
    if code == 0:
        np.testing.assert_allclose(x, x_ref, rtol=1e-9, atol=1e-10)


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 16), q=st.integers(1, 50),
       infeasible=st.booleans(), two_sided=st.booleans())
def test_gi_meets_kkt_and_agrees_with_daqp_and_piqp(seed, n, q, infeasible, two_sided):
    """Through :class:`DenseQP`: GI's x meets the KKT conditions and is DAQP's and (tight)
    PIQP's; an infeasible QP is ``primal_infeasible`` for all three, with no x handed out."""
    P, c, G, h_l, h_u, lo, hi = _problem(seed, n, q, infeasible, two_sided)
    A0, b0 = np.zeros((0, n)), np.zeros(0)
    out = {}
    for solver in ("gi", "daqp", "piqp"):
        qp = DenseQP(n, 0, q, solver=solver, duals=False)
        if solver == "piqp":
            qp.piqp_settings = TIGHT_PIQP
        out[solver] = qp.solve(P, c, A0, b0, G, h_l, h_u, lo, hi)
    g = out["gi"]
    if infeasible:
        for r in out.values():
            assert not r.solved and r.status == "primal_infeasible" and r.x is None
        return
    assert all(r.solved for r in out.values()), {k: r.status for k, r in out.items()}
    _kkt(P, c, G, h_l, h_u, lo, hi, g.x)
    # DAQP meets its rows within its primal tolerance (1e-6), PIQP within its own
    np.testing.assert_allclose(g.x, out["daqp"].x, atol=1e-5)
    np.testing.assert_allclose(g.x, out["piqp"].x, atol=1e-5)


def test_reference_path_when_the_extension_is_off(monkeypatch):
    """Without the compiled twin DenseQP runs the NumPy reference: the same solution."""
    P, c, G, h_l, h_u, lo, hi = _problem(3, 8, 30)
    A0, b0 = np.zeros((0, 8)), np.zeros(0)
    fast = DenseQP(8, 0, 30, solver="gi").solve(P, c, A0, b0, G, h_l, h_u, lo, hi)
    slow_qp = DenseQP(8, 0, 30, solver="gi")
    monkeypatch.setattr(slow_qp, "_gi_solve", None)
    slow = slow_qp.solve(P, c, A0, b0, G, h_l, h_u, lo, hi)
    assert fast.solved and slow.solved
    np.testing.assert_allclose(fast.x, slow.x, atol=1e-10)


def test_a_known_projection():
    """The projection of (2, 2) on x₀ + x₁ ≤ 1 (as −x₀ − x₁ ≥ −1) and x₀ ≥ 0.8 is (0.8, 0.2);
    with the box x ≤ 0.5 it is infeasible."""
    P, c = 2.0 * np.eye(2), np.array([-4.0, -4.0])
    G = np.array([[-1.0, -1.0], [1.0, 0.0]])
    h_l, h_u = np.array([-1.0, 0.8]), np.full(2, np.inf)
    qp = DenseQP(2, 0, 2, solver="gi")
    res = qp.solve(P, c, np.zeros((0, 2)), np.zeros(0), G, h_l, h_u,
                   np.full(2, -10.0), np.full(2, 10.0))
    assert res.solved
    np.testing.assert_allclose(res.x, [0.8, 0.2], atol=1e-14)
    res = qp.solve(P, c, np.zeros((0, 2)), np.zeros(0), G, h_l, h_u,
                   np.full(2, -10.0), np.full(2, 0.5))
    assert res.status == "primal_infeasible" and res.x is None


def test_iteration_limit_and_bad_problems():
    """A limit below the active set's size says ``max_iter_reached``; a P that is not positive
    definite is ``nonconvex``; equality rows are refused with the backends that take them."""
    P, c, G, h_l, h_u, lo, hi = _problem(5, 6, 20)
    J0 = gi_qp.inverse_cholesky(P)
    x, code, it = gi_qp.solve(J0, -100.0 * np.ones(6), G, h_l, h_u, lo, hi, max_iter=1)
    assert gi_qp.STATUS[code] == "max_iter_reached"
    solve = gi_qp.compiled()
    if solve is not None:
        out = np.empty(6)
        assert solve(J0, -100.0 * np.ones(6), G, h_l, h_u, lo, hi, out, 1)[0] == code
        with pytest.raises(ValueError, match="G must be"):
            solve(J0, c, G[:, :5].copy(), h_l, h_u, lo, hi, out)
        with pytest.raises(TypeError, match="float64"):
            solve(J0, c, G, h_l, h_u, lo, hi, out.astype(np.float32))
    qp = DenseQP(6, 0, 20, solver="gi")
    res = qp.solve(-np.eye(6), c, np.zeros((0, 6)), np.zeros(0), G, h_l, h_u, lo, hi)
    assert res.status == "nonconvex"
    assert qp.solve(P, c, np.zeros((0, 6)), np.zeros(0), G, h_l, h_u, lo, hi).solved
    with pytest.raises(ValueError, match="equality"):
        DenseQP(6, 1, 20, solver="gi")


def test_a_nan_anywhere_is_not_solved():
    """A NaN in c, G or a bound gives the exit code "non_finite" in the reference and the twin
    (a NaN slack is neither met nor violated, so it would otherwise pass for met), and a
    ``DenseQP`` result that is not solved; an infinite bound is no bound, as before."""
    n = 3
    P, J0 = 2.0 * np.eye(n), gi_qp.inverse_cholesky(2.0 * np.eye(n))
    c, G = np.array([-2.0, 1.0, 0.5]), np.array([[1.0, 1.0, 0.0], [0.0, 1.0, -1.0]])
    h_l, h_u = np.array([0.3, -0.2]), np.array([np.inf, 0.4])
    lo, hi = -np.ones(n), np.ones(n)
    base = (J0, c, G, h_l, h_u, lo, hi)
    cases = []
    for k, idx in ((1, 0), (2, (1, 2)), (3, 0), (4, 1), (5, 2)):
        args = [a.copy() for a in base]
        args[k][idx] = np.nan
        cases.append(args)
    solve = gi_qp.compiled()
    for args in cases:
        assert gi_qp.STATUS[gi_qp.solve(*args)[1]] == "non_finite"
        if solve is not None:
            assert gi_qp.STATUS[solve(*args, np.empty(n))[0]] == "non_finite"
        res = DenseQP(n, 0, 2, solver="gi").solve(P, args[1], np.zeros((0, n)), np.zeros(0),
                                                  *args[2:])
        assert not res.solved and res.status == "non_finite" and res.x is None
    x, code, _ = gi_qp.solve(*base)
    assert gi_qp.STATUS[code] == "solved" and np.all(np.isfinite(x))
    if solve is not None:
        out = np.empty(n)
        assert solve(*base, out)[0] == 0 and np.array_equal(out, x)
