"""A socketcand server on 127.0.0.1, as a bus for the simulated Allegro in its own process.

socketcand (linux-can/socketcand) serves a CAN bus over TCP in an ASCII protocol, and python-can's
``socketcand`` interface is its client. :class:`SocketcandServer` is the server side of the part
that client uses, with the bus-like methods the simulated hand calls (``recv(timeout)``,
``send(msg)``, ``shutdown()``), so ``SimulatedAllegro(interface="socketcand")`` is served to
``can.Bus(interface="socketcand", channel="can0", host="127.0.0.1", port=P)`` unchanged::

    server  < hi >                                   on connect
    client  < open can0 >            server  < ok >  (< error ... > for another channel)
    client  < rawmode >              server  < ok >
    client  < send 104 0  >                          a frame: id, length, bytes, all hex
    server  < frame 080 1712.000123 0A00F5FF... >    a frame: id, SECONDS.USECS, hex data

Ids have 3 hex digits (standard) or 8 (extended). What it has to handle:

* **No remote flag.** ``< send >`` carries no RTR bit, and python-can's client drops
  ``is_remote_frame``: a request (a remote frame) arrives as a 0-length data frame. ``remote_ids``
  names the ids whose 0-length frames are taken as requests.
* **The handshake is read whole.** The client reads each ``< ok >`` with one ``recv`` and
  compares it to the whole string, so no bus frame may follow it in the same TCP segment: bus
  frames go to a client once it has sent its first frame in rawmode (or 0.2 s after its
  ``< ok >``, for a client that only listens). Before then they are dropped, as a bus
  without that node would not deliver them to it.
* **Rawmode errors are frames to the client.** python-can parses ``< error ... >`` as an error
  frame with a hex id, so a malformed command in rawmode is counted (``malformed``), not answered.

One client at a time: a second connection gets ``< error ... >`` and is closed; when a client
goes, the next one can connect. 127.0.0.1 only: the protocol has no authentication. There is no
thread: the caller's ``recv`` accepts, reads and writes (the simulated hand calls ``recv(0)``
every period), so ``shutdown()`` (or the hand's ``stop()``) leaves nothing running.
"""

from __future__ import annotations

import select
import socket
import time
from collections import deque
from collections.abc import Callable, Iterable

import can

__all__ = ["SocketcandServer", "LOOPBACK", "DEFAULT_PORT", "encode_frame", "parse_command"]

LOOPBACK = "127.0.0.1"
DEFAULT_PORT = 29536            # socketcand's default port
_LISTEN_GRACE_S = 0.2           # a client that never sends gets frames this long after < ok >
_MAX_BACKLOG = 1 << 20          # bytes queued for a client that stopped reading: drop it


def encode_frame(msg: can.Message, timestamp: float | None = None) -> bytes:
    """``< frame ID SECONDS.USECS HEXDATA >`` of a message (what the server sends)."""
    t = time.time() if timestamp is None else timestamp
    ident = (f"{msg.arbitration_id & 0x1FFFFFFF:08X}" if msg.is_extended_id
             else f"{msg.arbitration_id & 0x7FF:03X}")
    data = b"" if msg.is_remote_frame else bytes(msg.data)
    return f"< frame {ident} {t:.6f} {data.hex().upper()} >".encode("ascii")


def parse_command(text: str) -> list[str]:
    """The words of one ``< ... >`` command (ValueError if it is not one)."""
    text = text.strip()
    if not (text.startswith("<") and text.endswith(">")):
        raise ValueError(f"not a socketcand command: {text!r}")
    return text[1:-1].split()


def _send_frame(words: list[str], remote_ids: frozenset[int]) -> can.Message:
    """The message of ``send ID LEN B0 B1 ...`` (ValueError if malformed)."""
    if len(words) < 3:
        raise ValueError(f"send needs an id and a length: {words}")
    ident, length, data = words[1], int(words[2], 16), bytes(int(b, 16) for b in words[3:])
    if len(ident) not in (3, 8):
        raise ValueError(f"CAN id {ident!r} is neither 3 (standard) nor 8 (extended) hex digits")
    if length != len(data) or length > 8:
        raise ValueError(f"length {length} with {len(data)} data bytes")
    arb, ext = int(ident, 16), len(ident) == 8
    if not ext and arb > 0x7FF:
        raise ValueError(f"standard id {ident} above 0x7FF")
    remote = length == 0 and not ext and arb in remote_ids
    return can.Message(arbitration_id=arb, is_extended_id=ext, is_remote_frame=remote,
                       data=b"" if remote else data, dlc=length, is_rx=True,
                       timestamp=time.time())


class SocketcandServer:
    """``SocketcandServer(channel="can0", host="127.0.0.1", port=29536)``; ``port=0`` picks a
    free port (``.port`` says which). ``remote_ids``: standard ids whose 0-length frames are
    requests (remote frames). ``on_client(event, peer)`` is called with ``"connected"`` and
    ``"left"`` (and ``"refused"``), from the thread that calls ``recv``."""

    def __init__(self, channel: str = "can0", host: str = LOOPBACK, port: int = DEFAULT_PORT,
                 remote_ids: Iterable[int] = (),
                 on_client: Callable[[str, str], None] | None = None):
        if host not in (LOOPBACK, "localhost"):
            raise ValueError(f"the simulated socketcand server binds {LOOPBACK} only, not "
                             f"{host!r}: the protocol has no authentication, and anything that "
                             "reaches the port drives the hand")
        if not 0 <= int(port) <= 0xFFFF:
            raise ValueError(f"port must be 0-65535, got {port!r}")
        self.channel = channel
        self.remote_ids = frozenset(int(i) for i in remote_ids)
        self.on_client = on_client
        self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._listener.bind((LOOPBACK, int(port)))
            self._listener.listen(1)
        except OSError:
            self._listener.close()
            raise
        self._listener.setblocking(False)
        self.host, self.port = self._listener.getsockname()[:2]
        self._client: socket.socket | None = None
        self._peer = ""
        self._state = "closed"          # open (waiting for < open >), mode, raw
        self._ready_at = float("inf")   # when bus frames start going to the client
        self._rx = bytearray()
        self._tx = bytearray()
        self._queue: deque[can.Message] = deque()
        self.clients = 0                # connections served
        self.refused = 0                # connections turned away (one client at a time)
        self.malformed = 0              # commands that could not be parsed
        self.dropped = 0                # frames sent while no client was ready for them
        self._closed = False

    # ------------------------------------------------------------------ bus-like API
    @property
    def connected(self) -> bool:
        return self._client is not None

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame a client sent, waiting up to ``timeout`` s (None: forever)."""
        deadline = None if timeout is None else time.perf_counter() + max(timeout, 0.0)
        while True:
            if self._queue:
                return self._queue.popleft()
            if self._closed:
                return None
            left = None if deadline is None else max(deadline - time.perf_counter(), 0.0)
            self._poll(left)
            if self._queue:
                return self._queue.popleft()
            if deadline is not None and time.perf_counter() >= deadline:
                return None

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Put a frame on the bus: to the client, once it is ready (dropped otherwise)."""
        if self._client is None or self._state != "raw" or time.perf_counter() < self._ready_at:
            self.dropped += 1
            return
        self._write(encode_frame(msg))

    def shutdown(self) -> None:
        self._closed = True
        self._drop_client(notify=False)
        self._listener.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.shutdown()

    # ------------------------------------------------------------------ internals
    def _poll(self, timeout: float | None) -> None:
        rlist = [self._listener] + ([self._client] if self._client is not None else [])
        wlist = [self._client] if self._client is not None and self._tx else []
        try:
            readable, writable, _ = select.select(rlist, wlist, [], timeout)
        except (OSError, ValueError):      # a socket closed under us
            self._drop_client()
            return
        if self._listener in readable:
            self._accept()
        if self._client is not None and self._client in readable:
            try:
                data = self._client.recv(65536)
            except (BlockingIOError, InterruptedError):
                data = None
            except OSError:
                data = b""
            if data == b"":
                self._drop_client()
            elif data:
                self._rx += data
                self._parse()
        if self._client is not None and self._client in writable:
            self._flush()

    def _event(self, event: str, peer: str) -> None:
        if self.on_client is not None:
            self.on_client(event, peer)

    def _accept(self) -> None:
        try:
            sock, addr = self._listener.accept()
        except (BlockingIOError, InterruptedError, OSError):
            return
        peer = f"{addr[0]}:{addr[1]}"
        if self._client is not None:
            self.refused += 1
            try:
                sock.setblocking(False)
                sock.send(b"< error the simulated hand serves one client at a time >")
            except OSError:
                pass
            sock.close()
            self._event("refused", peer)
            return
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._client, self._state, self._ready_at = sock, "open", float("inf")
        self._peer = peer
        self._rx.clear()
        self._tx.clear()
        self.clients += 1
        self._event("connected", peer)
        self._write(b"< hi >")

    def _drop_client(self, notify: bool = True) -> None:
        if self._client is None:
            return
        try:
            self._client.close()
        except OSError:
            pass
        self._client, self._state, self._ready_at = None, "closed", float("inf")
        self._rx.clear()
        self._tx.clear()
        if notify:
            self._event("left", self._peer)

    def _write(self, data: bytes) -> None:
        self._tx += data
        if len(self._tx) > _MAX_BACKLOG:     # the client stopped reading
            self._drop_client()
            return
        self._flush()

    def _flush(self) -> None:
        while self._tx and self._client is not None:
            try:
                n = self._client.send(self._tx)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self._drop_client()
                return
            del self._tx[:n]

    def _parse(self) -> None:
        while self._client is not None:
            start = self._rx.find(b"<")
            if start < 0:
                self._rx.clear()
                return
            end = self._rx.find(b">", start)
            if end < 0:
                if len(self._rx) - start > 512:       # no command is this long
                    self.malformed += 1
                    self._rx.clear()
                else:
                    del self._rx[:start]
                return
            chunk = bytes(self._rx[start:end + 1])
            del self._rx[:end + 1]
            try:
                self._command(parse_command(chunk.decode("ascii")))
            except (ValueError, UnicodeDecodeError):
                self.malformed += 1

    def _command(self, words: list[str]) -> None:
        if not words:
            raise ValueError("empty command")
        cmd = words[0]
        if self._state == "open":
            if cmd != "open" or len(words) != 2:
                self._write(b"< error open a bus first: < open " + self.channel.encode() + b" > >")
            elif words[1] != self.channel:
                self._write(f"< error could not open bus {words[1]}: this server has "
                            f"{self.channel} >".encode("ascii", "replace"))
            else:
                self._state = "mode"
                self._write(b"< ok >")
        elif self._state == "mode":
            if cmd == "rawmode":
                self._state = "raw"
                self._ready_at = time.perf_counter() + _LISTEN_GRACE_S
                self._write(b"< ok >")
            elif cmd == "echo":
                self._write(b"< echo >")
            else:
                self._write(f"< error only rawmode is served, not {cmd} >".encode("ascii",
                                                                                  "replace"))
        elif self._state == "raw":
            if cmd == "send":
                self._queue.append(_send_frame(words, self.remote_ids))
                self._ready_at = min(self._ready_at, time.perf_counter())
            elif cmd == "echo":
                self._write(b"< echo >")
            else:
                raise ValueError(f"unknown rawmode command {cmd!r}")
