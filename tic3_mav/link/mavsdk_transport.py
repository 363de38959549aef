"""The MAVSDK transport (default): MAVSDK 4.x's native MissionRaw plugin does the mission protocol.

MAVSDK retries each protocol message itself (0.5 s × 5); on top of that a transfer that times out is
restarted ``transfer_retries`` times before we give up. MAVSDK reports failures as
``MissionRawError.result``; a passive MavlinkDirect subscription to MISSION_REQUEST(_INT) and
MISSION_ACK gives the per-item progress and, when the vehicle rejects an item, the exact
MAV_MISSION_RESULT and the item it rejected.

MAVSDK 4.x has no MAVLink 2 message signing (mavlink/MAVSDK#1060: "not planned"; the native library
exports no signing call), so this transport refuses a signing key instead of silently sending
unsigned traffic.
"""

from __future__ import annotations

import contextlib
import json
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from tic3_mav.errors import LinkError
from tic3_mav.link.types import (
    MISSION_TYPE_NAMES,
    CommandError,
    ItemRejectedError,
    LinkLostError,
    NoHeartbeatError,
    SigningError,
    SysidMismatchError,
    VehicleInfo,
    mission_result_name,
)
from tic3_mav.link.url import Endpoint
from tic3_mav.mission import MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_MISSION, MAV_MISSION_TYPE_RALLY, MissionItem

MAVSDK_SIGNING_MESSAGE = ("MAVSDK 4.x does not implement MAVLink 2 message signing (mavlink/MAVSDK#1060), so "
                          "--signing-key cannot be used with --via mavsdk; use --via pymavlink, which signs")


def _command_name(cmd: int) -> str:
    from tic3_mav.link.pymavlink_transport import command_name
    return command_name(cmd)


class _WireWatch:
    """Passive observer of the mission traffic MAVSDK exchanges (MavlinkDirect subscriptions)."""

    def __init__(self, system: Any, sysid: int) -> None:
        self._lock = threading.Lock()
        self.highest_request: dict[int, int] = {}
        self.last_ack: dict[int, int] = {}
        self.on_request: Callable[[int, int], None] | None = None
        self._ack_cv = threading.Condition(self._lock)
        self._sysid = sysid
        self._direct = None
        self._subs: list[Any] = []
        try:
            from mavsdk.plugins.mavlink_direct import MavlinkDirect
            self._direct = MavlinkDirect(system)
            for name in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"):
                self._subs.append(self._direct.subscribe_message(name, self._on_message))
        except Exception:  # the watch is a diagnostic aid only; MAVSDK builds without libmav lack it
            self._direct = None

    def reset(self, mission_type: int) -> None:
        with self._lock:
            self.highest_request.pop(mission_type, None)
            self.last_ack.pop(mission_type, None)

    def wait_ack(self, mission_type: int, timeout_s: float) -> int | None:
        """The MISSION_ACK type seen for ``mission_type`` since the last reset, waiting up to ``timeout_s``."""
        with self._ack_cv:
            self._ack_cv.wait_for(lambda: mission_type in self.last_ack, timeout=timeout_s)
            return self.last_ack.get(mission_type)

    def _on_message(self, msg: Any, _ud: Any) -> None:
        if msg.system_id != self._sysid:
            return
        try:
            fields = json.loads(msg.fields_json)
        except ValueError:
            return
        mtype = int(fields.get("mission_type", 0))
        cb = None
        with self._lock:
            if msg.message_name == "MISSION_ACK":
                self.last_ack[mtype] = int(fields.get("type", 0))
                self._ack_cv.notify_all()
            else:
                seq = int(fields.get("seq", 0))
                if seq > self.highest_request.get(mtype, -1):
                    self.highest_request[mtype] = seq
                    cb = self.on_request if mtype == MAV_MISSION_TYPE_MISSION else None
        if cb is not None:
            cb(mtype, int(fields.get("seq", 0)))

    def close(self) -> None:
        if self._direct is not None:
            for s in self._subs:
                with contextlib.suppress(Exception):
                    self._direct.unsubscribe_message(s)
            self._direct.destroy()
            self._direct = None


def _to_mavsdk(item: MissionItem) -> Any:
    from mavsdk.plugins.mission_raw import MissionItem as RawItem
    return RawItem(item.seq, item.frame, item.command, item.current, item.autocontinue, item.param1, item.param2,
                   item.param3, item.param4, item.x, item.y, item.z, item.mission_type)


def _from_mavsdk(r: Any) -> MissionItem:
    return MissionItem(int(r.seq), int(r.frame), int(r.command), int(r.current), int(r.autocontinue),
                       float(r.param1), float(r.param2), float(r.param3), float(r.param4), int(r.x), int(r.y),
                       float(r.z), int(r.mission_type))


def _mav_autopilot(system: Any) -> int | None:
    """The HEARTBEAT's MAV_AUTOPILOT as MAVSDK saw it (3 ArduPilot, 12 PX4), None when it does not say."""
    try:
        from mavsdk import Autopilot
        return {Autopilot.ARDUPILOT: 3, Autopilot.PX4: 12}.get(system.autopilot_type())
    except Exception:  # an older binding without System.autopilot_type()
        return None


def tcp_refused(endpoint: Endpoint) -> str | None:
    """For a ``tcpout`` endpoint nothing was heard on: "connection refused ..." when nothing listens on its
    port (MAVSDK retries a refused TCP connection silently), else None. One short connect attempt, closed
    at once; only made after the heartbeat wait failed, so it never competes with a working link."""
    if endpoint.scheme != "tcpout":
        return None
    try:
        with socket.create_connection((endpoint.host, endpoint.port), timeout=1.0):
            return None
    except ConnectionRefusedError:
        return (f"connection refused (is the vehicle or simulator listening on {endpoint.host}:{endpoint.port}?); "
                "nothing was uploaded")
    except OSError:
        return None


class MavsdkSession:
    """An open MAVSDK ground-station instance talking to one autopilot over one endpoint."""

    via = "mavsdk"

    def __init__(self, endpoint: Endpoint, *, expected_sysid: int | None, timeout_s: float,
                 signing_key: bytes | None = None, transfer_retries: int = 0, **_ignored: Any) -> None:
        if signing_key is not None:
            raise SigningError(MAVSDK_SIGNING_MESSAGE)
        from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk
        from mavsdk.plugins.mission_raw import MissionRaw

        self.endpoint = endpoint
        self.retries = 0
        self.signed = False
        self.transfer_retries = transfer_retries
        self._mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        self._watch: _WireWatch | None = None
        try:
            res = self._mavsdk.add_any_connection(endpoint.mavsdk_url)
            if res != ConnectionResult.SUCCESS:
                hint = (" - another program (QGroundControl, MAVProxy, a second tic3) may already listen on "
                        "this port" if res == ConnectionResult.BIND_ERROR else "")
                raise LinkError(f"{endpoint}: MAVSDK cannot open the connection ({res.name}){hint}")
            self._system = self._wait_autopilot(expected_sysid, timeout_s)
            sysid = self._system.get_system_id()
            self.info = VehicleInfo(sysid=sysid, compid=1, autopilot=_mav_autopilot(self._system))
            self._raw = MissionRaw(self._system)
            self._watch = _WireWatch(self._system, sysid)
        except BaseException:
            self.close()
            raise

    def _wait_autopilot(self, expected: int | None, timeout_s: float) -> Any:
        deadline = time.monotonic() + timeout_s
        wrong_deadline: float | None = None
        heard: dict[int, tuple[list[int], bool]] = {}
        while True:
            for s in self._mavsdk.get_systems():
                sid = s.get_system_id()
                ap = s.has_autopilot()
                heard[sid] = (s.component_ids(), ap)
                if ap and (expected is None or sid == expected):
                    return s
                s.destroy()
                if ap and wrong_deadline is None:
                    wrong_deadline = time.monotonic() + 3.0  # every autopilot on the link beats within 3 s
            now = time.monotonic()
            if now >= deadline or (wrong_deadline is not None and now >= wrong_deadline):
                break
            time.sleep(0.05)
        desc = ", ".join(f"sysid {sid} components {comps or '?'}" + ("" if ap else " (no autopilot: MAVSDK needs "
                                                                      "a HEARTBEAT from component 1)")
                         for sid, (comps, ap) in sorted(heard.items())) or "nothing"
        autopilots = sorted(sid for sid, (_c, ap) in heard.items() if ap)
        if autopilots:
            raise SysidMismatchError(
                f"{self.endpoint}: the autopilot here has system id {', '.join(map(str, autopilots))}, but the "
                f"plan names sysid {expected}; check the connection, or pass --sysid {autopilots[0]} if this "
                f"is the right vehicle (heard: {desc})", heard=tuple(autopilots), expected=expected)
        if not heard:
            refused = tcp_refused(self.endpoint)
            if refused:
                raise NoHeartbeatError(f"{self.endpoint}: {refused}")
        raise NoHeartbeatError(f"{self.endpoint}: no autopilot heartbeat within {timeout_s:g} s; heard {desc}")

    def supports(self, capability_bit: int) -> bool | None:
        return None  # MAVSDK does not expose AUTOPILOT_VERSION.capabilities through MissionRaw

    def _fail(self, e: Any, kind: str, mission_type: int, items: tuple[MissionItem, ...] | None) -> LinkError:
        from mavsdk.plugins.mission_raw import MissionRawResult as R
        result = e.result
        if self._watch is not None and result not in (R.TIMEOUT, R.NO_SYSTEM):
            self._watch.wait_ack(mission_type, 0.5)  # MavlinkDirect callbacks may trail MAVSDK's own result
        ack = self._watch.last_ack.get(mission_type) if self._watch else None
        highest = self._watch.highest_request.get(mission_type, -1) if self._watch else -1
        if result in (R.TIMEOUT, R.NO_SYSTEM):
            where = f" after item {highest + 1}/{len(items)}" if items and highest >= 0 else ""
            return LinkLostError(f"{self.endpoint}: link lost during {kind} transfer{where} "
                                 f"(MAVSDK: {result.name}). If the vehicle requires MAVLink 2 "
                                 "signing, MAVSDK cannot talk to it: use --via pymavlink --signing-key FILE.")
        res = mission_result_name(ack) if ack is not None and ack != 0 else f"MAVSDK {result.name}"
        if items and highest >= 0 and ack not in (None, 0):
            bad = items[min(highest, len(items) - 1)]
            return ItemRejectedError(f"{self.endpoint}: the vehicle rejected {kind} item seq {bad.seq} "
                                     f"({_command_name(bad.command)}, command {bad.command}) with {res}",
                                     result=res, seq=bad.seq, command=bad.command)
        return ItemRejectedError(f"{self.endpoint}: the vehicle rejected the {kind} transfer with {res}",
                                 result=res, seq=None, command=None)

    def upload_items(self, items: tuple[MissionItem, ...], mission_type: int,
                     on_item: Callable[[int, int], None] | None = None) -> None:
        from mavsdk.plugins.mission_raw import MissionRawError
        from mavsdk.plugins.mission_raw import MissionRawResult as R
        kind = MISSION_TYPE_NAMES.get(mission_type, str(mission_type))
        if not items:
            self.clear(mission_type)
            return
        send = list(items)
        if mission_type == MAV_MISSION_TYPE_MISSION and not any(i.current for i in send):
            # MAVSDK insists on exactly one current item; 'current' only says where to start (not verified)
            send[0] = replace(send[0], current=1)
        raw = [_to_mavsdk(i) for i in send]
        fn = {MAV_MISSION_TYPE_MISSION: self._raw.upload_mission, MAV_MISSION_TYPE_FENCE: self._raw.upload_geofence,
              MAV_MISSION_TYPE_RALLY: self._raw.upload_rally_points}[mission_type]
        n = len(items)
        if self._watch is not None:
            self._watch.on_request = (lambda _t, seq: on_item(seq + 1, n)) if on_item else None
        try:
            for attempt in range(self.transfer_retries + 1):
                if self._watch is not None:
                    self._watch.reset(mission_type)
                try:
                    fn(raw)
                    if on_item is not None and (self._watch is None or mission_type != MAV_MISSION_TYPE_MISSION):
                        on_item(n, n)
                    return
                except MissionRawError as e:
                    if e.result in (R.TIMEOUT,) and attempt < self.transfer_retries:
                        self.retries += 1
                        continue
                    raise self._fail(e, kind, mission_type, items) from None
        finally:
            if self._watch is not None:
                self._watch.on_request = None

    def download_items(self, mission_type: int) -> tuple[MissionItem, ...]:
        from mavsdk.plugins.mission_raw import MissionRawError
        from mavsdk.plugins.mission_raw import MissionRawResult as R
        kind = MISSION_TYPE_NAMES.get(mission_type, str(mission_type))
        fn = {MAV_MISSION_TYPE_MISSION: self._raw.download_mission,
              MAV_MISSION_TYPE_FENCE: self._raw.download_geofence,
              MAV_MISSION_TYPE_RALLY: self._raw.download_rallypoints}[mission_type]
        for attempt in range(self.transfer_retries + 1):
            try:
                return tuple(_from_mavsdk(r) for r in fn())
            except MissionRawError as e:
                if e.result == R.NO_MISSION_AVAILABLE:
                    return ()
                if e.result == R.TIMEOUT and attempt < self.transfer_retries:
                    self.retries += 1
                    continue
                raise self._fail(e, f"{kind} download", mission_type, None) from None
        raise AssertionError("unreachable")  # pragma: no cover

    def clear(self, mission_type: int, *, retries: int | None = None) -> None:
        from mavsdk.plugins.mission_raw import MissionRawError
        kind = MISSION_TYPE_NAMES.get(mission_type, str(mission_type))
        try:
            if mission_type == MAV_MISSION_TYPE_MISSION:
                self._raw.clear_mission()
            elif mission_type == MAV_MISSION_TYPE_FENCE:
                self._raw.upload_geofence([])
            else:
                self._raw.upload_rally_points([])
        except MissionRawError as e:
            raise self._fail(e, f"{kind} clear", mission_type, None) from None

    def arm_and_start(self, n_items: int) -> None:
        from mavsdk.plugins.action import Action, ActionError
        from mavsdk.plugins.mission_raw import MissionRawError
        action = Action(self._system)
        try:
            action.arm()
        except ActionError as e:
            raise CommandError(f"{self.endpoint}: the vehicle refused to arm (MAVSDK {e.result.name})") from None
        finally:
            action.destroy()
        try:
            self._raw.start_mission()
        except MissionRawError as e:
            raise CommandError(f"{self.endpoint}: the vehicle refused to start the mission "
                               f"(MAVSDK {e.result.name})") from None

    def close(self) -> None:
        watch = getattr(self, "_watch", None)
        if watch is not None:
            watch.close()
            self._watch = None
        m = getattr(self, "_mavsdk", None)
        if m is not None:
            m.destroy()
            self._mavsdk = None
