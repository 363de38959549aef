"""MAVLink missions: the value every exporter, uploader, simulator and logger consumes.

Frame: WGS84. ``MissionItem.x``/``y`` are latitude/longitude in 1e-7 degrees (MISSION_ITEM_INT
semantics) for global frames; ``z`` is metres in the item's frame sense (relative to home for
MAV_FRAME_GLOBAL_RELATIVE_ALT). Only :func:`to_mission` and :func:`fence_for_problem` take local-frame
input (waypoints in metres) and convert it through the scenario's LocalFrame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from shapely.geometry.base import BaseGeometry

    from tic3_mav.geo import LocalFrame
    from tic3_mav.problem import Problem, Vehicle
    from tic3_mav.trajectory import Waypoints

# MAVLink numbers used across tic3-mav (common.xml). Named here once so no module repeats magic numbers.
MAV_FRAME_GLOBAL = 0
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_GLOBAL_TERRAIN_ALT = 10

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LOITER_UNLIM = 17
MAV_CMD_NAV_LOITER_TURNS = 18
MAV_CMD_NAV_LOITER_TIME = 19
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_CMD_DO_SET_CAM_TRIGG_DIST = 206
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION = 5002
MAV_CMD_NAV_RALLY_POINT = 5100
MAV_CMD_NAV_LOITER_TO_ALT = 31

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


#: ArduPilot's mission capacity (items, home included) on a board with 16 KiB of storage (HAL_STORAGE_SIZE 16384:
#: SITL, Pixhawk 1 / fmuv3 and most F7/H7 boards): StorageManager.cpp gives the mission 2422 + 2132 + 5204 bytes on
#: Copter and 2506 + 2132 + 5204 on Plane and Rover, AP_Mission.cpp holds (bytes - 4) / 15 commands
#: (AP_MISSION_EEPROM_COMMAND_SIZE 15), and MissionItemProtocol.cpp answers a larger MISSION_COUNT with
#: MAV_MISSION_NO_SPACE. (15 KiB F4 boards hold 303 / 308; 32 KiB boards 1306 / 1311: set [mission] max_items.)
ARDUPILOT_MAX_ITEMS = {"multirotor": 650, "fixed_wing": 655, "surface": 655}
#: PX4's mission capacity on flight-controller boards: src/modules/navigator/navigation.h (v1.14) sets
#: NUM_MISSIONS_SUPPORTED to 500 (50 on MEMORY_CONSTRAINED_SYSTEM boards; 65534 in SITL), and mavlink_mission.cpp
#: answers a larger MISSION_COUNT with MAV_MISSION_NO_SPACE.
PX4_MAX_ITEMS = 500


def mission_capacity(firmware: str, kind: str, *, max_items: int | None = None) -> int:
    """How many mission items (home included) the vehicle's autopilot stores: ``max_items`` when given
    (``[mission] max_items``), else the firmware's own capacity (:data:`ARDUPILOT_MAX_ITEMS`, :data:`PX4_MAX_ITEMS`)."""
    if max_items is not None:
        return int(max_items)
    if firmware == "px4":
        return PX4_MAX_ITEMS
    return ARDUPILOT_MAX_ITEMS[kind]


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


# ------------------------------------------------------------------------------------- building missions

#: MAV_FRAME for each ``[mission] altitude_frame`` of a scenario.
MAV_FRAME_FOR_ALTITUDE = {"relative": MAV_FRAME_GLOBAL_RELATIVE_ALT, "amsl": MAV_FRAME_GLOBAL,
                          "terrain": MAV_FRAME_GLOBAL_TERRAIN_ALT}
#: Seconds of flight at cruise speed used for a waypoint's acceptance radius, per vehicle kind.
ACCEPTANCE_S = {"fixed_wing": 2.0, "multirotor": 1.0, "surface": 2.0}
#: DO_CHANGE_SPEED param1 per kind: 0 airspeed (aircraft fly air-relative), 1 groundspeed.
SPEED_TYPE = {"fixed_wing": 0.0, "multirotor": 1.0, "surface": 1.0}


#: The least distance (m) a geofence keeps from a planned path (GPS error, wind, tracking error).
MIN_FENCE_MARGIN_M = 10.0


def fence_margin_m(vehicle: Vehicle) -> float:
    """How far (m) a vehicle may stray from its planned path without breaching the geofence: the larger of
    its waypoint acceptance radius, its turn radius (an aircraft overshoots a turn by up to about that) and
    :data:`MIN_FENCE_MARGIN_M`."""
    return float(max(acceptance_radius_m(vehicle), vehicle.turn_radius_m, MIN_FENCE_MARGIN_M))


def flight_envelope(vehicle: Vehicle, paths: Sequence[BaseGeometry]) -> BaseGeometry:
    """The ground (local metres) a vehicle flying ``paths`` (its trajectory and waypoint legs) may cover:
    the paths, its exit loiter circle (aircraft), its return-to-launch leg (``end_action = "rtl"``) and the
    climb-out of a ground launch (:func:`launch_point_m`), grown by :func:`fence_margin_m`."""
    import shapely
    from shapely.geometry import LineString, Point

    margin = fence_margin_m(vehicle)
    parts = [g.simplify(margin / 4) for g in paths if not g.is_empty]
    ex, en = vehicle.exit, vehicle.entry
    if vehicle.kind.value == "fixed_wing":
        # the exit loiter circle passes through the exit point (exit_loiter): it lies within 2ρ of it
        parts.append(Point(ex.x_m, ex.y_m).buffer(2 * vehicle.turn_radius_m, quad_segs=8))
    if vehicle.end_action == "rtl":
        parts.append(LineString([(ex.x_m, ex.y_m), (en.x_m, en.y_m)]))
    launch = launch_point_m(vehicle)
    if math.hypot(launch[0] - en.x_m, launch[1] - en.y_m) > 1e-6:  # a fixed wing's take-off run and climb-out
        parts.append(LineString([launch, (en.x_m, en.y_m)]))
    return shapely.union_all([_grow(g, margin) for g in parts])


#: A path is grown in pieces of this many vertices: GEOS buffers a line that overlaps itself many times (a loiter's
#: repeated laps) very slowly as a whole (minutes), quickly piece by piece.
_GROW_PIECE_VERTICES = 64


def _grow(g: BaseGeometry, margin_m: float) -> BaseGeometry:
    """``g`` grown by ``margin_m`` (a long line in overlapping pieces, unioned)."""
    import shapely
    from shapely.geometry import LineString

    if not isinstance(g, LineString) or len(g.coords) <= _GROW_PIECE_VERTICES:
        return g.buffer(margin_m, quad_segs=4)
    xy = list(g.coords)
    step = _GROW_PIECE_VERTICES - 1
    pieces = [LineString(xy[i : i + _GROW_PIECE_VERTICES]) for i in range(0, len(xy) - 1, step)]
    return shapely.union_all(shapely.buffer([p for p in pieces if len(p.coords) >= 2], margin_m, quad_segs=4))


def fence_for_problem(problem: Problem, *, envelopes: Sequence[BaseGeometry] = ()) -> tuple[FencePolygon, ...]:
    """The geofence of a problem in WGS84 (rings not closed, in the frame's order).

    Without ``envelopes``: Ω's exterior as inclusion, its holes and every no-fly zone as exclusion polygons.
    With the fleet's flight envelopes (:func:`flight_envelope`, local metres) and a planner that may leave Ω
    (``keep_inside_area`` false, the default), the fence must not cut through the planned flight, or the
    autopilot would abort the mission on a breach: the inclusion polygon is Ω's outline grown to contain
    every envelope (simplified, still containing them), and a hole of Ω an envelope enters is not fenced (a
    hole is only not to be covered; a [[no_fly]] zone keeps vehicles out). No-fly zones are always fenced.
    """
    import shapely
    from shapely.geometry import Polygon

    frame = problem.frame
    out: list[FencePolygon] = []

    def ring(coords: object) -> tuple[tuple[float, float], ...]:
        xy = list(coords)[:-1]  # type: ignore[call-overload]
        lat, lon = frame.to_wgs84([p[0] for p in xy], [p[1] for p in xy])
        return tuple((float(a), float(b)) for a, b in zip(lat, lon, strict=True))

    outer = Polygon(problem.area.exterior)
    envs = [e for e in envelopes if not e.is_empty]
    if problem.planner.safety.keep_inside_area or not envs:
        out.append(FencePolygon(True, ring(problem.area.exterior.coords)))
        out.extend(FencePolygon(False, ring(h.coords)) for h in problem.area.interiors)
    else:
        if all(outer.covers(e) for e in envs):
            out.append(FencePolygon(True, ring(problem.area.exterior.coords)))
        else:
            grown = shapely.union_all([outer, *envs])
            shape = (Polygon(grown.exterior) if isinstance(grown, Polygon)
                     else Polygon(grown.convex_hull.exterior))  # pieces apart (cannot happen for real paths)
            simple = _few_vertices(shape, problem, len(outer.exterior.coords) - 1)
            out.append(FencePolygon(True, ring(simple.exterior.coords)))
        out.extend(FencePolygon(False, ring(h.coords)) for h in problem.area.interiors
                   if not any(e.intersects(Polygon(h)) for e in envs))
    for z in problem.no_fly:
        polys = list(getattr(z.polygon, "geoms", [z.polygon]))
        for p in polys:
            out.append(FencePolygon(False, ring(p.exterior.coords)))
    return tuple(out)


#: Vertices a grown inclusion polygon may have: autopilots keep few fence points (PX4 stores 64 fence items
#: in all by default), so the outline is simplified until it fits, leaving room for the exclusion polygons.
MAX_GROWN_FENCE_VERTICES = 40


def _few_vertices(shape: BaseGeometry, problem: Problem, n_area: int) -> BaseGeometry:
    """A polygon containing ``shape`` with at most max(MAX_GROWN_FENCE_VERTICES, n_area) vertices.

    The outline is grown by 1.5·tol and simplified by tol (Douglas-Peucker moves it by at most tol), tol
    raised up to a few vehicle margins; if that is not enough, bumps of the outline (a path leaving Ω at
    every turn) are merged by a morphological closing of growing radius (it only fills bays, never reaches
    past the convex hull); the convex hull is the last resort."""
    from shapely.geometry import Polygon

    limit = max(MAX_GROWN_FENCE_VERTICES, n_area)
    margin = min(fence_margin_m(v) for v in problem.vehicles)

    def fits(g: BaseGeometry) -> bool:
        return len(g.exterior.coords) - 1 <= limit

    def simplified(g: BaseGeometry, tol: float) -> BaseGeometry | None:
        out = Polygon(g.buffer(1.5 * tol, join_style="mitre").exterior).simplify(tol)
        return out if isinstance(out, Polygon) and out.is_valid and out.covers(shape) else None

    tol = max(1.0, 0.25 * margin)
    best = shape
    while tol <= 4 * margin:
        best = simplified(shape, tol) or best
        if fits(best):
            return best
        tol *= 1.6
    radius, size = margin, math.sqrt(shape.area)
    while radius < size:
        closed = shape.buffer(radius, quad_segs=4).buffer(-radius, quad_segs=4).union(shape)
        if isinstance(closed, Polygon):
            cand = simplified(Polygon(closed.exterior), max(1.0, 0.25 * margin))
            if cand is not None and fits(cand):
                return cand
        radius *= 2
    return simplified(shape.convex_hull, max(1.0, 0.25 * margin)) or shape.convex_hull


def acceptance_radius_m(vehicle: Vehicle) -> float:
    """Acceptance radius suited to a vehicle: a couple of seconds of flight at cruise speed, and for aircraft
    at least 10 % of the turn radius (they cannot tighten a turn to hit a point)."""
    r = ACCEPTANCE_S[vehicle.kind.value] * vehicle.speed_m_s
    if vehicle.kind.value == "fixed_wing":
        r = max(r, 0.1 * vehicle.turn_radius_m)
    return float(max(round(r, 1), 0.5))


def waypoint_acceptance_m(base_m: float, leg_lengths_m: Sequence[float]) -> list[float]:
    """Per-waypoint acceptance radius: ``base_m``, but at most 45 % of the shorter adjacent leg so that no
    waypoint's circle swallows its neighbour (at least 0.5 m)."""
    legs = [float(x) for x in leg_lengths_m]
    n = len(legs) + 1
    out = []
    for i in range(n):
        adj = [legs[j] for j in (i - 1, i) if 0 <= j < len(legs) and legs[j] > 1e-6]
        r = min([base_m] + [0.45 * a for a in adj])
        out.append(float(max(round(r, 1), 0.5)))
    return out


#: ArduPlane keeps a NAV_WAYPOINT's acceptance radius in one byte: AP_Mission.cpp (mavlink_int_to_mission_cmd,
#: MAV_CMD_NAV_WAYPOINT) stores ``acp = MIN(0xFF, param2)``, so it holds at most 255 m.
ARDUPLANE_MAX_ACCEPTANCE_M = 255.0


def arduplane_stored_acceptance_m(param2: float) -> float:
    """The acceptance radius (m) ArduPlane holds for a NAV_WAYPOINT sent with ``param2`` > 0: one byte of whole
    metres (:data:`ARDUPLANE_MAX_ACCEPTANCE_M`, the fraction dropped)."""
    return float(min(math.trunc(param2), ARDUPLANE_MAX_ACCEPTANCE_M))


#: The largest NAV_LOITER_TURNS radius ArduPilot can store (m): AP_Mission.cpp (mavlink_int_to_mission_cmd) keeps
#: the radius in the high byte of ``p1``, to 255 m as whole metres, above that as radius / 10 with a flag bit
#: (``type_specific_bits`` bit 0, ArduPilot PR #20735), so at most 255 x 10 m.
ARDUPILOT_MAX_LOITER_TURNS_RADIUS_M = 2550.0


def ardupilot_loiter_turns_stored(turns: float, radius_m: float, xtrack: float) -> tuple[float, float, float]:
    """(param1, param3, param4) of a NAV_LOITER_TURNS as ArduPilot stores and returns it, from the params sent
    (AP_Mission.cpp: ``mavlink_int_to_mission_cmd`` packs them into ``p1`` and two flag bits,
    ``mission_cmd_to_mavlink_int`` unpacks them; the params travel as float32).

    * turns: the low byte of ``p1``, ``MIN(255, turns)`` truncated to a whole number; 0 < turns < 1 is stored
      x 256 with flag bit 1 and returned / 256 (ArduPilot PR #25873). A negative or NaN count (undefined in C;
      ArduPilot's sanity check refuses NaN) is modelled as 0.
    * radius: ``|radius| <= 255`` truncated to whole metres; above, ``MIN(255, |radius| * 0.1)`` truncated with
      flag bit 0 and returned x 10 (1752.4 comes back as 1750, as ArduPlane 4.5.6 SITL returned it); the sign
      (counter-clockwise) is kept as ``loiter_ccw``.
    * xtrack: ``param4 > 0`` kept as 0 or 1.
    """
    t32, r32, x32 = (float(np.float32(v)) for v in (turns, radius_m, xtrack))
    if 0.0 < t32 < 1.0:
        t_back = math.trunc(t32 * 256.0) / 256.0
    else:
        t_back = float(math.trunc(min(255.0, t32))) if t32 > 0 else 0.0
    r_abs = abs(r32) if math.isfinite(r32) else 0.0
    r_back = float(math.trunc(r_abs)) if r_abs <= 255.0 else 10.0 * math.trunc(min(255.0, r_abs * 0.1))
    return t_back, (-r_back if r32 < 0 else r_back), (1.0 if x32 > 0 else 0.0)


def ardupilot_loiter_turns_radius_m(radius_m: float) -> float:
    """The NAV_LOITER_TURNS radius to send ArduPilot for a loiter of ``radius_m`` (signed, MAVLink: positive
    clockwise): the smallest magnitude ArduPilot stores exactly that is not below ``|radius_m|`` (whole metres to
    255 m, then tens of metres; :func:`ardupilot_loiter_turns_stored`), so the vehicle never turns tighter than
    planned and a download returns what was sent. A wider loiter gets
    :data:`ARDUPILOT_MAX_LOITER_TURNS_RADIUS_M`, what ArduPilot would make of it anyway (the vehicle circles
    tighter than planned: :meth:`tic3_mav.export.bundle.PlanExport.warnings` says so)."""
    r = abs(float(radius_m))
    if not math.isfinite(r):
        raise ValueError(f"loiter radius must be finite, got {radius_m}")
    r = min(r, ARDUPILOT_MAX_LOITER_TURNS_RADIUS_M)
    whole = math.ceil(r - 1e-9)
    out = float(whole) if whole <= 255 else 10.0 * math.ceil(r / 10.0 - 1e-9)
    return -out if radius_m < 0 else out


#: A multirotor reaches a turn vertex within this radius (ArduCopter WPNAV_RADIUS and PX4 NAV_MC_ALT_RAD-like
#: defaults are about 2 m), then turns on the spot towards the next one.
MULTIROTOR_CORNER_ACCEPTANCE_M = 2.0


def corner_acceptance_m(turn_m: Sequence[float] | np.ndarray, base_m: float, leg_lengths_m: Sequence[float], *,
                        firmware: str) -> list[float]:
    """Acceptance radii of a fixed wing's turn vertices: the distance ρ·tan(θ/2) at which the planned turn begins
    (``turn_m``), at least ``base_m``, at most half the shorter adjacent leg (so two turns sharing a leg never
    overlap) and, for ArduPilot, at most 255 m (what ArduPlane can store)."""
    legs = [float(x) for x in leg_lengths_m]
    out = []
    for i, t in enumerate(turn_m):
        # at least the kind's usual radius (2 s of flight): a slight bend needs no precise turn start, and a
        # radius of a few metres would make a vehicle at cruise speed overfly it
        r = max(float(t), base_m)
        adj = [legs[j] for j in (i - 1, i) if 0 <= j < len(legs) and legs[j] > 1e-6]
        r = min([r] + [0.5 * a for a in adj])
        if firmware == "ardupilot":
            r = min(r, ARDUPLANE_MAX_ACCEPTANCE_M)
        out.append(float(max(round(r, 1), 0.5)))
    return out


#: The climb rate a ground-launched fixed wing is timed with: ArduPlane's TECS_CLMB_MAX default (AP_TECS.cpp:
#: ``AP_GROUPINFO("CLMB_MAX", ..., 5.0f)``); PX4's FW_T_CLMB_MAX defaults to 5 m/s as well.
FIXED_WING_CLIMB_RATE_M_S = 5.0
#: NAV_TAKEOFF param1 of a fixed wing: the minimum pitch (deg) it climbs out at.
TAKEOFF_PITCH_DEG = 15.0
#: The climb rate a multirotor's NAV_TAKEOFF is timed with (ArduCopter WPNAV_SPEED_UP default 2.5 m/s).
MULTIROTOR_CLIMB_RATE_M_S = 2.5


def climb_out_s(vehicle: Vehicle) -> float:
    """Seconds a ground-launched vehicle needs from the start of its take-off to its entry (0 when airborne):
    a fixed wing climbs to its altitude at :data:`FIXED_WING_CLIMB_RATE_M_S` while flying at cruise speed
    straight to its entry; a multirotor climbs on the spot at its entry."""
    if vehicle.launch_mode != "ground" or vehicle.kind.value == "surface":
        return 0.0
    rate = FIXED_WING_CLIMB_RATE_M_S if vehicle.kind.value == "fixed_wing" else MULTIROTOR_CLIMB_RATE_M_S
    return float(vehicle.altitude_m) / rate


def launch_t_s(vehicle: Vehicle) -> float:
    """When the vehicle starts its mission (s from the scenario start): its entry time, less the climb-out of a
    ground launch (:func:`climb_out_s`) for a fixed wing (a multirotor's entry time is its take-off time)."""
    if vehicle.kind.value != "fixed_wing":
        return float(vehicle.entry.t_s)
    return float(vehicle.entry.t_s) - climb_out_s(vehicle)


def launch_point_m(vehicle: Vehicle) -> tuple[float, float]:
    """Where the vehicle stands before its mission (local metres): a ground-launched fixed wing on the line behind
    its entry, as far as it flies while climbing to its altitude (it reaches altitude over the entry, heading
    as the entry pose says); every other vehicle at its entry."""
    e = vehicle.entry
    if vehicle.kind.value != "fixed_wing" or vehicle.launch_mode != "ground":
        return float(e.x_m), float(e.y_m)
    d = vehicle.speed_m_s * climb_out_s(vehicle)
    return float(e.x_m - d * math.cos(e.heading_rad)), float(e.y_m - d * math.sin(e.heading_rad))


def corner_flown_length_m(waypoints: Waypoints) -> float:
    """The length a fixed wing flies along its waypoints: at each turn vertex (``acceptance_m`` t > 0: where the
    planned turn begins, ρ·tan(θ/2) before the vertex) the two tangent stretches 2t are flown as the arc ρθ, with
    ρ = t / tan(θ/2) (θ the polyline's turn there). The legs' length overstates a wide sub-turn by 2·tan(θ/2)/θ
    (9 % at 60°), so an arrival estimated from the legs comes late and a plane that flies the arcs arrives early."""
    total = float(waypoints.length_m)
    t_acc = waypoints.acceptance_m
    if t_acc is None or waypoints.count < 3:
        return total
    x, y = waypoints.x_m, waypoints.y_m
    for k in range(1, waypoints.count - 1):
        t = float(t_acc[k])
        if not t > 0:
            continue
        h_in = math.atan2(y[k] - y[k - 1], x[k] - x[k - 1])
        h_out = math.atan2(y[k + 1] - y[k], x[k + 1] - x[k])
        theta = abs(math.remainder(h_out - h_in, 2 * math.pi))
        legs = min(math.hypot(x[k] - x[k - 1], y[k] - y[k - 1]), math.hypot(x[k + 1] - x[k], y[k + 1] - y[k]))
        if not 1e-6 < theta < 0.999 * math.pi or t > legs + 1e-6:
            continue
        rho = t / math.tan(theta / 2)
        total -= 2 * t - rho * theta
    return total


def exit_loiter(waypoints: Waypoints, vehicle: Vehicle, wait_s: float) -> tuple[float, float, float, float] | None:
    """The loiter an early fixed wing flies at its exit: (centre x_m, y_m local, signed radius m (MAVLink:
    positive clockwise), duration s), or None when no whole lap fits the wait.

    The circle has the turn radius ρ and passes through the exit point, tangent to the arrival direction
    (the exit heading, else the last leg's): its centre is ρ off the exit on the side the plan last turned
    (right, clockwise, when it did not turn). The duration is the whole number of laps (at cruise speed) nearest
    the wait, so the vehicle leaves the loiter at the exit point, at most half a lap from the exit time. (A
    circle centred on the exit would leave it ρ away, beyond α_d when ρ > α_d.) ArduPilot flies LOITER_TIME on
    its WP_LOITER_RAD (it keeps only the sign of param3): set that to ρ.
    """
    rho = float(vehicle.turn_radius_m)
    lap_s = 2 * math.pi * rho / float(vehicle.speed_m_s)
    laps = round(wait_s / lap_s) if lap_s > 0 else 0
    if laps < 1:
        return None
    ex, ey = float(waypoints.x_m[-1]), float(waypoints.y_m[-1])
    if vehicle.exit.heading_rad is not None:
        h = float(vehicle.exit.heading_rad)
    elif waypoints.count >= 2 and math.hypot(ex - waypoints.x_m[-2], ey - waypoints.y_m[-2]) > 1e-6:
        h = math.atan2(ey - float(waypoints.y_m[-2]), ex - float(waypoints.x_m[-2]))
    else:
        h = float(waypoints.heading_rad[-1])
    kappa = np.asarray(waypoints.reference.curvature_1_m, dtype=float)
    turns = kappa[np.abs(kappa) > 1e-9]
    left = bool(len(turns)) and float(turns[-1]) > 0  # CCW curvature: the plan turns left
    side = 1.0 if left else -1.0  # +1: centre on the left (counter-clockwise loiter)
    cx, cy = ex - side * rho * math.sin(h), ey + side * rho * math.cos(h)
    return cx, cy, (-rho if left else rho), round(laps * lap_s, 1)


def to_mission(waypoints: Waypoints, vehicle: Vehicle, frame: LocalFrame, *, firmware: str = "ardupilot",
               altitude_frame: str = "relative", home_latlon: tuple[float, float] | None = None,
               fence: Sequence[FencePolygon] = (), rally: Sequence[RallyPoint] = (),
               include_home: bool | None = None, acceptance_m: float | None = None,
               early_threshold_s: float | None = None) -> Mission:
    """The MAVLink mission that flies ``waypoints`` (local metres) with ``vehicle``, geo-referenced by ``frame``.

    Items per kind: fixed_wing: entry NAV_WAYPOINT, DO_CHANGE_SPEED (airspeed), NAV_WAYPOINT legs, then
    NAV_LOITER_TIME through the exit point when the waypoint path arrives early (by more than the exit's
    time tolerance, or ``early_threshold_s``; :func:`exit_loiter`); multirotor: NAV_TAKEOFF at the entry,
    DO_CHANGE_SPEED, legs, a hold at the exit when early, then NAV_LAND; surface: DO_CHANGE_SPEED and legs
    at altitude 0. ``end_action``
    adds RTL / NAV_LOITER_UNLIM / NAV_LAND after the exit. Home is seq 0 (frame GLOBAL, AMSL) for ArduPilot;
    ``include_home=False`` (the default for PX4) leaves it out. Exactly one item has current = 1 (the first
    after home), autocontinue is 1 everywhere, seq is contiguous from 0.
    """
    if firmware not in MAV_AUTOPILOT_FOR_FIRMWARE:
        raise ValueError(f"unknown firmware {firmware!r} (ardupilot or px4)")
    if altitude_frame not in MAV_FRAME_FOR_ALTITUDE:
        raise ValueError(f"unknown altitude frame {altitude_frame!r} (relative, amsl or terrain)")
    if include_home is None:
        include_home = firmware == "ardupilot"
    kind = vehicle.kind.value
    lat, lon = frame.to_wgs84(waypoints.x_m, waypoints.y_m)
    ground_amsl_m = frame.origin_alt_amsl_m
    ground_fw = kind == "fixed_wing" and vehicle.launch_mode == "ground"
    launch_x, launch_y = launch_point_m(vehicle)
    if home_latlon is None and ground_fw:  # home is where the plane stands before its take-off run
        home_latlon = frame.point_to_wgs84(launch_x, launch_y)
    home_lat, home_lon = (float(lat[0]), float(lon[0])) if home_latlon is None else home_latlon
    alt_rel = 0.0 if kind == "surface" else float(vehicle.altitude_m)
    fr = MAV_FRAME_FOR_ALTITUDE[altitude_frame]
    z = alt_rel + (ground_amsl_m if fr == MAV_FRAME_GLOBAL else 0.0)
    base_acc = acceptance_m if acceptance_m is not None else acceptance_radius_m(vehicle)
    if waypoints.acceptance_m is not None and kind == "fixed_wing":
        acc = corner_acceptance_m(waypoints.acceptance_m, base_acc, list(waypoints.leg_lengths_m),
                                  firmware=firmware)
    elif waypoints.style == "corners" and kind == "multirotor":
        acc = waypoint_acceptance_m(min(base_acc, MULTIROTOR_CORNER_ACCEPTANCE_M), list(waypoints.leg_lengths_m))
    else:
        acc = waypoint_acceptance_m(base_acc, list(waypoints.leg_lengths_m))
    nan = math.nan

    rows: list[tuple[int, int, float, float, float, float, int, int, float]] = []

    def nav(cmd: int, p1: float, p2: float, p3: float, p4: float, la: float, lo: float, zz: float, f: int = fr) -> None:
        rows.append((f, cmd, p1, p2, p3, p4, deg_to_e7(la), deg_to_e7(lo), zz))

    def do(cmd: int, p1: float, p2: float, p3: float, p4: float) -> None:
        rows.append((MAV_FRAME_MISSION, cmd, p1, p2, p3, p4, 0, 0, 0.0))

    # Arrival estimate along the straight legs at cruise speed; wait at the exit when early.
    holds_s = float(np.sum(waypoints.hold_s)) if waypoints.hold_s is not None else 0.0
    path_m = corner_flown_length_m(waypoints) if kind == "fixed_wing" else waypoints.length_m
    t_arrive = vehicle.entry.t_s + path_m / vehicle.speed_m_s + holds_s
    wait_s = vehicle.exit.t_s - t_arrive
    threshold = vehicle.exit.time_tolerance_s if early_threshold_s is None else early_threshold_s
    early = wait_s > max(threshold, 1.0)
    speed = float(vehicle.speed_m_s)
    n = waypoints.count
    triggers = {c.index: c for c in waypoints.camera}

    def camera(i: int) -> None:
        """DO_SET_CAM_TRIGG_DIST after waypoint i's navigation item (param3 = 1: one photo at once when on)."""
        c = triggers.get(i)
        if c is not None:
            do(MAV_CMD_DO_SET_CAM_TRIGG_DIST, round(c.distance_m, 2), 0.0, 1.0 if c.on else 0.0, 0.0)

    loiter: tuple[float, float, float, float] | None = None
    if kind == "fixed_wing":
        if ground_fw:
            # ArduPlane / PX4 fixed-wing NAV_TAKEOFF: param1 the minimum pitch (deg), z the altitude to climb to;
            # it runs straight ahead on the heading it stands on and is done at that altitude, here at the entry.
            la, lo = frame.point_to_wgs84(launch_x, launch_y)
            nav(MAV_CMD_NAV_TAKEOFF, TAKEOFF_PITCH_DEG, 0.0, 0.0, nan, la, lo, z)
        nav(MAV_CMD_NAV_WAYPOINT, 0.0, acc[0], 0.0, nan, lat[0], lon[0], z)
        do(MAV_CMD_DO_CHANGE_SPEED, SPEED_TYPE[kind], speed, -1.0, 0.0)
        camera(0)
        laps = {lap.index: lap for lap in waypoints.loiters}
        for i in range(1, n):
            nav(MAV_CMD_NAV_WAYPOINT, 0.0, acc[i], 0.0, nan, lat[i], lon[i], z)
            lap = laps.get(i)
            if lap is not None:
                # the plan's whole laps: NAV_LOITER_TURNS around their centre (param1 turns, param3 radius, +
                # clockwise; param4 1: leave on the tangent). ArduPilot gets the radius it stores exactly (whole
                # metres to 255 m, then tens, never tighter than planned), so a download compares equal.
                clat, clon = frame.point_to_wgs84(lap.cx_m, lap.cy_m)
                r = ardupilot_loiter_turns_radius_m(lap.radius_m) if firmware == "ardupilot" else round(lap.radius_m, 1)
                nav(MAV_CMD_NAV_LOITER_TURNS, float(lap.turns), 0.0, r, 1.0, clat, clon, z)
            camera(i)
        loiter = exit_loiter(waypoints, vehicle, wait_s) if early else None
        if loiter is not None:
            cx, cy, signed_radius, loiter_s = loiter
            clat, clon = frame.point_to_wgs84(cx, cy)
            nav(MAV_CMD_NAV_LOITER_TIME, loiter_s, 0.0, signed_radius, 0.0, clat, clon, z)
    elif kind == "multirotor":
        if vehicle.launch_mode == "ground":
            nav(MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 0.0, nan, lat[0], lon[0], z)
        else:  # already hovering at the entry
            nav(MAV_CMD_NAV_WAYPOINT, 0.0, acc[0], 0.0, nan, lat[0], lon[0], z)
        do(MAV_CMD_DO_CHANGE_SPEED, SPEED_TYPE[kind], speed, -1.0, 0.0)
        camera(0)
        for i in range(1, n):
            hold = round(wait_s, 1) if (early and i == n - 1) else 0.0
            if waypoints.hold_s is not None:  # a loiter of the plan, hovered
                hold += round(float(waypoints.hold_s[i]), 1)
            nav(MAV_CMD_NAV_WAYPOINT, hold, acc[i], 0.0, nan, lat[i], lon[i], z)
            camera(i)
    else:
        do(MAV_CMD_DO_CHANGE_SPEED, SPEED_TYPE[kind], speed, -1.0, 0.0)
        for i in range(n):
            hold = round(wait_s, 1) if (early and i == n - 1) else 0.0
            nav(MAV_CMD_NAV_WAYPOINT, hold, acc[i], 0.0, nan, lat[i], lon[i], z)
            camera(i)

    end = vehicle.end_action
    if end == "rtl":
        do(MAV_CMD_NAV_RETURN_TO_LAUNCH, 0.0, 0.0, 0.0, 0.0)
    elif end == "land":
        nav(MAV_CMD_NAV_LAND, 0.0, 0.0, 0.0, nan, lat[-1], lon[-1], 0.0)
    elif end == "loiter":
        radius = float(vehicle.turn_radius_m) if kind == "fixed_wing" else 0.0
        # param4 0, not NaN: ArduPilot allows NaN only in param4 of WAYPOINT / LAND / TAKEOFF
        # (AP_Mission::sanity_check_params; ArduPlane SITL refused NaN here with INVALID_PARAM4)
        nav(MAV_CMD_NAV_LOITER_UNLIM, 0.0, 0.0, radius, 0.0, lat[-1], lon[-1], z)

    # A fixed wing waits whole loiter laps (exit_loiter), the others hold the wait at the exit waypoint.
    wait_at_exit_s = 0.0
    if early:
        wait_at_exit_s = float(max(wait_s, 0.0)) if kind != "fixed_wing" else (loiter[3] if loiter else 0.0)
    home_alt = ground_amsl_m
    items: list[MissionItem] = []
    if include_home:
        items.append(MissionItem(0, MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0,
                                 deg_to_e7(home_lat), deg_to_e7(home_lon), home_alt))
    first = len(items)
    for f, cmd, p1, p2, p3, p4, x, y, zz in rows:
        seq = len(items)
        items.append(MissionItem(seq, f, cmd, 1 if seq == first else 0, 1, p1, p2, p3, p4, x, y, zz))
    return Mission(
        vehicle=vehicle.name, sysid=vehicle.sysid, kind=kind, firmware=firmware,
        home_lat_deg=home_lat, home_lon_deg=home_lon, home_alt_amsl_m=home_alt,
        cruise_speed_m_s=speed, items=tuple(items), fence=tuple(fence), rally=tuple(rally),
        hover_speed_m_s=speed if kind == "multirotor" else 5.0, altitude_m=alt_rel,
        extras={"acceptance_radius_m": base_acc, "waypoints": n, "arrival_t_s": float(t_arrive),
                "launch": vehicle.launch_mode, "launch_t_s": launch_t_s(vehicle),
                "wait_at_exit_s": wait_at_exit_s, "altitude_frame": altitude_frame,
                "has_home_item": include_home, "expected_photos": waypoints.expected_photos() if triggers else 0,
                "camera_triggers": len(triggers)},
    )


def camera_plan_figures(mission: Mission) -> tuple[int, float | None]:
    """(expected photos, first trigger distance m or None) of a mission's DO_SET_CAM_TRIGG_DIST items.

    Walks the items as the firmware does: a trigger item sets the distance from the previous navigation
    item on (param3 = 1 takes one photo at once); every leg between navigation items with coordinates, flown
    while the distance is > 0, adds one photo per ``distance`` metres (geodesic)."""
    from tic3_mav.geo import geodesic_distance_m

    photos = 0
    first: float | None = None
    dist = 0.0
    run = 0.0  # metres flown with the camera on since the last photo
    last: tuple[float, float] | None = None
    home = mission.firmware == "ardupilot" and bool(mission.extras.get("has_home_item", True))
    for it in mission.items[1:] if home else mission.items:
        if it.command == MAV_CMD_DO_SET_CAM_TRIGG_DIST:
            d = float(it.param1) if math.isfinite(it.param1) else 0.0
            if d > 0 and first is None:
                first = d
            if d > 0 and it.param3 == 1.0:
                photos += 1
            dist, run = max(d, 0.0), 0.0
        elif it.command in _PATH_COMMANDS and (it.x or it.y):
            here = (it.lat_deg, it.lon_deg)
            if last is not None and dist > 0:
                run += geodesic_distance_m(*last, *here)
                n = math.floor(run / dist + 1e-9)
                photos += n
                run -= n * dist
            last = here
    return photos, first


#: Navigation commands whose position is on the vehicle's path (legs are flown between them).
_PATH_COMMANDS = frozenset({MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_LAND,
                            MAV_CMD_NAV_LOITER_UNLIM, MAV_CMD_NAV_LOITER_TO_ALT})
