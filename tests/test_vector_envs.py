"""``gymnasium.make_vec`` for the simulated ids, with and without the safety filter: fresh arrays
from step and reset (same-step autoreset relies on it) and stacked infos, filter report too."""

import gymnasium as gym
import numpy as np
import pytest

import blindgrasp_gym  # noqa: F401
from blindgrasp_gym.registration import VERSIONS
from blindgrasp_gym.wrappers import GraspSafetyFilter


@pytest.mark.parametrize("mode", ["sync", "async"])
@pytest.mark.parametrize("hand", ["HandModel1", "Allegro"])
def test_make_vec_with_and_without_the_filter(mode, hand):
    env_id = f"BlindGrasp/{hand}-SetPoint-v{VERSIONS[hand]}"
    for wrappers in (None, [GraspSafetyFilter]):
        envs = gym.make_vec(env_id, num_envs=2, vectorization_mode=mode, wrappers=wrappers,
                            horizon_s=0.02)
        try:
            obs, info = envs.reset(seed=[0, 1])
            first = obs.copy()
            m = envs.single_action_space.shape[0]
            done = np.zeros(2, dtype=bool)
            for _ in range(12):        # past the 0.02 s horizon: both envs autoreset
                nxt, r, term, trunc, info = envs.step(np.zeros((2, m), np.float32))
                assert not np.shares_memory(nxt, obs)
                done |= term | trunc
                obs = nxt
            np.testing.assert_array_equal(first, envs.reset(seed=[0, 1])[0])
            assert done.all()
            assert info["time"].shape == (2,) and info["object_pos"].shape == (2, 3)
            if wrappers:
                assert info["safety_filter"]["u"].shape == (2, m)
        finally:
            envs.close()
