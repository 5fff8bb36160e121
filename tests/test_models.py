import mujoco
import numpy as np
import pytest

from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv
from blindgrasp_gym.models.hands import HAND_NAMES, hand_spec
from blindgrasp_gym.models.nominal import NominalHand
from blindgrasp_gym.models.objects import OBJECT_PRESETS, ObjectSpec, object_spec
from blindgrasp_gym.models.scene import SceneOptions, build_scene


@pytest.mark.parametrize("name", HAND_NAMES)
def test_hand_tables(name):
    hand = hand_spec(name)
    model = build_scene(hand, object_spec(hand.default_object))
    n_joints = {"HandModel1": 9, "Allegro10x": 12, "Allegro": 16}[name]
    assert hand.n_joints == n_joints == model.nu
    assert len(hand.grasping_fingers) == 3
    # Joint limits compiled in radians (MjSpec degree pitfall, docs/design.md).
    np.testing.assert_allclose(model.jnt_range[:n_joints, 0], hand.q_min)
    np.testing.assert_allclose(model.jnt_range[:n_joints, 1], hand.q_max)
    np.testing.assert_allclose(model.actuator_ctrlrange[:, 1], hand.torque_limit)
    moving = model.body_jntnum > 0
    assert np.all(model.body_mass[moving] > 0) and np.all(model.body_inertia[moving] > 0)
    # Only fingertip–object pairs can collide: every colliding geom is a tip or the object.
    colliding = [model.geom(g).name for g in range(model.ngeom)
                 if model.geom_contype[g] or model.geom_conaffinity[g]]
    assert all(n.endswith("_tip_geom") or n == "object_geom" for n in colliding)
    assert model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC


def test_hand_model_1_values():
    hand = hand_spec("HandModel1")
    model = build_scene(hand, object_spec("cube_026"))
    seg = model.body("f0_seg0").id
    assert model.body_mass[seg] == pytest.approx(0.25)
    np.testing.assert_allclose(sorted(model.body_inertia[seg]), [0.0001, 0.0019, 0.0019])
    np.testing.assert_allclose(hand.q_max[:3], [3 * np.pi / 4, np.pi / 3, 3 * np.pi / 4])
    assert model.geom_size[model.geom("f0_tip_geom").id, 0] == pytest.approx(0.06)


def test_gravity_compensation_switch():
    hand = hand_spec("HandModel1")
    obj = object_spec("cube_026")
    on = build_scene(hand, obj, SceneOptions(hand_gravity=True))
    off = build_scene(hand, obj)
    seg = off.body("f0_seg1").id
    assert off.body_gravcomp[seg] == 1.0 and on.body_gravcomp[seg] == 0.0
    d = mujoco.MjData(off)
    mujoco.mj_forward(off, d)
    np.testing.assert_allclose(d.qfrc_gravcomp[:9], d.qfrc_bias[:9], atol=1e-9)
    damped = build_scene(hand, obj, SceneOptions(joint_damping=0.1, joint_friction=0.02))
    assert np.all(damped.dof_damping[:9] == 0.1) and np.all(damped.dof_frictionloss[:9] == 0.02)


@pytest.mark.parametrize("name", HAND_NAMES)
def test_nominal_model_matches_scene_kinematics(name):
    env = BlindGraspEnv(hand=name)
    env.reset(seed=0)
    q = env.data.qpos[:env.n_joints].copy()
    mujoco.mj_kinematics(env.model, env.data)
    nominal = NominalHand(name)
    nominal.update(q)
    np.testing.assert_allclose(nominal.tip_positions(),
                               env.data.site_xpos[env._reader.site], atol=1e-12)
    # Jacobian against finite differences of the nominal forward kinematics.
    J = nominal.tip_jacobian(0)
    h = 1e-6
    for j in range(env.n_joints):
        dq = np.zeros_like(q)
        dq[j] = h
        nominal.update(q + dq)
        p1 = nominal.tip_positions()[0]
        nominal.update(q - dq)
        p0 = nominal.tip_positions()[0]
        np.testing.assert_allclose((p1 - p0) / (2 * h), J[:, j], atol=1e-6)


def test_nominal_model_perturbation():
    hand = hand_spec("HandModel1")
    exact = NominalHand(hand)
    longer = NominalHand(hand, length_scale=1.1, mass_scale=2.0)
    q = 0.5 * (hand.q_min + hand.q_max)
    exact.update(q)
    longer.update(q)
    assert not np.allclose(exact.tip_positions(), longer.tip_positions())
    seg = exact.model.body("f0_seg1").id
    assert longer.model.body_mass[seg] == pytest.approx(2.0 * exact.model.body_mass[seg])


def test_objects():
    for name, spec in OBJECT_PRESETS.items():
        assert spec.name == name
        assert np.all(spec.principal_inertia() > 0)
    s = ObjectSpec("sphere", (0.1,), 1.0)
    h = ObjectSpec("sphere", (0.1,), 1.0, hollow=True)
    assert s.principal_inertia()[0] == pytest.approx(0.4 * 0.01)
    assert h.principal_inertia()[0] == pytest.approx(2 / 3 * 0.01)
    b = ObjectSpec("box", (1.0, 2.0, 3.0), 12.0)
    np.testing.assert_allclose(b.principal_inertia(), [13.0, 10.0, 5.0])
    with pytest.raises(ValueError, match="hollow"):
        ObjectSpec("box", (1, 1, 1), 1.0, hollow=True)
    with pytest.raises(ValueError, match="size"):
        ObjectSpec("cylinder", (0.1,), 1.0)
    assert object_spec({"shape": "cylinder", "size": [0.1, 0.2], "mass": 0.3}).mass == 0.3
    with pytest.raises(ValueError, match="unknown object field"):
        object_spec({"shape": "box", "colour": "red"})


def test_com_offset_applied_on_reset():
    env = BlindGraspEnv(hand="HandModel1",
                        object={"shape": "box", "size": [0.26, 0.26, 0.26], "mass": 0.11,
                                "com_offset": [0.02, 0.0, 0.0]})
    _, info = env.reset(seed=0)
    R = env.data.xmat[env._obj_body].reshape(3, 3)
    np.testing.assert_allclose(info["object_com"] - info["object_pos"],
                               R @ np.array([0.02, 0, 0]), atol=1e-9)


def test_tactile_noise_changes_touch_not_proprioception():
    clean = BlindGraspEnv(hand="HandModel1")
    noisy = BlindGraspEnv(hand="HandModel1", tactile_noise=0.05)
    o1, _ = clean.reset(seed=0)
    o2, _ = noisy.reset(seed=0)
    lay = clean.obs_layout
    for k in ("q", "qdot", "x", "r", "e"):
        np.testing.assert_array_equal(o1[lay[k]], o2[lay[k]])
    assert not np.allclose(o1[lay["f0/force"]], o2[lay["f0/force"]])
    n = o2[lay["f0/normal"]]
    assert abs(np.linalg.norm(n) - 1) < 1e-5
    q = BlindGraspEnv(hand="HandModel1", tactile_noise={"force_quantum": 0.5})
    o3, _ = q.reset(seed=0)
    f = o3[lay["f0/force"]]
    np.testing.assert_allclose(f / 0.5, np.round(f / 0.5), atol=1e-5)


def test_nominal_dynamics_against_inverse_dynamics():
    """M_h q̈ + C_h q̇ + τ_g = mj_inverse's torque (hand gravity on, so no gravcomp)."""
    hand = hand_spec("HandModel1")
    nom = NominalHand(hand, options=SceneOptions(hand_gravity=True))
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(hand.q_min, hand.q_max)
        qd = rng.standard_normal(9)
        qdd = rng.standard_normal(9)
        nom.update(q, qd)
        M = nom.mass_matrix()
        expect = M @ qdd + nom.coriolis_torque() + nom.gravity_torque()
        d = nom.data
        d.qacc[:] = qdd
        mujoco.mj_inverse(nom.model, d)
        np.testing.assert_allclose(d.qfrc_inverse, expect, atol=1e-9)
        np.testing.assert_allclose(M, M.T, atol=1e-12)
        np.testing.assert_allclose(nom.mass_matrix_inverse() @ M, np.eye(9), atol=1e-9)
    # Every fingertip's contact Jacobians and rates, batched, equal the per-finger call.
    pts = nom.tip_positions() + 0.01
    J, Jr, dJ, dJr = nom.contact_jacobians_and_rates(pts)
    for i in range(3):
        jp, jr, djp, djr = nom.point_jacobians_and_rates(i, pts[i])
        np.testing.assert_allclose(J[3 * i:3 * i + 3], jp, atol=1e-12)
        np.testing.assert_allclose(Jr[i], jr, atol=1e-12)
        np.testing.assert_allclose(dJ[3 * i:3 * i + 3], djp, atol=1e-12)
        np.testing.assert_allclose(dJr[i], djr, atol=1e-12)
    # The point Jacobian at the fingertip centre equals the tip-site Jacobian.
    p = nom.tip_positions()[1]
    np.testing.assert_allclose(nom.point_jacobian(1, p), nom.tip_jacobian(1), atol=1e-12)
