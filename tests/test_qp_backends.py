"""The QP backends :class:`~blindgrasp_gym.qp.DenseQP` calls directly (PIQP, DAQP, GI) give the
filter the same torques, the same fallbacks and the same reports.

"The same" is within 1e-5 · u_max. DAQP and GI (active set, warm and cold) end on the exact
optimum of their active set; PIQP (interior point) stops within its tolerances, a duality gap of 1e-8, which on a
filter QP leaves up to ~1e-4 · u_max (and more once the robust configuration's observers and
rate limit carry it to the next steps). The step-by-step comparisons therefore run PIQP with
tight tolerances (:data:`TIGHT_PIQP`); :func:`test_default_piqp_is_within_its_own_tolerance_of_daqp`
checks the default PIQP against DAQP on the QPs of an episode, within what its tolerance
allows.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import blindgrasp_gym  # noqa: F401
from blindgrasp_gym import gi_qp
from blindgrasp_gym.agents import make_agent
from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv
from blindgrasp_gym.qp import BACKENDS, DenseQP
from blindgrasp_gym.wrappers import FilterSettings, GraspSafetyFilter
from blindgrasp_gym.wrappers.safety_filter import GraspConstraintFilter

TIGHT_PIQP = dict(eps_abs=1e-11, eps_rel=1e-12, eps_duality_gap_abs=1e-13,
                  eps_duality_gap_rel=1e-13)
#: what the filter reports besides the torque, compared as they are
REPORT_KEYS = ("fallback", "status", "reason", "relaxed", "rate_limit_released", "intervened",
               "active", "remembered")


@pytest.fixture
def tight_piqp(monkeypatch):
    monkeypatch.setattr(DenseQP, "piqp_settings", TIGHT_PIQP)


def _filtered_episode(hand, config, solver, steps, seed=11, **settings):
    """A filtered episode with the ``random`` agent on a randomised object, driven by the
    filter of ``solver``; a shadow filter of the other backend sees the same observations and
    nominal torques. Yields (driver report, shadow torque, shadow report, u_max)."""
    other = next(b for b in BACKENDS if b != solver)
    env = BlindGraspEnv(hand=hand, randomize=True)
    f = GraspSafetyFilter(env, config=config, solver=solver, **settings)
    shadow = GraspConstraintFilter(env, config=config, solver=other, **settings)
    assert f.filter.qp.solver == solver and shadow.qp.solver == other
    policy = make_agent("random", env)
    obs, info = f.reset(seed=seed)
    policy.reset()
    shadow.reset(initial_torque=info["hold_torque"])
    shadow.observe_info(info)
    for _ in range(steps):
        a = policy.act(obs)
        u2, rep2 = shadow.solve(obs, a)
        obs, _, term, trunc, info = f.step(a)
        shadow.observe_info(info)
        yield info["safety_filter"], u2, rep2, env.u_max
        if term or trunc:
            break


@pytest.mark.parametrize("solver", BACKENDS)
@pytest.mark.parametrize("config", ["robust", "thesis"])
@pytest.mark.parametrize("hand", ["HandModel1", "Allegro"])
def test_backends_give_the_same_torque_and_report_every_step(tight_piqp, hand, config, solver):
    n = 0
    for rep, u2, rep2, u_max in _filtered_episode(hand, config, solver, steps=250):
        np.testing.assert_allclose(rep["u"], u2, rtol=0, atol=1e-5 * u_max, err_msg=f"step {n}")
        for k in REPORT_KEYS:
            assert rep.get(k) == rep2.get(k), (n, k, rep.get(k), rep2.get(k))
        assert rep["status"] == "solved"
        n += 1
    assert n >= 100


def test_default_piqp_is_within_its_own_tolerance_of_daqp():
    """PIQP at its default tolerances against DAQP on the QPs of a filtered episode: DAQP's
    cost is never above PIQP's, and PIQP's excess cost (≥ ‖u_piqp − u_daqp‖², the cost being
    ‖u − u_nom‖² with u_daqp the optimum) is within its duality-gap tolerance."""
    env = BlindGraspEnv(hand="Allegro", randomize=True)
    f = GraspSafetyFilter(env, solver="piqp")
    captured = []
    solve = f.filter.qp.solve

    def capture(*args):
        res = solve(*args)
        captured.append(([None if a is None else np.array(a) for a in args], res))
        return res

    f.filter.qp.solve = capture
    policy = make_agent("random", env)
    obs, _ = f.reset(seed=11)
    policy.reset()
    for _ in range(200):
        obs, _, term, trunc, _ = f.step(policy.act(obs))
        if term or trunc:
            break
    daqp = DenseQP(f.filter.m, 0, f.filter.rows, solver="daqp", duals=False)
    worst = 0.0
    for args, res in captured:
        ref = daqp.solve(*args)
        assert ref.solved == res.solved, (ref.status, res.status)
        if not res.solved:
            assert ref.status == res.status == "primal_infeasible"
            continue
        P, c = args[0], args[1]
        cost, cost_ref = (0.5 * x @ P @ x + c @ x for x in (res.x, ref.x))
        excess = cost - cost_ref
        assert excess >= -1e-10
        assert excess <= 1e-8 + 1e-9 * abs(cost_ref) + 1e-10
        worst = max(worst, float(np.abs(res.x - ref.x).max()))
    assert worst <= 2e-4 * env.u_max


@pytest.mark.parametrize("solver", BACKENDS + ("qpsolvers:piqp", "qpsolvers:daqp"))
def test_an_infeasible_qp_is_not_solved(solver):
    """x ≥ 1 by a row and x ≤ 0 by the box: no solution is handed out; the direct backends
    say why in the same words. The next, feasible problem is solved (DAQP starts it cold)."""
    qp = DenseQP(2, 0, 1, solver=solver, duals=False)
    P, c = 2.0 * np.eye(2), np.zeros(2)
    A0, b0 = np.zeros((0, 2)), np.zeros(0)
    G = np.array([[1.0, 0.0]])
    lo, hi = np.full(2, -1.0), np.zeros(2)
    res = qp.solve(P, c, A0, b0, G, np.array([1.0]), np.array([np.inf]), lo, hi)
    assert not res.solved and res.x is None
    if not solver.startswith("qpsolvers:"):
        assert res.status == "primal_infeasible"
    res = qp.solve(P, np.array([2.0, -1.0]), A0, b0, G, np.array([-0.5]), np.array([np.inf]),
                   lo, hi)
    assert res.solved
    np.testing.assert_allclose(res.x, [-0.5, 0.0], atol=1e-6)


@pytest.mark.parametrize("config", ["thesis", "robust"])
def test_infeasible_filter_qp_falls_back_the_same_way_on_each(tight_piqp, config):
    """No torque squeezes 1e6 N: the thesis configuration falls back to the GFO, the robust one
    relaxes the QP; every backend does the same (GI relaxes with DAQP), with the same torque and report. (The relaxed
    QP's cost is ~4e17 here: PIQP at its default tolerances stops up to 0.9 N·m from its
    optimum. With the robust configuration's workspace row among the relaxed rows it stops
    0.013 N·m from DAQP's, beyond the 1e-5 u_max this compares at, so the row is left out,
    and so is the pyramid turned to the touched force (0.004 N·m on one step): this test is
    about the infeasible path, which neither changes. At that cost a torque's last 0.02 N·m
    moves the objective by 1e-10 of itself, so DAQP's soft rows, the DAQP and GI filters'
    default, and the QP with the slacks as variables, PIQP's form, end 0.02 N·m apart, each
    optimal to double precision: every backend solves the slack form here, and
    test_relaxed_soft_rows_match_the_slack_form compares the two forms on hostile episodes.)"""
    out = {}
    for solver in BACKENDS:
        env = BlindGraspEnv(hand="HandModel1", horizon_s=0.1)
        f = GraspSafetyFilter(env, config=config, solver=solver, slip_margin=1e6,
                              workspace_radius=None, pyramid_align=False)
        f.filter.relaxed_soft = False
        obs, _ = f.reset(seed=0)
        us, reps = [], []
        for _ in range(20):
            obs, _, term, trunc, info = f.step(np.zeros(9, np.float32))
            us.append(info["safety_filter"]["u"])
            reps.append(info["safety_filter"])
            if term or trunc:
                break
        out[solver] = (np.array(us), reps, f.filter.stats)
    u_d, r_d, s_d = out["daqp"]
    assert len(r_d) == 20
    u_max = BlindGraspEnv(hand="HandModel1").u_max
    for solver in BACKENDS:
        u_p, r_p, s_p = out[solver]
        assert len(r_p) == 20
        np.testing.assert_allclose(u_p, u_d, rtol=0, atol=1e-5 * u_max, err_msg=solver)
        for a, b in zip(r_p, r_d):
            for k in ("fallback", "status", "reason", "relaxed"):
                assert a.get(k) == b.get(k), (solver, k, a.get(k), b.get(k))
        for k in ("fallbacks", "relaxed", "interventions"):
            assert s_p[k] == s_d[k], (solver, k)
    if config == "thesis":
        assert all(r["fallback"] and r["reason"] == "QP primal_infeasible" for r in r_d)
    else:
        assert all(r["relaxed"] and not r["fallback"] for r in r_d)


def test_daqp_warm_start_gives_the_cold_solution():
    """Warm-started DAQP (the previous active set) and a cold DAQP model per QP agree on the
    QPs of a filtered episode, infeasible ones included."""
    env = BlindGraspEnv(hand="HandModel1", randomize=True)
    f = GraspSafetyFilter(env, solver="daqp")
    warm = f.filter.qp
    assert warm.solver == "daqp"
    captured = []
    solve = warm.solve

    def capture(*args):
        res = solve(*args)
        captured.append((args, res))
        return res

    warm.solve = capture
    policy = make_agent("random", env)
    obs, _ = f.reset(seed=12)
    policy.reset()
    for _ in range(150):
        obs, _, term, trunc, _ = f.step(policy.act(obs))
        if term or trunc:
            break
    assert warm._daqp_warm or not captured[-1][1].solved
    for args, res in captured:
        cold = DenseQP(warm.n, 0, warm.q, solver="daqp", duals=False).solve(*args)
        assert cold.status == res.status
        if res.solved:
            np.testing.assert_allclose(res.x, cold.x, rtol=0, atol=1e-9 * env.u_max)


def test_daqp_gfo_qp_with_equalities_and_duals():
    """The GFO's QP (equalities, two-sided rows) through DAQP: PIQP's solution and its
    multiplier convention, P x + c + Aᵀ y + Gᵀ z = 0."""
    env = BlindGraspEnv(hand="HandModel1", task="disturbance")
    pol = make_agent("gfo", env)
    obs, _ = env.reset(seed=0)
    pol.reset()
    qp = None
    for _ in range(20):
        u, _ = pol.predict(obs)
        P, c, A, b, G, lo, hi = pol.problem
        if qp is None:
            qp = DenseQP(len(c), A.shape[0], G.shape[0], solver="daqp")
        res = qp.solve(*pol.problem)
        assert res.solved, res.status
        np.testing.assert_allclose(res.x, pol.last.x, atol=1e-6)
        np.testing.assert_allclose(A @ res.x, b, atol=1e-9)
        np.testing.assert_allclose(P @ res.x + c + A.T @ res.y + G.T @ res.z, 0, atol=1e-9)
        obs, *_ = env.step(u)


def test_solver_choice():
    """The direct backends and the qpsolvers path are accepted; an unknown one names them."""
    assert FilterSettings().solver in BACKENDS
    # the thesis configuration keeps PIQP; the product default solves with GI where its
    # compiled twin is built (its NumPy reference is too slow for a 3 ms loop), else DAQP
    assert FilterSettings.for_hand("Allegro", "thesis").solver == FilterSettings().solver == "piqp"
    assert FilterSettings.for_hand("Allegro").solver == ("gi" if gi_qp.compiled() else "daqp")
    env = BlindGraspEnv(hand="HandModel1")
    for solver in BACKENDS + ("qpsolvers:piqp",):
        f = GraspSafetyFilter(env, config="thesis", solver=solver)
        obs, info = f.reset(seed=0)
        u, rep = f.solve(obs, info["hold_torque"])
        assert rep["status"] == "solved" and not rep["fallback"]
    with pytest.raises(ValueError, match="daqp"):
        DenseQP(2, 0, 1, solver="no-such-solver")




@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 16), q=st.integers(1, 40),
       infeasible=st.booleans())
def test_daqp_and_piqp_agree_on_generated_filter_qps(seed, n, q, infeasible):
    """Generated QPs of the filter's shape, min ‖x − x_nom‖² s.t. G x ≥ h, −1 ≤ x ≤ 1: made
    feasible by construction (h = G x₀ − s with x₀ inside the box and s ≥ 0, a third of the
    rows tight at x₀), both backends return the same x (DAQP exact, PIQP at tight tolerances)
    and it is feasible. Made infeasible (a row x₀ ≥ 2 beyond the box), neither hands out a
    solution and both say ``primal_infeasible``."""
    rng = np.random.default_rng(seed)
    G = rng.normal(size=(q, n))
    x0 = rng.uniform(-0.8, 0.8, size=n)
    s = rng.uniform(0.0, 0.5, size=q) * (rng.uniform(size=q) > 1 / 3)
    h = G @ x0 - s
    if infeasible:
        G[0] = 0.0
        G[0, 0] = 1.0
        h[0] = 2.0
    P, c = 2.0 * np.eye(n), -2.0 * rng.normal(scale=2.0, size=n)
    A0, b0 = np.zeros((0, n)), np.zeros(0)
    lo, hi = -np.ones(n), np.ones(n)
    out = {}
    for solver in ("daqp", "piqp"):
        qp = DenseQP(n, 0, q, solver=solver, duals=False)
        if solver == "piqp":
            qp.piqp_settings = TIGHT_PIQP
        out[solver] = qp.solve(P, c, A0, b0, G, h, np.full(q, np.inf), lo, hi)
    d, p = out["daqp"], out["piqp"]
    if infeasible:
        assert not d.solved and not p.solved
        assert d.status == p.status == "primal_infeasible" and d.x is None and p.x is None
        return
    assert d.solved and p.solved, (d.status, p.status)
    # DAQP takes a row as met within its primal tolerance (primal_tol, 1e-6 by default): a
    # generated example (seed=50, n=5, q=27) ends 3.9e-7 inside it
    assert np.all(G @ d.x >= h - 1e-6) and np.all(np.abs(d.x) <= 1 + 1e-9)
    np.testing.assert_allclose(d.x, p.x, atol=1e-6)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 16), q=st.integers(1, 40))
def test_soft_rows_give_the_optimum_of_the_qp_with_the_slacks_as_variables(seed, n, q):
    """``DenseQP(soft=w)`` (DAQP's soft constraints, n variables) against the same QP written
    out with the q slacks as variables, min ½ xᵀPx + cᵀx + Σ w_j s_j² s.t. G x + s ≥ h, s ≥ 0,
    −1 ≤ x ≤ 1 (n + q variables, DAQP): the same x, on generated rows of which about half
    cannot hold inside the box (h beyond what any x in it reaches), the relaxed filter QP's
    case."""
    rng = np.random.default_rng(seed)
    G = rng.normal(size=(q, n))
    h = G @ rng.uniform(-0.8, 0.8, size=n) + rng.uniform(-0.5, 0.5, size=q)
    far = rng.uniform(size=q) < 0.5
    h[far] = np.abs(G[far]).sum(axis=1) + rng.uniform(0.1, 2.0, size=int(far.sum()))
    w = rng.uniform(0.5, 50.0, size=q)
    P, c = 2.0 * np.eye(n), -2.0 * rng.normal(scale=2.0, size=n)
    lo, hi = -np.ones(n), np.ones(n)
    soft = DenseQP(n, 0, q, solver="daqp", duals=False, soft=w).solve(
        P, c, np.zeros((0, n)), np.zeros(0), G, h, np.full(q, np.inf), lo, hi)
    N = n + q
    Pw = np.zeros((N, N))
    Pw[:n, :n] = P
    Pw[n:, n:] = np.diag(2.0 * w)
    Gw = np.hstack([G, np.eye(q)])
    wide = DenseQP(N, 0, q, solver="daqp", duals=False).solve(
        Pw, np.concatenate([c, np.zeros(q)]), np.zeros((0, N)), np.zeros(0), Gw, h,
        np.full(q, np.inf), np.concatenate([lo, np.zeros(q)]),
        np.concatenate([hi, np.full(q, np.inf)]))
    assert soft.solved and wide.solved, (soft.status, wide.status)
    assert soft.x.shape == (n,)
    np.testing.assert_allclose(soft.x, wide.x[:n], atol=1e-8)
    assert np.all(np.abs(soft.x) <= 1 + 1e-9)


def test_soft_rows_are_validated():
    with pytest.raises(ValueError, match="soft rows need solver='daqp'"):
        DenseQP(2, 0, 3, solver="piqp", soft=np.ones(3))
    with pytest.raises(ValueError, match="soft: expected 3 finite weights > 0"):
        DenseQP(2, 0, 3, solver="daqp", soft=np.ones(2))
    with pytest.raises(ValueError, match="soft: expected 3 finite weights > 0"):
        DenseQP(2, 0, 3, solver="daqp", soft=np.array([1.0, 0.0, 1.0]))


@pytest.mark.parametrize("hand", ["Allegro10x", "Allegro"])
def test_relaxed_soft_rows_match_the_slack_form(hand, relaxed_qps):
    """The default filter's relaxed QP (``relax``) as DAQP's soft rows in m variables
    (``relaxed_soft``, the default) and as the QP with the slacks as variables: the relaxed QPs
    of hostile episodes (±u_max random torques, randomised objects), each solved by a fresh
    solver of either form, give the same torque within 1e-9 u_max; and a setter write makes
    the filter's solver in the form asked for."""
    env = BlindGraspEnv(hand=hand, randomize=True)
    f = GraspSafetyFilter(env)
    flt = f.filter
    assert flt.relaxed_soft and flt._relaxed_soft and flt._relaxed_qp.n == flt.m
    caps = relaxed_qps(f, (1, 2, 3))
    assert len(caps) >= 5, len(caps)
    out = {}
    for soft in (True, False):
        flt.relaxed_soft = soft
        assert flt._relaxed_soft is soft
        assert flt._relaxed_qp.n == (flt.m if soft else flt.m + flt.rows)
        xs = []
        for A, b, u_nom, xl, xu in caps:
            flt._relaxed_qp = flt._new_relaxed_qp()
            res = flt._solve_relaxed(A, b, u_nom, xl, xu)
            assert res.solved and res.x.shape == (flt.m,)
            xs.append(res.x)
        out[soft] = np.array(xs)
    np.testing.assert_allclose(out[True], out[False], rtol=0, atol=1e-9 * env.u_max)
