"""Waypoints from trajectories: the straight-leg path a vehicle flies leg by leg.

``to_waypoints(trajectory, *, tolerance_m) -> Waypoints`` keeps a subset of the trajectory's samples so
that every point of the planned path lies within ``tolerance_m`` (cross-track) of the leg that replaces
it. Turns keep enough points: besides the tolerance, no leg may span more than ``max_turn_rad`` of
heading change, and no leg may enter a no-fly zone that the planned path between its ends avoided.

Frame: local metres (x east, y north); times in seconds from mission start. The "planned path" is the
trajectory's sampled polyline, refined on arcs whose samples are too sparse for the tolerance (the
refinement follows the circular arc each sample's heading implies), so the deviation reported is against
the path the evaluator measures, or a finer version of it.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import LineString, Polygon
from shapely.geometry.base import BaseGeometry

from tic3_mav.trajectory import CameraTrigger, Loiter, Trajectory, Waypoints

#: Default largest heading change one leg may span (radians): a turn keeps a point every 30°.
DEFAULT_MAX_TURN_RAD = math.radians(30.0)


def refine_arcs(trajectory: Trajectory, *, tolerance_m: float) -> Trajectory:
    """The trajectory with extra samples on arcs whose chords sag more than ``tolerance_m / 10``.

    Between two samples of one constant-curvature arc (the heading change is twice the angle between the
    first heading and the chord) new points lie exactly on that arc; where the curvature changes inside
    the interval, on the cubic Hermite curve matching both samples' positions and headings. Times are
    interpolated linearly."""
    x, y, h, t, k = (trajectory.x_m, trajectory.y_m, trajectory.heading_rad, trajectory.t_s,
                     trajectory.curvature_1_m)
    dx, dy = np.diff(x), np.diff(y)
    chord = np.hypot(dx, dy)
    phi = np.array([math.remainder(a, 2 * math.pi) for a in (np.arctan2(dy, dx) - h[:-1])])
    phi = np.where(chord > 1e-9, phi, 0.0)
    # The arc of turning angle 2φ over chord c has radius c / (2 sin φ) and sagitta c·tan(φ/2)/2.
    sag = 0.5 * chord * np.abs(np.tan(np.clip(phi, -1.5, 1.5) / 2.0))
    limit = max(tolerance_m / 10.0, 1e-9)
    # Only arcs the heading explains (|φ| < 1.5 rad, i.e. turning < 172° between samples) are refined.
    sag = np.where(np.abs(phi) < 1.5, sag, 0.0)
    if not np.any(sag > limit):
        return trajectory
    dh = np.diff(np.unwrap(h))
    xs, ys, hs, ts, ks = [x[:1]], [y[:1]], [h[:1]], [t[:1]], [k[:1]]
    for i in range(len(chord)):
        # Pieces of 1/m of the arc sag about sag/m²: choose m so they stay under the limit.
        m = 1 if sag[i] <= limit else math.ceil(math.sqrt(sag[i] / limit))
        if m > 1:
            u = np.arange(1, m) / m
            if abs(dh[i] - 2 * phi[i]) < 1e-3:
                # One constant-curvature arc: exact points on it.
                dist = chord[i] * np.sin(phi[i] * u) / math.sin(phi[i]) if abs(phi[i]) > 1e-12 else chord[i] * u
                ang = h[i] + phi[i] * u
                px, py = x[i] + dist * np.cos(ang), y[i] + dist * np.sin(ang)
                ph = h[i] + 2 * phi[i] * u
            else:
                # The curvature changes inside the interval (e.g. straight into a turn): a cubic Hermite curve
                # matching both positions and headings, tangents scaled to the arc length.
                half = 0.5 * dh[i]
                L = chord[i] * (half / math.sin(half) if abs(half) > 1e-9 else 1.0)
                h00, h10, h01, h11 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2
                px = h00 * x[i] + h10 * L * math.cos(h[i]) + h01 * x[i + 1] + h11 * L * math.cos(h[i + 1])
                py = h00 * y[i] + h10 * L * math.sin(h[i]) + h01 * y[i + 1] + h11 * L * math.sin(h[i + 1])
                ph = h[i] + dh[i] * u
            xs.append(px)
            ys.append(py)
            hs.append(ph)
            ts.append(t[i] + u * (t[i + 1] - t[i]))
            ks.append(np.full(m - 1, k[i]))
        xs.append(x[i + 1 : i + 2])
        ys.append(y[i + 1 : i + 2])
        hs.append(h[i + 1 : i + 2])
        ts.append(t[i + 1 : i + 2])
        ks.append(k[i + 1 : i + 2])
    return Trajectory(trajectory.vehicle, np.concatenate(ts), np.concatenate(xs), np.concatenate(ys),
                      np.concatenate(hs), np.concatenate(ks))


def _segment_distances(px: NDArray[np.float64], py: NDArray[np.float64], ax: float, ay: float,
                       bx: float, by: float) -> NDArray[np.float64]:
    """Distances of points (px, py) to the segment a-b."""
    vx, vy = bx - ax, by - ay
    L2 = vx * vx + vy * vy
    if L2 <= 1e-18:
        return np.hypot(px - ax, py - ay)
    u = np.clip(((px - ax) * vx + (py - ay) * vy) / L2, 0.0, 1.0)
    return np.hypot(px - (ax + u * vx), py - (ay + u * vy))


def _dedupe(tr: Trajectory) -> Trajectory:
    """Drop samples that repeat the previous position (zero-length legs), keeping the last one."""
    keep = np.concatenate([[True], np.hypot(np.diff(tr.x_m), np.diff(tr.y_m)) > 1e-9])
    keep[-1] = True
    if np.all(keep):
        return tr
    if keep.sum() < 2:
        keep[0] = keep[-1] = True
    return Trajectory(tr.vehicle, tr.t_s[keep], tr.x_m[keep], tr.y_m[keep], tr.heading_rad[keep],
                      tr.curvature_1_m[keep])


def to_waypoints(trajectory: Trajectory, *, tolerance_m: float, max_turn_rad: float = DEFAULT_MAX_TURN_RAD,
                 no_fly: Sequence[Polygon] | BaseGeometry | None = None) -> Waypoints:
    """Reduce a trajectory to waypoints whose legs stay within ``tolerance_m`` of the planned path.

    Douglas-Peucker on the (arc-refined) path, then two repairs that only add points: legs spanning more
    than ``max_turn_rad`` of heading change are split, and legs entering a no-fly polygon (``no_fly``)
    that the path between their ends avoided are split until they do not (at worst down to the path's
    own segments). First and last samples are always kept.
    """
    if not (tolerance_m > 0 and math.isfinite(tolerance_m)):
        raise ValueError(f"tolerance_m must be positive, got {tolerance_m}")
    ref = _dedupe(refine_arcs(trajectory, tolerance_m=tolerance_m))
    x, y = ref.x_m, ref.y_m
    n = len(x)
    line = LineString(ref.xy) if n >= 2 else None
    if line is None or line.length <= 1e-9:
        idx = np.array([0, n - 1], dtype=np.int64)
    else:
        simple = shapely.simplify(line, tolerance_m * 0.999, preserve_topology=False)
        idx = _match_indices(ref.xy, np.asarray(simple.coords))
    heading = np.unwrap(ref.heading_rad)

    # Repair 1: bound the heading change per leg, so turns get points every max_turn_rad.
    keep = list(idx)
    out = [keep[0]]
    for a, b in itertools.pairwise(keep):
        out.extend(_split_turns(heading, a, b, max_turn_rad))
    # A leg the turn split made is a new chord, not one Douglas-Peucker checked: split it again where the
    # path runs farthest from it until every point is within the tolerance.
    idx_list = [out[0]]
    for a, b in itertools.pairwise(out):
        idx_list.extend(_split_far(x, y, a, b, tolerance_m))

    # Repair 2: no leg may enter a no-fly zone that the path between its ends avoided.
    zones = _zones(no_fly)
    splits = 0
    if zones is not None:
        idx_list, splits = _repair_no_fly(ref, idx_list, zones)

    idx = np.asarray(idx_list, dtype=np.int64)
    dev = 0.0
    for a, b in itertools.pairwise(idx):
        if b - a > 1:
            d = _segment_distances(x[a + 1 : b], y[a + 1 : b], x[a], y[a], x[b], y[b])
            dev = max(dev, float(d.max()))
    return Waypoints(ref.vehicle, ref.t_s[idx], x[idx], y[idx], ref.heading_rad[idx], idx, float(tolerance_m),
                     dev, ref, splits)


def _match_indices(xy: NDArray[np.float64], coords: NDArray[np.float64]) -> NDArray[np.int64]:
    """Indices of the simplified line's vertices in the original vertex array, in path order."""
    out = [0]
    j = 1
    n = len(xy)
    for c in coords[1:-1]:
        while j < n - 1 and not (xy[j, 0] == c[0] and xy[j, 1] == c[1]):
            j += 1
        if j >= n - 1:
            break
        out.append(j)
        j += 1
    out.append(n - 1)
    return np.asarray(out, dtype=np.int64)


def _split_far(x: NDArray[np.float64], y: NDArray[np.float64], a: int, b: int, tolerance_m: float) -> list[int]:
    """Indices after ``a`` up to and including ``b`` such that every point lies within the tolerance of its leg
    (Douglas-Peucker on the one leg)."""
    if b - a <= 1:
        return [b]
    d = _segment_distances(x[a + 1 : b], y[a + 1 : b], x[a], y[a], x[b], y[b])
    k = int(np.argmax(d))
    if d[k] <= tolerance_m:
        return [b]
    m = a + 1 + k
    return _split_far(x, y, a, m, tolerance_m) + _split_far(x, y, m, b, tolerance_m)


def _split_turns(heading: NDArray[np.float64], a: int, b: int, max_turn_rad: float) -> list[int]:
    """Indices after ``a`` up to and including ``b`` such that no leg spans more than max_turn_rad."""
    if b - a <= 1:
        return [b]
    turned = float(np.abs(np.diff(heading[a : b + 1])).sum())
    if turned <= max_turn_rad:
        return [b]
    # Split where the cumulative turning reaches half.
    cum = np.cumsum(np.abs(np.diff(heading[a : b + 1])))
    m = a + 1 + int(np.searchsorted(cum, turned / 2.0))
    m = min(max(m, a + 1), b - 1)
    return _split_turns(heading, a, m, max_turn_rad) + _split_turns(heading, m, b, max_turn_rad)


def _zones(no_fly: Sequence[Polygon] | BaseGeometry | None) -> BaseGeometry | None:
    if no_fly is None:
        return None
    if isinstance(no_fly, BaseGeometry):
        return None if no_fly.is_empty else no_fly
    polys = [p for p in no_fly if not p.is_empty]
    if not polys:
        return None
    return shapely.union_all(polys)


def _inside_length(geom: BaseGeometry, zones: BaseGeometry) -> float:
    return float(geom.intersection(zones).length)


def _repair_no_fly(ref: Trajectory, idx: list[int], zones: BaseGeometry) -> tuple[list[int], int]:
    """Split legs that enter ``zones`` more than the path they replace, at the path point farthest away."""
    xy = ref.xy
    shapely.prepare(zones)
    out = [idx[0]]
    splits = 0
    stack: list[tuple[int, int]] = [(a, b) for a, b in itertools.pairwise(idx)][::-1]
    while stack:
        a, b = stack.pop()
        leg = LineString([xy[a], xy[b]])
        if b - a > 1 and zones.intersects(leg):
            leg_in = _inside_length(leg, zones)
            if leg_in > 1e-6 and leg_in > _inside_length(LineString(xy[a : b + 1]), zones) + 1e-6:
                d = _segment_distances(xy[a + 1 : b, 0], xy[a + 1 : b, 1], xy[a, 0], xy[a, 1], xy[b, 0], xy[b, 1])
                m = a + 1 + int(np.argmax(d))
                splits += 1
                stack.append((m, b))
                stack.append((a, m))
                continue
        out.append(b)
    return out, splits


def camera_triggers_for_coverage(waypoints: Waypoints, *, distance_m: float, area: BaseGeometry,
                                 footprint_radius_m: float) -> tuple[CameraTrigger, ...]:
    """The camera plan of a coverage mission: on (every ``distance_m``) from the first leg that sees ``area``
    (local metres, Ω without its holes), off on legs that do not (transits), on again when one does, and off at
    the last waypoint (the exit). A leg sees the area when its footprint strip (the leg grown by
    ``footprint_radius_m``) overlaps it by more than one footprint disk (a leg that only starts or ends at the
    area's edge overlaps it by about half a disk). No trigger when no leg sees the area."""
    if not (distance_m > 0 and math.isfinite(distance_m)):
        raise ValueError(f"trigger distance must be positive, got {distance_m}")
    shapely.prepare(area)
    xy = waypoints.xy
    disk_m2 = math.pi * footprint_radius_m**2
    out: list[CameraTrigger] = []
    on = False
    for i in range(waypoints.count - 1):
        strip = LineString([xy[i], xy[i + 1]]).buffer(footprint_radius_m, quad_segs=8)
        seen = bool(area.intersects(strip)) and float(area.intersection(strip).area) > disk_m2
        if seen != on:
            out.append(CameraTrigger(i, distance_m if seen else 0.0))
            on = seen
    if on:
        out.append(CameraTrigger(waypoints.count - 1, 0.0))
    return tuple(out)


def with_points_at(waypoints: Waypoints, t_s: Sequence[float], *, min_gap_s: float = 0.5) -> Waypoints:
    """The waypoints with a point added at each planned time of ``t_s`` (on the reference path, interpolated),
    unless a waypoint is already within ``min_gap_s`` of it: where a mapping lane's camera switches on or off,
    so the trigger item runs there, on the straight, with the vehicle already on the lane's heading (a turn
    vertex is reached still on the incoming course). An added point's acceptance (corners) is 0 (no turn) and
    its hold 0; the camera plan must be set after this (indices shift)."""
    if waypoints.camera:
        raise ValueError(f"{waypoints.vehicle}: add points before setting the camera plan")
    ref = waypoints.reference
    new_t = sorted(float(t) for t in t_s if waypoints.t_s[0] < t < waypoints.t_s[-1])
    keep = [t for t in new_t if np.min(np.abs(waypoints.t_s - t)) > min_gap_s]
    if not keep:
        return waypoints
    tt = np.asarray(keep)
    x, y = ref.position_at(tt)
    h = np.interp(tt, ref.t_s, np.unwrap(ref.heading_rad))
    idx = np.clip(np.searchsorted(ref.t_s, tt), 0, len(ref.t_s) - 1).astype(np.int64)
    order = np.argsort(np.concatenate([waypoints.t_s, tt]), kind="stable")

    def merged(a: NDArray[np.float64] | NDArray[np.int64], b: NDArray[np.float64] | NDArray[np.int64]):
        return np.concatenate([a, b])[order]

    acc = None if waypoints.acceptance_m is None else merged(waypoints.acceptance_m, np.zeros(len(tt)))
    hold = None if waypoints.hold_s is None else merged(waypoints.hold_s, np.zeros(len(tt)))
    return replace(waypoints, t_s=merged(waypoints.t_s, tt), x_m=merged(waypoints.x_m, x),
                   y_m=merged(waypoints.y_m, y), heading_rad=merged(waypoints.heading_rad, h),
                   index=merged(waypoints.index, idx), acceptance_m=acc, hold_s=hold)


def camera_triggers_between(waypoints: Waypoints, intervals_t_s: Sequence[tuple[float, float]], *,
                            distance_m: float) -> tuple[CameraTrigger, ...]:
    """The camera plan for stretches given as planned times (``[(t_on_s, t_off_s), ...]``, e.g. mapping lanes):
    on at the last waypoint at or before each ``t_on_s``, off at the first waypoint at or after its ``t_off_s``
    (so the whole stretch is photographed); stretches that touch after this rounding are merged. The camera is
    off at the last waypoint whatever the intervals."""
    if not (distance_m > 0 and math.isfinite(distance_m)):
        raise ValueError(f"trigger distance must be positive, got {distance_m}")
    t = waypoints.t_s
    spans: list[list[int]] = []
    for t_on, t_off in sorted(intervals_t_s):
        a = max(int(np.searchsorted(t, t_on + 1e-9, side="right")) - 1, 0)
        b = min(int(np.searchsorted(t, t_off - 1e-9, side="left")), waypoints.count - 1)
        if b <= a:
            continue
        if spans and a <= spans[-1][1]:
            spans[-1][1] = max(spans[-1][1], b)
        else:
            spans.append([a, b])
    out: list[CameraTrigger] = []
    for a, b in spans:
        out += [CameraTrigger(a, distance_m), CameraTrigger(b, 0.0)]
    return tuple(out)


#: The largest heading change one turn vertex replaces: a longer turn gets a vertex per quarter turn or less,
#: so a vertex's tangent points lie at most ρ·tan(45°) = ρ from it.
MAX_VERTEX_TURN_RAD = math.pi / 2


@dataclass(frozen=True)
class _Vertex:
    x_m: float
    y_m: float
    t_s: float
    heading_rad: float
    ref: int  # index in the reference path (the sample nearest the middle of the turn it replaces)
    turn_rad: float  # signed heading change of the turn it replaces (0: an end of the path)
    radius_m: float  # that turn's radius (0: an end)
    hold_s: float = 0.0  # a loiter of whole laps replaced by a hold here (hold_laps)
    loiter_turns: int = 0  # ... of this many laps
    loiter_cx_m: float = 0.0  # around this centre
    loiter_cy_m: float = 0.0
    loiter_radius_m: float = 0.0  # MAVLink sign: positive clockwise


def _turn_vertices(ref: Trajectory, max_vertex_turn_rad: float, *, hold_laps: bool = False,
                   max_loiter_radius_m: float | None = None) -> list[_Vertex]:
    """The path's ends and, for every turn (a run of samples turning one way), one vertex per sub-turn of at most
    ``max_vertex_turn_rad``: the intersection of the tangent lines at the sub-turn's two ends. ``hold_laps``: the
    whole laps of a turn of a full circle or more (a loiter: the plan waits) become a hold of their duration at
    the point where they begin and end (a multirotor hovers instead of circling)."""
    x, y, t = ref.x_m, ref.y_m, ref.t_s
    h = np.unwrap(ref.heading_rad)
    dh = np.diff(h)
    n = len(x)
    turning = np.abs(dh) > 1e-7
    out = [_Vertex(float(x[0]), float(y[0]), float(t[0]), float(h[0]), 0, 0.0, 0.0)]
    i = 0
    while i < n - 1:
        if not turning[i]:
            i += 1
            continue
        j = i
        while j < n - 1 and turning[j] and np.sign(dh[j]) == np.sign(dh[i]):
            j += 1
        total = float(h[j] - h[i])
        laps = int(abs(total) // (2 * math.pi)) if hold_laps else 0
        if laps:
            cum_abs = np.abs(h[i : j + 1] - h[i])
            e = i + int(np.searchsorted(cum_abs, laps * 2 * math.pi - 1e-6))
            e = min(max(e, i + 1), j)
            lap_m = float(np.hypot(np.diff(x[i : e + 1]), np.diff(y[i : e + 1])).sum())
            rho = lap_m / (laps * 2 * math.pi)
            if max_loiter_radius_m is not None and rho > max_loiter_radius_m:
                laps = 0  # wider than the autopilot's loiter stores: its laps are flown from turn vertices
        if laps:
            side = 1.0 if total > 0 else -1.0  # left (counter-clockwise): the centre is on the left
            cx, cy = float(x[i]) - side * rho * math.sin(h[i]), float(y[i]) + side * rho * math.cos(h[i])
            out.append(_Vertex(float(x[i]), float(y[i]), float(t[i]), float(h[i]), i, 0.0, 0.0,
                               hold_s=float(t[e] - t[i]), loiter_turns=laps, loiter_cx_m=cx, loiter_cy_m=cy,
                               loiter_radius_m=-side * rho))
            i = e
            total = float(h[j] - h[i])
            if abs(total) < 1e-6 or j <= i:
                i = j
                continue
        k = max(1, math.ceil(abs(total) / max_vertex_turn_rad - 1e-9))
        cum = h[i : j + 1] - h[i]
        bounds = [i] + [i + int(np.argmin(np.abs(cum - total * q / k))) for q in range(1, k)] + [j]
        for a, b in itertools.pairwise(bounds):
            if b <= a:
                continue
            ha, hb = float(h[a]), float(h[b])
            turn = hb - ha
            if abs(turn) < 1e-9:
                continue
            ca, sa, cb, sb = math.cos(ha), math.sin(ha), math.cos(hb), math.sin(hb)
            det = -ca * sb + sa * cb
            if abs(det) < 1e-12:
                continue
            rx, ry = float(x[b] - x[a]), float(y[b] - y[a])
            u = (-rx * sb + ry * cb) / det  # along the tangent at a
            vx, vy = float(x[a]) + u * ca, float(y[a]) + u * sa
            arc_m = float(np.hypot(np.diff(x[a : b + 1]), np.diff(y[a : b + 1])).sum())
            mid = a + int(np.argmin(np.abs(h[a : b + 1] - 0.5 * (ha + hb))))
            out.append(_Vertex(vx, vy, float(t[mid]), 0.5 * (ha + hb), mid, turn, arc_m / abs(turn)))
        i = j
    out.append(_Vertex(float(x[-1]), float(y[-1]), float(t[-1]), float(h[-1]), n - 1, 0.0, 0.0))
    return out


def planned_loiters(trajectory: Trajectory) -> tuple[Loiter, ...]:
    """The whole laps of the planned path's turns (where the plan waits), as :func:`to_corner_waypoints` with
    ``hold_laps`` finds them (``index``: the turn vertex they start at, before any simplification)."""
    verts = _turn_vertices(_dedupe(trajectory), MAX_VERTEX_TURN_RAD, hold_laps=True)
    return tuple(Loiter(k, v.loiter_cx_m, v.loiter_cy_m, v.loiter_radius_m, v.loiter_turns, v.hold_s)
                 for k, v in enumerate(verts) if v.loiter_turns > 0)


def _deviation_m(ref: Trajectory, vx: NDArray[np.float64], vy: NDArray[np.float64]) -> float:
    """The largest distance from a sample of the reference path to the vertex polyline."""
    if len(vx) < 2:
        return 0.0
    line = LineString(np.column_stack([vx, vy]))
    return float(shapely.distance(line, shapely.points(ref.x_m, ref.y_m)).max())


def to_corner_waypoints(trajectory: Trajectory, *, tolerance_m: float,
                        max_vertex_turn_rad: float = MAX_VERTEX_TURN_RAD,
                        no_fly: Sequence[Polygon] | BaseGeometry | None = None,
                        max_acceptance_m: float | None = None, hold_laps: bool = False,
                        clearance_m: float = 0.0, max_loiter_radius_m: float | None = None) -> Waypoints:
    """Waypoints at the turn vertices of a planned path of straight runs and constant-radius turns (Dubins), for
    autopilots that fly straight legs between waypoints and make the turn themselves.

    Every turn becomes the intersection of the straight lines entering and leaving it (one vertex per sub-turn
    of at most ``max_vertex_turn_rad``; a U-turn gets two), the path's ends are kept, and the vertex polyline is
    simplified (Douglas-Peucker) by ``tolerance_m``. A vertex's acceptance radius is ρ·tan(θ/2), the distance
    from the vertex to the points where the planned turn of radius ρ and angle θ begins and ends: an autopilot
    that starts its turn there (ArduPlane takes param2 as the distance at which the waypoint counts as reached,
    PX4 likewise) flies the planned turn. A leg that enters a no-fly zone the planned path between its ends
    avoided is replaced by points of the planned path (as :func:`to_waypoints` keeps them); so is a leg that comes
    closer to a no-fly zone than ``clearance_m`` where the planned path between its ends keeps more (less the
    tolerance): a turn vertex lies ρ·(1/cos(θ/2) - 1) outside its arc (0.41 ρ for 90°), and a fixed wing tracking
    the legs of a turn it can only just make swings out towards them, into a zone beside the turn.

    ``max_deviation_m`` is the largest distance from the planned path to the vertex polyline (at a turn, the
    turn's sagitta-like gap ρ·(1/cos(θ/2) - 1) and more where simplification dropped a vertex).

    ``hold_laps``: whole laps of a turn (the plan waits) become one loiter (:class:`Loiter`: NAV_LOITER_TURNS for a
    fixed wing, a hold for a multirotor), except laps wider than ``max_loiter_radius_m`` (ArduPilot stores at most
    2550 m), which keep their turn vertices: the plane flies the planned circles from waypoints, on time, instead of
    a loiter the autopilot would shrink.

    ``max_acceptance_m``: the largest acceptance radius the autopilot can hold (ArduPlane: 255 m). A vertex that
    needs more is replaced by the vertices of its turn cut into equal sub-turns (:func:`widest_sub_turn_rad`):
    of at most 2·atan(max/ρ), each within reach, so that the plane flies the planned turn, or wider ones where the
    plane, starting each sub-turn late, stays within ``tolerance_m`` of the planned turn.
    """
    if not (tolerance_m > 0 and math.isfinite(tolerance_m)):
        raise ValueError(f"tolerance_m must be positive, got {tolerance_m}")
    ref = _dedupe(trajectory)
    verts = _turn_vertices(ref, max_vertex_turn_rad, hold_laps=hold_laps, max_loiter_radius_m=max_loiter_radius_m)
    vx = np.array([v.x_m for v in verts])
    vy = np.array([v.y_m for v in verts])
    if len(verts) > 2:
        simple = shapely.simplify(LineString(np.column_stack([vx, vy])), tolerance_m * 0.999, preserve_topology=False)
        keep = set(int(k) for k in _match_indices(np.column_stack([vx, vy]), np.asarray(simple.coords)))
        keep |= {k for k, v in enumerate(verts) if v.hold_s > 0}  # a hold is never simplified away
        verts = [verts[k] for k in sorted(keep)]
    zones = _zones(no_fly)
    splits = 0
    if zones is not None:
        verts, splits = _corner_no_fly(ref, verts, zones, tolerance_m, clearance_m=clearance_m)
    vx = np.array([v.x_m for v in verts])
    vy = np.array([v.y_m for v in verts])
    idx = np.array([v.ref for v in verts], dtype=np.int64)
    # The turn each kept vertex stands for, from the polyline itself (simplification may merge turns).
    acc = np.zeros(len(verts))
    for k in range(1, len(verts) - 1):
        h_in = math.atan2(vy[k] - vy[k - 1], vx[k] - vx[k - 1])
        h_out = math.atan2(vy[k + 1] - vy[k], vx[k + 1] - vx[k])
        theta = abs(math.remainder(h_out - h_in, 2 * math.pi))
        rho = verts[k].radius_m if verts[k].radius_m > 0 else 0.0
        acc[k] = rho * math.tan(min(theta, 0.999 * math.pi) / 2.0)
    ts = np.array([v.t_s for v in verts])
    hs = np.array([v.heading_rad for v in verts])
    holds = np.array([v.hold_s for v in verts])
    loiters = tuple(Loiter(k, v.loiter_cx_m, v.loiter_cy_m, v.loiter_radius_m, v.loiter_turns, v.hold_s)
                    for k, v in enumerate(verts) if v.loiter_turns > 0)
    if max_acceptance_m is not None and np.any(acc > max_acceptance_m):
        keep_at = {lo.index: lo for lo in loiters}
        vx, vy, ts, hs, idx, acc, at = _split_wide_turns(vx, vy, ts, hs, idx, acc, [v.radius_m for v in verts],
                                                         max_acceptance_m, tolerance_m=tolerance_m)
        loiters = tuple(replace(keep_at[int(a)], index=k) for k, a in enumerate(at) if int(a) in keep_at)
        holds = np.zeros(len(vx))
        for lo in loiters:
            holds[lo.index] = lo.duration_s
    return Waypoints(ref.vehicle, ts, vx, vy, hs, idx, float(tolerance_m), _deviation_m(ref, vx, vy), ref, splits,
                     acceptance_m=acc, style="corners", hold_s=holds if np.any(holds > 0) else None,
                     loiters=loiters)


def widest_sub_turn_rad(radius_m: float, max_acceptance_m: float, tolerance_m: float = 0.0) -> float:
    """The widest sub-turn φ (rad, at most 90°) one vertex of a turn of radius ρ may stand for when the autopilot
    holds an acceptance radius of at most a = ``max_acceptance_m``: 2·atan(a/ρ), where a is the distance ρ·tan(φ/2)
    from the vertex to the planned turn's start (the plane flies the planned turn), or wider while the plane that
    starts the sub-turn a metres before the vertex, d = ρ·tan(φ/2) - a late, stays within ``tolerance_m`` of the
    planned turn: its turn is the planned arc moved d along the incoming leg, d·sin(φ) off the outgoing one.
    (A 2.5 km turn radius with ArduPlane's 255 m: 11.6° exact, 33° within 300 m.)"""
    rho = float(radius_m)
    exact = 2.0 * math.atan(max_acceptance_m / rho) if rho > 0 else math.pi / 2
    if exact >= math.pi / 2 or tolerance_m <= 0:
        return min(exact, math.pi / 2)

    def off(phi: float) -> float:
        return (rho * math.tan(phi / 2) - max_acceptance_m) * math.sin(phi)

    if off(math.pi / 2) <= tolerance_m:
        return math.pi / 2
    lo, hi = exact, math.pi / 2  # off() grows with φ on [exact, 90°]: bisect
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if off(mid) <= tolerance_m else (lo, mid)
    return lo


def _split_wide_turns(vx: NDArray[np.float64], vy: NDArray[np.float64], ts: NDArray[np.float64],
                      hs: NDArray[np.float64], idx: NDArray[np.int64], acc: NDArray[np.float64],
                      radius_m: list[float], max_acceptance_m: float, *,
                      tolerance_m: float = 0.0) -> tuple[NDArray[Any], ...]:
    """Vertices whose acceptance (ρ·tan(θ/2)) exceeds ``max_acceptance_m`` replaced by the outer vertices of their
    turn (the fillet of radius ρ tangent to both legs) cut into k equal sub-turns of at most
    :func:`widest_sub_turn_rad` each."""
    out: list[tuple[float, float, float, float, int, float, int]] = [
        (vx[0], vy[0], ts[0], hs[0], int(idx[0]), acc[0], 0)]
    n = len(vx)
    for k in range(1, n - 1):
        rho = radius_m[k]
        if not (acc[k] > max_acceptance_m and rho > 0):
            out.append((vx[k], vy[k], ts[k], hs[k], int(idx[k]), acc[k], k))
            continue
        h_in = math.atan2(vy[k] - vy[k - 1], vx[k] - vx[k - 1])
        h_out = math.atan2(vy[k + 1] - vy[k], vx[k + 1] - vx[k])
        turn = math.remainder(h_out - h_in, 2 * math.pi)
        parts = math.ceil(abs(turn) / widest_sub_turn_rad(rho, max_acceptance_m, tolerance_m) - 1e-9)
        if parts <= 1:
            out.append((vx[k], vy[k], ts[k], hs[k], int(idx[k]), min(acc[k], max_acceptance_m), k))
            continue
        d = rho * math.tan(abs(turn) / 2)  # vertex -> tangent points
        tx, ty = vx[k] - d * math.cos(h_in), vy[k] - d * math.sin(h_in)  # where the turn begins
        side = 1.0 if turn > 0 else -1.0  # left turn: centre on the left
        cx, cy = tx - side * rho * math.sin(h_in), ty + side * rho * math.cos(h_in)
        phi0 = math.atan2(ty - cy, tx - cx)
        step = turn / parts
        reach = rho / math.cos(step / 2)
        dt = 0.25 * min(ts[k] - ts[k - 1], ts[k + 1] - ts[k])
        for j in range(parts):
            a = phi0 + (j + 0.5) * step
            u = (j + 0.5) / parts
            out.append((cx + reach * math.cos(a), cy + reach * math.sin(a), ts[k] + (2 * u - 1) * dt,
                        h_in + (j + 0.5) * step, int(idx[k]), rho * math.tan(abs(step) / 2), -1))
    out.append((vx[-1], vy[-1], ts[-1], hs[-1], int(idx[-1]), acc[-1], n - 1))
    cols = list(zip(*out, strict=True))
    return (np.array(cols[0]), np.array(cols[1]), np.array(cols[2]), np.array(cols[3]),
            np.array(cols[4], dtype=np.int64), np.array(cols[5]), np.array(cols[6], dtype=np.int64))


def _corner_no_fly(ref: Trajectory, verts: list[_Vertex], zones: BaseGeometry, tolerance_m: float, *,
                   clearance_m: float = 0.0) -> tuple[list[_Vertex], int]:
    """Legs between vertices entering ``zones`` more than the planned path between them, or closer to them than
    ``clearance_m`` where the planned path keeps more: the stretch from the vertex before to the vertex after is
    replaced by points of the planned path, split until no leg enters."""
    shapely.prepare(zones)
    x, y = ref.x_m, ref.y_m
    h = ref.heading_rad
    out: list[_Vertex] = [verts[0]]
    splits = 0
    for a, b in itertools.pairwise(verts):
        leg = LineString([(a.x_m, a.y_m), (b.x_m, b.y_m)])
        lo, hi = min(a.ref, b.ref), max(a.ref, b.ref)
        near = clearance_m > 0 and hi - lo >= 1 and zones.dwithin(leg, clearance_m)
        if not (near or zones.intersects(leg)) or hi - lo < 1:
            out.append(b)
            continue
        planned = LineString(ref.xy[lo : hi + 1])
        planned_in = _inside_length(planned, zones)
        enters = _inside_length(leg, zones) > planned_in + 1e-6
        close = near and float(zones.distance(leg)) < min(clearance_m, float(zones.distance(planned))) - tolerance_m
        if not (enters or close):
            out.append(b)
            continue
        # The planned path between the two vertices' turns, as path samples (both ends on the path).
        sub = [lo]
        for p, q in itertools.pairwise([lo, hi]):
            sub.extend(_split_far(x, y, p, q, tolerance_m))
        sub_list, n_split = _repair_no_fly(ref, sub, zones)
        splits += 1 + n_split
        out.pop()
        out.extend(_Vertex(float(x[i]), float(y[i]), float(ref.t_s[i]), float(h[i]), int(i), 0.0, 0.0)
                   for i in sub_list)
        if b.ref != hi:
            out.append(b)
    # Adjacent duplicates (a vertex replaced by a sample at the same place) would make zero-length legs.
    clean = [out[0]]
    for v in out[1:]:
        if math.hypot(v.x_m - clean[-1].x_m, v.y_m - clean[-1].y_m) > 1e-6:
            clean.append(v)
    if len(clean) < 2:
        clean = [out[0], out[-1]]
    return clean, splits
