import numpy as np
import pytest

from blindgrasp_gym.agents import make_agent
from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv
from blindgrasp_gym.evaluation import run_episode
from blindgrasp_gym.qp import DenseQP


def _gfo_steps(steps=30, **kw):
    env = BlindGraspEnv(hand="HandModel1", task="disturbance")
    pol = make_agent("gfo", env, **kw)
    obs, _ = env.reset(seed=0)
    pol.reset()
    for _ in range(steps):
        u, _ = pol.predict(obs)
        yield pol, u
        obs, *_ = env.step(u)


def test_gfo_qp_solution_is_feasible_and_satisfies_kkt():
    checked = 0
    for pol, u in _gfo_steps():
        res = pol.last
        assert res.solved, res.status
        P, c, A, b, G, lo, hi = pol.problem
        x = res.x
        tol = 1e-5 * (1 + np.abs(b).max())
        np.testing.assert_allclose(A @ x, b, atol=tol)                   # manipulation equality
        g = G @ x
        assert np.all(g >= lo - tol) and np.all(g <= hi + tol)          # pyramid and torques
        # Stationarity (PIQP's convention): P x + c + Aᵀ y + Gᵀ z = 0.
        np.testing.assert_allclose(P @ x + c + A.T @ res.y + G.T @ res.z, 0,
                                   atol=1e-5 * (1 + np.abs(P @ x).max()))
        # Complementarity and dual sign: z < 0 only on active lower bounds, z > 0 on upper.
        act = 1e-4 * (1 + np.abs(g))
        assert np.all((res.z > -1e-6) | (np.abs(g - lo) < act))
        assert np.all((res.z < 1e-6) | (np.abs(g - hi) < act))
        # The torque is the planned contact-force torque, within the limits.
        assert np.all(np.abs(u) <= pol.u_max + 1e-6)
        checked += 1
    assert checked == 30


def test_margin_is_enforced_and_conventional_has_none():
    pol, _ = next(iter(_gfo_steps(1, margin=0.3)))
    P, c, A, b, G, lo, hi = pol.problem
    nl = pol.l_s * pol.n
    assert np.all(G[:nl] @ pol.last.x >= 0.3 - 1e-6)
    env = BlindGraspEnv(hand="HandModel1")
    assert make_agent("conventional-gfo", env).margin == 0.0


def test_gfo_holds_under_the_step_disturbance():
    env = BlindGraspEnv(hand="HandModel1", task="disturbance", horizon_s=2.0)
    pol = make_agent("gfo", env)
    res = run_episode(env, pol, seed=0)
    assert res.success and pol.qp_failures == 0


def test_infeasible_qp_is_reported_not_used():
    qp = DenseQP(1, 0, 1)
    res = qp.solve(np.eye(1), np.zeros(1), np.zeros((0, 1)), np.zeros(0), np.ones((1, 1)),
                   np.array([2.0]), np.array([1.0]))
    assert not res.solved and res.x is None


def test_gfo_requires_tactile():
    with pytest.raises(ValueError, match="tactile"):
        make_agent("gfo", BlindGraspEnv(hand="HandModel1", tactile=False))
