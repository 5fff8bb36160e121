"""The compiled step snapshot (blindgrasp_gym/_snapshot.c) against the Python reference path.

Both paths must give the same observations, rewards, terminations, truncations and infos, step
by step, over rollouts that clip, slip, lose contact, change models and add tactile noise.
"""

import mujoco
import numpy as np
import pytest

import blindgrasp_gym.sensing.snapshot as snapshot
from blindgrasp_gym.envs.blind_grasp import BlindGraspEnv

pytestmark = pytest.mark.compiled


def _pair(monkeypatch, **kwargs):
    fast = BlindGraspEnv(**kwargs)
    monkeypatch.setenv("BLINDGRASP_PURE_PYTHON", "1")
    ref = BlindGraspEnv(**kwargs)
    monkeypatch.delenv("BLINDGRASP_PURE_PYTHON")
    assert fast.snapshot_backend == "compiled", fast.snapshot_backend_reason
    assert ref.snapshot_backend == "python"
    return fast, ref


def _same(a, b, where):
    assert list(a) == list(b), where              # the same keys in the same order
    for k in a:
        x, y = a[k], b[k]
        if isinstance(x, np.ndarray):
            assert x.shape == np.shape(y) and x.dtype == np.asarray(y).dtype, (where, k)
            np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-12, err_msg=f"{where}: {k}")
        elif isinstance(x, float):
            assert x == pytest.approx(y, rel=1e-6, abs=1e-9), (where, k, x, y)
        else:
            assert x == y, (where, k, x, y)


def _rollout_compare(fast, ref, seed, actions):
    o1, i1 = fast.reset(seed=seed)
    o2, i2 = ref.reset(seed=seed)
    np.testing.assert_allclose(o1, o2, rtol=1e-6, atol=1e-6)
    _same(i1, i2, "reset")
    for k, a in enumerate(actions(i1["hold_torque"], np.random.default_rng(seed))):
        s1, s2 = fast.step(a), ref.step(a)
        assert s1[0].dtype == s2[0].dtype == np.float32
        np.testing.assert_allclose(s1[0], s2[0], rtol=1e-6, atol=1e-6, err_msg=f"step {k}")
        assert s1[1] == pytest.approx(s2[1], rel=1e-6, abs=1e-9), k
        assert s1[2:4] == s2[2:4], k
        _same(s1[4], s2[4], f"step {k}")
        if s1[2] or s1[3]:
            return k, s1[4]["failure"]
    return None, None


def _noisy_hold(scale, n=400, dtype=np.float32):
    def gen(hold, rng):
        for _ in range(n):
            yield (hold + scale * rng.standard_normal(hold.shape)).astype(dtype)
    return gen


@pytest.mark.parametrize("hand", ["HandModel1", "Allegro10x", "Allegro"])
def test_compiled_matches_python_until_the_grasp_fails(monkeypatch, hand):
    fast, ref = _pair(monkeypatch, hand=hand, horizon_s=1.5)
    u_max = fast.u_max
    # Growing random torques: slip, then a failure (contact lost / off the fingertip / drop).
    def actions(hold, rng):
        for k in range(500):
            yield (hold + (k / 500) * 0.6 * u_max * rng.uniform(-1, 1, hold.shape)
                   ).astype(np.float32)
    step, failure = _rollout_compare(fast, ref, 3, actions)
    assert step is not None  # the rollout ended (failure or the 1.5 s horizon)


def test_compiled_matches_python_with_noise_clipping_and_other_tasks(monkeypatch):
    fast, ref = _pair(monkeypatch, hand="HandModel1", tactile_noise=0.05, horizon_s=0.3)
    _rollout_compare(fast, ref, 0, _noisy_hold(0.5))
    fast, ref = _pair(monkeypatch, hand="HandModel1", task="disturbance", horizon_s=0.3,
                      task_kwargs={"step_time": 0.1})
    _rollout_compare(fast, ref, 1, _noisy_hold(0.2, dtype=np.float64))
    fast, ref = _pair(monkeypatch, hand="Allegro10x", task="trajectory", tactile=False,
                      horizon_s=0.3)

    def clipped(hold, rng):
        for k in range(100):
            yield [float(v) for v in hold * (30.0 if k % 10 == 0 else 1.0)]  # lists, clipped
    _rollout_compare(fast, ref, 2, clipped)


def test_compiled_matches_python_across_randomised_models(monkeypatch):
    fast, ref = _pair(monkeypatch, hand="HandModel1", randomize=True, horizon_s=0.06)
    shapes = set()
    for seed in range(6):
        _rollout_compare(fast, ref, seed, _noisy_hold(0.3, n=30))
        shapes.add(fast._obj_spec.shape)
    assert len(shapes) >= 2  # the compiled path switched models with the env


def test_compiled_path_reports_unstable_and_bad_actions():
    env = BlindGraspEnv(hand="HandModel1")
    assert env.snapshot_backend == "compiled", env.snapshot_backend_reason
    env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN or inf"):
        env.step(np.array([0.0] * 8 + [np.nan], np.float32))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(10))
    with pytest.raises(ValueError, match="dtype"):
        env.step(np.zeros(9, np.int32))
    env.data.warning[mujoco.mjtWarning.mjWARN_BADQVEL].number += 1
    obs, r, term, trunc, info = env.step(np.zeros(9, np.float32))
    assert term and info["failure"] == "unstable" and np.all(obs == 0)


def test_kernel_does_not_depend_on_the_mujoco_version():
    """The kernel carries no MuJoCo version: any MuJoCo the package allows runs it."""
    kernel, why = snapshot.load_kernel()
    assert kernel is not None, why
    assert not hasattr(kernel, "MUJOCO_VERSION_HEADER")
    env = BlindGraspEnv(hand="HandModel1")
    assert env.snapshot_backend == "compiled", env.snapshot_backend_reason


def test_cli_info_reports_the_kernels(monkeypatch, capsys):
    from blindgrasp_gym.cli import main
    assert main(["info", "--require-compiled"]) == 0
    out = capsys.readouterr().out
    assert "mujoco" in out and out.count(": compiled") == 5    # every extension
    for name in ("_snapshot", "_cbf_rows", "_gi_qp", "_tree_dynamics", "_robust_pid"):
        assert f"({name}): compiled" in out
    monkeypatch.setenv("BLINDGRASP_PURE_PYTHON", "1")
    assert main(["info"]) == 0
    assert main(["info", "--require-compiled"]) == 1
    assert "Python path — BLINDGRASP_PURE_PYTHON is set" in capsys.readouterr().out


@pytest.mark.parametrize("kwargs", [
    dict(slip_speed=1e-4, contact_grace_s=0.0),        # slip flags and contact loss at once
    dict(tactile_noise={"location": 0.002, "normal": 0.02, "force": 0.05,
                        "force_quantum": 0.1}, control_dt=0.006),
    dict(hand_gravity=True, joint_damping=0.05, task="twist_and_pull"),
])
def test_compiled_matches_python_for_other_env_options(monkeypatch, kwargs):
    fast, ref = _pair(monkeypatch, hand="HandModel1", horizon_s=0.4, **kwargs)
    _rollout_compare(fast, ref, 4, _noisy_hold(1.0, n=200))


def test_compiled_matches_python_when_float32_actions_are_clipped_on_the_allegro(monkeypatch):
    """u_max = 0.7 N·m is not a float32: both paths clip a float32 action to float32(0.7)."""
    fast, ref = _pair(monkeypatch, hand="Allegro", horizon_s=0.1)

    def clipped(hold, rng):
        for k in range(30):
            yield (hold + (2.0 if k % 3 == 0 else 0.0) * rng.uniform(-1, 1, hold.shape)
                   ).astype(np.float32)
    _rollout_compare(fast, ref, 0, clipped)
    _, _, _, _, info = fast.step(np.full(16, 5.0, np.float32))
    assert info["action_clipped"] and info["torque"][0] == np.float32(0.7)


def test_kernel_checks_its_arguments():
    env = BlindGraspEnv(hand="HandModel1")
    env.reset(seed=0)
    snap = env._snap
    r, lost = np.zeros(6), np.zeros(3)
    arrays = snap.arrays(env.data)
    assert len(arrays) == len(snapshot.SIM_ARRAYS)
    with pytest.raises(TypeError, match="tuple of the 13 simulator arrays"):
        snap.kernel.read(env.data, snap.ilayout, snap.fparams, r, lost, 0.0, snap.out)
    with pytest.raises(ValueError, match="ctrl"):
        snap.kernel.apply_action(env.data.ctrl.astype(np.float32), np.zeros(9), 1.0, 9)
    with pytest.raises(ValueError, match="ctrl"):           # too short for nu
        snap.kernel.apply_action(env.data.ctrl[:3], np.zeros(9), 1.0, 9)
    bad_arrays = list(arrays)
    bad_arrays[0] = arrays[0].astype(np.float32)
    with pytest.raises(ValueError, match="sensordata"):
        snap.kernel.read(tuple(bad_arrays), snap.ilayout, snap.fparams, r, lost, 0.0, snap.out)
    bad_arrays = list(arrays)
    bad_arrays[10] = arrays[10][:0]                        # contact.geom of another step
    with pytest.raises(ValueError, match="different lengths"):
        snap.kernel.read(tuple(bad_arrays), snap.ilayout, snap.fparams, r, lost, 0.0, snap.out)
    bad = snap.ilayout.copy()
    bad[snapshot.ILAYOUT_HEADER.index("off_torque")] = snap.out.size   # past the end
    with pytest.raises(ValueError, match="regions"):
        snap.kernel.read(arrays, bad, snap.fparams, r, lost, 0.0, snap.out)
    bad = snap.ilayout.copy()
    bad[len(snapshot.ILAYOUT_HEADER)] = env.model.nsensordata      # a sensor past sensordata
    with pytest.raises(ValueError, match="outside the simulator arrays"):
        snap.kernel.read(arrays, bad, snap.fparams, r, lost, 0.0, snap.out)
    bad = snap.ilayout.copy()
    bad[snapshot.ILAYOUT_HEADER.index("obj_body")] = env.model.nbody
    with pytest.raises(ValueError, match="outside the simulator arrays"):
        snap.kernel.read(arrays, bad, snap.fparams, r, lost, 0.0, snap.out)
    with pytest.raises(ValueError, match="out"):
        snap.kernel.read(arrays, snap.ilayout, snap.fparams, r, lost, 0.0, np.zeros(5))
    with pytest.raises(ValueError, match="fparams"):
        snap.kernel.read(arrays, snap.ilayout, snap.fparams[:10], r, lost, 0.0, snap.out)
    with pytest.raises(ValueError, match="ilayout"):
        snap.kernel.read(arrays, snap.ilayout.astype(np.int64), snap.fparams, r, lost, 0.0,
                         snap.out)


def test_snapshot_layout_is_checked_against_the_compiled_model():
    """The kernel reads by index; a layout from another model is refused when it is built."""
    env = BlindGraspEnv(hand="HandModel1")
    env.reset(seed=0)
    m, rd = env.model, env._reader
    good = dict(m=env.n_joints, sensor_adr=rd.sensor_adr, tip_sites=rd.site,
                tip_geoms=[m.geom(f"{f}_tip_geom").id for f in env.fingers],
                frame_sites=env._frame_sites, obj_body=env._obj_body,
                obj_qadr=env._obj_qadr, obj_dadr=env._obj_dadr)
    snapshot.check_model(m, **good)
    for change, match in [(dict(sensor_adr=[0, 1, 2]), "contact sensor"),
                          (dict(sensor_adr=[10 ** 6] * 3), "no sensor starts"),
                          (dict(tip_sites=[m.nsite] * 3), "site id"),
                          (dict(obj_body=0), "free joint"),
                          (dict(obj_qadr=env._obj_qadr + 1), "free joint"),
                          (dict(m=env.n_joints + 1), "actuators")]:
        with pytest.raises(ValueError, match=match):
            snapshot.check_model(m, **{**good, **change})


def test_kernel_is_built_without_mujoco_headers():
    """The snapshot kernel takes the bindings' arrays: no mjData struct, no version coupling."""
    import pathlib

    import blindgrasp_gym

    src = (pathlib.Path(blindgrasp_gym.__file__).parent / "_snapshot.c").read_text()
    assert "#include <mujoco" not in src and '"_address"' not in src and "mjData *" not in src
