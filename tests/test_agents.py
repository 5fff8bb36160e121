import json

import numpy as np
import pytest

from blindgrasp_gym.agents import agent_names, make_agent
from blindgrasp_gym.cli import main
from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv
from blindgrasp_gym.evaluation import run_episode, settling_time


@pytest.fixture(scope="module")
def env():
    return BlindGraspEnv(hand="HandModel1", horizon_s=2.0)


@pytest.mark.parametrize("name", agent_names())
def test_agents_honour_predict_contract(env, name):
    pol = make_agent(name, env)
    obs, info = env.reset(seed=0)
    assert getattr(pol, "privileged", False) == (name in ("computed-torque", "hold"))
    if pol.privileged:
        pol.observe_info(info)
    u, state = pol.predict(obs, state=None, episode_start=np.array([True]))
    assert state is None
    assert u.shape == env.action_space.shape and u.dtype == np.float32
    assert np.all(np.abs(u) <= env.u_max)
    if name == "hold":      # the control: the reset's hold torque, unchanged
        np.testing.assert_allclose(u, info["hold_torque"].astype(np.float32))
    with pytest.raises(ValueError, match="one observation"):
        pol.predict(np.stack([obs, obs]))


def test_unknown_agent_and_kwargs(env):
    with pytest.raises(ValueError, match="robust-pid"):
        make_agent("magic", env)
    with pytest.raises(TypeError, match="robust-pid"):
        make_agent("robust-pid", env, colour=1)


def test_robust_pid_holds_and_reduces_a_small_set_point_error():
    env = BlindGraspEnv(hand="HandModel1", delta_r=[0, 0, 0.0, 0, 0, 0.1], horizon_s=3.0)
    res = run_episode(env, make_agent("robust-pid", env), seed=0)
    assert res.success, res.failure
    assert res.final_ori_error < 0.2 * 0.1           # the 0.1 rad step is mostly removed
    assert res.final_pos_error < 0.02                # and the weight does not drop the object


def test_zero_torque_loses_the_grasp():
    env = BlindGraspEnv(hand="HandModel1", horizon_s=2.0)
    res = run_episode(env, make_agent("zero", env), seed=0)
    assert not res.success and res.failure in ("contact_lost", "dropped")


def test_robust_pid_integrator_state_resets():
    env = BlindGraspEnv(hand="HandModel1")
    pol = make_agent("robust-pid", env)
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        u, _ = pol.predict(obs)
        obs, *_ = env.step(u)
    assert np.any(pol.integral != 0)
    pol.predict(obs, episode_start=np.array([True]))
    pol.reset()
    assert np.all(pol.integral == 0)


def test_random_policy_is_seeded(env):
    a, b = make_agent("random", env, seed=3), make_agent("random", env, seed=3)
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(a.predict(obs)[0], b.predict(obs)[0])


def test_settling_time():
    t = np.arange(10) * 0.1
    assert settling_time(t, np.array([5, 4, 3, 2, 1, 0.1, 0, 0, 0, 0]), 0.5) == pytest.approx(0.5)
    assert settling_time(t, np.ones(10), 0.5) is None


def test_evaluate_cli(tmp_path, capsys):
    out = tmp_path / "ev"
    rc = main(["evaluate", "--agent", "robust-pid,zero", "--env-kwargs", '{"horizon_s": 0.3}',
               "--out", str(out), "--json", str(out / "ev.json"), "--no-progress"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "robust-pid" in text and "zero" in text and "held" in text and "reached" in text
    data = json.loads((out / "ev.json").read_text())
    assert set(data["agents"]) == {"robust-pid", "zero"}
    assert (out / "robust-pid.png").stat().st_size > 1000
    ep = data["agents"]["robust-pid"]["episodes"][0]
    assert {"success", "failure", "max_required_friction", "cost_steps",
            "compute_us_per_step"} <= set(ep)


@pytest.mark.parametrize("argv,match", [
    (["evaluate", "--agent", "magic"], "unknown agent"),
    (["evaluate", "--env", "BlindGrasp/Nope-v0"], "cannot make"),
    (["evaluate", "--env-kwargs", "{bad"], "not valid JSON"),
])
def test_evaluate_cli_errors(argv, match, capsys):
    assert main(argv) == 2
    assert match in capsys.readouterr().err


def test_robust_tracking_follows_the_rose_curve_and_estimates_the_disturbance():
    env = BlindGraspEnv(hand="HandModel1", task="trajectory", horizon_s=2.0)
    pol = make_agent("robust-tracking", env, eps=0.0001)
    res = run_episode(env, pol, seed=0)
    assert res.success, res.failure
    assert np.linalg.norm(pol.eta) > 0          # the observer picked up the unknown weight
    assert res.rms_pos_error < 0.2


def test_robust_tracking_reference_matches_observation():
    env = BlindGraspEnv(hand="HandModel1", task="trajectory")
    pol = make_agent("robust-tracking", env)
    obs, _ = env.reset(seed=0)
    pol.reset()
    for k in range(3):
        r_obs = obs[env.obs_layout["r"]]
        r_pol = pol.reference(k * env.control_dt)[0]
        np.testing.assert_allclose(r_obs, r_pol, atol=1e-6)
        u, _ = pol.predict(obs)
        obs, *_ = env.step(u)


def test_object_weight_guess_reduces_the_initial_sag():
    """(4.46): feeding m̂_o g forward lets the PID hold the weight from the first step."""
    sags = {}
    for guess in (0.0, 0.11):
        env = BlindGraspEnv(hand="HandModel1", delta_r=[0] * 6, horizon_s=0.6)
        _, info0 = env.reset(seed=0)
        pol = make_agent("robust-pid", env, object_mass_guess=guess)
        res = run_episode(env, pol, seed=0)
        assert res.success
        sags[guess] = float(np.max(res.trace["e_p"]))
    assert sags[0.11] < 0.5 * sags[0.0]


def test_gravity_compensation_with_hand_gravity():
    """With hand gravity on, τ̂_g(q) from the nominal model keeps the grasp."""
    env = BlindGraspEnv(hand="HandModel1", hand_gravity=True, delta_r=[0] * 6, horizon_s=0.5)
    on = run_episode(env, make_agent("robust-pid", env, gravity_compensation=True), seed=0)
    off = run_episode(env, make_agent("robust-pid", env), seed=0)
    assert on.success
    assert on.final_pos_error < off.final_pos_error or not off.success


def test_nominal_gravity_torque_matches_simulator():
    import mujoco

    from blindgrasp_gym.models.nominal import NominalHand
    env = BlindGraspEnv(hand="HandModel1", hand_gravity=True)
    env.reset(seed=0)
    nom = NominalHand("HandModel1")
    q = env.data.qpos[:9].copy()
    nom.update(q)
    d = mujoco.MjData(env.model)
    d.qpos[:] = env.data.qpos
    mujoco.mj_forward(env.model, d)
    np.testing.assert_allclose(nom.gravity_torque(), d.qfrc_bias[:9], atol=1e-9)


def test_dither_adds_the_signal():
    env = BlindGraspEnv(hand="HandModel1")
    obs, _ = env.reset(seed=0)
    plain = make_agent("robust-pid", env)
    dith = make_agent("robust-pid", env, dither=(0.5, 10.0, 0.1))
    for k in range(3):
        u0, u1 = plain.act(obs), dith.act(obs)
        t = k * env.control_dt
        np.testing.assert_allclose(u1 - u0, 0.5 * np.sin(2 * np.pi * 10 * t) + 0.1, atol=1e-9)


def test_computed_torque_is_privileged_and_converges():
    env = BlindGraspEnv(hand="HandModel1", horizon_s=1.5)
    pol = make_agent("computed-torque", env)
    obs, _ = env.reset(seed=0)
    with pytest.raises(RuntimeError, match="privileged"):
        pol.predict(obs)
    res = run_episode(env, pol, seed=0)
    assert res.success and res.final_pos_error < 0.01 and res.final_ori_error < 0.05


def test_held_is_not_reached():
    """Filtered zero torque keeps the grasp (held) without going to the reference (not
    reached); the robust PID does both."""
    from blindgrasp_gym.evaluation import reach_tolerance
    from blindgrasp_gym.wrappers import GraspSafetyFilter

    env = GraspSafetyFilter(BlindGraspEnv(hand="HandModel1", horizon_s=1.0))
    zero = run_episode(env, make_agent("zero", env), seed=0)
    assert zero.success and not zero.reached
    assert zero.final_pos_error > reach_tolerance(1.0)[0] or zero.final_ori_error > 0.06
    pid_env = BlindGraspEnv(hand="HandModel1", horizon_s=3.0)
    pid = run_episode(pid_env, make_agent("robust-pid", pid_env), seed=0)
    assert pid.success and pid.reached


def test_robust_pid_error_limit_saturates_the_error_it_acts_on():
    """``error_limit=(p_max, γ_max)``: 10 cm from r the law acts as if r were p_max away
    along the same direction (e_p scaled to ‖e_p‖ = p_max; the orientation error, inside
    its limit here, untouched); inside the limits it is the thesis law."""
    from blindgrasp_gym.agents.blind_state import blind_state, task_error

    env = BlindGraspEnv(hand="HandModel1")
    obs, _ = env.reset(seed=0)
    base = env.unwrapped
    sat = make_agent("robust-pid", env, error_limit=(0.01, 1.0))
    thesis = make_agent("robust-pid", env)
    lay = sat.layout
    x = blind_state(thesis.nominal, obs, lay, thesis.order, base.R0).x
    far = np.array(obs, dtype=float)
    far[lay["r"]] = x - np.array([0.06, 0.0, -0.08, 0.02, 0.0, 0.0])      # ‖e_p‖ = 0.1 m
    e = task_error(x, far[lay["r"]])
    near = far.copy()
    r = far[lay["r"]].copy()
    r[:3] = x[:3] - 0.01 * e[:3] / np.linalg.norm(e[:3])
    near[lay["r"]] = r
    sat.reset()
    thesis.reset()
    u_sat, u_near = sat.act(far), thesis.act(near)
    np.testing.assert_allclose(u_sat, u_near, rtol=1e-9, atol=1e-12)
    thesis.reset()
    assert np.abs(thesis.act(far) - u_sat).max() > 1e-3             # the limit changed it
    loose = make_agent("robust-pid", env, error_limit=(1.0, 10.0))   # the set point's error
    thesis.reset()                                                    # is inside these
    np.testing.assert_array_equal(loose.act(obs), thesis.act(obs))  # inside: the thesis law
    with pytest.raises(ValueError, match="error_limit"):
        make_agent("robust-pid", env, error_limit=(0.0, 1.0))
