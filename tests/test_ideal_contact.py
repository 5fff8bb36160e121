"""contact="ideal": Assumption 4.3's rolling contact (no slip, no separation), the mode of the
chapter-4 simulations, beside the default physical contact."""

import gymnasium as gym
import numpy as np
import pytest

import blindgrasp_gym  # noqa: F401
from blindgrasp_gym.agents import make_agent
from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv

# §4.4.1: Allegro10x, the 2.0 × 0.34 × 0.34 m box, Δr = (0, −0.1, −0.2, 0, 0, 0), τ_e = −0.1 q̇
_ENV = dict(object="box_200x034x034", delta_r=[0, -0.1, -0.2, 0, 0, 0], joint_damping=0.1,
            object_mass=1.0)
#: the stated bound on the fingertip–object sliding speed in the ideal mode (m/s): a fifth of
#: the env's slip threshold 0.005 L (measured: at most 2.2e-3 m/s over 15 s, 3e-4 for 0.1 kg)
SLIP_BOUND = 0.001 * 5


def _run(contact, seconds):
    env = gym.make("BlindGrasp/Allegro10x-SetPoint-v0", horizon_s=seconds, contact=contact,
                   **_ENV)
    base = env.unwrapped
    pol = make_agent("robust-pid", env)
    obs, info = env.reset(seed=0)
    pol.reset()
    slips, found = [], []
    e0 = float(np.linalg.norm(obs[base.obs_layout["e"]][:3]))
    while True:
        obs, _, term, trunc, info = env.step(pol.predict(obs)[0])
        smp = base._reader.sample(base.data)
        slips.append(max(smp.slip_speed))
        found.append(all(smp.found))
        if term or trunc:
            break
    e1 = float(np.linalg.norm(obs[base.obs_layout["e"]][:3]))
    return info, np.array(slips), np.array(found), e0, e1


def test_ideal_contact_keeps_a_1kg_box_rolling_without_slip_or_separation():
    info, slips, found, e0, e1 = _run("ideal", 2.0)
    assert info["failure"] is None and found.all()            # no fingertip separates
    assert slips.max() < SLIP_BOUND, slips.max()
    assert not info["slip"].any()                              # the slip flag is never set
    assert abs(e1 - e0) > 0.01                                 # the PID moves the box
    # the physical contact loses the same grasp at once (the ch4-setpoint finding)
    info_p, *_ = _run("physical", 0.3)
    assert info_p["failure"] in ("contact_lost", "dropped", "off_fingertip")


def test_ideal_contact_keeps_the_tactile_channels_and_torques_of_the_joints():
    env = BlindGraspEnv(hand="HandModel1", contact="ideal", horizon_s=0.1)
    obs, info = env.reset(seed=0)
    assert env.model.nu == env.n_joints + len(env.fingers)     # one adhesion per fingertip
    assert np.all(env.data.ctrl[env.n_joints:] == 1.0)
    assert info["hold_torque"].shape == (env.n_joints,) and info["torque"].shape == (9,)
    lay = env.obs_layout
    for f in env.fingers:
        assert obs[lay[f"{f}/contact"]][0] == 1.0
        assert obs[lay[f"{f}/force_normal"]][0] > 0
        assert abs(np.linalg.norm(obs[lay[f"{f}/normal"]]) - 1) < 1e-5
    with pytest.raises(ValueError, match="ideal"):
        BlindGraspEnv(contact="glue")


# ---------------------------------------------------------------- the holding force, β_req
# (sensing/hold_force.py): what the ideal contact applies to keep each fingertip on the object

def _hold_run(steps, wrench=None, squeeze=0.0, fingers=(1, 2), **kw):
    """HandModel1 in the ideal contact under the reset's hold torque, plus ``squeeze`` N along
    the contact normals of ``fingers`` (J_iᵀ s n_i) and a constant ``wrench`` on the object."""
    import mujoco

    task = dict(task="disturbance", task_kwargs={"wrench": wrench, "step_time": 0.0}) \
        if wrench is not None else {}
    env = BlindGraspEnv(hand="HandModel1", contact="ideal", horizon_s=1.0, **task, **kw)
    _, info = env.reset(seed=0)
    m, d = env.model, env.data
    hold = info["hold_torque"].copy()
    newton = []
    for _ in range(steps):
        u = hold.copy()
        for i in fingers if squeeze else ():
            J = np.zeros((3, m.nv))
            mujoco.mj_jacSite(m, d, J, None, env._reader.site[i])
            u += J[:, :env.n_joints].T @ (squeeze * info["ideal_contact_normal"][i])
        _, _, term, _, info = env.step(u.astype(np.float32))
        assert not term
        # Newton on the object: Σ_i f_i + m g + w = m a (the forces of the same physics stage)
        b, a = env._obj_body, env._obj_dadr
        mass = float(m.body_mass[b])
        newton.append(info["ideal_contact_force"].sum(axis=0) + mass * m.opt.gravity
                      + d.xfrc_applied[b, :3] - mass * d.qacc[a:a + 3])
    return env, info, np.abs(newton).max()


@pytest.mark.parametrize("pure_python", [pytest.param(False, marks=pytest.mark.compiled), True])
def test_holding_force_balances_the_weight_at_rest(monkeypatch, pure_python):
    if pure_python:
        from blindgrasp_gym.compiled import PURE_PYTHON_VARIABLE

        monkeypatch.setenv(PURE_PYTHON_VARIABLE, "1")
    env, info, newton = _hold_run(100)
    assert env.snapshot_backend == ("python" if pure_python else "compiled")
    assert np.linalg.norm(info["object_linvel"]) < 1e-3          # at rest
    weight = env.model.body_mass[env._obj_body] * env.model.opt.gravity
    # the fingertips' forces on the object carry its weight (the adhesion taken off: the
    # contact constraint alone carries 3 × 30 N more along the normals)
    np.testing.assert_allclose(info["ideal_contact_force"].sum(axis=0), -weight,
                               atol=0.01 * np.linalg.norm(weight))
    assert newton < 1e-6 * np.linalg.norm(weight)
    fn, ft = info["ideal_force_normal"], info["ideal_force_tangential"]
    assert (fn > 0).all() and not info["ideal_separating"].any()
    np.testing.assert_allclose(info["ideal_required_friction"], ft / fn)
    f, n = info["ideal_contact_force"], info["ideal_contact_normal"]
    np.testing.assert_allclose(np.einsum("ij,ij->i", f, n), fn)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0)
    # the contact sensor's normal force includes the adhesion: its β is far below β_req
    assert (info["required_friction"] < 0.2 * info["ideal_required_friction"]).all()


def test_squeezing_lowers_and_a_tangential_push_raises_the_required_friction():
    _, rest, _ = _hold_run(60)
    _, hard, newton = _hold_run(60, squeeze=20.0)
    assert newton < 1e-6
    # fingers 1 and 2 oppose along y: 20 N more along their normals, the same tangential load
    assert (hard["ideal_force_normal"][1:] > rest["ideal_force_normal"][1:] + 15).all()
    assert (hard["ideal_required_friction"][1:] < 0.2 * rest["ideal_required_friction"][1:]).all()
    # a push along −z, tangential to every contact (normals ±x, ±y): more tangential force
    _, pushed, newton = _hold_run(60, wrench=[0, 0, -3.0, 0, 0, 0])
    assert newton < 1e-6
    assert pushed["ideal_force_tangential"].sum() > rest["ideal_force_tangential"].sum() + 0.3
    mu = pushed["friction"]
    assert rest["ideal_required_friction"].max() < mu < pushed["ideal_required_friction"].max()


def test_a_contact_held_on_by_the_adhesion_alone_reads_as_separating():
    # 80 N along two normals tips the grasp: finger 0 is pulled, f_n ≤ 0 (measured −8.9 N)
    _, info, newton = _hold_run(60, squeeze=80.0)
    assert newton < 1e-6
    assert info["ideal_separating"][0] and info["ideal_force_normal"][0] <= 0
    assert info["ideal_required_friction"][0] == np.inf
    assert not info["ideal_separating"][1:].any()


def test_evaluate_reads_the_holding_forces_required_friction_in_the_ideal_contact():
    """``run_episode``'s ``max_required_friction`` (and its trace's β) is β_req of the
    holding force in the ideal contact, not the MuJoCo contact force's ratio, which includes
    the adhesion pulling the fingertip on; a separating contact (β_req = inf) counts 0."""
    from blindgrasp_gym.agents import make_agent
    from blindgrasp_gym.evaluation import run_episode

    class Recorder(gym.Wrapper):
        def reset(self, **kw):
            self.ideal, self.physical = [], []
            return self.env.reset(**kw)

        def step(self, a):
            out = self.env.step(a)
            self.ideal.append(np.asarray(out[4]["ideal_required_friction"], dtype=float))
            self.physical.append(np.asarray(out[4]["required_friction"], dtype=float))
            return out

    env = Recorder(BlindGraspEnv(hand="HandModel1", contact="ideal", horizon_s=0.3))
    r = run_episode(env, make_agent("robust-pid", env), seed=0)
    ideal, physical = np.array(env.ideal), np.array(env.physical)
    want = np.where(np.isfinite(ideal), ideal, 0.0)
    np.testing.assert_array_equal(r.trace["beta"], want)
    assert r.max_required_friction == want.max()
    assert not np.allclose(ideal[np.isfinite(ideal)], physical[np.isfinite(ideal)])


def test_the_holding_force_is_privileged_and_only_in_the_ideal_contact():
    env = BlindGraspEnv(hand="HandModel1", contact="ideal", horizon_s=0.1)
    obs, info = env.reset(seed=0)
    keys = [k for k in info if k.startswith("ideal_")]
    assert sorted(keys) == sorted(["ideal_contact_force", "ideal_contact_normal",
                                   "ideal_force_normal", "ideal_force_tangential",
                                   "ideal_required_friction", "ideal_separating"])
    assert obs.shape == env.observation_space.shape                # the observation is unchanged
    assert not any(k.startswith("ideal_") for k in env.obs_layout)
    _, info = BlindGraspEnv(hand="HandModel1", horizon_s=0.1).reset(seed=0)
    assert not any(k.startswith("ideal_") for k in info)
