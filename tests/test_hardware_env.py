"""The hardware environment against the simulated Allegro on a python-can virtual bus."""

import itertools
import time

import gymnasium as gym
import numpy as np
import pytest

import blindgrasp_gym  # noqa: F401
from blindgrasp_gym.agents import make_agent
from blindgrasp_gym.envs.allegro_hardware import AllegroHardwareEnv, HardwareFault
from blindgrasp_gym.hardware import protocol as P
from blindgrasp_gym.hardware.bus import from_message, open_bus
from blindgrasp_gym.hardware.sim_device import Faults, SimulatedAllegro

_channels = (f"bg-test-{i}" for i in itertools.count())


@pytest.fixture
def rig():
    ch = next(_channels)
    dev = SimulatedAllegro(channel=ch).start()
    # 0.2 s: a busy 2-core machine (CI, other tests) can starve the device thread for 50 ms;
    # the silent-device test still ends well within its 0.5 s
    env = AllegroHardwareEnv(channel=ch, timeout_s=0.2)
    yield dev, env
    env.close()
    dev.stop()


def test_same_spaces_as_the_simulated_allegro(rig):
    dev, env = rig
    sim = gym.make("BlindGrasp/Allegro-SetPoint-v1").unwrapped
    assert env.observation_space == sim.observation_space
    assert env.action_space == sim.action_space
    assert env.obs_layout == sim.obs_layout


def test_observation_matches_the_device_and_policy_runs(rig):
    dev, env = rig
    obs, info = env.reset(seed=0)
    assert info["device"]["hardware_version"] == 0x0402
    pol = make_agent("squeeze", env)
    for _ in range(200):
        u, _ = pol.predict(obs)
        obs, _, term, trunc, info = env.step(u)
        assert not term, info["failure"]
        assert env.observation_space.contains(obs)
    assert info["timing"]["periods"] == 200
    # Emulated touch: unit normals, locations on the fingertip spheres.
    for f, r in zip(env.fingers, env.radii):
        assert abs(np.linalg.norm(obs[env.obs_layout[f"{f}/normal"]]) - 1) < 1e-5
        assert abs(np.linalg.norm(obs[env.obs_layout[f"{f}/location"]]) - r) < 1e-6
    # Freeze the simulated hand: the next observation is its state within quantisation.
    dev.paused = True
    time.sleep(0.01)
    obs, *_ = env.step(np.zeros(16, np.float32))
    obs, *_ = env.step(np.zeros(16, np.float32))
    np.testing.assert_allclose(obs[env.obs_layout["q"]], dev.q, atol=P.POSITION_SCALE / 2 + 1e-6)


def test_torque_frames_are_within_the_limits(rig):
    dev, env = rig
    spy = open_bus("virtual", env.channel)
    obs, _ = env.reset(seed=0)
    while spy.recv(0.0) is not None:
        pass
    env.step(np.full(16, 5.0, np.float32))            # far beyond every joint limit
    seen = 0
    deadline = time.time() + 0.2
    while time.time() < deadline and seen < 4:
        m = spy.recv(0.05)
        if m is None:
            continue
        frame = from_message(m)
        msg, _ = P.split_id(frame.arbitration_id)
        if P.MSG_TORQUE <= msg < P.MSG_TORQUE + 4:
            f, pwm, _ = P.decode_torque(frame)
            lim = P.PWM_LIMITS_THUMB if f == 3 else P.PWM_LIMITS_FINGER
            assert np.all(np.abs(pwm) <= np.asarray(lim))
            seen += 1
    spy.shutdown()
    assert seen == 4


def test_silent_device_gives_zero_torque_servo_off_and_reset_recovers(rig):
    dev, env = rig
    obs, _ = env.reset(seed=0)
    env.step(np.zeros(16, np.float32))
    dev.faults.silent = True
    t0 = time.perf_counter()
    obs, _, term, _, info = env.step(np.full(16, 0.1, np.float32))
    assert term and "no position frame" in info["failure"]
    assert time.perf_counter() - t0 < 0.5
    dev.faults.silent = False
    time.sleep(0.05)
    assert not dev.servo and np.all(dev.torque == 0.0)   # servo off, zero torque
    obs, _ = env.reset(seed=0)                            # the device is back
    obs, _, term, _, _ = env.step(np.zeros(16, np.float32))
    assert not term


def test_temperature_fault_refuses_to_start():
    ch = next(_channels)
    dev = SimulatedAllegro(channel=ch, faults=Faults(temperature_fault=True)).start()
    env = AllegroHardwareEnv(channel=ch)
    try:
        with pytest.raises(HardwareFault, match="temperature_fault"):
            env.reset(seed=0)
        assert not dev.servo
    finally:
        env.close()
        dev.stop()


def test_corrupt_frames_are_counted_not_fatal():
    ch = next(_channels)
    dev = SimulatedAllegro(channel=ch, faults=Faults(corrupt=0.2)).start()
    env = AllegroHardwareEnv(channel=ch, timeout_s=0.2)
    try:
        env.reset(seed=0)
        for _ in range(50):
            *_, term, _, info = env.step(np.zeros(16, np.float32))
            if term:
                break
        assert info["malformed_frames"] > 0
    finally:
        env.close()
        dev.stop()


def test_bad_action_stops_the_hand(rig):
    dev, env = rig
    env.reset(seed=0)
    with pytest.raises(ValueError, match="zero torque"):
        env.step(np.full(16, np.nan, np.float32))
    time.sleep(0.05)
    assert not dev.servo


def test_no_hand_on_the_bus():
    env = AllegroHardwareEnv(channel=next(_channels))
    with pytest.raises(HardwareFault, match="no reply"):
        env.reset(seed=0)
    env.close()


def test_registered_id():
    ch = next(_channels)
    dev = SimulatedAllegro(channel=ch).start()
    env = gym.make("BlindGrasp/AllegroHardware-v0", channel=ch)
    try:
        obs, _ = env.reset(seed=0)
        assert obs.shape == env.observation_space.shape
    finally:
        env.close()
        dev.stop()


def test_hardware_cli(tmp_path, capsys):
    from blindgrasp_gym.cli import main
    ch = next(_channels)
    dev = SimulatedAllegro(channel=ch).start()
    try:
        assert main(["hardware", "check", "--interface", "virtual", "--channel", ch]) == 0
        assert "hardware 0x0402" in capsys.readouterr().out
    finally:
        dev.stop()
    assert main(["hardware", "check", "--interface", "virtual", "--channel", next(_channels)]) == 2
    log = tmp_path / "hw.csv"
    assert main(["hardware", "run", "--interface", "virtual", "--channel", next(_channels),
                 "--sim-device", "--agent", "squeeze", "--duration", "0.3", "--wait", "0",
                 "--log", str(log)]) == 0
    assert log.read_text().startswith("t,q0")
    log2 = tmp_path / "hw_filter.csv"
    assert main(["hardware", "run", "--interface", "virtual", "--channel", next(_channels),
                 "--sim-device", "--agent", "robust-pid", "--filter", "--duration", "0.3",
                 "--wait", "0", "--log", str(log2)]) == 0
    import csv
    rows = list(csv.DictReader(open(log2)))
    assert len(rows) >= 90
    for key in ("qd0", "u_nom15", "u15", "periods", "deadline_misses", "filter_intervened",
                "filter_fallback", "filter_correction", "filter_status", "filter_solve_time_s"):
        assert key in rows[0], key
    assert rows[-1]["filter_status"] == "solved"
    assert int(rows[-1]["periods"]) == len(rows)
    # the thesis configuration and settings over it; a bad setting is refused before any motion
    assert main(["hardware", "run", "--interface", "virtual", "--channel", next(_channels),
                 "--sim-device", "--agent", "robust-pid", "--filter", "--filter-config",
                 "thesis", "--filter-kwargs", '{"slip_margin": 0.2}', "--duration", "0.1",
                 "--wait", "0"]) == 0
    assert main(["hardware", "run", "--interface", "virtual", "--channel", next(_channels),
                 "--sim-device", "--agent", "robust-pid", "--filter", "--filter-kwargs",
                 '{"rate_limit": -1}', "--duration", "0.1", "--wait", "0"]) == 2


def test_reset_drives_to_the_pregrasp_posture_and_waits_for_the_object():
    ch = next(_channels)
    # A nearly weightless object: the fingers are not pushed while the PD law moves the ring.
    dev = SimulatedAllegro(channel=ch, object_mass=1e-4).start()
    target = dev.q
    target[8:12] = np.clip(target[8:12] + 0.2, dev.scene.q_min[8:12], dev.scene.q_max[8:12])  # ring
    calls = []
    # The default gains: the public driver's 0.5 N·m/rad, 0.02 N·m·s/rad.
    env = AllegroHardwareEnv(channel=ch, pregrasp=target, pregrasp_timeout_s=20.0,
                             wait_for_object=lambda: calls.append(1) or len(calls) > 3)
    try:
        env.reset(seed=0)
        assert np.max(np.abs(env.q[8:12] - target[8:12])) < 0.02
        assert len(calls) == 4
    finally:
        env.close()
        dev.stop()
    with pytest.raises(ValueError, match="pregrasp"):
        AllegroHardwareEnv(channel=ch, pregrasp=np.full(16, 9.0))


@pytest.mark.compiled
def test_thesis_controller_holds_the_grasp_for_2_s_through_the_hardware_path():
    """robust-pid (the §6.5.3 hardware gains) with the safety filter, through the CAN codec,
    the loop and the tactile emulation, keeps the simulated device's object for 2 s. The
    device runs in real time beside the loop, so this needs the compiled filter: the NumPy
    reference's step (~1 ms median, ~2 ms p99 on the Allegro on 2 shared cores) leaves too
    little of the 3 ms period, and the pure-Python CI pass lost this grasp once."""
    from blindgrasp_gym.wrappers import GraspSafetyFilter
    ch = next(_channels)
    dev = SimulatedAllegro(channel=ch).start()
    env = AllegroHardwareEnv(channel=ch, horizon_s=2.0)
    wrapped = GraspSafetyFilter(env)
    try:
        pol = make_agent("robust-pid", env)
        obs, info = wrapped.reset(seed=0)
        assert all(dev.grasp_state()["contact_found"])
        com0 = dev.grasp_state()["object_com"]
        fallbacks = 0
        while True:
            u, _ = pol.predict(obs)
            obs, _, term, trunc, info = wrapped.step(u)
            fallbacks += info["safety_filter"]["fallback"]
            assert not term, info["failure"]
            if trunc:
                break
        assert info["time"] >= 2.0 - 1e-9
        state = dev.grasp_state()
        assert all(state["contact_found"]) and not state["dropped"]
        assert np.linalg.norm(state["object_com"] - com0) < 0.01       # 1 cm, cube of 3.4 cm
        assert fallbacks < 0.05 * info["timing"]["periods"]
        # one period per device report; the deadline-miss rate is recorded (its figures are
        # the loop benchmark's; no timing threshold in a unit test)
        t = info["timing"]
        assert t["periods"] == 667 and 0 <= t["deadline_misses"] <= t["periods"]
        assert t["max_period_s"] >= 0.003 * 0.9
    finally:
        env.close()
        dev.stop()


def test_env_checker_accepts_the_hardware_env(rig):
    """Stable-Baselines3's checker (spaces, dtypes, reset/step API). Gymnasium's also demands
    identical infos for identical seeds, which a real loop's timing report cannot give."""
    from stable_baselines3.common.env_checker import check_env
    dev, env = rig
    check_env(env, warn=False)


def test_hardware_check_with_sim_device_starts_the_device_and_stops_it(capsys):
    """`hardware check --sim-device` talks to the simulated device it starts (its info and
    serial frames) and stops it afterwards; without a device the same check is one line."""
    import threading

    from blindgrasp_gym.cli import main

    before = threading.active_count()
    ch = next(_channels)
    assert main(["hardware", "check", "--interface", "virtual", "--channel", ch,
                 "--sim-device"]) == 0
    out = capsys.readouterr().out
    assert "firmware" in out and "serial SIM" in out
    deadline = time.time() + 2.0
    while threading.active_count() > before and time.time() < deadline:
        time.sleep(0.02)
    assert threading.active_count() <= before
    assert main(["hardware", "check", "--interface", "virtual", "--channel", next(_channels)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no reply from device 0" in err[0]
