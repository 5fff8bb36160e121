"""The safety filter's small compiled helpers (``blindgrasp_gym/_cbf_rows.c``) against the NumPy
expressions they stand for, bit for bit: the touched forces of the error envelope, the mass
observer's summed force, the skip test's comparisons, the rows built from MuJoCo's site
arrays against the rows built from the fingertips' own, the step's touch memory, envelope and
mass observer in one call against the reference methods, the rows in either layout, and the
parameters packed again after a write to the settings."""

import numpy as np
import pytest

from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv
from blindgrasp_gym.wrappers.safety_filter import GraspConstraintFilter

pytestmark = pytest.mark.compiled


@pytest.fixture(scope="module")
def flt():
    f = GraspConstraintFilter(BlindGraspEnv(hand="Allegro"))
    assert f._robust is not None and f._rows is not None
    return f


def _observations(flt, count=50):
    rng = np.random.default_rng(0)
    size = len(flt._robust.o_rows)
    for k in range(count):
        obs = rng.standard_normal(size) * 10.0 ** rng.integers(-3, 3)
        obs[flt._icontact] = rng.choice([0.0, 1.0, 0.5, 0.51], flt.n) if k % 3 else 1.0
        if k % 7 == 0:
            obs[flt._iforce[0, 0]] = -0.0
        yield obs


def test_touch_forces_and_force_sum_are_numpys(flt):
    r = flt._robust
    for obs in _observations(flt):
        want = obs[flt._iforce] * (obs[flt._icontact] > 0.5)[:, None]
        np.testing.assert_array_equal(r.touch_forces(obs), want)
        assert np.signbit(r.touch_forces(obs)).tolist() == np.signbit(want).tolist()
        total = r.force_sum(obs)
        if bool(np.all(obs[flt._icontact] > 0.5)):
            want_sum = obs[flt._iforce].sum(axis=0)
            assert total is not None and total.tobytes() == want_sum.tobytes()
        else:
            assert total is None


def test_the_low_passed_turn_force_is_numpys(flt):
    """``pyramid_align_s``: the compiled f̄ ← f̄ + k (f − f̄) into the filter's own array is the
    reference's ``prev + k * (f - prev)``, bit for bit (signed zeros too), and without k it
    writes this step's touched forces."""
    r = flt._robust
    prev = np.zeros((flt.n, 3))
    want = prev.copy()
    for k, obs in enumerate(_observations(flt)):
        f = obs[flt._iforce] * (obs[flt._icontact] > 0.5)[:, None]
        if k % 10 == 0:
            r.turn_force(obs, prev, None)
            want = f
        else:
            gain = (0.03, 1.0, 0.5)[k % 3]
            r.turn_force(obs, prev, gain)
            want = want + gain * (f - want)
        assert prev.tobytes() == want.tobytes()
    with pytest.raises(TypeError):
        r.turn_force(obs, prev, "fast")


def test_all_ge_is_numpys_all(flt):
    ge = flt._robust.all_ge
    rng = np.random.default_rng(1)
    for _ in range(200):
        x, lo = rng.standard_normal(16), rng.standard_normal(16)
        if rng.random() < 0.5:
            lo = np.minimum(lo, x)
        if rng.random() < 0.1:
            x[rng.integers(16)] = np.nan
        assert ge(x, lo) is bool(np.all(x >= lo))
    with pytest.raises(ValueError):
        ge(np.zeros(3), np.zeros(4))


def test_rows_from_mujocos_site_arrays_are_the_rows_from_the_fingertips(flt):
    """``CompiledRows.build`` with ``sites`` (what the filter passes: every site's position and
    rotation, the bias force and the gravity torque) gives the bits of the same call with the
    fingertips' own positions, rotations and C q̇."""
    env = BlindGraspEnv(hand="Allegro")
    obs, _ = env.reset(seed=4)
    o = np.asarray(obs, dtype=float)
    q, qd = o[flt._sq], o[flt._sqd] + 0.3
    xpos, xmat, sites, Jp, Jr, dJp, dJr, Minv, bias, grav = flt._nominal_terms(q, qd)
    ids = sites.astype(int)
    n = flt.n
    g = o[flt._igather]
    args = (flt._rows.params(), q, qd, g[:n], g[n:4 * n].reshape(n, 3),
            g[4 * n:7 * n].reshape(n, 3), g[7 * n:9 * n].reshape(n, 2))
    at_sites = flt._rows.build(*args, xpos, xmat, Jp, Jr, dJp, dJr, Minv, bias, sites, grav)
    own = flt._rows.build(*args, xpos[ids], xmat[ids].reshape(n, 3, 3), Jp, Jr, dJp, dJr,
                          Minv, bias - grav)
    for a, b in zip(at_sites, own):
        assert a.tobytes() == b.tobytes()
    with pytest.raises(ValueError, match="site id"):
        flt._rows.build(*args, xpos, xmat, Jp, Jr, dJp, dJr, Minv, bias,
                        np.full(n, float(len(xpos))), grav)


def _random_state(flt, rng):
    n, ls = flt.n, flt.settings.l_s
    return dict(E=rng.random(n) * 0.1, lost=rng.choice([0.0, 0.05, 0.2, np.inf], n),
                trows=rng.standard_normal((n, flt._itouchrow.shape[1])),
                pred=rng.standard_normal((n, ls)), on=rng.random(n) < 0.7,
                frames=rng.standard_normal((n, 3, 3)), mass=float(rng.uniform(0.05, 0.5)))


def test_pre_step_is_the_reference_touch_memory_envelope_and_mass_observer(flt):
    """``robust_pre_step`` (touch memory, the error envelope with its L f formed in C, the mass
    observer) against the NumPy reference methods from the same state, bit for bit."""
    env = BlindGraspEnv(hand="Allegro")
    ref = GraspConstraintFilter(env)
    ref._robust = None
    rng = np.random.default_rng(2)
    for k, obs in enumerate(_observations(flt, 60)):
        st = _random_state(flt, rng)
        for f in (flt, ref):
            f.reset()
            f.error_envelope, f._lost_s = st["E"].copy(), st["lost"].copy()
            f._touch_rows = st["trows"].copy()
            f._pred_rows = None if k % 5 == 0 else st["pred"].copy()
            f._pred_on, f._pred_frames = st["on"].copy(), st["frames"].copy()
            f.object.mass = st["mass"]
        flt._step_plan()
        (o_rows, remembered), touch = flt._robust_pre(obs)
        o_ref, rem_ref = ref._remember_touch(obs)
        ref._observe_mass(obs)
        ref._update_error_envelope(obs)
        assert o_rows.tobytes() == o_ref.tobytes()
        assert (remembered if remembered is not None else np.zeros(flt.n, bool)).tolist() \
            == rem_ref.tolist()
        assert touch.tolist() == (obs[flt._icontact] > 0.5).tolist()
        for a, b in ((flt.error_envelope, ref.error_envelope), (flt._lost_s, ref._lost_s),
                     (flt._touch_rows, ref._touch_rows)):
            assert a.tobytes() == b.tobytes()
        assert flt.object.mass == ref.object.mass


@pytest.mark.parametrize("which", ["icontact", "itouchrow", "iforce"])
@pytest.mark.parametrize("bad", [-1.0, 1e9, float("nan")])
def test_touch_memory_refuses_an_observation_index_out_of_range(flt, which, bad):
    """Both compiled entry points of touch memory (``robust_pre``, ``robust_pre_step``) check
    every observation index they read (NaN too) and raise an IndexError naming themselves,
    rather than read past the observation."""
    r = flt._robust
    obs = next(_observations(flt, 1))
    saved = {k: getattr(r, k).copy() for k in ("icontact", "itouchrow", "iforce")}
    try:
        getattr(r, which)[1] = bad
        n, ls = flt.n, r.l_s
        E, lost = np.zeros(n), np.zeros(n)
        trows = np.zeros(n * r.width)
        on = np.zeros(n, dtype=bool)
        step_params = np.array([0.003, 0.1, 0.99, 0.0, 0.0, -9.81, 96.2, 0.1, 0.05])
        with pytest.raises(IndexError, match="robust_pre_step: index out of range"):
            r.pre_step(obs, (1, 1, 0, 1), step_params, flt.Lambda[:ls, :3].copy(), trows, lost,
                       E, None, None, on, 0.05)
        if which != "iforce":           # robust_pre reads no force
            with pytest.raises(IndexError, match="robust_pre: index out of range"):
                r.pre(obs, True, True, 0.003, 0.1, 0.99, trows, lost, E, None, None, on)
    finally:
        for k, v in saved.items():
            getattr(r, k)[:] = v


def test_rows_in_either_layout_are_the_same_numbers(flt):
    """The rows kernel writes A row by row for DAQP (``row_major``) or by columns for PIQP:
    the same bits either way."""
    env = BlindGraspEnv(hand="Allegro")
    obs, _ = env.reset(seed=5)
    o = np.asarray(obs, dtype=float)
    rows = flt._rows
    assert rows.row_major                  # the default solver is DAQP
    out = []
    for row_major in (True, False):
        rows.row_major = row_major
        try:
            A, b, _ = flt.constraints(o)
        finally:
            rows.row_major = True
        assert A.flags.c_contiguous == row_major and A.flags.f_contiguous != row_major
        out.append((np.ascontiguousarray(A).tobytes(), b.tobytes(), flt._H.tobytes(),
                    flt._B.tobytes()))
    assert out[0] == out[1]


def test_a_write_to_the_settings_repacks_what_the_step_packs(flt):
    """The kernels' parameters are packed once and again after any write to the settings or
    to a class-K function (in place included), not on every step."""
    s = flt.settings
    p = flt._rows.params()
    assert flt._rows.params() is p                     # kept
    nu, k2 = s.nu, s.alpha2.k
    try:
        s.nu = nu + 0.5
        assert flt._rows.params()[13] == nu + 0.5
        s.alpha2.k = k2 + 1.0                          # in place
        assert flt._rows.params()[17] == k2 + 1.0
        flt.object.mass = 0.123                        # the mass: every call
        assert flt._rows.params()[0] == 0.123
    finally:
        s.nu, s.alpha2.k = nu, k2
    assert flt._rows.params()[13] == nu and flt._rows.params()[17] == k2


def test_the_gravity_free_nominal_model_gives_c_qdot(flt):
    """The robust filter's own nominal model has no gravity, so its bias force is C q̇: the
    bias force less the gravity torque of the model with gravity, to rounding. The thesis
    configuration keeps gravity (and the two passes), for its bits."""
    from blindgrasp_gym.models.nominal import NominalHand
    env = BlindGraspEnv(hand="Allegro")
    obs, _ = env.reset(seed=4)
    o = np.asarray(obs, dtype=float)
    q, qd = o[flt._sq], o[flt._sqd] + 0.3
    assert flt._gravity_free and not flt.nominal.model.opt.gravity.any()
    bias = flt._nominal_terms(q, qd)[8].copy()
    ref = NominalHand(flt.hand, options=env.unwrapped.options)
    ref.update(q, qd)
    want = ref.coriolis_torque()
    np.testing.assert_allclose(bias, want, rtol=0, atol=1e-12 * (1.0 + np.abs(want).max()))
    thesis = GraspConstraintFilter(env, config="thesis")
    assert not thesis._gravity_free and thesis.nominal.model.opt.gravity.any()


def test_workspace_row_is_the_references_in_either_layout_and_at_the_reference():
    """``workspace_row`` (the compiled twin of ``_with_workspace``) against the NumPy reference,
    bit for bit, on random joint states, rows in the DAQP (C-ordered) and PIQP (Fortran-ordered)
    layouts, with and without a moving reference, its state (d, r_p last step) updated alike,
    and the degenerate case of a centroid on the reference."""
    env = BlindGraspEnv(hand="Allegro")
    flt = GraspConstraintFilter(env, workspace_radius=0.01)
    assert flt.n_workspace == 1 and flt._robust is not None
    obs, _ = env.reset(seed=4)
    obs = np.asarray(obs, dtype=float)
    rng = np.random.default_rng(7)
    m = flt.m
    st_fast, st_ref = flt._ws_state.copy(), flt._ws_state.copy()
    for k in range(40):
        o = obs.copy()
        o[flt._iq] += 0.05 * rng.standard_normal(m)
        o[flt._iqd] = rng.standard_normal(m)
        if k % 4 == 1:
            o[flt._ir[:3]] += 0.002 * rng.standard_normal(3)
        A = rng.standard_normal((flt.n_core, m))
        if k % 2:
            A = np.asfortranarray(A)
        b = rng.standard_normal(flt.n_core)
        q0, bias = rng.standard_normal(m), rng.standard_normal(m) * (k % 3 != 0)
        out = []
        for fast, st in ((True, st_fast), (False, st_ref)):
            flt._ws_state = st
            flt._nominal_terms(o[flt._iq], o[flt._iqd])
            A2, b2 = flt._with_workspace(A, b, o, q0, bias, fast)
            out.append((A2, b2, flt._ws_hB))
        (Af, bf, hf), (Ar, br, hr) = out
        assert Af.tobytes() == Ar.tobytes() and bf.tobytes() == br.tobytes()
        np.testing.assert_array_equal(np.array(hf), np.array(hr))
        assert st_fast.tobytes() == st_ref.tobytes()
        assert not np.array_equal(Af[-1], 0.0)
    # the centroid on the reference: no direction, the row is 0 ≥ −1 on both paths
    flt._nominal_terms(o[flt._iq], o[flt._iqd])
    tips = flt._nt_last[0][flt.nominal.site_ids]
    o[flt._ir[:3]] = tips.sum(axis=0) / flt.n
    for fast in (True, False):
        flt._nominal_terms(o[flt._iq], o[flt._iqd])
        A2, b2 = flt._with_workspace(A, b, o, q0, bias, fast)
        assert abs(flt._ws_hB[0] - flt._ws_state[0]) < 1e-12     # h = d − ‖e‖, ‖e‖ ≈ 0
        assert not A2[-1].any() and b2[-1] == -1.0 and np.isnan(flt._ws_hB[1])


def test_align_frames_is_the_references_turn_bit_for_bit(flt):
    """``align_frames`` (the robust path's turned contact frames) and the rows kernel's turned
    pyramid against :func:`~blindgrasp_gym.grasp.friction.aligned_frames`: the same bits, on
    random normals and forces (zero, tiny, huge and non-finite ones among them)."""
    from blindgrasp_gym.grasp.friction import aligned_frames, contact_frames

    rng = np.random.default_rng(3)
    r, n = flt._robust, flt.n
    for k in range(200):
        normals = rng.standard_normal((n, 3))
        forces = rng.standard_normal((n, 3)) * 10.0 ** rng.integers(-300, 300, (n, 1))
        if k % 5 == 0:
            forces[0] = 0.0
        if k % 7 == 0:
            forces[1, 0] = [np.nan, np.inf, -np.inf][k % 3]
        touch = rng.random(n) > 0.3
        frames = contact_frames(normals)
        with np.errstate(invalid="ignore"):      # inf × a finger that does not touch
            want = aligned_frames(frames, forces * touch[:, None], 4)
        got = frames.copy()
        r.align(flt._turn, got, forces, touch)
        np.testing.assert_array_equal(got, want)
