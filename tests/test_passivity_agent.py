"""The passivity law's squeeze gain ``k_f`` (§4.4.1's internal force (4.21)) against (6.123)."""

import numpy as np
import pytest

from blindgrasp_gym.agents import make_agent
from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv


@pytest.fixture(scope="module")
def moving_state():
    env = BlindGraspEnv(hand="Allegro10x", delta_r=[0, -0.1, -0.2, 0, 0, 0])
    obs, _ = env.reset(seed=0)
    obs = obs.copy()
    obs[env.obs_layout["qdot"]] = 0.3          # a moving state, so that the K_vx term counts
    return env, obs


def _squeeze_torque(pol, obs, gain):
    """Ĵᵀ gain (p_a − p_t,i): the internal force (4.21) mapped to joint torques."""
    nom = pol.nominal
    nom.update(obs[pol.layout["q"]].astype(float))
    p_t = nom.tip_positions()
    return nom.jacobian_transpose_times(gain * (p_t.mean(axis=0) - p_t))


def test_default_squeeze_is_6_123s_f_d_over_the_radius_sum(moving_state):
    env, obs = moving_state
    sum_r = sum(f.tip_radius for f in env.hand.grasping_fingers)
    for f_d in (1.0, 3.0):
        default = make_agent("passivity", env, f_d=f_d)
        assert default.k_f is None
        explicit = make_agent("passivity", env, f_d=f_d, k_f=f_d / sum_r)
        np.testing.assert_allclose(explicit.act(obs), default.act(obs), rtol=0, atol=1e-12)


def test_k_f_changes_the_torque_by_the_squeeze_alone(moving_state):
    """u(k_f) − u(default) = Ĵᵀ (k_f − f_d / Σ f_rad)(p_a − p_t,i): (6.121), (6.122) and the
    damping are untouched."""
    env, obs = moving_state
    sum_r = sum(f.tip_radius for f in env.hand.grasping_fingers)
    base = make_agent("passivity", env)
    squeezed = make_agent("passivity", env, k_f=10.0)
    du = squeezed.act(obs) - base.act(obs)
    expected = _squeeze_torque(base, obs, 10.0 - 1.0 / sum_r)
    assert np.abs(expected).max() > 1e-3                 # the squeeze does change the torque
    np.testing.assert_allclose(du, expected, rtol=0, atol=1e-9 * np.abs(expected).max())


def test_with_k_f_set_f_d_scales_6_122_only(moving_state):
    """With k_f given, f_d no longer reaches the squeeze: doubling it changes the torque by the
    position term (6.122) alone, which is linear in f_d."""
    env, obs = moving_state
    a1 = make_agent("passivity", env, k_f=10.0, f_d=1.0)
    a2 = make_agent("passivity", env, k_f=10.0, f_d=2.0)
    a0 = make_agent("passivity", env, k_f=10.0, f_d=0.0)
    u0, u1, u2 = a0.act(obs), a1.act(obs), a2.act(obs)
    assert np.abs(u1 - u0).max() > 1e-3
    np.testing.assert_allclose(u2 - u0, 2.0 * (u1 - u0), rtol=0, atol=1e-9)
