"""A MAVLink 2 byte link on one endpoint, on pymavlink's generated codec; no threads, no global state.

We open the socket (or serial port) ourselves and use pymavlink's ``ardupilotmega`` MAVLink 2 codec
directly instead of ``mavutil``: mavutil picks the wire protocol from an environment variable at import
time and keeps module-global state, which two links (or the simulator's mock vehicles in the same
process) must not share.

The link sends a GCS HEARTBEAT every second while it is polled (vehicles drop ground stations that go
quiet, and a ``udpout`` vehicle only learns our address from our traffic).
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import socket
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from tic3_mav.errors import LinkError
from tic3_mav.link.types import LinkLostError, TapFn
from tic3_mav.link.url import Endpoint

MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4
MAVLINK_IFLAG_SIGNED = 0x01
#: Signing timestamps count 10 µs units since 2015-01-01 00:00 UTC (MAVLink signing spec).
_SIGNING_EPOCH_S = 1420070400
HEARTBEAT_PERIOD_S = 1.0
#: udpin: a peer silent this long is no longer sent to (unless it is the only one)
PEER_TIMEOUT_S = 10.0


def signing_timestamp_now() -> int:
    return int((max(time.time(), _SIGNING_EPOCH_S) - _SIGNING_EPOCH_S) * 100_000)


class MavlinkLink:
    """One open MAVLink 2 connection. ``poll()`` returns the messages that arrived; ``send()`` sends one.

    ``signing_key`` (32 bytes) signs every outgoing message; incoming messages with a valid signature
    are accepted, unsigned ones too (a ground station need not insist), ones signed with another key are
    dropped and counted in ``bad_signatures``. ``tap(direction, msg, t)`` sees every message both ways.
    """

    def __init__(self, endpoint: Endpoint, *, source_sysid: int = 255, source_compid: int = 190,
                 signing_key: bytes | None = None, tap: TapFn | None = None,
                 connect_timeout_s: float = 5.0, heartbeat: bool = True) -> None:
        self.endpoint = endpoint
        self._tap = tap
        self._heartbeat = heartbeat
        #: udpin: every peer heard from (address -> last time), all sent to, as MAVSDK and mavutil do, so
        #: several vehicles sending to one ground-station port each get the packets meant for them
        self._peers: dict[tuple[str, int], float] = {}
        self._sock: socket.socket | None = None
        self._listen: socket.socket | None = None
        self._fd: int | None = None
        self._closed = False
        self.broken = False  # the other side closed or reset the connection (TCP)
        self._last_hb_s = -1e9
        self.rx_count = 0
        self.bad_count = 0
        self.signed_rx_count = 0
        #: MAVLink sequence numbers per sender (sysid, compid): packets missing between two received ones were
        #: lost on the way in (what mavutil's packet_loss counts); ``inbound_loss_fraction`` reports them
        self._rx_seq: dict[tuple[int, int], int] = {}
        self.rx_seq_count = 0
        self.rx_seq_gaps = 0
        self.mav = mavlink.MAVLink(self, srcSystem=source_sysid, srcComponent=source_compid)
        self.mav.robust_parsing = True
        if signing_key is not None:
            if len(signing_key) != 32:
                raise LinkError("a MAVLink signing key is 32 bytes")
            self.mav.signing.secret_key = bytes(signing_key)
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 0
            self.mav.signing.timestamp = signing_timestamp_now()
            self.mav.signing.allow_unsigned_callback = lambda _mav, _msgid: True
        if tap is not None:
            self.mav.set_send_callback(self._tap_tx)
        self._open(connect_timeout_s)

    # ---- opening --------------------------------------------------------------------------------------
    def _open(self, connect_timeout_s: float) -> None:
        ep = self.endpoint
        try:
            if ep.scheme == "udpin":
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                s.bind((ep.host, ep.port))
                self._sock = s
            elif ep.scheme == "udpout":
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                s.connect((ep.host, ep.port))
                self._sock = s
            elif ep.scheme == "tcpout":
                s = socket.create_connection((ep.host, ep.port), timeout=connect_timeout_s)
                s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._sock = s
            elif ep.scheme == "tcpin":
                ls = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                ls.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                ls.bind((ep.host, ep.port))
                ls.listen(1)
                self._listen = ls
            elif ep.scheme == "serial":
                self._fd = _open_serial(ep.device, ep.baud)
            else:  # pragma: no cover - parse_url only yields the schemes above
                raise LinkError(f"{ep}: unsupported scheme")
        except ConnectionRefusedError:
            self.close()
            raise LinkError(f"{ep}: connection refused (is the vehicle or simulator listening on "
                            f"{ep.host}:{ep.port}?)") from None
        except TimeoutError:
            self.close()
            raise LinkError(f"{ep}: TCP connect timed out after {connect_timeout_s:g} s") from None
        except OSError as e:
            self.close()
            what = "bind" if ep.scheme in ("udpin", "tcpin") else "open"
            hint = (" - another program (QGroundControl, MAVProxy, a second tic3) already listens on this port"
                    if e.errno == errno.EADDRINUSE else "")
            raise LinkError(f"{ep}: cannot {what} ({e.strerror or e}){hint}") from None
        if self._sock is not None:
            self._sock.setblocking(False)

    # ---- bytes ----------------------------------------------------------------------------------------
    def fileno(self) -> int | None:
        if self._fd is not None:
            return self._fd
        if self._sock is not None:
            return self._sock.fileno()
        if self._listen is not None:
            return self._listen.fileno()
        return None

    def write(self, buf: bytes | bytearray) -> None:
        """Called by pymavlink's ``MAVLink.send`` with one packed (and signed) message."""
        if self._closed:
            return
        try:
            if self._fd is not None:
                os.write(self._fd, bytes(buf))
            elif self._sock is None:
                return  # tcpin before a client connected: nowhere to send yet
            elif self.endpoint.scheme == "udpin":
                now = time.monotonic()
                for addr, seen in list(self._peers.items()):
                    if now - seen > PEER_TIMEOUT_S and len(self._peers) > 1:
                        del self._peers[addr]
                        continue
                    self._sock.sendto(bytes(buf), addr)
            elif self.endpoint.scheme == "udpout":
                with contextlib.suppress(ConnectionRefusedError):
                    self._sock.send(bytes(buf))
            else:
                self._sock.sendall(bytes(buf))
        except (BrokenPipeError, ConnectionResetError) as e:
            self.broken = True
            raise LinkLostError(f"{self.endpoint}: the connection was closed by the other side ({e}).") from None
        except BlockingIOError:
            pass  # a full socket buffer drops a packet, as a radio would; the protocol retries

    def _read(self) -> bytes:
        if self._fd is not None:
            try:
                return os.read(self._fd, 4096)
            except BlockingIOError:
                return b""
        if self._listen is not None and self._sock is None:
            conn, _ = self._listen.accept()
            conn.setblocking(False)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._sock = conn
            return b""
        assert self._sock is not None
        try:
            if self.endpoint.scheme == "udpin":
                data, addr = self._sock.recvfrom(65535)
                self._peers[addr] = time.monotonic()
                return data
            data = self._sock.recv(65535)
        except (BlockingIOError, InterruptedError):
            return b""
        except ConnectionRefusedError:
            return b""  # udpout: nobody listening (yet); ICMP error surfaced on recv
        except ConnectionResetError:
            self.broken = True
            raise LinkLostError(f"{self.endpoint}: the connection was reset by the other side.") from None
        if not data and self.endpoint.scheme in ("tcpout", "tcpin"):
            self.broken = True
            raise LinkLostError(f"{self.endpoint}: the vehicle closed the TCP connection.")
        return data

    # ---- messages -------------------------------------------------------------------------------------
    def send(self, msg: Any) -> None:
        self.mav.send(msg)

    def _tap_tx(self, msg: Any) -> None:
        if self._tap is not None:
            self._tap("tx", msg, time.time())

    def maybe_heartbeat(self) -> None:
        now = time.monotonic()
        if self._heartbeat and now - self._last_hb_s >= HEARTBEAT_PERIOD_S:
            self._last_hb_s = now
            self.mav.heartbeat_send(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE)

    @property
    def bad_signatures(self) -> int:
        return int(self.mav.signing.badsig_count)

    def poll(self, timeout_s: float) -> list[Any]:
        """Wait up to ``timeout_s`` for bytes; return the decoded messages (possibly none)."""
        if self._closed:
            raise LinkLostError(f"{self.endpoint}: link closed")
        self.maybe_heartbeat()
        fd = self.fileno()
        wait = max(0.0, timeout_s)
        if self._heartbeat:
            wait = min(wait, max(0.0, HEARTBEAT_PERIOD_S - (time.monotonic() - self._last_hb_s)))
        if fd is None:
            time.sleep(wait)
            return []
        try:
            ready, _, _ = select.select([fd], [], [], wait)
        except InterruptedError:
            return []
        if not ready:
            return []
        data = self._read()
        if not data:
            return []
        msgs = self.mav.parse_buffer(data) or []
        out = []
        now = time.time()
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.bad_count += 1
                continue
            self._count_seq(m)
            buf = getattr(m, "_msgbuf", None)
            if buf and buf[0] == 0xFD and len(buf) > 2 and buf[2] & MAVLINK_IFLAG_SIGNED:
                self.signed_rx_count += 1
                if self.mav.signing.secret_key is not None and not m.get_signed():
                    continue  # signed, but not with our key (pymavlink's unsigned-callback let it through)
            self.rx_count += 1
            if self._tap is not None:
                self._tap("rx", m, now)
            out.append(m)
        return out

    def _count_seq(self, m: Any) -> None:
        key = (m.get_srcSystem(), m.get_srcComponent())
        seq = m.get_seq()
        last = self._rx_seq.get(key)
        self._rx_seq[key] = seq
        self.rx_seq_count += 1
        if last is not None:
            gap = (seq - last - 1) % 256
            if gap < 128:  # a larger jump is a duplicate, a reordering or a restarted sender: not counted
                self.rx_seq_gaps += gap

    def inbound_loss_fraction(self, *, min_packets: int = 10) -> float | None:
        """Fraction of the packets sent to us that never arrived, from the gaps in the senders' sequence
        numbers (None until ``min_packets`` arrived: a vehicle sends ~5 a second, and a session that only arms
        and starts must have its estimate within a command's first sends). A sender that numbers the packets of
        several links with one counter makes this an over-estimate, never an under-estimate (an over-estimate
        only makes the client more patient)."""
        if self.rx_seq_count < min_packets:
            return None
        return self.rx_seq_gaps / (self.rx_seq_count + self.rx_seq_gaps)

    def recv_until(self, accept: Callable[[Any], bool], timeout_s: float,
                   on_other: Callable[[Any], None] | None = None) -> Any | None:
        """The first message ``accept`` takes within ``timeout_s`` (others go to ``on_other``), or None."""
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            for m in self.poll(left):
                if accept(m):
                    return m
                if on_other is not None:
                    on_other(m)

    def close(self) -> None:
        self._closed = True
        for s in (self._sock, self._listen):
            if s is not None:
                with contextlib.suppress(OSError):
                    s.close()
        self._sock = self._listen = None
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.close(self._fd)
            self._fd = None

    def __enter__(self) -> MavlinkLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


_BAUDS = {9600: "B9600", 19200: "B19200", 38400: "B38400", 57600: "B57600", 115200: "B115200",
          230400: "B230400", 460800: "B460800", 500000: "B500000", 921600: "B921600",
          1000000: "B1000000", 1500000: "B1500000", 2000000: "B2000000"}


def _open_serial(device: str, baud: int) -> int:
    """Open a serial port raw, 8N1, no flow control, non-blocking (POSIX termios; no pyserial needed)."""
    try:
        import termios
        import tty
    except ImportError:  # pragma: no cover - Windows
        raise LinkError("serial:// needs a POSIX system (termios); use a UDP/TCP bridge instead") from None
    name = _BAUDS.get(baud)
    if name is None or not hasattr(termios, name):
        raise LinkError(f"serial://{device}:{baud}: baud rate {baud} not supported "
                        f"(use one of {', '.join(str(b) for b in _BAUDS)})")
    fd = os.open(device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    try:
        tty.setraw(fd)
        attrs = termios.tcgetattr(fd)
        speed = getattr(termios, name)
        attrs[4] = attrs[5] = speed
        attrs[2] &= ~(termios.CSTOPB | termios.PARENB | getattr(termios, "CRTSCTS", 0))
        attrs[2] |= termios.CLOCAL | termios.CREAD | termios.CS8
        termios.tcsetattr(fd, termios.TCSANOW, attrs)
    except OSError as e:
        if e.errno not in (errno.ENOTTY, errno.EINVAL):
            os.close(fd)
            raise
    return fd
