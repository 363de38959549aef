"""Loopback sockets of a mock autopilot: a TCP server (many clients), UDP out to a ground station, UDP in.

Everything is non-blocking and driven by the fleet thread's selector. A :class:`Channel` is one peer (a TCP
client, or a UDP remote address); each has its own MAVLink parser so interleaved streams never mix.
Endpoint strings follow ArduPilot SITL / MAVProxy: ``tcp:HOST:PORT`` (serve), ``udpout:HOST:PORT`` (send
to a GCS listening there), ``udpin:HOST:PORT`` (listen; answer whoever sent last).
"""

from __future__ import annotations

import contextlib
import errno
import socket
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

#: Drop outgoing telemetry for a peer whose unsent backlog exceeds this many bytes (a stalled reader).
MAX_BACKLOG_BYTES = 4 * 1024 * 1024
#: Kernel send buffer of an accepted TCP client.
KERNEL_SNDBUF_BYTES = 32 * 1024
#: A TCP peer's queued bytes are written as soon as they reach this size (else at the end of the loop turn).
FLUSH_BYTES = 16 * 1024


@dataclass(frozen=True)
class EndpointSpec:
    """One endpoint: ``kind`` tcp | udpout | udpin, ``host``, ``port`` (0 = pick a free port)."""

    kind: str
    host: str = "127.0.0.1"
    port: int = 0

    @classmethod
    def parse(cls, text: str) -> EndpointSpec:
        """``tcp:127.0.0.1:5760`` / ``udpout:127.0.0.1:14550`` / ``udpin:127.0.0.1:14560`` (also with ``://``)."""
        t = text.strip().replace("://", ":")
        parts = t.split(":")
        if len(parts) != 3 or parts[0] not in ("tcp", "tcpin", "udpout", "udpin", "udp") or not parts[2].isdigit():
            raise ValueError(f"endpoint {text!r}: expected tcp:HOST:PORT, udpout:HOST:PORT or udpin:HOST:PORT")
        kind = {"tcpin": "tcp", "udp": "udpin"}.get(parts[0], parts[0])
        return cls(kind, parts[1] or "127.0.0.1", int(parts[2]))

    def __str__(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"


def new_parser(sysid: int, *, signing_key: bytes | None = None) -> Any:
    """A MAVLink 2 parser (robust: bad packets become BAD_DATA instead of exceptions)."""
    p = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    p.robust_parsing = True
    if signing_key is not None:
        p.signing.secret_key = signing_key
        p.signing.sign_outgoing = False
        p.signing.allow_unsigned_callback = None  # unsigned packets are rejected
    return p


class Channel:
    """One peer: bytes out through ``send_bytes``, bytes in through ``feed`` (returns parsed messages)."""

    def __init__(self, name: str, sysid: int, *, signing_key: bytes | None = None) -> None:
        self.name = name
        self.parser = new_parser(sysid, signing_key=signing_key)
        self.backlog = bytearray()
        self.closed = False
        self.dropped_bytes = 0

    def feed(self, data: bytes) -> list[Any]:
        msgs = self.parser.parse_buffer(data) or []
        return [m for m in msgs if m.get_type() != "BAD_DATA"]

    def send_bytes(self, data: bytes, *, droppable: bool = False) -> None:
        raise NotImplementedError

    def flush(self) -> None:
        """Write as much of the backlog as the socket takes."""

    def wants_write(self) -> bool:
        return bool(self.backlog)

    def close(self) -> None:
        self.closed = True


class TcpChannel(Channel):
    def __init__(self, sock: socket.socket, peer: tuple[str, int], sysid: int, *, signing_key: bytes | None) -> None:
        super().__init__(f"tcp-client {peer[0]}:{peer[1]}", sysid, signing_key=signing_key)
        self.sock = sock

    def send_bytes(self, data: bytes, *, droppable: bool = False) -> None:
        if self.closed:
            return
        if droppable and len(self.backlog) > MAX_BACKLOG_BYTES:
            self.dropped_bytes += len(data)
            return
        self.backlog += data
        if len(self.backlog) >= FLUSH_BYTES:
            self.flush()  # otherwise the fleet flushes once per loop turn: one syscall for many packets

    def flush(self) -> None:
        while self.backlog and not self.closed:
            try:
                n = self.sock.send(self.backlog)
            except BlockingIOError:
                return
            except OSError:
                self.close()
                return
            del self.backlog[:n]

    def close(self) -> None:
        self.closed = True
        self.backlog.clear()
        with contextlib.suppress(OSError):
            self.sock.close()


class UdpChannel(Channel):
    """A UDP peer address; datagrams go out through the endpoint's socket."""

    def __init__(self, sock: socket.socket, addr: tuple[str, int], sysid: int, *, signing_key: bytes | None) -> None:
        super().__init__(f"udp {addr[0]}:{addr[1]}", sysid, signing_key=signing_key)
        self.sock = sock
        self.addr = addr

    def send_bytes(self, data: bytes, *, droppable: bool = False) -> None:
        if self.closed:
            return
        try:
            self.sock.sendto(data, self.addr)
        except BlockingIOError:
            self.dropped_bytes += len(data)  # a full UDP buffer drops, as a radio would
        except OSError as e:
            if e.errno not in (errno.ECONNREFUSED, errno.EHOSTUNREACH, errno.ENETUNREACH):
                raise

    def close(self) -> None:
        self.closed = True


class Endpoint:
    """A bound socket. ``fileno()`` for the selector; ``on_readable`` accepts / reads and reports messages."""

    def __init__(self, spec: EndpointSpec, sysid: int, *, signing_key: bytes | None = None) -> None:
        self.spec = spec
        self.sysid = sysid
        self.signing_key = signing_key
        self.channels: list[Channel] = []
        if spec.kind == "tcp":
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.sock.bind((spec.host, spec.port))
            self.sock.listen(8)
        else:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            if spec.kind == "udpin":
                self.sock.bind((spec.host, spec.port))
            else:
                self.sock.bind((spec.host if spec.host in ("127.0.0.1", "localhost") else "0.0.0.0", 0))
                self.channels.append(UdpChannel(self.sock, (spec.host, spec.port), sysid, signing_key=signing_key))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1] if spec.kind != "udpout" else spec.port

    @property
    def url(self) -> str:
        """Where a ground station connects (pymavlink / MAVProxy spelling)."""
        if self.spec.kind == "tcp":
            return f"tcp:{self.spec.host}:{self.port}"
        if self.spec.kind == "udpin":
            return f"udpout:{self.spec.host}:{self.port}"  # the GCS sends to our port
        return f"udpin:{self.spec.host}:{self.spec.port}"  # the GCS listens where we send

    def on_readable(self, sock: socket.socket, handle: Callable[[Channel, Any, bytes], None]
                    ) -> TcpChannel | None:
        """Accept a client (returns it for registration) or read datagrams and hand messages to ``handle``."""
        if self.spec.kind == "tcp" and sock is self.sock:
            try:
                conn, peer = self.sock.accept()
            except BlockingIOError:
                return None
            conn.setblocking(False)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            # A small kernel buffer keeps lock-step honest: our own backlog, not the kernel's, absorbs a slow
            # reader, so the fleet sees the backpressure instead of racing megabytes ahead.
            conn.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, KERNEL_SNDBUF_BYTES)
            new = TcpChannel(conn, peer, self.sysid, signing_key=self.signing_key)
            self.channels.append(new)
            return new
        if self.spec.kind == "tcp":
            client = next((c for c in self.channels if isinstance(c, TcpChannel) and c.sock is sock), None)
            if client is None:
                return None
            try:
                data = sock.recv(65536)
            except BlockingIOError:
                return None
            except OSError:
                data = b""
            if not data:
                client.close()
                self.channels.remove(client)
                return None
            for m in client.feed(data):
                handle(client, m, bytes(m.get_msgbuf()))
            return None
        for _ in range(64):
            try:
                data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, ConnectionRefusedError):
                return None
            except OSError:
                return None
            ch: Channel | None = next((c for c in self.channels if isinstance(c, UdpChannel) and c.addr == addr),
                                      None)
            if ch is None:
                if self.spec.kind == "udpout":
                    ch = self.channels[0]  # replies from the GCS to our ephemeral port
                else:
                    ch = UdpChannel(self.sock, addr, self.sysid, signing_key=self.signing_key)
                    self.channels.append(ch)
            for m in ch.feed(data):
                handle(ch, m, bytes(m.get_msgbuf()))
        return None

    def drop_clients(self) -> None:
        """Close every TCP client (the GCS sees the link drop); forget UDP-in peers."""
        for ch in list(self.channels):
            if isinstance(ch, TcpChannel) or self.spec.kind == "udpin":
                ch.close()
                self.channels.remove(ch)

    def close(self) -> None:
        for ch in self.channels:
            ch.close()
        self.channels.clear()
        with contextlib.suppress(OSError):
            self.sock.close()
