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
    f = GraspSafetyFilter(env)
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
    f = GraspSafetyFilter(env, eps=1e6)     # no torque can squeeze this hard: infeasible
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
