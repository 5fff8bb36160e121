"""The robust configuration's ingredients in compiled code (``robust_terms`` in
``blindgrasp_gym/_cbf_rows.c``, :class:`~blindgrasp_gym.wrappers.cbf_rows.CompiledRobustTerms`)
against their NumPy reference methods: the same torques, bit for bit, over closed-loop episodes,
and the same observer state and report."""

import numpy as np
import pytest

import blindgrasp_gym  # noqa: F401
from blindgrasp_gym.agents import make_agent
from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv
from blindgrasp_gym.wrappers import GraspSafetyFilter
from blindgrasp_gym.wrappers.cbf_rows import CompiledRobustTerms
from blindgrasp_gym.wrappers.safety_filter import GraspConstraintFilter, cubic, linear


def _closed_loop(f, agent, seed, steps):
    """(the filtered torques, each step's report in a comparable form) of ``agent`` through
    the filter ``f`` for up to ``steps`` steps from ``seed``."""
    policy = make_agent(agent, f.env)
    obs, _ = f.reset(seed=seed)
    policy.reset()
    us, reps = [], []
    for _ in range(steps):
        obs, _, term, trunc, info = f.step(policy.act(obs))
        rep = info["safety_filter"]
        us.append(rep["u"])
        reps.append((rep["fallback"], rep["status"], rep.get("skipped"), rep.get("relaxed"),
                     rep.get("rate_limit_released"), rep.get("backup"), rep["active"],
                     repr(sorted(rep["barriers"].items()))))
        if term or trunc:
            break
    return np.array(us), reps


def _episode(hand, agent, seed, steps, reference, **settings):
    env = BlindGraspEnv(hand=hand, randomize=True)
    f = GraspSafetyFilter(env, **settings)
    if reference:
        f.filter._robust = None               # the NumPy reference methods
    us, reps = _closed_loop(f, agent, seed, steps)
    flt = f.filter
    state = [flt.error_envelope, flt.joint_bias, flt._xi_rate, np.array([flt.object.mass]),
             flt.rolling_bias]
    return us, reps, state, dict(flt.stats, time_s=0)


@pytest.mark.compiled
@pytest.mark.parametrize("hand", ["HandModel1", "Allegro10x", "Allegro"])
@pytest.mark.parametrize("agent", ["random", "push-away"])
def test_compiled_robust_terms_give_the_reference_torques_bit_for_bit(hand, agent):
    assert GraspConstraintFilter(BlindGraspEnv(hand=hand))._robust is not None
    for seed in (3, 21):
        u, rep, state, stats = _episode(hand, agent, seed, 400, reference=False)
        u2, rep2, state2, stats2 = _episode(hand, agent, seed, 400, reference=True)
        np.testing.assert_array_equal(u, u2)
        assert rep == rep2
        for a, b in zip(state, state2):
            np.testing.assert_array_equal(a, b)
        assert stats == stats2


@pytest.mark.compiled
@pytest.mark.parametrize("settings", [
    dict(alpha2=linear(10.0)), dict(alpha1=linear(3.3), alpha2=cubic(1.0)),
    dict(backup=None, margin_gain=0.0), dict(measured_rates=False, joint_observer=0.5),
    dict(config="thesis", margin_gain=1.0, backup="robust-pid"),
    dict(rolling_observer=0.3), dict(rolling_observer=0.3, rolling_observer_h=1.0),
    dict(rolling_observer=0.3, rolling_observer_rest=0.5), dict(workspace_radius=0.003),
    dict(pyramid_align=True), dict(pyramid_align=True, l_s=6, workspace_radius=None),
])
def test_compiled_robust_terms_match_with_other_settings(settings):
    u, rep, state, _ = _episode("Allegro", "push-away", 5, 300, reference=False, **settings)
    u2, rep2, state2, _ = _episode("Allegro", "push-away", 5, 300, reference=True, **settings)
    np.testing.assert_array_equal(u, u2)
    assert rep == rep2
    for a, b in zip(state, state2):
        np.testing.assert_array_equal(a, b)


def test_the_compiled_robust_terms_cover_only_their_settings():
    env = BlindGraspEnv(hand="HandModel1")
    s = GraspConstraintFilter(env).settings
    assert CompiledRobustTerms.applies(s)
    s.location_observer = 0.2                 # the ḧ observer: the reference
    assert not CompiledRobustTerms.applies(s)
    s.location_observer = 0.0
    s.alpha1 = cubic(1.0)                      # a cubic α₁: the reference
    assert not CompiledRobustTerms.applies(s)
    s.alpha1 = lambda h: 2.0 * h               # a custom α: the reference
    assert not CompiledRobustTerms.applies(s)


@pytest.mark.compiled
def test_compiled_touch_memory_matches_the_reference_through_a_loss_of_touch():
    env = BlindGraspEnv(hand="HandModel1")
    runs = []
    for reference in (False, True):
        f = GraspSafetyFilter(env)
        obs, _ = f.reset(seed=0)
        flt = f.filter
        if reference:
            flt._robust = None
        out = [flt.solve(obs, np.zeros(9))[0]]
        o = np.array(obs, dtype=float)
        o[flt._itouchrow[0]] = 0.0              # finger 0 loses touch
        for _ in range(int(round(flt.settings.touch_hold_s / env.control_dt)) + 3):
            u, rep = flt.solve(o, np.full(9, 0.05))
            out.append(u)
            out.append(np.array(rep.get("remembered") == ["f0"], dtype=float))
        out.append(flt._lost_s.copy())
        out.append(flt.error_envelope.copy())
        runs.append(out)
    for a, b in zip(*runs):
        np.testing.assert_array_equal(a, b)


def _qp_half_episode(hand, agent, seed, steps, fused):
    """A closed loop with the default filter (randomised objects but for the robust PID, which
    holds the reset's object at rest, where u_nom meets every row); ``fused`` False
    (``fuse_qp``): the QP half as separate calls (DenseQP's compiled GI, the box, skip test,
    clip and post kernels)."""
    env = BlindGraspEnv(hand=hand, randomize=agent != "robust-pid")
    f = GraspSafetyFilter(env)
    kinds = []
    rob = f.filter._robust
    real = rob.qp_pass

    def spy(*args, **kwargs):
        out = real(*args, **kwargs)
        kinds.append(out[0])
        return out
    rob.qp_pass = spy
    f.filter.fuse_qp = fused
    us, reps = _closed_loop(f, agent, seed, steps)
    flt = f.filter
    state = [flt.error_envelope, flt.joint_bias, flt._pred_rows, flt._qdd_pred]
    return us, reps, state, kinds


@pytest.mark.compiled
def test_the_fused_qp_half_takes_the_separate_calls_steps():
    seen = set()
    for hand, agent, seed in (("HandModel1", "robust-pid", 0), ("Allegro", "random", 3),
                              ("Allegro", "push-away", 21), ("Allegro10x", "random", 5)):
        u, rep, state, kinds = _qp_half_episode(hand, agent, seed, 300, True)
        u2, rep2, state2, kinds2 = _qp_half_episode(hand, agent, seed, 300, False)
        assert len(kinds) == len(u) and not kinds2     # every step fused, or none
        np.testing.assert_array_equal(u, u2)
        assert rep == rep2
        for a, b in zip(state, state2):
            np.testing.assert_array_equal(a, b)
        seen |= set(kinds)
    # skipped, solved, solved over the full box, infeasible over both (then relaxed)
    assert {0, 1, 2, 3} <= seen


@pytest.mark.compiled
def test_the_fused_qp_half_names_a_mis_sized_array():
    flt = GraspConstraintFilter(BlindGraspEnv(hand="HandModel1"))
    rob, m, rows = flt._robust, flt.m, flt.rows
    A, b = np.zeros((rows, m)), np.full(rows, -1.0)
    args = dict(J0=np.eye(m) / np.sqrt(2.0), u_nom=np.zeros(m), xl=flt._qp_xl, xu=flt._qp_xu,
                centre=None, half=0.0, A=A, b=b, h_u=flt._qp_hu, u_max=flt.u_max, eps=0.0,
                b_model=np.zeros(flt.n_slip), slip=True, joint=True)
    kind, code, u, Au, slack, active = rob.qp_pass(**args)
    assert (kind, code, active) == (0, 0, [])          # u_nom = 0 meets A u = 0 >= -1
    np.testing.assert_array_equal(u, np.zeros(m))
    with pytest.raises(ValueError, match="qp_pass: A has"):     # the rows come from b
        rob.qp_pass(**dict(args, b=np.zeros(rows - 1)))
    with pytest.raises(ValueError, match="x_l has"):
        rob.qp_pass(**dict(args, xl=np.zeros(m + 1)))


def _qp_half_by_separate_calls(flt, J0, u_nom, centre, half, A, b, eps, b_model):
    """What ``qp_pass`` replaces, call by call: the box kernel, the skip test (``all_ge`` and
    A.dot), DenseQP's GI over the tightened then the full box, the clip kernel, ``post``."""
    rob, xl0, xu0 = flt._robust, flt._qp_xl, flt._qp_xu
    xl, xu = (xl0, xu0) if centre is None else rob.box(xl0, xu0, centre, half)
    Au = A.dot(u_nom) if rob.all_ge(u_nom, xl) and rob.all_ge(xu, u_nom) else None
    if Au is not None and rob.all_ge(Au, b):
        kind, code, u = 0, 0, u_nom.copy()
    else:
        c = -2.0 * u_nom
        res, kind = flt.qp.solve(flt._qp_P, c, flt._qp_A, flt._qp_b, A, b, flt._qp_hu, xl, xu), 1
        if not res.solved and centre is not None:
            res, kind = flt.qp.solve(flt._qp_P, c, flt._qp_A, flt._qp_b, A, b, flt._qp_hu, xl0,
                                     xu0), 2
        if not res.solved:
            return 3 if centre is not None else 4, res.status, None, None, None, None
        code, u = 0, rob.clip(res.x, -flt.u_max, flt.u_max)
        Au = A.dot(u)
    slack, names, pred, qdd = rob.post(Au, b, eps, b_model, True, True)
    return kind, code, u, Au, slack, names, pred.copy(), qdd.copy()


@pytest.mark.compiled
def test_the_fused_qp_half_matches_the_separate_calls_on_made_up_qps():
    from blindgrasp_gym import gi_qp

    flt = GraspConstraintFilter(BlindGraspEnv(hand="HandModel1"))
    rob, m, rows, ns, u_max = flt._robust, flt.m, flt.rows, flt.n_slip, flt.u_max
    J0 = gi_qp.inverse_cholesky(flt._qp_P)
    rng = np.random.default_rng(7)
    kinds = set()
    for case in range(400):
        A = rng.normal(size=(rows, m))
        u_nom = rng.uniform(-0.5, 0.5, m) * u_max
        b = A.dot(u_nom) - rng.uniform(0.0, 1.0, rows)        # u_nom meets every row ...
        if case % 4 == 1:
            b[rng.integers(rows)] += 2.0                      # ... or one row not
        elif case % 4 == 2:
            b += rng.uniform(0.0, 5.0, rows)                  # ... or many (some infeasible)
        centre = None if case % 5 == 0 else u_nom + rng.normal(scale=0.1 * u_max, size=m)
        if case % 7 == 3 and centre is not None:
            u_nom[rng.integers(m)] = centre[0] + 10 * u_max   # outside the box, above
        half = 0.05 * u_max
        b_model = rng.normal(size=ns)
        rob.q0[:] = rng.normal(size=m)                     # the joint rows' drift (kept array)
        got = rob.qp_pass(J0, u_nom, flt._qp_xl, flt._qp_xu, centre, half, A, b, flt._qp_hu,
                          u_max, 0.03, b_model, True, True)
        kinds.add(got[0])
        pred, qdd = rob.pred.copy(), rob.qdd.copy()      # (the kept arrays: post rewrites them)
        want = _qp_half_by_separate_calls(flt, J0, u_nom, centre, half, A, b, 0.03, b_model)
        assert got[0] == want[0]
        if got[0] >= 3:
            assert gi_qp.STATUS[got[1]] == want[1]
            continue
        for a, w in zip(got[2:5], want[2:5]):
            np.testing.assert_array_equal(a, w)
        assert got[5] == want[5]
        np.testing.assert_array_equal(pred, want[6])
        np.testing.assert_array_equal(qdd, want[7])
    assert kinds == {0, 1, 2, 3, 4}
