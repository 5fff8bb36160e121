"""The compiled twin of the filter's nominal MuJoCo calls (models/tree_dynamics.py) against
MuJoCo itself, and the filter with and without it."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv
from blindgrasp_gym.models import tree_dynamics
from blindgrasp_gym.models.nominal import NominalHand
from blindgrasp_gym.models.tree_dynamics import TreeDynamics
from blindgrasp_gym.wrappers.safety_filter import GraspConstraintFilter

pytestmark = [pytest.mark.compiled,
              pytest.mark.skipif(tree_dynamics.compiled() is None,
                                 reason="blindgrasp_gym._tree_dynamics is not built (no C "
                                        "compiler at install time)")]

HANDS = ("HandModel1", "Allegro10x", "Allegro")
TOL = 1e-10      # relative to each array's largest entry (the docstring's 1e-9, with margin)


def _mujoco_terms(nom: NominalHand, q: np.ndarray, qd: np.ndarray, gravity: bool):
    """The terms by MuJoCo's calls, one function each (not the filter's fused pass)."""
    m, d = nom.model, nom.data
    d.qpos[:], d.qvel[:] = q, qd
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    mujoco.mj_comVel(m, d)
    n, nv = len(nom.site_ids), m.nv
    J = [np.zeros((n, 3, nv)) for _ in range(4)]
    for i, sid in enumerate(nom.site_ids):
        mujoco.mj_jacSite(m, d, J[0][i], J[1][i], sid)
        mujoco.mj_jacDot(m, d, J[2][i], J[3][i], d.site_xpos[sid], m.site_bodyid[sid])
    bias = np.zeros(nv)
    mujoco.mj_rne(m, d, 0, bias)
    mujoco.mj_crb(m, d)
    mujoco.mj_factorM(m, d)
    Minv = np.zeros((nv, nv))
    mujoco.mj_solveM(m, d, Minv, np.eye(nv))
    grav = np.zeros(nv)
    if gravity:
        d.qvel[:] = 0.0
        mujoco.mj_comVel(m, d)
        mujoco.mj_rne(m, d, 0, grav)
    sites = nom.site_ids
    return (d.site_xpos[sites].copy(), d.site_xmat[sites].copy(), *J, Minv, bias, grav)


def _relative(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


@pytest.mark.parametrize("hand", HANDS)
@pytest.mark.parametrize("gravity", [False, True])
def test_the_twin_gives_mujocos_terms_at_random_states(hand, gravity):
    nom = NominalHand(hand)
    if not gravity:
        nom.model.opt.gravity[:] = 0.0
    tree = TreeDynamics(nom.model, nom.site_ids)
    assert tree.has_gravity == gravity
    assert tree.bodies == len(set(nom.model.jnt_bodyid.tolist()))   # jointless bodies folded
    out = tree.buffers()
    rng = np.random.default_rng(7)
    lo, hi = nom.model.jnt_range[:, 0], nom.model.jnt_range[:, 1]
    names = ("site_xpos", "site_xmat", "J_p", "J_r", "dJ_p", "dJ_r", "M^-1", "bias", "gravity")
    for _ in range(25):
        q = rng.uniform(lo - 0.3, hi + 0.3)
        qd = rng.uniform(-4.0, 4.0, nom.nv)
        ref = _mujoco_terms(nom, q, qd, gravity)
        tree.terms(q, qd, out)
        mine = (out[0][nom.site_ids], out[1][nom.site_ids], *out[2:])
        for name, a, b in zip(names, mine, ref):
            assert _relative(a, b) < TOL, (name, _relative(a, b))


def test_the_jacobian_rates_are_the_time_derivative_of_the_jacobians():
    """An oracle apart from MuJoCo: J̇ against a central difference of J along q̇."""
    nom = NominalHand("Allegro")
    tree = TreeDynamics(nom.model, nom.site_ids)
    out, plus, minus = tree.buffers(), tree.buffers(), tree.buffers()
    rng = np.random.default_rng(3)
    q, qd = rng.uniform(-0.5, 1.0, nom.nv), rng.uniform(-3.0, 3.0, nom.nv)
    dt = 1e-6
    tree.terms(q, qd, out)
    tree.terms(q + qd * dt, qd, plus)
    tree.terms(q - qd * dt, qd, minus)
    for k in (2, 3):          # J_p, J_r; their rates are out[k + 2]
        fd = (plus[k] - minus[k]) / (2 * dt)
        assert np.max(np.abs(fd - out[k + 2])) < 1e-6 * max(1.0, np.max(np.abs(fd)))


def test_a_model_that_is_not_a_hinge_tree_is_refused_and_the_filter_keeps_mujoco():
    model = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><joint type='slide'/><geom size='0.1' mass='1'/>"
        "<site name='s'/></body></worldbody></mujoco>")
    why = TreeDynamics.unsupported(model, np.array([0]))
    assert why is not None and "hinge" in why
    with pytest.raises(ValueError, match="hinge"):
        TreeDynamics(model, np.array([0]))


def test_bad_arrays_name_the_argument():
    nom = NominalHand("HandModel1")
    tree = TreeDynamics(nom.model, nom.site_ids)
    out = list(tree.buffers())
    q = np.zeros(nom.nv)
    with pytest.raises(ValueError, match="qd"):
        tree.terms(q, np.zeros(nom.nv + 1), tuple(out))
    out[6] = np.zeros((nom.nv, nom.nv), dtype=np.float32)
    with pytest.raises(ValueError, match="minv"):
        tree.terms(q, q, tuple(out))


@pytest.mark.parametrize("hand", HANDS)
def test_the_filter_with_the_twin_gives_the_torques_of_mujocos_calls(hand):
    """The default filter with and without the twin, on one closed loop (the twin's filter
    steps the env; the other is given the same inputs): the same torques to rounding, the
    same status and active rows at every step. The thesis configuration keeps MuJoCo."""
    env = BlindGraspEnv(hand=hand)
    obs, info = env.reset(seed=11)
    filters = [GraspConstraintFilter(env) for _ in range(2)]
    filters[1].nominal_twin = False
    assert [f.nominal_backend for f in filters] == ["compiled", "mujoco"]
    assert GraspConstraintFilter(env, config="thesis").nominal_backend == "mujoco"
    hold = info["hold_torque"]
    for f in filters:
        f.reset(initial_torque=hold)
    rng = np.random.default_rng(5)
    u_max = float(env.u_max)
    for _ in range(150):
        u_nom = hold + rng.uniform(-0.05, 0.05, env.action_space.shape) * u_max
        (u, r), (u_ref, r_ref) = (f.solve(obs, u_nom) for f in filters)
        assert np.max(np.abs(u - u_ref)) < 1e-9 * u_max
        assert r["status"] == r_ref["status"] and r["active"] == r_ref["active"]
        obs, _, term, trunc, _ = env.step(u.astype(np.float32))
        if term or trunc:
            break


def test_armature_gravity_and_folded_bodies_on_a_model_of_its_own():
    """A tree the hands do not have: armature, a joint off the body's origin, two hinges on
    one body, massive jointless bodies (folded into the body they are fixed to, with a site
    on one), and a gravity that is not along z."""
    model = mujoco.MjModel.from_xml_string("""
<mujoco><option gravity="1 -2 -9"/><worldbody>
  <body pos="0.1 0 0" quat="0.9 0.1 0.3 0.2">
    <joint type="hinge" axis="0 1 0.3" pos="0.02 0 0.01" armature="0.01"/>
    <geom type="capsule" fromto="0 0 0 0 0 0.1" size="0.01" mass="0.2"/>
    <body pos="0 0.01 0.1" quat="0.8 0.2 -0.1 0.5">
      <geom type="box" size="0.02 0.01 0.005" pos="0.01 0 0" mass="0.05"/>
      <body pos="0 0 0.03">
        <joint type="hinge" axis="1 0 0" armature="0.002"/>
        <joint type="hinge" axis="0 0 1" pos="0 0.01 0"/>
        <geom type="sphere" size="0.01" pos="0 0.005 0.01" mass="0.03"/>
        <body pos="0.01 0 0.02" quat="0.7 0 0.7 0">
          <geom type="sphere" size="0.008" mass="0.01"/>
          <site name="tip" pos="0 0.004 0.002" quat="0.6 0.8 0 0"/>
        </body>
      </body>
    </body>
  </body>
</worldbody></mujoco>""")
    sites = np.array([0])
    tree = TreeDynamics(model, sites)
    assert tree.bodies == 2
    out = tree.buffers()
    d = mujoco.MjData(model)
    rng = np.random.default_rng(1)
    for _ in range(10):
        q, qd = rng.uniform(-2, 2, model.nv), rng.uniform(-3, 3, model.nv)
        d.qpos[:], d.qvel[:] = q, qd
        mujoco.mj_forward(model, d)
        jp, jr, djp, djr = (np.zeros((3, model.nv)) for _ in range(4))
        mujoco.mj_jacSite(model, d, jp, jr, 0)
        mujoco.mj_jacDot(model, d, djp, djr, d.site_xpos[0], model.site_bodyid[0])
        Minv = np.zeros((model.nv, model.nv))
        mujoco.mj_solveM(model, d, Minv, np.eye(model.nv))    # (mj_forward factored M)
        grav = np.zeros(model.nv)
        d.qvel[:] = 0.0
        mujoco.mj_comVel(model, d)
        mujoco.mj_rne(model, d, 0, grav)
        tree.terms(q, qd, out)
        for a, b in ((out[0][0], d.site_xpos[0]), (out[1][0], d.site_xmat[0]), (out[2][0], jp),
                     (out[3][0], jr), (out[4][0], djp), (out[5][0], djr),
                     (out[6], Minv), (out[7], d.qfrc_bias), (out[8], grav)):
            assert _relative(a, b) < TOL


def test_the_thesis_configuration_can_take_the_twin_too():
    """Off by default there (its studies' bits); turned on, its model's gravity is computed
    apart as MuJoCo's path does, and the torques are MuJoCo's to rounding."""
    env = BlindGraspEnv(hand="HandModel1")
    obs, info = env.reset(seed=2)
    filters = [GraspConstraintFilter(env, config="thesis") for _ in range(2)]
    filters[0].nominal_twin = True
    assert [f.nominal_backend for f in filters] == ["compiled", "mujoco"]
    for f in filters:
        f.reset(initial_torque=info["hold_torque"])
    for _ in range(60):
        (u, _), (u_ref, _) = (f.solve(obs, info["hold_torque"]) for f in filters)
        assert np.max(np.abs(u - u_ref)) < 1e-7 * float(env.u_max)   # PIQP's tolerance carries it
        obs, _, term, trunc, _ = env.step(u.astype(np.float32))
        if term or trunc:
            break
