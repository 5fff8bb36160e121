"""A simulated Allegro Hand that speaks the v4 CAN protocol on a python-can bus.

Backed by the simulated ``Allegro`` scene (:class:`~blindgrasp_gym.core.grasp_reset.GraspScene`,
the physics and settled grasp the simulated env starts from, not its observation): it answers info
and serial requests, obeys servo on/off and set-period, applies the last torque frame of each
finger while the servo is on (zero otherwise — until the first torque command with the servo on,
the object is held by the environment's settling torque, standing in for the operator's hand
that places it), steps the
physics every period (3 ms) and broadcasts the four position frames. Faults can be injected for
tests: dropped, delayed or corrupted frames, silence, a temperature fault in the status byte.

``interface="socketcand"`` serves it in its own process on 127.0.0.1 (``host``, ``port``; see
:mod:`.socketcand`) to python-can's socketcand client; any other interface is a python-can bus
(``virtual`` for the tests, in one process). ``pacing`` chooses how a period waits for its
deadline (:func:`pace`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from gymnasium.utils import seeding

from ..core import episode
from ..core.grasp_reset import GraspScene, object_with
from ..core.layout import nominal_frame_rotation
from ..grasp.task_frame import task_state_floats
from ..models.hands import hand_spec
from ..models.objects import ObjectSpec, object_spec
from ..models.scene import SceneOptions
from . import protocol as P
from .bus import from_message, open_bus, to_message

__all__ = ["Faults", "SimulatedAllegro", "PACINGS", "pace"]

#: how a period waits for its deadline (:func:`pace`)
PACINGS = ("sleep", "absolute", "spin")


def pace(deadline: float, period: float, pacing: str = "sleep", spin_s: float = 2e-4) -> float:
    """Wait for ``deadline`` (``time.perf_counter`` s); return the time the schedule counts the
    next period from (the next deadline is that + ``period``).

    * ``"sleep"``: ``time.sleep`` to the deadline; a period that ends after its deadline starts a
      new schedule from now (the simulated hand's pacing until now).
    * ``"absolute"``: the deadlines stay on the grid t₀ + kT whatever happens; a late period
      skips the slots already past instead of moving the grid.
    * ``"spin"``: as ``"absolute"``, but sleeps only to ``spin_s`` before the deadline and
      busy-waits the rest, which takes the operating system's wake-up latency, up to
      ``spin_s``, off the deadline.
    """
    now = time.perf_counter()
    if pacing == "sleep":
        dt = deadline - now
        if dt > 0:
            time.sleep(dt)
            return deadline
        return time.perf_counter()
    if pacing not in ("absolute", "spin"):
        raise ValueError(f"pacing must be one of {PACINGS}, got {pacing!r}")
    if now >= deadline:                    # late: count from the last grid point passed
        return deadline + period * int((now - deadline) // period)
    lead = spin_s if pacing == "spin" else 0.0
    if deadline - lead - now > 0:
        time.sleep(deadline - lead - now)
    if pacing == "spin":
        while time.perf_counter() < deadline:
            pass
    return deadline


@dataclass
class Faults:
    drop: float = 0.0            # probability a position frame is not sent
    corrupt: float = 0.0         # probability a position frame is sent with a wrong DLC
    delay_s: float = 0.0         # extra delay before each period's position frames
    silent: bool = False         # transmit nothing (commands are still received)
    temperature_fault: bool = False


class SimulatedAllegro:
    """``SimulatedAllegro(interface="virtual", channel="allegro").start()``; ``stop()`` ends it."""

    def __init__(self, interface: str = "virtual", channel: str = "allegro", device_id: int = 0,
                 seed: int = 0, period_s: float = 0.003,
                 torque_constant: float = P.TORQUE_CONSTANT_V4, serial: str = "SIM00001",
                 faults: Faults | None = None, object: str | ObjectSpec | None = None,  # noqa: A002
                 object_mass: float | None = None, options: SceneOptions | None = None,
                 host: str = "127.0.0.1", port: int = 29536, pacing: str = "sleep",
                 spin_s: float = 2e-4, log: Callable[[str], None] | None = None):
        if pacing not in PACINGS:
            raise ValueError(f"pacing must be one of {PACINGS}, got {pacing!r}")
        hand = hand_spec("Allegro")
        self.options = options or SceneOptions()
        skip = period_s / self.options.timestep
        if abs(skip - round(skip)) > 1e-6 or round(skip) < 1:
            raise ValueError(f"period_s={period_s} must be a whole multiple of the physics "
                             f"timestep {self.options.timestep} s")
        self.frame_skip = int(round(skip))
        base = object_with(object_spec(object if object is not None else hand.default_object),
                           object_mass)
        self.scene = GraspScene(hand, self.options, base)
        self.u_max = hand.torque_limit
        obj = self.scene.reset(seeding.np_random(seed)[0], False, control_dt=period_s,
                               frame_skip=self.frame_skip, slip_speed=0.005 * hand.length_scale)
        self.hold = self.scene.u_hold.copy()
        self.model, self.data = self.scene.model, self.scene.data
        # Where the object sits relative to the fingertip centroid, for grasp_state()'s drop check.
        self._R0 = nominal_frame_rotation(hand).tolist()
        x0 = self._task_state()
        c = self.data.xipos[self.scene.obj_body]
        self._rel0 = tuple(float(c[k] - x0[k]) for k in range(3))
        self._drop_distance = float(np.max(obj.half_extent()))
        if interface == "socketcand":
            from .socketcand import SocketcandServer

            # socketcand's < send > has no remote flag: a 0-length frame to a request id is the
            # request (info, serial, position, temperature).
            requests = [P.MSG_INFO, P.MSG_SERIAL] + [m + f for m in (P.MSG_POSITION,
                                                                     P.MSG_TEMPERATURE)
                                                     for f in range(4)]
            self.bus = SocketcandServer(channel, host, port,
                                        remote_ids=[P.wire_id(m, device_id) for m in requests],
                                        on_client=self._on_client)
        else:
            self.bus = open_bus(interface, channel)
        self.interface, self.channel = interface, channel
        self.pacing, self.spin_s = pacing, float(spin_s)
        self.log = log
        self.device_id = device_id
        self.period = float(period_s)
        self.torque_constant = float(torque_constant)
        self.serial = serial
        self.faults = faults or Faults()
        self.servo = False
        self.paused = False          # True: stop stepping the physics (reports go on)
        self.position_period_ms = 0
        self.torque = np.zeros(16)
        self.rng = np.random.default_rng(seed)
        self.frames_in = 0
        self.malformed_in = 0
        self.errors: list[str] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    # ------------------------------------------------------------------ life cycle
    def start(self) -> SimulatedAllegro:
        self._thread = threading.Thread(target=self._run, name="sim-allegro", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.bus.shutdown()

    @property
    def address(self) -> tuple[str, int] | None:
        """(host, port) served with ``interface="socketcand"`` (None otherwise)."""
        port = getattr(self.bus, "port", None)
        return None if port is None else (self.bus.host, port)

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    @property
    def q(self) -> np.ndarray:
        """Joint angles of the simulated hand (rad, 16)."""
        with self._lock:
            return self.data.qpos[:16].copy()

    def grasp_state(self) -> dict:
        """The simulated object's privileged truth, for tests and demos (a real hand has none):
        which grasping fingertips touch it, whether it dropped (as the simulated env judges),
        its COM position (m)."""
        sc = self.scene
        with self._lock:
            smp = sc.reader.sample(self.data)
            dropped = episode.dropped(self.data.xipos[sc.obj_body].tolist(), self._task_state(),
                                      self._rel0, self._drop_distance)
            com = self.data.xipos[sc.obj_body].copy()
        return {"contact_found": list(smp.found), "dropped": bool(dropped), "object_com": com}

    def _on_client(self, event: str, peer: str) -> None:
        """A socketcand client came or went: say so, and when one leaves, the object's state
        as its last frames left it (they are handled before the next physics step)."""
        if self.log is None:
            return
        text = f"client {peer} {event}"
        if event == "left":
            g = self.grasp_state()
            text += (f": contact {g['contact_found']}, dropped {g['dropped']}, servo "
                     f"{'on' if self.servo else 'off'}, {self.frames_in} frames in, "
                     f"{self.malformed_in} malformed")
        self.log(text)

    def _task_state(self) -> list[float]:
        p = self.data.site_xpos[self.scene.frame_sites].tolist()
        return task_state_floats(p[0], p[1], p[2], self._R0)

    # ------------------------------------------------------------------ loop
    def _run(self) -> None:
        t_next = time.perf_counter()
        while not self._stop.is_set():
            try:
                t_next = self._period(t_next)
            except Exception as exc:  # noqa: BLE001 - keep the device alive, like firmware would
                self.errors.append(repr(exc))
                t_next = time.perf_counter() + self.period
                time.sleep(self.period)

    def _period(self, t_next: float) -> float:
        """One 3 ms period: handle frames, step the physics, report positions, wait."""
        t_next += self.period
        self._drain()
        with self._lock:
            # Until the first torque command the settled hold torque keeps the object in place,
            # standing in for the hand that places it in a real set-up (§3.3.2); after that the
            # motors apply the commands while the servo is on and nothing when it is off.
            if not self._ever_commanded:
                u = self.hold
            else:
                u = self.torque if self.servo else 0.0
            self.data.ctrl[:16] = np.clip(u, -self.u_max, self.u_max)
            if not self.paused:
                mujoco.mj_step(self.model, self.data, nstep=self.frame_skip)
        if self.position_period_ms > 0 and not self.faults.silent:
            if self.faults.delay_s:
                time.sleep(self.faults.delay_s)
            self._send_positions()
        return pace(t_next, self.period, self.pacing, self.spin_s)

    _ever_commanded = False

    def _send_positions(self) -> None:
        # A real encoder report saturates at the int16 range rather than failing.
        lim = 32767 * P.POSITION_SCALE
        q = np.clip(self.data.qpos[:16], -lim, lim)
        for f in range(4):
            if self.rng.random() < self.faults.drop:
                continue
            frame = P.encode_position(f, q[4 * f:4 * f + 4], self.device_id)
            if self.rng.random() < self.faults.corrupt:
                frame = P.Frame(frame.arbitration_id, frame.data[:5])
            self.bus.send(to_message(frame))

    def _drain(self) -> None:
        while True:
            msg = self.bus.recv(0.0)
            if msg is None:
                return
            self.frames_in += 1
            try:
                self._handle(from_message(msg))
            except P.ProtocolError:
                self.malformed_in += 1

    def _handle(self, frame: P.Frame) -> None:
        msg, dev = P.split_id(frame.arbitration_id)
        if dev != self.device_id:
            return
        if frame.is_remote:
            if self.faults.silent:   # a silent device still listens but never answers
                return
            if msg == P.MSG_INFO:
                status = int(self.servo) | (2 if self.faults.temperature_fault else 0)
                self.bus.send(to_message(P.encode_info(
                    P.Info(0x0402, 0x0406, False, 60 if not self.faults.temperature_fault else 90,
                           status), self.device_id)))
            elif msg == P.MSG_SERIAL:
                self.bus.send(to_message(P.encode_serial(self.serial, self.device_id)))
            elif P.MSG_POSITION <= msg < P.MSG_POSITION + 4:
                f = msg - P.MSG_POSITION
                lim = 32767 * P.POSITION_SCALE
                self.bus.send(to_message(P.encode_position(
                    f, np.clip(self.data.qpos[4 * f:4 * f + 4], -lim, lim), self.device_id)))
            return
        kind = P.decode(frame, torque_constant=self.torque_constant)
        if kind[0] == "torque":
            _, f, tau = kind
            self.torque[4 * f:4 * f + 4] = tau
            if self.servo:
                self._ever_commanded = True
        elif kind[0] == "servo_on":
            self.servo = True
        elif kind[0] == "servo_off":
            self.servo = False
            self.torque[:] = 0.0
        elif kind[0] == "set_period":
            self.position_period_ms = kind[1][0]
