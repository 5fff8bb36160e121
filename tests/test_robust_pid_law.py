"""The robust PID law's compiled twin (``blindgrasp_gym._robust_pid``) against its reference
(:meth:`RobustPIDPolicy._law`, what ``act`` runs), and the safety filter's backup on it.

``act_from_terms`` takes the nominal hand's fingertip centres and Jacobians from the caller
(the filter's own terms of the step); with ``compiled=False`` it is the reference on them,
which gives ``act``'s bits, and compiled the same torque to rounding (a Cholesky solve where
the reference uses LU)."""

from __future__ import annotations

import numpy as np
import pytest

import blindgrasp_gym  # noqa: F401
from blindgrasp_gym.agents import make_agent, robust_pid
from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv
from blindgrasp_gym.wrappers import GraspSafetyFilter

needs_kernel = pytest.mark.skipif(robust_pid.compiled() is None,
                                  reason="blindgrasp_gym._robust_pid is not built")

#: the law's options the kernel takes, one closed loop each
OPTIONS = {
    "default": {},
    "error_limit": {"error_limit": (0.004, 0.02)},
    "tolerance": {"integral_tol": 0.004},
    "inside_tolerance": {"integral_tol": 1.0, "dither": (0.01, 150.0, 0.002)},
    "tolerances": {"integral_tol": np.array([0.002, 0.002, 0.002, 0.03, 0.03, 0.03])},
    "integral_limit": {"integral_limit": 1e-4},
    "mass_guess": {"object_mass_guess": 0.1},
    "dither": {"dither": (0.01, 150.0, 0.002), "integral_tol": 0.004},
    "gains": {"K_p": [50, 60, 70, 1, 2, 3], "K_i": 5.0, "K_d": 3.0, "k_f": 4.0},
}


def _loop(hand, kwargs, steps=120, seed=5):
    """Observations of a closed loop under the law with small random torques added (so the
    integrator, the tolerances and the limits see a moving state), from a randomised reset."""
    env = BlindGraspEnv(hand=hand, randomize=True)
    obs, _ = env.reset(seed=seed)
    drive = make_agent("robust-pid", env, **kwargs)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        out.append(obs.copy())
        u = drive.act(obs) + rng.uniform(-0.01, 0.01, env.action_space.shape) * env.u_max
        obs, _, term, trunc, _ = env.step(u.astype(np.float32))
        if term or trunc:
            break
    return env, out


@needs_kernel
@pytest.mark.parametrize("option", list(OPTIONS))
@pytest.mark.parametrize("hand", ["HandModel1", "Allegro10x", "Allegro"])
def test_compiled_law_is_the_reference_to_rounding(hand, option):
    kwargs = OPTIONS[option]
    env, obss = _loop(hand, kwargs)
    assert len(obss) >= 20
    ref, twin, same = (make_agent("robust-pid", env, **kwargs) for _ in range(3))
    for k, obs in enumerate(obss):
        u_ref = ref.act(obs)
        p_t, J = ref.nominal.tip_positions(), ref.nominal.tip_jacobians()   # at obs's q
        u_twin = twin.act_from_terms(obs, p_t, J)
        u_same = same.act_from_terms(obs, p_t, J, compiled=False)
        scale = max(1e-9, float(np.max(np.abs(u_ref))))
        np.testing.assert_allclose(u_twin, u_ref, rtol=0, atol=1e-10 * scale, err_msg=f"step {k}")
        np.testing.assert_array_equal(u_same, u_ref)
        np.testing.assert_allclose(twin.integral, ref.integral, rtol=0, atol=1e-13)
        assert twin.k == ref.k
    # both branches of the tolerance: inside it the integrator (and the dither) never ran
    assert bool(np.any(ref.integral != 0)) is (option != "inside_tolerance")


@needs_kernel
def test_a_gain_set_anew_reaches_the_compiled_law():
    env, obss = _loop("Allegro", {}, steps=10)
    ref, twin = make_agent("robust-pid", env), make_agent("robust-pid", env)
    obs = obss[-1]
    ref.act(obs)
    p_t, J = ref.nominal.tip_positions(), ref.nominal.tip_jacobians()
    twin.act_from_terms(obs, p_t, J)
    ref.reset()
    twin.reset()
    ref.K_p = 3.0 * ref.K_p
    twin.K_p = 3.0 * twin.K_p
    ref.k_f = twin.k_f = 2.0 * ref.k_f
    np.testing.assert_allclose(twin.act_from_terms(obs, p_t, J), ref.act(obs), rtol=0,
                               atol=1e-10 * env.u_max)


def test_act_from_terms_refuses_the_variants_that_read_their_own_model():
    env = BlindGraspEnv(hand="Allegro", tactile=True)
    obs, _ = env.reset(seed=0)
    for kwargs, word in (({"tactile": True}, "tactile"),
                         ({"gravity_compensation": True}, "gravity_compensation")):
        pol = make_agent("robust-pid", env, **kwargs)
        assert word in pol.terms_supported()
        pol.act(obs)
        with pytest.raises(ValueError, match=f"{word}=True .*call act"):
            pol.act_from_terms(obs, pol.nominal.tip_positions(), pol.nominal.tip_jacobians())


@needs_kernel
def test_a_degenerate_grasp_raises_linalg_error():
    """Three fingertips on one point: no task frame, P^T G of rank < 6; the compiled law
    raises (the filter's backup then keeps the policy's torque) and leaves its integrator."""
    env, obss = _loop("Allegro", {}, steps=3)
    pol = make_agent("robust-pid", env)
    p_t = np.zeros((3, 3))
    J = np.zeros((3, 3, 16))
    before = pol.integral.copy()
    with pytest.raises(np.linalg.LinAlgError):
        pol.act_from_terms(obss[0], p_t, J)
    np.testing.assert_array_equal(pol.integral, before)


@needs_kernel
@pytest.mark.parametrize("hand", ["Allegro10x", "Allegro"])
def test_the_filter_backup_runs_on_its_own_terms_and_gives_the_agents_torque(hand, monkeypatch):
    """The default filter's backup (the robust PID) takes the filter's nominal terms of the
    step and the compiled law; the same hostile closed loop with the backup on its own act
    (``_backup_takes_terms`` False) gives the same torques within 1e-9 u_max, with the same
    backup steps, on the steps before the two loops part (the robust filter's state carries
    rounding, docs/safety_filter.md)."""
    def run(terms):
        env = BlindGraspEnv(hand=hand, randomize=True)
        f = GraspSafetyFilter(env)
        flt = f.filter
        assert flt._backup_takes_terms(flt.backup_policy)
        if not terms:
            monkeypatch.setattr(flt, "_backup_takes_terms", lambda pol: False)
        policy = make_agent("push-away", env)
        obs, _ = f.reset(seed=2)
        policy.reset()
        us, backups = [], []
        for _ in range(250):
            obs, _, term, trunc, info = f.step(policy.act(obs))
            rep = info["safety_filter"]
            us.append(rep["u"])
            backups.append(bool(rep.get("backup")))
            if term or trunc:
                break
        return np.array(us), np.array(backups), env.u_max
    u_a, b_a, u_max = run(True)
    u_b, b_b, _ = run(False)
    n = min(len(u_a), len(u_b))
    assert b_a[:n].sum() >= 5, "no backup steps to compare"
    diff = np.max(np.abs(u_a[:n] - u_b[:n]), axis=1)
    parted = np.flatnonzero(diff > 1e-9 * u_max)
    stop = parted[0] if parted.size else n
    assert stop >= 50, (stop, diff[:stop + 1])
    np.testing.assert_array_equal(b_a[:stop], b_b[:stop])
    assert b_a[:stop].sum() >= 5


@needs_kernel
def test_the_backup_keeps_its_own_act_where_the_terms_are_not_its_own():
    env = BlindGraspEnv(hand="Allegro")
    for kwargs, expect in (({}, True), ({"backup_kwargs": {"gravity_compensation": True}}, False)):
        flt = GraspSafetyFilter(env, **kwargs).filter
        assert flt._backup_takes_terms(flt.backup_policy) is expect
    flt = GraspSafetyFilter(env).filter
    flt.nominal_twin = False            # MuJoCo's calls: the backup keeps its own, same bits
    assert not flt._backup_takes_terms(flt.backup_policy)
