import numpy as np
import pytest

from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv
from blindgrasp_gym.grasp.fingertip_surface import surface_margin

N_SEEDS = 50


@pytest.mark.parametrize("hand", ["HandModel1", "Allegro10x", "Allegro"])
def test_reset_settles_a_grasp_for_many_seeds(hand):
    env = BlindGraspEnv(hand=hand, randomize=True)
    L = env.hand.length_scale
    objects = set()
    for seed in range(N_SEEDS):
        obs, info = env.reset(seed=seed)
        objects.add(info["object_name"])
        assert info["contact_found"].all(), seed
        assert np.all(info["required_friction"] < info["friction"]), seed
        assert not info["slip"].any(), seed
        assert np.linalg.norm(info["object_linvel"]) < 0.005 * L, seed
        assert np.linalg.norm(info["object_angvel"]) < 0.05, seed
        lay = env.obs_layout
        for f in env.fingers:
            assert obs[lay[f + "/contact"]][0] == 1.0
            xi = obs[lay[f + "/xi"]]
            assert surface_margin(xi) > 0
    assert len(objects) >= 3, objects  # the distribution really varies the object


def test_reset_without_randomize_is_repeatable():
    env = BlindGraspEnv(hand="HandModel1")
    o1, _ = env.reset(seed=0)
    o2, _ = env.reset(seed=99)
    np.testing.assert_array_equal(o1, o2)


def test_object_kwargs_applied():
    env = BlindGraspEnv(hand="HandModel1", object="sphere_026", object_mass=0.2, friction=0.8)
    _, info = env.reset(seed=0)
    assert info["object_name"] == "sphere_026"
    assert info["object_mass"] == pytest.approx(0.2)
    assert info["friction"] == pytest.approx(0.8)
    assert env.model.body_mass[env._obj_body] == pytest.approx(0.2)


def test_truncation_at_horizon():
    env = BlindGraspEnv(hand="HandModel1", horizon_s=0.03)
    _, info = env.reset(seed=0)
    u = info["hold_torque"].astype(np.float32)
    for k in range(10):  # noqa: B007 (the count is checked below)
        _, _, term, trunc, _ = env.step(u)
        if trunc or term:
            break
    assert trunc and not term and k == 9


@pytest.mark.parametrize("hand", ["HandModel1", "Allegro10x", "Allegro"])
def test_reset_with_hand_gravity_and_joint_friction(hand):
    env = BlindGraspEnv(hand=hand, hand_gravity=True, joint_damping=0.001, joint_friction=0.0001)
    obs, info = env.reset(seed=0)
    assert info["contact_found"].all()
    # The hold torque now carries the links' weight too.
    assert not np.allclose(info["hold_torque"], BlindGraspEnv(hand=hand).reset(seed=0)[1]["hold_torque"])
