"""python-can transport for :mod:`.protocol` frames (kept apart from the codec)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from .protocol import Frame

__all__ = ["to_message", "from_message", "open_bus", "bus_options", "socketcand_options"]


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


@contextmanager
def bus_options(**kwargs) -> Iterator[None]:
    """Extra keyword arguments for the python-can buses opened inside the block, through
    python-can's runtime configuration ``can.rc`` (arguments given to ``can.Bus`` win). This is
    how socketcand's ``host`` and ``port`` reach code that opens its bus from an interface and
    a channel alone, as ``AllegroHardwareEnv`` does on its first ``reset()``::

        with bus_options(**socketcand_options("127.0.0.1", 29536)):
            env = AllegroHardwareEnv(interface="socketcand", channel="can0")
            obs, info = env.reset()
            ...
    """
    try:
        import can
    except ImportError:
        raise ImportError("the hardware path needs python-can: pip install 'blindgrasp-gym"
                          "[hardware]'") from None
    saved = {k: can.rc[k] for k in kwargs if k in can.rc}
    can.rc.update(kwargs)
    try:
        yield
    finally:
        for k in kwargs:
            can.rc.pop(k, None)
        can.rc.update(saved)


def socketcand_options(host: str, port: int, tcp_tune: bool = True) -> dict:
    """python-can's socketcand keyword arguments. ``tcp_tune`` (TCP_NODELAY, TCP_QUICKACK) is
    on: without it Nagle's algorithm holds a period's second to fourth torque frames until the
    server's next segment acknowledges the first."""
    return {"host": host, "port": int(port), "tcp_tune": bool(tcp_tune)}
