"""The vehicle side of the MAVLink mission protocol (https://mavlink.io/en/services/mission.html).

One :class:`MissionServer` per mock autopilot holds the three plans (mission, fence, rally) and runs the
upload / download / clear transactions with one ground station at a time. It is transport-free: each
handler gets a ``reply`` callable that sends a pymavlink message back to the requester, and ``poll(now_s)``
drives the timeouts (wall-clock seconds, because ground stations time out in wall time).

Upload: MISSION_COUNT -> MISSION_REQUEST_INT(0) -> MISSION_ITEM_INT(0) ... -> MISSION_ACK. An item that
does not arrive within ``item_timeout_s`` is re-requested up to ``max_retries`` times, then the transfer
is cancelled (MISSION_ACK OPERATION_CANCELLED). Out-of-sequence items are dropped and the expected one is
re-requested. A bad item ends the transfer with the MAV_MISSION_RESULT naming the problem, and the stored
plan is left unchanged (plans are replaced only by a complete, accepted upload). Legacy MISSION_ITEM /
MISSION_REQUEST are accepted; a legacy MISSION_REQUEST is answered with a legacy MISSION_ITEM (degrees as float32),
as ArduPilot (MissionItemProtocol::handle_mission_request, with a one-time "got MISSION_REQUEST; use
MISSION_REQUEST_INT!" warning) and PX4 (MavlinkMissionManager::handle_mission_request switches to float mode)
both do.

``ardupilot_storage``: the plan is kept as ArduPilot keeps it (AP_Mission packs some params into a few bytes), so
a download and the flight return what an ArduPilot vehicle would: a NAV_LOITER_TURNS's turns, radius and exit
(:func:`tic3_mav.mission.ardupilot_loiter_turns_stored`: a 1752.4 m radius comes back as 1750 m). PX4 keeps
these params as floats (the mock stores them as sent).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from tic3_mav.mission import (
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    MAV_CMD_NAV_LOITER_TURNS,
    MAV_CMD_NAV_RALLY_POINT,
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
    MAV_MISSION_TYPE_RALLY,
    MissionItem,
    ardupilot_loiter_turns_stored,
)

# MAV_MISSION_RESULT
MAV_MISSION_ACCEPTED = 0
MAV_MISSION_ERROR = 1
MAV_MISSION_UNSUPPORTED_FRAME = 2
MAV_MISSION_UNSUPPORTED = 3
MAV_MISSION_NO_SPACE = 4
MAV_MISSION_INVALID = 5
MAV_MISSION_INVALID_PARAM1 = 6
MAV_MISSION_INVALID_PARAM5_X = 11
MAV_MISSION_INVALID_PARAM6_Y = 12
MAV_MISSION_INVALID_SEQUENCE = 13
MAV_MISSION_DENIED = 14
MAV_MISSION_OPERATION_CANCELLED = 15

MAV_MISSION_TYPE_ALL = 255
MISSION_TYPES = (MAV_MISSION_TYPE_MISSION, MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_RALLY)

#: Frames a global-coordinate vehicle accepts (GLOBAL, MISSION, RELATIVE_ALT, the _INT variants, TERRAIN).
SUPPORTED_FRAMES = frozenset({0, 2, 3, 5, 6, 10, 11})
_GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})
#: Commands accepted in mission plans: the NAV_* and DO_* / CONDITION_* ranges of common.xml.
_MISSION_COMMAND_RANGES = ((16, 100), (112, 160), (176, 253), (2000, 2600), (3000, 3100), (5000, 5300),
                           (30001, 30004), (31000, 31015), (42000, 43000))
_FENCE_COMMANDS = frozenset({MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
                             5003, 5004, 5000})
_RALLY_COMMANDS = frozenset({MAV_CMD_NAV_RALLY_POINT})

Reply = Callable[[Any], None]

#: The most fence or rally items one upload may carry (far above what any autopilot stores; a guard).
MAX_FENCE_RALLY_ITEMS = 5000


@dataclass(frozen=True)
class MissionProtocolOptions:
    """Timeouts (seconds, wall clock) and fault hooks of the vehicle side.

    ``reject_item`` maps a sequence number to the MAV_MISSION_RESULT the vehicle answers when it receives
    that item (e.g. ``{3: MAV_MISSION_INVALID_PARAM1}``); ``reject_mission_types`` lists plan types the
    vehicle refuses outright (MAV_MISSION_UNSUPPORTED), as vehicles without fence support do. ``max_items``: the
    mission capacity (items, home included); a MISSION_COUNT above it is answered MISSION_ACK NO_SPACE (None: no
    limit; the mock autopilot sets its firmware's, :func:`tic3_mav.mission.mission_capacity`).
    """

    item_timeout_s: float = 0.25
    max_retries: int = 5
    max_items: int | None = None
    idle_timeout_s: float = 5.0
    reject_item: dict[int, int] = field(default_factory=dict)
    reject_mission_types: frozenset[int] = frozenset()
    ardupilot_params: bool = False
    """Check params as ArduPilot's AP_Mission::sanity_check_params does (NaN only where it allows it)."""
    ardupilot_storage: bool = False
    """Keep mission items as ArduPilot's AP_Mission stores them (see the module docstring), and answer a legacy
    MISSION_REQUEST as ArduPilot does (float32 arithmetic, the one-time warning)."""


@dataclass
class _Upload:
    peer: tuple[int, int]
    mission_type: int
    count: int
    reply: Reply
    items: list[MissionItem] = field(default_factory=list)
    last_request_s: float = 0.0
    retries: int = 0
    use_int: bool = True


@dataclass
class _Download:
    peer: tuple[int, int]
    mission_type: int
    reply: Reply
    last_activity_s: float = 0.0


def item_from_message(msg: Any, *, mission_type: int | None = None, ardupilot: bool = False) -> MissionItem:
    """A MISSION_ITEM_INT or legacy MISSION_ITEM (degrees) as a MissionItem (1e-7 degree integers). ``ardupilot``:
    a legacy item's degrees converted as AP_Mission::convert_MISSION_ITEM_to_MISSION_ITEM_INT does
    (``packet.x * 1.0e7f`` in float32, truncated to an integer), else rounded."""
    mtype = int(getattr(msg, "mission_type", 0) or 0) if mission_type is None else mission_type
    if msg.get_type() == "MISSION_ITEM" and ardupilot:
        x, y = (int(np.float32(v) * np.float32(1.0e7)) for v in (msg.x, msg.y))
    elif msg.get_type() == "MISSION_ITEM" and int(msg.frame) in _GLOBAL_FRAMES:
        x, y = round(float(msg.x) * 1e7), round(float(msg.y) * 1e7)
    elif msg.get_type() == "MISSION_ITEM":
        x, y = round(float(msg.x) * 1e4), round(float(msg.y) * 1e4)
    else:
        x, y = int(msg.x), int(msg.y)
    return MissionItem(int(msg.seq), int(msg.frame), int(msg.command), int(msg.current), int(msg.autocontinue),
                       float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4), x, y,
                       float(msg.z), mtype)


def ardupilot_stored(it: MissionItem) -> MissionItem:
    """A mission item as ArduPilot stores and returns it: NAV_LOITER_TURNS's param1/3/4 packed and unpacked
    (:func:`tic3_mav.mission.ardupilot_loiter_turns_stored`, param2 is not stored); other items unchanged."""
    if it.command != MAV_CMD_NAV_LOITER_TURNS:
        return it
    p1, p3, p4 = ardupilot_loiter_turns_stored(it.param1, it.param3, it.param4)
    return replace(it, param1=p1, param2=0.0, param3=p3, param4=p4)


def _ardupilot_degrees(e7: int) -> float:
    """AP_Mission::convert_MISSION_ITEM_INT_to_MISSION_ITEM: ``item_int.x * 1.0e-7f``, in float32."""
    return float(np.float32(e7) * np.float32(1.0e-7))


#: Params (0-based) that may be NaN, per command, in ArduPilot 4.5 AP_Mission::sanity_check_params: param4 of
#: NAV_WAYPOINT, NAV_LAND, NAV_TAKEOFF and NAV_VTOL_TAKEOFF, param3 and param4 of NAV_VTOL_LAND; none elsewhere.
_ARDUPILOT_NAN_OK = {16: (3,), 21: (3,), 22: (3,), 84: (3,), 85: (2, 3)}


def _ardupilot_param_error(it: MissionItem) -> int | None:
    """MAV_MISSION_INVALID_PARAMn for a NaN where ArduPilot refuses one, or an infinite param anywhere."""
    ok = _ARDUPILOT_NAN_OK.get(it.command, ())
    for k, v in enumerate(it.params):
        if math.isinf(v) or (math.isnan(v) and k not in ok):
            return MAV_MISSION_INVALID_PARAM1 + k  # INVALID_PARAM1..4 are 6..9
    return None


class MissionServer:
    """Stores the vehicle's plans and runs mission-protocol transactions (see the module docstring).

    ``home_item`` (callable returning the MissionItem the vehicle reports at seq 0) makes the server behave
    like ArduPilot: seq 0 of the mission plan always reads back as the vehicle's home. ``on_change`` is
    called with (mission_type, items) after every accepted upload or clear.
    """

    def __init__(self, mav: Any, *, options: MissionProtocolOptions | None = None,
                 home_item: Callable[[], MissionItem] | None = None,
                 on_change: Callable[[int, tuple[MissionItem, ...]], None] | None = None) -> None:
        self.mav = mav  # a pymavlink MAVLink object, used only to build messages
        self.options = options or MissionProtocolOptions()
        self.home_item = home_item
        self.on_change = on_change
        self.plans: dict[int, tuple[MissionItem, ...]] = {t: () for t in MISSION_TYPES}
        self.upload: _Upload | None = None
        self.download: _Download | None = None
        self._finished_upload: tuple[tuple[int, int], int, int, float] | None = None  # peer, type, count, t
        self._request_warning_sent = False  # ArduPilot: "got MISSION_REQUEST" once until the next upload
        self.stats = {"uploads": 0, "downloads": 0, "rerequests": 0, "errors": 0}

    # --------------------------------------------------------------------------------------- helpers
    def items(self, mission_type: int = MAV_MISSION_TYPE_MISSION) -> tuple[MissionItem, ...]:
        """The plan as a ground station would download it (ArduPilot: home at seq 0)."""
        items = self.plans[mission_type]
        if mission_type == MAV_MISSION_TYPE_MISSION and self.home_item is not None and items:
            h = self.home_item()
            items = (replace(h, current=items[0].current, autocontinue=items[0].autocontinue), *items[1:])
        return items

    def forget(self) -> None:
        """Lose every plan and transfer (a reboot without persistent storage)."""
        self.plans = {t: () for t in MISSION_TYPES}
        self.upload = None
        self.download = None
        self._finished_upload = None

    def _ack(self, reply: Reply, peer: tuple[int, int], result: int, mission_type: int) -> None:
        reply(self.mav.mission_ack_encode(peer[0], peer[1], result, mission_type))

    def _request(self, up: _Upload, seq: int, now_s: float) -> None:
        if up.use_int:
            up.reply(self.mav.mission_request_int_encode(up.peer[0], up.peer[1], seq, up.mission_type))
        else:
            up.reply(self.mav.mission_request_encode(up.peer[0], up.peer[1], seq, up.mission_type))
        up.last_request_s = now_s

    def _item_message(self, it: MissionItem, peer: tuple[int, int], legacy: bool) -> Any:
        if legacy:
            if self.options.ardupilot_storage:  # every command tic3 knows uses x, y as latitude, longitude
                x, y = _ardupilot_degrees(it.x), _ardupilot_degrees(it.y)
            elif it.frame in _GLOBAL_FRAMES:
                x, y = it.x * 1e-7, it.y * 1e-7  # PX4: (float) of its double degrees
            else:
                x, y = it.x * 1e-4, it.y * 1e-4
            return self.mav.mission_item_encode(peer[0], peer[1], it.seq, it.frame, it.command, it.current,
                                                it.autocontinue, it.param1, it.param2, it.param3, it.param4,
                                                x, y, it.z, it.mission_type)
        return self.mav.mission_item_int_encode(peer[0], peer[1], it.seq, it.frame, it.command, it.current,
                                                it.autocontinue, it.param1, it.param2, it.param3, it.param4,
                                                it.x, it.y, it.z, it.mission_type)

    # -------------------------------------------------------------------------------------- handlers
    def handle(self, msg: Any, reply: Reply, now_s: float) -> bool:
        """Process one mission-protocol message addressed to this vehicle; False if it is not one."""
        kind = msg.get_type()
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "MISSION_COUNT":
            self._on_count(msg, peer, reply, now_s)
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._on_item(msg, peer, reply, now_s)
        elif kind == "MISSION_REQUEST_LIST":
            self._on_request_list(msg, peer, reply, now_s)
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._on_request(msg, peer, reply, now_s, legacy=kind == "MISSION_REQUEST")
        elif kind == "MISSION_ACK":
            if self.download is not None and self.download.peer == peer:
                self.download = None
                self.stats["downloads"] += 1
        elif kind == "MISSION_CLEAR_ALL":
            self._on_clear(msg, peer, reply)
        else:
            return False
        return True

    def _on_count(self, msg: Any, peer: tuple[int, int], reply: Reply, now_s: float) -> None:
        mtype = int(getattr(msg, "mission_type", 0) or 0)
        count = int(msg.count)
        if mtype not in MISSION_TYPES:
            self._ack(reply, peer, MAV_MISSION_UNSUPPORTED, mtype)
            return
        if mtype in self.options.reject_mission_types:
            self._ack(reply, peer, MAV_MISSION_UNSUPPORTED, mtype)
            return
        up = self.upload
        if up is not None and up.peer != peer:
            self._ack(reply, peer, MAV_MISSION_DENIED, mtype)  # busy with another ground station
            return
        if up is not None and up.mission_type == mtype and up.count == count and not up.items:
            self._request(up, 0, now_s)  # the GCS repeated its COUNT: our first request was lost
            return
        if count == 0:
            self.upload = None
            self._store(mtype, ())
            self._ack(reply, peer, MAV_MISSION_ACCEPTED, mtype)
            return
        limit = self.options.max_items if mtype == MAV_MISSION_TYPE_MISSION else MAX_FENCE_RALLY_ITEMS
        if limit is not None and count > limit:
            # ArduPilot MissionItemProtocol::handle_mission_count: MISSION_ACK NO_SPACE before any request, and
            # "Only %u items are supported" as a STATUSTEXT warning.
            self.upload = None
            self.stats["errors"] += 1
            self._ack(reply, peer, MAV_MISSION_NO_SPACE, mtype)
            reply(self.mav.statustext_encode(4, f"Only {limit} items are supported".encode()))  # MAV_SEVERITY_WARNING
            return
        self.upload = _Upload(peer, mtype, count, reply)
        self._finished_upload = None
        self._request_warning_sent = False
        self._request(self.upload, 0, now_s)

    def _on_item(self, msg: Any, peer: tuple[int, int], reply: Reply, now_s: float) -> None:
        mtype = int(getattr(msg, "mission_type", 0) or 0)
        seq = int(msg.seq)
        up = self.upload
        if up is None or up.peer != peer or up.mission_type != mtype:
            done = self._finished_upload
            if done is not None and done[0] == peer and done[1] == mtype and seq == done[2] - 1:
                self._ack(reply, peer, MAV_MISSION_ACCEPTED, mtype)  # our final ACK was lost: repeat it
            return
        if msg.get_type() == "MISSION_ITEM":
            up.use_int = False
        expected = len(up.items)
        if seq != expected:
            if seq > expected:
                self.stats["rerequests"] += 1
                self._request(up, expected, now_s)
            return  # a duplicate of an item we already have: ignore
        it = item_from_message(msg, ardupilot=self.options.ardupilot_storage)
        err = self._check_item(it, mtype)
        if err is None and seq in self.options.reject_item:
            err = int(self.options.reject_item[seq])
        if err is not None:
            self.upload = None
            self.stats["errors"] += 1
            self._ack(reply, peer, err, mtype)
            return
        up.items.append(it)
        up.retries = 0
        if len(up.items) < up.count:
            self._request(up, len(up.items), now_s)
            return
        self.upload = None
        self._store(mtype, tuple(up.items))
        self._finished_upload = (peer, mtype, up.count, now_s)
        self.stats["uploads"] += 1
        self._ack(reply, peer, MAV_MISSION_ACCEPTED, mtype)

    def _check_item(self, it: MissionItem, mtype: int) -> int | None:
        """The MAV_MISSION_RESULT error for an item this vehicle cannot store, or None."""
        if it.frame not in SUPPORTED_FRAMES:
            return MAV_MISSION_UNSUPPORTED_FRAME
        if mtype == MAV_MISSION_TYPE_MISSION:
            if not any(lo <= it.command < hi for lo, hi in _MISSION_COMMAND_RANGES):
                return MAV_MISSION_UNSUPPORTED
        elif mtype == MAV_MISSION_TYPE_FENCE:
            if it.command not in _FENCE_COMMANDS:
                return MAV_MISSION_UNSUPPORTED
        elif it.command not in _RALLY_COMMANDS:
            return MAV_MISSION_UNSUPPORTED
        if mtype == MAV_MISSION_TYPE_MISSION and self.options.ardupilot_params:
            bad = _ardupilot_param_error(it)
            if bad is not None:
                return bad
        if it.frame in _GLOBAL_FRAMES and not (it.x == 0 and it.y == 0):
            if not -900_000_000 <= it.x <= 900_000_000:
                return MAV_MISSION_INVALID_PARAM5_X
            if not -1_800_000_000 <= it.y <= 1_800_000_000:
                return MAV_MISSION_INVALID_PARAM6_Y
        vertex = it.command in (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
        if vertex and not (math.isfinite(it.param1) and it.param1 >= 3):
            return MAV_MISSION_INVALID_PARAM1
        return None

    def _store(self, mtype: int, items: tuple[MissionItem, ...]) -> None:
        if mtype == MAV_MISSION_TYPE_MISSION and self.options.ardupilot_storage:
            items = tuple(ardupilot_stored(it) for it in items)
        self.plans[mtype] = tuple(replace(it, mission_type=mtype) for it in items)
        if self.on_change is not None:
            self.on_change(mtype, self.plans[mtype])

    def _on_request_list(self, msg: Any, peer: tuple[int, int], reply: Reply, now_s: float) -> None:
        mtype = int(getattr(msg, "mission_type", 0) or 0)
        if mtype not in MISSION_TYPES:
            self._ack(reply, peer, MAV_MISSION_UNSUPPORTED, mtype)
            return
        if self.upload is not None and self.upload.peer != peer:
            self._ack(reply, peer, MAV_MISSION_DENIED, mtype)
            return
        items = self.items(mtype)
        reply(self.mav.mission_count_encode(peer[0], peer[1], len(items), mtype))
        self.download = _Download(peer, mtype, reply, now_s) if items else None

    def _on_request(self, msg: Any, peer: tuple[int, int], reply: Reply, now_s: float, *, legacy: bool) -> None:
        mtype = int(getattr(msg, "mission_type", 0) or 0)
        items = self.items(mtype) if mtype in MISSION_TYPES else ()
        seq = int(msg.seq)
        if self.upload is not None and self.upload.peer == peer:
            return  # a request echo during our own upload makes no sense: ignore
        if not 0 <= seq < len(items):
            self._ack(reply, peer, MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        if self.download is None or self.download.peer != peer or self.download.mission_type != mtype:
            self.download = _Download(peer, mtype, reply, now_s)  # a GCS may request single items directly
        self.download.last_activity_s = now_s
        if legacy and self.options.ardupilot_storage and not self._request_warning_sent:
            self._request_warning_sent = True
            reply(self.mav.statustext_encode(4, b"got MISSION_REQUEST; use MISSION_REQUEST_INT!"))  # WARNING
        reply(self._item_message(items[seq], peer, legacy))

    def _on_clear(self, msg: Any, peer: tuple[int, int], reply: Reply) -> None:
        mtype = int(getattr(msg, "mission_type", 0) or 0)
        if self.upload is not None and self.upload.peer != peer:
            self._ack(reply, peer, MAV_MISSION_DENIED, mtype)
            return
        if mtype == MAV_MISSION_TYPE_ALL:
            for t in MISSION_TYPES:
                self._store(t, ())
        elif mtype in MISSION_TYPES:
            self._store(mtype, ())
        else:
            self._ack(reply, peer, MAV_MISSION_UNSUPPORTED, mtype)
            return
        self.upload = None
        self._ack(reply, peer, MAV_MISSION_ACCEPTED, mtype)

    # -------------------------------------------------------------------------------------- timeouts
    def poll(self, now_s: float) -> None:
        """Re-request a missing upload item after ``item_timeout_s``; cancel after ``max_retries``."""
        up = self.upload
        if up is not None and now_s - up.last_request_s >= self.options.item_timeout_s:
            if up.retries >= self.options.max_retries:
                self.upload = None
                self.stats["errors"] += 1
                self._ack(up.reply, up.peer, MAV_MISSION_OPERATION_CANCELLED, up.mission_type)
            else:
                up.retries += 1
                self.stats["rerequests"] += 1
                self._request(up, len(up.items), now_s)
        dl = self.download
        if dl is not None and now_s - dl.last_activity_s >= self.options.idle_timeout_s:
            self.download = None
