"""The safety filter's moment observer (``moment_observer_s``): the object's weight acting off
the virtual frame, measured by touch and added to the blind model's w_e of (3.5).

The thesis's blind model puts the object's centre of mass at the virtual frame p_o, the
fingertips' centroid (6.104). A real object's is elsewhere (``randomize=True`` offsets it and
the grasp), so the torque that holds it still balances a moment (p_com − p_o) × m g that the
model does not have: the model turns the object, rolls the contacts and trims the torque
(docs/safety_filter.md §5). At rest the forces touch measures balance that weight, so
−Σ_i (p_c,i − p_o) × f_i measures the missing moment."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv
from blindgrasp_gym.wrappers import GraspSafetyFilter
from blindgrasp_gym.wrappers.grasp_model import grasp_dynamics
from blindgrasp_gym.wrappers.safety_filter import GraspConstraintFilter


def _touch(flt: GraspConstraintFilter, obs: np.ndarray):
    """(p_t, p_c, f): the fingertips' centres, touched points and forces, from obs alone."""
    o = np.asarray(obs, dtype=float)
    flt.nominal.update(o[flt._iq], o[flt._iqd])
    p_t = flt.nominal.tip_positions()
    R = flt.nominal.tip_rotations()
    p_c = p_t + np.einsum("nij,nj->ni", R, o[flt._ilocation])
    return p_t, p_c, o[flt._iforce]


@pytest.mark.parametrize("hand", ["HandModel1", "Allegro10x", "Allegro"])
def test_measured_moment_is_the_weights_moment_at_rest(hand):
    """At the settled grasp of a reset, on randomised objects (their centre of mass and the
    grasp offset), the measurement equals (p_com − p_o) × m g from the privileged truth: a sign
    error, the wrong origin or the wrong points each miss it by the moment's own size."""
    env = BlindGraspEnv(hand=hand, randomize=True)
    flt = GraspConstraintFilter(env)
    checked = 0
    for seed in range(6):
        obs, info = env.reset(seed=seed)
        if not bool(np.all(np.asarray(info["contact_found"]))):
            continue
        p_t, p_c, f = _touch(flt, obs)
        np.testing.assert_allclose(p_c, info["contact_points"], atol=1e-3 * hand_scale(env))
        meas = GraspConstraintFilter.measured_moment(p_t, p_c, f)
        p_o = p_t.mean(axis=0)
        true = np.cross(np.asarray(info["object_com"]) - p_o,
                        info["object_mass"] * flt.gravity)
        size = np.linalg.norm(true)
        assert size > 1e-3 * info["object_mass"] * np.linalg.norm(flt.gravity) * hand_scale(env)   # a moment to miss
        np.testing.assert_allclose(meas, true, atol=0.05 * size)
        checked += 1
    assert checked >= 4
    env.close()


def hand_scale(env) -> float:
    return float(env.hand.length_scale)


@pytest.mark.compiled
@pytest.mark.parametrize("hand", ["HandModel1", "Allegro"])
def test_compiled_rows_take_the_moment_as_the_reference_does(hand):
    """The compiled rows' measurement equals :meth:`measured_moment` to rounding, and with a
    non-zero estimate in the model both paths give the same rows, which differ from the rows
    without it."""
    env = BlindGraspEnv(hand=hand, randomize=True)
    f = GraspSafetyFilter(env, moment_observer_s=0.2)
    flt = f.filter
    assert flt.backend == "compiled", flt.backend_reason
    obs, _ = f.reset(seed=1)
    o = obs.astype(float)
    A0, b0, _ = flt.constraints(o)
    flt.object.moment[:] = (0.01, -0.02, 0.005)
    flt.object.moment *= env.hand.length_scale / 0.1
    A1, b1, _ = flt.constraints(o)
    m1 = flt._moment_meas.copy()
    A2, b2, _ = flt.constraints_reference(o)
    m2 = flt._moment_meas.copy()
    np.testing.assert_allclose(m1, m2, rtol=1e-12, atol=1e-15)    # (p_t: MuJoCo's, the twin's)
    assert m1[3] == m2[3] == 1.0                  # every finger touches, with a force
    p_t, p_c, forces = _touch(flt, o)
    np.testing.assert_allclose(m2[:3], GraspConstraintFilter.measured_moment(p_t, p_c, forces),
                               rtol=1e-12, atol=1e-15)
    for rows_of in (flt.constraints, flt.constraints_reference):   # a finger that lets go
        lifted = o.copy()
        lifted[flt._icontact[1]] = 0.0
        lifted[flt._iforce[1]] = 0.0
        rows_of(lifted)
        assert flt._moment_meas[3] == 0.0
    np.testing.assert_allclose(A1, A2, rtol=1e-9, atol=1e-9 * (1 + np.abs(A2).max()))
    np.testing.assert_allclose(b1, b2, rtol=1e-9, atol=1e-9 * (1 + np.abs(b2).max()))
    assert np.abs(b1 - b0).max() > 1e-3 * (1 + np.abs(b0).max())
    env.close()


def test_the_moment_enters_the_model_as_an_external_moment():
    """``BlindObjectModel.moment`` is w_e's moment in (3.5): the same maps as passing it as an
    external wrench, and not the maps without it."""
    env = BlindGraspEnv(hand="HandModel1", randomize=True)
    flt = GraspConstraintFilter(env)
    obs, _ = env.reset(seed=2)
    o = obs.astype(float)
    q, qd = o[flt._iq], o[flt._iqd]
    flt.nominal.update(q, qd)
    p_t, p_c, _ = _touch(flt, o)
    tau = np.array([0.02, -0.01, 0.03])
    with_moment = copy.deepcopy(flt.object)
    with_moment.moment = tau.copy()
    a = grasp_dynamics(flt.nominal, q, qd, p_c, with_moment, flt.gravity, flt.order)
    b = grasp_dynamics(flt.nominal, q, qd, p_c, flt.object, flt.gravity, flt.order,
                       external_wrench=np.concatenate([np.zeros(3), tau]))
    c = grasp_dynamics(flt.nominal, q, qd, p_c, flt.object, flt.gravity, flt.order)
    for x, y in ((a.f0, b.f0), (a.q0, b.q0), (a.x0, b.x0)):
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(a.F, c.F)          # affine in u: only the drift moves
    assert np.abs(a.x0[3:] - c.x0[3:]).max() > 1.0   # rad/s²: the moment turns the object
    env.close()


@pytest.mark.parametrize("hand", ["HandModel1", "Allegro10x", "Allegro"])
def test_with_the_measured_moment_the_model_holds_the_object_still(hand):
    """At the settled grasp of a reset, the torque that holds it (``info["hold_torque"]``)
    keeps the real object still. With the measured moment in w_e the blind model predicts
    an angular acceleration of the object at that torque nearer that 0 than the thesis's model
    does (its object's centre of mass at the fingertips' centroid) on most randomised objects.
    Measured on these seeds: the median ratio 0.1–0.2 on Hand Model 1, 0.5–0.6 on the Allegro
    layouts, where the model's other errors (its contact forces at u, the cuboid inertia)
    remain."""
    env = BlindGraspEnv(hand=hand, randomize=True)
    flt = GraspConstraintFilter(env)
    ratios = []
    for seed in range(6):
        obs, info = env.reset(seed=seed)
        if not bool(np.all(np.asarray(info["contact_found"]))):
            continue
        o = obs.astype(float)
        q, qd = o[flt._iq], o[flt._iqd]
        p_t, p_c, forces = _touch(flt, o)
        u = np.asarray(info["hold_torque"], dtype=float)
        thesis = grasp_dynamics(flt.nominal, q, qd, p_c, flt.object, flt.gravity, flt.order)
        observed_obj = copy.deepcopy(flt.object)
        observed_obj.moment = GraspConstraintFilter.measured_moment(p_t, p_c, forces)
        observed = grasp_dynamics(flt.nominal, q, qd, p_c, observed_obj, flt.gravity,
                                  flt.order)
        w_th = np.linalg.norm(thesis.X[3:] @ u + thesis.x0[3:])
        w_obs = np.linalg.norm(observed.X[3:] @ u + observed.x0[3:])
        ratios.append(w_obs / w_th)
    assert len(ratios) >= 4
    assert np.median(ratios) < 0.75, ratios
    env.close()


def test_observer_state_and_settings():
    """Validated, zero at each reset, moved only while every fingertip touches, and kept within
    m̂ ‖g‖ × half the guessed cuboid's diagonal."""
    env = BlindGraspEnv(hand="HandModel1", randomize=True)
    with pytest.raises(ValueError, match="moment_observer_s"):
        GraspSafetyFilter(env, moment_observer_s=-0.1)
    with pytest.raises(ValueError, match="moment_observer_s"):
        GraspSafetyFilter(env, moment_observer_s=float("nan"))
    assert GraspConstraintFilter(env, config="thesis").settings.moment_observer_s == 0.0
    f = GraspSafetyFilter(env, moment_observer_s=0.2)
    flt = f.filter
    obs, info = f.reset(seed=3)
    hold = np.asarray(info["hold_torque"], dtype=np.float32)
    np.testing.assert_array_equal(flt.object.moment, 0.0)
    obs, *_ = f.step(hold)                  # a measurement: the next step's estimate takes it
    np.testing.assert_array_equal(flt.object.moment, 0.0)
    first = flt._moment_last.copy()
    assert np.linalg.norm(first[:3]) > 0 and first[3] == 1.0
    obs, *_ = f.step(hold)
    np.testing.assert_allclose(flt.object.moment, (flt.control_dt / 0.2) * first[:3],
                               rtol=1e-12)
    lifted = obs.astype(float)
    lifted[flt._icontact[0]] = 0.0               # a fingertip out of touch: no measurement
    lifted[flt._iforce[0]] = 0.0                 # (touch memory keeps its rows, not a force)
    flt.solve(lifted, hold)                      # (takes the last step's, not its own)
    after = flt.object.moment.copy()
    flt.solve(lifted, hold)
    np.testing.assert_array_equal(flt.object.moment, after)
    flt._moment_last[:] = (1e3, 0.0, 0.0, 1.0)   # far beyond any centre of mass
    flt._observe_moment()
    cap = flt.object.mass * np.linalg.norm(flt.gravity) * 0.5 * np.linalg.norm(flt.object.size)
    assert np.linalg.norm(flt.object.moment) == pytest.approx(cap, rel=1e-3)
    f.reset(seed=3)
    np.testing.assert_array_equal(flt.object.moment, 0.0)
    env.close()
