"""Values and errors shared by both transports: results, progress, tap hook, the LinkError family."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

from tic3_mav.errors import LinkError
from tic3_mav.mission import MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_MISSION, MAV_MISSION_TYPE_RALLY

Via = Literal["mavsdk", "pymavlink"]
VIAS: tuple[str, ...] = ("mavsdk", "pymavlink")

MISSION_TYPE_NAMES = {MAV_MISSION_TYPE_MISSION: "mission", MAV_MISSION_TYPE_FENCE: "fence",
                      MAV_MISSION_TYPE_RALLY: "rally"}

#: MAV_MISSION_RESULT names (common.xml), for messages a user can look up.
MAV_MISSION_RESULT_NAMES = {
    0: "MAV_MISSION_ACCEPTED", 1: "MAV_MISSION_ERROR", 2: "MAV_MISSION_UNSUPPORTED_FRAME",
    3: "MAV_MISSION_UNSUPPORTED", 4: "MAV_MISSION_NO_SPACE", 5: "MAV_MISSION_INVALID",
    6: "MAV_MISSION_INVALID_PARAM1", 7: "MAV_MISSION_INVALID_PARAM2", 8: "MAV_MISSION_INVALID_PARAM3",
    9: "MAV_MISSION_INVALID_PARAM4", 10: "MAV_MISSION_INVALID_PARAM5_X", 11: "MAV_MISSION_INVALID_PARAM6_Y",
    12: "MAV_MISSION_INVALID_PARAM7", 13: "MAV_MISSION_INVALID_SEQUENCE", 14: "MAV_MISSION_DENIED",
    15: "MAV_MISSION_OPERATION_CANCELLED",
}

#: MAV_RESULT names for COMMAND_ACK.
MAV_RESULT_NAMES = {0: "MAV_RESULT_ACCEPTED", 1: "MAV_RESULT_TEMPORARILY_REJECTED", 2: "MAV_RESULT_DENIED",
                    3: "MAV_RESULT_UNSUPPORTED", 4: "MAV_RESULT_FAILED", 5: "MAV_RESULT_IN_PROGRESS",
                    6: "MAV_RESULT_CANCELLED", 7: "MAV_RESULT_COMMAND_LONG_ONLY",
                    8: "MAV_RESULT_COMMAND_INT_ONLY", 9: "MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME"}


def mission_result_name(code: int) -> str:
    return MAV_MISSION_RESULT_NAMES.get(int(code), f"MAV_MISSION_RESULT {int(code)}")


# ---- errors (all LinkError, so the CLI prints them without a traceback and exits 1) ----------------------

class NoHeartbeatError(LinkError):
    """No autopilot heartbeat on the endpoint within the timeout."""


class SysidMismatchError(LinkError):
    """Autopilots answered, but none with the system id the plan names (``heard``: their system ids)."""

    def __init__(self, message: str, *, heard: tuple[int, ...] = (), expected: int | None = None) -> None:
        super().__init__(message)
        self.heard = tuple(heard)
        self.expected = expected


class FirmwareMismatchError(LinkError):
    """The vehicle's HEARTBEAT names another autopilot firmware than the mission was exported for: the
    mission is wrong input for this vehicle (exit 2), nothing was uploaded."""

    exit_code = 2


class ItemRejectedError(LinkError):
    """The vehicle answered an upload with an error MISSION_ACK."""

    def __init__(self, message: str, *, result: str, seq: int | None, command: int | None) -> None:
        super().__init__(message)
        self.result = result
        self.seq = seq
        self.command = command


class LinkLostError(LinkError):
    """The link went quiet (or closed) mid-transfer, after the protocol's retries."""


class FenceNotSupportedError(LinkError):
    """The vehicle does not accept geofence (mission_type FENCE) uploads."""


class SigningError(LinkError):
    """Signing was asked for where it cannot work (e.g. MAVSDK transport)."""


class VerificationError(LinkError):
    """The mission downloaded back differs from the one uploaded."""

    def __init__(self, message: str, *, result: TransferResult | None = None) -> None:
        super().__init__(message)
        self.result = result


class CommandError(LinkError):
    """A command (arm, mission start) was refused or never acknowledged."""


# ---- values ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class TransferProgress:
    """One progress report: ``stage`` is mission | fence | rally | verify | start; ``done``/``total`` items."""

    vehicle: str
    endpoint: str
    stage: str
    done: int
    total: int


TransferProgressFn = Callable[[TransferProgress], None]

#: Raw-traffic tap of the pymavlink transport: ``tap(direction, msg, t)`` with direction ``"tx"`` (we sent)
#: or ``"rx"`` (we received), ``msg`` the pymavlink ``MAVLink_message`` (``get_msgbuf()`` is the wire bytes
#: as sent/received, signature included), ``t`` wall-clock seconds since the Unix epoch (``time.time()``).
TapFn = Callable[[str, Any, float], None]


@dataclass(frozen=True)
class VehicleInfo:
    """What the endpoint told us about the autopilot we talk to."""

    sysid: int
    compid: int
    mav_type: int | None = None
    autopilot: int | None = None
    capabilities: int | None = None  # AUTOPILOT_VERSION.capabilities, when it answered


@dataclass(frozen=True)
class TransferResult:
    """The outcome of one vehicle's upload (or download/verify) over one endpoint.

    ``verified`` is None when verification was not asked for; ``verify_note`` says what was not compared
    and why (ArduPilot's home at seq 0); ``difference`` the first difference found (None when identical).
    ``elapsed_s`` is wall time from opening the link to the end, ``upload_s`` the item transfers alone.
    """

    vehicle: str
    endpoint: str
    via: str
    sysid: int
    mission_items: int
    fence_items: int
    rally_items: int
    verified: bool | None
    elapsed_s: float
    upload_s: float = 0.0
    verify_note: str = ""
    difference: str | None = None
    started: bool = False
    retries: int = 0
    signed: bool = False
    warnings: tuple[str, ...] = field(default_factory=tuple)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["warnings"] = list(self.warnings)
        return d
