"""Compare what a vehicle holds with what was uploaded, item by item (pure; no I/O).

Rules, chosen so that a mission the vehicle will fly as planned compares equal and any real change
is reported:

* ``seq``, ``command``, ``autocontinue``, ``mission_type``, ``x``/``y`` (1e-7 deg) exactly; params and
  ``z`` within float32 rounding (:meth:`MissionItem.first_difference`); NaN equals NaN.
* ``current`` is not compared: the vehicle reports its own current item.
* Frames are compared modulo MAVLink's ``_INT`` aliases (0≡5, 3≡6, 10≡11): PX4 may report the alias.
* ArduPilot keeps less than it is sent (``AP_Mission::mission_cmd_to_mavlink_int``): seq 0 is the
  home position, which the vehicle overwrites with its own (only its presence is checked); altitudes
  are stored in centimetres; only some params are stored per command, some as integers (a plane's
  waypoint acceptance radius is one byte), the rest come back 0; ``autocontinue`` comes back 1 and
  commands without a position come back without their frame. For ArduPilot the comparison covers
  command, position (x/y exact, z to 1 cm), the frame's altitude reference, and the params ArduPilot
  stores (to 1 for the integer ones; NAV_LOITER_TURNS exactly against what AP_Mission stores of the sent
  params, :func:`tic3_mav.mission.ardupilot_loiter_turns_stored`); commands not in the table below are compared
  in full.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

from tic3_mav.link.types import MISSION_TYPE_NAMES
from tic3_mav.mission import (
    MAV_CMD_NAV_LOITER_TURNS,
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
    MAV_MISSION_TYPE_RALLY,
    MissionItem,
    ardupilot_loiter_turns_stored,
)

_FRAME_ALIAS = {5: 0, 6: 3, 11: 10}

ARDUPILOT_HOME_NOTE = ("seq 0 (home) not compared: ArduPilot replaces the uploaded home with its own "
                       "home position")
ARDUPILOT_FIELDS_NOTE = ("ArduPilot stores only some item fields: compared command, position (altitude to "
                         "1 cm), altitude frame and the params it keeps")

#: ArduPilot: the params it stores per command, as (param number, tolerance); tolerance 1.0 for the
#: ones kept as integers. "plane" applies to fixed wings, "other" to copters and rovers.
_AP_PARAMS: dict[int, dict[str, tuple[tuple[int, float], ...]]] = {
    16: {"plane": ((2, 1.0), (3, 1.0)), "other": ((1, 1.0),)},   # NAV_WAYPOINT
    17: {"any": ((3, 1.0),)},                                   # NAV_LOITER_UNLIM: radius (signed)
    18: {"any": ((1, 1.0), (3, 1.0), (4, 0.0))},                 # NAV_LOITER_TURNS (exactly, below)
    19: {"any": ((1, 1.0),)},                                   # NAV_LOITER_TIME: p3 only its sign
    20: {"any": ()},                                            # NAV_RETURN_TO_LAUNCH
    21: {"any": ((1, 1.0),)},                                   # NAV_LAND
    22: {"any": ((1, 1.0),)},                                   # NAV_TAKEOFF
    31: {"any": ((2, 1.0), (4, 0.0))},                          # NAV_LOITER_TO_ALT
    177: {"any": ((1, 0.0), (2, 0.0))},                         # DO_JUMP
    178: {"any": ((1, 0.0), (2, 1e-4), (3, 1.0))},              # DO_CHANGE_SPEED
    189: {"any": ()},                                           # DO_LAND_START
    206: {"any": ((1, 1e-4),)},                                 # DO_SET_CAM_TRIGG_DIST
}
#: ArduPilot commands stored with a location (AP_Mission::stored_in_location, the ones tic3 emits). Not
#: NAV_RETURN_TO_LAUNCH (20): ArduPilot 4.5 stores no location for it and returns it with frame 0 and x = y = z = 0
#: whatever was sent (measured on ArduPlane SITL: an uploaded frame 2 came back as frame 0).
_AP_LOCATION_COMMANDS = frozenset({16, 17, 18, 19, 21, 22, 31, 82, 189})


def _normal(item: MissionItem) -> MissionItem:
    return replace(item, frame=_FRAME_ALIAS.get(item.frame, item.frame), current=0)


def _param(item: MissionItem, k: int) -> float:
    v = float(getattr(item, f"param{k}"))
    return 0.0 if math.isnan(v) else v  # ArduPilot returns 0 for NaN ("use default")


def _ardupilot_difference(e: MissionItem, a: MissionItem, kind: str, mission_type: int) -> str | None:
    """First difference in the fields ArduPilot keeps (see the module docstring), or None."""
    if e.command != a.command:
        return f"command: {e.command} != {a.command}"
    if mission_type == MAV_MISSION_TYPE_FENCE:
        checks: list[tuple[str, float, float, float]] = [("param1", e.param1, a.param1, 0.0)]
        positional = True
    elif mission_type == MAV_MISSION_TYPE_RALLY:
        checks, positional = [], True
    else:
        table = _AP_PARAMS.get(e.command)
        if table is None:
            return _normal(e).first_difference(_normal(a), ignore_current=True)
        params = table.get("any") or table.get("plane" if kind == "fixed_wing" else "other", ())
        checks = [(f"param{k}", _param(e, k), _param(a, k), tol) for k, tol in params]
        if e.command == 19 and (_param(e, 3) < 0) != (_param(a, 3) < 0):
            return f"param3 (loiter direction): {e.param3} != {a.param3}"
        positional = e.command in _AP_LOCATION_COMMANDS
    if positional:
        if (e.x, e.y) != (a.x, a.y):
            return f"x, y: {e.x}, {e.y} != {a.x}, {a.y}"
        if mission_type != MAV_MISSION_TYPE_FENCE:
            if not math.isclose(float(e.z), float(a.z), abs_tol=0.0105):
                return f"z: {e.z} != {a.z}"
            ef, af = _FRAME_ALIAS.get(e.frame, e.frame), _FRAME_ALIAS.get(a.frame, a.frame)
            if ef != af:
                return f"frame: {e.frame} != {a.frame}"
    if e.command == MAV_CMD_NAV_LOITER_TURNS and mission_type == MAV_MISSION_TYPE_MISSION:
        # NAV_LOITER_TURNS: turns, radius and exit packed in p1 and two flag bits (a radius over 255 m / 10): the
        # stored value of what was sent, exactly (1752.4 comes back as 1750 on ArduPlane SITL; tic3's own
        # missions send storable values, ardupilot_loiter_turns_radius_m, so they come back unchanged)
        stored = ardupilot_loiter_turns_stored(_param(e, 1), _param(e, 3), _param(e, 4))
        checks = [(f"param{k}", s, _param(a, k), 0.0) for k, s in zip((1, 3, 4), stored, strict=True)]
    for name, ev, av, tol in checks:
        limit = tol if tol >= 1.0 else max(tol, 1e-4)  # integer-stored params may lose their fraction
        if abs(ev - av) >= limit and not math.isclose(ev, av, rel_tol=1e-6):
            return f"{name}: {ev} != {av}"
    return None


def first_difference(expected: Sequence[MissionItem], actual: Sequence[MissionItem], *,
                     firmware: str, mission_type: int = MAV_MISSION_TYPE_MISSION,
                     kind: str = "fixed_wing") -> str | None:
    """The first difference between the uploaded ``expected`` and the downloaded ``actual`` items, as a
    sentence naming the mission type, seq, command and field; None when they agree. ``kind`` (the
    vehicle kind) matters for ArduPilot, which stores a plane's waypoint params differently."""
    name = MISSION_TYPE_NAMES.get(mission_type, str(mission_type))
    if len(expected) != len(actual):
        return f"{name}: the vehicle holds {len(actual)} items, {len(expected)} were uploaded"
    ardupilot = firmware == "ardupilot"
    skip_home = ardupilot and mission_type == MAV_MISSION_TYPE_MISSION
    for i, (e, a) in enumerate(zip(expected, actual, strict=True)):
        if a.seq != e.seq:
            return f"{name} item {i}: seq {a.seq} != {e.seq}"
        if skip_home and i == 0:
            continue
        if ardupilot:
            diff = _ardupilot_difference(e, a, kind, mission_type)
        else:
            diff = _normal(e).first_difference(_normal(a), ignore_current=True)
        if diff is not None:
            return f"{name} seq {e.seq} (command {e.command}): {diff}"
    return None


def verify_note(firmware: str, n_mission_items: int) -> str:
    """What :func:`first_difference` left out for this firmware (empty when everything was compared)."""
    if firmware == "ardupilot" and n_mission_items > 0:
        return f"{ARDUPILOT_HOME_NOTE}; {ARDUPILOT_FIELDS_NOTE}"
    return ""
