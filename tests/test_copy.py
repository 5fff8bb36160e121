"""``copy.deepcopy`` of an env steps identically to the original; pickling gives a fresh env."""

import copy
import pickle

import numpy as np
import pytest

from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv


@pytest.mark.parametrize("kwargs", [dict(hand="HandModel1", randomize=True, tactile_noise=0.02),
                                    dict(hand="Allegro", task="disturbance"),
                                    dict(hand="Allegro10x", contact="ideal")])
def test_deepcopy_steps_identically(kwargs):
    env = BlindGraspEnv(horizon_s=1.0, **kwargs)
    obs, info = env.reset(seed=5)
    rng = np.random.default_rng(0)
    u = info["hold_torque"]
    for _ in range(20):          # into the episode first: timers, task time, warm start
        env.step((u + 0.05 * env.u_max * rng.standard_normal(u.shape)).astype(np.float32))
    twin = copy.deepcopy(env)
    assert twin.data is not env.data and twin.model is not env.model
    assert twin.snapshot_backend == env.snapshot_backend
    for _ in range(40):
        a = (u + 0.05 * env.u_max * rng.standard_normal(u.shape)).astype(np.float32)
        o1, r1, t1, tr1, i1 = env.step(a)
        o2, r2, t2, tr2, i2 = twin.step(a)
        np.testing.assert_array_equal(o1, o2)
        assert (r1, t1, tr1) == (r2, t2, tr2)
        np.testing.assert_array_equal(i1["object_pos"], i2["object_pos"])
        if t1 or tr1:
            break
    # the copy is independent: stepping it does not move the original
    q = env.data.qpos.copy()
    twin.step(np.zeros(env.n_joints, np.float32))
    np.testing.assert_array_equal(env.data.qpos, q)


def test_pickle_gives_a_fresh_env_with_the_same_arguments():
    env = BlindGraspEnv(hand="HandModel1", horizon_s=0.5, tactile_noise=0.01)
    env.reset(seed=1)
    back = pickle.loads(pickle.dumps(env))
    assert back.horizon_s == 0.5 and back._noisy
    o1, _ = back.reset(seed=1)
    o2, _ = BlindGraspEnv(hand="HandModel1", horizon_s=0.5, tactile_noise=0.01).reset(seed=1)
    np.testing.assert_array_equal(o1, o2)


def test_the_safety_filter_pickles_with_its_settings_and_refuses_deepcopy():
    import gymnasium as gym

    from blindgrasp_gym.wrappers import GraspSafetyFilter, cubic, linear

    assert pickle.loads(pickle.dumps(cubic(3.0))) == cubic(3.0)
    assert cubic(3.0)(2.0) == 24.0 and linear(2.0).derivative(5.0) == 2.0
    env = gym.make("BlindGrasp/HandModel1-SetPoint-v0", horizon_s=0.1)
    f = GraspSafetyFilter(env, config="thesis", alpha2=cubic(3.0), slip_margin=0.05)
    f.reset(seed=0)
    back = pickle.loads(pickle.dumps(f))
    assert isinstance(back, GraspSafetyFilter)
    assert back.filter.settings.alpha2 == cubic(3.0) and back.filter.settings.slip_margin == 0.05
    obs, info = back.reset(seed=0)
    obs, *_ = back.step(info["hold_torque"].astype(np.float32))
    with pytest.raises(TypeError, match="deep-copied"):
        copy.deepcopy(f)


def test_the_filter_report_deep_copies_its_mutable_values_and_shares_the_rest():
    """SB3 deep-copies each step's info: the report's own deep copy gives equal values, copies
    its arrays, lists and barrier values (deferred or made), deep-copies anything else mutable,
    and pickles as the dict it is."""
    from blindgrasp_gym.wrappers import GraspSafetyFilter
    from blindgrasp_gym.wrappers.safety_filter import BarrierValues, FilterReport

    env = GraspSafetyFilter(BlindGraspEnv(hand="HandModel1", horizon_s=1.0))
    obs, info = env.reset(seed=0)
    for _ in range(3):
        obs, _, _, _, info = env.step(info.get("hold_torque", np.zeros(9)).astype(np.float32))
    rep = info["safety_filter"]
    assert type(rep) is FilterReport and isinstance(rep["barriers"], BarrierValues)
    rep["extra"] = {"nested": [1.0]}            # a mutable value of no kind it knows
    for made in (False, True):
        if made:
            assert len(rep["barriers"]) > 0      # reading makes the barrier values
        twin = copy.deepcopy(rep)
        assert type(twin) is FilterReport and list(twin) == list(rep)
        for k, v in rep.items():
            w = twin[k]
            if isinstance(v, np.ndarray):
                np.testing.assert_array_equal(w, v)
                assert w is not v
            else:
                assert w == v
            if isinstance(v, (list, dict, np.ndarray)):
                assert w is not v, k
        assert twin["extra"]["nested"] is not rep["extra"]["nested"]
        twin["u"][:] = np.nan
        twin["active"].append("not a row")
        assert np.isfinite(rep["u"]).all() and "not a row" not in rep["active"]
        back = pickle.loads(pickle.dumps(rep))
        assert type(back) is FilterReport and list(back["barriers"]) == list(rep["barriers"])
        np.testing.assert_array_equal(list(back["barriers"].values()),   # NaN where a row has
                                      list(rep["barriers"].values()))     # no B: equal here


def test_barrier_values_pickle_deferred_and_make_the_same_entries():
    """A report's barrier values pickle as their names and two arrays while not made yet (a
    vector env's workers pickle each step's info), and unpickle deferred: once made, the same
    entries as the original's, the no-slip rows' margins included."""
    from blindgrasp_gym.wrappers import GraspSafetyFilter

    env = GraspSafetyFilter(BlindGraspEnv(hand="Allegro", horizon_s=1.0))
    obs, info = env.reset(seed=1)
    hold = info["hold_torque"].astype(np.float32)
    for _ in range(5):
        obs, _, _, _, info = env.step(hold)
    from blindgrasp_gym.wrappers.safety_filter import BarrierValues

    bars = info["safety_filter"]["barriers"]
    if env.filter.backend == "python":      # (the NumPy rows make their values at once)
        vals = dict(bars.items())
        bars = BarrierValues.deferred(list(vals), np.array([v[0] for v in vals.values()]),
                                      np.array([v[1] for v in vals.values()]))
        info["safety_filter"]["barriers"] = bars
    assert bars._parts is not None                      # deferred: nothing read it yet
    blob = pickle.dumps(info["safety_filter"])
    back = pickle.loads(blob)["barriers"]
    assert back._parts is not None                      # still deferred after the trip
    made, made_back = dict(bars.items()), dict(back.items())
    assert list(made) == list(made_back) and any(k.startswith("slip/") for k in made)
    np.testing.assert_array_equal(np.array(list(made_back.values())),
                                  np.array(list(made.values())))
    again = pickle.loads(pickle.dumps(bars))            # made values pickle as their entries
    assert list(again) == list(made)
    np.testing.assert_array_equal(np.array(list(again.values())), np.array(list(made.values())))


def test_a_deferred_slip_margin_pickles_nan_where_the_finger_does_not_touch():
    from blindgrasp_gym.wrappers.safety_filter import BarrierValues, _SlipMargin

    names = [f"slip/f{i}/{j}" for i in range(2) for j in range(2)]
    margin = _SlipMargin(np.array([True, False]), 2, np.array([0.1, 0.2, 0.3, 0.4]))
    bars = BarrierValues.deferred(names, margin, (np.nan,) * 4)   # type: ignore[arg-type]
    back = pickle.loads(pickle.dumps(bars))
    h = [v[0] for v in back.values()]
    assert list(back) == names and h[:2] == [0.1, 0.2] and np.isnan(h[2:]).all()
