import numpy as np
import pytest

from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv

HANDS = ["HandModel1", "Allegro10x", "Allegro"]


@pytest.fixture(scope="module")
def hm1():
    env = BlindGraspEnv(hand="HandModel1")
    env.reset(seed=0)
    yield env
    env.close()


def hold(env, info):
    return np.asarray(info["hold_torque"], dtype=np.float32)
