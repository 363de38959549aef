"""Mission transfer over either transport: ``(Mission, endpoint) -> TransferResult``.

:func:`upload` is the one entry point ``tic3 upload`` and ``tic3 simulate`` use. Order on the vehicle:
geofence, rally points, mission (so a vehicle without fence support fails before anything is sent),
then the download-and-compare verification, then (only if asked) arm and start.

No half-uploaded mission is left silently: when a transfer fails after it began, the failing item type
is cleared (MISSION_CLEAR_ALL) and the error says so, or, when clearing fails too, says plainly that
the vehicle may hold a partial mission. A verification mismatch clears the mission as well.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from tic3_mav.errors import LinkError
from tic3_mav.link import verify as verify_mod
from tic3_mav.link.signing import load_signing_key
from tic3_mav.link.types import (
    MISSION_TYPE_NAMES,
    VIAS,
    FenceNotSupportedError,
    FirmwareMismatchError,
    ItemRejectedError,
    LinkLostError,
    TapFn,
    TransferProgress,
    TransferProgressFn,
    TransferResult,
    VehicleInfo,
    VerificationError,
)
from tic3_mav.link.url import Endpoint, parse_url
from tic3_mav.mission import (
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
    MAV_MISSION_TYPE_RALLY,
    Mission,
    MissionItem,
)

CAP_MISSION_FENCE = 16384
CAP_MISSION_RALLY = 32768
DEFAULT_TIMEOUT_S = 10.0


class Session(Protocol):
    """What both transports offer once connected to one autopilot."""

    endpoint: Endpoint
    info: VehicleInfo
    via: str
    retries: int
    signed: bool

    def supports(self, capability_bit: int) -> bool | None: ...
    def upload_items(self, items: tuple[MissionItem, ...], mission_type: int,
                     on_item: Callable[[int, int], None] | None = None) -> None: ...
    def download_items(self, mission_type: int) -> tuple[MissionItem, ...]: ...
    def clear(self, mission_type: int, *, retries: int | None = None) -> None: ...
    def arm_and_start(self, n_items: int) -> None: ...
    def close(self) -> None: ...


def _key(signing_key: bytes | str | Path | None) -> bytes | None:
    if signing_key is None or isinstance(signing_key, bytes):
        return signing_key
    return load_signing_key(signing_key)


def open_session(url: str | Endpoint, *, via: str = "mavsdk", sysid: int | None = None,
                 timeout_s: float = DEFAULT_TIMEOUT_S, signing_key: bytes | str | Path | None = None,
                 tap: TapFn | None = None, timing: Any = None) -> Session:
    """Connect and wait (up to ``timeout_s``) for the autopilot with system id ``sysid`` (None: any).

    ``tap`` (pymavlink transport only) sees every MAVLink message both ways; ``timing`` is a
    :class:`~tic3_mav.link.pymavlink_transport.ProtocolTiming` for the pymavlink transport.
    """
    ep = url if isinstance(url, Endpoint) else parse_url(url)
    key = _key(signing_key)
    if via == "pymavlink":
        from tic3_mav.link.pymavlink_transport import PymavlinkSession
        return PymavlinkSession(ep, expected_sysid=sysid, timeout_s=timeout_s, signing_key=key, tap=tap,
                                timing=timing)
    if via == "mavsdk":
        from tic3_mav.link.mavsdk_transport import MavsdkSession
        if tap is not None:
            raise LinkError("the raw-traffic tap needs the pymavlink transport (via='pymavlink')")
        return MavsdkSession(ep, expected_sysid=sysid, timeout_s=timeout_s, signing_key=key)
    raise LinkError(f"unknown transport {via!r} (use one of {', '.join(VIAS)})")


def _confirm_by_download(session: Session, items: tuple[MissionItem, ...], mission_type: int, *, firmware: str,
                         kind: str) -> None:
    """Every item went out but the final MISSION_ACK never came: read the items back to decide."""
    name = MISSION_TYPE_NAMES[mission_type]
    got = session.download_items(mission_type)
    diff = verify_mod.first_difference(items, got, firmware=firmware, mission_type=mission_type, kind=kind)
    if diff is not None:
        raise LinkLostError(f"{session.endpoint}: no final MISSION_ACK for the {name} upload, and the vehicle "
                            f"holds something else ({diff}).")
    getattr(session, "unconfirmed", set()).discard(mission_type)
    getattr(session, "warnings", []).append(f"no final MISSION_ACK for the {name}; confirmed by downloading it")


def _transfer(session: Session, items: tuple[MissionItem, ...], mission_type: int, *, vehicle: str,
              progress: TransferProgressFn | None, transfer_retries: int, firmware: str = "px4",
              kind_: str = "fixed_wing", clear_on_failure: bool = True) -> None:
    """Upload one item type, restarting the whole transfer after a lost link ``transfer_retries`` times;
    on failure clear that type and re-raise with what the vehicle now holds."""
    kind = MISSION_TYPE_NAMES[mission_type]
    ep = str(session.endpoint)

    def on_item(done: int, total: int) -> None:
        if progress is not None:
            progress(TransferProgress(vehicle, ep, kind, done, total))

    try:
        first: LinkLostError | None = None
        for attempt in range(transfer_retries + 1):
            try:
                session.upload_items(items, mission_type, on_item)
                if mission_type in getattr(session, "unconfirmed", ()):
                    _confirm_by_download(session, items, mission_type, firmware=firmware, kind=kind_)
                return
            except LinkLostError as e:
                first = first or e
                if attempt == transfer_retries:
                    raise LinkLostError(f"{first} Gave up after {transfer_retries + 1} attempts.") from None
                session.retries += 1
                _recover(session, first)
    except ItemRejectedError as e:
        if mission_type == MAV_MISSION_TYPE_FENCE and e.result.endswith("UNSUPPORTED"):
            raise FenceNotSupportedError(
                f"{ep}: the vehicle does not support geofence upload ({e.result} for the fence); "
                "no mission was uploaded. Use --no-fence to upload without it (and set a fence up on the "
                "vehicle another way), or update the firmware.") from None
        if mission_type == MAV_MISSION_TYPE_MISSION and e.seq is None and e.result.endswith("NO_SPACE"):
            # The autopilot refused the MISSION_COUNT itself (ArduPilot MissionItemProtocol::handle_mission_count,
            # PX4 MavlinkMissionManager): nothing was sent, nothing is stored.
            raise ItemRejectedError(
                f"{ep}: the vehicle has no room for this mission's {len(items)} items (MISSION_ACK "
                f"{e.result}); nothing was stored. Re-plan or re-export with [mission] max_items set to its "
                "capacity (ArduCopter on 16 KiB boards: 650, ArduPlane/Rover 655, PX4 500)", result=e.result,
                seq=None, command=None) from None
        raise ItemRejectedError(f"{e}. {_after_failure(session, mission_type, clear_on_failure)}", result=e.result,
                                seq=e.seq, command=e.command) from None
    except LinkError as e:
        raise type(e)(f"{e} {_after_failure(session, mission_type, clear_on_failure)}") from None


def _after_failure(session: Session, mission_type: int, clear: bool) -> str:
    if clear:
        return _cleanup(session, mission_type)
    kind = MISSION_TYPE_NAMES[mission_type]
    return f"Nothing was cleared: the vehicle may hold a partial {kind} (in flight: upload the previous one again)."



def _recover(session: Session, cause: LinkLostError) -> None:
    """Reconnect a connection the vehicle closed (TCP), so the next attempt has a link to run on."""
    recover = getattr(session, "recover", None)
    if recover is None:
        return
    try:
        recover()
    except LinkError as e:
        raise LinkLostError(f"{cause} Reconnecting failed: {e}") from None


def _download(session: Session, mission_type: int, transfer_retries: int) -> tuple[MissionItem, ...]:
    """Download one item type, restarting after a lost link ``transfer_retries`` times."""
    for attempt in range(transfer_retries + 1):
        try:
            return session.download_items(mission_type)
        except LinkLostError as e:
            if attempt == transfer_retries:
                raise LinkLostError(f"{e} (verification download; gave up after {attempt + 1} attempts; the "
                                    "uploaded items were accepted by the vehicle but could not be read back)") \
                    from None
            session.retries += 1
            _recover(session, e)
    raise AssertionError("unreachable")  # pragma: no cover


def _cleanup(session: Session, mission_type: int) -> str:
    kind = MISSION_TYPE_NAMES[mission_type]
    try:
        recover = getattr(session, "recover", None)
        if recover is not None:
            recover()
        session.clear(mission_type, retries=1)
    except LinkError as e:
        return (f"The vehicle may hold a partial {kind}: clearing it failed ({e}). Clear it (e.g. in "
                "QGroundControl) or upload again before flying.")
    return f"The partial {kind} was cleared from the vehicle."


def _progress(progress: TransferProgressFn | None, vehicle: str, ep: str, stage: str, done: int, total: int) -> None:
    if progress is not None:
        progress(TransferProgress(vehicle, ep, stage, done, total))


def upload(mission: Mission, url: str | Endpoint, *, via: str = "mavsdk", timeout_s: float = DEFAULT_TIMEOUT_S,
           verify: bool = True, sysid: int | None = None, signing_key: bytes | str | Path | None = None,
           progress: TransferProgressFn | None = None, tap: TapFn | None = None, fence: bool = True,
           rally: bool = True, start: bool = False, timing: Any = None,
           transfer_retries: int = 2, force_firmware: bool = False, clear_on_failure: bool = True) -> TransferResult:
    """Upload ``mission`` (and its geofence and rally points) to the vehicle at ``url``.

    ``sysid`` overrides ``mission.sysid`` as the system id the vehicle must have. ``verify`` downloads
    everything back and compares item by item (see :mod:`tic3_mav.link.verify`); a difference raises
    :class:`VerificationError` (the mission is cleared). ``start`` arms and starts the mission after a
    successful verification. ``signing_key`` is 32 raw bytes or a key file path (pymavlink only).
    A vehicle whose HEARTBEAT names another firmware than ``mission.firmware`` (ArduPilot 3, PX4 12) is
    refused before anything is sent (:class:`FirmwareMismatchError`) unless ``force_firmware``.
    ``clear_on_failure=False`` (a vehicle flying its mission: clearing would stop it) leaves whatever a failed
    transfer left on the vehicle and says so; the caller uploads the previous mission again.
    Raises a :class:`LinkError` subclass with a message naming the endpoint on every failure.
    """
    t0 = time.monotonic()
    ep = url if isinstance(url, Endpoint) else parse_url(url)
    if not mission.items:
        raise LinkError(f"{mission.vehicle}: the mission has no items; nothing to upload")
    expected = mission.sysid if sysid is None else sysid
    fence_items = mission.fence_items() if fence else ()
    rally_items = mission.rally_items() if rally else ()
    name = mission.vehicle
    session = open_session(ep, via=via, sysid=expected, timeout_s=timeout_s, signing_key=signing_key, tap=tap,
                           timing=timing)
    try:
        wrong = firmware_mismatch(mission, session.info.autopilot)
        if wrong and not force_firmware:
            raise FirmwareMismatchError(f"{ep}: {wrong}")
        if fence_items and session.supports(CAP_MISSION_FENCE) is False:
            raise FenceNotSupportedError(
                f"{ep}: the vehicle does not support geofences (its AUTOPILOT_VERSION lacks "
                "MAV_PROTOCOL_CAPABILITY_MISSION_FENCE); nothing was uploaded. Use --no-fence to upload "
                "without it.")
        if rally_items and session.supports(CAP_MISSION_RALLY) is False:
            raise LinkError(f"{ep}: the vehicle does not support rally points (no "
                            "MAV_PROTOCOL_CAPABILITY_MISSION_RALLY); nothing was uploaded. Use --no-rally.")
        t_up = time.monotonic()
        stages = [(fence_items, MAV_MISSION_TYPE_FENCE), (rally_items, MAV_MISSION_TYPE_RALLY),
                  (mission.items, MAV_MISSION_TYPE_MISSION)]
        for items, mtype in stages:
            if items:
                _transfer(session, items, mtype, vehicle=name, progress=progress,
                          transfer_retries=transfer_retries, firmware=mission.firmware, kind_=mission.kind,
                          clear_on_failure=clear_on_failure)
        upload_s = time.monotonic() - t_up
        verified: bool | None = None
        note = ""
        if verify:
            note = verify_mod.verify_note(mission.firmware, len(mission.items))
            total = sum(1 for items, _ in stages if items)
            for k, (items, mtype) in enumerate((s for s in stages if s[0]), start=1):
                got = _download(session, mtype, transfer_retries)
                diff = verify_mod.first_difference(items, got, firmware=mission.firmware, mission_type=mtype,
                                                   kind=mission.kind)
                _progress(progress, name, str(ep), "verify", k, total)
                if diff is not None:
                    cleaned = _after_failure(session, MAV_MISSION_TYPE_MISSION, clear_on_failure)
                    res = _result(mission, ep, session, fence_items, rally_items, False, t0, upload_s, note, diff)
                    raise VerificationError(f"{ep}: verification failed: {diff}. {cleaned}", result=res)
            verified = True
        started = False
        if start:
            _progress(progress, name, str(ep), "start", 0, 1)
            session.arm_and_start(len(mission.items))
            started = True
            _progress(progress, name, str(ep), "start", 1, 1)
        return _result(mission, ep, session, fence_items, rally_items, verified, t0, upload_s, note, None,
                       started=started)
    finally:
        session.close()


_FIRMWARE_NAME = {"ardupilot": "ArduPilot", "px4": "PX4"}
_FIRMWARE_OF_AUTOPILOT = {3: "ardupilot", 12: "px4"}


def firmware_mismatch(mission: Mission, autopilot: int | None) -> str | None:
    """Why ``mission`` does not fit a vehicle whose HEARTBEAT says MAV_AUTOPILOT ``autopilot`` (None: it fits
    or the vehicle did not say): ArduPilot and PX4 missions differ (home item at seq 0, frames, commands)."""
    fw = _FIRMWARE_OF_AUTOPILOT.get(autopilot) if autopilot is not None else None
    if fw is None or fw == mission.firmware:
        return None
    layout = ("with the home position at seq 0" if mission.firmware == "ardupilot" else
              "without a home item at seq 0")
    return (f"the vehicle runs {_FIRMWARE_NAME[fw]} (HEARTBEAT autopilot {autopilot}), but {mission.vehicle}'s "
            f"mission was exported for {_FIRMWARE_NAME.get(mission.firmware, mission.firmware)} ({layout}); "
            f"nothing was uploaded. Re-export it for this vehicle: tic3 export DIR --format plan --firmware {fw} "
            f"(or set [mission] firmware = \"{fw}\" in the scenario), or pass --force to upload it as it is.")


def _result(mission: Mission, ep: Endpoint, session: Session, fence_items: tuple[MissionItem, ...],
            rally_items: tuple[MissionItem, ...], verified: bool | None, t0: float, upload_s: float, note: str,
            diff: str | None, *, started: bool = False) -> TransferResult:
    return TransferResult(vehicle=mission.vehicle, endpoint=str(ep), via=session.via, sysid=session.info.sysid,
                          mission_items=len(mission.items), fence_items=len(fence_items),
                          rally_items=len(rally_items), verified=verified, elapsed_s=time.monotonic() - t0,
                          upload_s=upload_s, verify_note=note, difference=diff, started=started,
                          retries=session.retries, signed=session.signed,
                          warnings=tuple(getattr(session, "warnings", ())))


@dataclass(frozen=True)
class Downloaded:
    """What a vehicle holds: its identity and the items of each type (empty when it holds none)."""

    endpoint: str
    info: VehicleInfo
    mission: tuple[MissionItem, ...]
    fence: tuple[MissionItem, ...]
    rally: tuple[MissionItem, ...]


def download(url: str | Endpoint, *, via: str = "mavsdk", sysid: int | None = None,
             timeout_s: float = DEFAULT_TIMEOUT_S, signing_key: bytes | str | Path | None = None,
             tap: TapFn | None = None, timing: Any = None, fence: bool = True, rally: bool = True) -> Downloaded:
    """Download the mission (and fence and rally points) from the vehicle at ``url``."""
    ep = url if isinstance(url, Endpoint) else parse_url(url)
    s = open_session(ep, via=via, sysid=sysid, timeout_s=timeout_s, signing_key=signing_key, tap=tap,
                     timing=timing)
    try:
        mission = s.download_items(MAV_MISSION_TYPE_MISSION)
        fence_items = _optional(s, MAV_MISSION_TYPE_FENCE) if fence else ()
        rally_items = _optional(s, MAV_MISSION_TYPE_RALLY) if rally else ()
        return Downloaded(str(ep), s.info, mission, fence_items, rally_items)
    finally:
        s.close()


def _optional(s: Session, mission_type: int) -> tuple[MissionItem, ...]:
    try:
        return s.download_items(mission_type)
    except ItemRejectedError:
        return ()  # the vehicle does not keep this type


def verify(mission: Mission, url: str | Endpoint, *, via: str = "mavsdk", sysid: int | None = None,
           timeout_s: float = DEFAULT_TIMEOUT_S, signing_key: bytes | str | Path | None = None,
           tap: TapFn | None = None, timing: Any = None, fence: bool = True, rally: bool = True) -> TransferResult:
    """Download from the vehicle and compare with ``mission``; nothing is uploaded or cleared.

    Returns a result with ``verified`` True/False and ``difference`` the first difference found.
    """
    t0 = time.monotonic()
    ep = url if isinstance(url, Endpoint) else parse_url(url)
    expected = mission.sysid if sysid is None else sysid
    fence_items = mission.fence_items() if fence else ()
    rally_items = mission.rally_items() if rally else ()
    s = open_session(ep, via=via, sysid=expected, timeout_s=timeout_s, signing_key=signing_key, tap=tap,
                     timing=timing)
    try:
        diff = None
        for items, mtype in ((mission.items, MAV_MISSION_TYPE_MISSION), (fence_items, MAV_MISSION_TYPE_FENCE),
                             (rally_items, MAV_MISSION_TYPE_RALLY)):
            if not items and mtype != MAV_MISSION_TYPE_MISSION:
                continue
            diff = verify_mod.first_difference(items, s.download_items(mtype), firmware=mission.firmware,
                                               mission_type=mtype, kind=mission.kind)
            if diff is not None:
                break
        note = verify_mod.verify_note(mission.firmware, len(mission.items))
        return _result(mission, ep, s, fence_items, rally_items, diff is None, t0, 0.0, note, diff)
    finally:
        s.close()


def start(url: str | Endpoint, *, via: str = "mavsdk", sysid: int | None = None,
          timeout_s: float = DEFAULT_TIMEOUT_S, signing_key: bytes | str | Path | None = None,
          tap: TapFn | None = None, timing: Any = None) -> int:
    """Arm the vehicle and start the mission it holds; returns the number of mission items.

    Refuses (LinkError) when the vehicle holds no mission.
    """
    ep = url if isinstance(url, Endpoint) else parse_url(url)
    s = open_session(ep, via=via, sysid=sysid, timeout_s=timeout_s, signing_key=signing_key, tap=tap,
                     timing=timing)
    try:
        items = s.download_items(MAV_MISSION_TYPE_MISSION)
        if not items:
            raise LinkError(f"{ep}: the vehicle holds no mission; nothing to start")
        s.arm_and_start(len(items))
        return len(items)
    finally:
        s.close()


def clear(url: str | Endpoint, *, via: str = "mavsdk", sysid: int | None = None,
          timeout_s: float = DEFAULT_TIMEOUT_S, signing_key: bytes | str | Path | None = None,
          mission_types: tuple[int, ...] = (MAV_MISSION_TYPE_MISSION,), timing: Any = None) -> None:
    """Clear the given item types on the vehicle."""
    s = open_session(url, via=via, sysid=sysid, timeout_s=timeout_s, signing_key=signing_key, timing=timing)
    try:
        for t in mission_types:
            s.clear(t)
    finally:
        s.close()
