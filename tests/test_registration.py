import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import blindgrasp_gym  # noqa: F401  (registers the ids)
from blindgrasp_gym.registration import env_ids


def test_ids_registered():
    ids = env_ids()
    assert len(ids) == 15
    for env_id in ids:
        assert env_id in gym.registry
    assert "BlindGrasp/HandModel1-SetPoint-v0" in ids
    assert "BlindGrasp/Allegro10x-SetPoint-v0" in ids
    assert "BlindGrasp/Allegro-SetPoint-v1" in ids


def test_legacy_allegro_ids_keep_the_bare_links():
    from blindgrasp_gym.registration import legacy_env_ids
    assert "BlindGrasp/Allegro-SetPoint-v0" in legacy_env_ids()
    old = gym.make("BlindGrasp/Allegro-SetPoint-v0").unwrapped
    new = gym.make("BlindGrasp/Allegro-SetPoint-v1").unwrapped
    assert np.all(old.model.dof_armature == 0.0)
    assert np.all(new.model.dof_armature[:16] > 0.0)
    assert old.observation_space == new.observation_space


@pytest.mark.parametrize("env_id", env_ids())
def test_check_env(env_id):
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_module_prefix_form():
    env = gym.make("blindgrasp_gym:BlindGrasp/HandModel1-Disturbance-v0")
    obs, _ = env.reset(seed=1)
    assert obs.shape == env.observation_space.shape
    env.close()


def test_unknown_id_raises():
    with pytest.raises(gym.error.Error):
        gym.make("BlindGrasp/NoSuchHand-SetPoint-v0")


@pytest.mark.parametrize("hand", ["HandModel1", "Allegro10x"])
def test_seeded_determinism(hand):
    def rollout():
        env = gym.make(f"BlindGrasp/{hand}-SetPoint-v0", randomize=True, tactile_noise=0.01)
        obs, info = env.reset(seed=123)
        rng = np.random.default_rng(5)
        out = [obs]
        u0 = info["hold_torque"]
        for _ in range(20):
            a = (u0 + 0.01 * env.unwrapped.u_max * rng.standard_normal(u0.shape)).astype(
                np.float32)
            obs, *_ = env.step(a)
            out.append(obs)
        env.close()
        return np.array(out)

    a, b = rollout(), rollout()
    np.testing.assert_array_equal(a, b)


def test_different_seeds_differ():
    env = gym.make("BlindGrasp/HandModel1-SetPoint-v0", randomize=True)
    o1, _ = env.reset(seed=1)
    o2, _ = env.reset(seed=2)
    assert not np.array_equal(o1, o2)


def test_pickle_and_copy():
    env = gym.make("BlindGrasp/HandModel1-SetPoint-v0").unwrapped
    env.reset(seed=0)
    env2 = pickle.loads(pickle.dumps(env))
    o1, _ = env.reset(seed=3)
    o2, _ = env2.reset(seed=3)
    np.testing.assert_array_equal(o1, o2)
    env3 = copy.deepcopy(env)
    assert env3.observation_space == env.observation_space


def test_render_rgb_array():
    env = gym.make("BlindGrasp/HandModel1-SetPoint-v0", render_mode="rgb_array", width=96,
                   height=64)
    env.reset(seed=0)
    try:
        img = env.render()
    except Exception as exc:  # pragma: no cover - depends on an OpenGL backend
        pytest.fail(f"offscreen rendering failed: {exc}")
    assert img.shape == (64, 96, 3)
    assert img.std() > 0  # something was drawn
    env.close()


def test_gymnasium_vector_env_stacks_observations_and_infos():
    env = gym.make_vec("BlindGrasp/HandModel1-SetPoint-v0", num_envs=2,
                       vectorization_mode="sync")
    obs, info = env.reset(seed=0)
    assert obs.shape == (2, env.single_observation_space.shape[0])
    obs, reward, term, trunc, info = env.step(np.zeros((2, 9), np.float32))
    assert reward.shape == (2,) and info["contact_found"].shape == (2, 3)
    assert info["contact_found"].dtype == bool and info["object_pos"].shape == (2, 3)
    env.close()


def test_list_shows_every_registered_id_and_marks_hardware_and_legacy(capsys):
    """`blindgrasp list` prints the 15 current ids, then the hardware id and the legacy ids,
    each marked, and every one of them is registered."""
    from blindgrasp_gym.cli import main
    from blindgrasp_gym.registration import HARDWARE_ID, legacy_env_ids

    assert main(["list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[:15] == env_ids()
    marked = {line.split()[0]: line for line in lines[15:]}
    assert "(hardware" in marked[HARDWARE_ID]
    for env_id in legacy_env_ids():
        assert "(legacy" in marked[env_id]
    assert set(marked) == {HARDWARE_ID, *legacy_env_ids()}
    assert all(line.split()[0] in gym.registry for line in lines)
