"""The safety filter under policies that are not thesis controllers (the product's promise: the grasp holds under any policy).

Closed-loop tests on randomised objects, and unit tests of each robustness ingredient of the
product-default ``robust`` configuration (docs/safety_filter.md).
"""

import gymnasium as gym
import numpy as np
import pytest

import blindgrasp_gym  # noqa: F401
from blindgrasp_gym.agents import make_agent
from blindgrasp_gym.envs.blind_grasp import RANDOM_FRICTION, BlindGraspEnv
from blindgrasp_gym.evaluation import run_episode
from blindgrasp_gym.grasp.friction import contact_frames
from blindgrasp_gym.registration import VERSIONS
from blindgrasp_gym.wrappers import FilterSettings, GraspSafetyFilter
from blindgrasp_gym.wrappers.grasp_model import grasp_dynamics
from blindgrasp_gym.wrappers.safety_filter import DEFAULT_CONFIG, ROBUST_SETTINGS

HANDS = ("HandModel1", "Allegro10x", "Allegro")


def _blind_dynamics(flt, o):
    """grasp_dynamics of the filter's blind model at observation o, built directly (touched
    points p_t + R_pf ℓ), not through the rows."""
    q, qd = o[flt._iq], o[flt._iqd]
    flt.nominal.update(q, qd)
    p_c = flt.nominal.tip_positions() + np.einsum("nij,nj->ni", flt.nominal.tip_rotations(),
                                                   o[flt._ilocation])
    return grasp_dynamics(flt.nominal, q, qd, p_c, flt.object, flt.gravity, flt.order,
                          flt.damping)


def _episode(hand, agent, seed, filtered, horizon_s=1.0, **agent_kw):
    env = gym.make(f"BlindGrasp/{hand}-SetPoint-v{VERSIONS[hand]}", randomize=True,
                   horizon_s=horizon_s)
    policy = make_agent(agent, env, **agent_kw)
    wrapped = GraspSafetyFilter(env) if filtered else env
    return run_episode(wrapped, policy, seed=seed, keep_trace=False)


@pytest.mark.parametrize("hand", HANDS)
def test_random_full_torque_with_the_filter_keeps_the_grasp(hand):
    """±u_max random torques on randomised objects: the default filter keeps every grasp for
    1 s (3 seeds), where the unfiltered policy loses it within a fraction of a second."""
    for seed in (11, 12, 13):
        r = _episode(hand, "random", seed, filtered=True)
        assert r.success, (hand, seed, r.failure, r.failure_time)
        assert r.fallbacks == 0


@pytest.mark.parametrize("hand", HANDS)
def test_push_away_loses_the_grasp_alone_and_the_filter_keeps_it(hand):
    """1 s; over 15 s, on the held-out seeds of docs/safety_filter.md §3, the filter keeps
    every one of these grasps."""
    alone = _episode(hand, "push-away", 21, filtered=False)
    assert not alone.success and alone.failure_time < 0.5
    filtered = _episode(hand, "push-away", 21, filtered=True)
    assert filtered.success, (filtered.failure, filtered.failure_time)


def test_the_default_is_the_robust_configuration_and_the_thesis_one_stays():
    env = BlindGraspEnv(hand="HandModel1")
    assert DEFAULT_CONFIG == "robust"
    s = GraspSafetyFilter(env).filter.settings
    assert s.config == "robust"
    for k, v in ROBUST_SETTINGS.items():
        assert getattr(s, k) == v
    assert s.mu_hat == RANDOM_FRICTION[0]          # Assumption 5.10: μ̂ ≤ μ
    t = GraspSafetyFilter(env, config="thesis").filter.settings
    assert (t.margin_gain, t.touch_hold_s, t.rate_limit, t.measured_rates, t.joint_observer,
            t.relax, t.mu_hat, t.backup, t.pyramid_align) == (0.0, 0.0, None, False, 0.0, None,
                                                              0.9, None, False)
    a = FilterSettings.for_hand("Allegro", "thesis")
    assert (a.slip_margin, a.mu_hat, a.object_mass) == (0.15, 1.06, 0.05)     # §6.5.3
    # the default's ε: half of §6.5.3's on the real-scale Allegro, §6.5.2's elsewhere
    assert FilterSettings.for_hand("Allegro", "robust").slip_margin == 0.075
    assert s.slip_margin == FilterSettings.for_hand("Allegro10x", "robust").slip_margin == 0.03
    with pytest.raises(ValueError, match="unknown safety-filter configuration 'bold'"):
        GraspSafetyFilter(env, config="bold")


@pytest.mark.parametrize("name,value", [
    ("margin_gain", -1.0), ("margin_gain", float("nan")), ("margin_decay_s", 0.0),
    ("touch_hold_s", -0.1), ("rate_limit", 0.0), ("rate_limit", 3.0), ("rate_limit", "fast"),
    ("joint_observer", 1.5), ("location_observer", -0.1), ("rolling_observer", 1.5),
    ("rolling_observer", float("nan")), ("rolling_observer_h", float("nan")), ("rolling_observer_h", "high"), ("rolling_observer_rest", 0.0), ("rolling_observer_rest", float("inf")), ("fallback", 3), ("relax", 0.0), ("relax", float("inf")), ("slip_margin", -0.1),
    ("mu_hat", 0.0), ("l_s", 2), ("lipschitz", -1.0), ("object_mass", 0.0),
    ("mass_observer_s", -0.2), ("moment_observer_s", -0.2), ("measured_rates", "yes"), ("exact", 1), ("pyramid_align", 1),
    ("report_barriers", 0),
    ("pyramid_align_s", -0.1), ("pyramid_align_s", float("inf")),
    ("backup", "pray"), ("backup_trigger", float("nan")), ("backup_hold_s", 0.0),
    ("backup_release", 11), ("backup_release", 1.5), ("backup_release", -1),
    ("normal_force_max", 0.0), ("normal_force_max", float("nan")), ("normal_force_max", "5"),
    ("relax_slip_weight", 0.0), ("relax_slip_weight", float("inf")),
    ("backup_kwargs", 3), ("backup_kwargs", {1: 2}), ("backup_kwargs", {"nope": 1}),
    ("workspace_radius", 0.0), ("workspace_radius", float("nan")), ("workspace_radius", "far"),
    ("workspace_gains", (1.0,)), ("workspace_gains", (1.0, 0.0)), ("workspace_gains", "fast"),
])
def test_bad_settings_raise_a_value_error_naming_them(name, value):
    with pytest.raises(ValueError, match=f"safety-filter setting {name}="):
        GraspSafetyFilter(BlindGraspEnv(hand="HandModel1"), **{name: value})


def test_rate_limit_bounds_every_torque_change():
    env = BlindGraspEnv(hand="HandModel1", randomize=True, horizon_s=0.5)
    f = GraspSafetyFilter(env)
    obs, info = f.reset(seed=3)
    rng = np.random.default_rng(0)
    du = f.filter.settings.rate_limit * env.u_max
    prev = info["hold_torque"]
    for _ in range(100):
        obs, _, term, trunc, info = f.step(rng.uniform(-1, 1, 9).astype(np.float32) * 10)
        rep = info["safety_filter"]
        if not rep.get("rate_limit_released") and not rep["fallback"]:
            assert np.all(np.abs(rep["u"] - prev) <= du + 1e-6)
        prev = rep["u"]
        assert not term


def test_predicted_rows_are_the_pyramid_of_the_blind_model_forces():
    """The measured-error margin compares L f̂(u) (recovered from the rows as Â u − b̂ + ε) with
    L f_measured: L = Λ R_cpᵀ must be the rows' own, i.e. Â_slip = L F of the blind model."""
    env = BlindGraspEnv(hand="HandModel1")
    f = GraspSafetyFilter(env, config="thesis")
    obs, info = f.reset(seed=0)
    flt = f.filter
    o = np.asarray(obs, float)
    A, b, _ = flt.constraints(o)
    dyn = _blind_dynamics(flt, o)
    L = flt.Lambda @ contact_frames(o[flt._inormal]).transpose(0, 2, 1)
    u = np.random.default_rng(1).uniform(-1, 1, 9)
    ns = flt.n_slip
    predicted = (A[:ns] @ u - b[:ns] + flt.settings.slip_margin).reshape(flt.n, -1)
    direct = np.einsum("nkj,nj->nk", L, (dyn.F @ u + dyn.f0).reshape(flt.n, 3))
    np.testing.assert_allclose(predicted, direct, rtol=1e-6, atol=1e-8)


def test_measured_error_margin_grows_when_the_prediction_was_optimistic():
    env = BlindGraspEnv(hand="HandModel1")
    f = GraspSafetyFilter(env, mass_observer_s=0.0,     # the margin alone (fixed m̂_o, τ̂)
                          moment_observer_s=0.0)
    obs, info = f.reset(seed=0)
    flt = f.filter
    flt.solve(obs, np.zeros(9))
    assert np.all(flt.error_envelope == 0)
    o = np.array(obs, dtype=float)
    o[flt._iforce] *= 0.2                        # touch measures far less force than predicted
    flt.solve(o, np.zeros(9))
    assert np.all(flt.error_envelope > 0.1)
    _, b0, _ = flt.constraints(o)
    u, rep = flt.solve(o, np.zeros(9))
    ns = flt.n_slip
    # the robust margin is ε + κ E_i on finger i's rows: the QP's b̂ exceeds the model's by κ E_i
    margin = (flt.last_b[:ns] - b0[:ns]).reshape(flt.n, -1)
    np.testing.assert_allclose(margin, np.repeat(flt.settings.margin_gain * flt.error_envelope,
                                                 flt.settings.l_s).reshape(flt.n, -1),
                               rtol=1e-6, atol=1e-9)
    np.testing.assert_array_equal(rep["error_envelope"], flt.error_envelope)


def test_touch_memory_keeps_a_lost_fingers_rows_for_the_hold_time():
    env = BlindGraspEnv(hand="HandModel1")
    f = GraspSafetyFilter(env)
    obs, _ = f.reset(seed=0)
    flt = f.filter
    flt.solve(obs, np.zeros(9))
    o = np.array(obs, dtype=float)
    sl = flt._itouchrow[0]
    o[sl] = 0.0                                   # finger 0 loses touch
    steps = int(round(flt.settings.touch_hold_s / env.control_dt))
    for k in range(steps + 2):
        u, rep = flt.solve(o, np.zeros(9))
        if k < steps:
            assert rep.get("remembered") == ["f0"]
            assert np.isfinite(rep["barriers"]["slip/f0/0"][0])
        else:
            assert "remembered" not in rep
            assert np.isnan(rep["barriers"]["slip/f0/0"][0])
    thesis = GraspSafetyFilter(env, config="thesis").filter
    thesis.solve(obs, np.zeros(9))
    u, rep = thesis.solve(o, np.zeros(9))
    assert np.isnan(rep["barriers"]["slip/f0/0"][0])


def test_relaxed_qp_equals_the_qp_when_feasible_and_softens_it_when_not():
    env = BlindGraspEnv(hand="HandModel1")
    f = GraspSafetyFilter(env, config="thesis")
    obs, _ = f.reset(seed=0)
    flt = f.filter
    u_nom = np.random.default_rng(2).uniform(-5, 5, 9)
    u, rep = flt.solve(obs, u_nom)
    assert rep["status"] == "solved"
    A, b = flt.last_A, flt.last_b
    flt.settings.relax = 1e6
    res = flt._solve_relaxed(A, b, u_nom, flt._qp_xl, flt._qp_xu)
    assert res.solved
    np.testing.assert_allclose(res.x, u, atol=1e-4 * env.u_max)
    # infeasible (no torque squeezes 1e6 N): the thesis falls back to the GFO, the robust
    # configuration returns the least-violating torque of the relaxed QP
    hard = GraspSafetyFilter(BlindGraspEnv(hand="HandModel1"), slip_margin=1e6)
    obs, _ = hard.reset(seed=0)
    u, rep = hard.solve(obs, np.zeros(9))
    assert rep["relaxed"] and not rep["fallback"] and rep["status"] == "solved"
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= env.u_max + 1e-9)
    assert hard.filter.stats["relaxed"] == 1


def test_mass_observer_converges_to_the_weight_touch_holds_up():
    env = BlindGraspEnv(hand="HandModel1", object_mass=0.3)     # the guess is 0.11 kg
    f = GraspSafetyFilter(env)
    obs, _ = f.reset(seed=0)
    flt = f.filter
    assert flt.object.mass == pytest.approx(0.11)
    for _ in range(300):                                       # 0.9 s = 4.5 τ
        obs, _, term, _, info = f.step(info_hold(f, obs))
        assert not term
    assert flt.object.mass == pytest.approx(0.3, rel=0.1)
    f.reset(seed=0)
    assert flt.object.mass == pytest.approx(0.11)              # each episode starts from the guess
    thesis = GraspSafetyFilter(BlindGraspEnv(hand="HandModel1", object_mass=0.3),
                               config="thesis")
    obs, _ = thesis.reset(seed=0)
    for _ in range(20):
        obs, *_ = thesis.step(np.zeros(9, np.float32))
    assert thesis.filter.object.mass == pytest.approx(0.11)


def info_hold(f, obs):
    """The robust PID's torque (a policy that holds)."""
    if not hasattr(f, "_pid"):
        f._pid = make_agent("robust-pid", f)
    return f._pid.predict(obs)[0]


def test_joint_observer_learns_a_constant_acceleration_bias():
    env = BlindGraspEnv(hand="HandModel1")
    f = GraspSafetyFilter(env, moment_observer_s=0.0)   # the model fixed while it learns
    obs, _ = f.reset(seed=0)
    flt = f.filter
    u, _ = flt.solve(obs, np.zeros(9))
    pred = flt._qdd_pred.copy()
    o = np.array(obs, dtype=float)
    bias = np.linspace(-2, 2, 9)                 # the joints accelerate 'bias' faster than modelled
    for _ in range(40):
        o[flt._iqd] = flt._qd_prev + (pred + bias) * env.control_dt
        u, _ = flt.solve(o, np.zeros(9))
        pred = flt._qdd_pred.copy()
    np.testing.assert_allclose(flt.joint_bias, bias, atol=0.05)
    # and the joint-limit rows (6.88) use it: q_max rows b̂ + d̂, q_min rows b̂ − d̂
    _, b_model, _ = flt.constraints(o)
    r, m = flt.n_slip, flt.m
    np.testing.assert_allclose(flt.last_b[r:r + m] - b_model[r:r + m], flt.joint_bias,
                               atol=1e-9)
    np.testing.assert_allclose(flt.last_b[r + m:r + 2 * m] - b_model[r + m:r + 2 * m],
                               -flt.joint_bias, atol=1e-9)


def test_measured_rates_tighten_a_location_row_the_model_thinks_is_still():
    """Touch says finger 0's contact drifts towards a_max at 3 rad/s; the flat-object model
    does not see it. The a_max row then demands more than the model's own row."""
    env = BlindGraspEnv(hand="HandModel1")
    f = GraspSafetyFilter(env, mass_observer_s=0.0, rolling_observer=0.0)
    obs, _ = f.reset(seed=0)
    flt = f.filter
    o = np.array(obs, dtype=float)
    ia = flt._ixi[0][0]
    for _ in range(10):
        o[ia] += 3.0 * env.control_dt
        flt.solve(o, np.zeros(9))
    _, b_model, _ = flt.constraints(o)
    row = flt.names.index("a_max/f0")
    assert flt.last_b[row] > b_model[row] + 1.0
    other = flt.names.index("a_min/f0")       # drifting away from a_min: the model's row stays
    assert flt.last_b[other] == pytest.approx(b_model[other])


def test_rolling_observer_h_keeps_the_thesis_row_near_the_edge():
    """``rolling_observer_h``: the observer's bias d̂ learns on every row, but a bias that
    loosens a row (d̂ > 0, b̂ lowered) is applied only where the row's h is at least the
    gate; a tightening one (d̂ < 0) everywhere. So the rows' b̂ is the kernel's minus d̂
    where h ≥ gate and minus min(d̂, 0) elsewhere: with a gate above every h, no row is
    loosened; with one below every h, it is the ungated observer."""
    for gate in (None, -10.0, 1.5, 10.0):
        f = GraspSafetyFilter(BlindGraspEnv(hand="HandModel1"), rolling_observer=1.0,
                              rolling_observer_h=gate)
        obs, _ = f.reset(seed=0)
        flt = f.filter
        o = np.array(obs, dtype=float)
        o[flt._iqd] = 0.0
        u_pid = info_hold(f, o)
        for _ in range(5):
            flt.solve(o, u_pid)
        r0 = flt.n_slip + 2 * flt.m
        rows = slice(r0, r0 + 4 * flt.n)
        on = np.repeat(o[flt._icontact] > 0.5, 4)
        bias, b = flt.rolling_bias.copy(), flt.last_b[rows].copy()
        _, b_kernel, _ = flt.constraints(o)
        h = flt._H[rows]
        loosen = bias > 0
        assert (loosen & on).any() and (~loosen & on).any()        # both signs occur
        far = h >= (-np.inf if gate is None else gate)
        want = b_kernel[rows] - np.where(far | ~loosen, bias, 0.0)
        np.testing.assert_allclose(b[on], want[on], rtol=1e-9, atol=1e-9)
        if gate == 10.0:
            assert np.all(b[on] >= b_kernel[rows][on] - 1e-9)      # nothing loosened
        if gate == 1.5:
            assert (far & on).any() and (~far & on).any()          # the gate splits the rows


def test_rolling_observer_rest_loosens_only_while_the_joints_are_still():
    """``rolling_observer_rest``: the bias learns every step, but a loosening bias applies
    only while every measured |q̇| is below the setting. Against a twin filter without the
    observer fed the same observations, the location rows' b̂ is the twin's minus d̂ with
    the joints still (q̇ = 0), and minus only the tightening part min(d̂, 0) with one joint
    at 1.5 × the setting: then no row is loosened."""
    rest = 0.05
    for qd, still in ((0.0, True), (1.5 * rest, False)):
        f = GraspSafetyFilter(BlindGraspEnv(hand="HandModel1"), rolling_observer=1.0,
                              rolling_observer_rest=rest)
        twin = GraspSafetyFilter(BlindGraspEnv(hand="HandModel1"), rolling_observer=0.0)
        obs, _ = f.reset(seed=0)
        twin.reset(seed=0)
        flt = f.filter
        o = np.array(obs, dtype=float)
        o[flt._iqd] = 0.0
        o[flt._iqd[0]] = qd
        u_pid = info_hold(f, o)
        for _ in range(5):
            flt.solve(o, u_pid)
            twin.filter.solve(o, u_pid)
        r0 = flt.n_slip + 2 * flt.m
        rows = slice(r0, r0 + 4 * flt.n)
        on = np.repeat(o[flt._icontact] > 0.5, 4)
        bias, b = flt.rolling_bias.copy(), flt.last_b[rows].copy()
        b_off = twin.filter.last_b[rows]
        loosen = bias > 0
        assert (loosen & on).any() and (~loosen & on).any()        # both signs occur
        want = b_off - (bias if still else np.where(loosen, 0.0, bias))
        np.testing.assert_allclose(b[on], want[on], rtol=1e-9, atol=1e-9)
        if not still:
            assert np.all(b[on] >= b_off[on] - 1e-9)                # nothing loosened


def test_rolling_observer_learns_the_models_rolling_acceleration_at_rest():
    """The joints say nothing moves (q̇ = 0 and ξ fixed, step after step); the blind model
    predicts a rolling acceleration s ḧ(u) = Â u + s ḧ₀ of the location rows for the torque
    it sends. With γ = 1 the observer's d̂ is exactly measured − predicted = −(Â u + s ḧ₀) of
    the last step, and the rows ask Â u + s ḧ₀ + d̂ ≥ …, i.e. their b̂ moves by −d̂."""
    env = BlindGraspEnv(hand="HandModel1")
    f = GraspSafetyFilter(env, rolling_observer=1.0, rolling_observer_h=None)   # no gate
    obs, _ = f.reset(seed=0)
    flt = f.filter
    o = np.array(obs, dtype=float)
    o[flt._iqd] = 0.0
    r0 = flt.n_slip + 2 * flt.m
    rows = slice(r0, r0 + 4 * flt.n)
    on = np.repeat(o[flt._icontact] > 0.5, 4)
    assert on.any()
    u_pid = info_hold(f, o)
    for _ in range(5):
        pred = None if flt._roll_pred is None else flt._roll_pred.copy()
        flt.solve(o, u_pid)
    assert pred is not None and np.abs(pred[on]).max() > 1e-3   # the model sees rolling
    np.testing.assert_allclose(flt.rolling_bias[on], -pred[on], rtol=1e-9, atol=1e-9)
    assert np.all(flt.rolling_bias[~on] == 0.0)
    _, b_kernel, _ = flt.constraints(o)       # the rows as the kernel builds them
    np.testing.assert_allclose(flt.last_b[rows][on], b_kernel[rows][on] - flt.rolling_bias[on],
                               rtol=1e-9, atol=1e-9)
    # off (the thesis configuration's value): no bias, the kernel's rows
    g = GraspSafetyFilter(BlindGraspEnv(hand="HandModel1"), rolling_observer=0.0)
    g.reset(seed=0)
    for _ in range(5):
        g.filter.solve(o, u_pid)
    assert FilterSettings.for_hand("HandModel1", "thesis").rolling_observer == 0.0
    assert np.all(g.filter.rolling_bias == 0.0)


def test_random_and_push_away_draw_a_new_sequence_per_episode_seed():
    env = BlindGraspEnv(hand="HandModel1")
    for name in ("random", "push-away"):
        p = make_agent(name, env)
        obs, _ = env.reset(seed=0)

        def seq(seed, p=p, obs=obs):
            p.reset()
            p.seed_episode(seed)
            return np.array([p.predict(obs)[0] for _ in range(40)])
        a, b, c = seq(1), seq(2), seq(1)
        assert not np.allclose(a, b)
        np.testing.assert_array_equal(a, c)


def test_push_away_pushes_fingertips_off_the_object():
    """In the ``away`` attack each chosen fingertip's torque does negative work along the
    contact normal: Ĵᵀ(−n) · u > 0 for the targeted finger."""
    env = BlindGraspEnv(hand="HandModel1")
    obs, _ = env.reset(seed=0)
    p = make_agent("push-away", env)
    p.seed_episode(0)
    seen = set()
    for _ in range(400):
        u = p.act(np.asarray(obs, float))
        seen.add(p.attack)
        if p.attack == "away":
            p.nominal.update(obs[p.layout["q"]])
            J = p.nominal.tip_jacobians()
            for i in np.flatnonzero(p.targets):
                n = obs[p._normal[i]]
                assert (J[i].T @ -n) @ u > 0
        assert np.all(np.abs(u) <= env.u_max)
    assert seen == {"away", "limits"}
    with pytest.raises(ValueError, match="period_s"):
        make_agent("push-away", env, period_s=0)


def test_robustness_command_writes_table_csv_json_and_plot(tmp_path, capsys):
    from blindgrasp_gym.cli import main

    out = tmp_path / "rb"
    assert main(["robustness", "--policies", "zero,push-away", "--filters", "none,robust",
                 "--episodes", "1", "--horizon-s", "0.3", "--out", str(out),
                 "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "push-away" in text and "robust" in text
    import json
    data = json.loads((out / "robustness.json").read_text())
    assert {(r["policy"], r["filter"]) for r in data["summary"]} == {
        ("zero", "none"), ("zero", "robust"), ("push-away", "none"), ("push-away", "robust")}
    assert (out / "survival.png").stat().st_size > 1000
    assert (out / "robustness.csv").read_text().count("\n") == 5
    assert main(["robustness", "--policies", "dance"]) == 2
    assert main(["robustness", "--filters", "bold", "--episodes", "1"]) == 2
    assert "unknown filter configuration" in capsys.readouterr().err


def test_force_based_ingredients_are_off_where_touch_measures_no_force():
    """The hardware env's emulated touch (Algorithms 3.1–3.3) has zero force channels: the
    measured-error margin and the mass observer would read them as 'no force at all'."""
    pytest.importorskip("can")
    from blindgrasp_gym.envs.allegro_hardware import AllegroHardwareEnv
    from blindgrasp_gym.wrappers import GraspConstraintFilter

    env = AllegroHardwareEnv(interface="virtual", channel="force-sensing-test")
    flt = GraspConstraintFilter(env)
    assert flt.settings.margin_gain == 0 and flt.settings.mass_observer_s == 0
    # the default's smaller no-slip margin rests on that envelope: the thesis's ε instead
    assert flt.settings.slip_margin == 0.15
    assert set(flt.disabled) == {"margin_gain", "mass_observer_s", "moment_observer_s",
                                 "slip_margin"}
    assert flt.settings.touch_hold_s > 0 and flt.settings.rate_limit is not None
    assert GraspConstraintFilter(env, slip_margin=0.075).settings.slip_margin == 0.075   # asked
    sim = GraspConstraintFilter(BlindGraspEnv(hand="Allegro"))
    assert sim.disabled == {} and sim.settings.margin_gain > 0
    assert sim.settings.slip_margin == 0.075


def test_robust_fallback_keeps_the_rows():
    """NaN from the policy: the thesis switches to the GFO; the robust configuration solves the
    same rows around zero torque (the least torque they allow), so the grasp is still kept."""
    env = BlindGraspEnv(hand="Allegro", randomize=True, horizon_s=1.0)
    f = GraspSafetyFilter(env)
    obs, info = f.reset(seed=4)
    trunc = False
    while not trunc:
        obs, _, term, trunc, info = f.step(np.full(16, np.nan, np.float32))
        rep = info["safety_filter"]
        assert rep["fallback"] and rep["status"] == "solved" and "rows" in rep["reason"]
        assert np.all(np.isfinite(rep["u"]))
        assert not term, info["failure"]
    assert info["time"] >= 1.0 - 1e-9
    thesis = GraspSafetyFilter(BlindGraspEnv(hand="HandModel1"), config="thesis")
    obs, _ = thesis.reset(seed=0)
    u, rep = thesis.solve(obs, np.full(9, np.nan))
    assert rep["fallback"] and rep["reason"] == "non-finite or mis-shaped u_nom"
    with pytest.raises(ValueError, match="fallback="):
        GraspSafetyFilter(BlindGraspEnv(hand="HandModel1"), fallback="pray")


def test_skip_feasible_returns_u_nom_exactly_and_solves_otherwise():
    """skip_feasible (the product default): a u_nom that meets every row is the QP's solution
    and is returned as is, without a solve; one that does not is corrected as before."""
    env = BlindGraspEnv(hand="HandModel1")
    on = GraspSafetyFilter(env, skip_feasible=True, rate_limit=None)
    off = GraspSafetyFilter(BlindGraspEnv(hand="HandModel1"), skip_feasible=False,
                            rate_limit=None)
    obs, info = on.reset(seed=0)
    off.reset(seed=0)
    hold = info["hold_torque"]
    u1, r1 = on.solve(obs, hold)
    u2, r2 = off.solve(obs, hold)
    assert r1.get("skipped") and np.array_equal(u1, hold)
    assert not r2.get("skipped")
    np.testing.assert_allclose(u1, u2, atol=1e-5 * env.u_max)
    bad = np.full(env.n_joints, env.u_max)          # full torque: violates rows
    u3, r3 = on.solve(obs, bad)
    assert not r3.get("skipped") and not np.allclose(u3, bad)
    assert FilterSettings.for_hand("HandModel1").skip_feasible
    assert not FilterSettings.for_hand("HandModel1", "thesis").skip_feasible


def test_backup_takes_over_when_a_contact_enters_its_margin_and_hands_back():
    """The simplex switch: on the real-scale Allegro under ``push-away`` (seed 112) the index
    contact rolls into the δ_r margin of its b_min row although the CBF row is active (the
    blind model's rolling prediction is wrong there), and without the backup the contact
    leaves the fingertip at 2.5 s. With it, the first step whose measured location barrier is
    below ``backup_trigger`` switches the nominal to the robust PID for ``backup_hold_s``,
    then back to the policy, and the grasp is kept. (The rolling observer, off by default,
    removes that model error: with it the grasp is kept without the backup. So do the
    default's workspace row and its moment observer, which are left out here: this is the
    backup's test.)"""
    def run(backup, rolling=0.0):
        env = gym.make(f"BlindGrasp/Allegro-SetPoint-v{VERSIONS['Allegro']}", randomize=True,
                       horizon_s=3.0)
        f = GraspSafetyFilter(env, backup=backup, backup_release=0, backup_hold_s=0.5,
                              rolling_observer=rolling, workspace_radius=None,
                              moment_observer_s=0.0)
        policy = make_agent("push-away", env)
        obs, info = f.reset(seed=112)
        policy.reset()
        policy.seed_episode(112)
        flags, low = [], []
        for _ in range(1000):
            u_policy, _ = policy.predict(obs)
            obs, _, term, trunc, info = f.step(u_policy)
            rep = info["safety_filter"]
            flags.append(bool(rep.get("backup")))
            h = [v[0] for k, v in rep["barriers"].items() if k[:2] in ("a_", "b_")]
            low.append(bool(np.nanmin(h) < f.filter.settings.backup_trigger))
            if rep.get("backup"):
                # the report keeps the policy's torque: the correction counts the takeover
                assert np.allclose(rep["u_nom"], u_policy)
            if term or trunc:
                break
        return info, flags, low, f.filter

    info, flags, low, _ = run(None)
    assert info["failure"] == "off_fingertip" and not any(flags)
    info, flags, low, flt = run("robust-pid")
    assert info["failure"] is None and info["time"] >= 3.0 - 1e-9
    first = flags.index(True)
    assert low[first] and not any(low[:first])        # switched on the first low step
    hold = int(round(flt.settings.backup_hold_s / flt.control_dt))
    last_low = max(k for k, v in enumerate(low) if v)
    on = [k for k, v in enumerate(flags) if v]
    assert on[-1] == last_low + hold - 1               # held for backup_hold_s, then handed back
    assert flt.stats["backup_switches"] >= 1 and flt.stats["backup_steps"] == len(on)
    # each trigger's count: the location barrier on every low step, the release trigger off
    assert flt.stats["backup_by_location"] == sum(low)
    assert flt.stats["backup_by_release"] == 0
    assert flt.stats["backup_by_infeasible"] <= flt.stats["relaxed"]
    info, flags, low, flt2 = run(None, rolling=0.3)
    assert flt2.settings.rolling_observer == 0.3
    assert FilterSettings.for_hand("Allegro").rolling_observer == 0.0
    assert info["failure"] is None and info["time"] >= 3.0 - 1e-9 and not any(flags)


def _slip_normal_forces(flt, o, u):
    """The blind model's contact-frame normal force of each finger at torque u, from
    grasp_dynamics directly (not from the rows)."""
    dyn = _blind_dynamics(flt, o)
    f = (dyn.F @ u + dyn.f0).reshape(flt.n, 3)
    return np.einsum("nj,nj->n", contact_frames(o[flt._inormal])[:, :, 2], f)


@pytest.mark.parametrize("config", ["thesis", "robust"])
def test_normal_force_ceiling_row_is_the_blind_models_normal_force(config):
    """``normal_force_max``: one row per finger, f_max − f̂_n(u) ≥ 0, with f̂_n the blind
    model's normal force — the same affine map as the no-slip rows, without their robust
    margin. Its slack at any u equals f_max − f̂_n(u) from grasp_dynamics. (Without the
    robust configuration's workspace row, which would come after these rows.)"""
    env = BlindGraspEnv(hand="HandModel1")
    f = GraspSafetyFilter(env, config=config, normal_force_max=4.0, workspace_radius=None)
    obs, info = f.reset(seed=0)
    flt = f.filter
    assert flt.rows == flt.n_core + flt.n and flt.names[-flt.n:] == [
        f"f_max/{g}" for g in flt.fingers]
    rng = np.random.default_rng(2)
    for _ in range(5):                       # a few steps: the robust margin moves, not the row
        obs, _, term, trunc, info = f.step(rng.uniform(-1, 1, 9).astype(np.float32))
    o = np.asarray(obs, float)
    u, rep = flt.solve(o, rng.uniform(-1, 1, 9))
    A, b = flt.last_A, flt.last_b
    assert A.shape == (flt.rows, 9)
    for v in (u, rng.uniform(-1, 1, 9)):
        direct = 4.0 - _slip_normal_forces(flt, o, v)
        np.testing.assert_allclose(A[flt.n_core:] @ v - b[flt.n_core:], direct, rtol=1e-6,
                                   atol=1e-8)
    margins = [rep["barriers"][f"f_max/{g}"][0] for g in flt.fingers]
    assert min(margins) >= -1e-6              # the solution keeps every ceiling row
    np.testing.assert_allclose(margins, 4.0 - _slip_normal_forces(flt, o, u), atol=1e-6)


def test_normal_force_ceiling_bounds_the_true_squeeze_of_a_hostile_policy():
    """``push-away`` presses Hand Model 1's fingertips into the object with over 10 N within
    1 s under the default filter; with ``normal_force_max`` = 5 N the simulator's normal force
    stays within 10 % of it, and the grasp is kept."""
    def peak(**kw):
        env = gym.make(f"BlindGrasp/HandModel1-SetPoint-v{VERSIONS['HandModel1']}",
                       randomize=True, horizon_s=1.0)
        f = GraspSafetyFilter(env, **kw)
        policy = make_agent("push-away", env)
        obs, info = f.reset(seed=21)
        policy.reset()
        policy.seed_episode(21)
        top = 0.0
        while True:
            obs, _, term, trunc, info = f.step(policy.predict(obs)[0])
            F, N = np.asarray(info["contact_forces"]), np.asarray(info["contact_normals"])
            top = max(top, float(np.abs(np.einsum("ij,ij->i", F, N)).max()))
            if term or trunc:
                return top, info
    free, _ = peak()
    assert free > 10.0
    capped, info = peak(normal_force_max=5.0)
    assert info["failure"] is None and capped <= 5.5, capped


def test_backup_also_takes_over_when_the_rate_limit_keeps_being_released():
    """``backup_release`` k: the QP that has to leave the rate limit on k of the last 10 steps
    (the rows moved faster than the torque may) hands the nominal to the backup. On the
    real-scale Allegro under ``push-away`` the first takeover comes at the first step where
    that count reaches k (the location trigger is switched off here), and never before."""
    env = gym.make(f"BlindGrasp/Allegro-SetPoint-v{VERSIONS['Allegro']}", randomize=True,
                   horizon_s=1.0)
    f = GraspSafetyFilter(env, backup_release=4, backup_trigger=-1e9)
    policy = make_agent("push-away", env)
    obs, info = f.reset(seed=21)
    policy.reset()
    policy.seed_episode(21)
    released, backup, relaxed = [], [], []
    while True:
        obs, _, term, trunc, info = f.step(policy.predict(obs)[0])
        rep = info["safety_filter"]
        released.append(bool(rep.get("rate_limit_released")))
        relaxed.append(bool(rep.get("relaxed")))
        backup.append(bool(rep.get("backup")))
        if term or trunc:
            break
    assert any(backup), "the rate limit was never released 4 times in 10 steps"
    first = backup.index(True)
    counts = [sum(released[max(0, k - 10):k]) for k in range(len(released))]
    assert counts[first] >= 4 or relaxed[first - 1]
    assert all(c < 4 for c in counts[:first]) and not any(relaxed[:first - 1])
    assert f.filter.stats["backup_steps"] == sum(backup)


def test_backup_kwargs_reach_the_backup_agent():
    """``backup_kwargs``: the backup agent is built with them (robust-pid's ``error_limit``
    here), and without them it is the registry's agent as before."""
    env = BlindGraspEnv(hand="HandModel1")
    f = GraspSafetyFilter(env, backup_kwargs={"error_limit": [0.01, 0.2]})
    assert f.filter.backup_policy.error_limit == (0.01, 0.2)
    assert GraspSafetyFilter(BlindGraspEnv(hand="HandModel1")).filter.backup_policy.error_limit \
        is None


def _centroid_drift(hand, seed, horizon_s, **filter_kw):
    """Zero torque through the filter: the largest ‖p̂_a − r_p‖ − ‖p̂_a − r_p‖(0) over the run
    (p̂_a the nominal fingertip centroid at the measured q, as the workspace row builds it),
    the smallest workspace barrier h the reports give (NaN without the row), the outcome."""
    from blindgrasp_gym.models.nominal import NominalHand

    env = gym.make(f"BlindGrasp/{hand}-SetPoint-v{VERSIONS[hand]}", randomize=True,
                   horizon_s=horizon_s)
    f = GraspSafetyFilter(env, **filter_kw)
    obs, _ = f.reset(seed=seed)
    base = env.unwrapped
    nom = NominalHand(base.hand)
    lay = base.obs_layout

    def dist(o):
        nom.update(o[lay["q"]], o[lay["qdot"]])
        return float(np.linalg.norm(nom.tip_positions().mean(axis=0) - o[lay["r"]][:3]))

    d0, drift, h_min = dist(obs), 0.0, np.inf
    m = env.action_space.shape[0]
    while True:
        obs, _, term, trunc, info = f.step(np.zeros(m))
        drift = max(drift, dist(obs) - d0)
        h = info["safety_filter"]["barriers"].get("workspace/centroid", (np.nan, np.nan))[0]
        h_min = min(h_min, h) if np.isfinite(h) else h_min
        if term or trunc:
            return drift, h_min, info["failure"]


def test_workspace_row_stops_the_grasp_drifting_under_zero_torque():
    """``workspace_radius`` d: under zero torque the default filter without the row lets the
    held object sink, the fingertips following it, far beyond d in a second on the real-scale
    Allegro; with the row the fingertip centroid stays within d of where it started (relative
    to the reference), and the row's own barrier h stays ≥ 0 up to the sampled-data error."""
    d = 0.003
    drift_off, h_off, _ = _centroid_drift("Allegro", 3003, 1.0, workspace_radius=None)
    assert drift_off > 3 * d and not np.isfinite(h_off)       # no row, no barrier value
    drift_on, h_on, failure = _centroid_drift("Allegro", 3003, 1.0, workspace_radius=d)
    assert failure is None
    assert drift_on < 1.05 * d
    assert h_on > -0.05 * d


def test_the_turned_pyramid_corrects_less_of_a_nominal_that_leans_on_friction():
    """The robust PID on the real-scale Allegro leans on more friction than a face of the
    μ̂ pyramid allows (docs/safety_filter.md §5): with each pyramid turned so that an edge lies
    along the touched force (``pyramid_align``, the default) the filter corrects less of its
    torque than with the pyramid as built, and keeps the grasp (2 s, tuning seeds)."""
    for seed in (100, 101):
        env = gym.make(f"BlindGrasp/Allegro-SetPoint-v{VERSIONS['Allegro']}", randomize=True,
                       horizon_s=2.0)
        ratio = {}
        for align in (True, False):
            r = run_episode(GraspSafetyFilter(env, pyramid_align=align),
                            make_agent("robust-pid", env), seed=seed, keep_trace=False)
            assert r.success, (seed, align, r.failure)
            ratio[align] = r.mean_correction / r.mean_nominal_torque
        assert ratio[True] < 0.85 * ratio[False], (seed, ratio)


def test_the_pyramid_turns_to_the_low_passed_touched_force():
    """``pyramid_align_s`` τ: the force the pyramids turn to is f̄ ← f̄ + (T_s/τ)(f − f̄) of the
    touched forces, f̄ = f at the first step; τ = 0 turns them to each step's own force."""
    env = BlindGraspEnv(hand="HandModel1")
    for tau in (0.1, 0.0):
        f = GraspSafetyFilter(env, pyramid_align_s=tau)
        flt = f.filter
        obs, _ = f.reset(seed=0)
        pol = make_agent("robust-pid", env)
        forces = []
        for _ in range(5):
            o = np.asarray(obs, dtype=float)
            forces.append(o[flt._iforce] * (o[flt._icontact] > 0.5)[:, None])
            obs, *_ = f.step(pol.predict(obs)[0])
        want = forces[0]
        k = min(1.0, flt.control_dt / tau) if tau > 0 else 1.0
        for x in forces[1:]:
            want = want + k * (x - want)
        np.testing.assert_allclose(flt._turn_force, want, rtol=1e-12, atol=1e-15)
        assert not np.allclose(forces[-1], forces[0])        # the forces did change
    f.reset(seed=0)
    assert f.filter._turn_force is None                       # a new episode starts afresh


def test_a_filter_variant_name_sets_those_settings_and_refuses_unknown_ones():
    """``bench_filter_robustness.py --filters robust+SETTING=VALUE[+...]``: a configuration with
    some settings changed, read as JSON values; a bad part or an unknown setting is refused
    with its name."""
    from blindgrasp_gym.experiments.robustness import _filter_kwargs, variant_settings

    assert variant_settings("robust+slip_margin=0.03+l_s=8+backup=null+pyramid_align=false") \
        == {"slip_margin": 0.03, "l_s": 8, "backup": None, "pyramid_align": False}
    assert _filter_kwargs("robust+slip_margin=0.03", "Allegro") == {"config": "robust",
                                                                     "slip_margin": 0.03}
    assert _filter_kwargs("thesis+nu=0.1", "Allegro") == {"config": "thesis", "nu": 0.1}
    with pytest.raises(ValueError, match="'slip' is not a safety-filter setting"):
        variant_settings("robust+slip=0.03")
    with pytest.raises(ValueError, match="is not SETTING=VALUE"):
        variant_settings("robust+slip_margin")
    env = BlindGraspEnv(hand="Allegro")
    flt = GraspSafetyFilter(env, **_filter_kwargs("robust+slip_margin=0.07", "Allegro")).filter
    assert flt.settings.slip_margin == 0.07 and flt.settings.pyramid_align
    with pytest.raises(ValueError, match="slip_margin"):
        GraspSafetyFilter(env, **_filter_kwargs("robust+slip_margin=-1", "Allegro"))


def test_the_relaxed_qp_is_set_up_with_the_filter_and_solves_as_a_fresh_solver(relaxed_qps):
    env = BlindGraspEnv(hand="Allegro", randomize=True)
    f = GraspSafetyFilter(env)                  # the default: relax on
    flt = f.filter
    # set up with the filter (a warm-up solve), not at its first relaxed step
    assert flt._relaxed_qp is not None and flt._relaxed_qp._daqp is not None
    assert GraspSafetyFilter(env, config="thesis").filter._relaxed_qp is None   # relax off
    caps = relaxed_qps(f, (1, 2))
    assert len(caps) >= 5
    real = flt._solve_relaxed
    assert flt._relaxed_soft                   # the default's form: DAQP's soft rows
    for A, b, u_nom, xl, xu in caps:
        flt._relaxed_qp.cold_start()           # as at every reset
        warmed = real(A, b, u_nom, xl, xu)
        kept = flt._relaxed_qp
        flt._relaxed_qp = flt._new_relaxed_qp()        # a fresh solver
        fresh = real(A, b, u_nom, xl, xu)
        flt._relaxed_qp = kept
        assert warmed.solved and fresh.solved
        np.testing.assert_array_equal(warmed.x, fresh.x)


@pytest.mark.parametrize("hand", ["HandModel1", "Allegro"])
def test_report_barriers_off_leaves_the_barrier_values_out_and_changes_nothing_else(hand):
    """``report_barriers=False``: the report's barriers are an empty dict (a vector env then
    batches ~50 entries fewer each step); the torques and every other report entry are the
    same bits as with them, over a closed loop of hostile torques."""
    env = BlindGraspEnv(hand=hand)
    obs, info = env.reset(seed=4)
    full, light = GraspSafetyFilter(env).filter, GraspSafetyFilter(env, report_barriers=False).filter
    for f in (full, light):
        f.reset(initial_torque=info["hold_torque"])
    rng = np.random.default_rng(0)
    u_max = float(env.u_max)
    for _ in range(120):
        u_nom = rng.uniform(-0.3, 0.3, env.action_space.shape) * u_max
        (u, r), (u_l, r_l) = full.solve(obs, u_nom), light.solve(obs, u_nom)
        np.testing.assert_array_equal(u_l, u)
        assert len(r["barriers"]) > 0 and r_l["barriers"] == {}
        assert set(r_l) == set(r)
        for k in r:
            if k not in ("barriers", "solve_time_s"):
                np.testing.assert_equal(r_l[k], r[k])
        obs, _, term, trunc, _ = env.step(u.astype(np.float32))
        if term or trunc:
            break


def test_training_leaves_the_barrier_values_out_unless_asked():
    from blindgrasp_gym.training import TrainConfig, make_env

    def barriers(cfg):
        env = make_env(cfg)()
        _, _, _, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        return info["safety_filter"]["barriers"]

    base = dict(env_kwargs={"horizon_s": 0.5}, safety_filter=True)
    assert barriers(TrainConfig(**base)) == {}
    assert len(barriers(TrainConfig(**base, filter_kwargs={"report_barriers": True}))) > 0


def test_the_relaxed_qp_follows_a_write_of_its_weights():
    """The relaxed QP's P is its solver's constant: writing ``relax`` (or the slip weight)
    after the filter is made sets the solver up again, so the solution is a fresh filter's with
    that weight, not the old P's."""
    env = BlindGraspEnv(hand="Allegro")
    env.reset(seed=0)
    f = GraspSafetyFilter(env).filter
    fresh = GraspSafetyFilter(env, relax=1e2).filter
    rng = np.random.default_rng(3)
    A = rng.normal(size=(f.rows, f.m))
    b = rng.uniform(0.5, 2.0, f.rows)            # rows no torque in the box meets at once
    u_nom = rng.uniform(-0.5, 0.5, f.m) * f.u_max
    before = f._solve_relaxed(A, b, u_nom, f._qp_xl, f._qp_xu).x
    f.settings.relax = 1e2
    after = f._solve_relaxed(A, b, u_nom, f._qp_xl, f._qp_xu).x
    want = fresh._solve_relaxed(A, b, u_nom, fresh._qp_xl, fresh._qp_xu).x
    np.testing.assert_array_equal(after, want)
    assert not np.allclose(before, after)
