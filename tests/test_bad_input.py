import gymnasium as gym
import mujoco
import numpy as np
import pytest

from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv


@pytest.fixture(scope="module")
def env():
    e = BlindGraspEnv(hand="HandModel1")
    e.reset(seed=0)
    return e


@pytest.mark.parametrize("bad,match", [
    (np.full(9, np.nan, np.float32), "NaN or inf"),
    (np.array([np.inf] + [0.0] * 8, np.float32), "NaN or inf"),
    (np.zeros(8, np.float32), "shape"),
    (np.zeros((9, 1), np.float32), "shape"),
    (np.zeros(9, np.int64), "dtype"),
    (np.array(["a"] * 9), "dtype"),
])
def test_bad_actions_raise(env, bad, match):
    with pytest.raises(ValueError, match=match):
        env.step(bad)


def test_out_of_range_is_clipped_and_reported(env):
    env.reset(seed=0)
    a = np.full(9, 1e3, np.float32)
    _, _, _, _, info = env.step(a)
    assert info["action_clipped"] is True
    np.testing.assert_allclose(info["torque"], env.u_max)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(9, np.float32))
    assert info["action_clipped"] is False


@pytest.mark.parametrize("kwargs,exc,match", [
    ({"colour": "red"}, TypeError, "colour"),
    ({"tactile": "yes"}, TypeError, "tactile"),
    ({"object_mass": -1.0}, ValueError, "object_mass"),
    ({"friction": 0.0}, ValueError, "friction"),
    ({"hand": "Shadow"}, ValueError, "HandModel1"),
    ({"task": "juggle"}, ValueError, "setpoint"),
    ({"object": "teapot"}, ValueError, "cube_026"),
    ({"delta_r": [0, 0, 1]}, ValueError, "delta_r"),
    ({"control_dt": 0.0033}, ValueError, "multiple"),
    ({"tactile_noise": {"colour": 1}}, ValueError, "tactile_noise"),
    ({"render_mode": "ascii"}, ValueError, "render_mode"),
    ({"task": "trajectory", "delta_r": [0] * 6}, ValueError, "setpoint"),
])
def test_bad_kwargs(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        BlindGraspEnv(**kwargs)


def test_bad_kwargs_through_make():
    with pytest.raises(TypeError, match="unexpected keyword argument 'colour'"):
        gym.make("BlindGrasp/HandModel1-SetPoint-v0", colour="red")


def test_unknown_keyword_is_pythons_standard_type_error():
    """Libraries parse this exact wording (TorchRL drops ``frameskip`` only on it), and the
    parameters are visible to ``inspect.signature``."""
    import inspect

    with pytest.raises(TypeError, match=r"__init__\(\) got an unexpected keyword argument "
                                        r"'frameskip'"):
        BlindGraspEnv(frameskip=2)
    params = inspect.signature(BlindGraspEnv).parameters
    assert {"hand", "task", "tactile", "randomize", "horizon_s"} <= set(params)
    assert all(p.kind is inspect.Parameter.KEYWORD_ONLY for p in params.values())


def test_unstable_simulation_ends_episode():
    env = BlindGraspEnv(hand="HandModel1")
    env.reset(seed=0)
    # Corrupt the physics: an absurd joint velocity makes the integrator blow up.
    env.data.qvel[:] = 1e12
    obs, reward, terminated, truncated, info = env.step(np.zeros(9, np.float32))
    assert terminated and not truncated
    assert info["failure"] == "unstable"
    assert np.all(np.isfinite(obs))


def test_unstable_detected_from_warning():
    env = BlindGraspEnv(hand="HandModel1")
    env.reset(seed=0)
    env.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number += 1
    *_, terminated, _, info = env.step(np.zeros(9, np.float32))
    assert terminated and info["failure"] == "unstable"
