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


def _episode(hand, agent, seed, steps, reference, **settings):
    env = BlindGraspEnv(hand=hand, randomize=True)
    f = GraspSafetyFilter(env, **settings)
    if reference:
        f.filter._robust = None               # the NumPy reference methods
    policy = make_agent(agent, env)
    obs, _ = f.reset(seed=seed)
    policy.reset()
    us, reps = [], []
    for _ in range(steps):
        obs, _, term, trunc, info = f.step(policy.act(obs))
        rep = info["safety_filter"]
        us.append(rep["u"])
        reps.append((rep["fallback"], rep.get("relaxed"), rep.get("backup"), rep["active"],
                     repr(sorted(rep["barriers"].items()))))
        if term or trunc:
            break
    flt = f.filter
    state = [flt.error_envelope, flt.joint_bias, flt._xi_rate, np.array([flt.object.mass]),
             flt.rolling_bias]
    return np.array(us), reps, state, dict(flt.stats, time_s=0)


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
