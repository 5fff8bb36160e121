import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from blindgrasp_gym.grasp.contact_geometry import (flat_geometry, hemisphere_function,
                                                   hemisphere_geometry, numeric_geometry,
                                                   rolling_rates)
from blindgrasp_gym.grasp.fingertip_surface import surface_coordinates


@given(a=st.floats(-1.3, 1.3), b=st.floats(-3.0, -0.1), r=st.floats(0.01, 0.2))
@settings(max_examples=100, deadline=None)
def test_hemisphere_closed_forms_match_numeric_definitions(a, b, r):
    xi = np.array([a, b])
    g = hemisphere_geometry(xi, r)
    ref = numeric_geometry(hemisphere_function(r), xi)
    np.testing.assert_allclose(g.frame, ref.frame, atol=1e-6)
    np.testing.assert_allclose(g.M, ref.M, atol=1e-6 * r)
    np.testing.assert_allclose(g.K, ref.K, atol=1e-4 / r)
    np.testing.assert_allclose(g.T, ref.T, atol=1e-4 / r)
    # Gauss frame is a right-handed orthonormal frame with n along the outward radius.
    np.testing.assert_allclose(g.frame.T @ g.frame, np.eye(3), atol=1e-12)
    assert np.linalg.det(g.frame) > 0


def test_sphere_rolling_on_a_plane_matches_geometry():
    """A sphere (fingertip) rolling on a fixed plane (object): the contact stays at the point of
    the sphere nearest the plane, so ξ_cf follows the plane normal seen from the rotating sphere.
    Compare (3.18) with finite differences of that geometric contact point."""
    r = 0.06
    rng = np.random.default_rng(0)
    h = 1e-6
    for _ in range(20):
        # Fingertip orientation R_pf (𝒫 ← ℱ) such that the contact is inside the hemisphere.
        xi = np.array([rng.uniform(-0.8, 0.8), rng.uniform(-2.4, -0.7)])
        g = hemisphere_geometry(xi, r)
        n_f = g.frame[:, 2]                                  # outward normal at the contact, ℱ
        # Choose R_pf mapping n_f to −z of 𝒫 (plane z = const below the sphere).
        z = -n_f
        x = np.cross([0.3, 0.5, 0.8], z)
        x /= np.linalg.norm(x)
        R_pf = np.column_stack([x, np.cross(z, x), z]).T      # ℱ → 𝒫: maps −n_f to +z
        omega = rng.standard_normal(3)                         # sphere angular velocity, 𝒫
        # Geometric contact on the sphere: the point facing −z of 𝒫, in ℱ.

        def contact_xi(R):
            return surface_coordinates(R.T @ np.array([0, 0, -r]), r)

        K = np.array([[0, -omega[2], omega[1]], [omega[2], 0, -omega[0]], [-omega[1], omega[0], 0]])
        Rp, Rm = R_pf + h * K @ R_pf, R_pf - h * K @ R_pf
        xi_fd = (contact_xi(Rp) - contact_xi(Rm)) / (2 * h)
        np.testing.assert_allclose(contact_xi(R_pf), xi, atol=1e-9)
        # Contact frame 𝒞 = the fingertip Gauss frame at the contact, in 𝒫.
        R_pc = R_pf @ g.frame
        plane = flat_geometry(np.eye(3))
        d_cf, _, _ = rolling_rates(g, plane, 0.0, R_pc.T, omega)
        np.testing.assert_allclose(d_cf, xi_fd, rtol=1e-4, atol=1e-6)
