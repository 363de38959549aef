"""Mission Planner / ArduPilot ``.waypoints`` files (``QGC WPL 110``): write and read.

One line per item after the header, 12 TAB-separated columns ``INDEX CURRENT FRAME COMMAND P1 P2 P3 P4
LAT LON ALT AUTOCONTINUE`` (degrees; metres in the frame's sense), LF line endings, integer columns as
integers. Line 0 is home (frame 0, command 16, AMSL altitude), as Mission Planner writes it: for an
ArduPilot mission it is the mission's seq 0; a PX4-style mission (no home item) gets its home written
there and dropped again on reading.
"""

from __future__ import annotations

import math
from pathlib import Path

from tic3_mav.errors import ExportError
from tic3_mav.fileio import write_text_atomic
from tic3_mav.mission import MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL, Mission, MissionItem, deg_to_e7

HEADER = "QGC WPL 110"


def _f(v: float) -> str:
    """A parameter: shortest exact decimal, ``nan`` for NaN (pymavlink and MAVSDK read it back as NaN)."""
    f = float(v)
    if math.isnan(f):
        return "nan"
    if f.is_integer() and abs(f) < 1e15:
        return str(int(f))
    return repr(f)


def _deg(e7: int) -> str:
    """A latitude/longitude from 1e-7 degree units, with 8 decimals (finer than the 1e-7 resolution)."""
    return f"{e7 * 1e-7:.8f}"


def _line(index: int, current: int, it: MissionItem) -> str:
    cols = [str(index), str(int(current)), str(int(it.frame)), str(int(it.command)),
            _f(it.param1), _f(it.param2), _f(it.param3), _f(it.param4),
            _deg(it.x), _deg(it.y), _f(it.z), str(int(bool(it.autocontinue)))]
    return "\t".join(cols)


def has_home_item(mission: Mission) -> bool:
    items = mission.items
    return bool(mission.extras.get("has_home_item", mission.firmware == "ardupilot")) and bool(items) and \
        items[0].command == MAV_CMD_NAV_WAYPOINT and items[0].frame == MAV_FRAME_GLOBAL


def waypoints_text(mission: Mission) -> str:
    """The ``.waypoints`` text of a mission (line 0 home, then the items)."""
    lines = [HEADER]
    items = list(mission.items)
    if has_home_item(mission):
        body = items[1:]
        home = items[0]
    else:
        body = items
        home = MissionItem(0, MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0,
                           deg_to_e7(mission.home_lat_deg), deg_to_e7(mission.home_lon_deg), mission.home_alt_amsl_m)
    # Mission Planner marks the home line current; the first real item is the one the mission starts at.
    lines.append(_line(0, 1, home))
    for k, it in enumerate(body, start=1):
        lines.append(_line(k, 0, it))
    return "\n".join(lines) + "\n"


def write_waypoints(path: str | Path, mission: Mission) -> Path:
    """Write ``mission`` as a ``QGC WPL 110`` file, atomically."""
    return write_text_atomic(path, waypoints_text(mission))


def read_waypoints_text(text: str, *, vehicle: str, sysid: int = 1, kind: str = "multirotor",
                        firmware: str = "ardupilot", source: str = "<waypoints>") -> Mission:
    """A Mission from ``QGC WPL 110`` text. Line 0 becomes the home item (ArduPilot) or only the home
    position (PX4); the first item after home gets current = 1. Raises ExportError naming the line."""
    if "\r" in text:
        raise ExportError(f"{source}: CRLF line endings (QGC WPL files use LF)")
    lines = [ln for ln in text.split("\n") if ln.strip()]
    if not lines or lines[0].strip() != HEADER:
        raise ExportError(f"{source}: line 1 must be '{HEADER}'")
    rows: list[MissionItem] = []
    for n, ln in enumerate(lines[1:], start=2):
        cols = ln.split("\t")
        if len(cols) != 12:
            raise ExportError(f"{source}: line {n}: expected 12 TAB-separated columns, got {len(cols)}")
        try:
            idx, cur, frame, cmd = (int(c) for c in cols[:4])
            p = [float(c) for c in cols[4:8]]
            lat, lon, alt = float(cols[8]), float(cols[9]), float(cols[10])
            ac = int(cols[11])
        except ValueError as e:
            raise ExportError(f"{source}: line {n}: {e}") from None
        if idx != len(rows):
            raise ExportError(f"{source}: line {n}: index {idx}, expected {len(rows)}")
        rows.append(MissionItem(idx, frame, cmd, cur, ac, p[0], p[1], p[2], p[3], deg_to_e7(lat), deg_to_e7(lon), alt))
    if not rows:
        raise ExportError(f"{source}: no home line")
    home = rows[0]
    body = rows if firmware == "ardupilot" else rows[1:]
    items = tuple(MissionItem(k, it.frame, it.command, 1 if (k == 1 if firmware == "ardupilot" else k == 0) else 0,
                              it.autocontinue, it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z)
                  for k, it in enumerate(body))
    if firmware == "ardupilot":
        items = (MissionItem(0, home.frame, home.command, 0, home.autocontinue, *home.params, home.x, home.y, home.z),
                 *items[1:])
    return Mission(vehicle=vehicle, sysid=sysid, kind=kind, firmware=firmware, home_lat_deg=home.lat_deg,
                   home_lon_deg=home.lon_deg, home_alt_amsl_m=home.z, cruise_speed_m_s=0.0, items=items,
                   extras={"has_home_item": firmware == "ardupilot"})


def read_waypoints(path: str | Path, **kw: object) -> Mission:
    """Read a ``.waypoints`` file (see :func:`read_waypoints_text`); vehicle defaults to the file's stem."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ExportError(f"{path}: cannot read: {e.strerror or e}") from None
    kw.setdefault("vehicle", path.stem)
    return read_waypoints_text(text, source=str(path), **kw)  # type: ignore[arg-type]
