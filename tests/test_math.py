import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from blindgrasp_gym.grasp.task_frame import (euler_xyz, rotation_from_euler_xyz, task_state,
                                             task_state_floats, virtual_frame_rotation)
from blindgrasp_gym.envs.tasks import make_task

pts = st.lists(st.floats(-1, 1), min_size=9, max_size=9)


@given(p=pts)
@settings(max_examples=200, deadline=None)
def test_task_state_matches_rotation_and_euler(p):
    P = np.array(p).reshape(3, 3)
    n = np.cross(P[2] - P[0], P[1] - P[0])
    if np.linalg.norm(n) < 1e-3 or np.linalg.norm(P[0] - P[1]) < 1e-3:
        return
    R = virtual_frame_rotation(*P)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0
    g = euler_xyz(R)
    if abs(abs(g[1]) - np.pi / 2) < 1e-3:
        return
    x = task_state(P)
    np.testing.assert_allclose(x[:3], P.mean(axis=0), atol=1e-12)
    np.testing.assert_allclose(x[3:], g, atol=1e-9)
    R0 = rotation_from_euler_xyz(np.array([0.3, -0.2, 1.0]))
    x0 = task_state_floats(*P.tolist(), R0.tolist())
    np.testing.assert_allclose(rotation_from_euler_xyz(np.array(x0[3:])), R0.T @ R, atol=1e-8)


@given(g=st.tuples(st.floats(-3, 3), st.floats(-1.5, 1.5), st.floats(-3, 3)))
@settings(max_examples=200, deadline=None)
def test_euler_round_trip(g):
    R = rotation_from_euler_xyz(np.array(g))
    np.testing.assert_allclose(rotation_from_euler_xyz(euler_xyz(R)), R, atol=1e-9)


def test_task_references_derivatives_by_finite_differences():
    h = 1e-5
    for name in ("trajectory", "twist_and_pull"):
        task = make_task(name, 1.0)
        task.reset(np.zeros(6), np.random.default_rng(0))
        for t in (0.0, 0.7, 3.1, 9.4):
            r_m, dr_m, _ = task.reference(t - h)
            r_p, dr_p, _ = task.reference(t + h)
            _, dr, ddr = task.reference(t)
            np.testing.assert_allclose((r_p - r_m) / (2 * h), dr, atol=1e-6)
            np.testing.assert_allclose((dr_p - dr_m) / (2 * h), ddr, atol=1e-5)
