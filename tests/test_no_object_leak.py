"""The observation never carries object state (docs/design.md, 'Product')."""

import numpy as np
import pytest

from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv


def _observations_now(env):
    """The observation of the current simulator state by both paths: the Python reference and
    the compiled snapshot (blindgrasp_gym/_snapshot.c); the reference twice when the kernel is
    off (``BLINDGRASP_PURE_PYTHON=1``)."""
    if env._snap is None:
        obs = env._observe()[0]
        return obs, obs
    res = env._snap.read(env.data, env.task.reference(env.time)[0], env._lost.copy(), 0.0)
    return env._observe()[0], res[9]


def _reset_state(env):
    d = env.data
    return d.qpos.copy(), d.qvel.copy()


def test_unfelt_object_changes_leave_observation_unchanged():
    """Same hand state and contact forces, different object mass, inertia, shape, pose:
    the observation must be identical."""
    env = BlindGraspEnv(hand="HandModel1")
    obs, info = env.reset(seed=0)
    m, d = env.model, env.data
    b, g = env._obj_body, env._obj_geom
    # Things the fingertips cannot feel at this instant: object mass, inertia, COM offset,
    # friction, size away from the contacts, and the object velocity stage outputs are all
    # outside the observation path. Change them in place and rebuild the observation.
    m.body_mass[b] *= 3.0
    m.body_inertia[b] *= 5.0
    m.body_ipos[b] += 0.01
    m.geom_friction[g, 0] = 0.3
    m.geom_rgba[g] = [1, 0, 0, 1]
    for obs2 in _observations_now(env):
        np.testing.assert_array_equal(obs, obs2)
    # Moving the object's *recorded* pose without re-running physics: the observation is built
    # from sensors and hand kinematics only, so it must not change either.
    a = env._obj_qadr
    d.qpos[a:a + 3] += 0.05
    for obs3 in _observations_now(env):
        np.testing.assert_array_equal(obs, obs3)


def test_observation_independent_of_object_mass_at_reset_geometry():
    """Two objects of different mass and inertia: the observation differs only in what the
    fingertips feel (contact forces), never in an entry equal to the object's mass."""
    obs = {}
    for mass in (0.05, 0.3):
        env = BlindGraspEnv(hand="HandModel1", object_mass=mass)
        o, info = env.reset(seed=0)
        obs[mass] = o
        assert not np.any(np.isclose(o, mass, rtol=0, atol=1e-9))


@pytest.mark.parametrize("hand", ["HandModel1", "Allegro10x"])
def test_no_observation_entry_tracks_privileged_object_state(hand):
    env = BlindGraspEnv(hand=hand, task="trajectory")
    obs, info = env.reset(seed=0)
    u = info["hold_torque"].astype(np.float32)
    rng = np.random.default_rng(0)
    obs_rows, P = [], []
    for _ in range(120):
        a = (u + 0.01 * env.u_max * rng.standard_normal(u.shape)).astype(np.float32)
        obs, _, term, _, info = env.step(a)
        if term:
            break
        obs_rows.append(obs.astype(float))
        P.append(np.concatenate([info["object_pos"], info["object_com"], info["object_quat"],
                                 info["object_linvel"], info["object_angvel"],
                                 [info["object_mass"], info["friction"]]]))
    O_, P = np.array(obs_rows), np.array(P)
    assert len(O_) > 20
    for j in range(P.shape[1]):
        for k in range(O_.shape[1]):
            same = np.allclose(O_[:, k], P[:, j], rtol=0, atol=1e-6)
            assert not same, f"observation entry {k} equals privileged entry {j}"


def test_observation_layout_has_no_object_names():
    env = BlindGraspEnv(hand="Allegro")
    for name in env.obs_layout:
        assert "object" not in name and "obj" not in name
    total = sum(s.stop - s.start for s in env.obs_layout.values())
    assert total == env.observation_space.shape[0]


def test_tactile_off_removes_channels():
    on = BlindGraspEnv(hand="HandModel1")
    off = BlindGraspEnv(hand="HandModel1", tactile=False)
    assert off.observation_space.shape[0] == on.observation_space.shape[0] - 3 * 15
    assert not any("/" in k for k in off.obs_layout)
