"""The plain MAVLink mission-protocol client (``--via pymavlink``), written to the protocol spec.

Upload: MISSION_COUNT → (MISSION_REQUEST_INT seq → MISSION_ITEM_INT seq)* → MISSION_ACK. Download:
MISSION_REQUEST_LIST → MISSION_COUNT → (MISSION_REQUEST_INT → MISSION_ITEM_INT)* → our MISSION_ACK.
Clear: MISSION_CLEAR_ALL → MISSION_ACK. All for mission_type 0 (mission), 1 (fence), 2 (rally).

Timeouts and retries follow the spec: 1.5 s for COUNT / REQUEST_LIST / CLEAR_ALL, 0.25 s per item,
each message resent up to 5 times before the transfer fails (:class:`ProtocolTiming`). A vehicle that
asks with the deprecated MISSION_REQUEST gets MISSION_ITEM_INT when it advertises MISSION_INT, and
the legacy float MISSION_ITEM otherwise; legacy MISSION_ITEM answers to our requests are accepted too.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from tic3_mav.errors import LinkError
from tic3_mav.link.mavlink_io import MAV_AUTOPILOT_INVALID, MAV_TYPE_GCS, MavlinkLink
from tic3_mav.link.types import (
    MAV_RESULT_NAMES,
    MISSION_TYPE_NAMES,
    CommandError,
    ItemRejectedError,
    LinkLostError,
    NoHeartbeatError,
    SysidMismatchError,
    TapFn,
    VehicleInfo,
    mission_result_name,
)
from tic3_mav.link.url import Endpoint
from tic3_mav.mission import MissionItem

CAP_MISSION_INT = mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
CAP_MISSION_FENCE = mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
CAP_MISSION_RALLY = mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
_NON_AUTOPILOT_TYPES = {MAV_TYPE_GCS, 18, 26, 27, 30, 31, 32}  # GCS, onboard ctrl, gimbal, ADSB, camera...


@dataclass(frozen=True)
class ProtocolTiming:
    """Mission-protocol timeouts (seconds) and the number of resends before a transfer fails."""

    default_timeout_s: float = 1.5
    item_timeout_s: float = 0.25
    retries: int = 5
    command_timeout_s: float = 1.0
    command_retries: int = 3
    #: Pace item resends by the measured round trip (4 × smoothed RTT, at least ``min_item_timeout_s``,
    #: never more than ``item_timeout_s``); a transfer still gives up only after the spec's silence of
    #: ``retries`` × ``item_timeout_s``. On a lossy fast link this is several times quicker; on a slow
    #: radio it is the spec's pacing.
    adaptive: bool = True
    min_item_timeout_s: float = 0.03

    #: On a link measured lossy (sequence-number gaps of what arrives, the same loss assumed on the way out),
    #: a request is sent until it and its answer would all have been lost with at most this probability,
    #: rather than the fixed resends above (which at 20 % loss each way fail 1 request in 60), up to
    #: ``max_sends`` times. A loss-free link keeps the spec's counts; a dead link sends no gaps.
    give_up_probability: float = 1e-6
    max_sends: int = 20

    @property
    def item_budget_s(self) -> float:
        """Silence after which an item transfer is given up (the spec's resends × timeout)."""
        return (self.retries + 1) * self.item_timeout_s


def command_name(cmd: int) -> str:
    e = mavlink.enums["MAV_CMD"].get(int(cmd))
    return e.name.removeprefix("MAV_CMD_") if e is not None else f"command {cmd}"


def describe_heard(heard: dict[tuple[int, int], tuple[int, int]]) -> str:
    """'sysid 2 comp 1 (autopilot 3, type 1), sysid 255 comp 190 (GCS)' for an error message."""
    if not heard:
        return "nothing"
    parts = []
    for (sid, cid), (mtype, ap) in sorted(heard.items()):
        kind = "GCS" if mtype == MAV_TYPE_GCS else (
            f"autopilot {ap}, type {mtype}" if ap != MAV_AUTOPILOT_INVALID else f"non-autopilot, type {mtype}")
        parts.append(f"sysid {sid} comp {cid} ({kind})")
    return ", ".join(parts)


class PymavlinkSession:
    """An open mission-protocol session with one autopilot over one endpoint."""

    via = "pymavlink"

    def __init__(self, endpoint: Endpoint, *, expected_sysid: int | None, timeout_s: float,
                 signing_key: bytes | None = None, tap: TapFn | None = None,
                 timing: ProtocolTiming | None = None, source_sysid: int = 255) -> None:
        self.endpoint = endpoint
        self.timing = timing or ProtocolTiming()
        self.retries = 0
        self.signed = signing_key is not None
        self._answered = False  # did the vehicle ever answer one of our requests?
        self._srtt_s: float | None = None  # smoothed item round-trip time
        #: item types whose upload sent every item but got no (or an ambiguous) final MISSION_ACK
        self.unconfirmed: set[int] = set()
        self.warnings: list[str] = []
        self._link_args = {"signing_key": signing_key, "tap": tap, "source_sysid": source_sysid,
                           "connect_timeout_s": timeout_s}
        self.link = MavlinkLink(endpoint, **self._link_args)  # type: ignore[arg-type]
        try:
            self.info = self._wait_autopilot(expected_sysid, timeout_s)
            self.info = self._ask_capabilities()
        except BaseException:
            self.link.close()
            raise

    # ---- discovery ------------------------------------------------------------------------------------
    def _wait_autopilot(self, expected: int | None, timeout_s: float) -> VehicleInfo:
        heard: dict[tuple[int, int], tuple[int, int]] = {}
        deadline = time.monotonic() + timeout_s
        wrong_deadline: float | None = None
        while True:
            now = time.monotonic()
            end = deadline if wrong_deadline is None else min(deadline, wrong_deadline)
            if now >= end:
                break
            for m in self.link.poll(end - now):
                if m.get_type() != "HEARTBEAT":
                    continue
                sid, cid = m.get_srcSystem(), m.get_srcComponent()
                heard[(sid, cid)] = (m.type, m.autopilot)
                if m.autopilot == MAV_AUTOPILOT_INVALID or m.type in _NON_AUTOPILOT_TYPES:
                    continue
                if expected is None or sid == expected:
                    return VehicleInfo(sysid=sid, compid=cid, mav_type=m.type, autopilot=m.autopilot)
                if wrong_deadline is None:  # other autopilots on this link answer within ~1.5 heartbeats
                    wrong_deadline = time.monotonic() + 3.0  # every autopilot on the link beats within 3 s
        autopilots = sorted(sid for (sid, _c), (t, ap) in heard.items()
                            if ap != MAV_AUTOPILOT_INVALID and t not in _NON_AUTOPILOT_TYPES)
        if autopilots:
            raise SysidMismatchError(
                f"{self.endpoint}: the autopilot here has system id {', '.join(map(str, autopilots))}, "
                f"but the plan names sysid {expected}; check the connection, or pass --sysid "
                f"{autopilots[0]} if this is the right vehicle (heard: {describe_heard(heard)})",
                heard=tuple(autopilots), expected=expected)
        extra = ""
        if self.link.bad_signatures:
            extra = (f"; {self.link.bad_signatures} packets had a bad MAVLink signature "
                     "(wrong --signing-key?)")
        elif self.link.bad_count:
            extra = f"; {self.link.bad_count} undecodable packets (wrong baud rate or not MAVLink?)"
        raise NoHeartbeatError(
            f"{self.endpoint}: no autopilot heartbeat within {timeout_s:g} s; heard "
            f"{describe_heard(heard)}{extra}")

    def _from_target(self, m: Any) -> bool:
        if m.get_srcSystem() != self.info.sysid or m.get_srcComponent() != self.info.compid:
            return False
        ts = getattr(m, "target_system", 0)
        return ts in (0, self.link.mav.srcSystem)

    def _ask_capabilities(self) -> VehicleInfo:
        """AUTOPILOT_VERSION via REQUEST_MESSAGE (and the older REQUEST_AUTOPILOT_CAPABILITIES)."""
        info = self.info
        requests = (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES)
        for attempt in range(2):
            self.link.mav.command_long_send(info.sysid, info.compid, requests[0], attempt,
                                            mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
            self.link.mav.command_long_send(info.sysid, info.compid, requests[1], attempt, 1, 0, 0, 0, 0, 0, 0)
            refused: set[int] = set()

            def accept(m: Any, refused: set[int] = refused) -> bool:
                if not self._from_target(m):
                    return False
                if m.get_type() == "COMMAND_ACK" and m.command in requests and \
                        m.result != mavlink.MAV_RESULT_ACCEPTED:
                    refused.add(m.command)
                    return len(refused) == len(requests)  # both refused: it will not say
                return m.get_type() == "AUTOPILOT_VERSION"

            m = self.link.recv_until(accept, self.timing.command_timeout_s / 2)
            if m is not None:
                self._answered = True
                if m.get_type() == "AUTOPILOT_VERSION":
                    return VehicleInfo(info.sysid, info.compid, info.mav_type, info.autopilot,
                                       int(m.capabilities))
                return info
        return info

    def recover(self) -> None:
        """After the other side closed the connection (TCP): reconnect and wait for the same autopilot."""
        if not self.link.broken:
            return
        self.link.close()
        self.link = MavlinkLink(self.endpoint, **self._link_args)  # type: ignore[arg-type]
        info = self.info
        self.info = self._wait_autopilot(info.sysid, 2 * self.timing.default_timeout_s + 1.0)
        self.info = VehicleInfo(self.info.sysid, self.info.compid, self.info.mav_type, self.info.autopilot,
                                info.capabilities)

    def supports(self, capability_bit: int) -> bool | None:
        """True/False from AUTOPILOT_VERSION.capabilities; None when the vehicle never said."""
        if self.info.capabilities is None:
            return None
        return bool(self.info.capabilities & capability_bit)

    # ---- helpers --------------------------------------------------------------------------------------
    def _silence_hint(self) -> str:
        if self._answered:
            return ""
        if self.link.signed_rx_count and not self.signed:
            return (" The vehicle signs its messages (MAVLink 2 signing) and ignores unsigned requests: "
                    "pass --signing-key FILE.")
        return (" It sends heartbeats but answered none of our requests: if it requires MAVLink 2 signing, "
                "pass --signing-key FILE (with the right key); otherwise check that the link carries "
                "traffic both ways.")

    def _wait(self, accept: Any, timeout_s: float) -> Any | None:
        m = self.link.recv_until(lambda m: self._from_target(m) and accept(m), timeout_s)
        if m is not None:
            self._answered = True
        return m

    def _sends(self, resends: int) -> int:
        """How many times one request goes out before it is given up: ``resends + 1`` (the spec's count), more
        on a link this session measured lossy (see :attr:`ProtocolTiming.give_up_probability`)."""
        n = resends + 1
        loss = self.link.inbound_loss_fraction()
        if not loss:
            return n
        lost_round_trip = 1.0 - (1.0 - min(loss, 0.9)) ** 2  # the request or its answer lost
        need = math.ceil(math.log(self.timing.give_up_probability) / math.log(lost_round_trip))
        return max(n, min(need, self.timing.max_sends))

    def _sample_rtt(self, rtt_s: float) -> None:
        self._srtt_s = rtt_s if self._srtt_s is None else 0.875 * self._srtt_s + 0.125 * rtt_s

    def _item_timeout(self) -> float:
        t = self.timing
        if not t.adaptive or self._srtt_s is None:
            return t.item_timeout_s
        return min(t.item_timeout_s, max(t.min_item_timeout_s, 4.0 * self._srtt_s))

    def _send_item(self, item: MissionItem, legacy: bool) -> None:
        t = self.info
        if legacy:
            self.link.mav.mission_item_send(t.sysid, t.compid, item.seq, item.frame, item.command, item.current,
                                            item.autocontinue, item.param1, item.param2, item.param3,
                                            item.param4, item.x * 1e-7, item.y * 1e-7, item.z,
                                            item.mission_type)
        else:
            self.link.mav.mission_item_int_send(t.sysid, t.compid, item.seq, item.frame, item.command,
                                                item.current, item.autocontinue, item.param1, item.param2,
                                                item.param3, item.param4, item.x, item.y, item.z,
                                                item.mission_type)

    # ---- the mission protocol ------------------------------------------------------------------------
    def upload_items(self, items: tuple[MissionItem, ...], mission_type: int,
                     on_item: Callable[[int, int], None] | None = None) -> None:
        """Upload ``items`` (seq 0..n-1) as ``mission_type``; raises on rejection or a dead link."""
        if not items:
            self.clear(mission_type)
            return
        n = len(items)
        kind = MISSION_TYPE_NAMES.get(mission_type, str(mission_type))
        t, timing = self.info, self.timing
        int_ok = self.supports(CAP_MISSION_INT) is True

        def send_count() -> None:
            self.link.mav.mission_count_send(t.sysid, t.compid, n, mission_type)

        send_count()
        highest = -1  # highest seq the vehicle asked for
        last_seq, last_legacy = -1, False
        stalled = 0  # resends since the vehicle last asked for a new item (or since MISSION_COUNT)
        sent_at, resent = time.monotonic(), False
        progress_at = time.monotonic()
        while True:
            timeout = timing.default_timeout_s if highest < 0 else self._item_timeout()
            m = self._wait(lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")
                           and getattr(m, "mission_type", 0) == mission_type, timeout)
            now = time.monotonic()
            if m is None:
                # an item is given up after the spec's silence AND the resends the link needs (a loaded machine
                # that wakes late fits fewer resends into the silence; a lossy link needs more)
                exhausted = stalled + 1 >= self._sends(timing.retries)
                if highest == n - 1 and now - progress_at >= timing.item_budget_s and exhausted:
                    self.unconfirmed.add(mission_type)  # every item went out; only the final ACK is missing
                    return
                if (highest < 0 and exhausted) or (highest >= 0 and now - progress_at >= timing.item_budget_s
                                                   and exhausted):
                    where = ("no MISSION_REQUEST after MISSION_COUNT "
                             f"({stalled} resends, {timing.default_timeout_s:g} s each)" if highest < 0 else
                             f"no answer after item {last_seq + 1}/{n} for {now - progress_at:.2g} s "
                             f"({stalled} resends)")
                    raise LinkLostError(
                        f"{self.endpoint}: link lost during {kind} upload: {where}.{self._silence_hint()}")
                stalled += 1
                self.retries += 1
                resent = True
                if last_seq < 0:
                    send_count()
                else:
                    self._send_item(items[last_seq], last_legacy)
                continue
            if m.get_type() == "MISSION_ACK":
                if m.type == mavlink.MAV_MISSION_ACCEPTED and highest == n - 1:
                    return
                if m.type == mavlink.MAV_MISSION_ACCEPTED:
                    raise LinkError(f"{self.endpoint}: the vehicle accepted the {kind} after only {highest + 1} "
                                    f"of {n} items (protocol error); it may hold a partial {kind}")
                res = mission_result_name(m.type)
                if highest == n - 1 and resent:
                    # an error answering our resend of the last item: the first ACK may have been lost
                    self.unconfirmed.add(mission_type)
                    return
                if last_seq < 0:
                    raise ItemRejectedError(
                        f"{self.endpoint}: the vehicle rejected the {kind} upload ({n} items) with {res}",
                        result=res, seq=None, command=None)
                bad = items[last_seq]
                raise ItemRejectedError(
                    f"{self.endpoint}: the vehicle rejected {kind} item seq {bad.seq} "
                    f"({command_name(bad.command)}, command {bad.command}) with {res}",
                    result=res, seq=bad.seq, command=bad.command)
            seq = int(m.seq)
            if not 0 <= seq < n:
                raise LinkError(f"{self.endpoint}: the vehicle asked for {kind} item {seq} of {n} (protocol error)")
            if seq > highest:
                if seq == last_seq + 1 and not resent and last_seq >= 0:
                    self._sample_rtt(now - sent_at)  # Karn: only round trips without a resend
                highest = seq
                progress_at = now
                stalled = 0
                if on_item is not None:
                    on_item(seq + 1, n)
            legacy = m.get_type() == "MISSION_REQUEST" and not int_ok
            self._send_item(items[seq], legacy)
            last_seq, last_legacy = seq, legacy
            sent_at, resent = time.monotonic(), False

    def download_items(self, mission_type: int) -> tuple[MissionItem, ...]:
        """The items the vehicle holds for ``mission_type``."""
        t, timing = self.info, self.timing
        kind = MISSION_TYPE_NAMES.get(mission_type, str(mission_type))
        count_msg = None
        sent = 0
        while sent < self._sends(timing.retries):
            sent += 1
            self.link.mav.mission_request_list_send(t.sysid, t.compid, mission_type)
            count_msg = self._wait(lambda m: (m.get_type() == "MISSION_COUNT"
                                              and getattr(m, "mission_type", 0) == mission_type)
                                   or (m.get_type() == "MISSION_ACK"
                                       and getattr(m, "mission_type", 0) == mission_type),
                                   timing.default_timeout_s)
            if count_msg is not None:
                break
            self.retries += 1
        if count_msg is None:
            raise LinkLostError(f"{self.endpoint}: no MISSION_COUNT for the {kind} download "
                                f"({sent - 1} resends).{self._silence_hint()}")
        if count_msg.get_type() == "MISSION_ACK":
            raise ItemRejectedError(f"{self.endpoint}: the vehicle refused the {kind} download with "
                                    f"{mission_result_name(count_msg.type)}",
                                    result=mission_result_name(count_msg.type), seq=None, command=None)
        n = int(count_msg.count)
        out: list[MissionItem] = []
        for seq in range(n):
            got = None
            first_at = time.monotonic()
            tries = 0
            while got is None and (time.monotonic() - first_at < timing.item_budget_s
                                   or tries + 1 < self._sends(timing.retries)):
                sent_at = time.monotonic()
                self.link.mav.mission_request_int_send(t.sysid, t.compid, seq, mission_type)
                got = self._wait(lambda m, s=seq: m.get_type() in ("MISSION_ITEM_INT", "MISSION_ITEM")
                                 and m.seq == s and getattr(m, "mission_type", 0) == mission_type,
                                 self._item_timeout())
                if got is None:
                    self.retries += 1
                    tries += 1
                elif tries == 0:
                    self._sample_rtt(time.monotonic() - sent_at)
            if got is None:
                raise LinkLostError(f"{self.endpoint}: link lost during {kind} download at item {seq}/{n} "
                                    f"(no answer for {time.monotonic() - first_at:.2g} s, {tries} requests)")
            if got.get_type() == "MISSION_ITEM":
                x, y = round(got.x * 1e7), round(got.y * 1e7)
            else:
                x, y = int(got.x), int(got.y)
            out.append(MissionItem(int(got.seq), int(got.frame), int(got.command), int(got.current),
                                   int(got.autocontinue), float(got.param1), float(got.param2),
                                   float(got.param3), float(got.param4), x, y, float(got.z),
                                   int(getattr(got, "mission_type", mission_type))))
        self.link.mav.mission_ack_send(t.sysid, t.compid, mavlink.MAV_MISSION_ACCEPTED, mission_type)
        return tuple(out)

    def clear(self, mission_type: int, *, retries: int | None = None) -> None:
        t, timing = self.info, self.timing
        kind = MISSION_TYPE_NAMES.get(mission_type, str(mission_type))
        n = timing.retries if retries is None else retries
        sent = 0
        while sent < (self._sends(n) if n else 1):
            sent += 1
            self.link.mav.mission_clear_all_send(t.sysid, t.compid, mission_type)
            m = self._wait(lambda m: m.get_type() == "MISSION_ACK"
                           and getattr(m, "mission_type", 0) == mission_type, timing.default_timeout_s)
            if m is None:
                self.retries += 1
                continue
            if m.type != mavlink.MAV_MISSION_ACCEPTED:
                res = mission_result_name(m.type)
                raise ItemRejectedError(f"{self.endpoint}: the vehicle refused to clear the {kind} ({res})",
                                        result=res, seq=None, command=None)
            return
        raise LinkLostError(f"{self.endpoint}: no answer to MISSION_CLEAR_ALL for the {kind}")

    # ---- commands -------------------------------------------------------------------------------------
    def command(self, cmd: int, *params: float) -> None:
        """COMMAND_LONG with the command protocol's resends (confirmation counts up); raises unless ACCEPTED."""
        t, timing = self.info, self.timing
        p = [*params, *[0.0] * (7 - len(params))]
        confirmation = 0
        while confirmation < self._sends(timing.command_retries):
            self.link.mav.command_long_send(t.sysid, t.compid, cmd, confirmation, *p)
            confirmation += 1
            deadline = time.monotonic() + timing.command_timeout_s
            while True:
                left = deadline - time.monotonic()
                m = self._wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, max(left, 0.0)) \
                    if left > 0 else None
                if m is None:
                    break
                if m.result == mavlink.MAV_RESULT_IN_PROGRESS:
                    deadline = time.monotonic() + timing.command_timeout_s
                    continue
                if m.result == mavlink.MAV_RESULT_ACCEPTED:
                    return
                raise CommandError(f"{self.endpoint}: the vehicle refused {command_name(cmd)} with "
                                   f"{MAV_RESULT_NAMES.get(int(m.result), m.result)}")
        raise CommandError(f"{self.endpoint}: no COMMAND_ACK for {command_name(cmd)} after "
                           f"{confirmation} sends")

    def _auto_mode(self) -> tuple[float, float, float] | None:
        """DO_SET_MODE params (base mode, custom mode, custom sub mode) for AUTO/mission, as MAVSDK sends
        them: PX4 main mode 4 (AUTO) sub mode 4 (MISSION); ArduPilot AUTO is 3 on copters, 10 on planes
        and rovers. None when the autopilot is neither."""
        custom_enabled = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        if self.info.autopilot == mavlink.MAV_AUTOPILOT_PX4:
            return (custom_enabled, 4.0, 4.0)
        if self.info.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
            copter = self.info.mav_type in (2, 3, 4, 13, 14, 15)  # quad, coax, heli, hexa, octo, tri
            return (custom_enabled, 3.0 if copter else 10.0, 0.0)
        return None

    def arm_and_start(self, n_items: int) -> None:
        """Arm (MAV_CMD_COMPONENT_ARM_DISARM), then start with MAV_CMD_MISSION_START (first..last item);
        a vehicle that refuses MISSION_START as unsupported is switched to AUTO/mission with DO_SET_MODE."""
        self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        try:
            self.command(mavlink.MAV_CMD_MISSION_START, 0, max(n_items - 1, 0))
        except CommandError as e:
            mode = self._auto_mode()
            if mode is None or "UNSUPPORTED" not in str(e):
                raise
            self.command(mavlink.MAV_CMD_DO_SET_MODE, *mode)

    def close(self) -> None:
        self.link.close()
