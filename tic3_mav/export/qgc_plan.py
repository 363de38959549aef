"""QGroundControl ``.plan`` files (JSON): write a Mission as QGroundControl itself would, and read one back.

Structure (QGC plan format v1, mission v2, geoFence v2, rallyPoints v2): every item is a ``SimpleItem``
with ``params`` of 7 (p1..p4, lat, lon, alt), ``null`` for NaN, ``autoContinue`` a JSON boolean,
``doJumpId`` 1-based. The ArduPilot home item (seq 0) is not an item of the file: it is the
``plannedHomePosition``, which ArduPilot-aware readers (QGC, MAVSDK) turn back into seq 0.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from tic3_mav.checks import is_finite_number, loads_strict_json
from tic3_mav.errors import ExportError
from tic3_mav.fileio import write_text_atomic
from tic3_mav.mission import (
    MAV_AUTOPILOT_FOR_FIRMWARE,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT,
    MAV_FRAME_MISSION,
    FencePolygon,
    Mission,
    MissionItem,
    RallyPoint,
    deg_to_e7,
)

#: QGC's AltitudeMode per MAV_FRAME of a positional item (1 relative, 2 absolute, 4 terrain frame).
ALTITUDE_MODE_FOR_FRAME = {MAV_FRAME_GLOBAL_RELATIVE_ALT: 1, MAV_FRAME_GLOBAL: 2, MAV_FRAME_GLOBAL_TERRAIN_ALT: 4}
_FIRMWARE_FOR_AUTOPILOT = {v: k for k, v in MAV_AUTOPILOT_FOR_FIRMWARE.items()}
_KIND_FOR_TYPE = {1: "fixed_wing", 2: "multirotor", 13: "multirotor", 14: "multirotor", 10: "surface", 11: "surface"}


def _num(v: float) -> float | int | None:
    """A JSON number for a param: null for NaN, integers without a fraction written as integers."""
    f = float(v)
    if math.isnan(f):
        return None
    if math.isinf(f):
        raise ExportError(f"cannot write an infinite mission parameter ({f})")
    return int(f) if f.is_integer() and abs(f) < 2**53 else f


def _coord(e7: int) -> float:
    """1e-7 degree integer -> degrees, rounded to 1e-7 (so a reader rounding back gets the same integer)."""
    return round(e7 * 1e-7, 7)


def _simple_item(it: MissionItem, jump_id: int) -> dict[str, Any]:
    d: dict[str, Any] = {}
    positional = it.frame != MAV_FRAME_MISSION
    if positional:
        d["AMSLAltAboveTerrain"] = None
        d["Altitude"] = _num(it.z)
        d["AltitudeMode"] = ALTITUDE_MODE_FOR_FRAME.get(it.frame, 1)
    d["autoContinue"] = bool(it.autocontinue)
    d["command"] = int(it.command)
    d["doJumpId"] = jump_id
    d["frame"] = int(it.frame)
    d["params"] = [_num(it.param1), _num(it.param2), _num(it.param3), _num(it.param4),
                   _coord(it.x) if positional else 0, _coord(it.y) if positional else 0,
                   _num(it.z) if positional else 0]
    d["type"] = "SimpleItem"
    return d


def plan_items(mission: Mission) -> list[MissionItem]:
    """The mission items that go into the file's ``items`` (without the ArduPilot home at seq 0)."""
    items = list(mission.items)
    if mission.extras.get("has_home_item", mission.firmware == "ardupilot") and items and items[0].seq == 0 \
            and items[0].command == MAV_CMD_NAV_WAYPOINT and items[0].frame == MAV_FRAME_GLOBAL:
        items = items[1:]
    return items


def to_plan_dict(mission: Mission) -> dict[str, Any]:
    """The ``.plan`` document of a mission, as a JSON-ready dict (keys in QGC's order)."""
    items = plan_items(mission)
    frames = {it.frame for it in items if it.frame != MAV_FRAME_MISSION}
    global_mode = ALTITUDE_MODE_FOR_FRAME.get(frames.pop(), 1) if len(frames) == 1 else (0 if frames else 1)
    return {
        "fileType": "Plan",
        "geoFence": {
            "circles": [],
            "polygons": [{"inclusion": bool(p.inclusion),
                          "polygon": [[round(lat, 7), round(lon, 7)] for lat, lon in p.vertices_latlon],
                          "version": 1} for p in mission.fence],
            "version": 2,
        },
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": _num(mission.cruise_speed_m_s),
            "firmwareType": mission.mav_autopilot,
            "globalPlanAltitudeMode": global_mode,
            "hoverSpeed": _num(mission.hover_speed_m_s),
            "items": [_simple_item(it, k + 1) for k, it in enumerate(items)],
            "plannedHomePosition": [round(mission.home_lat_deg, 7), round(mission.home_lon_deg, 7),
                                    _num(mission.home_alt_amsl_m)],
            "vehicleType": mission.mav_type,
            "version": 2,
        },
        "rallyPoints": {
            "points": [[round(p.lat_deg, 7), round(p.lon_deg, 7), _num(p.alt_m)] for p in mission.rally],
            "version": 2,
        },
        "version": 1,
    }


def plan_text(mission: Mission) -> str:
    """The ``.plan`` file text: strict JSON (no NaN), 4-space indent as QGC writes, LF line endings."""
    return json.dumps(to_plan_dict(mission), indent=4, allow_nan=False) + "\n"


def write_plan(path: str | Path, mission: Mission) -> Path:
    """Write ``mission`` as a QGroundControl ``.plan`` file, atomically."""
    return write_text_atomic(path, plan_text(mission))


# -------------------------------------------------------------------------------------------- reading


def _param(v: Any) -> float:
    """A param as a float: null -> NaN (unset); anything but a finite JSON number is refused (ValueError)."""
    if v is None:
        return math.nan
    if not is_finite_number(v):
        raise ValueError(f"not a finite number: {v!r}")
    return float(v)


def _lat_lon(lat: float, lon: float) -> bool:
    return -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0


def _int_field(v: Any, lo: int, hi: int) -> int:
    """An integer JSON field (a float with no fraction accepted) in lo..hi, else ValueError."""
    if not is_finite_number(v) or v != int(v) or not lo <= int(v) <= hi:
        raise ValueError(v)
    return int(v)


#: Commands whose latitude/longitude must be given (0 would be a real place): waypoint and loiters.
_NEEDS_POSITION = frozenset({16, 17, 18, 19, 31})


def read_plan_text(text: str, *, vehicle: str, sysid: int = 1, kind: str | None = None,
                   firmware: str | None = None, source: str = "<plan>") -> Mission:
    """A Mission from ``.plan`` text (SimpleItems only). For ArduPilot the planned home becomes item 0,
    as ArduPilot and MAVSDK do; the first item after home gets current = 1. Raises ExportError."""
    try:
        doc = loads_strict_json(text)
    except ValueError as e:
        raise ExportError(f"{source}: not valid JSON ({e})") from None
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise ExportError(f"{source}: not a QGroundControl plan (fileType is not 'Plan')")
    m = doc.get("mission")
    if not isinstance(m, dict) or not isinstance(m.get("items"), list):
        raise ExportError(f"{source}: no 'mission.items' list")
    try:
        fw = firmware or _FIRMWARE_FOR_AUTOPILOT.get(_int_field(m.get("firmwareType", 3), 0, 255), "ardupilot")
        kd = kind or _KIND_FOR_TYPE.get(_int_field(m.get("vehicleType", 2), 0, 255), "multirotor")
    except (TypeError, ValueError):
        raise ExportError(f"{source}: mission.firmwareType and mission.vehicleType must be integers") from None
    home = m.get("plannedHomePosition") or [0.0, 0.0, 0.0]
    try:
        if not (isinstance(home, list) and len(home) == 3):
            raise TypeError
        home_lat, home_lon, home_alt = (_param(home[0]), _param(home[1]), _param(home[2]))
        if not _lat_lon(home_lat, home_lon):
            raise ValueError
    except (TypeError, ValueError):
        raise ExportError(f"{source}: mission.plannedHomePosition must be [lat, lon, alt] numbers "
                          f"(latitude -90..90, longitude -180..180), got {home!r}"[:300]) from None
    speeds = {}
    for key, default in (("cruiseSpeed", 0.0), ("hoverSpeed", 5.0)):
        v = m.get(key)
        if v is not None and not (is_finite_number(v) and 0 <= v <= 1000):
            raise ExportError(f"{source}: mission.{key} must be a number of m/s between 0 and 1000, got {v!r}"[:300])
        speeds[key] = float(v or default)
    items: list[MissionItem] = []
    if fw == "ardupilot":
        items.append(MissionItem(0, MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0,
                                 deg_to_e7(home_lat), deg_to_e7(home_lon), 0.0 if math.isnan(home_alt) else home_alt))
    first = len(items)
    for k, it in enumerate(m["items"]):
        if not isinstance(it, dict) or it.get("type") != "SimpleItem":
            raise ExportError(f"{source}: mission.items[{k}] is not a SimpleItem (complex items are not supported)")
        p = it.get("params")
        if not isinstance(p, list) or len(p) != 7:
            raise ExportError(f"{source}: mission.items[{k}].params must be a list of 7 numbers")
        seq = len(items)
        where = f"{source}: mission.items[{k}]"
        missing = [key for key in ("frame", "command", "autoContinue") if key not in it]
        if missing:
            raise ExportError(f"{where} has no {', '.join(repr(x) for x in missing)}")
        if not isinstance(it["autoContinue"], bool):
            raise ExportError(f"{where}.autoContinue must be true or false (a JSON boolean), got "
                              f"{it['autoContinue']!r}: MAVSDK and QGroundControl read 1 as false and stop there")
        try:
            frame, command = _int_field(it["frame"], 0, 255), _int_field(it["command"], 0, 65535)
            params = [_param(x) for x in p]
        except (TypeError, ValueError):
            raise ExportError(f"{where}: frame (0..255) and command (0..65535) must be integers, params finite "
                              "numbers or null") from None
        lat, lon = params[4], params[5]
        if command in _NEEDS_POSITION and not (math.isnan(lat) or math.isnan(lon)) and not _lat_lon(lat, lon):
            raise ExportError(f"{where} (command {command}) has latitude {lat:g}, longitude {lon:g}: outside "
                              "-90..90 / -180..180")
        if not math.isnan(lat) and not math.isnan(lon) and not (abs(lat) <= 1e3 and abs(lon) <= 1e3):
            raise ExportError(f"{where}: params[4:6] {lat:g}, {lon:g} are too large for MISSION_ITEM_INT")
        if command in _NEEDS_POSITION and (math.isnan(lat) or math.isnan(lon)):
            raise ExportError(f"{where} (command {command}) has no latitude/longitude (params[4:6] are null); "
                              "a vehicle would fly to 0°, 0°")
        items.append(MissionItem(seq, frame, command, 1 if seq == first else 0, 1 if it["autoContinue"] else 0,
                                 params[0], params[1], params[2], params[3],
                                 0 if math.isnan(lat) else deg_to_e7(lat), 0 if math.isnan(lon) else deg_to_e7(lon),
                                 0.0 if math.isnan(params[6]) else params[6]))
    fence = []
    gf = doc.get("geoFence") or {}
    fence_polys = (gf.get("polygons") if isinstance(gf, dict) else None) or []
    if not isinstance(gf, dict) or not isinstance(fence_polys, list):
        raise ExportError(f"{source}: geoFence must be an object whose 'polygons' is a list")
    for k, poly in enumerate(fence_polys):
        try:
            verts = tuple((_param(a), _param(b)) for a, b in poly["polygon"])
            if not all(_lat_lon(a, b) for a, b in verts):
                raise ValueError
            inclusion = poly.get("inclusion", True)
        except (KeyError, TypeError, ValueError, AttributeError):
            raise ExportError(f"{source}: geoFence.polygons[{k}] is not a list of [lat, lon]") from None
        if not isinstance(inclusion, bool):
            raise ExportError(f"{source}: geoFence.polygons[{k}].inclusion must be true or false")
        fence.append(FencePolygon(inclusion, verts))
    try:
        rally = [RallyPoint(_param(a), _param(b), _param(c))
                 for a, b, c in (doc.get("rallyPoints") or {}).get("points") or []]
        if not all(_lat_lon(p.lat_deg, p.lon_deg) and math.isfinite(p.alt_m) for p in rally):
            raise ValueError
    except (TypeError, ValueError, AttributeError):
        raise ExportError(f"{source}: rallyPoints.points must be a list of [lat, lon, alt]") from None
    alt = next((x.z for x in items[first:] if x.frame != MAV_FRAME_MISSION and x.z), 0.0)
    return Mission(vehicle=vehicle, sysid=sysid, kind=kd, firmware=fw, home_lat_deg=home_lat, home_lon_deg=home_lon,
                   home_alt_amsl_m=0.0 if math.isnan(home_alt) else home_alt,
                   cruise_speed_m_s=speeds["cruiseSpeed"], items=tuple(items), fence=tuple(fence),
                   rally=tuple(rally), hover_speed_m_s=speeds["hoverSpeed"], altitude_m=float(alt),
                   extras={"has_home_item": fw == "ardupilot"})


def read_plan(path: str | Path, *, vehicle: str | None = None, sysid: int = 1, kind: str | None = None,
              firmware: str | None = None) -> Mission:
    """Read a ``.plan`` file (see :func:`read_plan_text`); the vehicle name defaults to the file's stem."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ExportError(f"{path}: cannot read: {e.strerror or e}") from None
    return read_plan_text(text, vehicle=vehicle or path.stem, sysid=sysid, kind=kind, firmware=firmware,
                          source=str(path))

