"""``AllegroHardwareEnv``: the ``Allegro`` environment's API on a real Allegro Hand over CAN.

Same observation layout and action space as ``BlindGrasp/Allegro-*`` (so any policy runs on the
hardware unchanged), with touch emulated by thesis Algorithms 3.1–3.3
(:mod:`blindgrasp_gym.hardware.tactile_emulation`): contact assumed at every grasping fingertip,
location and normal estimated from the fingertip geometry, force and slip channels zero (the
hand has no force sensing). x = (p_a, γ_a) comes from the nominal model's forward kinematics.

Loop, per control period (3 ms): drop any queued frames, send the four torque frames (clamped to
the per-joint PWM limits), wait for the next four position frames (never stale ones), estimate q̇ by an exponential filter of the
finite difference, q̇_k = a (q_k − q_{k−1})/Δt + (1 − a) q̇_{k−1} (``velocity_alpha`` a).
Any fault — no position frame within ``timeout_s``, a bus error, an exception, Ctrl-C, close() —
sends zero torque and servo off; the episode then ends with ``info["failure"]`` naming it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike

from ..grasp.fingertip_surface import surface_coordinates
from ..grasp.task_frame import task_state_floats
from ..hardware import protocol as P
from ..hardware.bus import from_message, open_bus, to_message
from ..hardware.tactile_emulation import contact_normals, contact_points
from ..core import episode
from ..core.layout import nominal_frame_rotation, observation, observation_layout
from ..models.hands import hand_spec
from ..models.nominal import NominalHand
from ..models.scene import SceneOptions
from ..sensing.tactile import TACTILE_WIDTH
from .tasks import reference_task

if TYPE_CHECKING:
    import can

__all__ = ["AllegroHardwareEnv", "HardwareFault"]

_FINGERS = ("index", "middle", "ring", "thumb")


class HardwareFault(RuntimeError):
    """The hand stopped answering or reported a fault; torque was set to zero and servo off."""


class AllegroHardwareEnv(gym.Env):
    """Allegro Hand (v4 CAN). Keyword arguments:

    | parameter | default | meaning |
    |---|---|---|
    | ``interface``, ``channel`` | ``"virtual"``, ``"allegro"`` | python-can bus (``socketcan``/``can0``, ``pcan``/…) |
    | ``device_id`` | 0 | CAN device id 0–3 |
    | ``torque_constant`` | 1200 | PWM per N·m (800 on older units) |
    | ``object_surface`` | ``"flat"`` | tactile emulation, ``"flat"`` or ``"round"`` |
    | ``control_dt`` | 0.003 | control period (s) |
    | ``timeout_s`` | 0.1 | longest wait for a position frame (s) |
    | ``velocity_alpha`` | 0.5 | q̇ filter coefficient |
    | ``pregrasp`` | None | 16 joint angles (rad) driven to by a joint PD law on reset |
    | ``wait_for_object`` | 0 | seconds to wait after reset, ``"key"`` for Enter, or a callable → bool |
    | ``task`` / ``delta_r`` / ``horizon_s`` | as the simulated env | the reference |
    """

    metadata = {"render_modes": []}

    def __init__(self, interface: str = "virtual", channel: str = "allegro", device_id: int = 0,
                 torque_constant: float = P.TORQUE_CONSTANT_V4, object_surface: str = "flat",
                 control_dt: float = 0.003, timeout_s: float = 0.1, velocity_alpha: float = 0.5,
                 wait_for_object: float | str | Callable[[], bool] = 0.0,
                 status_convention: str = "w4", pregrasp: ArrayLike | None = None,
                 pregrasp_gains: Sequence[float] = (0.5, 0.02),
                 pregrasp_timeout_s: float = 3.0, task: str = "setpoint",
                 delta_r: Sequence[float] | None = None, horizon_s: float = 15.0,
                 task_kwargs: dict | None = None,
                 bus_kwargs: dict[str, Any] | None = None) -> None:
        if object_surface not in ("flat", "round"):
            raise ValueError(f"object_surface must be 'flat' or 'round', got {object_surface!r}")
        if not 0 < velocity_alpha <= 1:
            raise ValueError(f"velocity_alpha must be in (0, 1], got {velocity_alpha}")
        P.wire_id(0, device_id)  # validates the id
        # The simulated Allegro's layout and spaces, from the hand alone (no MuJoCo scene).
        self.hand = hand_spec("Allegro")
        self.fingers = [f.name for f in self.hand.grasping_fingers]
        self.joint_names, self.n_joints = self.hand.joint_names, self.hand.n_joints
        self.u_max, self.q_min, self.q_max = self.hand.torque_limit, self.hand.q_min, self.hand.q_max
        self.radii = np.array([f.tip_radius for f in self.hand.grasping_fingers])
        self.tactile = True
        self.obs_layout, self.obs_size = observation_layout(self.hand, self.tactile)
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.obs_size,), np.float32)
        self.action_space = spaces.Box(-self.u_max, self.u_max, (self.n_joints,), np.float32)
        self.R0 = nominal_frame_rotation(self.hand)
        self.task = reference_task(task, self.hand.length_scale, delta_r, task_kwargs)
        self.control_dt, self.horizon_s = float(control_dt), float(horizon_s)
        if not (self.control_dt > 0 and self.horizon_s > 0):
            raise ValueError(f"control_dt and horizon_s must be > 0 s, got {control_dt}, "
                             f"{horizon_s}")
        self.force_sensing = False     # emulated touch: location and normal only, force zero
        #: the model options the controllers' nominal model and the filter assume (the
        #: simulated env's defaults: hand gravity compensated, no joint damping)
        self.options = SceneOptions()
        self.nominal = NominalHand(self.hand)
        self.grasp_idx = [self.nominal.fingers.index(f) for f in self.fingers]
        self.interface, self.channel, self.device_id = interface, channel, device_id
        #: extra python-can bus options, e.g. socketcand's host and port
        self.bus_kwargs = dict(bus_kwargs or {})
        self.torque_constant, self.surface = float(torque_constant), object_surface
        self.timeout_s, self.alpha = float(timeout_s), float(velocity_alpha)
        self.wait_for_object, self.status_convention = wait_for_object, status_convention
        if pregrasp is not None:
            pregrasp = np.asarray(pregrasp, dtype=float)
            if pregrasp.shape != (16,) or np.any(pregrasp < self.q_min) or np.any(
                    pregrasp > self.q_max):
                raise ValueError("pregrasp must be 16 joint angles inside the joint limits (rad)")
        self.pregrasp: np.ndarray | None = pregrasp
        self.pregrasp_gains = tuple(float(g) for g in pregrasp_gains)
        self.pregrasp_timeout_s = float(pregrasp_timeout_s)
        self.bus: can.BusABC | None = None   # open from the first reset() until close()
        self.q = np.zeros(16)
        self.qd = np.zeros(16)
        self.timing = {"periods": 0, "deadline_misses": 0, "max_period_s": 0.0}
        self.malformed_frames = 0
        self.time = 0.0
        self.device_info: P.Info | None = None

    # ------------------------------------------------------------------ bus
    def _send(self, frame: P.Frame) -> None:
        assert self.bus is not None, "reset() opens the bus"
        self.bus.send(to_message(frame))

    def _safe_stop(self) -> None:
        """Zero torque on every finger, then servo off. Never raises."""
        if self.bus is None:
            return
        frames = [P.encode_torque(f, np.zeros(4), self.device_id)[0] for f in range(4)]
        for frame in [*frames, P.servo_off(self.device_id)]:
            try:                     # each frame on its own: a refused one stops none of the rest
                self._send(frame)
            except Exception:  # noqa: BLE001 - the bus may be the fault
                pass

    def _recv(self, deadline: float) -> P.Frame | None:
        assert self.bus is not None, "reset() opens the bus"
        while True:
            left = deadline - time.perf_counter()
            if left <= 0:
                return None
            msg = self.bus.recv(left)
            if msg is None:
                return None
            try:
                return from_message(msg)
            except P.ProtocolError:
                self.malformed_frames += 1

    def _read_positions(self) -> np.ndarray:
        """Wait for one position frame of each finger; raise HardwareFault on timeout."""
        got = np.zeros(4, dtype=bool)
        q = self.q.copy()
        deadline = time.perf_counter() + self.timeout_s
        while not got.all():
            frame = self._recv(deadline)
            if frame is None:
                raise HardwareFault(f"no position frame for {self.timeout_s * 1e3:.0f} ms "
                                    f"(missing fingers {[_FINGERS[i] for i in np.flatnonzero(~got)]})")
            msg, dev = P.split_id(frame.arbitration_id)
            if dev != self.device_id or not P.MSG_POSITION <= msg < P.MSG_POSITION + 4:
                continue
            try:
                f, qf = P.decode_position(frame)
            except P.ProtocolError:
                self.malformed_frames += 1
                continue
            q[4 * f:4 * f + 4] = qf
            got[f] = True
        return q

    def _request(self, frame: P.Frame, msg_id: int, timeout: float = 0.5) -> P.Frame:
        self._send(frame)
        deadline = time.perf_counter() + timeout
        while True:
            reply = self._recv(deadline)
            if reply is None:
                raise HardwareFault(f"no reply to request {msg_id:#04x} within {timeout} s; is "
                                    "the hand powered and on this bus and device id?")
            if not reply.is_remote and P.split_id(reply.arbitration_id) == (msg_id, self.device_id):
                return reply

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if self.bus is None:
            self.bus = open_bus(self.interface, self.channel, **self.bus_kwargs)
        while self.bus.recv(0.0) is not None:       # flush
            pass
        self._send(P.servo_off(self.device_id))
        self.device_info = P.decode_info(self._request(P.info_request(self.device_id), P.MSG_INFO))
        status = P.decode_status(self.device_info.status, self.status_convention)
        if status.get("temperature_fault") or status.get("communication_fault"):
            self._safe_stop()
            raise HardwareFault(f"the hand reports a fault in its status byte: {status}")
        self.serial = P.decode_serial(self._request(P.serial_request(self.device_id),
                                                    P.MSG_SERIAL))
        self._send(P.set_period(int(round(self.control_dt * 1000)), device_id=self.device_id))
        self._send(P.servo_on(self.device_id))
        self.q = self._read_positions()
        self.qd[:] = 0.0
        if self.pregrasp is not None:
            self._go_to_pregrasp()
        self._wait_for_object()
        self.time = 0.0
        self._t_last = time.perf_counter()
        self.timing = {"periods": 0, "deadline_misses": 0, "max_period_s": 0.0}
        obs, x = self._observe()
        self.task.reset(np.array(x), self.np_random)
        obs, _ = self._observe()
        return obs, self._info(None)

    def _go_to_pregrasp(self, tol: float = 0.02) -> None:
        """Joint-space PD u = K_p (q* − q) − K_d q̇ (N·m/rad, N·m·s/rad) until ‖q* − q‖∞ < tol."""
        kp, kd = self.pregrasp_gains
        assert self.pregrasp is not None, "reset() calls this only with a pre-grasp posture"
        t_end = time.perf_counter() + self.pregrasp_timeout_s
        t_last = time.perf_counter()
        while True:
            err = self.pregrasp - self.q
            if np.max(np.abs(err)) < tol:
                return
            if time.perf_counter() > t_end:
                self._safe_stop()
                raise HardwareFault(f"pre-grasp posture not reached within "
                                    f"{self.pregrasp_timeout_s} s (max error "
                                    f"{np.max(np.abs(err)):.3f} rad)")
            u = np.clip(kp * err - kd * self.qd, -self.u_max, self.u_max)
            for f in range(4):
                self._send(P.encode_torque(f, u[4 * f:4 * f + 4], self.device_id,
                                           self.torque_constant)[0])
            q = self._read_positions()
            now = time.perf_counter()
            self.qd = self.alpha * (q - self.q) / max(now - t_last, 1e-6) + (1 - self.alpha) * self.qd
            self.q, t_last = q, now

    def _wait_for_object(self) -> None:
        w = self.wait_for_object
        if callable(w):
            while not w():
                time.sleep(0.01)
        elif w == "key":
            input("Place the object in the grasp, then press Enter ")
        elif float(w) > 0:
            time.sleep(float(w))

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        try:
            a, _ = episode.validate_action(action, self.n_joints)
        except ValueError as exc:
            self._safe_stop()
            raise ValueError(f"{exc} (the hand was set to zero torque)") from None
        clamped = False
        failure = None
        try:
            assert self.bus is not None, "reset() opens the bus"
            # Drop any backlog, so the positions read below are this period's, never stale ones.
            while self.bus.recv(0.0) is not None:
                pass
            for f in range(4):
                frame, c = P.encode_torque(f, a[4 * f:4 * f + 4], self.device_id,
                                           self.torque_constant)
                clamped |= c
                self._send(frame)
            q = self._read_positions()
        except HardwareFault as exc:
            failure = f"hardware: {exc}"
        except Exception as exc:  # bus errors (can.CanError) and anything else
            first = (str(exc).splitlines() or [""])[0]     # python-can appends a traceback
            failure = f"hardware: {type(exc).__name__}: {first}"
        if failure is not None:
            self._safe_stop()
            obs, _ = self._observe()
            return obs, 0.0, True, False, self._info(failure)
        now = time.perf_counter()
        dt = now - self._t_last
        self._t_last = now
        self.qd = self.alpha * (q - self.q) / max(dt, 1e-6) + (1 - self.alpha) * self.qd
        self.q = q
        self.time += self.control_dt
        self.timing["periods"] += 1
        self.timing["max_period_s"] = max(self.timing["max_period_s"], dt)
        if dt > 1.5 * self.control_dt:
            self.timing["deadline_misses"] += 1
        obs, _ = self._observe()
        info = self._info(None)
        info["action_clipped"] = clamped
        truncated = self.time >= self.horizon_s - 1e-9
        return obs, 0.0, False, truncated, info

    def _observe(self) -> tuple[np.ndarray, list[float]]:
        nom = self.nominal
        nom.update(self.q)
        p_t = nom.tip_positions()[self.grasp_idx]
        R_pf = nom.tip_rotations()[self.grasp_idx]
        normals = contact_normals(p_t, self.surface)                      # Alg. 3.1
        loc = contact_points(normals, R_pf, self.radii)                   # Alg. 3.2–3.3
        xi = surface_coordinates(loc, 1.0)
        o = list(self.hand.frame_order)
        p1, p2, p3 = p_t[o].tolist()        # the three frame fingertips, in frame order
        x = task_state_floats(p1, p2, p3, self.R0.tolist())
        r = self.task.reference(self.time)[0].tolist()
        # Emulated touch: contact at every grasping fingertip, location, ξ and normal from the
        # geometry; the force and slip channels are zero (the hand measures no force).
        rows: list[float] = []
        for i in range(len(self.fingers)):
            rows += [1.0, *loc[i].tolist(), *xi[i].tolist(), *normals[i].tolist()]
            rows += [0.0] * (TACTILE_WIDTH - 9)
        obs = observation(self.q.tolist() + self.qd.tolist(), rows, x, r)
        return obs, x

    def _info(self, failure: str | None) -> dict[str, Any]:
        return {"time": self.time, "failure": failure, "cost": 0.0,
                "timing": dict(self.timing), "malformed_frames": self.malformed_frames,
                "device": None if self.device_info is None else vars(self.device_info).copy()}

    def close(self) -> None:
        self._safe_stop()
        if self.bus is not None:
            self.bus.shutdown()
            self.bus = None
