"""The QGroundControl Survey baseline: one vehicle flying the whole field as QGC's Survey item would plan it.

From QGroundControl's own rules (src/MissionManager/SurveyComplexItem.cc, CameraCalc.cc,
TransectStyle.SettingsGroup.json): lane spacing = ground width x (1 - side overlap), trigger distance =
ground height x (1 - front overlap) (landscape camera); parallel lines every spacing across the polygon's
bounding square (grown by 2 km) at the grid angle, each cut by the polygon's outline to the two intersection
points farthest apart (so a lane spans a concave bay or a hole: QGC's survey polygon has no holes and no
no-fly zones); each transect extended by the turnaround distance at both ends (default 10 m for multirotors,
30 m otherwise); transects flown alternately, in order; with "camera triggers in turnarounds" (its default)
the camera fires over the whole survey path and the photo count is ⌈path length / trigger distance⌉.

Frame: local metres (x east, y north); headings in radians CCW from east.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from shapely.geometry import LineString, Polygon

from tic3_mav.overlap import Photo
from tic3_mav.plan.mapping.survey import QGC_TURNAROUND_M, QGC_TURNAROUND_MULTIROTOR_M
from tic3_mav.problem import CameraFootprint, Problem, Vehicle, VehicleKind


@dataclass(frozen=True)
class QgcSurvey:
    """The Survey QGC would plan for one vehicle: transects (start and end points incl. turnarounds, local
    metres), the survey path length, its camera shots and the time to fly it from the entry to the exit."""

    vehicle: str
    heading_rad: float
    spacing_m: float
    trigger_m: float
    turnaround_m: float
    transects: tuple[tuple[tuple[float, float], tuple[float, float]], ...]
    survey_m: float
    photos: int
    flight_m: float
    flight_s: float
    no_fly_m: float = 0.0  # length of the survey path inside no-fly zones (QGC's Survey does not know them)

    @property
    def lanes(self) -> int:
        return len(self.transects)

    def path(self) -> list[tuple[float, float]]:
        return [p for t in self.transects for p in t]


def qgc_survey(problem: Problem, vehicle: Vehicle, heading_rad: float) -> QgcSurvey:
    """QGC's Survey of Ω's outline for ``vehicle`` with transects along ``heading_rad`` (see the module docstring)."""
    cam = vehicle.footprint
    if not isinstance(cam, CameraFootprint):
        raise ValueError(f"vehicle {vehicle.name!r} has no camera")
    side, front = problem.mission.side_overlap, problem.mission.front_overlap
    spacing = cam.lane_spacing_m(side)
    trigger = cam.trigger_distance_m(front)
    turn = problem.planner.mapping.turnaround_m
    if turn is None:
        turn = QGC_TURNAROUND_MULTIROTOR_M if vehicle.kind == VehicleKind.MULTIROTOR else QGC_TURNAROUND_M
    outline = Polygon(problem.area.exterior)
    minx, miny, maxx, maxy = outline.bounds
    cx, cy = 0.5 * (minx + maxx), 0.5 * (miny + maxy)
    size = max(maxx - minx, maxy - miny) + 2000.0
    ux, uy = math.cos(heading_rad), math.sin(heading_rad)
    wx, wy = -uy, ux
    transects = []
    w = -0.5 * size
    while w < 0.5 * size:
        a = (cx + w * wx - 0.5 * size * ux, cy + w * wy - 0.5 * size * uy)
        b = (cx + w * wx + 0.5 * size * ux, cy + w * wy + 0.5 * size * uy)
        cut = LineString([a, b]).intersection(outline.exterior)
        pts = [(float(x), float(y)) for x, y in _points(cut)]
        if len(pts) >= 2:
            s = [(p[0] - a[0]) * ux + (p[1] - a[1]) * uy for p in pts]
            p0, p1 = pts[int(np.argmin(s))], pts[int(np.argmax(s))]
            transects.append((p0, p1))
        w += spacing
    out = []
    for k, (p0, p1) in enumerate(transects):
        q0 = (p0[0] - turn * ux, p0[1] - turn * uy)
        q1 = (p1[0] + turn * ux, p1[1] + turn * uy)
        out.append((q0, q1) if k % 2 == 0 else (q1, q0))
    path = [p for t in out for p in t]
    survey = float(sum(math.dist(a, b) for a, b in itertools.pairwise(path)))
    photos = math.ceil(survey / trigger) if trigger > 0 else 0
    flight = survey + math.dist((vehicle.entry.x_m, vehicle.entry.y_m), path[0]) + math.dist(
        path[-1], (vehicle.exit.x_m, vehicle.exit.y_m))
    inside = 0.0
    if problem.no_fly and len(path) > 1:
        inside = float(LineString(path).intersection(problem.no_fly_union).length)
    return QgcSurvey(vehicle.name, heading_rad, spacing, trigger, float(turn), tuple(out), survey, photos, flight,
                     flight / vehicle.speed_m_s, inside)


def _points(geom: object) -> list[tuple[float, float]]:
    if getattr(geom, "is_empty", True):
        return []
    gt = getattr(geom, "geom_type", "")
    if gt == "Point":
        return [(geom.x, geom.y)]  # type: ignore[attr-defined]
    out: list[tuple[float, float]] = []
    for g in getattr(geom, "geoms", []):
        out += _points(g)
    if gt in ("LineString", "LinearRing"):
        out += [tuple(c) for c in geom.coords]  # type: ignore[attr-defined]
    return out


def qgc_photos(survey: QgcSurvey, camera: CameraFootprint) -> tuple[Photo, ...]:
    """The photos of QGC's Survey with triggering in turnarounds: every trigger distance along the whole survey
    path (first at its start), each with the heading of its leg."""
    path = survey.path()
    out: list[Photo] = []
    carry = 0.0  # distance flown since the last photo
    first = True
    for a, b in itertools.pairwise(path):
        length = math.dist(a, b)
        if length <= 1e-9:
            continue
        h = math.atan2(b[1] - a[1], b[0] - a[0])
        s = 0.0 if first else survey.trigger_m - carry
        first = False
        while s <= length + 1e-9:
            f = s / length
            out.append(Photo(survey.vehicle, len(out), 0.0, a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), h,
                             camera.ground_width_m, camera.ground_height_m))
            s += survey.trigger_m
        carry = length - (s - survey.trigger_m)
    return tuple(out)
