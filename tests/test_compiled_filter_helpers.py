"""The safety filter's small compiled helpers (``blindgrasp_gym/_cbf_rows.c``) against the NumPy
expressions they stand for, bit for bit: the touched forces of the error envelope, the mass
observer's summed force, the skip test's comparisons, and the rows built from MuJoCo's site
arrays against the rows built from the fingertips' own."""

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
            g[4 * n:7 * n].reshape(n, 3), g[7 * n:].reshape(n, 2))
    at_sites = flt._rows.build(*args, xpos, xmat, Jp, Jr, dJp, dJr, Minv, bias, sites, grav)
    own = flt._rows.build(*args, xpos[ids], xmat[ids].reshape(n, 3, 3), Jp, Jr, dJp, dJr,
                          Minv, bias - grav)
    for a, b in zip(at_sites, own):
        assert a.tobytes() == b.tobytes()
    with pytest.raises(ValueError, match="site id"):
        flt._rows.build(*args, xpos, xmat, Jp, Jr, dJp, dJr, Minv, bias,
                        np.full(n, float(len(xpos))), grav)
