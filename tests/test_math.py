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


def _frame_points(rng):
    while True:
        P = rng.uniform(-1, 1, (3, 3))
        if np.linalg.norm(np.cross(P[2] - P[0], P[1] - P[0])) > 0.1 and \
                np.linalg.norm(P[0] - P[1]) > 0.1:
            g = euler_xyz(virtual_frame_rotation(*P))
            if abs(g[1]) < 1.2:
                return P


def test_task_state_rate_by_finite_differences():
    from blindgrasp_gym.grasp.task_frame import task_state_rate
    rng = np.random.default_rng(0)
    R0 = rotation_from_euler_xyz(np.array([0.2, 0.1, -0.4]))
    h = 1e-6
    for _ in range(50):
        P = _frame_points(rng)
        V = rng.standard_normal((3, 3))
        fd = (task_state(P + h * V, R0) - task_state(P - h * V, R0)) / (2 * h)
        np.testing.assert_allclose(task_state_rate(P, V, R0), fd, atol=1e-6)


def test_angular_velocity_and_S_by_finite_differences():
    from blindgrasp_gym.grasp.task_frame import (euler_rate_matrix,
                                                 virtual_frame_angular_velocity)
    rng = np.random.default_rng(1)
    h = 1e-6
    for _ in range(50):
        P = _frame_points(rng)
        V = rng.standard_normal((3, 3))
        R = virtual_frame_rotation(*P)
        dR = (virtual_frame_rotation(*(P + h * V)) - virtual_frame_rotation(*(P - h * V))) / (2 * h)
        W = dR @ R.T
        w_fd = np.array([W[2, 1], W[0, 2], W[1, 0]])
        np.testing.assert_allclose(virtual_frame_angular_velocity(P, V), w_fd, atol=1e-6)
        g = rng.uniform(-1, 1, 3)
        dg = rng.standard_normal(3)
        dRg = (rotation_from_euler_xyz(g + h * dg) - rotation_from_euler_xyz(g - h * dg)) / (2 * h)
        Wg = dRg @ rotation_from_euler_xyz(g).T
        np.testing.assert_allclose(euler_rate_matrix(g) @ dg, [Wg[2, 1], Wg[0, 2], Wg[1, 0]],
                                   atol=1e-6)


def test_grasp_map_and_gains():
    from blindgrasp_gym.grasp.gains import pid_gains
    from blindgrasp_gym.grasp.grasp_map import grasp_map
    rng = np.random.default_rng(2)
    p = rng.standard_normal((3, 3))
    c = rng.standard_normal(3)
    f = rng.standard_normal((3, 3))
    w = grasp_map(p, c) @ f.ravel()
    np.testing.assert_allclose(w[:3], f.sum(axis=0))
    np.testing.assert_allclose(w[3:], sum(np.cross(p[i] - c, f[i]) for i in range(3)))
    Kp, Ki, Kd = pid_gains(0.02, 1.0, 2.5, 0.0005)  # §4.4.1
    np.testing.assert_allclose(np.diag(Kp), 100.02)
    np.testing.assert_allclose(np.diag(Ki), 40.0)
    np.testing.assert_allclose(np.diag(Kd), 40.05)
    Kp, Ki, Kd = pid_gains(0.02, 1.0, 2.5, 0.005)   # table 5.1
    np.testing.assert_allclose([Kp[0, 0], Ki[0, 0], Kd[0, 0]], [10.02, 4.0, 4.05])


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 10_000))
def test_axis_jacobians_give_the_axis_rates(seed):
    """The closed-form J_ρx, J_ρy of (6.121) times the point velocities equal the axis rates of
    (4.11) (which are linear in the velocities), and a finite difference of the axes."""
    from blindgrasp_gym.grasp.task_frame import (virtual_frame_axis_jacobians,
                                                 virtual_frame_axis_rates,
                                                 virtual_frame_rotation)
    rng = np.random.default_rng(seed)
    p = rng.normal(0, 0.1, (3, 3))
    v = rng.normal(0, 1.0, (3, 3))
    Jx, Jy = virtual_frame_axis_jacobians(p)
    drx, dry, _ = virtual_frame_axis_rates(p, v)
    scale = 1.0 + np.abs(drx).max() + np.abs(dry).max()
    np.testing.assert_allclose(sum(Jx[i] @ v[i] for i in range(3)), drx, atol=1e-10 * scale)
    np.testing.assert_allclose(sum(Jy[i] @ v[i] for i in range(3)), dry, atol=1e-10 * scale)
    h = 1e-7
    R1, R0 = virtual_frame_rotation(*(p + h * v)), virtual_frame_rotation(*(p - h * v))
    np.testing.assert_allclose((R1[:, 0] - R0[:, 0]) / (2 * h), drx, atol=1e-5 * scale)
