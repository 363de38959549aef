"""A mock MAVLink 2 autopilot: one simulated vehicle behind real loopback sockets.

It answers like ArduPilot (autopilot 3) or PX4 (autopilot 12), component id 1, its own system id:
HEARTBEAT (type per vehicle kind, base_mode with CUSTOM_MODE_ENABLED, custom_mode = the firmware's real
mode number), AUTOPILOT_VERSION and HOME_POSITION on request, COMMAND_ACK for every command (a dispatch
table keyed by MAV_CMD, :attr:`MockAutopilot.COMMAND_HANDLERS`; UNSUPPORTED
for unknown ones), the full mission protocol for mission / fence / rally (:mod:`sim.mission_protocol`),
arming, MISSION_START, DO_SET_MODE / SET_MODE (AUTO starts the mission), RTL / LAND / LOITER, and
telemetry (GLOBAL_POSITION_INT, ATTITUDE, VFR_HUD, SYS_STATUS, GPS_RAW_INT, MISSION_CURRENT) at rates in
simulated time, changeable with MAV_CMD_SET_MESSAGE_INTERVAL.

Faults on purpose (:class:`LinkFaults`, :class:`AutopilotOptions`): seeded drop / delay of a fraction of
packets in each direction, "go silent", reject mission item k, require MAVLink 2 signing, commands left
unanswered, link drop (TCP clients closed), reboot (mission forgotten).

The autopilot never owns a thread: :class:`sim.fleet.Fleet` drives it (sockets, clock, model steps).
Times: ``sim_t_s`` simulated seconds since the fleet's clock started; ``wall_s`` time.monotonic().
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any, ClassVar

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim.geofence import FENCE_ACTIONS, FenceBreach, FenceMonitor
from sim.mission_protocol import MissionProtocolOptions, MissionServer
from sim.transport import Channel, Endpoint, EndpointSpec
from sim.vehicle import MAX_SPEED_FACTOR, NAV_COMMANDS, FlightPhase, MissionEvents, Photo, VehicleModel, VehicleSpec
from sim.world import Wind
from tic3_mav.mission import (
    MAV_AUTOPILOT_FOR_FIRMWARE,
    MAV_FRAME_GLOBAL,
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
    MAV_TYPE_FOR_KIND,
    MissionItem,
    deg_to_e7,
    mission_capacity,
)

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_AUTO_ENABLED = 4
MAV_MODE_FLAG_GUIDED_ENABLED = 8
MAV_MODE_FLAG_STABILIZE_ENABLED = 16
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_STATE_STANDBY = 3
MAV_STATE_ACTIVE = 4

MAV_COMP_ID_AUTOPILOT1 = 1

# Mission states of MISSION_CURRENT.
MISSION_STATE_NO_MISSION = 1
MISSION_STATE_NOT_STARTED = 2
MISSION_STATE_ACTIVE = 3
MISSION_STATE_PAUSED = 4
MISSION_STATE_COMPLETE = 5

CAPABILITIES = (
    mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)

#: Flight modes: our mode name -> custom_mode, per firmware and vehicle kind (ArduPlane / ArduCopter /
#: ArduRover numbers; PX4 packs main mode << 16 | sub mode << 24).
_PX4 = {"MANUAL": 1 << 16, "POSCTL": 3 << 16, "LOITER": (4 << 16) | (3 << 24), "AUTO": (4 << 16) | (4 << 24),
        "RTL": (4 << 16) | (5 << 24), "LAND": (4 << 16) | (6 << 24), "TAKEOFF": (4 << 16) | (2 << 24),
        "GUIDED": 6 << 16}
MODES: dict[tuple[str, str], dict[str, int]] = {
    ("ardupilot", "fixed_wing"): {"MANUAL": 0, "CIRCLE": 1, "STABILIZE": 2, "FBWA": 5, "AUTO": 10, "RTL": 11,
                                  "LOITER": 12, "TAKEOFF": 13, "GUIDED": 15},
    ("ardupilot", "multirotor"): {"STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6,
                                  "CIRCLE": 7, "LAND": 9, "POSHOLD": 16, "BRAKE": 17},
    ("ardupilot", "surface"): {"MANUAL": 0, "ACRO": 1, "STEERING": 3, "HOLD": 4, "LOITER": 5, "AUTO": 10,
                               "RTL": 11, "GUIDED": 15},
    ("px4", "fixed_wing"): _PX4, ("px4", "multirotor"): _PX4, ("px4", "surface"): _PX4,
}
_INITIAL_MODE = {"fixed_wing": "MANUAL", "multirotor": "STABILIZE", "surface": "HOLD"}
_HOLD_MODES = {"LOITER", "HOLD", "BRAKE", "POSHOLD", "CIRCLE", "GUIDED", "ALT_HOLD", "POSCTL", "TAKEOFF"}

#: Telemetry streamed by default, message id -> rate in Hz of simulated time (ArduPilot SRx-like).
DEFAULT_RATES_HZ: dict[int, float] = {
    0: 1.0,     # HEARTBEAT
    1: 1.0,     # SYS_STATUS
    24: 1.0,    # GPS_RAW_INT
    30: 4.0,    # ATTITUDE
    33: 4.0,    # GLOBAL_POSITION_INT
    42: 1.0,    # MISSION_CURRENT
    74: 2.0,    # VFR_HUD
}

#: COMPONENT_ARM_DISARM param2 that forces arming / disarming past the checks (both firmwares).
FORCE_ARM_MAGIC = 21196


@dataclass(frozen=True)
class CommandRequest:
    """One COMMAND_LONG / COMMAND_INT as a handler sees it: ``params`` are param1..param7 with NaN read as 0
    (for COMMAND_INT, params[4:6] are x, y as 1e-7 degree integers and params[6] is z); ``reply`` sends a
    message back on the link it came from; ``source`` is the sender's (sysid, compid)."""

    command: int
    params: tuple[float, ...]
    is_int: bool
    reply: Callable[[Any], None]
    source: tuple[int, int]


CommandOutcome = tuple[int, Callable[[], None] | None]
"""A handler's answer: the MAV_RESULT for the COMMAND_ACK, and an action run after the ACK went out (or None)."""

CommandHandler = Callable[["MockAutopilot", CommandRequest], CommandOutcome]

Tap = Callable[[str, bytes, float, float, int], None]
"""Raw-traffic hook: (direction "rx" | "tx", one MAVLink packet, wall_s, sim_t_s, sysid)."""


@dataclass(frozen=True)
class LinkFaults:
    """Seeded packet faults, each direction separately: a fraction dropped, a fraction delayed by a time."""

    drop_in_fraction: float = 0.0
    drop_out_fraction: float = 0.0
    delay_in_s: float = 0.0
    delay_out_s: float = 0.0
    delay_fraction: float = 1.0
    seed: int = 0

    @property
    def any(self) -> bool:
        return bool(self.drop_in_fraction or self.drop_out_fraction or self.delay_in_s or self.delay_out_s)


#: How often the fence is checked (simulated s): ArduPilot's fence check runs at 10 Hz.
FENCE_CHECK_PERIOD_S = 0.1


@dataclass(frozen=True)
class AutopilotOptions:
    """How one mock autopilot behaves on the link (defaults: a healthy ArduPilot-like vehicle).

    ``endpoints``: ``tcp:HOST:PORT`` / ``udpout:HOST:PORT`` / ``udpin:HOST:PORT`` strings (port 0 = free).
    ``signing_key``: require MAVLink 2 signing with this 32-byte key (unsigned packets are ignored, ours are
    signed). ``silent``: send nothing and ignore everything (a dead radio). ``no_ack_commands``: command
    ids received but never acknowledged. ``drop_link_after_items``: close every TCP client once this many
    mission items (any type) have been received, once (a link lost mid-upload). ``require_arming``: AUTO /
    MISSION_START fly only once armed (otherwise starting a mission arms the vehicle, as a GCS "start
    mission" button does). ``fence_action``: what a breach of the uploaded geofence does: ``"report"``
    (default: recorded in :attr:`MockAutopilot.fence_breaches` and announced by STATUSTEXT, the flight goes on,
    so a replay measures the plan) or ``"rtl"`` (switch to RTL, as ArduPilot FENCE_ACTION=1); with ``"rtl"``
    the fence is also a pre-arm check: arming or MISSION_START outside it is DENIED with a STATUSTEXT.
    ``lost_at_s``: at this simulated time the vehicle is lost (a crash or a dead radio for good): it stops
    answering and stops moving (:meth:`MockAutopilot.lose`).
    """

    endpoints: tuple[str, ...] = ("tcp:127.0.0.1:0",)
    faults: LinkFaults = field(default_factory=LinkFaults)
    mission: MissionProtocolOptions = field(default_factory=MissionProtocolOptions)
    signing_key: bytes | None = None
    silent: bool = False
    no_ack_commands: frozenset[int] = frozenset()
    drop_link_after_items: int | None = None
    require_arming: bool = False
    reboot_s: float = 1.0
    rates_hz: dict[int, float] = field(default_factory=lambda: dict(DEFAULT_RATES_HZ))
    heartbeat_wall_s: float = 1.0
    fence_action: str = "report"
    lost_at_s: float | None = None

    def __post_init__(self) -> None:
        if self.fence_action not in FENCE_ACTIONS:
            raise ValueError(f"fence_action {self.fence_action!r}: one of {', '.join(FENCE_ACTIONS)}")


class MockAutopilot:
    """One vehicle: kinematic model + MAVLink endpoints + mission server. Driven by :class:`sim.fleet.Fleet`."""

    def __init__(self, spec: VehicleSpec, options: AutopilotOptions | None = None, *, tap: Tap | None = None,
                 wind: Wind | None = None) -> None:
        self.spec = spec
        self.options = options or AutopilotOptions()
        self.tap = tap
        self.model = VehicleModel(spec, wind=wind)
        self.lost = False
        self.mav = mavlink2.MAVLink(_Sink(), srcSystem=spec.sysid, srcComponent=MAV_COMP_ID_AUTOPILOT1)
        if self.options.signing_key is not None:
            self.mav.signing.secret_key = self.options.signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 0
            # 10 µs units since 2015-01-01, as MAVLink 2 signing requires (receivers reject old streams)
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 100_000)
        self.endpoints = [Endpoint(EndpointSpec.parse(e), spec.sysid, signing_key=self.options.signing_key)
                          for e in self.options.endpoints]
        proto = self.options.mission
        if proto.max_items is None:  # the firmware's own capacity, as the real one refuses a larger MISSION_COUNT
            proto = replace(proto, max_items=mission_capacity(spec.firmware, spec.kind))
        if spec.firmware == "ardupilot":
            proto = replace(proto, ardupilot_params=True, ardupilot_storage=True)
        self.missions = MissionServer(self.mav, options=proto, home_item=self._home_item
                                      if spec.firmware == "ardupilot" else None, on_change=self._on_plan_change)
        self.rng = random.Random(self.options.faults.seed * 1_000_003 + spec.sysid)
        self.silent = self.options.silent
        self.armed = False
        self.fence = FenceMonitor()
        self._next_fence_check_s = 0.0
        self._fence_breaches: list[FenceBreach] = []  # of fences replaced since (a re-upload keeps the record)
        self.mode = _INITIAL_MODE[spec.kind] if spec.firmware == "ardupilot" else "MANUAL"
        if self.mode not in self.modes:
            self.mode = next(iter(self.modes))
        self.boot_sim_t_s = 0.0
        self.sim_t_s = 0.0
        self.mission_started = False
        self.completed_at_s: float | None = None
        self.completion_state: tuple[float, float, float, float, float] | None = None  # t, x, y, heading, dist
        self._rates = {k: v for k, v in self.options.rates_hz.items() if v > 0}
        self._next_due: dict[int, float] = dict.fromkeys(self._rates, 0.0)
        self._last_heartbeat_wall = -1e9
        self._rebooting_until_wall: float | None = None
        self._delayed: list[tuple[float, str, Channel, Any, bytes]] = []
        self._items_received = 0
        self.params: dict[str, float] = _default_params(spec)
        self.photos: list[Photo] = []
        self.counters = {"rx": 0, "tx": 0, "rx_dropped": 0, "tx_dropped": 0, "rx_delayed": 0, "tx_delayed": 0}

    # ------------------------------------------------------------------------------------- properties
    @property
    def modes(self) -> dict[str, int]:
        return MODES[(self.spec.firmware, self.spec.kind)]

    @property
    def urls(self) -> list[str]:
        """Where ground stations connect, pymavlink/MAVProxy spelling (``tcp:127.0.0.1:5760``)."""
        return [e.url for e in self.endpoints]

    @property
    def mission_items(self) -> tuple[MissionItem, ...]:
        return self.missions.items(MAV_MISSION_TYPE_MISSION)

    @property
    def mission_state(self) -> int:
        items = self.model.items
        if len(items) <= self.model.first_seq:
            return MISSION_STATE_NO_MISSION
        if self.model.mission_complete:
            return MISSION_STATE_COMPLETE
        if not self.mission_started:
            return MISSION_STATE_NOT_STARTED
        if self.mode == "AUTO" and self.model.phase == FlightPhase.MISSION:
            return MISSION_STATE_ACTIVE
        return MISSION_STATE_PAUSED

    @property
    def active(self) -> bool:
        """True while the vehicle moves (the fleet runs lock-step as fast as possible only then)."""
        if self._rebooting_until_wall is not None or self.lost:
            return False
        if self.model.phase == FlightPhase.IDLE:
            return self.spec.kind == "fixed_wing" and self.spec.circle_before_start
        return self.model.phase != FlightPhase.LANDED

    def _home_item(self) -> MissionItem:
        s = self.spec
        return MissionItem(0, MAV_FRAME_GLOBAL, 16, 0, 1, 0.0, 0.0, 0.0, 0.0, deg_to_e7(s.home_lat_deg),
                           deg_to_e7(s.home_lon_deg), float(s.home_alt_amsl_m), MAV_MISSION_TYPE_MISSION)

    @property
    def fence_breaches(self) -> tuple[FenceBreach, ...]:
        """Every geofence breach since boot (simulated time), of the fence held then."""
        return (*self._fence_breaches, *self.fence.breaches)

    def _fence_prearm_failure(self) -> str | None:
        """With an enforcing fence (fence_action != report): why arming here is refused, else None."""
        if self.options.fence_action == "report" or not self.fence.enabled:
            return None
        st = self.model.state
        bad = self.fence.violated(st.x_m, st.y_m)
        if not bad:
            return None
        i = bad[0]
        return f"PreArm: vehicle {'outside inclusion' if self.fence.inclusion[i] else 'inside exclusion'} fence {i}"

    def _refuse_arming(self, reply: Callable[[Any], None], text: str) -> tuple[int, None]:
        reply(self.mav.statustext_encode(3, text.encode()[:50]))  # MAV_SEVERITY_ERROR
        return mavlink2.MAV_RESULT_DENIED, None

    def _on_plan_change(self, mission_type: int, items: tuple[MissionItem, ...]) -> None:
        if mission_type == MAV_MISSION_TYPE_FENCE:
            self._fence_breaches.extend(self.fence.breaches)
            self.fence = FenceMonitor.from_items(items, self.model.frame)
        if mission_type == MAV_MISSION_TYPE_MISSION:
            new = self.missions.items(MAV_MISSION_TYPE_MISSION)
            if self.model.phase == FlightPhase.MISSION and self.mode == "AUTO" and len(new) > self.model.first_seq:
                self._replace_in_flight(new)
            else:
                self.model.set_mission(new)
            self.mission_started = self.mission_started and bool(items)
            self.completed_at_s = None
            self._send_mission_current()

    def _replace_in_flight(self, new: tuple[MissionItem, ...]) -> None:
        """A mission upload completed while the mission runs in AUTO: no stop, no mode change.

        ArduPilot (AP_Mission: the upload rewrites storage, the running command stays loaded in RAM) keeps the
        current index; ArduPlane keeps flying the loaded navigation target until it is reached and then goes
        on with the next index of the new mission, while ArduCopter and ArduRover (AP_Mission_ChangeDetector)
        restart the current index with its new content when the upcoming navigation items changed. PX4 jumps
        to the uploaded item marked ``current`` (mavlink_mission.cpp's transfer current seq), or else keeps
        the index (navigator mission_base). A GCS moves an ArduPilot vehicle onto the new route with
        MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT afterwards.
        """
        old_seq = self.model.current_seq
        old = self.model.items
        marked = [it.seq for it in new if it.current] if self.spec.firmware == "px4" else []
        if marked:
            self.model.replace_mission(new, current_seq=marked[0], keep_target=False)
            return
        if self.spec.firmware == "ardupilot" and self.spec.kind == "fixed_wing":
            self.model.replace_mission(new, current_seq=old_seq, keep_target=True)
            return
        upcoming_changed = _upcoming_nav(old, old_seq) != _upcoming_nav(new, old_seq)
        self.model.replace_mission(new, current_seq=old_seq, keep_target=not upcoming_changed)

    # ------------------------------------------------------------------------------------------ output
    def _encode(self, msg: Any) -> bytes:
        sink = self.mav.file
        sink.data = b""
        self.mav.send(msg)
        return sink.data

    def broadcast(self, msg: Any, *, telemetry: bool = False) -> None:
        """Send to every connected peer."""
        if self.silent or self._rebooting_until_wall is not None:
            return
        data = self._encode(msg)
        for ep in self.endpoints:
            for ch in ep.channels:
                self._send_on(ch, data, telemetry=telemetry)

    def reply_to(self, ch: Channel) -> Callable[[Any], None]:
        def reply(msg: Any) -> None:
            if not self.silent and self._rebooting_until_wall is None:
                self._send_on(ch, self._encode(msg), telemetry=False)
        return reply

    def _send_on(self, ch: Channel, data: bytes, *, telemetry: bool, delayed: bool = False) -> None:
        f = self.options.faults
        if not delayed and f.any:
            if f.drop_out_fraction and self.rng.random() < f.drop_out_fraction:
                self.counters["tx_dropped"] += 1
                return
            if f.delay_out_s and self.rng.random() < f.delay_fraction:
                self.counters["tx_delayed"] += 1
                self._delayed.append((_now() + f.delay_out_s, "tx", ch, None, data))
                return
        self.counters["tx"] += 1
        if self.tap is not None:
            self.tap("tx", data, _now(), self.sim_t_s, self.spec.sysid)
        ch.send_bytes(data, droppable=telemetry)

    # ------------------------------------------------------------------------------------------- input
    def on_message(self, ch: Channel, msg: Any, raw: bytes) -> None:
        """A packet arrived from a peer (called by the endpoint)."""
        if self.silent or self._rebooting_until_wall is not None:
            return
        f = self.options.faults
        if f.any:
            if f.drop_in_fraction and self.rng.random() < f.drop_in_fraction:
                self.counters["rx_dropped"] += 1
                return
            if f.delay_in_s and self.rng.random() < f.delay_fraction:
                self.counters["rx_delayed"] += 1
                self._delayed.append((_now() + f.delay_in_s, "rx", ch, msg, raw))
                return
        self._dispatch(ch, msg, raw)

    def _dispatch(self, ch: Channel, msg: Any, raw: bytes) -> None:
        self.counters["rx"] += 1
        if self.tap is not None:
            self.tap("rx", raw, _now(), self.sim_t_s, self.spec.sysid)
        target_sys = getattr(msg, "target_system", None)
        if target_sys not in (None, 0, self.spec.sysid):
            return  # for another vehicle on a shared link
        target_comp = getattr(msg, "target_component", None)
        if target_comp not in (None, 0, MAV_COMP_ID_AUTOPILOT1):
            return
        kind = msg.get_type()
        reply = self.reply_to(ch)
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM") and self.options.drop_link_after_items is not None:
            self._items_received += 1
            if self._items_received == self.options.drop_link_after_items:
                self.drop_link()
                return
        if self.missions.handle(msg, reply, _now()):
            return
        if kind == "COMMAND_LONG":
            self._on_command(msg, reply, [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                                          msg.param7], is_int=False)
        elif kind == "COMMAND_INT":
            self._on_command(msg, reply, [msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z],
                             is_int=True)
        elif kind == "SET_MODE":
            ok = self._set_mode_from_custom(int(msg.base_mode), int(msg.custom_mode), None)
            reply(self.mav.command_ack_encode(mavlink2.MAVLINK_MSG_ID_SET_MODE,
                                              mavlink2.MAV_RESULT_ACCEPTED if ok else mavlink2.MAV_RESULT_DENIED, 0, 0,
                                              msg.get_srcSystem(), msg.get_srcComponent()))
        elif kind == "MISSION_SET_CURRENT":
            if self.model.set_current(int(msg.seq)):
                self._send_mission_current()
        elif kind == "PING" and int(msg.target_system) == 0:
            reply(self.mav.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))
        elif kind == "TIMESYNC" and int(msg.tc1) == 0:
            reply(self.mav.timesync_encode(int(self._time_boot_s() * 1e9), int(msg.ts1)))
        elif kind == "PARAM_REQUEST_LIST":
            for i, name in enumerate(self.params):
                reply(self._param_value(name, i))
        elif kind == "PARAM_REQUEST_READ":
            names = list(self.params)
            pid = _param_id(msg.param_id)
            idx = int(msg.param_index)
            found = pid if pid in self.params else (names[idx] if 0 <= idx < len(names) and not pid else None)
            if found is not None:
                reply(self._param_value(found, names.index(found)))
        elif kind == "PARAM_SET":
            pname = _param_id(msg.param_id)
            if pname in self.params:  # unknown names are ignored, as ArduPilot does
                self._set_param(pname, float(msg.param_value))
                self.broadcast(self._param_value(pname, list(self.params).index(pname)))

    # ------------------------------------------------------------------------------------------ commands
    def _on_command(self, msg: Any, reply: Callable[[Any], None], p: list[float], *, is_int: bool) -> None:
        cmd = int(msg.command)
        if cmd in self.options.no_ack_commands:
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        # Unused params arrive as NaN (MAVSDK sends them so): read them as 0 here.
        params = tuple(float(x) if isinstance(x, int | float) and math.isfinite(x) else 0.0 for x in p)
        result, after = self._command(CommandRequest(cmd, params, is_int, reply, src))
        reply(self.mav.command_ack_encode(cmd, result, 0, 0, src[0], src[1]))
        if after is not None:
            after()

    def _command(self, req: CommandRequest) -> CommandOutcome:
        """Execute a command through :attr:`COMMAND_HANDLERS`: (MAV_RESULT, something to do after the ACK went
        out). A command without a handler is UNSUPPORTED, as both firmwares answer."""
        handler = self.COMMAND_HANDLERS.get(req.command)
        if handler is None:
            return mavlink2.MAV_RESULT_UNSUPPORTED, None
        return handler(self, req)

    def _cmd_arm_disarm(self, req: CommandRequest) -> CommandOutcome:
        p = req.params
        if p[0] >= 0.5:
            why = None if self.armed or int(p[1]) == FORCE_ARM_MAGIC else self._fence_prearm_failure()
            if why is not None:
                return self._refuse_arming(req.reply, why)
            self.armed = True
            if self.mode == "AUTO" and self.mission_state in (MISSION_STATE_NOT_STARTED, MISSION_STATE_PAUSED):
                self._begin_mission()
        else:
            if self.model.airborne and int(p[1]) != FORCE_ARM_MAGIC and self.spec.kind != "surface":
                return mavlink2.MAV_RESULT_DENIED, None  # no disarming in flight without force
            self.armed = False
            self.model.disarm()
        return mavlink2.MAV_RESULT_ACCEPTED, None

    def _cmd_mission_start(self, req: CommandRequest) -> CommandOutcome:
        if len(self.model.items) <= self.model.first_seq:
            return mavlink2.MAV_RESULT_FAILED, None
        if self.options.require_arming and not self.armed:
            return mavlink2.MAV_RESULT_DENIED, None
        why = None if self.armed else self._fence_prearm_failure()
        if why is not None:  # starting a mission arms the vehicle: the same pre-arm check
            return self._refuse_arming(req.reply, why)
        first = int(req.params[0])
        self.mode = "AUTO"
        self._begin_mission(first_seq=first if first > 0 else None)
        return mavlink2.MAV_RESULT_ACCEPTED, None

    def _cmd_set_mode(self, req: CommandRequest) -> CommandOutcome:
        p = req.params
        ok = self._set_mode_from_custom(int(p[0]), int(p[1]), int(p[2]))
        return (mavlink2.MAV_RESULT_ACCEPTED if ok else mavlink2.MAV_RESULT_DENIED), None

    def _cmd_rtl(self, req: CommandRequest) -> CommandOutcome:
        return (mavlink2.MAV_RESULT_ACCEPTED if self._set_mode("RTL") else mavlink2.MAV_RESULT_FAILED), None

    def _cmd_land(self, req: CommandRequest) -> CommandOutcome:
        ok = self._set_mode("LAND" if "LAND" in self.modes else "RTL")
        return (mavlink2.MAV_RESULT_ACCEPTED if ok else mavlink2.MAV_RESULT_FAILED), None

    def _cmd_loiter_unlim(self, req: CommandRequest) -> CommandOutcome:
        ok = self._set_mode("LOITER" if "LOITER" in self.modes else "HOLD")
        return (mavlink2.MAV_RESULT_ACCEPTED if ok else mavlink2.MAV_RESULT_FAILED), None

    def _cmd_takeoff(self, req: CommandRequest) -> CommandOutcome:
        """Guided takeoff (outside a mission): multirotors only, armed, to param7 metres (10 m if unset)."""
        if self.spec.kind != "multirotor":
            return mavlink2.MAV_RESULT_UNSUPPORTED, None
        if not self.armed:
            return mavlink2.MAV_RESULT_DENIED, None
        self.mode = "GUIDED" if "GUIDED" in self.modes else "TAKEOFF"
        alt = req.params[6]
        self.model.hold(alt_m=float(alt) if alt and math.isfinite(alt) else 10.0)
        return mavlink2.MAV_RESULT_ACCEPTED, None

    def _cmd_set_cam_trigg_dist(self, req: CommandRequest) -> CommandOutcome:
        """DO_SET_CAM_TRIGG_DIST outside a mission: param1 metres between photos (0 stops), param3 = 1 one photo
        at once (ArduPilot AP_Camera::handle_command: set_trigger_distance(param1); take_picture() if param3 == 1)."""
        self.model.set_camera_trigger(req.params[0], shoot_now=req.params[2] == 1.0)
        return mavlink2.MAV_RESULT_ACCEPTED, None

    def _cmd_change_speed(self, req: CommandRequest) -> CommandOutcome:
        """DO_CHANGE_SPEED from a ground station: p1 speed type, p2 m/s (-1 no change, -2 back to cruise).

        As ArduPlane's handle_command_DO_CHANGE_SPEED: only in AUTO or GUIDED (FAILED otherwise: RTL, LOITER,
        manual modes ignore a GCS speed); an airspeed (type 0) outside [AIRSPEED_MIN, AIRSPEED_MAX] is FAILED.
        ArduCopter / ArduRover / PX4 accept any positive speed in AUTO or GUIDED (capped at the vehicle's
        maximum)."""
        if self.mode not in ("AUTO", "GUIDED"):
            return mavlink2.MAV_RESULT_FAILED, None
        speed = float(req.params[1])
        if speed == -2.0:
            self.model.speed_setpoint_m_s = self.spec.cruise_speed_m_s
            return mavlink2.MAV_RESULT_ACCEPTED, None
        if speed <= 0:
            return mavlink2.MAV_RESULT_ACCEPTED, None  # -1 / 0: no change
        if self.spec.firmware == "ardupilot" and self.spec.kind == "fixed_wing" and int(req.params[0]) == 0:
            lo, hi = self.params.get("AIRSPEED_MIN", 0.0), self.params.get("AIRSPEED_MAX", math.inf)
            if not lo <= speed <= hi:
                return mavlink2.MAV_RESULT_FAILED, None
        self.model.speed_setpoint_m_s = min(speed, MAX_SPEED_FACTOR * self.spec.cruise_speed_m_s)
        return mavlink2.MAV_RESULT_ACCEPTED, None

    def _cmd_pause_continue(self, req: CommandRequest) -> CommandOutcome:
        if int(req.params[0]) == 0:
            self.model.hold()
        elif self.mode == "AUTO":
            self._begin_mission()
        return mavlink2.MAV_RESULT_ACCEPTED, None

    def _cmd_set_mission_current(self, req: CommandRequest) -> CommandOutcome:
        ok = self.model.set_current(int(req.params[0]))
        if ok:
            self._send_mission_current()
        return (mavlink2.MAV_RESULT_ACCEPTED if ok else mavlink2.MAV_RESULT_DENIED), None

    def _cmd_request_message(self, req: CommandRequest) -> CommandOutcome:
        msg = self._message_by_id(int(req.params[0]))
        if msg is None:
            return mavlink2.MAV_RESULT_DENIED, None
        return mavlink2.MAV_RESULT_ACCEPTED, (lambda: req.reply(msg))

    def _cmd_request_capabilities(self, req: CommandRequest) -> CommandOutcome:
        return mavlink2.MAV_RESULT_ACCEPTED, (lambda: req.reply(self._autopilot_version()))

    def _cmd_get_home_position(self, req: CommandRequest) -> CommandOutcome:
        """GET_HOME_POSITION (deprecated, still sent by older ground stations)."""
        return mavlink2.MAV_RESULT_ACCEPTED, (lambda: req.reply(self._home_position()))

    def _cmd_set_message_interval(self, req: CommandRequest) -> CommandOutcome:
        """p1 message id, p2 interval in microseconds (-1 off, 0 the default rate)."""
        mid, interval = int(req.params[0]), float(req.params[1])
        if mid not in DEFAULT_RATES_HZ and mid not in self._streamable:
            return mavlink2.MAV_RESULT_DENIED, None
        if interval < 0:
            self._rates.pop(mid, None)
        elif interval == 0:
            rate = self.options.rates_hz.get(mid, DEFAULT_RATES_HZ.get(mid, 1.0))
            self._rates[mid] = rate
        else:
            self._rates[mid] = 1e6 / interval
        self._next_due[mid] = self.sim_t_s
        return mavlink2.MAV_RESULT_ACCEPTED, None

    def _cmd_get_message_interval(self, req: CommandRequest) -> CommandOutcome:
        mid = int(req.params[0])
        if not 0 <= mid <= 0xFFFF:
            return mavlink2.MAV_RESULT_DENIED, None
        rate_hz = self._rates.get(mid)
        interval = -1 if rate_hz is None else int(1e6 / rate_hz)
        return mavlink2.MAV_RESULT_ACCEPTED, (lambda: req.reply(self.mav.message_interval_encode(mid, interval)))

    def _cmd_reboot(self, req: CommandRequest) -> CommandOutcome:
        if int(req.params[0]) == 1:
            if self.model.airborne and self.spec.kind == "fixed_wing" and self.armed:
                return mavlink2.MAV_RESULT_DENIED, None
            return mavlink2.MAV_RESULT_ACCEPTED, self.reboot
        return mavlink2.MAV_RESULT_UNSUPPORTED, None

    #: The commands this autopilot executes (COMMAND_LONG / COMMAND_INT), keyed by MAV_CMD: to support a
    #: command, write a ``_cmd_*`` method taking a :class:`CommandRequest` and returning (MAV_RESULT, an
    #: action run after the COMMAND_ACK went out, or None), and add it here.
    COMMAND_HANDLERS: ClassVar[Mapping[int, CommandHandler]] = MappingProxyType({
        mavlink2.MAV_CMD_COMPONENT_ARM_DISARM: _cmd_arm_disarm,
        mavlink2.MAV_CMD_MISSION_START: _cmd_mission_start,
        mavlink2.MAV_CMD_DO_SET_MODE: _cmd_set_mode,
        mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH: _cmd_rtl,
        mavlink2.MAV_CMD_NAV_LAND: _cmd_land,
        mavlink2.MAV_CMD_NAV_LOITER_UNLIM: _cmd_loiter_unlim,
        mavlink2.MAV_CMD_NAV_TAKEOFF: _cmd_takeoff,
        mavlink2.MAV_CMD_DO_CHANGE_SPEED: _cmd_change_speed,
        mavlink2.MAV_CMD_DO_SET_CAM_TRIGG_DIST: _cmd_set_cam_trigg_dist,
        mavlink2.MAV_CMD_DO_PAUSE_CONTINUE: _cmd_pause_continue,
        mavlink2.MAV_CMD_DO_SET_MISSION_CURRENT: _cmd_set_mission_current,
        mavlink2.MAV_CMD_REQUEST_MESSAGE: _cmd_request_message,
        mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _cmd_request_capabilities,
        mavlink2.MAV_CMD_GET_HOME_POSITION: _cmd_get_home_position,
        mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL: _cmd_set_message_interval,
        mavlink2.MAV_CMD_GET_MESSAGE_INTERVAL: _cmd_get_message_interval,
        mavlink2.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: _cmd_reboot,
    })

    _streamable = frozenset({0, 1, 24, 30, 33, 42, 74, 242, 148})

    def _param_value(self, name: str, index: int) -> Any:
        int_param = name in _INT_PARAMS
        ptype = mavlink2.MAV_PARAM_TYPE_INT32 if int_param else mavlink2.MAV_PARAM_TYPE_REAL32
        value = self.params[name]
        if int_param:  # ArduPilot sends integers bytewise-cast into the float field; we send the value
            value = float(int(value))
        return self.mav.param_value_encode(name.encode("ascii"), value, ptype, len(self.params), index)

    def _set_param(self, name: str, value: float) -> None:
        """Store a parameter; the ones the model knows change its behaviour at once."""
        if not math.isfinite(value):
            return
        self.params[name] = value
        if name in ("WP_RADIUS", "NAV_ACC_RAD") and value > 0:
            self.model.spec = replace(self.model.spec, default_acceptance_radius_m=value)
        elif name in _SPEED_PARAMS and value > 0:
            v = value / (100.0 if name == "WPNAV_SPEED" else 1.0)
            self.model.speed_setpoint_m_s = min(v, MAX_SPEED_FACTOR * self.spec.cruise_speed_m_s)

    def _set_mode_from_custom(self, base_mode: int, custom: int, sub: int | None) -> bool:
        if not base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return False
        if self.spec.firmware == "px4" and sub is not None:
            custom = (custom << 16) | (sub << 24)
        name = next((n for n, v in self.modes.items() if v == custom), None)
        if name is None and self.spec.firmware == "px4":
            name = next((n for n, v in self.modes.items() if v & 0xFF0000 == custom & 0xFF0000 and
                         (custom >> 24) == 0), None)
        if name is None:
            return False
        return self._set_mode(name)

    def _set_mode(self, name: str) -> bool:
        if name == "AUTO":
            if len(self.model.items) <= self.model.first_seq:
                return False
            self.mode = "AUTO"
            if not self.options.require_arming or self.armed:
                self._begin_mission()
            return True
        self.mode = name
        if name == "RTL":
            self.model.rtl()
        elif name == "LAND":
            self.model.land()
        elif name in _HOLD_MODES or self.armed or self.model.airborne:
            self.model.hold()
        return True

    def _begin_mission(self, *, first_seq: int | None = None) -> None:
        if self.model.start_mission(first_seq=first_seq):
            self.armed = True
            self.mission_started = True
            self._send_mission_current()

    def reboot(self) -> None:
        """Restart: the mission, fence and rally are forgotten; silent for ``reboot_s`` (wall clock)."""
        self.missions.forget()
        self._fence_breaches.extend(self.fence.breaches)
        self.fence = FenceMonitor()
        self.model.set_mission(())
        self.model.reset()
        self.armed = False
        self.mission_started = False
        self.completed_at_s = None
        self.mode = _INITIAL_MODE[self.spec.kind] if self.spec.firmware == "ardupilot" else "MANUAL"
        if self.mode not in self.modes:
            self.mode = next(iter(self.modes))
        self.boot_sim_t_s = self.sim_t_s
        self._delayed.clear()
        self._rebooting_until_wall = _now() + self.options.reboot_s

    def lose(self) -> None:
        """The vehicle is lost for good: silent from now on, and it no longer moves (the fleet's clock no longer
        waits for it)."""
        self.lost = True
        self.silent = True
        self.model.phase = FlightPhase.LANDED
        self.model.state.speed_m_s = 0.0
        self.model.state.turn_rate_rad_s = 0.0

    def set_silent(self, silent: bool = True) -> None:
        """Go silent (send nothing, ignore everything) or come back, at runtime."""
        self.silent = silent

    def on_client(self) -> None:
        """A ground station connected: greet it with a heartbeat at the next wall-clock poll."""
        self._last_heartbeat_wall = -1e9

    def drop_link(self) -> None:
        """Close every TCP client connection now (the ground station sees its link drop)."""
        for ep in self.endpoints:
            ep.drop_clients()

    # -------------------------------------------------------------------------------------- messages
    def _time_boot_s(self) -> float:
        return max(0.0, self.sim_t_s - self.boot_sim_t_s)

    def _time_boot_ms(self) -> int:
        return round(self._time_boot_s() * 1000.0) & 0xFFFFFFFF

    def _autopilot_version(self) -> Any:
        # flight_sw_version: major << 24 | minor << 16 | patch << 8 | type (255 = official release)
        sw = (4 << 24) | (5 << 16) | 255 if self.spec.firmware == "ardupilot" else (1 << 24) | (15 << 16) | 255
        return self.mav.autopilot_version_encode(CAPABILITIES, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0x1209,
                                                 0x5741, 0x7469_6333_0000 + self.spec.sysid)

    def _home_position(self) -> Any:
        s = self.spec
        return self.mav.home_position_encode(deg_to_e7(s.home_lat_deg), deg_to_e7(s.home_lon_deg),
                                             round(s.home_alt_amsl_m * 1000), 0.0, 0.0, 0.0,
                                             [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(self._time_boot_s() * 1e6))

    def _heartbeat(self) -> Any:
        base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.mode == "AUTO":
            base |= MAV_MODE_FLAG_AUTO_ENABLED | MAV_MODE_FLAG_GUIDED_ENABLED
        elif self.mode in ("GUIDED", "RTL", "LAND", "LOITER", "HOLD"):
            base |= MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            base |= MAV_MODE_FLAG_SAFETY_ARMED
        return self.mav.heartbeat_encode(MAV_TYPE_FOR_KIND[self.spec.kind],
                                         MAV_AUTOPILOT_FOR_FIRMWARE[self.spec.firmware],
                                         base, self.modes.get(self.mode, 0),
                                         MAV_STATE_ACTIVE if self.armed else MAV_STATE_STANDBY, 3)

    def _mission_current(self) -> Any:
        n = len(self.model.items)
        total = max(n - 1, 0) if self.spec.firmware == "ardupilot" else n
        if n <= self.model.first_seq:
            total = 0xFFFF  # "no mission on the vehicle"
        seq = min(self.model.current_seq, max(n - 1, 0))
        mode = 1 if self.mode == "AUTO" else 2
        return self.mav.mission_current_encode(seq, total, self.mission_state, mode)

    def _send_mission_current(self) -> None:
        self.broadcast(self._mission_current())

    def _message_by_id(self, mid: int) -> Any | None:
        if mid == 148:
            return self._autopilot_version()
        if mid == 242:
            return self._home_position()
        if mid in DEFAULT_RATES_HZ:
            return self._telemetry(mid)
        return None

    def _telemetry(self, mid: int) -> Any:
        st = self.model.state
        s = self.spec
        if mid == 0:
            return self._heartbeat()
        if mid == 42:
            return self._mission_current()
        lat, lon = self.model.position_wgs84()
        hdg_deg = (90.0 - math.degrees(st.heading_rad)) % 360.0
        alt_amsl = s.home_alt_amsl_m + st.alt_m
        if mid == 33:
            vn, ve = st.vy_m_s, st.vx_m_s  # the ground velocity (wind and speed errors included)
            return self.mav.global_position_int_encode(
                self._time_boot_ms(), deg_to_e7(lat), deg_to_e7(lon), round(alt_amsl * 1000),
                round(st.alt_m * 1000), _i16(vn * 100), _i16(ve * 100), _i16(-st.climb_m_s * 100),
                round(hdg_deg * 100) % 36000)
        if mid == 30:
            roll = -math.atan(st.speed_m_s * st.turn_rate_rad_s / 9.80665) if s.kind != "surface" else 0.0
            yaw = math.remainder(math.radians(hdg_deg), 2 * math.pi)
            return self.mav.attitude_encode(self._time_boot_ms(), roll, 0.0, yaw, 0.0, 0.0, -st.turn_rate_rad_s)
        if mid == 74:
            thr = 0 if not self.armed else (60 if st.speed_m_s > 0 or st.alt_m > 0 else 0)
            # airspeed as the vehicle believes it (its commanded speed), ground speed as flown
            return self.mav.vfr_hud_encode(st.speed_m_s, st.ground_speed_m_s, round(hdg_deg) % 360, thr, alt_amsl,
                                           st.climb_m_s)
        if mid == 1:
            sensors = 0x0020_002F | 0x0000_8000  # gyro/acc/mag/baro/gps/ahrs + battery
            remaining = max(0, 100 - int(self._time_boot_s() / 360.0)) if self.armed else 100
            return self.mav.sys_status_encode(sensors, sensors, sensors, 150, 12600 - 10 * (100 - remaining),
                                              1000 if self.armed else 0, remaining, 0, 0, 0, 0, 0, 0)
        if mid == 24:
            cog = round((90.0 - math.degrees(st.course_rad)) % 360.0 * 100) % 36000
            return self.mav.gps_raw_int_encode(int(self._time_boot_s() * 1e6), 3, deg_to_e7(lat), deg_to_e7(lon),
                                               round(alt_amsl * 1000), 80, 120, int(st.ground_speed_m_s * 100),
                                               cog, 14)
        raise KeyError(mid)

    # ------------------------------------------------------------------------------------ fleet hooks
    def step(self, dt_s: float, sim_t_s: float) -> MissionEvents:
        """Advance the model one fixed step ending at ``sim_t_s``; emit events and due telemetry."""
        self.sim_t_s = sim_t_s
        if self.options.lost_at_s is not None and not self.lost and sim_t_s + 1e-9 >= self.options.lost_at_s:
            self.lose()
        if self.lost:
            return MissionEvents()
        ev = self.model.step(dt_s) if self._rebooting_until_wall is None else MissionEvents()
        for seq in ev.reached:
            if self.model.items and seq < len(self.model.items):
                it = self.model.items[seq]
                if it.command in NAV_COMMANDS or seq == len(self.model.items) - 1:
                    self.broadcast(self.mav.mission_item_reached_encode(seq))
        for photo in ev.photos:
            self._camera_feedback(photo)
        if ev.current_changed or ev.completed:
            self._send_mission_current()
        if ev.completed and self.completed_at_s is None:
            self.completed_at_s = sim_t_s
            st = self.model.state
            self.completion_state = (sim_t_s, st.x_m, st.y_m, st.heading_rad, st.distance_m)
        if ev.landed and self.spec.kind == "multirotor":
            self.armed = False  # auto-disarm after landing
        if self.armed and self.fence.enabled and sim_t_s + 1e-9 >= self._next_fence_check_s:
            self._next_fence_check_s = sim_t_s + FENCE_CHECK_PERIOD_S
            st = self.model.state
            for b in self.fence.update(sim_t_s, st.x_m, st.y_m):
                self.broadcast(self.mav.statustext_encode(
                    2, f"Fence breach: {b.kind} polygon {b.polygon}".encode()))  # MAV_SEVERITY_CRITICAL
                if self.options.fence_action == "rtl" and self.mode != "RTL":
                    self._set_mode("RTL")
        self.emit_due(sim_t_s)
        return ev

    def _camera_feedback(self, photo: Photo) -> None:
        """Record a shot and send CAMERA_FEEDBACK as ArduPilot's AP_Camera_Backend::send_camera_feedback does:
        image index counting from 1 per boot, lat/lon 1e-7 deg, alt MSL and above home (m), attitude (deg), flags
        PHOTO (0), completed captures 0 (the count of feedback-pin captures: none without a pin). Measured on
        ArduCopter 4.5.6 SITL (/work/notes/sitl-findings.md 7a). time_usec: mission time since boot here (SITL
        sends GPS time)."""
        self.photos.append(photo)
        s = self.spec
        lat, lon = self.model.frame.point_to_wgs84(photo.x_m, photo.y_m)
        yaw_deg = (90.0 - math.degrees(photo.heading_rad)) % 360.0
        self.broadcast(self.mav.camera_feedback_encode(
            int(max(photo.t_s - self.boot_sim_t_s, 0.0) * 1e6), 0, 0, len(self.photos), deg_to_e7(lat),
            deg_to_e7(lon), s.home_alt_amsl_m + photo.alt_m, photo.alt_m, 0.0, 0.0, yaw_deg, 0.0,
            mavlink2.CAMERA_FEEDBACK_PHOTO, 0))

    def emit_due(self, sim_t_s: float) -> None:
        """Telemetry whose simulated-time interval has elapsed."""
        self.sim_t_s = sim_t_s
        for mid, rate in self._rates.items():
            due = self._next_due.get(mid, sim_t_s)
            if sim_t_s + 1e-9 >= due:
                interval = 1.0 / rate
                self._next_due[mid] = due + interval if sim_t_s - due < interval else sim_t_s + interval
                if mid == 0:
                    self._last_heartbeat_wall = _now()
                msg = self._message_by_id(mid)
                if msg is not None:
                    self.broadcast(msg, telemetry=mid != 0)

    def poll_wall(self, wall_s: float) -> None:
        """Wall-clock duties: heartbeats while the clock is slow or paused, protocol timeouts, delays."""
        if self._rebooting_until_wall is not None:
            if wall_s < self._rebooting_until_wall:
                return
            self._rebooting_until_wall = None
            self._next_due = dict.fromkeys(self._rates, self.sim_t_s)
        if wall_s - self._last_heartbeat_wall >= self.options.heartbeat_wall_s:
            self._last_heartbeat_wall = wall_s
            self.broadcast(self._heartbeat())
        self.missions.poll(wall_s)
        if self._delayed:
            due = [d for d in self._delayed if d[0] <= wall_s]
            if due:
                self._delayed = [d for d in self._delayed if d[0] > wall_s]
                for _, direction, ch, msg, data in due:
                    if direction == "tx":
                        if not ch.closed:
                            self._send_on(ch, data, telemetry=False, delayed=True)
                    else:
                        self._dispatch(ch, msg, data)

    def close(self) -> None:
        for ep in self.endpoints:
            ep.close()


_INT_PARAMS = frozenset({"SYSID_THISMAV", "MAV_SYS_ID"})
_SPEED_PARAMS = frozenset({"AIRSPEED_CRUISE", "WPNAV_SPEED", "CRUISE_SPEED", "FW_AIRSPD_TRIM", "MPC_XY_CRUISE",
                           "GND_SPEED_THR_SC"})


def _default_params(spec: VehicleSpec) -> dict[str, float]:
    """The few parameters a ground station reads first, with the firmware's names and units."""
    acc = spec.acceptance_radius_m
    v = spec.cruise_speed_m_s
    if spec.firmware == "px4":
        speed = {"fixed_wing": "FW_AIRSPD_TRIM", "multirotor": "MPC_XY_CRUISE", "surface": "GND_SPEED_THR_SC"}
        return {"MAV_SYS_ID": float(spec.sysid), "NAV_ACC_RAD": acc, speed[spec.kind]: v}
    if spec.kind == "fixed_wing":
        return {"SYSID_THISMAV": float(spec.sysid), "WP_RADIUS": acc, "AIRSPEED_CRUISE": v,
                "AIRSPEED_MIN": round(0.6 * v, 1), "AIRSPEED_MAX": round(1.5 * v, 1),
                "WP_LOITER_RAD": spec.loiter_radius_m}
    if spec.kind == "multirotor":
        return {"SYSID_THISMAV": float(spec.sysid), "WP_RADIUS": acc, "WPNAV_SPEED": 100.0 * v}
    return {"SYSID_THISMAV": float(spec.sysid), "WP_RADIUS": acc, "CRUISE_SPEED": v}


def _param_id(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]


class _Sink:
    """A file-like object that keeps the last packet pymavlink wrote."""

    data: bytes = b""

    def write(self, b: bytes) -> None:
        self.data = bytes(b)


def _upcoming_nav(items: tuple[MissionItem, ...], seq: int, n: int = 3) -> list[tuple[int, int, int, float]]:
    """The next ``n`` navigation items from ``seq`` (command, lat, lon, alt): what ArduPilot's change detector
    compares."""
    out = []
    for it in items[seq:]:
        if it.command in NAV_COMMANDS:
            out.append((it.command, it.x, it.y, float(it.z)))
            if len(out) == n:
                break
    return out


def _i16(v: float) -> int:
    return max(-32768, min(32767, round(v)))


def _now() -> float:
    return time.monotonic()
