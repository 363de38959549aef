"""Scenario files (TOML): load, resolve units and frames, and validate, listing every problem at once.

``load_scenario(path) -> Scenario``. The file's quantities carry their unit in the key name
(``speed_m_s``, ``turn_radius_km``, ``t_min``); coordinates are given in the frame's declared
``length_unit`` (``xy = [x, y]``) or as ``lat_deg``/``lon_deg``. Everything is resolved into the local
frame (metres, radians CCW from east, seconds from mission start) as a :class:`~tic3_mav.problem.Problem`
held by the Scenario. The format is documented in docs/scenario.md.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from shapely.geometry import Point, Polygon
from shapely.validation import explain_validity

from tic3_mav.checks import MAX_QUANTITY_SI, UNITS, is_finite_number
from tic3_mav.checks import Reader as _Reader
from tic3_mav.checks import join_key as _join
from tic3_mav.checks import quantity_keys as _quantity_keys
from tic3_mav.errors import ScenarioError
from tic3_mav.geo import LocalFrame, compass_deg_to_math_rad
from tic3_mav.problem import (
    PLANNER_SETTINGS,
    CameraFootprint,
    DiskFootprint,
    ExitState,
    Footprint,
    MissionSettings,
    NoFlyZone,
    PlannerSettings,
    Pose,
    Problem,
    Vehicle,
    VehicleKind,
)

DEFAULT_EXIT_DISTANCE_TOLERANCE_M = 100.0
DEFAULT_EXIT_TIME_TOLERANCE_S = 60.0
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,31}$")
_END_ACTIONS = {
    VehicleKind.FIXED_WING: ("loiter", "rtl", "none"),
    VehicleKind.MULTIROTOR: ("land", "rtl", "loiter", "none"),
    VehicleKind.SURFACE: ("none", "loiter", "rtl"),
}
_DEFAULT_END = {VehicleKind.FIXED_WING: "loiter", VehicleKind.MULTIROTOR: "land", VehicleKind.SURFACE: "none"}


@dataclass(frozen=True)
class Scenario:
    """A loaded, validated scenario: its source text and the problem it describes (local frame)."""

    path: Path
    text: str
    name: str
    description: str
    problem: Problem

    @property
    def frame(self) -> LocalFrame:
        return self.problem.frame

    @property
    def length_unit(self) -> str:
        return self._unit

    _unit: str = "m"


# ---------------------------------------------------------------------------------------------- reading


# --------------------------------------------------------------------------------------------- geometry


@dataclass
class _Ctx:
    r: _Reader
    frame: LocalFrame
    unit_m: float
    unit: str
    base_dir: Path

    def fmt_xy(self, x_m: float, y_m: float) -> str:
        f = self.unit_m
        return f"({x_m / f:g} {self.unit}, {y_m / f:g} {self.unit})"


def _fmt_distance(v: float) -> str:
    """A distance for a message: whole units from 100 up ("3,000"), else 3 significant digits ("0.25")."""
    if abs(v) >= 1e9:
        return f"{v:.3g}"
    return f"{v:,.0f}" if abs(v) >= 100 else f"{v:.3g}"


def _read_xy_list(c: _Ctx, val: Any, where: str, key: str, *, latlon: bool) -> list[tuple[float, float]] | None:
    if not isinstance(val, list) or not all(
        isinstance(p, list) and len(p) == 2 and all(isinstance(q, int | float) and not isinstance(q, bool) for q in p)
        for p in val
    ):
        form = "[[lat_deg, lon_deg], ...]" if latlon else f"[[x, y], ...] in {c.unit}"
        c.r.err(where, f"'{key}' must be a list of points {form}")
        return None
    for k, p in enumerate(val):
        bad = next((q for q in p if not is_finite_number(q)), None)
        if bad is not None:
            point = "point" if key == "xy" else f"point {k}"
            c.r.err(where, f"'{key}' {point} {_fmt_pair(p)} has a coordinate that is not a finite number ({bad})")
            return None
    if latlon:
        bad_ll = [p for p in val if not (-90 <= p[0] <= 90 and -180 <= p[1] <= 180)]
        if bad_ll:
            c.r.err(where, f"'{key}' has a point {bad_ll[0]} that is not a valid [lat_deg, lon_deg]")
            return None
        pts = [c.frame.point_to_local(float(p[0]), float(p[1])) for p in val]
    else:
        pts = [(float(p[0]) * c.unit_m, float(p[1]) * c.unit_m) for p in val]
    for k, (x, y) in enumerate(pts):
        if not math.hypot(x, y) <= FAR_FROM_ORIGIN_M:
            point = "point" if key == "xy" else f"point {k}"
            c.r.err(where, f"'{key}' {point} {_fmt_pair(val[k])} lies {_fmt_distance(math.hypot(x, y) / 1000)} km "
                    f"from the frame origin; the local frame reaches {FAR_FROM_ORIGIN_M / 1000:,.0f} km "
                    "(check the coordinates, their unit and the [frame] origin)")
            return None
    return pts


def _fmt_pair(p: list[Any]) -> str:
    return "[" + ", ".join(f"{q:g}" if isinstance(q, float) else str(q) for q in p) + "]"


def _check_polygon(c: _Ctx, poly: Polygon, where: str, what: str) -> Polygon | None:
    if poly.is_empty or poly.convex_hull.area <= 0:
        c.r.err(where, f"{what} is degenerate (zero area)")
        return None
    if not poly.is_valid:
        reason = explain_validity(poly)
        if "Self-intersection" in reason or "Ring Self-intersection" in reason:
            c.r.err(where, f"{what} is self-intersecting ({_explain_at(c, reason)})")
        else:
            c.r.err(where, f"{what} is not a valid polygon ({_explain_at(c, reason)})")
        return None
    return poly


def _explain_at(c: _Ctx, reason: str) -> str:
    m = re.search(r"\[([-\d.e+]+) ([-\d.e+]+)\]", reason)
    if not m:
        return reason
    return reason[: m.start()].strip() + " at " + c.fmt_xy(float(m.group(1)), float(m.group(2)))


def _ring(c: _Ctx, pts: list[tuple[float, float]] | None, where: str, what: str) -> list[tuple[float, float]] | None:
    if pts is None:
        return None
    if len(pts) >= 2 and pts[0] == pts[-1]:
        pts = pts[:-1]
    distinct = {(round(x, 6), round(y, 6)) for x, y in pts}
    if len(distinct) < 3:
        c.r.err(where, f"{what} needs at least 3 distinct points, got {len(distinct)}")
        return None
    return pts


#: A polygon read from a file farther than this from the frame origin is a mistake (swapped coordinates, or
#: the wrong [frame] origin): the local frame is meant for areas of a few hundred km.
FAR_FROM_ORIGIN_M = 1_000_000.0


def _far_from_origin(c: _Ctx, ring_latlon: list[tuple[float, float]]) -> str | None:
    """Why a ring read from a file cannot be meant for this frame, or None."""
    def nearest_m(pts: list[tuple[float, float]]) -> float:
        if not all(-90 <= a <= 90 and -180 <= b <= 180 for a, b in pts):
            return math.inf
        xy = [c.frame.point_to_local(a, b) for a, b in pts]
        return min(math.hypot(x, y) for x, y in xy) if xy else math.inf

    d = nearest_m(ring_latlon)
    if d <= FAR_FROM_ORIGIN_M:
        return None
    hint = "check the file and the [frame] origin"
    if nearest_m([(b, a) for a, b in ring_latlon]) <= FAR_FROM_ORIGIN_M:
        hint = ("its latitudes and longitudes look swapped (GeoJSON puts longitude first: [lon, lat]; "
                "a QGroundControl .plan puts latitude first)")
    return f"the polygon lies {d / 1000:,.0f} km from the frame origin; {hint}"


def _read_polygon(c: _Ctx, d: dict[str, Any], where: str, what: str, *, allow_file: bool = True) -> Polygon | None:
    """A polygon from ``polygon``/``polygon_latlon`` (+ optional ``holes``/``holes_latlon``) or a file."""
    sources = [k for k in ("polygon", "polygon_latlon", "geojson", "qgc_plan") if k in d]
    if not sources:
        c.r.err(where, f"{what}: give 'polygon' ([[x, y], ...] in {c.unit}), 'polygon_latlon', 'geojson' or 'qgc_plan'")
        return None
    if len(sources) > 1:
        c.r.err(where, f"{what}: give only one of {', '.join(sources)}")
        return None
    src = sources[0]
    if src in ("geojson", "qgc_plan"):
        if not allow_file:
            c.r.err(where, f"'{src}' is not allowed here")
            return None
        fname = c.r.string(d, where, src)
        if fname is None:
            return None
        fpath = (c.base_dir / fname).resolve()
        try:
            from tic3_mav.area_import import read_polygons

            polys = read_polygons(fpath, kind=src, layer=d.get("layer"))
        except (OSError, ValueError) as e:
            c.r.err(where, f"{_join(where, src)} '{fname}': {e}")
            return None
        if len(polys) != 1:
            c.r.err(where, f"{_join(where, src)} '{fname}': expected one polygon, found {len(polys)}"
                    " (set 'layer' to a feature name to choose one)")
            return None
        ext, file_holes = polys[0]
        far = _far_from_origin(c, ext)
        if far is not None:
            c.r.err(where, f"{_join(where, src)} '{fname}': {far}")
            return None
        file_shell = _ring(c, [c.frame.point_to_local(lat, lon) for lat, lon in ext], where, what)
        hole_rings = [_ring(c, [c.frame.point_to_local(lat, lon) for lat, lon in h], where, f"{what} hole {k}")
                      for k, h in enumerate(file_holes)]
        if file_shell is None or None in hole_rings:  # fewer than 3 points (GEOS crashes on an empty ring)
            return None
        return _check_polygon(c, Polygon(file_shell, hole_rings), where, what)
    latlon = src == "polygon_latlon"
    shell = _ring(c, _read_xy_list(c, d[src], where, src, latlon=latlon), where, what)
    hk = "holes_latlon" if latlon else "holes"
    other_hk = "holes" if latlon else "holes_latlon"
    if other_hk in d:
        c.r.err(where, f"'{other_hk}' cannot be used with '{src}'; use '{hk}'")
    holes: list[list[tuple[float, float]]] = []
    if hk in d:
        if not isinstance(d[hk], list):
            c.r.err(where, f"'{hk}' must be a list of rings")
        else:
            for i, h in enumerate(d[hk]):
                ring = _ring(c, _read_xy_list(c, h, where, f"{hk}[{i}]", latlon=latlon), where, f"{what} hole {i}")
                if ring is not None:
                    holes.append(ring)
    if shell is None:
        return None
    return _check_polygon(c, Polygon(shell, holes), where, what)


def _given_key(d: dict[str, Any], base: str) -> str:
    """The unit-suffixed key a quantity was given as (for messages), or the base name."""
    return next((k for k in d if k.startswith(base + "_")), base)


def _read_point(c: _Ctx, d: dict[str, Any], where: str, what: str) -> tuple[float, float] | None:
    has_xy = "xy" in d
    has_ll = "lat_deg" in d or "lon_deg" in d
    if has_xy and has_ll:
        c.r.err(where, f"{what}: give either 'xy' or 'lat_deg'/'lon_deg', not both")
        return None
    if has_xy:
        pts = _read_xy_list(c, [d["xy"]], where, "xy", latlon=False)
        return pts[0] if pts else None
    if has_ll:
        lat = c.r.number(d, where, "lat_deg", required=True, lo=-90, hi=90)
        lon = c.r.number(d, where, "lon_deg", required=True, lo=-180, hi=180)
        if lat is None or lon is None:
            return None
        return c.frame.point_to_local(float(lat), float(lon))
    c.r.err(where, f"{what}: missing position (give 'xy' = [x, y] in {c.unit}, or 'lat_deg' and 'lon_deg')")
    return None


# ------------------------------------------------------------------------------------------------ tables

_TOP_KEYS = {"name", "description", "frame", "area", "no_fly", "fleet", "vehicles", "planner", "mission"}
_FRAME_KEYS = {"origin_lat_deg", "origin_lon_deg", "length_unit"} | _quantity_keys("origin_alt_amsl", "length")
_POLY_KEYS = {"polygon", "polygon_latlon", "holes", "holes_latlon", "geojson", "qgc_plan", "layer"}
_FLEET_KEYS = (_quantity_keys("d_safe", "length") | _quantity_keys("exit_distance_tolerance", "length")
               | _quantity_keys("exit_time_tolerance", "time"))
_VEHICLE_KEYS = ({"name", "type", "sysid", "footprint", "entry", "exit", "end_action", "launch",
                 "speed_range_m_s"}
                 | _quantity_keys("speed", "speed") | _quantity_keys("turn_radius", "length")
                 | _quantity_keys("altitude", "length"))
_ENTRY_KEYS = {"xy", "lat_deg", "lon_deg", "heading_deg"} | _quantity_keys("t", "time")
_EXIT_KEYS = (_ENTRY_KEYS | _quantity_keys("distance_tolerance", "length") | _quantity_keys("time_tolerance", "time"))
_FOOT_DISK = {"type"} | _quantity_keys("radius", "length")
_FOOT_CAMERA = {"type", "sensor_width_mm", "sensor_height_mm", "focal_length_mm", "image_width_px", "image_height_px"}
#: Upper bounds of a camera footprint's numbers (mm and px).
_CAMERA_MAX = {"sensor_width_mm": 1_000.0, "sensor_height_mm": 1_000.0, "focal_length_mm": 10_000.0,
               "image_width_px": 1_000_000, "image_height_px": 1_000_000}
#: Highest vehicle altitude accepted (m above home).
MAX_ALTITUDE_M = 100_000.0
#: The fewest items ``[mission] max_items`` may allow: home, the entry, one leg's end and the end action.
MIN_MISSION_ITEMS = 4
_MISSION_KEYS = ({"firmware", "altitude_frame", "side_overlap", "front_overlap", "max_items"}
                 | _quantity_keys("waypoint_tolerance", "length"))
#: the largest overlap a scenario may ask for (at 0.95 a 100 m footprint needs a lane every 5 m)
MAX_OVERLAP = 0.95


def planner_scenario_key(flat: str) -> str | None:
    """The ``[planner]`` key of a planner setting (:data:`tic3_mav.problem.PLANNER_SETTINGS`): a quantity is
    named without its unit suffix (``time_limit`` for ``time_limit_s``: ``time_limit_min = 2`` reads), None when
    the setting has no key."""
    kind = PLANNER_SETTINGS[flat].kind
    if kind in UNITS:
        return flat.removesuffix("_" + next(iter(UNITS[kind])))  # the SI unit: _s, _m
    return flat if kind is not None else None


def _read_planner(r: _Reader, d: dict[str, Any] | None) -> PlannerSettings:
    if d is None:
        return PlannerSettings()
    spec = {k: (flat, s) for flat, s in PLANNER_SETTINGS.items() if (k := planner_scenario_key(flat)) is not None}
    allowed: set[str] = set()
    for k, (_, s) in spec.items():
        allowed |= _quantity_keys(k, s.kind) if s.kind in UNITS else {k}
    r.unknown(d, "planner", allowed)
    vals: dict[str, Any] = {}
    for k, (flat, s) in spec.items():
        v: Any
        if s.kind in UNITS:
            v = r.quantity(d, "planner", k, s.kind, positive=not s.nonneg, nonneg=s.nonneg)
        elif s.kind == "int":
            v = r.number(d, "planner", k, integer=True, lo=s.lo, hi=s.hi)
        elif s.kind == "float":
            v = r.number(d, "planner", k, lo=s.lo, hi=s.hi)
        elif s.kind == "bool":
            v = r.boolean(d, "planner", k, default=PlannerSettings().value(flat))
        else:
            v = r.string(d, "planner", k, choices=s.choices)
        if v is not None:
            vals[flat] = v
    return PlannerSettings.of(**vals)


def _read_mission(r: _Reader, d: dict[str, Any] | None) -> MissionSettings:
    if d is None:
        return MissionSettings()
    r.unknown(d, "mission", _MISSION_KEYS)
    return MissionSettings(
        firmware=r.string(d, "mission", "firmware", default="ardupilot", choices=("ardupilot", "px4")) or "ardupilot",
        altitude_frame=r.string(d, "mission", "altitude_frame", default="relative",
                                choices=("relative", "amsl", "terrain")) or "relative",
        waypoint_tolerance_m=r.quantity(d, "mission", "waypoint_tolerance", "length", positive=True),
        side_overlap=float(r.number(d, "mission", "side_overlap", default=0.7, lo=0.0, hi=MAX_OVERLAP)),
        front_overlap=float(r.number(d, "mission", "front_overlap", default=0.75, lo=0.0, hi=MAX_OVERLAP)),
        # at least home, one item at the entry, one leg and the end: fewer cannot hold a mission
        max_items=r.number(d, "mission", "max_items", integer=True, lo=MIN_MISSION_ITEMS, hi=65535),
    )


def _read_footprint(c: _Ctx, d: Any, where: str, altitude_m: float | None) -> Footprint | None:
    if not isinstance(d, dict):
        c.r.err(where, "'footprint' must be a table, e.g. footprint = { type = \"disk\", radius_km = 15 }")
        return None
    fw = where + ": footprint"
    kind = c.r.string(d, fw, "type", required=True, choices=("disk", "camera"))
    if kind == "disk":
        c.r.unknown(d, fw, _FOOT_DISK)
        rad = c.r.quantity(d, fw, "radius", "length", required=True, positive=True, hi=FAR_FROM_ORIGIN_M)
        return DiskFootprint(rad) if rad is not None else None
    if kind == "camera":
        c.r.unknown(d, fw, _FOOT_CAMERA)
        vals = {k: c.r.number(d, fw, k, required=True, integer=k.endswith("_px"), lo=0, lo_open=True,
                              hi=_CAMERA_MAX[k]) for k in sorted(_FOOT_CAMERA - {"type"})}
        if any(v is None for v in vals.values()) or altitude_m is None:
            return None
        if altitude_m <= 0:
            c.r.err(where, "a camera footprint needs a positive altitude (the ground footprint scales with it)")
            return None
        return CameraFootprint(altitude_m=altitude_m, **vals)
    return None


def _read_vehicle(c: _Ctx, i: int, d: Any, fleet_tol: tuple[float, float]) -> Vehicle | None:
    r = c.r
    if not isinstance(d, dict):
        r.err(f"vehicles[{i}]", "must be a table ([[vehicles]])")
        return None
    name = d.get("name")
    where = f"vehicles[{i}] '{name}'" if isinstance(name, str) else f"vehicles[{i}]"
    n_before = len(r.problems)
    r.unknown(d, where, _VEHICLE_KEYS)
    name = r.string(d, where, "name", required=True)
    if name is not None and not _NAME_RE.match(name):
        r.err(where, f"'name' must be 1-32 letters, digits, '_', '-' or '.', starting with a letter or digit"
              f" (it names files), got '{name}'")
    kind_s = r.string(d, where, "type", required=True, choices=tuple(k.value for k in VehicleKind))
    kind = VehicleKind(kind_s) if kind_s else None
    sysid = r.number(d, where, "sysid", integer=True, default=i + 1, lo=1, hi=255)
    speed = r.quantity(d, where, "speed", "speed", required=True, positive=True)
    radius = r.quantity(d, where, "turn_radius", "length", required=True, positive=True, hi=FAR_FROM_ORIGIN_M)
    alt = r.quantity(d, where, "altitude", "length", required=kind != VehicleKind.SURFACE,
                     default=0.0 if kind == VehicleKind.SURFACE else None, nonneg=True, hi=MAX_ALTITUDE_M)
    if kind == VehicleKind.SURFACE and alt not in (None, 0.0):
        r.err(where, f"a surface vehicle sails at altitude 0, got {alt:g} m")
    elif kind in (VehicleKind.FIXED_WING, VehicleKind.MULTIROTOR) and alt == 0.0:
        r.err(where, f"'{_given_key(d, 'altitude')}' must be positive for a {kind.value} (it flies above home)")
        alt = None
    foot = _read_footprint(c, d["footprint"], where, alt) if "footprint" in d else None
    if "footprint" not in d:
        r.err(where, "missing required table 'footprint' (e.g. { type = \"disk\", radius_km = 15 })")
    end_action = None
    if kind is not None:
        end_action = r.string(d, where, "end_action", default=_DEFAULT_END[kind], choices=_END_ACTIONS[kind])
    launch = r.string(d, where, "launch", choices=("airborne", "ground"))

    entry = exit_ = None
    ent = r.table(d, where, "entry")
    if ent is not None:
        ew = where + ": entry"
        r.unknown(ent, ew, _ENTRY_KEYS)
        p = _read_point(c, ent, ew, "entry")
        hdg = r.number(ent, ew, "heading_deg", required=True, lo=-360, hi=360)
        t0 = r.quantity(ent, ew, "t", "time", default=0.0, nonneg=True)
        if p is not None and hdg is not None and t0 is not None:
            entry = Pose(p[0], p[1], compass_deg_to_math_rad(float(hdg)), t0)
    ex = r.table(d, where, "exit")
    if ex is not None:
        xw = where + ": exit"
        r.unknown(ex, xw, _EXIT_KEYS)
        p = _read_point(c, ex, xw, "exit")
        hdg = r.number(ex, xw, "heading_deg", lo=-360, hi=360)
        t1 = r.quantity(ex, xw, "t", "time", required=True, positive=True)
        tol_d = r.quantity(ex, xw, "distance_tolerance", "length", default=fleet_tol[0], positive=True,
                           hi=FAR_FROM_ORIGIN_M)
        tol_t = r.quantity(ex, xw, "time_tolerance", "time", default=fleet_tol[1], nonneg=True)
        if p is not None and t1 is not None and tol_d is not None and tol_t is not None:
            heading = None if hdg is None else compass_deg_to_math_rad(float(hdg))
            exit_ = ExitState(p[0], p[1], t1, heading, tol_d, tol_t)
    band = _read_speed_range(r, d, where, speed)
    if len(r.problems) > n_before:
        return None
    assert name and kind and speed and radius and alt is not None and foot and entry and exit_ and end_action
    return Vehicle(name, kind, int(sysid), speed, radius, alt, foot, entry, exit_, end_action, launch, band)


def _read_speed_range(r: Any, d: dict[str, Any], where: str, speed: float | None) -> tuple[float, float] | None:
    """``speed_range_m_s = [lo, hi]``: what the in-flight controller may command; must hold the planned speed."""
    if "speed_range_m_s" not in d:
        return None
    v = d["speed_range_m_s"]
    ok = (isinstance(v, list) and len(v) == 2 and all(isinstance(x, int | float) and not isinstance(x, bool)
                                                         and math.isfinite(x) for x in v))
    if not ok:
        r.err(where, f"'speed_range_m_s' must be two numbers [lo, hi] in m/s, got {v!r}")
        return None
    lo, hi = float(v[0]), float(v[1])
    if not 0 < lo <= hi <= MAX_QUANTITY_SI["speed"]:
        r.err(where, f"'speed_range_m_s' must satisfy 0 < lo <= hi <= {MAX_QUANTITY_SI['speed']:,.0f}, "
              f"got [{lo:g}, {hi:g}]")
        return None
    if speed is not None and not lo <= speed <= hi:
        r.err(where, f"'speed_range_m_s' [{lo:g}, {hi:g}] must contain the vehicle's speed {speed:g} m/s")
        return None
    return lo, hi


def _check_vehicle_geometry(c: _Ctx, i: int, v: Vehicle, area: Polygon, no_fly: list[NoFlyZone]) -> None:
    where = f"vehicles[{i}] '{v.name}'"
    for label, x, y in (("entry", v.entry.x_m, v.entry.y_m), ("exit", v.exit.x_m, v.exit.y_m)):
        pt = Point(x, y)
        if not area.buffer(1.0).covers(pt):
            d = area.exterior.distance(pt) if not area.contains(pt) else 0.0
            away = _fmt_distance(d / c.unit_m)
            c.r.err(where, f"{label} {c.fmt_xy(x, y)} lies outside the area ({away} {c.unit} away)")
        for z in no_fly:
            if z.polygon.contains(pt):
                c.r.err(where, f"{label} {c.fmt_xy(x, y)} lies inside no-fly zone '{z.name}'")
    if v.exit.t_s <= v.entry.t_s:
        c.r.err(where, f"exit time {v.exit.t_s / 60:g} min is not after the entry time {v.entry.t_s / 60:g} min")
        return
    from tic3_mav.mission import FIXED_WING_CLIMB_RATE_M_S, launch_t_s

    if v.kind == VehicleKind.FIXED_WING and v.launch_mode == "ground" and launch_t_s(v) < -1e-9:
        need_s = v.entry.t_s - launch_t_s(v)
        c.r.err(where, f"launch = \"ground\": it needs {need_s:,.0f} s to take off and climb to {v.altitude_m:g} m "
                f"(at {FIXED_WING_CLIMB_RATE_M_S:g} m/s) before its entry, but the entry is at t = "
                f"{v.entry.t_s:g} s; set the entry time to at least {math.ceil(need_s):d} s (entry t_s), or "
                "launch = \"airborne\"")
    need_s = max(0.0, v.straight_line_to_exit_m - v.exit.distance_tolerance_m) / v.speed_m_s
    have_s = v.task_s + v.exit.time_tolerance_s
    if need_s > have_s:
        c.r.err(where, "exit unreachable in time: the straight line to it is "
                f"{v.straight_line_to_exit_m / 1000:,.1f} km, "
                f"{need_s / 60:,.1f} min at {v.speed_m_s:g} m/s, but the task allows {v.task_s / 60:,.1f} min "
                f"(short by {(need_s - have_s) / 60:,.1f} min)")


def load_scenario(path: str | Path) -> Scenario:
    """Read, resolve and validate a scenario file; raise :class:`ScenarioError` listing every problem."""
    path = Path(path)
    r = _Reader(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError([f"{path}: no such file"]) from None
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError([f"{path}: cannot read: {e}"]) from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError([f"{path}: TOML syntax error: {e}"]) from None
    return _build(r, doc, text, path)


def _build(r: _Reader, doc: dict[str, Any], text: str, path: Path) -> Scenario:
    r.unknown(doc, "", _TOP_KEYS)
    name = r.string(doc, "", "name", default=path.stem) or path.stem
    description = r.string(doc, "", "description", default="") or ""

    fr = r.table(doc, "", "frame")
    frame = None
    unit = "m"
    if fr is not None:
        r.unknown(fr, "frame", _FRAME_KEYS)
        lat = r.number(fr, "frame", "origin_lat_deg", required=True, lo=-89.9, hi=89.9)
        lon = r.number(fr, "frame", "origin_lon_deg", required=True, lo=-180, hi=180)
        unit = r.string(fr, "frame", "length_unit", required=True, choices=("m", "km")) or "m"
        alt = r.quantity(fr, "frame", "origin_alt_amsl", "length", default=0.0, lo=-1_000.0, hi=10_000.0)
        if lat is not None and lon is not None:
            frame = LocalFrame.at(float(lat), float(lon), alt_amsl_m=alt or 0.0)
    if frame is None:
        raise ScenarioError(r.problems)
    c = _Ctx(r, frame, UNITS["length"][unit], unit, path.parent)

    area = None
    ad = r.table(doc, "", "area")
    if ad is not None:
        r.unknown(ad, "area", _POLY_KEYS)
        area = _read_polygon(c, ad, "area", "the area")

    no_fly: list[NoFlyZone] = []
    nf = doc.get("no_fly", [])
    if not isinstance(nf, list):
        r.err("", "'no_fly' must be an array of tables ([[no_fly]])")
        nf = []
    for i, z in enumerate(nf):
        zw = f"no_fly[{i}]"
        if not isinstance(z, dict):
            r.err(zw, "must be a table")
            continue
        r.unknown(z, zw, _POLY_KEYS | {"name"})
        zname = r.string(z, zw, "name", default=f"no_fly_{i}") or f"no_fly_{i}"
        poly = _read_polygon(c, z, f"{zw} '{zname}'", "the no-fly polygon")
        if poly is not None:
            no_fly.append(NoFlyZone(zname, poly))
            if area is not None and not poly.intersects(area):
                r.err(f"{zw} '{zname}'", "lies entirely outside the area (check its coordinates and unit)")

    fl = r.table(doc, "", "fleet")
    d_safe = None
    tol = (DEFAULT_EXIT_DISTANCE_TOLERANCE_M, DEFAULT_EXIT_TIME_TOLERANCE_S)
    if fl is not None:
        r.unknown(fl, "fleet", _FLEET_KEYS)
        d_safe = r.quantity(fl, "fleet", "d_safe", "length", required=True, nonneg=True, hi=FAR_FROM_ORIGIN_M)
        tol = (r.quantity(fl, "fleet", "exit_distance_tolerance", "length", default=tol[0], positive=True,
                          hi=FAR_FROM_ORIGIN_M) or tol[0],
               r.quantity(fl, "fleet", "exit_time_tolerance", "time", default=tol[1], nonneg=True) or tol[1])

    vehicles: list[Vehicle] = []
    vl = doc.get("vehicles")
    if vl is None:
        r.err("", "missing required array 'vehicles' ([[vehicles]] tables)")
        vl = []
    elif not isinstance(vl, list):
        r.err("", "'vehicles' must be an array of tables ([[vehicles]])")
        vl = []
    elif not vl:
        r.err("", "'vehicles' is empty: a scenario needs at least one vehicle")
    seen: dict[str, int] = {}
    sysids: dict[int, str] = {}
    for i, vd in enumerate(vl):
        raw_name = vd.get("name") if isinstance(vd, dict) else None
        if isinstance(raw_name, str):
            if raw_name in seen:
                r.err(f"vehicles[{i}] '{raw_name}'", f"duplicate vehicle name (also vehicles[{seen[raw_name]}])")
            seen.setdefault(raw_name, i)
        v = _read_vehicle(c, i, vd, tol)
        if v is None:
            continue
        if v.sysid in sysids:
            r.err(f"vehicles[{i}] '{v.name}'", f"sysid {v.sysid} is already used by '{sysids[v.sysid]}'")
        sysids.setdefault(v.sysid, v.name)
        if area is not None:
            _check_vehicle_geometry(c, i, v, area, no_fly)
        vehicles.append(v)

    if d_safe is not None:
        _check_start_separation(c, vehicles, float(d_safe))
    planner = _read_planner(r, r.table(doc, "", "planner", required=False))
    mission = _read_mission(r, r.table(doc, "", "mission", required=False))
    if planner.objective == "mapping":
        _check_mapping_fleet(r, vehicles)
    if r.problems:
        raise ScenarioError(r.problems)
    assert area is not None and d_safe is not None
    problem = Problem(name, frame, area, tuple(no_fly), tuple(vehicles), d_safe, planner, mission)
    return Scenario(path, text, name, description, problem, unit)


def _check_mapping_fleet(r: _Reader, vehicles: list[Vehicle]) -> None:
    """``objective = "mapping"`` photographs the ground: at least one vehicle needs a camera footprint (the
    others take no lanes)."""
    if vehicles and not any(isinstance(v.footprint, CameraFootprint) for v in vehicles):
        r.err("planner", "objective = \"mapping\" needs at least one vehicle with a camera footprint "
              "(footprint = { type = \"camera\", ... }); every vehicle here has a disk")


def _check_start_separation(c: _Ctx, vehicles: list[Vehicle], d_safe_m: float) -> None:
    """Two vehicles at the same altitude entering at the same time closer than d_safe: no plan can keep
    them apart (the evaluator's rule, checked from t = 0), so say so here instead of after planning."""
    for j, b in enumerate(vehicles):
        for a in vehicles[:j]:
            if not math.isclose(a.altitude_m, b.altitude_m, abs_tol=1e-6) or abs(a.entry.t_s - b.entry.t_s) > 1e-6:
                continue
            d = math.hypot(a.entry.x_m - b.entry.x_m, a.entry.y_m - b.entry.y_m)
            if d < d_safe_m:
                c.r.err(f"vehicles[{j}] '{b.name}'",
                        f"entry is {d / c.unit_m:,.3g} {c.unit} from the entry of '{a.name}' (same time and "
                        f"altitude), closer than [fleet] d_safe {d_safe_m / c.unit_m:,.3g} {c.unit}: no plan can "
                        "keep them apart (give one another altitude, entry point or entry time)")


def settings_dict(s: PlannerSettings | MissionSettings) -> dict[str, Any]:
    """A settings dataclass as a plain dict (for JSON summaries and MCAP metadata); planner settings flat, by
    the names of :data:`tic3_mav.problem.PLANNER_KEYS` (plan.json's ``settings`` keeps its keys)."""
    if isinstance(s, PlannerSettings):
        return s.flat()
    return {f.name: getattr(s, f.name) for f in fields(s)}


def describe(s: Scenario) -> str:
    """A one-screen summary of a scenario: frame, area, no-fly zones and vehicles with sweep capacity."""
    p = s.problem
    lines = [f"{s.name}: {s.description}".rstrip(": "),
             f"  origin {p.frame.origin_lat_deg:.6f}°, {p.frame.origin_lon_deg:.6f}° "
             f"(local frame: x east, y north; file unit {s.length_unit})",
             f"  area {_km2(p.area_m2)} km² ({_plural(len(p.area.interiors), 'hole')}), "
             f"{_plural(len(p.no_fly), 'no-fly zone')}"
             + "".join(f"\n    no-fly '{z.name}': {_km2(z.polygon.area)} km²" for z in p.no_fly),
             f"  d_safe {p.d_safe_m:,.0f} m; planner {p.planner.method}, "
             f"time limit {p.planner.budget.time_limit_s:g} s",
             f"  {'vehicle':<10} {'type':<10} {'sysid':>5} {'speed':>9} {'turn r':>8} {'alt':>7} "
             f"{'footprint r':>11} {'task':>8} {'sweep 2rvT':>14}"]
    for v in p.vehicles:
        lines.append(
            f"  {v.name:<10} {v.kind.value:<10} {v.sysid:>5} {v.speed_m_s:>6.1f} m/s {v.turn_radius_m:>6,.0f} m "
            f"{v.altitude_m:>5,.0f} m {v.footprint_radius_m:>9,.0f} m {v.task_s / 60:>6.1f} min "
            f"{_km2(v.sweep_capacity_m2):>10} km²")
        if isinstance(v.footprint, CameraFootprint):
            lines.append(f"      {v.footprint.describe()}")
    total = sum(v.sweep_capacity_m2 for v in p.vehicles)
    lines.append(f"  fleet sweep capacity {_km2(total)} km² = {100 * total / p.area_m2:.1f} % of the area"
                 + (" (a ceiling no plan can pass)" if total < p.area_m2 else " (enough to cover it all)"))
    return "\n".join(lines)


def _km2(m2: float) -> str:
    """Square metres as km² with as many decimals as a small field needs."""
    km2 = m2 * 1e-6
    return f"{km2:,.0f}" if km2 >= 100 else f"{km2:,.3f}"


def _plural(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"
