import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from blindgrasp_gym.grasp.friction import (aligned_frames, contact_frame, contact_frames,
                                           effective_friction, friction_pyramid,
                                           inscribed_pyramid_coefficient, required_friction)


@given(mu=st.floats(0.1, 2.0), l_s=st.integers(3, 12),
       f=st.tuples(st.floats(-10, 10), st.floats(-10, 10), st.floats(0.0, 10)))
@settings(max_examples=300, deadline=None)
def test_force_inside_pyramid_is_inside_cone(mu, l_s, f):
    z = np.array(f)
    L = friction_pyramid(inscribed_pyramid_coefficient(mu, l_s), l_s)
    if np.all(L @ z > 0):
        assert np.hypot(z[0], z[1]) <= mu * z[2] + 1e-9


@given(mu=st.floats(0.1, 2.0), l_s=st.integers(3, 12), phi=st.floats(0, 2 * np.pi))
@settings(max_examples=300, deadline=None)
def test_cone_boundary_rays_are_not_inside_inscribed_pyramid(mu, l_s, phi):
    z = np.array([mu * np.cos(phi), mu * np.sin(phi), 1.0])
    L = friction_pyramid(inscribed_pyramid_coefficient(mu, l_s), l_s)
    assert np.min(L @ z) <= 1e-9


def test_pyramid_blocks_and_four_sided_value():
    assert inscribed_pyramid_coefficient(0.9, 4) == pytest.approx(0.9 * np.sqrt(2) / 2)
    L = friction_pyramid(0.64, 4, n=3)
    assert L.shape == (12, 9)
    np.testing.assert_array_equal(L[:4, 3:], 0)
    with pytest.raises(ValueError, match="faces"):
        friction_pyramid(0.5, 2)


def test_effective_friction():
    mu = effective_friction(0.9, 0.05)
    assert np.arctan(mu) == pytest.approx(np.arctan(0.9) - 0.05)
    assert effective_friction(0.9, 0.0) == pytest.approx(0.9)
    with pytest.raises(ValueError, match="Assumption 5.11"):
        effective_friction(0.5, 1.0)


def test_contact_frame_and_required_friction_agree():
    rng = np.random.default_rng(0)
    for _ in range(100):
        n = rng.standard_normal(3)
        n /= np.linalg.norm(n)
        R = contact_frame(n)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(R[:, 2], n)
        z = np.array([*rng.uniform(-1, 1, 2), rng.uniform(0.1, 2)])
        f = R @ z
        assert required_friction(f[None], n[None])[0] == pytest.approx(np.hypot(z[0], z[1]) / z[2])


def test_batched_contact_frames_equal_the_single_ones():
    from blindgrasp_gym.grasp.friction import contact_frames
    rng = np.random.default_rng(0)
    N = rng.standard_normal((50, 3))
    N[:10, 0] *= 20                      # both helper-axis branches
    R = contact_frames(N)
    np.testing.assert_allclose(R, np.stack([contact_frame(n) for n in N]), atol=1e-12)
    np.testing.assert_allclose(np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-12)


@given(mu=st.floats(0.2, 1.5), l_s=st.integers(3, 8), psi=st.floats(-np.pi, np.pi),
       nrm=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)),
       beta=st.floats(0.0, 0.999), fn=st.floats(0.01, 10.0))
@settings(max_examples=300, deadline=None)
def test_aligned_pyramid_puts_an_edge_on_the_force_and_stays_in_the_cone(mu, l_s, psi, nrm,
                                                                          beta, fn):
    n = np.array(nrm)
    if np.linalg.norm(n) < 0.1:
        n = np.array([0.0, 0.0, 1.0])
    R0 = contact_frames(n[None])
    t1, t2, nz = R0[0, :, 0], R0[0, :, 1], R0[0, :, 2]
    # a force inside the cone of mu, leaning at psi from t1
    f = fn * (nz + beta * mu * (np.cos(psi) * t1 + np.sin(psi) * t2))
    R = aligned_frames(R0, f[None], l_s)[0]
    # still a right-handed frame about the same normal
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_array_equal(R[:, 2], R0[0, :, 2])
    Lam = friction_pyramid(inscribed_pyramid_coefficient(mu, l_s), l_s)
    z = R.T @ f                     # the force in the turned frame
    # an edge lies along it: it is inside the turned pyramid (any beta < 1), and its two
    # nearest faces are equally loaded
    rows = Lam @ z
    assert rows.min() > -1e-9 * fn
    two = np.sort(rows)[:2]
    assert two[1] - two[0] <= 1e-9 * fn
    # every force the turned pyramid admits is inside the cone of mu
    rng = np.random.default_rng(abs(hash((mu, l_s, psi))) % 2 ** 32)
    for _ in range(20):
        w = rng.normal(size=3)
        if np.all(Lam @ (R.T @ w) > 0):
            wn = w @ R[:, 2]
            assert np.linalg.norm(w - wn * R[:, 2]) <= mu * wn + 1e-9


def test_aligned_pyramid_admits_the_full_cone_along_the_force_only():
    """A force at 0.95 μ leaning between two faces of the unturned 4-sided pyramid (at a face
    centre, where it reaches only μ cos(π/4)) is outside that pyramid and inside the turned one;
    a force with no tangential part keeps the frame as it is."""
    mu = 0.7
    Lam = friction_pyramid(inscribed_pyramid_coefficient(mu, 4), 4)
    R0 = contact_frames(np.array([[0.0, 0.0, 1.0], [0.3, -0.2, 0.9]]))
    f = np.stack([R0[i] @ np.array([0.95 * mu, 0.0, 1.0]) for i in range(2)])  # along t1
    assert (Lam @ (R0[0].T @ f[0])).min() < 0           # a face centre: outside
    R = aligned_frames(R0, f, 4)
    for i in range(2):
        assert (Lam @ (R[i].T @ f[i])).min() > 0          # an edge: inside
        beyond = R0[i] @ np.array([1.05 * mu, 0.0, 1.0])  # outside the cone: still outside
        assert (Lam @ (R[i].T @ beyond)).min() < 0
    # no tangential part (a pure normal force, or no force): the frame as built
    plain = np.stack([R0[0][:, 2] * 2.0, np.zeros(3)])
    np.testing.assert_array_equal(aligned_frames(R0, plain, 4), R0)
    bad = np.array([[np.nan, 0.0, 1.0], [np.inf, 1.0, 0.0]])
    np.testing.assert_array_equal(aligned_frames(R0, bad, 4), R0)
