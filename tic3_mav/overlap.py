"""Photogrammetric overlap measured from photo rectangles alone, independently of the mapping planner.

Input: photos (where each was taken, the vehicle's heading then, the camera's ground rectangle): from a
planned path with the camera's distance trigger simulated (:func:`photos_along`), or from a flight's
CAMERA_FEEDBACK messages. Nothing here reads the planner's lanes or cells.

A point of the ground is *mapped at the requested overlaps* (side s, front f) when it lies in the photos of at
least ``n_side = ⌊1/(1 - s)⌋`` strips with at least ``n_front = ⌊1/(1 - f)⌋`` photos of each strip: what a
regular grid of lanes at spacing W·(1 - s) and photos at H·(1 - f) gives every point (a strip is a run of
consecutive photos of one vehicle at one heading, at most a footprint height apart). The pairwise overlaps are
measured too: front overlap of consecutive photos of a strip (intersection area over photo area), side
overlap of neighbouring parallel strips (1 - offset between their axes / footprint width).

Points: a grid every ``resolution_m`` (cell centres) inside the target ground; the fractions are point counts
(the error is about one grid cell along the boundary of what is measured). Frame: local metres (x east,
y north); headings in radians CCW from east; the camera is mounted landscape (image width across track).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from tic3_mav.problem import CameraFootprint, Problem, VehicleKind
from tic3_mav.trajectory import Trajectory, Waypoints

#: Consecutive photos farther apart than this many footprint heights, or turned more than STRIP_TURN_RAD, start
#: a new strip.
STRIP_GAP_HEIGHTS = 1.0
STRIP_TURN_RAD = math.radians(10.0)
#: Clearance (m) from a no-fly zone beyond the reach a lane needs there (see :func:`mapping_band_m`).
BAND_CLEARANCE_M = 15.0


def whole_count(overlap: float) -> int:
    """⌊1/(1 - overlap)⌋, at least 1: photos (or strips) an inner point of a regular survey lies in."""
    return max(1, math.floor(1.0 / (1.0 - overlap) + 1e-9))


@dataclass(frozen=True)
class Photo:
    """One photo: taken at (x_m, y_m) heading ``heading_rad``, seeing ``width_m`` across by ``height_m`` along."""

    vehicle: str
    index: int
    t_s: float
    x_m: float
    y_m: float
    heading_rad: float
    width_m: float
    height_m: float

    def rectangle(self) -> Polygon:
        c, s = math.cos(self.heading_rad), math.sin(self.heading_rad)
        hu, hw = 0.5 * self.height_m, 0.5 * self.width_m
        pts = [(du * c - dw * s + self.x_m, du * s + dw * c + self.y_m)
               for du, dw in ((-hu, -hw), (hu, -hw), (hu, hw), (-hu, hw))]
        return Polygon(pts)


def photos_along(trajectory: Trajectory, windows_t_s: Sequence[tuple[float, float]], *, trigger_distance_m: float,
                 camera: CameraFootprint, step_m: float = 0.5, leg_headings: bool = False) -> tuple[Photo, ...]:
    """The photos a distance-triggered camera takes flying ``trajectory``: inside each trigger window
    (t_on, t_off), one at t_on (DO_SET_CAM_TRIGG_DIST with param3 = 1) and then one each time the vehicle is
    ``trigger_distance_m`` from the last photo (ArduPilot's AP_Camera rule), the path sampled every ``step_m``.
    The photo's heading is the trajectory's there (``leg_headings``: that of the sample's leg, for straight-leg
    paths whose headings belong to the legs)."""
    out: list[Photo] = []
    heading = np.unwrap(trajectory.heading_rad)
    for t_on, t_off in windows_t_s:
        x_a, y_a = trajectory.position_at(np.array([t_on, t_off]))
        k = (trajectory.t_s > t_on) & (trajectory.t_s < t_off)
        px = np.concatenate([[x_a[0]], trajectory.x_m[k], [x_a[1]]])
        py = np.concatenate([[y_a[0]], trajectory.y_m[k], [y_a[1]]])
        length = float(np.hypot(np.diff(px), np.diff(py)).sum())
        n = max(2, math.ceil(length / step_m) + 1)
        ts = np.linspace(t_on, t_off, n)
        xs, ys = trajectory.position_at(ts)
        if leg_headings:
            seg = np.clip(np.searchsorted(trajectory.t_s, ts, side="right") - 1, 0, len(trajectory.t_s) - 1)
            hs = heading[seg]
        else:
            hs = np.interp(ts, trajectory.t_s, heading)
        last = None
        for t, x, y, h in zip(ts, xs, ys, hs, strict=True):
            if last is None or math.hypot(x - last[0], y - last[1]) >= trigger_distance_m:
                out.append(Photo(trajectory.vehicle, len(out), float(t), float(x), float(y),
                                 float(math.remainder(h, 2 * math.pi)), camera.ground_width_m, camera.ground_height_m))
                last = (x, y)
    return tuple(out)


def photos_for_waypoints(waypoints: Waypoints, camera: CameraFootprint, *, step_m: float = 0.5) -> tuple[Photo, ...]:
    """The photos a mission's camera plan takes flying its waypoint legs at the planned times: each camera
    stretch (``waypoints.camera``: on at a waypoint, off at a later one) is a trigger window for
    :func:`photos_along` on the straight-leg path."""
    windows: list[tuple[float, float]] = []
    on: tuple[int, float] | None = None
    for trig in waypoints.camera:
        if trig.distance_m > 0 and on is None:
            on = (trig.index, trig.distance_m)
        elif trig.distance_m <= 0 and on is not None:
            windows.append((float(waypoints.t_s[on[0]]), float(waypoints.t_s[trig.index])))
            on = None
    if on is not None:
        windows.append((float(waypoints.t_s[on[0]]), float(waypoints.t_s[-1])))
    if not windows:
        return ()
    dist = next(t.distance_m for t in waypoints.camera if t.distance_m > 0)
    tr = waypoints.as_trajectory()
    # headings along the legs (the waypoint headings are the planned ones at the vertices)
    dx, dy = np.diff(tr.x_m), np.diff(tr.y_m)
    leg_h = np.arctan2(dy, dx)
    heading = np.append(leg_h, leg_h[-1]) if len(leg_h) else tr.heading_rad
    tr = Trajectory(tr.vehicle, tr.t_s, tr.x_m, tr.y_m, heading, tr.curvature_1_m)
    return photos_along(tr, windows, trigger_distance_m=dist, camera=camera, step_m=step_m, leg_headings=True)


def photos_from_feedback(problem: Problem, vehicle: str, messages: Sequence[dict[str, Any]]) -> tuple[Photo, ...]:
    """Photos from a vehicle's CAMERA_FEEDBACK messages (lat/lng in 1e-7 degrees, yaw in compass degrees,
    time_usec since boot = mission time), as rectangles of its camera in the scenario's local frame."""
    cam = problem.vehicle(vehicle).footprint
    if not isinstance(cam, CameraFootprint) or not messages:
        return ()
    lat = np.array([float(m["lat"]) * 1e-7 for m in messages])
    lon = np.array([float(m["lng"]) * 1e-7 for m in messages])
    x, y = problem.frame.to_local(lat, lon)
    out = []
    for k, m in enumerate(messages):
        yaw = float(m.get("yaw", 0.0))
        heading = math.remainder(math.radians(90.0 - yaw), 2 * math.pi)
        out.append(Photo(vehicle, int(m.get("img_idx", k)), float(m.get("time_usec", 0)) * 1e-6,
                         float(x[k]), float(y[k]), heading, cam.ground_width_m, cam.ground_height_m))
    return tuple(out)


def mapping_band_m(problem: Problem) -> float:
    """Ground within this distance (m) of a no-fly zone cannot be photographed at the requested overlaps without
    entering the zone: photos must start (n_front - 1)·D - H/2 before the ground (and the trigger run on up to a
    trigger distance past the last), after a straight run-in (the turnaround distance) and a turn (the turn
    radius), and the outermost lane must lie (n_side - 1)·d - W/2 beyond it; plus a clearance.
    The largest over the camera vehicles, with the exact QGroundControl spacings (d = W·(1 - s), D = H·(1 - f))."""
    side, front = problem.mission.side_overlap, problem.mission.front_overlap
    best = 0.0
    for v in problem.vehicles:
        cam = v.footprint
        if not isinstance(cam, CameraFootprint):
            continue
        turn = problem.planner.mapping.turnaround_m
        if turn is None:
            turn = 10.0 if v.kind == VehicleKind.MULTIROTOR else 30.0
        along = (whole_count(front) - 1) * cam.trigger_distance_m(front) - 0.5 * cam.ground_height_m
        # the outermost lane beyond the ground, and the lanes a point of the ground needs (its n_side nearest,
        # within (n_side + 1)/2 spacings) must not pass over the zone
        d = cam.lane_spacing_m(side)
        cross = max((whole_count(side) - 1) * d - 0.5 * cam.ground_width_m, 0.5 * (whole_count(side) + 1) * d)
        slack = 2.0 * max(1.0, 0.01 * max(cam.ground_width_m, cam.ground_height_m))
        trig = cam.trigger_distance_m(front)
        best = max(best, max(max(0.0, along) + 1.5 * trig + turn + v.turn_radius_m, cross, 0.0) + slack)
    clearance = max(BAND_CLEARANCE_M, (problem.planner.safety.no_fly_margin_m or 0.0) + 5.0)
    return best + clearance


def mapping_target(problem: Problem, *, band_m: float | None = None) -> BaseGeometry:
    """The ground a mapping plan must photograph at the requested overlaps (local metres): Ω (its holes are not
    ground) minus every no-fly zone grown by ``band_m`` (default :func:`mapping_band_m`)."""
    if not problem.no_fly:
        return problem.area
    band = mapping_band_m(problem) if band_m is None else band_m
    grown = problem.no_fly_union.buffer(band, join_style="mitre")
    return problem.area.difference(grown)


def strips_of(photos: Sequence[Photo]) -> list[list[Photo]]:
    """Photos grouped into strips: runs of consecutive photos (per vehicle, by time) at one heading, each at most
    ``STRIP_GAP_HEIGHTS`` footprint heights from the previous and ahead of it along that heading (not back, not
    more beside it than ahead)."""
    strips: list[list[Photo]] = []
    by_vehicle: dict[str, list[Photo]] = {}
    for p in photos:
        by_vehicle.setdefault(p.vehicle, []).append(p)
    for ps in by_vehicle.values():
        ps = sorted(ps, key=lambda p: (p.t_s, p.index))
        cur: list[Photo] = []
        for p in ps:
            if cur:
                q = cur[-1]
                dx, dy = p.x_m - q.x_m, p.y_m - q.y_m
                gap = math.hypot(dx, dy)
                turned = abs(math.remainder(p.heading_rad - cur[0].heading_rad, 2 * math.pi))
                # along the strip's heading a photo is ahead of the previous one and not beside it: a step back
                # or sideways is the next lane flown the same way (two lanes flown southward, one after the
                # other, near enough to pass the gap test, were one strip and their side overlap went uncounted)
                c, sn = math.cos(q.heading_rad), math.sin(q.heading_rad)
                ahead, beside = dx * c + dy * sn, abs(-dx * sn + dy * c)
                if (gap > STRIP_GAP_HEIGHTS * max(p.height_m, 1e-6) or turned > STRIP_TURN_RAD
                        or (gap > 1e-9 and (ahead < 0.0 or beside > ahead))):
                    strips.append(cur)
                    cur = []
            cur.append(p)
        if cur:
            strips.append(cur)
    return strips


@dataclass(frozen=True, eq=False)
class OverlapMap:
    """Photos per point on a grid (local metres): ``counts[i, j]`` at (x0 + (j + ½)·res, y0 + (i + ½)·res);
    ``inside`` marks points of the target; ``ok`` the points mapped at the requested overlaps."""

    x0_m: float
    y0_m: float
    resolution_m: float
    counts: NDArray[np.int32]
    inside: NDArray[np.bool_]
    ok: NDArray[np.bool_]

    def extent_m(self) -> tuple[float, float, float, float]:
        ny, nx = self.counts.shape
        return (self.x0_m, self.x0_m + nx * self.resolution_m, self.y0_m, self.y0_m + ny * self.resolution_m)


@dataclass(frozen=True, eq=False)
class OverlapResult:
    """What the photos achieve over the target."""

    photos: int
    strips: int
    n_side: int
    n_front: int
    side_overlap: float
    front_overlap: float
    target_m2: float
    fraction_at_overlap: float  # share of the target's points mapped at the requested overlaps
    fraction_seen: float  # share in at least one photo
    min_front_overlap: float | None  # over consecutive photo pairs of the strips
    min_side_overlap: float | None  # over neighbouring parallel strips
    median_photos_per_point: float
    under: tuple[dict[str, float], ...]  # the largest pieces of ground under the requested overlap
    under_m2: float
    map: OverlapMap

    @property
    def overlap_met(self) -> bool:
        """Every point at the requested overlaps (to the grid), and no photo pair below them (1e-3 slack)."""
        return (self.fraction_at_overlap >= 1.0 - 1e-9
                and (self.min_front_overlap is None or self.min_front_overlap >= self.front_overlap - 1e-3)
                and (self.min_side_overlap is None or self.min_side_overlap >= self.side_overlap - 1e-3))

    def summary(self) -> dict[str, object]:
        return {"photos": self.photos, "strips": self.strips, "n_side": self.n_side, "n_front": self.n_front,
                "side_overlap": self.side_overlap, "front_overlap": self.front_overlap,
                "target_km2": self.target_m2 / 1e6, "fraction_at_overlap": self.fraction_at_overlap,
                "fraction_seen": self.fraction_seen, "min_front_overlap": self.min_front_overlap,
                "min_side_overlap": self.min_side_overlap, "median_photos_per_point": self.median_photos_per_point,
                "under_m2": self.under_m2, "under": list(self.under), "overlap_met": self.overlap_met,
                "resolution_m": self.map.resolution_m}


def _front_overlaps(strips: list[list[Photo]]) -> list[float]:
    out = []
    for s in strips:
        rects = [p.rectangle() for p in s]
        for a, b in itertools.pairwise(rects):
            out.append(float(a.intersection(b).area) / float(a.area))
    return out


def _side_overlaps(strips: list[list[Photo]]) -> list[float]:
    """For each strip, 1 - (offset to the nearest parallel strip on each side whose photos it overlaps) / W."""
    axes = []
    for s in strips:
        h = math.atan2(sum(math.sin(p.heading_rad) for p in s), sum(math.cos(p.heading_rad) for p in s))
        xs, ys = np.array([p.x_m for p in s]), np.array([p.y_m for p in s])
        c, sn = math.cos(h), math.sin(h)
        u = xs * c + ys * sn
        w = -xs * sn + ys * c
        axes.append((h, float(w.mean()), float(u.min() - 0.5 * s[0].height_m), float(u.max() + 0.5 * s[0].height_m),
                     s[0].width_m, xs, ys))
    out = []
    for i, (h, w0, u0, u1, width, _, _) in enumerate(axes):
        c, sn = math.cos(h), math.sin(h)
        best = {1: math.inf, -1: math.inf}
        for j, (h2, _, _, _, _, xs2, ys2) in enumerate(axes):
            if i == j or abs(math.remainder(h2 - h, math.pi)) > STRIP_TURN_RAD:
                continue
            u = xs2 * c + ys2 * sn
            w = -xs2 * sn + ys2 * c
            along = (u >= u0) & (u <= u1)
            if not np.any(along):
                continue
            off = float(w[along].mean()) - w0
            if abs(off) < 1e-6 or abs(off) >= width:
                continue
            side = 1 if off > 0 else -1
            best[side] = min(best[side], abs(off))
        for off in best.values():
            if math.isfinite(off):
                out.append(1.0 - off / width)
    return out


def measure_overlap(target: BaseGeometry, photos: Sequence[Photo], *, side_overlap: float, front_overlap: float,
                    resolution_m: float = 2.0, max_under: int = 10) -> OverlapResult:
    """The overlap ``photos`` achieve over ``target`` (local metres) against the requested overlaps."""
    n_side, n_front = whole_count(side_overlap), whole_count(front_overlap)
    minx, miny, maxx, maxy = target.bounds
    nx = max(1, math.ceil((maxx - minx) / resolution_m))
    ny = max(1, math.ceil((maxy - miny) / resolution_m))
    gx = minx + (np.arange(nx) + 0.5) * resolution_m
    gy = miny + (np.arange(ny) + 0.5) * resolution_m
    X, Y = np.meshgrid(gx, gy)
    shapely.prepare(target)
    inside = shapely.contains_xy(target, X, Y)
    counts = np.zeros((ny, nx), dtype=np.int32)
    strips_ok = np.zeros((ny, nx), dtype=np.int32)
    strips = strips_of(photos)
    for s in strips:
        local = np.zeros((ny, nx), dtype=np.int32)
        for p in s:
            r = 0.5 * math.hypot(p.width_m, p.height_m)
            j0, j1 = np.searchsorted(gx, p.x_m - r), np.searchsorted(gx, p.x_m + r)
            i0, i1 = np.searchsorted(gy, p.y_m - r), np.searchsorted(gy, p.y_m + r)
            if j0 >= j1 or i0 >= i1:
                continue
            dx, dy = X[i0:i1, j0:j1] - p.x_m, Y[i0:i1, j0:j1] - p.y_m
            c, sn = math.cos(p.heading_rad), math.sin(p.heading_rad)
            u, w = dx * c + dy * sn, -dx * sn + dy * c
            local[i0:i1, j0:j1] += (np.abs(u) <= 0.5 * p.height_m) & (np.abs(w) <= 0.5 * p.width_m)
        counts += local
        strips_ok += local >= n_front
    ok = inside & (strips_ok >= n_side)
    n_in = int(inside.sum())
    frac = float(ok.sum()) / n_in if n_in else 1.0
    seen = float((inside & (counts > 0)).sum()) / n_in if n_in else 1.0
    front = _front_overlaps(strips)
    side = _side_overlaps(strips)
    bad = inside & ~ok
    under, under_m2 = _under_pieces(X[bad], Y[bad], resolution_m, max_under)
    return OverlapResult(
        photos=len(photos), strips=len(strips), n_side=n_side, n_front=n_front, side_overlap=side_overlap,
        front_overlap=front_overlap, target_m2=float(target.area), fraction_at_overlap=frac, fraction_seen=seen,
        min_front_overlap=min(front) if front else None, min_side_overlap=min(side) if side else None,
        median_photos_per_point=float(np.median(counts[inside])) if n_in else 0.0,
        under=under, under_m2=under_m2, map=OverlapMap(minx, miny, resolution_m, counts, inside, ok))


def _under_pieces(xs: NDArray[np.float64], ys: NDArray[np.float64], res: float, limit: int
                  ) -> tuple[tuple[dict[str, float], ...], float]:
    """The grid cells under the requested overlap merged into pieces: the ``limit`` largest with their area (m²),
    centre and bounds (local metres), and the total area."""
    total = float(len(xs)) * res * res
    if len(xs) == 0:
        return (), 0.0
    if len(xs) > 40000:  # too many to merge quickly: one piece, its bounds
        return ({"area_m2": total, "x_m": float(xs.mean()), "y_m": float(ys.mean()),
                 "minx_m": float(xs.min()), "miny_m": float(ys.min()), "maxx_m": float(xs.max()),
                 "maxy_m": float(ys.max())},), total
    boxes = shapely.box(xs - 0.5 * res, ys - 0.5 * res, xs + 0.5 * res, ys + 0.5 * res)
    merged = shapely.union_all(boxes)
    parts = sorted(getattr(merged, "geoms", [merged]), key=lambda g: -g.area)[:limit]
    out = []
    for g in parts:
        b = g.bounds
        out.append({"area_m2": float(g.area), "x_m": float(g.centroid.x), "y_m": float(g.centroid.y),
                    "minx_m": b[0], "miny_m": b[1], "maxx_m": b[2], "maxy_m": b[3]})
    return tuple(out), total


def measure_missions(problem: Problem, waypoints: Sequence[Waypoints], *, resolution_m: float = 2.0
                     ) -> tuple[OverlapResult, tuple[Photo, ...]]:
    """The overlap the fleet's missions achieve: photos from each camera vehicle's waypoint camera plan
    (:func:`photos_for_waypoints`) measured over :func:`mapping_target` at the scenario's overlaps."""
    photos: list[Photo] = []
    for wp in waypoints:
        cam = problem.vehicle(wp.vehicle).footprint
        if isinstance(cam, CameraFootprint):
            photos.extend(photos_for_waypoints(wp, cam))
    result = measure_overlap(mapping_target(problem), photos, side_overlap=problem.mission.side_overlap,
                             front_overlap=problem.mission.front_overlap, resolution_m=resolution_m)
    return result, tuple(photos)
