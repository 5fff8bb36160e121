import numpy as np
import pytest

from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv


def test_dropped_when_the_hand_opens():
    # A long grace time so that losing contact is not what ends the episode.
    env = BlindGraspEnv(hand="HandModel1", contact_grace_s=10.0)
    env.reset(seed=0)
    # Open every finger: flexion joints (f*_j0, f*_j2) pushed to their lower limits.
    u = np.zeros(9, np.float32)
    u[[0, 2, 3, 5, 6, 8]] = -env.u_max
    for _ in range(1000):
        _, reward, term, trunc, info = env.step(u)
        if term:
            break
    assert term and info["failure"] == "dropped"
    assert info["reward_failure"] == -10.0


def test_contact_lost_after_grace_time():
    env = BlindGraspEnv(hand="HandModel1", contact_grace_s=0.03)
    _, info = env.reset(seed=0)
    u = info["hold_torque"].astype(np.float32)
    u[[0, 2]] = -0.3 * env.u_max  # open one finger; the other two keep holding
    first_lost, ended = None, None
    for k in range(1000):
        _, _, term, _, info = env.step(u)
        if first_lost is None and not info["contact_found"].all():
            first_lost = k
            assert info["cost"] == 1.0
        if term:
            ended = k
            break
    assert info["failure"] == "contact_lost"
    assert (ended - first_lost) * env.control_dt >= 0.03 - 1e-9


def test_reset_that_cannot_grasp_says_why():
    env = BlindGraspEnv(hand="HandModel1", object={"shape": "box", "size": [1.5, 1.5, 1.5],
                                                  "mass": 0.1})
    with pytest.raises(RuntimeError, match="could not settle a grasp"):
        env.reset(seed=0)


def test_joint_limit_violation_costs():
    env = BlindGraspEnv(hand="HandModel1", contact_grace_s=10.0)
    env.reset(seed=0)
    u = np.zeros(9, np.float32)
    u[[0, 3, 6]] = -env.u_max  # drive base flexion past q_min = 0
    costs = []
    for _ in range(400):
        _, _, term, _, info = env.step(u)
        costs.append((info["cost"], float(np.min(info["joint_margin"]))))
        if term:
            break
    assert any(c == 1.0 and jm < -1e-3 for c, jm in costs)
