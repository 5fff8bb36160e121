"""``gymnasium.make_vec`` for the simulated ids, with and without the safety filter: Gymnasium's
sync and async vector envs and the registered ``BlindGraspVectorEnv`` (mode
``vector_entry_point``, on worker threads or processes) give the same trajectories as single
envs, with fresh arrays from step and reset (same-step autoreset relies on it) and stacked infos,
filter report too."""

import gc
import sys
import threading
import types

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import AlreadyPendingCallError, NoAsyncCallError
from gymnasium.vector import AutoresetMode

import blindgrasp_gym  # noqa: F401
from blindgrasp_gym.info_batch import InfoLayout
from blindgrasp_gym.registration import VERSIONS
from blindgrasp_gym.vector import BACKENDS, DEFAULT_BACKEND, BlindGraspVectorEnv
from blindgrasp_gym.wrappers import GraspSafetyFilter

ENV_ID = "BlindGrasp/HandModel1-SetPoint-v0"


def make_vec(env_id, mode, wrappers=None, autoreset_mode=AutoresetMode.NEXT_STEP, num_envs=2,
             **kwargs):
    """make_vec in ``mode``: the vector entry point takes its wrappers and autoreset mode as
    keywords (Gymnasium refuses ``wrappers=`` and ``vector_kwargs`` there); ``"vector-thread"``
    and ``"vector-process"`` are the vector entry point with that backend."""
    if mode.startswith("vector"):
        if mode != "vector_entry_point":
            kwargs["backend"] = mode.split("-")[1]
        return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                            env_wrappers=wrappers or (), autoreset_mode=autoreset_mode,
                            **kwargs)
    return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode=mode, wrappers=wrappers,
                        vector_kwargs={"autoreset_mode": autoreset_mode}, **kwargs)


VEC_MODES = [f"vector-{b}" for b in BACKENDS]
MODES = ["sync", "async", *VEC_MODES]


def worker_threads():
    return [t for t in threading.enumerate() if t.name.startswith("BlindGraspVectorEnv-")]


def assert_same(a, b, where="info"):
    """Equal values, dtypes, shapes and key order, nested dicts and object arrays included."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and list(a) == list(b), (where, list(a), list(b))
        for k in a:
            assert_same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray), where
        assert (a.dtype, a.shape) == (b.dtype, b.shape), (where, a.dtype, b.dtype)
        if a.dtype == object:
            for x, y in zip(a, b):
                assert_same(x, y, where)
        else:
            np.testing.assert_array_equal(a, b, err_msg=where)
    elif isinstance(a, float) and np.isnan(a):
        assert isinstance(b, float) and np.isnan(b), where
    elif isinstance(a, tuple):
        assert isinstance(b, tuple) and len(a) == len(b), where
        for x, y in zip(a, b):
            assert_same(x, y, where)
    else:
        assert type(a) is type(b) and a == b, (where, a, b)


def actions(steps, m, u_max, seed=7):
    """Small seeded torques around zero for two envs (the same sequence for every mode)."""
    rng = np.random.default_rng(seed)
    return (0.02 * u_max * rng.standard_normal((steps, 2, m))).astype(np.float32)


def rollout(envs, us, seed):
    out = [envs.reset(seed=seed)]
    for u in us:
        out.append(envs.step(u))
    return out


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("hand", ["HandModel1", "Allegro"])
def test_make_vec_with_and_without_the_filter(mode, hand):
    env_id = f"BlindGrasp/{hand}-SetPoint-v{VERSIONS[hand]}"
    for wrappers in (None, [GraspSafetyFilter]):
        envs = make_vec(env_id, mode, wrappers, horizon_s=0.02)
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


def test_make_vec_builds_the_registered_vector_env_by_default():
    envs = gym.make_vec(ENV_ID, num_envs=2, horizon_s=0.02)
    try:
        assert isinstance(envs.unwrapped, BlindGraspVectorEnv)
        assert envs.unwrapped.backend == DEFAULT_BACKEND
        assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
        assert envs.observation_space.shape == (2, envs.single_observation_space.shape[0])
    finally:
        envs.close()


@pytest.mark.parametrize("wrappers", [None, [GraspSafetyFilter]], ids=["plain", "filter"])
def test_sync_async_and_vector_entry_point_give_the_same_trajectories(wrappers):
    """Two episodes each (0.03 s horizon, next-step autoreset), randomized objects: every
    observation, reward, flag and info entry (dtypes and ``_key`` masks too) is the same in the
    three vector envs. Timings (the filter's solve time) aside."""
    runs = {}
    for mode in MODES:
        envs = make_vec(ENV_ID, mode, wrappers, horizon_s=0.03, randomize=True)
        try:
            us = actions(24, envs.single_action_space.shape[0], 10.0)
            runs[mode] = rollout(envs, us, seed=[3, 11])
        finally:
            envs.close()
    for run in runs.values():
        for out in run:
            for report, key in (("safety_filter", "solve_time_s"),
                                ("safety_filter_episode", "time_s")):
                if report in out[-1]:
                    out[-1][report][key] = None
    for mode in MODES[1:]:
        assert len(runs[mode]) == len(runs["sync"])
        for k, (a, b) in enumerate(zip(runs["sync"], runs[mode])):
            for x, y in zip(a, b):
                assert_same(x, y, f"{mode} step {k}")


@pytest.mark.parametrize("mode", VEC_MODES)
def test_vector_entry_point_matches_single_envs(mode):
    """Each sub-env of the vector env is the single env with that seed, autoreset after its
    episode ends, and the batched info holds each one's privileged entries."""
    us = actions(24, 9, 10.0)
    envs = make_vec(ENV_ID, mode, horizon_s=0.03, randomize=True)
    try:
        run = rollout(envs, us, seed=5)
    finally:
        envs.close()
    for i in range(2):
        env = gym.make(ENV_ID, horizon_s=0.03, randomize=True)
        obs, info = env.reset(seed=5 + i)
        np.testing.assert_array_equal(run[0][0][i], obs)
        np.testing.assert_array_equal(run[0][1]["hold_torque"][i], info["hold_torque"])
        ended = False
        for k, u in enumerate(us, start=1):
            if ended:
                obs, info = env.reset()
                reward, term, trunc = 0.0, False, False
            else:
                obs, reward, term, trunc, info = env.step(u[i])
            ended = term or trunc
            vobs, vreward, vterm, vtrunc, vinfo = run[k]
            np.testing.assert_array_equal(vobs[i], obs)
            assert (vreward[i], vterm[i], vtrunc[i]) == (reward, term, trunc)
            for key in ("object_pos", "object_quat", "contact_forces", "time", "object_name"):
                assert vinfo[f"_{key}"][i]
                assert_same(np.asarray(vinfo[key][i]), np.asarray(info[key]), key)
        env.close()


@pytest.mark.parametrize("mode", MODES)
def test_same_step_autoreset_keeps_the_real_final_observation(mode):
    """Same-step autoreset, 2 envs over several resets: ``final_obs`` is the last observation
    of the ended episode (as a single env returns it), the step's observation the new
    episode's first, and ``final_info`` the ended step's info."""
    horizon = 0.012                                   # 4 steps an episode
    envs = make_vec(ENV_ID, mode, autoreset_mode=AutoresetMode.SAME_STEP, horizon_s=horizon,
                    randomize=True)
    singles = [gym.make(ENV_ID, horizon_s=horizon, randomize=True) for _ in range(2)]
    try:
        us = actions(13, 9, 10.0)
        envs.reset(seed=[21, 22])
        for i, env in enumerate(singles):
            env.reset(seed=21 + i)
        finals = 0
        for u in us:
            obs, reward, term, trunc, info = envs.step(u)
            for i, env in enumerate(singles):
                s_obs, s_reward, s_term, s_trunc, s_info = env.step(u[i])
                assert reward[i] == s_reward and term[i] == s_term and trunc[i] == s_trunc
                if s_term or s_trunc:
                    finals += 1
                    assert info["_final_obs"][i]
                    np.testing.assert_array_equal(info["final_obs"][i], s_obs)
                    assert info["final_info"]["time"][i] == s_info["time"]
                    np.testing.assert_array_equal(info["final_info"]["object_pos"][i],
                                                  s_info["object_pos"])
                    s_obs, _ = env.reset()
                elif "final_obs" in info:
                    assert not info["_final_obs"][i] and info["final_obs"][i] is None
                np.testing.assert_array_equal(obs[i], s_obs)
        assert finals == 6                             # 3 resets of each env
    finally:
        envs.close()
        for env in singles:
            env.close()


def test_seeds_per_sub_env():
    """An int seed gives sub-env i the seed ``seed + i``, a list one seed each; the same seeds
    give the same first observations, other seeds others."""
    envs = make_vec(ENV_ID, "vector_entry_point", horizon_s=0.03, randomize=True)
    try:
        a, _ = envs.reset(seed=40)
        b, _ = envs.reset(seed=[40, 41])
        c, _ = envs.reset(seed=[41, 40])
        assert envs.np_random_seed == (41, 40)
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(c, b[::-1])
        assert not np.array_equal(a[0], a[1])
        with pytest.raises(ValueError):
            envs.reset(seed=[1, 2, 3])
    finally:
        envs.close()


@pytest.mark.parametrize("mode", VEC_MODES)
def test_vector_entry_point_call_attributes_errors_and_reset_mask(mode):
    envs = make_vec(ENV_ID, mode, horizon_s=0.03, autoreset_mode=AutoresetMode.DISABLED)
    try:
        obs, _ = envs.reset(seed=[1, 2])
        assert envs.get_attr("n_joints") == (9, 9)
        assert envs.call("snapshot_backend") == envs.get_attr("snapshot_backend")
        envs.set_attr("contact_grace_s", [0.5, 0.25])
        assert envs.get_attr("contact_grace_s") == (0.5, 0.25)
        bad = np.zeros((2, 9), np.float32)
        for i in (0, 1):                  # an error of the caller's sub-env, then a worker's
            bad[:] = 0.0
            bad[i, 0] = np.nan
            with pytest.raises(ValueError) as raised:
                envs.step(bad)
            assert any(f"in sub-env {i} of a BlindGraspVectorEnv" in note
                       for note in getattr(raised.value, "__notes__", [f"sub-env {i}"]))
        envs.step_async(np.zeros((2, 9), np.float32))            # still stepping
        with pytest.raises(AlreadyPendingCallError):
            envs.reset()
        moved, *_ = envs.step_wait()
        with pytest.raises(NoAsyncCallError):
            envs.step_wait()
        again, info = envs.reset(seed=[1, 2], options={"reset_mask": np.array([False, True])})
        np.testing.assert_array_equal(again[1], obs[1])
        np.testing.assert_array_equal(again[0], moved[0])        # not reset
        assert list(info["_time"]) == [False, True]
        with pytest.raises(ValueError):
            envs.call("step", np.zeros(9))
    finally:
        envs.close()
    assert envs.closed
    with pytest.raises(RuntimeError):
        envs.step(np.zeros((2, 9), np.float32))


def test_info_layout_batches_as_gymnasium_does():
    """InfoLayout's stacked dict equals VectorEnv._add_info's for numbers of every kind, arrays,
    nested dicts and objects; an info that does not fit is refused."""
    def info(k):
        return {"t": 0.1 * k, "n": k, "flag": bool(k % 2), "f32": np.float32(k),
                "arr": np.arange(3.0) + k, "mask": np.array([k > 1, True]), "name": f"e{k}",
                "none": None, "rows": [k, k], "pair": (k, 0.5), "empty": {},
                "nested": {"x": np.ones((2, 2)) * k, "why": None, "deep": {"y": k}}}

    infos = [info(1), info(2), info(3)]
    layout = InfoLayout.of(infos[0], 3)
    block = np.zeros(layout.nbytes, np.uint8)
    objects = [layout.writer(block, i)(d) for i, d in enumerate(infos)]
    vec = gym.vector.SyncVectorEnv([lambda: gym.make(ENV_ID)] * 3)
    try:
        expected: dict = {}
        for i, d in enumerate(infos):
            expected = vec._add_info(expected, d, i)
            assert_same(layout.read(block, i, objects[i]), d)
        assert_same(layout.stacker(block)(objects), expected)
    finally:
        vec.close()
    write = layout.writer(block, 0)
    assert write({**infos[0], "extra": 1.0}) is None          # another key set
    assert write({**infos[0], "t": 1}) is None                 # float -> int
    assert write({**infos[0], "none": 2.0}) is None            # object -> number
    assert write({**infos[0], "arr": np.zeros(4)}) is None     # another shape
    assert write({**infos[0], "mask": np.zeros(2)}) is None    # another dtype
    assert write({**infos[0], "nested": {"x": np.ones((2, 2))}}) is None
    assert InfoLayout.of({"final_obs": np.zeros(3)}, 2) is None


@pytest.mark.parametrize("mode", VEC_MODES)
def test_vector_entry_point_renders_after_its_caller_has_rendered(mode):
    """Sub-env 0 renders in the calling thread; a second vector env's workers still render
    (with a render mode worker processes are spawned, not forked from a process with an OpenGL
    context; a worker thread renders in its own context)."""
    for _ in range(2):
        envs = make_vec(ENV_ID, mode, render_mode="rgb_array", width=32, height=24)
        try:
            envs.reset(seed=0)
            frames = envs.render()
            assert [f.shape for f in frames] == [(24, 32, 3)] * 2
            assert all(f.std() > 0 for f in frames)
        finally:
            envs.close()


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("num_envs", [1, 3])
def test_vector_entry_point_equals_sync_for_other_counts(num_envs, backend):
    """One sub-env (no worker) and three (two workers, the info slots of each): the same steps
    as SyncVectorEnv's."""
    runs = []
    for mode in ("sync", "vector_entry_point"):
        kwargs = {"backend": backend} if mode != "sync" else {}
        envs = gym.make_vec(ENV_ID, num_envs=num_envs, vectorization_mode=mode, horizon_s=0.03,
                            randomize=True, **kwargs)
        try:
            rng = np.random.default_rng(2)
            us = (0.2 * rng.standard_normal((14, num_envs, 9))).astype(np.float32)
            out = [envs.reset(seed=8)]
            out += [envs.step(u) for u in us]
            runs.append(out)
        finally:
            envs.close()
    for k, (a, b) in enumerate(zip(*runs)):
        for x, y in zip(a, b):
            assert_same(x, y, f"step {k}")


def _without_timings(run):
    """The filter's timings out of a rollout's infos (they differ between any two runs)."""
    for out in run:
        for report, key in (("safety_filter", "solve_time_s"),
                            ("safety_filter_episode", "time_s")):
            if report in out[-1]:
                out[-1][report][key] = None
    return run


@pytest.mark.parametrize("wrappers", [None, [GraspSafetyFilter]], ids=["plain", "filter"])
def test_worker_threads_step_each_sub_env_as_a_serial_run_does(wrappers):
    """Three sub-envs on the thread backend, each with its own seed and actions (randomized
    objects, tactile noise: the envs' own RNGs and scratch arrays at work), with Python's thread
    switch interval at 1 us so that the threads interleave everywhere, not only inside MuJoCo:
    every observation, reward, flag and info entry is bit-identical to SyncVectorEnv's serial
    run. A buffer, RNG or cache that two sub-envs shared would show here."""
    kwargs = dict(horizon_s=0.03, randomize=True, tactile_noise=0.05, num_envs=3)
    rng = np.random.default_rng(5)
    us = (0.02 * 10.0 * rng.standard_normal((22, 3, 9))).astype(np.float32)
    runs = {}
    interval = sys.getswitchinterval()
    for mode in ("sync", "vector-thread"):
        envs = make_vec(ENV_ID, mode, wrappers, **kwargs)
        sys.setswitchinterval(1e-6)
        try:
            runs[mode] = _without_timings(rollout(envs, us, seed=[4, 9, 2]))
        finally:
            sys.setswitchinterval(interval)
            envs.close()
    assert any(out[2].any() or out[3].any() for out in runs["sync"][1:])   # autoresets too
    for k, (a, b) in enumerate(zip(runs["sync"], runs["vector-thread"])):
        for x, y in zip(a, b):
            assert_same(x, y, f"step {k}")


class _Outermost(gym.Wrapper):
    """Gives ``get_attr("outermost")`` the sub-env itself (the thread backend returns objects
    as they are)."""

    @property
    def outermost(self):
        return self


_IMMUTABLE = (type, types.ModuleType, types.BuiltinFunctionType, str, bytes, int, float, bool,
              complex, type(None), types.CodeType)


def _object_graph(*roots):
    """Every object reachable from ``roots`` (by id), through instances, containers, arrays'
    bases and closures, not into classes and modules."""
    seen, stack = {}, list(roots)
    while stack:
        o = stack.pop()
        if isinstance(o, _IMMUTABLE) or id(o) in seen:
            continue
        seen[id(o)] = o
        if isinstance(o, types.FunctionType):
            stack.extend(c.cell_contents for c in o.__closure__ or ())
            stack.extend(o.__defaults__ or ())
        elif _immutable(o) and hasattr(o, "__dict__"):
            # a frozen dataclass: its fields, not its instance dict (which Python 3.11+ makes
            # an object only once something reads __dict__, e.g. another test's replace())
            stack.extend(vars(o).values())
        else:
            stack.extend(gc.get_referents(o))
    return seen


def test_thread_sub_envs_share_no_mutable_state():
    """The sub-envs of a thread-backed vector env (with the filter, randomized objects, tactile
    noise, after steps and autoresets that switched models) share no mutable object: no array,
    MjModel, MjData, RNG, solver or scratch buffer. Shared are only immutable values (tuples,
    dtypes, frozen specs) and their classes' own attributes (``metadata``)."""
    envs = make_vec(ENV_ID, "vector-thread", [GraspSafetyFilter, _Outermost], num_envs=3,
                    horizon_s=0.012, randomize=True, tactile_noise=0.05)
    try:
        envs.reset(seed=[1, 2, 3])
        for u in actions(9, 9, 10.0):
            envs.step(np.concatenate([u, u[:1]]))
        subs = envs.get_attr("outermost")
        assert len({id(e) for e in subs}) == 3
        graphs = [_object_graph(e) for e in subs]
        classes = _object_graph(*[vars(type(w)) for e in subs for w in _chain(e)])
        for a in range(3):
            for b in range(a + 1, 3):
                shared = [graphs[a][k] for k in graphs[a].keys() & graphs[b].keys()
                          if k not in classes]
                mutable = [o for o in shared if not _immutable(o)]
                assert mutable == [], (a, b, [type(o) for o in mutable])
        assert any(isinstance(o, np.random.Generator) for o in graphs[1].values())
    finally:
        envs.close()


def _chain(env):
    while True:
        yield env
        if not hasattr(env, "env"):
            return
        env = env.env


def _immutable(o):
    if isinstance(o, (tuple, frozenset, np.dtype)):
        return True
    params = getattr(type(o), "__dataclass_params__", None)
    return params is not None and params.frozen


@pytest.mark.parametrize("mode", VEC_MODES)
def test_step_and_reset_return_fresh_arrays(mode):
    """Nothing ``step`` or ``reset`` returned changes at a later step: observations, rewards,
    flags and every info array (the filter's report too) are new arrays each time."""
    envs = make_vec(ENV_ID, mode, [GraspSafetyFilter], horizon_s=0.012)
    try:
        kept = [envs.reset(seed=[0, 1])]
        for u in actions(10, 9, 10.0):
            kept.append(envs.step(u))
        copies = [tuple(_copied(x) for x in out) for out in kept]
        for u in actions(3, 9, 10.0, seed=8):
            envs.step(u)
        for k, (out, copy) in enumerate(zip(kept, copies)):
            for x, y in zip(out, copy):
                assert_same(x, y, f"step {k}")
        for a, b in zip(kept, kept[1:]):
            assert not np.shares_memory(a[0], b[0])
            if len(a) == 5:
                for x, y in zip(a[1:4], b[1:4]):
                    assert not np.shares_memory(x, y)
                for key in ("object_pos", "time"):
                    assert not np.shares_memory(a[4][key], b[4][key])
    finally:
        envs.close()


def _copied(x):
    if isinstance(x, dict):
        return {k: _copied(v) for k, v in x.items()}
    if isinstance(x, np.ndarray) and x.dtype != object:
        return x.copy()
    if isinstance(x, np.ndarray):
        out = np.empty_like(x)
        out[:] = [_copied(v) for v in x]
        return out
    return x


def test_close_stops_the_worker_threads():
    """close() ends every worker thread, also with a step pending, and so does dropping an
    env that was not closed; closing twice is fine."""
    assert worker_threads() == []
    envs = make_vec(ENV_ID, "vector-thread", num_envs=3, horizon_s=0.03)
    assert len(worker_threads()) == 2 and envs.unwrapped.threads == worker_threads()
    assert envs.unwrapped.processes == []
    envs.reset(seed=0)
    envs.step_async(np.zeros((3, 9), np.float32))
    envs.close()
    envs.close()
    assert worker_threads() == []
    envs = make_vec(ENV_ID, "vector-thread", horizon_s=0.03)
    envs.reset(seed=0)
    assert len(worker_threads()) == 1
    del envs
    gc.collect()
    assert worker_threads() == []


def test_the_backend_and_its_options_are_checked():
    with pytest.raises(ValueError, match=r"backend must be one of 'thread', 'process', got 'fork'"):
        BlindGraspVectorEnv(2, backend="fork")
    with pytest.raises(ValueError, match="backend='process'"):
        BlindGraspVectorEnv(2, backend="thread", spin_s=1e-3)
    with pytest.raises(ValueError, match="backend='process'"):
        BlindGraspVectorEnv(2, backend="thread", context="spawn")
    assert worker_threads() == []
