"""Allegro Hand v4 CAN protocol: encode and decode frames, no bus and no I/O.

A frame is ``Frame(arbitration_id, data, is_remote)``; 11-bit standard IDs at 1 Mbit/s, wire
ID = ``(msg_id << 2) | device_id`` with device id 0–3. Payloads are little-endian. The facts
and their public sources are in ``docs/can_protocol.md``. Scaling constants are parameters where
the sources disagree:

* position: rad = count · ``position_scale`` with the default (333.3/65536)·π/180 ≈ 8.88e-5
  rad/count (W4, TL, PM, L4; FB uses 333);
* torque: PWM = τ [N·m] · ``torque_constant`` (1200 for hardware version 4, 800 for older
  units — the sources disagree), clamped to min(global limit, per-joint limit);
* status byte: bit0 = servo on; the other bits follow ``status_convention`` ``"w4"`` (bit1
  temperature fault, bit2 internal communication fault; W4, TL) or ``"fb"`` (bit1 temperature,
  bit2 throttle, bit3 communication timeout, bit4 palm temperature; FB, PM).

Malformed frames raise :class:`ProtocolError` (a ``ValueError``) that says what is wrong.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np

__all__ = [
    "ProtocolError", "Frame", "Info", "wire_id", "split_id",
    "MSG_SERVO_ON", "MSG_SERVO_OFF", "MSG_TORQUE", "MSG_POSITION", "MSG_SET_PERIOD", "MSG_INFO",
    "MSG_SERIAL", "MSG_TEMPERATURE", "MSG_IMU",
    "POSITION_SCALE", "TORQUE_CONSTANT_V4", "TORQUE_CONSTANT_LEGACY", "PWM_LIMIT_GLOBAL",
    "PWM_LIMITS_FINGER", "PWM_LIMITS_THUMB",
    "servo_on", "servo_off", "set_period", "position_request", "info_request",
    "serial_request", "temperature_request", "encode_torque", "decode_torque",
    "encode_position", "decode_position", "encode_info", "decode_info", "decode_status",
    "encode_serial", "decode_serial", "encode_temperature", "decode_temperature", "decode",
]

MSG_SERVO_ON = 0x40
MSG_SERVO_OFF = 0x41
MSG_TORQUE = 0x60          # + finger
MSG_POSITION = 0x20        # + finger
MSG_SET_PERIOD = 0x81
MSG_INFO = 0x80
MSG_SERIAL = 0x88
MSG_TEMPERATURE = 0x38     # + finger
MSG_IMU = 0x30

POSITION_SCALE = 333.3 / 65536.0 * math.pi / 180.0   # rad per count
TORQUE_CONSTANT_V4 = 1200.0                          # PWM per N·m, hardware v4
TORQUE_CONSTANT_LEGACY = 800.0
PWM_LIMIT_GLOBAL = 1200
PWM_LIMITS_FINGER = (375, 675, 450, 285)             # j0..j3 of index, middle, ring
PWM_LIMITS_THUMB = (525, 405, 270, 270)              # j12..j15
N_FINGERS = 4
THUMB = 3


class ProtocolError(ValueError):
    """A frame that does not follow the Allegro v4 protocol."""


@dataclass(frozen=True)
class Frame:
    arbitration_id: int
    data: bytes = b""
    is_remote: bool = False

    def __post_init__(self):
        if not 0 <= self.arbitration_id < 0x800:
            raise ProtocolError(f"CAN id {self.arbitration_id:#x} is not an 11-bit standard id")
        if len(self.data) > 8:
            raise ProtocolError(f"CAN payload of {len(self.data)} bytes; at most 8")


@dataclass(frozen=True)
class Info:
    hardware_version: int
    firmware_version: int
    left_hand: bool
    temperature_c: int
    status: int


def _check_device(device_id: int) -> None:
    if not (isinstance(device_id, (int, np.integer)) and 0 <= device_id <= 3):
        raise ProtocolError(f"device id must be 0-3, got {device_id!r}")


def _check_finger(finger: int) -> None:
    if not (isinstance(finger, (int, np.integer)) and 0 <= finger < N_FINGERS):
        raise ProtocolError(f"finger must be 0-3 (index, middle, ring, thumb), got {finger!r}")


def wire_id(msg_id: int, device_id: int = 0) -> int:
    """(msg_id << 2) | device_id."""
    _check_device(device_id)
    return (msg_id << 2) | device_id


def split_id(arbitration_id: int) -> tuple[int, int]:
    """(msg_id, device_id) of a received frame."""
    return (arbitration_id & ~3) >> 2, arbitration_id & 3


def _expect(frame: Frame, msg_base: int, span: int, dlc: int | tuple[int, ...],
            device_id: int | None) -> tuple[int, int]:
    msg, dev = split_id(frame.arbitration_id)
    if not msg_base <= msg < msg_base + span:
        raise ProtocolError(f"frame id {frame.arbitration_id:#05x} (msg {msg:#04x}) is not "
                            f"message {msg_base:#04x}")
    if device_id is not None and dev != device_id:
        raise ProtocolError(f"frame from device {dev}, expected device {device_id}")
    dlcs = (dlc,) if isinstance(dlc, int) else dlc
    if frame.is_remote or len(frame.data) not in dlcs:
        want = " or ".join(str(d) for d in dlcs)
        got = "a remote frame" if frame.is_remote else f"{len(frame.data)} bytes"
        raise ProtocolError(f"message {msg:#04x} needs a data frame of {want} bytes, got {got}")
    return msg - msg_base, dev


# ---------------------------------------------------------------------------- commands
def servo_on(device_id: int = 0) -> Frame:
    return Frame(wire_id(MSG_SERVO_ON, device_id))


def servo_off(device_id: int = 0) -> Frame:
    return Frame(wire_id(MSG_SERVO_OFF, device_id))


def set_period(position_ms: int = 3, imu_ms: int = 0, temperature_ms: int = 0,
               status_ms: int | None = 0, device_id: int = 0) -> Frame:
    """Periodic reports (0 = off). DLC 8 with the status period (WIKI, FB, PM); ``status_ms=None``
    gives the 6-byte form W4 sends."""
    vals = [position_ms, imu_ms, temperature_ms] + ([] if status_ms is None else [status_ms])
    if any(not 0 <= v <= 0xFFFF for v in vals):
        raise ProtocolError(f"periods must be 0-65535 ms, got {vals}")
    return Frame(wire_id(MSG_SET_PERIOD, device_id), struct.pack(f"<{len(vals)}H", *vals))


def position_request(finger: int, device_id: int = 0) -> Frame:
    _check_finger(finger)
    return Frame(wire_id(MSG_POSITION + finger, device_id), b"", True)


def info_request(device_id: int = 0) -> Frame:
    return Frame(wire_id(MSG_INFO, device_id), b"", True)


def serial_request(device_id: int = 0) -> Frame:
    return Frame(wire_id(MSG_SERIAL, device_id), b"", True)


def temperature_request(finger: int, device_id: int = 0) -> Frame:
    _check_finger(finger)
    return Frame(wire_id(MSG_TEMPERATURE + finger, device_id), b"", True)


# ---------------------------------------------------------------------------- torque
def _pwm_limits(finger: int, global_limit: int) -> np.ndarray:
    per = PWM_LIMITS_THUMB if finger == THUMB else PWM_LIMITS_FINGER
    return np.minimum(np.asarray(per), global_limit)


def encode_torque(finger: int, torque_nm, device_id: int = 0,
                  torque_constant: float = TORQUE_CONSTANT_V4,
                  global_limit: int = PWM_LIMIT_GLOBAL) -> tuple[Frame, bool]:
    """Torque command for one finger's 4 joints (N·m). Returns (frame, clamped) where clamped
    says whether a joint hit min(global, per-joint) PWM limit. NaN/inf raise."""
    _check_finger(finger)
    tau = np.asarray(torque_nm, dtype=float)
    if tau.shape != (4,) or not np.all(np.isfinite(tau)):
        raise ProtocolError(f"torque must be 4 finite N·m values, got {torque_nm!r}")
    pwm = np.rint(tau * torque_constant)
    lim = _pwm_limits(finger, global_limit)
    clipped = np.clip(pwm, -lim, lim)
    data = struct.pack("<4h", *(int(v) for v in clipped))
    return Frame(wire_id(MSG_TORQUE + finger, device_id), data), bool(np.any(clipped != pwm))


def decode_torque(frame: Frame, torque_constant: float = TORQUE_CONSTANT_V4,
                  device_id: int | None = None) -> tuple[int, np.ndarray, np.ndarray]:
    """(finger, PWM counts (4,), N·m (4,)) of a torque frame."""
    finger, _ = _expect(frame, MSG_TORQUE, N_FINGERS, 8, device_id)
    pwm = np.array(struct.unpack("<4h", frame.data), dtype=float)
    return finger, pwm, pwm / torque_constant


# ---------------------------------------------------------------------------- position
def encode_position(finger: int, q_rad, device_id: int = 0,
                    position_scale: float = POSITION_SCALE) -> Frame:
    """A position report (what the hand sends), joint angles in rad."""
    _check_finger(finger)
    q = np.asarray(q_rad, dtype=float)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        raise ProtocolError(f"positions must be 4 finite angles, got {q_rad!r}")
    counts = np.rint(q / position_scale)
    if np.any(np.abs(counts) > 32767):
        raise ProtocolError(f"angle out of the int16 range of the position report: {q_rad!r}")
    return Frame(wire_id(MSG_POSITION + finger, device_id),
                 struct.pack("<4h", *(int(c) for c in counts)))


def decode_position(frame: Frame, position_scale: float = POSITION_SCALE,
                    device_id: int | None = None) -> tuple[int, np.ndarray]:
    """(finger, joint angles (4,) rad) of a position report."""
    finger, _ = _expect(frame, MSG_POSITION, N_FINGERS, 8, device_id)
    return finger, np.array(struct.unpack("<4h", frame.data), dtype=float) * position_scale


# ---------------------------------------------------------------------------- info, serial, temp
def encode_info(info: Info, device_id: int = 0) -> Frame:
    return Frame(wire_id(MSG_INFO, device_id),
                 struct.pack("<HHBBB", info.hardware_version, info.firmware_version,
                             int(info.left_hand), info.temperature_c, info.status))


def decode_info(frame: Frame, device_id: int | None = None) -> Info:
    _expect(frame, MSG_INFO, 1, 7, device_id)
    hw, fw, hand, temp, status = struct.unpack("<HHBBB", frame.data)
    if hand not in (0, 1):
        raise ProtocolError(f"hand type byte {hand}; 0 (right) or 1 (left) expected")
    return Info(hw, fw, bool(hand), temp, status)


def decode_status(status: int, convention: str = "w4") -> dict[str, bool]:
    """Status bits (docs/can_protocol.md, 'Status byte'). ``convention``: ``"w4"`` (W4, TL) or
    ``"fb"`` (FB, PM)."""
    if convention == "w4":
        names = ("servo_on", "temperature_fault", "communication_fault")
    elif convention == "fb":
        names = ("servo_on", "temperature_fault", "throttle", "communication_timeout",
                 "palm_temperature")
    else:
        raise ValueError(f"status convention must be 'w4' or 'fb', got {convention!r}")
    return {n: bool(status >> k & 1) for k, n in enumerate(names)}


def encode_serial(serial: str, device_id: int = 0) -> Frame:
    raw = serial.encode("ascii")
    if len(raw) != 8:
        raise ProtocolError(f"serial must be 8 ASCII characters, got {serial!r}")
    return Frame(wire_id(MSG_SERIAL, device_id), raw)


def decode_serial(frame: Frame, device_id: int | None = None) -> str:
    _expect(frame, MSG_SERIAL, 1, 8, device_id)
    try:
        return frame.data.decode("ascii")
    except UnicodeDecodeError:
        raise ProtocolError(f"serial bytes {frame.data.hex()} are not ASCII") from None


def encode_temperature(finger: int, celsius, device_id: int = 0) -> Frame:
    _check_finger(finger)
    t = [int(v) for v in celsius]
    if len(t) != 4 or any(not 0 <= v <= 255 for v in t):
        raise ProtocolError(f"4 temperatures 0-255 °C expected, got {celsius!r}")
    return Frame(wire_id(MSG_TEMPERATURE + finger, device_id), bytes(t))


def decode_temperature(frame: Frame, device_id: int | None = None) -> tuple[int, list[int]]:
    """(finger, 4 joint temperatures in °C): 4×u8 (FB; W4's int32 reading looks wrong)."""
    finger, _ = _expect(frame, MSG_TEMPERATURE, N_FINGERS, 4, device_id)
    return finger, list(frame.data)


def decode(frame: Frame, position_scale: float = POSITION_SCALE,
           torque_constant: float = TORQUE_CONSTANT_V4):
    """Decode any frame a host can receive: ("position", finger, q) | ("info", Info) |
    ("serial", str) | ("temperature", finger, list) | ("torque", finger, N·m) | ("servo_on",) |
    ("servo_off",) | ("set_period", tuple) | ("request", msg_id). Unknown ids raise."""
    msg, _ = split_id(frame.arbitration_id)
    if frame.is_remote:
        return ("request", msg)
    if MSG_POSITION <= msg < MSG_POSITION + N_FINGERS:
        return ("position",) + decode_position(frame, position_scale)
    if MSG_TORQUE <= msg < MSG_TORQUE + N_FINGERS:
        f, _, tau = decode_torque(frame, torque_constant)
        return ("torque", f, tau)
    if MSG_TEMPERATURE <= msg < MSG_TEMPERATURE + N_FINGERS:
        return ("temperature",) + decode_temperature(frame)
    if msg == MSG_INFO:
        return ("info", decode_info(frame))
    if msg == MSG_SERIAL:
        return ("serial", decode_serial(frame))
    if msg == MSG_SERVO_ON:
        return ("servo_on",)
    if msg == MSG_SERVO_OFF:
        return ("servo_off",)
    if msg == MSG_SET_PERIOD:
        if len(frame.data) not in (6, 8):
            raise ProtocolError(f"set-period frame of {len(frame.data)} bytes; 6 or 8 expected")
        return ("set_period", struct.unpack(f"<{len(frame.data) // 2}H", frame.data))
    raise ProtocolError(f"unknown message id {msg:#04x} (wire id {frame.arbitration_id:#05x})")
