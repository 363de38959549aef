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

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import LineString, Polygon
from shapely.geometry.base import BaseGeometry

from tic3_mav.plan.types import Trajectory

#: Default cross-track tolerance as a fraction of the footprint radius.
DEFAULT_TOLERANCE_FRACTION = 0.02
#: Default largest heading change one leg may span (radians): a turn keeps a point every 30°.
DEFAULT_MAX_TURN_RAD = math.radians(30.0)


@dataclass(frozen=True)
class CameraTrigger:
    """Camera distance triggering from waypoint ``index`` on: the camera fires every ``distance_m`` metres of
    flight along the legs that leave waypoint ``index`` and the following ones (``distance_m = 0``: it stops
    firing there), until the next trigger.

    The mission (:func:`tic3_mav.mission.to_mission`) emits it as ``MAV_CMD_DO_SET_CAM_TRIGG_DIST``
    (param1 = distance_m, param3 = 1: one photo at once when it starts) right after waypoint ``index``'s
    navigation item, so the firmware applies it as the vehicle leaves that waypoint (a DO item runs when the
    navigation item before it is reached)."""

    index: int
    distance_m: float

    def __post_init__(self) -> None:
        if not (self.index >= 0 and math.isfinite(self.distance_m) and self.distance_m >= 0):
            raise ValueError(f"camera trigger at waypoint {self.index}: distance {self.distance_m} m "
                             "(needs index >= 0 and a finite distance >= 0)")

    @property
    def on(self) -> bool:
        return self.distance_m > 0


@dataclass(frozen=True, eq=False)
class Waypoints:
    """One vehicle's waypoint sequence (local metres) with the times the plan passes each point.

    ``index`` are the indices of the waypoints in ``reference`` (the planned path they were taken from,
    possibly refined on arcs); ``max_deviation_m`` is the largest distance from a point of the reference
    path to the leg that replaces it.
    """

    vehicle: str
    t_s: NDArray[np.float64]
    x_m: NDArray[np.float64]
    y_m: NDArray[np.float64]
    heading_rad: NDArray[np.float64]
    index: NDArray[np.int64]
    tolerance_m: float
    max_deviation_m: float
    reference: Trajectory
    no_fly_splits: int = 0
    camera: tuple[CameraTrigger, ...] = ()
    """Where the camera starts / stops distance triggering (waypoint order, at most one per waypoint)."""

    @property
    def count(self) -> int:
        return len(self.t_s)

    def with_camera(self, triggers: Sequence[CameraTrigger]) -> Waypoints:
        """These waypoints with ``triggers`` as their camera plan (replacing any): sorted by waypoint, at most
        one per waypoint, every index a waypoint of this path."""
        out = tuple(sorted(triggers, key=lambda c: c.index))
        idx = [c.index for c in out]
        if len(set(idx)) != len(idx):
            raise ValueError(f"{self.vehicle}: two camera triggers at one waypoint ({idx})")
        if out and out[-1].index >= self.count:
            raise ValueError(f"{self.vehicle}: camera trigger at waypoint {out[-1].index}, the path has {self.count}")
        return replace(self, camera=out)

    def camera_legs_m(self) -> list[tuple[float, float]]:
        """(distance_m, length_m) of every stretch flown with the camera on, in path order."""
        out: list[tuple[float, float]] = []
        legs = self.leg_lengths_m
        for k, c in enumerate(self.camera):
            end = self.camera[k + 1].index if k + 1 < len(self.camera) else self.count - 1
            if c.on and end > c.index:
                out.append((c.distance_m, float(legs[c.index:end].sum())))
        return out

    def expected_photos(self) -> int:
        """Photos the camera plan takes on the waypoint path: one when triggering starts (param3 = 1), then
        one every ``distance_m`` along each stretch flown with the camera on."""
        return sum(1 + math.floor(length / d + 1e-9) for d, length in self.camera_legs_m())

    @property
    def xy(self) -> NDArray[np.float64]:
        return np.column_stack([self.x_m, self.y_m])

    @property
    def length_m(self) -> float:
        """Length of the straight-leg path, metres."""
        return float(np.hypot(np.diff(self.x_m), np.diff(self.y_m)).sum())

    @property
    def leg_lengths_m(self) -> NDArray[np.float64]:
        return np.hypot(np.diff(self.x_m), np.diff(self.y_m))

    def line(self) -> LineString:
        return LineString(self.xy)

    def as_trajectory(self) -> Trajectory:
        """The waypoint path as a Trajectory (straight legs, planned times at the waypoints, κ = 0).

        Headings are the planned ones at the waypoints (so the entry check still applies); the curvature
        array is zero, so evaluate it with ``check_curvature=False``."""
        return Trajectory(self.vehicle, self.t_s.copy(), self.x_m.copy(), self.y_m.copy(),
                          self.heading_rad.copy(), np.zeros(self.count))


def default_tolerance_m(footprint_radius_m: float) -> float:
    """The default cross-track tolerance: 2 % of the footprint radius."""
    return DEFAULT_TOLERANCE_FRACTION * footprint_radius_m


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
