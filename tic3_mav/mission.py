"""MAVLink missions: the value every exporter, uploader, simulator and logger consumes.

Frame: WGS84. ``MissionItem.x``/``y`` are latitude/longitude in 1e-7 degrees (MISSION_ITEM_INT
semantics) for global frames; ``z`` is metres in the item's frame sense (relative to home for
MAV_FRAME_GLOBAL_RELATIVE_ALT). Nothing here knows the local planning frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

# MAVLink numbers used across tic3-mav (common.xml). Named here once so no module repeats magic numbers.
MAV_FRAME_GLOBAL = 0
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_GLOBAL_TERRAIN_ALT = 10

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LOITER_UNLIM = 17
MAV_CMD_NAV_LOITER_TIME = 19
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION = 5002
MAV_CMD_NAV_RALLY_POINT = 5100

MAV_MISSION_TYPE_MISSION = 0
MAV_MISSION_TYPE_FENCE = 1
MAV_MISSION_TYPE_RALLY = 2

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12

MAV_TYPE_FIXED_WING = 1
MAV_TYPE_QUADROTOR = 2
MAV_TYPE_SURFACE_BOAT = 11

#: MAV_TYPE for each tic3 vehicle kind (multirotors are reported as quadrotors, as QGroundControl does).
MAV_TYPE_FOR_KIND = {
    "fixed_wing": MAV_TYPE_FIXED_WING,
    "multirotor": MAV_TYPE_QUADROTOR,
    "surface": MAV_TYPE_SURFACE_BOAT,
}
#: MAV_AUTOPILOT for each firmware name a scenario or the CLI may give.
MAV_AUTOPILOT_FOR_FIRMWARE = {"ardupilot": MAV_AUTOPILOT_ARDUPILOTMEGA, "px4": MAV_AUTOPILOT_PX4}


def deg_to_e7(deg: float) -> int:
    """Degrees -> the int32 1e-7 degree units of MISSION_ITEM_INT (rounded to nearest)."""
    return round(deg * 1e7)


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT, field for field (NaN params stay NaN here; files write them as null)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = MAV_MISSION_TYPE_MISSION

    @property
    def lat_deg(self) -> float:
        return self.x * 1e-7

    @property
    def lon_deg(self) -> float:
        return self.y * 1e-7

    @property
    def params(self) -> tuple[float, float, float, float]:
        return (self.param1, self.param2, self.param3, self.param4)

    def same_as(self, other: MissionItem, *, ignore_current: bool = False) -> bool:
        """Field-by-field equality with NaN == NaN and float32 rounding on the wire tolerated."""
        return self.first_difference(other, ignore_current=ignore_current) is None

    def first_difference(self, other: MissionItem, *, ignore_current: bool = False) -> str | None:
        """The name and both values of the first field that differs, or None when the items agree."""
        for name in ("seq", "frame", "command", "current", "autocontinue", "x", "y", "mission_type"):
            if ignore_current and name == "current":
                continue
            a, b = getattr(self, name), getattr(other, name)
            if int(a) != int(b):
                return f"{name}: {a} != {b}"
        for name in ("param1", "param2", "param3", "param4", "z"):
            a, b = float(getattr(self, name)), float(getattr(other, name))
            if math.isnan(a) and math.isnan(b):
                continue
            if math.isnan(a) or math.isnan(b) or not math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-4):
                return f"{name}: {a} != {b}"
        return None


@dataclass(frozen=True)
class FencePolygon:
    """A geofence polygon: ``inclusion`` True for the area the vehicle must stay in, False for a no-fly zone.

    Vertices are (lat_deg, lon_deg), ring not closed (first vertex not repeated).
    """

    inclusion: bool
    vertices_latlon: tuple[tuple[float, float], ...]


@dataclass(frozen=True)
class RallyPoint:
    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass(frozen=True)
class Mission:
    """The MAVLink mission of one vehicle, with its geofence and rally points.

    ``items`` are the mission-type items exactly as they are uploaded (for ArduPilot, seq 0 is home).
    """

    vehicle: str
    sysid: int
    kind: str
    firmware: str
    home_lat_deg: float
    home_lon_deg: float
    home_alt_amsl_m: float
    cruise_speed_m_s: float
    items: tuple[MissionItem, ...]
    fence: tuple[FencePolygon, ...] = ()
    rally: tuple[RallyPoint, ...] = ()
    hover_speed_m_s: float = 5.0
    altitude_m: float = 0.0
    extras: dict[str, object] = field(default_factory=dict, compare=False)

    @property
    def mav_type(self) -> int:
        return MAV_TYPE_FOR_KIND[self.kind]

    @property
    def mav_autopilot(self) -> int:
        return MAV_AUTOPILOT_FOR_FIRMWARE[self.firmware]

    def fence_items(self) -> tuple[MissionItem, ...]:
        """The geofence as MAVLink fence items (mission_type 1): one FENCE_POLYGON_VERTEX per vertex,
        param1 = the polygon's vertex count, frame GLOBAL, in polygon order."""
        out: list[MissionItem] = []
        for poly in self.fence:
            cmd = (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION if poly.inclusion
                   else MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
            n = len(poly.vertices_latlon)
            for lat, lon in poly.vertices_latlon:
                out.append(
                    MissionItem(len(out), MAV_FRAME_GLOBAL, cmd, 0, 1, float(n), 0.0, 0.0, 0.0,
                                deg_to_e7(lat), deg_to_e7(lon), 0.0, MAV_MISSION_TYPE_FENCE)
                )
        return tuple(out)

    def rally_items(self) -> tuple[MissionItem, ...]:
        """Rally points as MAVLink items (mission_type 2, NAV_RALLY_POINT, relative altitude)."""
        return tuple(
            MissionItem(i, MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_CMD_NAV_RALLY_POINT, 0, 1, 0.0, 0.0, 0.0, 0.0,
                        deg_to_e7(p.lat_deg), deg_to_e7(p.lon_deg), p.alt_m, MAV_MISSION_TYPE_RALLY)
            for i, p in enumerate(self.rally)
        )


def fence_from_items(items: tuple[MissionItem, ...] | list[MissionItem]) -> tuple[FencePolygon, ...]:
    """Rebuild fence polygons from FENCE_POLYGON_VERTEX items (the inverse of :meth:`Mission.fence_items`)."""
    polys: list[FencePolygon] = []
    i = 0
    items = list(items)
    while i < len(items):
        it = items[i]
        if it.command not in (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION):
            i += 1
            continue
        n = max(int(it.param1), 1)
        verts = tuple((p.lat_deg, p.lon_deg) for p in items[i : i + n])
        polys.append(FencePolygon(it.command == MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, verts))
        i += n
    return tuple(polys)
