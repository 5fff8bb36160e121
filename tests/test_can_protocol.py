"""The Allegro v4 CAN codec: byte-exact against the logged frames of docs/can_protocol.md
('Logged frames') and round trips."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from blindgrasp_gym.hardware.protocol import (
    POSITION_SCALE, Frame, Info, ProtocolError, decode, decode_info, decode_position,
    decode_serial, decode_status, decode_temperature, decode_torque, encode_info, encode_position,
    encode_serial, encode_temperature, encode_torque, info_request, position_request, servo_off,
    servo_on, set_period, split_id, wire_id)


def test_ids():
    assert wire_id(0x20, 0) == 0x080 and wire_id(0x60, 0) == 0x180 and wire_id(0x80) == 0x200
    assert wire_id(0x38) == 0x0E0 and wire_id(0x40) == 0x100 and wire_id(0x41) == 0x104
    assert wire_id(0x81) == 0x204
    assert split_id(0x08D) == (0x23, 1)
    with pytest.raises(ProtocolError, match="device id"):
        wire_id(0x20, 4)


def test_logged_position_reply():
    f = Frame(0x080, bytes.fromhex("CAFDBDFE90FFCEFF"))
    finger, q = decode_position(f)
    assert finger == 0
    deg = np.degrees(q)
    np.testing.assert_allclose(deg, [-2.88, -1.64, -0.57, -0.25], atol=0.006)
    np.testing.assert_allclose(q / POSITION_SCALE, [-566, -323, -112, -50])
    assert encode_position(0, q).data == f.data            # byte-exact round trip


def test_logged_info():
    info = decode_info(Frame(0x200, bytes.fromhex("02040604003C05")))
    assert info == Info(0x0402, 0x0406, False, 60, 0x05)
    assert info.hardware_version >> 8 == 4                    # W4 then selects constant 1200
    assert encode_info(info).data == bytes.fromhex("02040604003C05")
    s = decode_status(info.status)
    assert s["servo_on"] and not s["temperature_fault"] and s["communication_fault"]
    assert decode_status(info.status, "fb")["throttle"]


def test_logged_temperature():
    finger, t = decode_temperature(Frame(0x0E0, bytes.fromhex("2B2A2925")))
    assert finger == 0 and t == [43, 42, 41, 37]
    assert encode_temperature(0, t).data == bytes.fromhex("2B2A2925")


def test_logged_torque_frame():
    frame, clamped = encode_torque(0, np.array([2, 203, 66, 37]) / 1200.0)
    assert frame.arbitration_id == 0x180 and not clamped
    assert frame.data == bytes.fromhex("0200CB0042002500")
    finger, pwm, tau = decode_torque(frame)
    assert finger == 0 and list(pwm) == [2, 203, 66, 37]


def test_torque_limits_are_enforced():
    frame, clamped = encode_torque(0, [10.0, -10.0, 0.1, 0.0])
    _, pwm, _ = decode_torque(frame)
    assert clamped and list(pwm) == [375, -675, 120, 0]
    frame, _ = encode_torque(3, [10.0] * 4)                   # thumb limits
    assert list(decode_torque(frame)[1]) == [525, 405, 270, 270]
    frame, _ = encode_torque(1, [1.0] * 4, torque_constant=800.0, global_limit=300)
    assert list(decode_torque(frame)[1]) == [300, 300, 300, 285]
    for bad in ([np.nan, 0, 0, 0], [0, 0, 0], [np.inf] * 4):
        with pytest.raises(ProtocolError, match="finite"):
            encode_torque(0, bad)


@given(finger=st.integers(0, 3), dev=st.integers(0, 3),
       q=st.lists(st.floats(-2.8, 2.8), min_size=4, max_size=4))
@settings(max_examples=200, deadline=None)
def test_position_round_trip(finger, dev, q):
    f = encode_position(finger, q, device_id=dev)
    f2, q2 = decode_position(f, device_id=dev)
    assert f2 == finger
    np.testing.assert_allclose(q2, q, atol=POSITION_SCALE / 2 + 1e-12)


@given(finger=st.integers(0, 3), tau=st.lists(st.floats(-0.2, 0.2), min_size=4, max_size=4))
@settings(max_examples=200, deadline=None)
def test_torque_round_trip_within_quantisation(finger, tau):
    f, clamped = encode_torque(finger, tau)
    assert not clamped
    _, _, t2 = decode_torque(f)
    np.testing.assert_allclose(t2, tau, atol=0.5 / 1200 + 1e-12)


def test_commands_and_requests():
    assert servo_on().data == b"" and servo_on().arbitration_id == 0x100
    assert servo_off(2).arbitration_id == 0x106
    assert set_period(3).data == bytes([3, 0, 0, 0, 0, 0, 0, 0])
    assert len(set_period(3, status_ms=None).data) == 6
    r = position_request(2)
    assert r.is_remote and r.arbitration_id == 0x088 and r.data == b""
    assert info_request().is_remote
    assert decode(set_period(3)) == ("set_period", (3, 0, 0, 0))
    assert decode(r) == ("request", 0x22)


def test_serial():
    assert decode_serial(encode_serial("A1B2C3D4")) == "A1B2C3D4"
    with pytest.raises(ProtocolError, match="8 ASCII"):
        encode_serial("short")


@pytest.mark.parametrize("frame,match", [
    (Frame(0x080, bytes(7)), "8 bytes, got 7 bytes"),            # wrong DLC
    (Frame(0x080, b"", True), "remote"),               # RTR where data was expected
    (Frame(0x3FC, bytes(8)), "unknown message"),       # unknown id
    (Frame(0x200, bytes.fromhex("0204060409 3C05".replace(" ", ""))), "hand type"),
])
def test_malformed_frames_raise_clear_errors(frame, match):
    with pytest.raises(ProtocolError, match=match):
        if split_id(frame.arbitration_id)[0] == 0x80:
            decode_info(frame)
        elif frame.arbitration_id == 0x3FC:
            decode(frame)
        else:
            decode_position(frame)


def test_frame_validation():
    with pytest.raises(ProtocolError, match="11-bit"):
        Frame(0x800)
    with pytest.raises(ProtocolError, match="at most 8"):
        Frame(0x080, bytes(9))
    with pytest.raises(ProtocolError, match="device 1"):
        decode_position(Frame(0x081, bytes(8)), device_id=0)
    assert math.isclose(POSITION_SCALE, 8.876e-5, rel_tol=1e-3)
