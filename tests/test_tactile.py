"""Tactile model against MuJoCo's own contact data and the §6.5.1 surface parameterisation."""

import mujoco
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv
from blindgrasp_gym.grasp.fingertip_surface import (surface_coordinates, surface_margin,
                                                    surface_point)
from blindgrasp_gym.grasp.friction import required_friction


def _rollout_states(hand, steps=60):
    env = BlindGraspEnv(hand=hand, task="disturbance", task_kwargs={"wrench": [0, 0, -0.5, 0, 0, 0]})
    _, info = env.reset(seed=0)
    u = info["hold_torque"].astype(np.float32)
    yield env
    for _ in range(steps):
        _, _, term, _, _ = env.step(u)
        if term:
            return
        yield env


def _contact_for(env, i):
    """MuJoCo's contact between fingertip i and the object: index, or None."""
    m, d = env.model, env.data
    tip_geom = m.geom(f"{env.fingers[i]}_tip_geom").id
    for k in range(d.ncon):
        c = d.contact[k]
        if {c.geom1, c.geom2} == {tip_geom, env._obj_geom}:
            return k, c.geom1 == tip_geom
    return None


def test_tactile_matches_mj_contactForce():
    checked = 0
    for hand in ("HandModel1", "Allegro10x"):
        for env in _rollout_states(hand):
            rd = env._reader.read(env.data)
            for i in range(len(env.fingers)):
                hit = _contact_for(env, i)
                assert rd.found[i] == (hit is not None)
                if hit is None:
                    continue
                k, tip_first = hit
                c = env.data.contact[k]
                f6 = np.zeros(6)
                mujoco.mj_contactForce(env.model, env.data, k, f6)
                frame = c.frame.reshape(3, 3)  # rows: normal, tangent1, tangent2
                # force of geom1 on geom2 in 𝒫; flip when the object is geom1
                f_world = frame.T @ f6[:3]
                n_world = frame[0]
                if not tip_first:
                    f_world, n_world = -f_world, -n_world
                np.testing.assert_allclose(rd.force[i], f_world, atol=1e-6)
                np.testing.assert_allclose(rd.normal[i], n_world, atol=1e-9)
                np.testing.assert_allclose(rd.point[i], c.pos, atol=1e-9)
                assert rd.force_n[i] > 0  # pressing
                checked += 1
    assert checked > 100


def test_contact_points_on_fingertip_surface_and_normals_point_inward():
    for hand in ("HandModel1", "Allegro10x", "Allegro"):
        for env in _rollout_states(hand, steps=20):
            rd = env._reader.read(env.data)
            for i, r in enumerate(env.radii):
                if not rd.found[i]:
                    continue
                # The reported location lies on the fingertip sphere, and MuJoCo's own contact
                # point is within a small penetration of it.
                assert abs(np.linalg.norm(rd.point_f[i]) - r) < 1e-9
                p_f = env.data.site_xpos[env._reader.site[i]]
                assert abs(np.linalg.norm(rd.point[i] - p_f) - r) < 0.05 * r
                assert abs(np.linalg.norm(rd.normal[i]) - 1) < 1e-9
                # Normal points from the fingertip centre towards the contact (into the object).
                p_f = env.data.site_xpos[env._reader.site[i]]
                v = rd.point[i] - p_f
                assert v @ rd.normal[i] > 0.9 * np.linalg.norm(v)
                # In the fingertip frame the contact is on the admissible hemisphere z > 0.
                assert rd.point_f[i][2] > 0


@given(a=st.floats(-1.5, 1.5), b=st.floats(-3.1, -0.05), r=st.floats(0.005, 0.2))
@settings(max_examples=200, deadline=None)
def test_surface_coordinates_invert_parameterisation(a, b, r):
    p = surface_point(np.array([a, b]), r)
    assert abs(np.linalg.norm(p) - r) < 1e-12
    xi = surface_coordinates(p, r)
    np.testing.assert_allclose(xi, [a, b], atol=1e-9)
    assert surface_margin(xi) > 0
    assert p[2] >= -1e-12  # hemisphere z ≥ 0


def test_surface_parameterisation_is_orthogonal():
    # Assumption 6.4: ∂c/∂a · ∂c/∂b = 0, by finite differences.
    rng = np.random.default_rng(0)
    h = 1e-6
    for _ in range(50):
        a, b = rng.uniform(-1.4, 1.4), rng.uniform(-3.0, -0.1)
        ca = (surface_point([a + h, b], 1) - surface_point([a - h, b], 1)) / (2 * h)
        cb = (surface_point([a, b + h], 1) - surface_point([a, b - h], 1)) / (2 * h)
        assert abs(ca @ cb) < 1e-8


def test_surface_margin_sign():
    assert surface_margin(np.array([0.0, -np.pi / 2])) > 0
    assert surface_margin(np.array([0.0, 0.2])) < 0       # below the equator (z < 0)
    assert surface_margin(np.array([1.7, -1.0])) < 0      # a beyond ±π/2


def test_required_friction_brute_force():
    rng = np.random.default_rng(1)
    n = rng.standard_normal((200, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    f = rng.standard_normal((200, 3))
    beta = required_friction(f, n)
    for k in range(200):
        fn = f[k] @ n[k]
        ft = np.linalg.norm(f[k] - fn * n[k])
        expect = ft / fn if fn > 0 else np.inf
        assert beta[k] == (np.inf if fn <= 0 else np.float64(expect)) or \
            abs(beta[k] - expect) < 1e-12


def test_slip_flag_when_sliding():
    """Pull the object hard against weak squeezing: contacts slide and the slip flag rises."""
    env = BlindGraspEnv(hand="HandModel1", task="disturbance",
                        task_kwargs={"wrench": [0, 0, -30.0, 0, 0, 0]})
    _, info = env.reset(seed=0)
    u = info["hold_torque"].astype(np.float32)
    lay = env.obs_layout
    seen = False
    for _ in range(100):
        obs, _, term, _, info = env.step(u)
        if any(obs[lay[f + "/slip"]][0] == 1.0 for f in env.fingers):
            seen = True
            assert info["cost"] == 1.0
            break
        if term:
            break
    assert seen


def test_slip_speed_matches_body_velocities_at_the_contact():
    """efc-based sliding speed vs. the relative tangential velocity of the two bodies' material
    points at the contact, from mj_objectVelocity (an independent computation)."""
    env = BlindGraspEnv(hand="HandModel1", task="disturbance",
                        task_kwargs={"wrench": [0, 0, -30.0, 0, 0, 0]})
    _, info = env.reset(seed=0)
    u = info["hold_torque"].astype(np.float32)
    m, d = env.model, env.data
    compared = 0
    for _ in range(30):
        _, _, term, _, _ = env.step(u)
        if term:
            break
        rd = env._reader.read(d)
        for i in range(len(env.fingers)):
            if not rd.found[i]:
                continue
            p, n = rd.point[i], rd.normal[i]
            vel = []
            for body in (env._obj_body, env._reader.tip_body[i]):
                v6 = np.zeros(6)
                mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, body, v6, 0)
                w, v = v6[:3], v6[3:]
                vel.append(v + np.cross(w, p - d.xipos[body]))  # mjOBJ_BODY: at the COM
            dv = vel[0] - vel[1]
            dv_t = dv - (dv @ n) * n
            np.testing.assert_allclose(rd.slip_speed[i], np.linalg.norm(dv_t), rtol=0.02,
                                       atol=1e-4)
            compared += 1
    assert compared > 10
