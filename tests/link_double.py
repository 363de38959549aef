"""A tiny autopilot test double for the link tests (pymavlink codec, one thread, loopback sockets).

Independent of tic3_mav.link on purpose: it answers the mission protocol as the spec describes so
the uploader can be proved against something it does not share code with, and it misbehaves on
request (silent, reject item k, drop after item k, other sysid, require signing, no fence, legacy
MISSION_REQUEST, ArduPilot home overwrite). The sim helper's mock autopilot (sim/) is the full one.
"""

from __future__ import annotations

import contextlib
import select
import socket
import threading
import time
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

CAPS_DEFAULT = (mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT)


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Behaviour:
    sysid: int = 1
    compid: int = 1
    autopilot: int = mavlink.MAV_AUTOPILOT_PX4
    mav_type: int = mavlink.MAV_TYPE_FIXED_WING
    silent: bool = False                     # send nothing at all
    heartbeat_compid: int | None = None      # send heartbeats from another component id
    reject_seq: int | None = None            # answer item k with an error ACK
    reject_result: int = mavlink.MAV_MISSION_INVALID_PARAM2
    drop_after_seq: int | None = None        # stop answering once item k arrived (link drop)
    drop_mission_type: int = 0
    capabilities: int = CAPS_DEFAULT
    fence_supported: bool = True
    legacy_requests: bool = False            # ask with MISSION_REQUEST instead of _INT
    require_signing: bytes | None = None     # reject unsigned or badly signed traffic; sign replies
    home_overwrite: tuple[int, int, float] | None = None  # ArduPilot: seq 0 replaced by (x, y, z)
    answer_commands: bool = True
    drop_final_ack: bool = False             # store the upload but never send its final MISSION_ACK
    arm_result: int = mavlink.MAV_RESULT_ACCEPTED  # e.g. DENIED: pre-arm checks failing
    mission_start_supported: bool = True     # False: MISSION_START answered UNSUPPORTED (DO_SET_MODE works)


@dataclass
class State:
    stored: dict[int, list] = field(default_factory=lambda: {0: [], 1: [], 2: []})
    received_count: int = 0
    unsigned_rejected: int = 0
    armed: bool = False
    started: bool = False
    clears: list[int] = field(default_factory=list)
    mode_params: tuple[float, float, float] | None = None


class DoubleAutopilot:
    """Serve MAVLink on UDP (``udp_port``; replies to the last sender and to ``gcs_port`` if given) or TCP."""

    def __init__(self, behaviour: Behaviour | None = None, *, tcp: bool = False,
                 gcs_port: int | None = None) -> None:
        self.b = behaviour or Behaviour()
        self.state = State()
        self.tcp = tcp
        self.port = free_port(socket.SOCK_STREAM if tcp else socket.SOCK_DGRAM)
        self.gcs_addr = ("127.0.0.1", gcs_port) if gcs_port else None
        self._remote: tuple[str, int] | None = self.gcs_addr
        self._conn: socket.socket | None = None
        if tcp:
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._sock.bind(("127.0.0.1", self.port))
            self._sock.listen(1)
        else:
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._sock.bind(("127.0.0.1", self.port))
        self.mav = mavlink.MAVLink(self, srcSystem=self.b.sysid, srcComponent=self.b.compid)
        self.mav.robust_parsing = True
        if self.b.require_signing is not None:
            self.mav.signing.secret_key = self.b.require_signing
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 1
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
            self.mav.signing.allow_unsigned_callback = None
        self._hb_mav = mavlink.MAVLink(self, srcSystem=self.b.sysid,
                                       srcComponent=self.b.heartbeat_compid or self.b.compid)
        if self.b.require_signing is not None:
            self._hb_mav.signing = self.mav.signing
        self._stop = threading.Event()
        self._upload: dict | None = None
        self._dropped = False
        self._thread = threading.Thread(target=self._run, name="double-autopilot", daemon=True)
        self._thread.start()

    @property
    def url_for_gcs(self) -> str:
        return f"tcpout://127.0.0.1:{self.port}" if self.tcp else f"udpout://127.0.0.1:{self.port}"

    def write(self, buf: bytes) -> None:
        if self.b.silent or self._dropped:
            return
        with contextlib.suppress(OSError):
            if self.tcp:
                if self._conn is not None:
                    self._conn.sendall(bytes(buf))
            elif self._remote is not None:
                self._sock.sendto(bytes(buf), self._remote)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        for s in (self._conn, self._sock):
            if s is not None:
                s.close()

    def __enter__(self) -> DoubleAutopilot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- loop ---------------------------------------------------------------------------------------
    def _run(self) -> None:
        last_hb = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now - last_hb >= 0.2:
                last_hb = now
                self._hb_mav.heartbeat_send(self.b.mav_type, self.b.autopilot,
                                            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0,
                                            mavlink.MAV_STATE_STANDBY)
            fds = [self._conn if self._conn is not None else self._sock]
            r, _, _ = select.select(fds, [], [], 0.05)
            if not r:
                continue
            if self.tcp and self._conn is None:
                self._conn, _ = self._sock.accept()
                continue
            try:
                if self.tcp:
                    data = self._conn.recv(65535)  # type: ignore[union-attr]
                    if not data:
                        self._conn.close()  # type: ignore[union-attr]
                        self._conn = None
                        continue
                else:
                    data, addr = self._sock.recvfrom(65535)
                    if self.gcs_addr is None:
                        self._remote = addr
            except OSError:
                continue
            for m in self.mav.parse_buffer(data) or []:
                if m.get_type() == "BAD_DATA":
                    if self.b.require_signing is not None:
                        self.state.unsigned_rejected += 1
                    continue
                self._handle(m)

    def _for_me(self, m) -> bool:
        return getattr(m, "target_system", self.b.sysid) in (0, self.b.sysid)

    def _handle(self, m) -> None:
        t = m.get_type()
        if not self._for_me(m) or self._dropped:
            return
        src = (m.get_srcSystem(), m.get_srcComponent())
        if t == "COMMAND_LONG":
            self._command(m, src)
        elif t == "MISSION_COUNT":
            mt = m.mission_type
            if mt == 1 and not self.b.fence_supported:
                self.mav.mission_ack_send(*src, mavlink.MAV_MISSION_UNSUPPORTED, mt)
                return
            self._upload = {"type": mt, "count": m.count, "items": [None] * m.count, "next": 0}
            if m.count == 0:
                self.state.stored[mt] = []
                self.mav.mission_ack_send(*src, mavlink.MAV_MISSION_ACCEPTED, mt)
                self._upload = None
                return
            self._request(src, 0, mt)
        elif t in ("MISSION_ITEM_INT", "MISSION_ITEM") and self._upload is not None:
            up = self._upload
            if m.mission_type != up["type"] or m.seq != up["next"]:
                self._request(src, up["next"], up["type"])
                return
            self.state.received_count += 1
            if self.b.reject_seq is not None and m.seq == self.b.reject_seq and up["type"] == 0:
                self.mav.mission_ack_send(*src, self.b.reject_result, up["type"])
                self._upload = None
                return
            if self.b.drop_after_seq is not None and m.seq >= self.b.drop_after_seq \
                    and up["type"] == self.b.drop_mission_type:
                self._dropped = True
                return
            x, y = (round(m.x * 1e7), round(m.y * 1e7)) if t == "MISSION_ITEM" else (m.x, m.y)
            up["items"][m.seq] = (m.seq, m.frame, m.command, m.current, m.autocontinue, m.param1, m.param2,
                                  m.param3, m.param4, x, y, m.z, m.mission_type)
            up["next"] += 1
            if up["next"] == up["count"]:
                items = up["items"]
                if up["type"] == 0 and self.b.home_overwrite is not None:
                    hx, hy, hz = self.b.home_overwrite
                    s0 = items[0]
                    items[0] = (0, 0, 16, s0[3], 1, 0.0, 0.0, 0.0, 0.0, hx, hy, hz, 0)
                self.state.stored[up["type"]] = items
                self._upload = None
                if not self.b.drop_final_ack:
                    self.mav.mission_ack_send(*src, mavlink.MAV_MISSION_ACCEPTED, m.mission_type)
            else:
                self._request(src, up["next"], up["type"])
        elif t == "MISSION_REQUEST_LIST":
            mt = m.mission_type
            if mt == 1 and not self.b.fence_supported:
                self.mav.mission_ack_send(*src, mavlink.MAV_MISSION_UNSUPPORTED, mt)
                return
            self.mav.mission_count_send(*src, len(self.state.stored[mt]), mt)
        elif t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            items = self.state.stored[m.mission_type]
            if m.seq < len(items):
                self.mav.mission_item_int_send(*src, *items[m.seq])
        elif t == "MISSION_CLEAR_ALL":
            self.state.clears.append(m.mission_type)
            if m.mission_type == 255:
                self.state.stored = {0: [], 1: [], 2: []}
            else:
                self.state.stored[m.mission_type] = []
            self.mav.mission_ack_send(*src, mavlink.MAV_MISSION_ACCEPTED, m.mission_type)

    def _request(self, src, seq: int, mt: int) -> None:
        if self.b.legacy_requests:
            self.mav.mission_request_send(*src, seq, mt)
        else:
            self.mav.mission_request_int_send(*src, seq, mt)

    def _command(self, m, src) -> None:
        if not self.b.answer_commands:
            return
        c = m.command
        if (c == mavlink.MAV_CMD_REQUEST_MESSAGE and int(m.param1) == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION) \
                or c == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self.mav.command_ack_send(c, mavlink.MAV_RESULT_ACCEPTED)
            self.mav.autopilot_version_send(self.b.capabilities, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                            0, 0, 0, [0] * 18)
        elif c == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if self.b.arm_result == mavlink.MAV_RESULT_ACCEPTED:
                self.state.armed = bool(m.param1)
            self.mav.command_ack_send(c, self.b.arm_result)
        elif c == mavlink.MAV_CMD_MISSION_START and not self.b.mission_start_supported:
            self.mav.command_ack_send(c, mavlink.MAV_RESULT_UNSUPPORTED)
        elif c in (mavlink.MAV_CMD_MISSION_START, mavlink.MAV_CMD_DO_SET_MODE):
            if c == mavlink.MAV_CMD_DO_SET_MODE:
                self.state.mode_params = (m.param1, m.param2, m.param3)
            ok = self.state.armed and bool(self.state.stored[0])
            self.state.started = self.state.started or ok
            self.mav.command_ack_send(c, mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_DENIED)
        else:
            self.mav.command_ack_send(c, mavlink.MAV_RESULT_UNSUPPORTED)


# ---- missions built in code (the exporter's output shape: MISSION_ITEM_INT fields) ----------------------

def make_mission(*, n: int = 40, firmware: str = "px4", sysid: int = 1, vehicle: str = "uav1",
                 fence: bool = True, rally: bool = True):
    """A coverage-like mission: takeoff-free waypoint chain at 47.3977 N 8.5456 E (seq 0 home for ArduPilot)."""
    from tic3_mav.mission import FencePolygon, Mission, MissionItem, RallyPoint
    items = []
    if firmware == "ardupilot":
        items.append(MissionItem(0, 0, 16, 0, 1, 0.0, 0.0, 0.0, 0.0, 473977000, 85456000, 488.0))
    while len(items) < n:
        i = len(items)
        items.append(MissionItem(i, 3, 16, 1 if i == (1 if firmware == "ardupilot" else 0) else 0, 1, 0.0,
                                 25.0, 0.0, float("nan"), 473977000 + 731 * i, 85456000 - 517 * i,
                                 120.0 + 0.125 * i))
    poly = (FencePolygon(True, ((47.39, 8.54), (47.40, 8.54), (47.40, 8.56), (47.39, 8.56))),
            FencePolygon(False, ((47.394, 8.548), (47.396, 8.548), (47.395, 8.550))))
    return Mission(vehicle, sysid, "fixed_wing", firmware, 47.3977, 8.5456, 488.0, 18.0, tuple(items),
                   fence=poly if fence else (), rally=(RallyPoint(47.3951, 8.5502, 60.0),) if rally else ())


def write_paper_folder(out, *, planner: str = "synthetic"):
    """A plan folder for the paper scenario written by the missions helper's exporter. ``synthetic``
    (entry -> exit transits, instant) or ``lawnmower`` (the real baseline planner, ~10 s here)."""
    from tests.conftest import MISSIONS
    from tic3_mav.export.folder import write_plan_folder
    from tic3_mav.scenario import load_scenario
    s = load_scenario(MISSIONS / "tic3_paper.toml")
    if planner == "lawnmower":
        from tic3_mav.plan.lawnmower.search import plan_lawnmower
        from tic3_mav.plan.termination import Budget
        # a real plan; its quality is not under test
        plan = plan_lawnmower(s.problem, Budget.from_limits(time_limit_s=10))
    else:
        from tests.mission_fixtures import synthetic_plan
        plan = synthetic_plan(s.problem)
    write_plan_folder(out, s, plan, None)
    return out
