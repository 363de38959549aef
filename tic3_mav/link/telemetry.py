"""Live telemetry on the ground side: one TCP link per vehicle, telemetry recorded as it arrives (a replay, the
in-flight controller).

A plain MAVLink 2 client (pymavlink's codec, GCS system id 255, component 190) that asks each vehicle for
the message rates it needs (MAV_CMD_SET_MESSAGE_INTERVAL), then records GLOBAL_POSITION_INT samples and
the mission progress (MISSION_CURRENT, MISSION_ITEM_REACHED). Times are the vehicle's ``time_boot_ms``
(simulated seconds since the fleet's clock started, i.e. mission time when missions start at t = 0).
"""

from __future__ import annotations

import contextlib
import math
import selectors
import socket
import time
from array import array
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

GCS_SYSID = 255
GCS_COMPID = 190
MSG_GLOBAL_POSITION_INT = 33

MessageHook = Callable[[str, Any], None]
"""Called with (vehicle name, pymavlink message) for every message received."""


@dataclass
class VehicleRecord:
    """What the ground station saw of one vehicle."""

    name: str
    sysid: int
    t_s: array = field(default_factory=lambda: array("d"))
    lat_deg: array = field(default_factory=lambda: array("d"))
    lon_deg: array = field(default_factory=lambda: array("d"))
    alt_amsl_m: array = field(default_factory=lambda: array("d"))
    heading_deg: array = field(default_factory=lambda: array("d"))
    current_seq: int = 0
    total: int = 0
    mission_state: int = 0
    reached: list[int] = field(default_factory=list)
    reached_t_s: dict[int, float] = field(default_factory=dict)
    completed_t_s: float | None = None
    last_t_s: float = 0.0
    heartbeats: int = 0
    ve_m_s: float = 0.0
    vn_m_s: float = 0.0
    base_mode: int = 0
    custom_mode: int = 0
    system_status: int = 0
    battery_remaining_pct: int = -1
    last_heartbeat_wall_s: float = 0.0
    last_rx_wall_s: float = 0.0

    @property
    def complete(self) -> bool:
        return self.completed_t_s is not None


class _Link:
    def __init__(self, name: str, sysid: int, host: str, port: int, *, timeout_s: float) -> None:
        self.name = name
        self.sysid = sysid
        self.sock = socket.create_connection((host, port), timeout=timeout_s)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        # Small receive buffer: the simulator's lock-step then waits for us instead of running ahead.
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 32 * 1024)
        self.sock.setblocking(False)
        self.mav = mavlink2.MAVLink(_Writer(self.sock), srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self.mav.robust_parsing = True

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.sock.close()


class _Writer:
    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock

    def write(self, data: bytes) -> None:
        self.sock.setblocking(True)
        try:
            self.sock.sendall(data)
        finally:
            self.sock.setblocking(False)


class TelemetryRecorder:
    """Records every vehicle's telemetry over its own TCP link. Use as a context manager (closes sockets).

    ``vehicles``: (name, sysid, "tcp:HOST:PORT"). ``on_message`` sees every received message and
    ``on_send`` every message we send (for logs).
    """

    def __init__(self, vehicles: list[tuple[str, int, str]], *, on_message: MessageHook | None = None,
                 on_send: MessageHook | None = None, connect_timeout_s: float = 5.0) -> None:
        self.records = {name: VehicleRecord(name, sysid) for name, sysid, _ in vehicles}
        #: Per vehicle, the ``time_boot_ms`` second at which mission time starts (0: boot = mission start, as
        #: on the test range); recorded times are ``time_boot - origin``.
        self.time_origin_s: dict[str, float] = {}
        self.raw_time_s: dict[str, float] = {}
        self.on_message = on_message
        self._sel = selectors.DefaultSelector()
        self._links: list[_Link] = []
        self._acks: dict[tuple[str, int], int] = {}
        try:
            for name, sysid, url in vehicles:
                _, host, port = url.split(":")
                link = _Link(name, sysid, host, int(port), timeout_s=connect_timeout_s)
                if on_send is not None:
                    link.mav.set_send_callback(lambda m, n=name: on_send(n, m))
                self._links.append(link)
                self._sel.register(link.sock, selectors.EVENT_READ, link)
        except BaseException:
            self.close()
            raise

    def __enter__(self) -> TelemetryRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        for link in self._links:
            link.close()
        self._links.clear()
        with contextlib.suppress(Exception):
            self._sel.close()

    # ------------------------------------------------------------------------------------------ set-up
    def set_rates(self, rates_hz: dict[int, float], *, timeout_s: float = 5.0) -> None:
        """SET_MESSAGE_INTERVAL on every vehicle (rate 0 = off), resent until acknowledged."""
        for msg_id, hz in rates_hz.items():
            interval_us = -1.0 if hz <= 0 else 1e6 / hz
            pending = {link.name for link in self._links}
            end = time.monotonic() + timeout_s
            while pending and time.monotonic() < end:
                for link in self._links:
                    if link.name in pending:
                        link.mav.command_long_send(link.sysid, 1, 511, 0, msg_id, interval_us, 0, 0, 0, 0, 0)
                t_wait = time.monotonic() + 0.3
                while pending and time.monotonic() < t_wait:
                    self.poll(0.05)
                    for name in list(pending):
                        if self._acks.pop((name, 511), None) is not None:
                            pending.discard(name)
            if pending:
                raise TimeoutError(f"no COMMAND_ACK for SET_MESSAGE_INTERVAL from {', '.join(sorted(pending))}")

    # ------------------------------------------------------------------------------------------ polling
    def poll(self, timeout_s: float) -> int:
        """Read whatever arrived (waiting up to ``timeout_s``); returns the number of messages handled."""
        n = 0
        for key, _ in self._sel.select(timeout_s):
            link: _Link = key.data
            try:
                data = link.sock.recv(1 << 18)
            except BlockingIOError:
                continue
            except OSError:
                data = b""
            if not data:
                self._sel.unregister(link.sock)
                continue
            for m in link.mav.parse_buffer(data) or []:
                if m.get_type() == "BAD_DATA" or m.get_srcSystem() != link.sysid:
                    continue
                self._handle(link, m)
                n += 1
        return n

    def _handle(self, link: _Link, m: Any) -> None:
        rec = self.records[link.name]
        rec.last_rx_wall_s = time.monotonic()
        kind = m.get_type()
        if kind == "GLOBAL_POSITION_INT":
            self.raw_time_s[link.name] = m.time_boot_ms / 1000.0
            t = m.time_boot_ms / 1000.0 - self.time_origin_s.get(link.name, 0.0)
            if rec.t_s and t <= rec.t_s[-1]:
                pass  # a duplicate stamp (e.g. a requested copy) adds nothing
            else:
                rec.t_s.append(t)
                rec.lat_deg.append(m.lat * 1e-7)
                rec.lon_deg.append(m.lon * 1e-7)
                rec.alt_amsl_m.append(m.alt / 1000.0)
                rec.heading_deg.append(m.hdg / 100.0 if m.hdg != 65535 else math.nan)
                rec.vn_m_s, rec.ve_m_s = m.vx / 100.0, m.vy / 100.0  # MAVLink: vx north, vy east (cm/s)
            rec.last_t_s = max(rec.last_t_s, t)
        elif kind == "MISSION_CURRENT":
            rec.current_seq, rec.total = int(m.seq), int(m.total)
            rec.mission_state = int(m.mission_state)
            if rec.mission_state == 5 and rec.completed_t_s is None:
                rec.completed_t_s = rec.last_t_s  # events are sent before the same step's telemetry
        elif kind == "MISSION_ITEM_REACHED":
            rec.reached.append(int(m.seq))
            rec.reached_t_s.setdefault(int(m.seq), rec.last_t_s)
        elif kind == "COMMAND_ACK":
            self._acks[(link.name, int(m.command))] = int(m.result)
        elif kind == "HEARTBEAT":
            rec.heartbeats += 1
            rec.base_mode, rec.custom_mode = int(m.base_mode), int(m.custom_mode)
            rec.system_status = int(m.system_status)
            rec.last_heartbeat_wall_s = time.monotonic()
        elif kind == "SYS_STATUS":
            rec.battery_remaining_pct = int(m.battery_remaining)
        if self.on_message is not None:
            self.on_message(link.name, m)

    def start_mission_clock(self, vehicle: str) -> None:
        """Mission time starts now for ``vehicle``: its track so far is dropped and later times count from its
        latest ``time_boot`` (for vehicles that booted long before their mission, as real ones do)."""
        self.time_origin_s[vehicle] = self.raw_time_s.get(vehicle, 0.0)
        old = self.records[vehicle]
        self.records[vehicle] = VehicleRecord(old.name, old.sysid, current_seq=old.current_seq, total=old.total,
                                              mission_state=old.mission_state, heartbeats=old.heartbeats,
                                              base_mode=old.base_mode, custom_mode=old.custom_mode,
                                              last_rx_wall_s=old.last_rx_wall_s)

    # ------------------------------------------------------------------------------------------ commands
    def command(self, vehicle: str, command: int, params: tuple[float, ...], *, timeout_s: float = 3.0,
                retries: int = 3) -> int | None:
        """COMMAND_LONG to one vehicle over its telemetry link, resent until its COMMAND_ACK arrives; returns
        the MAV_RESULT (None when no ACK came within ``retries`` x ``timeout_s`` / ``retries``)."""
        link = next(lk for lk in self._links if lk.name == vehicle)
        p = (list(params) + [0.0] * 7)[:7]
        self._acks.pop((vehicle, command), None)
        for attempt in range(retries):
            link.mav.command_long_send(link.sysid, 1, command, attempt, *p)
            t_end = time.monotonic() + timeout_s / retries
            while time.monotonic() < t_end:
                self.poll(0.02)
                result = self._acks.pop((vehicle, command), None)
                if result is not None:
                    return result
        return None

    @property
    def all_complete(self) -> bool:
        return all(r.complete for r in self.records.values())
