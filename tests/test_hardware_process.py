"""The simulated Allegro in its own process, served as socketcand on 127.0.0.1, and the hardware
env on python-can's own socketcand client: the transport a real hand behind socketcand uses."""

import queue
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from blindgrasp_gym.agents import make_agent
from blindgrasp_gym.envs.allegro_hardware import AllegroHardwareEnv
from blindgrasp_gym.hardware import protocol as P
from blindgrasp_gym.hardware.bus import bus_options, from_message, socketcand_options

pytest.importorskip("can")

HOST = "127.0.0.1"


class Device:
    """``blindgrasp hardware sim-device --interface socketcand`` in a subprocess on a free port
    (``--port 0``: it binds, then prints the port), its output lines read as they come."""

    def __init__(self):
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "blindgrasp_gym.cli", "hardware", "sim-device", "--interface",
             "socketcand", "--host", HOST, "--port", "0"],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: queue.Queue[str] = queue.Queue()
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()
        try:
            line = self.expect(r"socketcand 127\.0\.0\.1:\d+ channel can0", 30.0)
        except AssertionError:
            self.close()
            raise
        self.port = int(re.search(r":(\d+) channel", line).group(1))

    def _read(self):
        for line in self.proc.stdout:      # ends when the process's output closes
            self.lines.put(line)

    def expect(self, pattern: str, timeout: float = 5.0) -> str:
        """The next output line matching ``pattern``."""
        deadline = time.monotonic() + timeout
        seen = []
        while True:
            try:
                line = self.lines.get(timeout=max(deadline - time.monotonic(), 0.01))
            except queue.Empty:
                raise AssertionError(f"no line matching {pattern!r}; got {seen}") from None
            if re.search(pattern, line):
                return line
            seen.append(line)
            if time.monotonic() > deadline:
                raise AssertionError(f"no line matching {pattern!r}; got {seen}")

    def close(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGCONT)      # if a test left it stopped
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self.reader.join(5)
        self.proc.stdout.close()


@pytest.fixture
def device():
    """The device process, terminated and waited for whatever the test did."""
    dev = None
    try:
        dev = Device()
        yield dev
    finally:
        if dev is not None:
            dev.close()
            assert dev.proc.poll() is not None and not dev.reader.is_alive()


def test_filtered_hold_through_socketcand_to_a_device_process(device):
    from blindgrasp_gym.wrappers import GraspSafetyFilter

    with bus_options(**socketcand_options(HOST, device.port)):
        env = AllegroHardwareEnv(interface="socketcand", channel="can0", horizon_s=1.0)
        wrapped = GraspSafetyFilter(env)
        try:
            pol = make_agent("robust-pid", env)
            obs, info = wrapped.reset(seed=0)
            device.expect(r"client 127\.0\.0\.1:\d+ connected")
            # info and serial requests arrive as 0-length frames (no remote flag) and are answered
            assert info["device"]["hardware_version"] == 0x0402 and env.serial == "SIM00001"
            fallbacks = 0
            while True:
                u, _ = pol.predict(obs)
                obs, _, term, trunc, info = wrapped.step(u)
                fallbacks += info["safety_filter"]["fallback"]
                assert not term, info["failure"]
                if trunc:
                    break
            assert info["time"] >= 1.0 - 1e-9 and info["timing"]["periods"] == 334
            assert info["malformed_frames"] == 0
            assert fallbacks < 0.05 * info["timing"]["periods"]
        finally:
            env.close()
    assert env.bus is None
    # The device's state when the client left (its last frames handled, the physics not yet
    # stepped after them): the object held by every fingertip, and the env's servo off arrived.
    left = device.expect(r"client 127\.0\.0\.1:\d+ left")
    assert "contact [True, True, True], dropped False, servo off" in left, left
    assert ", 0 malformed" in left, left
    device.proc.send_signal(signal.SIGTERM)    # the device stops cleanly on SIGTERM
    assert device.proc.wait(10) == 0


def _spy(env, attempts: list, phase: list) -> None:
    """Record every frame the env sends — (phase, frame, exception name or None) — and mark
    those of its first zero-torque-and-servo-off stop with phase "stop"."""
    bus_send, safe_stop = env.bus.send, env._safe_stop

    def send(msg, timeout=None):
        try:
            bus_send(msg, timeout)
        except Exception as exc:
            attempts.append((phase[0], from_message(msg), type(exc).__name__))
            raise
        attempts.append((phase[0], from_message(msg), None))

    def stop():
        phase[0] = "stop" if phase[0] == "run" else "later"   # the first stop only
        try:
            safe_stop()
        finally:
            phase[0] = "later"

    env.bus.send, env._safe_stop = send, stop


ZERO = [P.encode_torque(f, np.zeros(4))[0] for f in range(4)]


def test_a_frozen_device_process_is_caught_by_the_timeout(device):
    """SIGSTOP: the connection stays up but no frame comes; the timeout ends the episode, zero
    torque and servo off are sent (into the socket), and the device, once resumed, serves a
    new reset."""
    attempts: list = []
    phase = ["run"]
    with bus_options(**socketcand_options(HOST, device.port)):
        env = AllegroHardwareEnv(interface="socketcand", channel="can0", timeout_s=0.1)
        try:
            obs, _ = env.reset(seed=0)
            _spy(env, attempts, phase)
            obs, _, term, _, info = env.step(np.zeros(16, np.float32))
            assert not term, info["failure"]
            device.proc.send_signal(signal.SIGSTOP)
            obs, _, term, _, info = env.step(np.zeros(16, np.float32))
            assert term and info["failure"].startswith("hardware: no position frame for 100 ms")
            assert [(f, e) for ph, f, e in attempts if ph == "stop"] == (
                [(z, None) for z in ZERO] + [(P.servo_off(), None)])
            device.proc.send_signal(signal.SIGCONT)
            obs, info = env.reset(seed=0)            # the same connection, the device back
            obs, _, term, _, info = env.step(np.zeros(16, np.float32))
            assert not term, info["failure"]
        finally:
            device.proc.send_signal(signal.SIGCONT)
            env.close()


def test_killing_the_device_process_ends_the_episode_with_a_hardware_failure(device):
    proc, port = device.proc, device.port
    phase = ["run"]
    attempts: list[tuple[str, P.Frame, str | None]] = []   # (phase, frame, exception or None)
    with bus_options(**socketcand_options(HOST, port)):
        env = AllegroHardwareEnv(interface="socketcand", channel="can0", timeout_s=0.1,
                                 horizon_s=30.0)
        killer = threading.Timer(0.3, proc.kill)
        try:
            obs, _ = env.reset(seed=0)
            _spy(env, attempts, phase)
            pol = make_agent("robust-pid", env)
            killer.start()
            term = trunc = False
            while not (term or trunc):
                u, _ = pol.predict(obs)
                obs, _, term, trunc, info = env.step(u)
            assert term and not trunc
            # the fault named: the position frames stopped (the timeout), or the connection broke
            assert re.match(r"hardware: (no position frame for 100 ms|.*(Connection reset|"
                            r"Broken pipe|BrokenPipe|ConnectionReset))", info["failure"]), \
                info["failure"]
            stops = [(f, e) for ph, f, e in attempts if ph == "stop"]
            # zero torque first, then servo off; nothing else
            assert stops and stops[0][0] == ZERO[0]
            assert all(f in ZERO or f == P.servo_off() for f, _ in stops)
            # the dead transport refuses the frames, and the env goes on (no exception above);
            # every frame is attempted on its own: all four zero torques, then servo off
            assert [f for f, _ in stops[:5]] == ZERO + [P.servo_off()]
            assert "\n" not in info["failure"]
            env.close()                 # again zero torque and servo off, and no exception
            assert env.bus is None
        finally:
            killer.cancel()
            env.close()
    assert proc.wait(10) == -signal.SIGKILL


def test_bus_kwargs_reach_the_bus_without_runtime_configuration(device):
    """``AllegroHardwareEnv(bus_kwargs=...)``: socketcand's host and port go to python-can
    directly (no ``can.rc`` context needed)."""
    env = AllegroHardwareEnv(interface="socketcand", channel="can0", timeout_s=0.2,
                             bus_kwargs=socketcand_options(HOST, device.port))
    try:
        obs, _ = env.reset(seed=0)
        obs, _, term, _, info = env.step(np.zeros(16, np.float32))
        assert not term, info["failure"]
    finally:
        env.close()
