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
