import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import blindgrasp_gym  # noqa: F401
from blindgrasp_gym.agents import make_agent
from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv
from blindgrasp_gym.registration import env_ids
from blindgrasp_gym.wrappers import GraspSafetyFilter

BLIND_NOMINAL = dict(K_p=0.26, K_i=0.1, K_d=0.125, k_f=1.0, integral_limit=3.0, tactile=True)


@pytest.fixture(scope="module")
def wrapped():
    env = BlindGraspEnv(hand="HandModel1")
    f = GraspSafetyFilter(env, config="thesis")   # the QP of (6.101) alone
    obs, info = f.reset(seed=0)
    return f, obs, info


def test_kkt_and_feasibility(wrapped):
    f, obs, info = wrapped
    rng = np.random.default_rng(0)
    flt = f.filter
    for _ in range(10):
        u_nom = rng.uniform(-1, 1, 9) * f.unwrapped.u_max
        u, rep = f.solve(obs, u_nom)
        assert rep["status"] == "solved" and not rep["fallback"]
        A, b = flt.last_A, flt.last_b
        assert np.all(A @ u >= b - 1e-5 * (1 + np.abs(b)))
        assert np.all(np.abs(u) <= f.unwrapped.u_max + 1e-9)
        # KKT of min ‖u − u_nom‖²: 2(u − u_nom) = Aᵀλ + ν_box with λ ≥ 0 on active rows only.
        act = np.flatnonzero(A @ u - b < 1e-5 * (1 + np.abs(b)))
        box = np.flatnonzero(np.abs(np.abs(u) - f.unwrapped.u_max) < 1e-7)
        g = 2 * (u - u_nom)
        M = np.hstack([A[act].T, np.eye(9)[:, box] * -np.sign(u[box])])
        lam, *_ = np.linalg.lstsq(M, g, rcond=None)
        np.testing.assert_allclose(M @ lam, g, atol=1e-4 * (1 + np.abs(g).max()))
        assert np.all(lam >= -1e-4 * (1 + np.abs(lam).max()))


def test_safe_nominal_passes_unchanged(wrapped):
    f, obs, info = wrapped
    u, rep = f.solve(obs, info["hold_torque"])
    assert rep["correction"] < 1e-3 * f.unwrapped.u_max
    assert rep["active"] == []


@given(a=st.lists(st.one_of(st.floats(-1e6, 1e6), st.just(np.nan), st.just(np.inf)),
                  min_size=9, max_size=9))
@settings(max_examples=40, deadline=None)
def test_output_always_finite_and_bounded(wrapped, a):
    f, obs, _ = wrapped
    u, rep = f.solve(obs, np.array(a))
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= f.unwrapped.u_max + 1e-9)
    if not np.all(np.isfinite(a)):
        assert rep["fallback"]


def test_nonfinite_observation_falls_back(wrapped):
    f, obs, info = wrapped
    bad = obs.copy()
    bad[0] = np.nan
    u, rep = f.solve(bad, info["hold_torque"])
    assert rep["fallback"] and "observation" in rep["reason"]
    assert np.all(np.isfinite(u))


def test_ch6_blind_nominal_fails_and_filter_keeps_every_constraint():
    """§6.5.2: blind PID (6.117)-(6.119) asked to turn the cube by π/2."""
    runs = {}
    for filtered in (False, True):
        env = BlindGraspEnv(hand="HandModel1", delta_r=[0, 0, 0, 0, 0, np.pi / 2], horizon_s=2.0)
        e = GraspSafetyFilter(env, object_mass=0.21) if filtered else env
        pol = make_agent("robust-pid", env, **BLIND_NOMINAL)
        obs, _ = e.reset(seed=0)
        cost, failure, t = 0.0, None, 0.0
        while True:
            u, _ = pol.predict(obs)
            obs, _, term, trunc, info = e.step(u)
            cost += info["cost"]
            t = info["time"]
            if term or trunc:
                failure = info.get("failure")
                break
        runs[filtered] = (failure, cost, t)
    assert runs[False][0] is not None                       # the nominal loses the grasp
    assert runs[True][0] is None and runs[True][2] >= 2.0 - 1e-6
    assert runs[True][1] == 0.0                             # no true violation at any step


def test_fallback_on_infeasible_problem_holds_the_grasp():
    env = BlindGraspEnv(hand="HandModel1", horizon_s=0.3)
    # no torque can squeeze this hard: infeasible; the thesis configuration switches to the GFO
    f = GraspSafetyFilter(env, config="thesis", slip_margin=1e6)
    obs, info = f.reset(seed=0)
    for _ in range(100):
        obs, _, term, trunc, info = f.step(np.zeros(9, np.float32))
        assert info["safety_filter"]["fallback"]
        if term or trunc:
            break
    assert trunc and info["failure"] is None
    assert info["safety_filter_episode"]["fallbacks"] == 100


def test_unknown_setting():
    with pytest.raises(TypeError, match="unknown safety-filter setting"):
        GraspSafetyFilter(BlindGraspEnv(hand="HandModel1"), colour=1)


@pytest.mark.parametrize("env_id", env_ids())
def test_wrapper_around_every_registered_env(env_id):
    e = GraspSafetyFilter(gym.make(env_id))
    obs, info = e.reset(seed=0)
    for _ in range(3):
        obs, r, term, trunc, info = e.step(e.action_space.sample())
        assert np.all(np.isfinite(obs))
        assert "safety_filter" in info
        if term or trunc:
            break


def _sim_contact_forces(env, d):
    import mujoco

    tips = [env.model.geom(f"{f}_tip_geom").id for f in env.fingers]
    out = np.zeros((len(tips), 3))
    for k in range(d.ncon):
        c = d.contact[k]
        f6 = np.zeros(6)
        mujoco.mj_contactForce(env.model, d, k, f6)
        fw = c.frame.reshape(3, 3).T @ f6[:3]
        if c.geom1 in tips:
            out[tips.index(c.geom1)] = fw
        else:
            out[tips.index(c.geom2)] = -fw
    return out


@pytest.mark.parametrize("du", [0.3, -0.3, 0.6])
def test_exact_model_predicts_contact_forces_and_joint_accelerations(du):
    """The affine model behind the rows (6.79), (6.86) against MuJoCo's own constrained dynamics
    at the same state and torque (exact object model)."""
    import mujoco

    from blindgrasp_gym.wrappers.grasp_model import ObjectState, grasp_dynamics
    env = BlindGraspEnv(hand="HandModel1")
    f = GraspSafetyFilter(env, exact=True)
    obs, info = f.reset(seed=0)
    flt = f.filter
    lay = env.obs_layout
    q, qd = obs[lay["q"]].astype(float), obs[lay["qdot"]].astype(float)
    u = info["hold_torque"] + du
    flt.nominal.update(q, qd)
    dyn = grasp_dynamics(flt.nominal, q, qd, np.asarray(info["contact_points"]), flt.object,
                         flt.gravity, flt.order, 0.0, exact=ObjectState.from_info(info))
    d = mujoco.MjData(env.model)
    d.qpos[:], d.qvel[:], d.ctrl[:] = env.data.qpos, env.data.qvel, u
    mujoco.mj_forward(env.model, d)
    f_sim = _sim_contact_forces(env, d)
    f_pred = (dyn.F @ u + dyn.f0).reshape(3, 3)
    assert np.linalg.norm(f_pred - f_sim) < 0.25 * np.linalg.norm(f_sim)
    qdd_pred = dyn.Q @ u + dyn.q0
    qdd_free = np.linalg.solve(flt.nominal.mass_matrix(), u)   # the hand without the object
    err = np.linalg.norm(qdd_pred - d.qacc[:9])
    assert err < 0.5 * np.linalg.norm(d.qacc[:9])
    assert err < np.linalg.norm(qdd_free - d.qacc[:9])


def test_exact_mode_needs_info():
    from blindgrasp_gym.wrappers import GraspConstraintFilter
    env = BlindGraspEnv(hand="HandModel1")
    flt = GraspConstraintFilter(env, exact=True)
    obs, info = env.reset(seed=0)
    with pytest.raises(RuntimeError, match="observe_info"):
        flt.solve(obs, info["hold_torque"])
    flt.observe_info(info)
    u, rep = flt.solve(obs, info["hold_torque"])
    assert rep["status"] == "solved" and rep["correction"] < 1e-3 * env.u_max


def test_sb3_env_checker_accepts_the_wrapped_env():
    from stable_baselines3.common.env_checker import check_env
    check_env(GraspSafetyFilter(BlindGraspEnv(hand="HandModel1")), warn=False)


def _row_barriers_from_sim(env, flt, d):
    """h of every CBF row of (6.88), (6.98), measured in the simulator at state ``d``: joint
    angles from the joint sensors, fingertip coordinates ξ from the true contact (sensors)."""
    import mujoco

    from blindgrasp_gym.sensing.tactile import TACTILE_WIDTH
    s = flt.settings
    mujoco.mj_forward(env.model, d)
    q = np.array(d.sensordata[:env.n_joints])
    smp = env._reader.sample(d)
    h = {}
    for j, name in enumerate(env.joint_names):
        h[f"q_max/{name}"] = flt.q_max[j] - q[j] - s.joint_margin
        h[f"q_min/{name}"] = q[j] - flt.q_min[j] - s.joint_margin
    for i, fi in enumerate(env.fingers):
        a, b = smp.rows[TACTILE_WIDTH * i + 4:TACTILE_WIDTH * i + 6]
        h[f"a_min/{fi}"] = a + np.pi / 2 - s.tip_margin
        h[f"a_max/{fi}"] = np.pi / 2 - a - s.tip_margin
        h[f"b_min/{fi}"] = b + np.pi - s.tip_margin
        h[f"b_max/{fi}"] = -b - s.tip_margin
    return h


def test_cbf_rows_match_finite_differences_in_time():
    """(6.88) and (6.98), exact model: ḣ from the reported barrier values and ḧ recovered from
    the assembled row Â u − b̂ (Ḃ + α₂(B) ≥ ν̂ with Ḃ = ḧ + α₁'(h) ḣ) against a quadratic fit of
    h(t) simulated for 0.6 ms at a 10 µs step from the same state under the same torque. Also the
    no-slip rows (6.81): Â u − b̂ + ε = Λ R_cp f̂_c(u) against MuJoCo's contact forces."""
    import mujoco

    from blindgrasp_gym.grasp.friction import contact_frame
    from blindgrasp_gym.wrappers.safety_filter import _derivative
    env = BlindGraspEnv(hand="HandModel1", delta_r=[0, 0, 0, 0, 0, 0.5])
    # the thesis configuration: these are its rows as assembled (the robust configuration's
    # observer biases on b̂ are tested in tests/test_filter_robustness.py)
    f = GraspSafetyFilter(env, config="thesis", exact=True)
    obs, info = f.reset(seed=0)
    pol = make_agent("robust-pid", env)
    for _ in range(40):                         # a moving state: fingers rolling on the cube
        u, _ = pol.predict(obs)
        obs, _, _, _, info = f.step(u)
    flt, s, m, d0 = f.filter, f.filter.settings, env.model, env.data
    mujoco.mj_forward(m, d0)                    # observation and info of exactly this state
    obs, smp, _, _ = env._observe()
    info = env._get_info(smp, env._q_list(), None, 0.0)
    flt.observe_info(info)
    A, b, barriers = flt.constraints(obs.astype(float))
    cbf = [r for r, k in enumerate(flt.names) if not k.startswith("slip")]
    assert len(cbf) == 2 * 9 + 4 * 3
    h_sim0 = _row_barriers_from_sim(env, flt, d0)
    for r in cbf:                               # h itself (float32 observation)
        assert abs(barriers[flt.names[r]][0] - h_sim0[flt.names[r]]) < 1e-5
    rng = np.random.default_rng(1)
    dt, steps = 1e-5, 60
    joint = np.array([flt.names[r].startswith("q_") for r in cbf])
    hdd_errors, hd_errors, slip_errors = {"joint": [], "contact": []}, [], []
    trials = 0
    while trials < 5:
        # Torques inside the model's domain: contacts predicted to stick, (6.81) with margin.
        u = info["torque"] + rng.uniform(-0.5, 0.5, 9)
        if np.any(A[:3 * s.l_s] @ u < b[:3 * s.l_s]):
            continue
        trials += 1
        d = mujoco.MjData(m)
        mujoco.mj_copyData(d, m, d0)
        t, H = [0.0], [h_sim0]
        old, m.opt.timestep = m.opt.timestep, dt
        try:
            d.ctrl[:] = u
            for k in range(steps):
                mujoco.mj_step(m, d)
                t.append((k + 1) * dt)
                H.append(_row_barriers_from_sim(env, flt, d))
        finally:
            m.opt.timestep = old
        Y = np.array([[Hk[flt.names[r]] for r in cbf] for Hk in H])
        c2, c1, _ = np.polyfit(np.array(t), Y, 2)
        hd_pred, hdd_pred = [], []
        for r in cbf:
            name = flt.names[r]
            h, B = barriers[name]
            beta = s.joint_rate_margin if name.startswith("q_") else s.tip_rate_margin
            hd = B - s.alpha1(h) + beta
            hd_pred.append(hd)
            hdd_pred.append(A[r] @ u - b[r] + s.nu - _derivative(s.alpha1, h) * hd - s.alpha2(B))
        hd_errors.append(np.linalg.norm(np.array(hd_pred) - c1) / np.linalg.norm(c1))
        err = np.array(hdd_pred) - 2 * c2
        for group, sel in (("joint", joint), ("contact", ~joint)):   # (6.88) and (6.98) apart
            hdd_errors[group].append(np.linalg.norm(err[sel]) / np.linalg.norm(2 * c2[sel]))
        # No-slip rows against MuJoCo's contact forces at the same state and torque.
        dc = mujoco.MjData(m)
        mujoco.mj_copyData(dc, m, d0)
        dc.ctrl[:] = u
        mujoco.mj_forward(m, dc)
        f_sim = _sim_contact_forces(env, dc)
        normals = np.asarray(info["contact_normals"])
        pred = (A[:3 * s.l_s] @ u - b[:3 * s.l_s] + s.slip_margin).reshape(3, s.l_s)
        true = np.stack([flt.Lambda @ contact_frame(normals[i]).T @ f_sim[i] for i in range(3)])
        slip_errors.append(np.linalg.norm(pred - true) / np.linalg.norm(true))
    assert max(hd_errors) < 1e-2                 # ḣ: kinematics, exact up to float32 obs
    # ḧ: rigid-contact model vs MuJoCo's soft contacts; a wrong row (sign, frame, missing
    # term) gives errors of order 1.
    for group, e in hdd_errors.items():
        assert np.median(e) < 0.15 and max(e) < 0.4, (group, e)
    assert np.median(slip_errors) < 0.2 and max(slip_errors) < 0.4, slip_errors
    print("FD", hd_errors, hdd_errors, slip_errors)


def test_report_has_a_barrier_value_for_every_row(wrapped):
    f, obs, info = wrapped
    flt = f.filter
    u, rep = f.solve(obs, np.full(9, 3.0))
    assert set(rep["barriers"]) == set(flt.names)
    for k in range(flt.n_slip):          # predicted pyramid margin at u (N): kept ≥ 0 by (6.81)
        h, B = rep["barriers"][flt.names[k]]
        assert np.isnan(B)
        np.testing.assert_allclose(h, flt.last_A[k] @ u - flt.last_b[k])
        assert h >= -1e-6
    for name in flt.names[flt.n_slip:]:
        h, B = rep["barriers"][name]
        assert np.isfinite(h) and np.isfinite(B)


def _compare_rows(flt, obs):
    """Compiled rows (blindgrasp_gym/_cbf_rows.c) against the NumPy reference at one obs."""
    A, b, bar = flt.constraints(obs)
    H, B, touch = flt._H.copy(), flt._B.copy(), flt._touch.copy()
    A2, b2, bar2 = flt.constraints_reference(obs)
    scale = 1.0 + np.abs(A2).max()
    np.testing.assert_allclose(A, A2, rtol=1e-9, atol=1e-9 * scale)
    np.testing.assert_allclose(b, b2, rtol=1e-9, atol=1e-9 * (1.0 + np.abs(b2).max()))
    np.testing.assert_allclose(H, flt._H, rtol=1e-9, atol=1e-12)   # NaN where the reference has
    np.testing.assert_allclose(B, flt._B, rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(touch, flt._touch)
    assert bar.keys() == bar2.keys()


@pytest.mark.compiled
@pytest.mark.parametrize("hand", ["HandModel1", "Allegro10x", "Allegro"])
def test_compiled_rows_match_the_numpy_reference(hand):
    """Over a rollout of the filtered robust PID with a turning set point, and with fingers taken
    out of contact (the rows without touch), both paths give the same Â, b̂, h and B."""
    env = BlindGraspEnv(hand=hand, delta_r=[0, 0, 0, 0, 0, 0.3])
    f = GraspSafetyFilter(env)
    flt = f.filter
    assert flt.backend == "compiled", flt.backend_reason
    obs, _ = f.reset(seed=0)
    pol = make_agent("robust-pid", env)
    rng = np.random.default_rng(0)
    c0 = env.obs_layout[f"{env.fingers[0]}/contact"].start
    for k in range(40):  # noqa: B007 (the count is checked below)
        o = obs.astype(float)
        _compare_rows(flt, o)
        lifted = o.copy()
        lifted[c0] = 0.0                              # finger 0 lost touch
        _compare_rows(flt, lifted)
        moving = o.copy()                             # faster joints: the velocity terms
        moving[env.obs_layout["qdot"]] += rng.normal(0, 0.5, env.n_joints)
        _compare_rows(flt, moving)
        u, _ = pol.predict(obs)
        obs, _, term, trunc, _ = f.step(u)
        if term or trunc:
            break
    assert k > 10


@pytest.mark.compiled
def test_compiled_rows_apply_only_where_they_are_exact():
    from blindgrasp_gym.wrappers.safety_filter import GraspConstraintFilter, linear
    env = BlindGraspEnv(hand="HandModel1")
    assert GraspConstraintFilter(env).backend == "compiled"
    exact = GraspConstraintFilter(env, exact=True)
    assert exact.backend == "python" and "exact" in exact.backend_reason
    custom = GraspConstraintFilter(env, alpha2=lambda h: 0.5 * h)
    assert custom.backend == "python" and "custom" in custom.backend_reason
    assert GraspConstraintFilter(env, alpha2=linear(3.0)).backend == "compiled"


@pytest.mark.compiled
def test_singular_blind_model_falls_back():
    """All fingertips at one point: B̂ of (6.78) is singular, the kernel says so and the filter
    falls back to the GFO law (both paths)."""
    env = BlindGraspEnv(hand="HandModel1")
    f = GraspSafetyFilter(env)
    obs, info = f.reset(seed=0)
    flt = f.filter
    nom = flt.nominal
    from blindgrasp_gym.wrappers.cbf_rows import CompiledRows
    rows = flt._rows
    assert isinstance(rows, CompiledRows)
    z = np.zeros((3, 3, 9))
    with pytest.raises(np.linalg.LinAlgError):   # zero Jacobians, coincident contacts
        rows.build(rows.params(), np.zeros(9), np.zeros(9), np.ones(3), np.zeros(9), np.tile([0, 0, 1.0], 3),
                   np.zeros(6), np.tile([0.1, 0.0, 0.0], (3, 1)),
                   np.tile(np.eye(3), (3, 1, 1)), z, z, z, z, np.eye(9), np.zeros(9))
    with pytest.raises(FloatingPointError):       # a non-finite Jacobian: the rows say so
        rows.build(rows.params(), np.zeros(9), np.ones(9), np.ones(3), np.zeros(9), np.tile([0, 0, 1.0], 3),
                   np.zeros(6), np.eye(3), np.tile(np.eye(3), (3, 1, 1)), z, z, z + np.inf,
                   z, np.eye(9), np.zeros(9))

    def singular(*args):
        raise np.linalg.LinAlgError("Singular matrix")
    flt._rows.build = singular
    u, rep = flt.solve(obs, info["hold_torque"])
    assert rep["fallback"] and "singular" in rep["reason"]
    assert nom is flt.nominal


def test_filter_defaults_follow_the_hand():
    """§6.5.2's margins for Hand Model 1, §6.5.3's hardware margins for the real-scale Allegro."""
    from blindgrasp_gym.wrappers.safety_filter import GraspConstraintFilter
    hm1 = GraspConstraintFilter(BlindGraspEnv(hand="HandModel1"), config="thesis").settings
    assert (hm1.slip_margin, hm1.joint_margin, hm1.nu, hm1.mu_hat) == (0.03, 0.1, 0.00011, 0.9)
    allegro = GraspConstraintFilter(BlindGraspEnv(hand="Allegro"), config="thesis")
    s = allegro.settings
    assert (s.slip_margin, s.joint_margin, s.joint_rate_margin, s.tip_margin, s.tip_rate_margin, s.nu, s.mu_hat) == (
        0.15, 0.05, 0.10, 0.10, 0.10, 0.01, 1.06)
    assert s.alpha1(1.0) == pytest.approx(3.3) and s.alpha2(2.0) == pytest.approx(80.0)
    assert allegro.object.mass == 0.05 and allegro.object.size == (0.04, 0.04, 0.04)
    assert GraspConstraintFilter(BlindGraspEnv(hand="Allegro"),
                                 slip_margin=0.2).settings.slip_margin == 0.2


def test_allegro_hardware_demonstration_keeps_the_constraints():
    """§6.5.3 demonstrations 2 and 3 in 2 s: the hardware-gain PID turning the sphere by
    r_ψ = 0.7 rad violates grasp constraints alone and none through the filter."""
    from blindgrasp_gym.evaluation import run_episode
    kw = dict(hand="Allegro", object="sphere_0075", delta_r=[0, 0, 0, 0, 0, 0.7], horizon_s=2.0)
    env = BlindGraspEnv(**kw)
    alone = run_episode(env, make_agent("robust-pid", env), seed=0, keep_trace=False)
    env = BlindGraspEnv(**kw)
    filtered = run_episode(GraspSafetyFilter(env), make_agent("robust-pid", env), seed=0,
                           keep_trace=False)
    assert alone.cost_steps > 0
    assert filtered.success and filtered.cost_steps == 0 and filtered.fallbacks == 0
    assert filtered.final_ori_error < 0.3              # it still turns most of the way


@pytest.mark.compiled
@pytest.mark.parametrize("env_kw,flt_kw", [
    (dict(joint_damping=0.1), dict(object_mass=0.3, object_size=(0.2, 0.3, 0.25))),
    (dict(), dict(l_s=6, mu_hat=0.6, slip_margin=0.2, alpha1=None, alpha2=None)),
    (dict(), dict(pyramid_align=True)),
    (dict(), dict(l_s=6, pyramid_align=True)),
    (dict(hand_gravity=True), dict(joint_margin=0.3, joint_rate_margin=0.2, tip_margin=0.3, tip_rate_margin=0.4,
                                   nu=0.01)),
])
def test_compiled_rows_match_with_other_settings(env_kw, flt_kw):
    from blindgrasp_gym.wrappers.safety_filter import cubic, linear
    if "alpha1" in flt_kw:
        flt_kw = {**flt_kw, "alpha1": cubic(0.7), "alpha2": linear(4.0)}
    env = BlindGraspEnv(hand="HandModel1", delta_r=[0, 0, 0.02, 0, 0, 0.4], **env_kw)
    f = GraspSafetyFilter(env, **flt_kw)
    assert f.filter.backend == "compiled"
    obs, _ = f.reset(seed=1)
    pol = make_agent("robust-pid", env)
    for _ in range(15):
        _compare_rows(f.filter, obs.astype(float))
        u, _ = pol.predict(obs)
        obs, _, term, trunc, _ = f.step(u)
        if term or trunc:
            break


@pytest.mark.compiled
def test_compiled_rows_limits_float32_and_live_settings():
    from blindgrasp_gym.wrappers.safety_filter import GraspConstraintFilter
    env = BlindGraspEnv(hand="HandModel1")
    obs, info = env.reset(seed=0)
    nine = GraspConstraintFilter(env, l_s=9)            # beyond the kernel's 8 faces
    assert nine.backend == "python" and "9-sided" in nine.backend_reason
    u, rep = nine.solve(obs, info["hold_torque"])
    assert rep["status"] == "solved" and not rep["fallback"]
    flt = GraspConstraintFilter(env)
    A32, b32, _ = flt.constraints(obs)                  # the env's float32 observation
    A64, b64, _ = flt.constraints(obs.astype(float))
    np.testing.assert_array_equal(A32, A64)
    flt.settings.slip_margin, flt.object.mass = 0.5, 0.4        # changed after construction
    _compare_rows(flt, obs.astype(float))
    assert flt.constraints(obs)[1][0] != b64[0]
    flt.settings.alpha2 = lambda h: 2.0 * h             # a custom α later: the reference runs
    A2, b2, _ = flt.constraints(obs)
    A3, b3, _ = flt.constraints_reference(obs.astype(float))
    np.testing.assert_array_equal(b2, b3)


def test_old_setting_names_still_work_with_a_deprecation_warning():
    """ε, δ_q, β_q, δ_r, β_r were eps / delta_q / beta_q / delta_r / beta_r (the env's Δr and
    robust-pid's ε had the same names); the old names map to the new with a warning."""
    from blindgrasp_gym.wrappers.safety_filter import (DEPRECATED_NAMES, FilterSettings,
                                                       GraspConstraintFilter)

    env = BlindGraspEnv(hand="HandModel1")
    for old, new in DEPRECATED_NAMES.items():
        with pytest.warns(DeprecationWarning, match=f"{old!r} is now {new!r}"):
            f = GraspConstraintFilter(env, config="thesis", **{old: 0.07})
        assert getattr(f.settings, new) == 0.07
        with pytest.warns(DeprecationWarning):
            s = FilterSettings(**{old: 0.08})
        assert getattr(s, new) == 0.08
        with pytest.warns(DeprecationWarning):
            assert getattr(s, old) == 0.08
    with pytest.raises(TypeError, match="same setting"), pytest.warns(DeprecationWarning):
        GraspConstraintFilter(env, eps=0.1, slip_margin=0.2)


def test_barrier_values_are_made_when_first_read():
    """The report's barrier values keep the step's arrays and make the (h, B) tuples on first
    use; every way of reading them sees the same dict."""
    import copy
    import json
    import pickle

    from blindgrasp_gym.wrappers.safety_filter import BarrierValues

    want = {"a": (1.0, 3.0), "b": (2.0, 4.0), "c": (5.0, 6.0)}

    def made():
        v = BarrierValues.deferred(["a", "b"], np.array([1.0, 2.0]), np.array([3.0, 4.0]))
        v.defer(["c"], np.array([5.0]), (6.0,))
        return v

    assert made() == want and want == made() and dict(made()) == want and {**made()} == want
    assert len(made()) == 3 and bool(made()) and list(made()) == ["a", "b", "c"]
    assert made()["b"] == (2.0, 4.0) and "c" in made() and made().get("z") is None
    assert json.loads(json.dumps(made())) == {k: list(v) for k, v in want.items()}
    for twin in (pickle.loads(pickle.dumps(made())), copy.deepcopy(made()), copy.copy(made())):
        assert type(twin) is BarrierValues and twin == want
    v = made()
    v.update(d=(7.0, 8.0))
    assert list(v.items())[-1] == ("d", (7.0, 8.0)) and len(v) == 4
    assert not BarrierValues()
    # a copy of one not yet made stays deferred (SB3 deep-copies every step's info): it is
    # made on its own first read, apart from the original, and a write to one is not seen
    # by the other
    v = made()
    twin = copy.deepcopy(v)
    assert twin._parts is not None and v._parts is not None      # neither made by the copy
    twin["e"] = (9.0, 9.0)
    assert v == want and twin == {**want, "e": (9.0, 9.0)} and "e" not in v
    made_first = made()
    made_first._fill()
    assert copy.deepcopy(made_first)._parts is None and copy.deepcopy(made_first) == want
