"""A minimal ground station on pymavlink's mavutil for the sim tests (plain MAVLink, no tic3 code)."""

from __future__ import annotations

import time

from pymavlink import mavutil

from tic3_mav.mission import MissionItem


class Gcs:
    """A minimal ground station on mavutil following the spec (resends on timeout, 1.5 s / 5 retries)."""

    def __init__(self, url: str, *, sysid: int = 255) -> None:
        self.c = mavutil.mavlink_connection(url, source_system=sysid, source_component=190, autoreconnect=False)
        self.hb = self.c.wait_heartbeat(timeout=5)
        assert self.hb is not None, "no heartbeat from the mock"
        self.target = self.hb.get_srcSystem()

    def close(self) -> None:
        self.c.close()

    def recv(self, types, timeout_s: float = 1.5):
        return self.c.recv_match(type=types, blocking=True, timeout=timeout_s)

    def upload(self, items: tuple[MissionItem, ...], mission_type: int = 0, *, legacy: bool = False,
               timeout_s: float = 1.5, retries: int = 8) -> int:
        """Returns the MISSION_ACK result (raises on a protocol timeout)."""
        self.c.mav.mission_count_send(self.target, 1, len(items), mission_type)
        last_sent = None
        tries = 0
        while True:
            m = self.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], timeout_s)
            if m is None:
                tries += 1
                assert tries <= retries, "mission upload timed out"
                if last_sent is None:
                    self.c.mav.mission_count_send(self.target, 1, len(items), mission_type)
                else:
                    self._send(items[last_sent], legacy)
                continue
            if getattr(m, "mission_type", 0) != mission_type:
                continue
            if m.get_type() == "MISSION_ACK":
                return int(m.type)
            tries = 0
            last_sent = m.seq
            self._send(items[m.seq], legacy)

    def _send(self, it: MissionItem, legacy: bool) -> None:
        if legacy:
            self.c.mav.mission_item_send(self.target, 1, it.seq, it.frame, it.command, it.current, it.autocontinue,
                                         it.param1, it.param2, it.param3, it.param4, it.lat_deg, it.lon_deg, it.z,
                                         it.mission_type)
        else:
            self.c.mav.mission_item_int_send(self.target, 1, it.seq, it.frame, it.command, it.current,
                                             it.autocontinue, it.param1, it.param2, it.param3, it.param4, it.x, it.y,
                                             it.z, it.mission_type)

    def download(self, mission_type: int = 0, *, legacy: bool = False, retries: int = 10,
                 timeout_s: float = 0.5) -> list[MissionItem]:
        n = None
        for _ in range(retries):
            self.c.mav.mission_request_list_send(self.target, 1, mission_type)
            m = self.recv(["MISSION_COUNT"], 2 * timeout_s)
            if m is not None and m.mission_type == mission_type:
                n = m.count
                break
        assert n is not None, "no MISSION_COUNT"
        out: list[MissionItem] = []
        while len(out) < n:
            for _ in range(retries):
                if legacy:
                    self.c.mav.mission_request_send(self.target, 1, len(out), mission_type)
                else:
                    self.c.mav.mission_request_int_send(self.target, 1, len(out), mission_type)
                m = self.recv(["MISSION_ITEM_INT", "MISSION_ITEM"], timeout_s)
                if m is not None and m.seq == len(out) and m.mission_type == mission_type:
                    # a MISSION_REQUEST is answered with a (float32 degrees) MISSION_ITEM, as ArduPilot and PX4 do
                    assert m.get_type() == ("MISSION_ITEM" if legacy else "MISSION_ITEM_INT")
                    x, y = (round(m.x * 1e7), round(m.y * 1e7)) if legacy else (m.x, m.y)
                    out.append(MissionItem(m.seq, m.frame, m.command, m.current, m.autocontinue, m.param1,
                                           m.param2, m.param3, m.param4, x, y, m.z, m.mission_type))
                    break
            else:
                raise AssertionError(f"item {len(out)} never arrived")
        self.c.mav.mission_ack_send(self.target, 1, 0, mission_type)
        return out

    def command(self, cmd: int, *params: float, timeout_s: float = 2.0):
        p = [*params, *([0.0] * (7 - len(params)))]
        self.c.mav.command_long_send(self.target, 1, cmd, 0, *p)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            m = self.recv(["COMMAND_ACK"], 0.2)
            if m is not None and m.command == cmd:
                return m
        return None
