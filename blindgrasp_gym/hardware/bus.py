"""python-can transport for :mod:`.protocol` frames (kept apart from the codec)."""

from __future__ import annotations

from .protocol import Frame

__all__ = ["to_message", "from_message", "open_bus"]


def to_message(frame: Frame):
    import can

    return can.Message(arbitration_id=frame.arbitration_id, data=frame.data,
                       is_remote_frame=frame.is_remote, is_extended_id=False,
                       dlc=0 if frame.is_remote else len(frame.data))


def from_message(msg) -> Frame:
    return Frame(msg.arbitration_id, bytes(msg.data) if not msg.is_remote_frame else b"",
                 bool(msg.is_remote_frame))


def open_bus(interface: str, channel: str, **kwargs):
    """``can.Bus(interface=..., channel=...)`` with a clear error when python-can is missing."""
    try:
        import can
    except ImportError:
        raise ImportError("the hardware path needs python-can: pip install 'blindgrasp-gym"
                          "[hardware]'") from None
    return can.Bus(interface=interface, channel=channel, **kwargs)
