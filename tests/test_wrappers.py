import gymnasium as gym
import numpy as np
import pytest

import blindgrasp_gym  # noqa: F401
from blindgrasp_gym.wrappers import ObservationDict


def test_observation_dict_matches_layout():
    env = gym.make("BlindGrasp/HandModel1-SetPoint-v0")
    wrapped = ObservationDict(env)
    flat, _ = env.reset(seed=0)
    named, _ = wrapped.reset(seed=0)
    base = env.unwrapped
    for k, s in base.obs_layout.items():
        np.testing.assert_array_equal(named[k], flat[s])
    assert wrapped.observation_space.contains(named)
    np.testing.assert_allclose(named["e"], named["x"] - named["r"], atol=1e-6)


def test_observation_dict_rejects_other_envs():
    with pytest.raises(TypeError, match="BlindGrasp"):
        ObservationDict(gym.make("CartPole-v1"))


def test_safety_filter_checks_what_it_wraps_and_records_its_arguments():
    from gymnasium.wrappers import RescaleAction

    from blindgrasp_gym.wrappers import GraspSafetyFilter

    env = gym.make("BlindGrasp/HandModel1-SetPoint-v0", horizon_s=0.1)
    with pytest.raises(TypeError, match="flat BlindGrasp observation"):
        GraspSafetyFilter(ObservationDict(env))
    with pytest.raises(TypeError, match="joint torques"):
        GraspSafetyFilter(RescaleAction(env, -1.0, 1.0))
    with pytest.raises(TypeError, match="wraps a BlindGrasp environment"):
        GraspSafetyFilter(gym.make("Pendulum-v1"))
    f = GraspSafetyFilter(env, config="thesis", slip_margin=0.05)
    assert f._saved_kwargs == {"config": "thesis", "slip_margin": 0.05}
    spec = f.spec.additional_wrappers[-1]
    assert spec.name == "GraspSafetyFilter" and spec.kwargs == {"config": "thesis",
                                                                 "slip_margin": 0.05}
