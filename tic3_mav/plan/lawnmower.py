"""The lawnmower baseline: what a QGroundControl Survey user would fly, done carefully.

Ω (minus what is already covered) is split among the vehicles in proportion to their sweep capacity
2·r·v·T (guillotine cuts: strips and recursive splits, tried in many orders and orientations); each vehicle
flies boustrophedon lanes at most 2r apart over its region with Dubins turns, and leaves its lanes when the
shortest no-fly-avoiding route to the exit would otherwise arrive late; a vehicle that would arrive early
loiters at the exit. A seeded search over layouts (cut order and orientation, lane direction, lane order,
lane-end inset) scores each layout with a raster estimate of the fleet's coverage; the best few are then
measured exactly with :func:`tic3_mav.evaluate.evaluate` and the best one that keeps every hard constraint
wins.

Frame: local metres (x east, y north); headings in radians CCW from east; times in seconds from mission
start. Deterministic for a given problem and seed as long as the time budget is not what stops the search
(``max_layouts`` bounds it independently of the machine).
"""

from __future__ import annotations

import itertools
import math
import random
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import LineString, MultiPolygon, Polygon
from shapely.geometry.base import BaseGeometry
from shapely.ops import unary_union

from tic3_mav.errors import PlanningError
from tic3_mav.evaluate import evaluate
from tic3_mav.plan.dubins import (
    DistanceField,
    Pose2,
    Route,
    Segment,
    _poses_along,
    distance_field,
    dubins_paths,
    dubins_to_point_paths,
    loiter_until,
    route_clear,
    route_to_trajectory,
    transit_route,
)
from tic3_mav.plan.safety import no_fly_margin_m, separation_margin_m
from tic3_mav.problem import Problem, Vehicle
from tic3_mav.trajectory import Plan, PlanStatus, Trajectory

METHOD = "lawnmower"


# --- Area allocation ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Cut:
    """One guillotine split: the first ``k`` vehicles of the group go to the right of a line heading
    ``angle_rad`` (so 0: they go south, π/2: east, π: north, 3π/2: west)."""

    k: int
    angle_rad: float


def _polys(g: BaseGeometry) -> list[Polygon]:
    if g.is_empty:
        return []
    if isinstance(g, Polygon):
        return [g]
    return [p for p in getattr(g, "geoms", []) if isinstance(p, Polygon) and not p.is_empty]


def _clean(g: BaseGeometry) -> BaseGeometry:
    """Only the areal part of ``g`` (drop the lines and points a cut can leave)."""
    ps = [p for p in _polys(g) if p.area > 0]
    if not ps:
        return Polygon()
    return ps[0] if len(ps) == 1 else MultiPolygon(ps)


def _halfplane(angle_rad: float, offset_m: float, centre: tuple[float, float], size_m: float) -> Polygon:
    """The half plane {w ≤ offset} (w across the direction ``angle_rad``, from ``centre``) as a big polygon."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    ux, uy, wx, wy = c, s, -s, c
    big = size_m
    pts = [(-big, -big), (big, -big), (big, offset_m), (-big, offset_m)]
    return Polygon([(centre[0] + a * ux + b * wx, centre[1] + a * uy + b * wy) for a, b in pts])


def split_by_area(region: BaseGeometry, fraction: float, angle_rad: float) -> tuple[BaseGeometry, BaseGeometry]:
    """Cut ``region`` by a line along ``angle_rad`` so the part below it has ``fraction`` of the area."""
    fraction = min(max(fraction, 0.0), 1.0)
    cx, cy = region.centroid.x, region.centroid.y
    minx, miny, maxx, maxy = region.bounds
    size = 4.0 * max(maxx - minx, maxy - miny, 1.0)
    coords = np.asarray(shapely.get_coordinates(region))
    w = -(coords[:, 0] - cx) * math.sin(angle_rad) + (coords[:, 1] - cy) * math.cos(angle_rad)
    lo, hi = float(w.min()), float(w.max())
    target = fraction * region.area
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if region.intersection(_halfplane(angle_rad, mid, (cx, cy), size)).area < target:
            lo = mid
        else:
            hi = mid
    below = _halfplane(angle_rad, 0.5 * (lo + hi), (cx, cy), size)
    return _clean(region.intersection(below)), _clean(region.difference(below))


def guillotine_regions(region: BaseGeometry, names: Sequence[str], weights: dict[str, float],
                       cuts: Sequence[Cut]) -> dict[str, BaseGeometry]:
    """Split ``region`` among ``names`` (in that order) by recursive cuts, areas ∝ ``weights``.

    ``cuts`` are consumed depth-first (group, then its lower part, then its upper part); a missing cut
    splits off the first vehicle horizontally. With every ``k == 1`` and one angle this is a strip split.
    """
    it = iter(cuts)
    out: dict[str, BaseGeometry] = {}

    def rec(reg: BaseGeometry, group: list[str]) -> None:
        if len(group) == 1:
            out[group[0]] = reg
            return
        cut = next(it, Cut(1, 0.0))
        k = min(max(cut.k, 1), len(group) - 1)
        wa = sum(weights[n] for n in group[:k])
        wt = sum(weights[n] for n in group)
        a, b = split_by_area(reg, wa / wt if wt > 0 else k / len(group), cut.angle_rad)
        rec(a, group[:k])
        rec(b, group[k:])

    rec(region, list(names))
    return out


def sweep_weights(problem: Problem) -> dict[str, float]:
    """Each vehicle's sweep capacity 2·r·v·T (m²): the share of Ω it is given."""
    return {v.name: v.sweep_capacity_m2 for v in problem.vehicles}


def _free_area(problem: Problem, covered: BaseGeometry | None) -> BaseGeometry:
    area: BaseGeometry = problem.area
    if covered is not None and not covered.is_empty:
        rest = _clean(area.difference(covered))
        if rest.area > 1e-6 * area.area:
            area = rest
    return area


# --- Lanes and routes ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Sweep:
    """How one vehicle sweeps its region: lane direction, lane order, where lanes stop short of the edge."""

    angle_rad: float
    reverse: bool  # lanes taken from high w to low w
    flip: bool  # the first lane is flown against the lane direction
    inset_frac: float  # lane ends stop this fraction of r inside the region


def _rotate(x: NDArray[np.float64] | float, y: NDArray[np.float64] | float, angle: float):
    c, s = math.cos(angle), math.sin(angle)
    return x * c + y * s, -x * s + y * c


def _unrotate(u: float, w: float, angle: float) -> tuple[float, float]:
    c, s = math.cos(angle), math.sin(angle)
    return u * c - w * s, u * s + w * c


def lanes(region: BaseGeometry, fly: BaseGeometry, radius_m: float, sweep: Sweep
          ) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """Boustrophedon lane segments ((x0, y0), (x1, y1)) over ``region``, in flying order.

    Lanes run along ``sweep.angle_rad``, evenly spaced at most 2r apart across the region's extent (the
    first and last half a spacing inside), clipped to ``fly`` (where the vehicle may fly), their ends moved
    ``inset_frac``·r inwards; alternate lanes are flown in opposite directions.
    """
    if region.is_empty:
        return []
    coords = np.asarray(shapely.get_coordinates(region))
    u, w = _rotate(coords[:, 0], coords[:, 1], sweep.angle_rad)
    wmin, wmax = float(w.min()), float(w.max())
    umin, umax = float(u.min()) - 10.0, float(u.max()) + 10.0
    width = wmax - wmin
    n = max(1, math.ceil(width / (2.0 * radius_m) - 1e-9))
    spacing = width / n
    offsets = [wmin + spacing * (i + 0.5) for i in range(n)]
    if sweep.reverse:
        offsets.reverse()
    target = region.intersection(fly) if fly is not None else region
    inset = sweep.inset_frac * radius_m
    out = []
    forward = not sweep.flip
    for wo in offsets:
        a = _unrotate(umin, wo, sweep.angle_rad)
        b = _unrotate(umax, wo, sweep.angle_rad)
        inter = LineString([a, b]).intersection(target)
        segs = []
        for g in getattr(inter, "geoms", [inter]):
            if g.is_empty or g.geom_type != "LineString" or g.length <= 0:
                continue
            cs = np.asarray(g.coords)
            uu, _ = _rotate(cs[:, 0], cs[:, 1], sweep.angle_rad)
            u0, u1 = float(uu.min()), float(uu.max())
            if u1 - u0 > 2 * inset:
                u0, u1 = u0 + inset, u1 - inset
            else:
                u0 = u1 = 0.5 * (u0 + u1)
            segs.append((u0, u1))
        segs.sort()
        if not forward:
            segs = [(u1, u0) for u0, u1 in reversed(segs)]
        for s0, s1 in segs:
            out.append((_unrotate(s0, wo, sweep.angle_rad), _unrotate(s1, wo, sweep.angle_rad)))
        if segs:
            forward = not forward
    return out


@dataclass
class _Ctx:
    """Per-problem precomputed geometry shared by every route built in a search."""

    problem: Problem
    obstacles: dict[str, BaseGeometry]  # per vehicle: no-fly zones grown by its margin (+ outside of Ω if kept in)
    fly: dict[str, BaseGeometry]  # per vehicle: where lanes may lie
    exit_field: dict[str, DistanceField] = field(default_factory=dict)
    separation_m: float = 0.0  # planned distance between same-altitude vehicles (d_safe + margin)


def planned_margins(problem: Problem) -> tuple[float, dict[str, float]]:
    """Safety margins the baseline plans with, the same as the TIC³ planner's (so both are compared on
    equal terms): metres beyond d_safe between same-altitude vehicles, and per vehicle the clearance kept
    from the no-fly zones (reduced for a vehicle whose entry or exit lies closer than that)."""

    nofly = problem.no_fly_union
    margins = {}
    for v in problem.vehicles:
        m = no_fly_margin_m(problem, v)
        if not nofly.is_empty:
            near = min(nofly.distance(shapely.Point(v.entry.x_m, v.entry.y_m)),
                       nofly.distance(shapely.Point(v.exit.x_m, v.exit.y_m)))
            m = min(m, 0.9 * float(near))
        margins[v.name] = max(0.0, m)
    return separation_margin_m(problem), margins


def _make_ctx(problem: Problem) -> _Ctx:
    sep_margin, nofly_margin = planned_margins(problem)
    outside: list[BaseGeometry] = [problem.outside_area()] if problem.planner.keep_inside_area else []
    obstacles: dict[str, BaseGeometry] = {}
    fly = {}
    for v in problem.vehicles:
        grown = [z.polygon.buffer(nofly_margin[v.name], join_style="mitre") if nofly_margin[v.name] > 0
                 else z.polygon for z in problem.no_fly]
        parts = grown + outside
        obs = unary_union(parts) if parts else Polygon()
        shapely.prepare(obs)
        obstacles[v.name] = obs
        margin = 1.2 * v.turn_radius_m
        allowed: BaseGeometry = problem.area.buffer(2.0 * v.footprint_radius_m)
        if problem.planner.keep_inside_area:
            allowed = problem.area.buffer(-margin)
        if problem.no_fly:
            allowed = allowed.difference(problem.no_fly_union.buffer(margin + nofly_margin[v.name]))
        fly[v.name] = allowed
    fields = {v.name: distance_field((v.exit.x_m, v.exit.y_m), obstacles[v.name], margin_m=3.0 * v.turn_radius_m)
              for v in problem.vehicles}
    return _Ctx(problem, obstacles, fly, fields, problem.d_safe_m + sep_margin)


def _connect(pose: Pose2, goal: Pose2, v: Vehicle, ctx: _Ctx) -> Route | None:
    for r in dubins_paths(pose, goal, v.turn_radius_m)[:4]:
        if route_clear(r, ctx.obstacles[v.name]):
            return r
    return transit_route(pose, (goal[0], goal[1]), v.turn_radius_m, ctx.obstacles[v.name], goal_heading=goal[2])


def _exit_route(pose: Pose2, v: Vehicle, ctx: _Ctx) -> Route | None:
    ex = (v.exit.x_m, v.exit.y_m)
    if v.exit.heading_rad is None:
        for r in dubins_to_point_paths(pose, ex, v.turn_radius_m):
            if route_clear(r, ctx.obstacles[v.name]):
                return r
        return transit_route(pose, ex, v.turn_radius_m, ctx.obstacles[v.name])
    return _connect(pose, (ex[0], ex[1], v.exit.heading_rad), v, ctx)


def _exit_estimate(pose: Pose2, v: Vehicle, ctx: _Ctx) -> float:
    """Length (m) of the route to the exit from ``pose``: exact when the direct Dubins path is clear, else the
    polyline around the inflated no-fly zones plus a quarter circle per corner turned (an estimate)."""
    ex = (v.exit.x_m, v.exit.y_m)
    if v.exit.heading_rad is None:
        direct = dubins_to_point_paths(pose, ex, v.turn_radius_m)[0]
    else:
        direct = dubins_paths(pose, (ex[0], ex[1], v.exit.heading_rad), v.turn_radius_m)[0]
    if route_clear(direct, ctx.obstacles[v.name]):
        return direct.length_m
    return ctx.exit_field[v.name].distance_m((pose[0], pose[1])) + math.pi * v.turn_radius_m


@dataclass(frozen=True)
class VehicleRoute:
    """A vehicle's whole route (entry to exit) and how it was made."""

    vehicle: str
    route: Route
    lanes_total: int
    lanes_flown: float
    sweep_m: float  # metres flown before heading to the exit
    loiter_s: float
    on_time: bool


def sweep_route(v: Vehicle, region: BaseGeometry, sweep: Sweep, ctx: _Ctx, *, loiter_at: str = "exit"
                ) -> VehicleRoute | None:
    """Entry → boustrophedon lanes over ``region`` → exit, cut so the exit is reached on time.

    The lanes are followed until the shortest clear route to the exit (Dubins, around the no-fly zones)
    would make the vehicle late; the cut point is found by bisection. A vehicle that would arrive early
    loiters (``loiter_at`` "exit": circles at the exit; "sweep_end": circles where it leaves its lanes).
    Returns None when even the route to the exit cannot be made clear.
    """
    start: Pose2 = (v.entry.x_m, v.entry.y_m, v.entry.heading_rad)
    lane_list = lanes(region, ctx.fly[v.name], v.footprint_radius_m, sweep)
    segs: list[Segment] = []
    stations = [0.0]
    pose = start
    total = 0.0
    for a, b in lane_list:
        hdg = math.atan2(b[1] - a[1], b[0] - a[0]) if a != b else pose[2]
        leg = _connect(pose, (a[0], a[1], hdg), v, ctx)
        if leg is None:
            continue
        segs.extend(leg.segments)
        total += leg.length_m
        stations.append(total)
        length = math.dist(a, b)
        if length > 0:
            segs.append(Segment(0.0, length))
            total += length
        stations.append(total)
        pose = (a[0], a[1], hdg) if length == 0 else (b[0], b[1], hdg)
    route = Route(start, tuple(segs))
    budget = v.speed_m_s * v.task_s

    def cost(s_m: float) -> float:
        return s_m + _exit_estimate(route.pose_at(s_m), v, ctx)

    # The last station from which the exit is (by the estimate) still reached in time, then bisection
    # inside the next lane or turn; the real exit route then corrects the cut until it is on time.
    lo_i, hi_i = 0, len(stations)
    while hi_i - lo_i > 1:
        mid_i = (lo_i + hi_i) // 2
        if cost(stations[mid_i]) <= budget:
            lo_i = mid_i
        else:
            hi_i = mid_i
    cut = stations[lo_i]
    if hi_i < len(stations):
        lo, hi = stations[lo_i], stations[hi_i]
        for _ in range(14):
            mid = 0.5 * (lo + hi)
            if cost(mid) <= budget:
                lo = mid
            else:
                hi = mid
        cut = lo
    head, tail = route.truncated(cut), None
    for _ in range(8):
        head = route.truncated(cut)
        tail = _exit_route(head.end_pose(), v, ctx)
        if tail is None:
            if cut <= 0:
                break
            cut = max(0.0, cut - 5.0 * v.turn_radius_m)
            continue
        late_m = head.length_m + tail.length_m - budget
        if late_m <= 0 or cut <= 0:
            break
        cut = max(0.0, cut - late_m - 0.1 * v.speed_m_s)
    if tail is None:
        return None
    lanes_flown = cut_lanes(stations, cut)
    full = head.then(tail)
    arrive = v.entry.t_s + full.length_m / v.speed_m_s
    loiter_s = 0.0
    if v.exit.t_s - arrive > v.exit.time_tolerance_s:
        try:
            longer = loiter_until(full, speed_m_s=v.speed_m_s, t0_s=v.entry.t_s, due_t_s=v.exit.t_s,
                                  tolerance_s=v.exit.time_tolerance_s, radius_m=v.turn_radius_m,
                                  obstacles=ctx.obstacles[v.name],
                                  at_m=head.length_m if loiter_at == "sweep_end" else None,
                                  keep_end_heading=v.exit.heading_rad is not None)
            loiter_s = (longer.length_m - full.length_m) / v.speed_m_s
            full = longer
        except ValueError:
            pass
    arrive = v.entry.t_s + full.length_m / v.speed_m_s
    on_time = abs(arrive - v.exit.t_s) <= v.exit.time_tolerance_s
    return VehicleRoute(v.name, full, len(lane_list), lanes_flown, cut, loiter_s, on_time)


def cut_lanes(stations: Sequence[float], cut_m: float) -> float:
    """How many lanes were flown before leaving at ``cut_m`` (stations: 0, then lane start/end pairs)."""
    done = 0.0
    for i in range(1, len(stations) - 1, 2):
        s0, s1 = stations[i], stations[i + 1]
        if cut_m >= s1:
            done += 1.0
        elif cut_m > s0:
            done += (cut_m - s0) / max(s1 - s0, 1e-9)
    return done


# --- Raster estimate of coverage (the search's score; the exact figure comes from evaluate) -------------


@dataclass
class _Raster:
    x0: float
    y0: float
    cell_m: float
    inside: NDArray[np.bool_]  # cells whose centre lies in Ω
    seen0: NDArray[np.bool_]  # cells already covered before planning
    templates: dict[str, NDArray[np.int64]]  # per vehicle: (m, 2) cell offsets within the footprint

    @property
    def n_inside(self) -> int:
        return int(self.inside.sum())


def _make_raster(problem: Problem, covered: BaseGeometry | None) -> _Raster:
    rmin = min(v.footprint_radius_m for v in problem.vehicles)
    minx, miny, maxx, maxy = problem.area.bounds
    cell = max(rmin / 4.0, math.sqrt((maxx - minx) * (maxy - miny) / 60_000.0))
    nx = max(1, math.ceil((maxx - minx) / cell))
    ny = max(1, math.ceil((maxy - miny) / cell))
    xs = minx + (np.arange(nx) + 0.5) * cell
    ys = miny + (np.arange(ny) + 0.5) * cell
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    inside = shapely.contains_xy(problem.area, gx, gy)
    seen0 = np.zeros_like(inside)
    if covered is not None and not covered.is_empty:
        seen0 = shapely.contains_xy(covered, gx, gy) & inside
    templates = {}
    for v in problem.vehicles:
        k = math.ceil(v.footprint_radius_m / cell)
        di, dj = np.meshgrid(np.arange(-k, k + 1), np.arange(-k, k + 1), indexing="ij")
        m = (di * cell) ** 2 + (dj * cell) ** 2 <= v.footprint_radius_m**2
        templates[v.name] = np.column_stack([di[m], dj[m]])
    return _Raster(minx, miny, cell, inside, seen0, templates)


def _route_cells(route: Route, v: Vehicle, ras: _Raster) -> NDArray[np.bool_]:
    """Flat boolean mask of the raster cells of Ω seen along the route."""
    step = max(ras.cell_m, v.footprint_radius_m / 3.0)
    n = max(2, math.ceil(route.length_m / step) + 1)
    s = np.linspace(0.0, route.length_m, n)
    x, y, _h, _k = _poses_along(route, s)
    nx, ny = ras.inside.shape
    i = np.floor((x - ras.x0) / ras.cell_m).astype(np.int64)
    j = np.floor((y - ras.y0) / ras.cell_m).astype(np.int64)
    t = ras.templates[v.name]
    pad = int(np.abs(t).max()) + 1
    near = (i >= -pad) & (i < nx + pad) & (j >= -pad) & (j < ny + pad)  # farther points see no cell
    pts = np.zeros((nx + 2 * pad, ny + 2 * pad), dtype=bool)
    pts[i[near] + pad, j[near] + pad] = True
    pi, pj = np.nonzero(pts)
    hit = np.zeros(nx * ny, dtype=bool)
    ii = (pi[:, None] - pad + t[None, :, 0]).ravel()
    jj = (pj[:, None] - pad + t[None, :, 1]).ravel()
    ok = (ii >= 0) & (ii < nx) & (jj >= 0) & (jj < ny)
    hit[ii[ok] * ny + jj[ok]] = True
    return hit & ras.inside.ravel()


def _score(cells: Sequence[NDArray[np.bool_]], ras: _Raster) -> float:
    seen = ras.seen0.ravel().copy()
    for c in cells:
        seen |= c
    return float(seen.sum()) / max(ras.n_inside, 1)


# --- Separation between same-altitude vehicles --------------------------------------------------------


def _positions(route: Route, v: Vehicle, t: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    s = np.clip((t - v.entry.t_s) * v.speed_m_s, 0.0, route.length_m)
    x, y, _h, _k = _poses_along(route, s)
    return x, y


def _min_sep(a: VehicleRoute, b: VehicleRoute, problem: Problem, dt_s: float = 1.0) -> float:
    va, vb = problem.vehicle(a.vehicle), problem.vehicle(b.vehicle)
    lo = max(va.entry.t_s, vb.entry.t_s)
    hi = min(va.entry.t_s + a.route.length_m / va.speed_m_s, vb.entry.t_s + b.route.length_m / vb.speed_m_s)
    if hi < lo:
        return math.inf
    t = np.arange(lo, hi + dt_s, dt_s)
    xa, ya = _positions(a.route, va, t)
    xb, yb = _positions(b.route, vb, t)
    return float(np.min(np.hypot(xa - xb, ya - yb)))


def _prefer_union(options: dict[str, list[tuple[float, VehicleRoute, Sweep, NDArray[np.bool_]]]],
                  ras: _Raster, rounds: int = 2) -> None:
    """Reorder each vehicle's options (in place) so the first is the one adding most to the fleet's union.

    Coordinate ascent from every vehicle's own best: a sweep that mostly re-sees a neighbour's ground
    loses to one that sees new ground. On-time options always rank before late ones.
    """
    names = list(options)
    pick = {n: 0 for n in names}
    base = ras.seen0.ravel()
    for _ in range(rounds):
        changed = False
        for n in names:
            others = base.copy()
            for m in names:
                if m != n:
                    others |= options[m][pick[m]][3]
            gains = [float((o[3] & ~others).sum()) - (0.0 if o[1].on_time else 1e9) for o in options[n]]
            best = int(np.argmax(gains))
            if gains[best] > gains[pick[n]]:
                pick[n] = best
                changed = True
        if not changed:
            break
    for n in names:
        if pick[n]:
            opts = options[n]
            options[n] = [opts[pick[n]], *opts[:pick[n]], *opts[pick[n] + 1:]]


def _choose_separated(options: dict[str, list[tuple[float, VehicleRoute, Sweep, NDArray[np.bool_]]]],
                      problem: Problem, pairs: list[tuple[str, str]], need_m: float) -> dict[str, int] | None:
    """Each vehicle's best option such that every same-altitude pair stays ≥ ``need_m`` apart (d_safe + margin).

    Depth-first over the vehicles that share an altitude, options best first; None when no combination
    keeps them apart (within a bounded number of tries).
    """
    choice = {name: 0 for name in options}
    involved = sorted({n for p in pairs for n in p}, key=lambda n: [v.name for v in problem.vehicles].index(n))
    if not involved:
        return choice
    partners = {n: {b if a == n else a for a, b in pairs if n in (a, b)} for n in involved}
    need = need_m
    budget = [2000]
    sep_cache: dict[tuple[str, int, str, int], bool] = {}

    def ok(a: str, ia: int, b: str, ib: int) -> bool:
        key = (a, ia, b, ib) if a < b else (b, ib, a, ia)
        if key not in sep_cache:
            budget[0] -= 1
            sep_cache[key] = _min_sep(options[a][ia][1], options[b][ib][1], problem) >= need
        return sep_cache[key]

    def rec(k: int) -> bool:
        if k == len(involved):
            return True
        n = involved[k]
        for i in range(len(options[n])):
            if budget[0] <= 0:
                return False
            if all(ok(n, i, m, choice[m]) for m in partners[n] if m in involved[:k]):
                choice[n] = i
                if rec(k + 1):
                    return True
        return False

    return choice if rec(0) else None


def _same_altitude_pairs(problem: Problem) -> list[tuple[str, str]]:
    return [(a.name, b.name) for a, b in itertools.combinations(problem.vehicles, 2)
            if math.isclose(a.altitude_m, b.altitude_m, abs_tol=1e-6)]


# --- The search ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Layout:
    """One candidate split of Ω: the order vehicles are cut in and the cuts."""

    order: tuple[str, ...]
    cuts: tuple[Cut, ...]
    weight_factors: tuple[float, ...] = ()


@dataclass
class _Candidate:
    score: float
    layout: Layout
    regions: dict[str, BaseGeometry]
    routes: dict[str, VehicleRoute]
    sweeps: dict[str, Sweep]


def _region_angles(region: BaseGeometry) -> list[float]:
    """Lane directions worth trying for a region: along its longest side, then across it."""
    if region.is_empty:
        return [0.0]
    rect = region.minimum_rotated_rectangle
    cs = np.asarray(rect.exterior.coords) if isinstance(rect, Polygon) else np.zeros((3, 2))
    e1, e2 = cs[1] - cs[0], cs[2] - cs[1]
    long_edge = e1 if np.hypot(*e1) >= np.hypot(*e2) else e2
    a = math.atan2(long_edge[1], long_edge[0]) % math.pi
    return [a, (a + math.pi / 2) % math.pi]


SOUTH_FIRST, WEST_FIRST = 0.0, 1.5 * math.pi


def _side_strip_layouts(problem: Problem) -> list[Layout]:
    """One vehicle takes a full-width strip along one side of Ω; the others share the rest in strips
    across it, in their natural order (e.g. a long-endurance plane sweeping the north edge)."""
    mid = {v.name: ((v.entry.x_m + v.exit.x_m) / 2, (v.entry.y_m + v.exit.y_m) / 2) for v in problem.vehicles}
    names = [v.name for v in problem.vehicles]
    n = len(names)
    if n < 3:
        return []
    out = []
    for name in names:
        others = [m for m in names if m != name]
        by_x = sorted(others, key=lambda m: mid[m][0])
        by_y = sorted(others, key=lambda m: mid[m][1])
        across_x = tuple(Cut(1, WEST_FIRST) for _ in range(n - 2))
        across_y = tuple(Cut(1, SOUTH_FIRST) for _ in range(n - 2))
        out.append(Layout((*by_x, name), (Cut(n - 1, SOUTH_FIRST), *across_x)))  # name along the north edge
        out.append(Layout((name, *by_x), (Cut(1, SOUTH_FIRST), *across_x)))  # south edge
        out.append(Layout((name, *by_y), (Cut(1, WEST_FIRST), *across_y)))  # west edge
        out.append(Layout((*by_y, name), (Cut(n - 1, WEST_FIRST), *across_y)))  # east edge
    return out


def _natural_orders(problem: Problem) -> list[tuple[tuple[str, ...], float]]:
    """Vehicle orders a user would pick: by the east (x) or north (y) position of the middle of each
    vehicle's entry and exit, for strips across that axis."""
    mid = {v.name: ((v.entry.x_m + v.exit.x_m) / 2, (v.entry.y_m + v.exit.y_m) / 2) for v in problem.vehicles}
    by_x = tuple(sorted(mid, key=lambda n: mid[n][0]))
    by_y = tuple(sorted(mid, key=lambda n: mid[n][1]))
    return [(by_x, WEST_FIRST), (by_y, SOUTH_FIRST)]


def _structured_layouts(problem: Problem, rng: random.Random, *, cap: int = 600) -> list[Layout]:
    """Strip splits and balanced two-level splits: the natural orders first, then (shuffled) every order
    for small fleets or ``cap`` random orders for large ones."""
    names = [v.name for v in problem.vehicles]
    n = len(names)
    first: list[Layout] = []
    for order, ang in _natural_orders(problem):
        first.append(Layout(order, tuple(Cut(1, ang) for _ in range(n - 1))))
        if n >= 3:
            k = n // 2
            first.append(Layout(order, (Cut(k, ang), *(Cut(max(1, m // 2), ang) for m in (k, n - k) if m > 1))))
    first += _side_strip_layouts(problem)
    if math.factorial(n) <= cap // 4:
        orders = [tuple(p) for p in itertools.permutations(names)]
    else:
        orders = []
        for _ in range(cap // 4):
            shuffled = names[:]
            rng.shuffle(shuffled)
            orders.append(tuple(shuffled))
    rest: list[Layout] = []
    for perm in orders:
        for ang in (math.pi / 2, 0.0):
            rest.append(Layout(perm, tuple(Cut(1, ang) for _ in range(n - 1))))
        if n >= 3:
            k = n // 2
            for a1, a2 in ((math.pi / 2, 0.0), (0.0, math.pi / 2)):
                rest.append(Layout(perm, (Cut(k, a1), *(Cut(max(1, m // 2), a2) for m in (k, n - k) if m > 1))))
    rng.shuffle(rest)
    return first + rest


def _random_layout(names: list[str], rng: random.Random) -> Layout:
    perm = names[:]
    rng.shuffle(perm)
    cuts = []
    for _ in range(len(names) - 1):
        cuts.append(Cut(rng.randint(1, max(1, len(names) - 1)),
                        rng.choice([0.0, math.pi / 2, math.pi, 1.5 * math.pi, rng.uniform(0, 2 * math.pi)])))
    factors = tuple(rng.uniform(0.75, 1.3) for _ in names)
    return Layout(tuple(perm), tuple(cuts), factors)


def _mutate(layout: Layout, names: list[str], rng: random.Random) -> Layout:
    """A neighbour of ``layout``: region sizes rescaled, a cut turned or moved, or two vehicles swapped."""
    order = list(layout.order)
    cuts = list(layout.cuts) or [Cut(1, 0.0) for _ in range(len(names) - 1)]
    factors = list(layout.weight_factors) or [1.0] * len(order)
    move = rng.random()
    if move < 0.5 or len(order) < 2:
        i = rng.randrange(len(factors))
        factors[i] = min(2.0, max(0.5, factors[i] * math.exp(rng.gauss(0.0, 0.12))))
    elif move < 0.7 and cuts:
        i = rng.randrange(len(cuts))
        ang = (cuts[i].angle_rad + rng.gauss(0.0, 0.15) if rng.random() < 0.6 else
               rng.choice([0.0, math.pi / 2, math.pi, 1.5 * math.pi]))
        cuts[i] = Cut(cuts[i].k, ang % (2 * math.pi))
    elif move < 0.85 and cuts:
        i = rng.randrange(len(cuts))
        cuts[i] = Cut(rng.randint(1, max(1, len(names) - 1)), cuts[i].angle_rad)
    else:
        i, j = rng.sample(range(len(order)), 2)
        order[i], order[j] = order[j], order[i]
        factors[i], factors[j] = factors[j], factors[i]
    return Layout(tuple(order), tuple(cuts), tuple(factors))


def _sweeps_for(region: BaseGeometry, rng: random.Random | None) -> list[Sweep]:
    angles = _region_angles(region)
    insets = (0.35,) if rng is None else (rng.choice([0.0, 0.2, 0.35, 0.5]),)
    return [Sweep(a, rev, flip, ins) for a in angles for rev in (False, True) for flip in (False, True)
            for ins in insets]


def _evaluate_layout(layout: Layout, free: BaseGeometry, weights: dict[str, float], ctx: _Ctx, ras: _Raster,
                     rng: random.Random | None, pairs: list[tuple[str, str]], deadline: float = math.inf
                     ) -> _Candidate | None:
    problem = ctx.problem
    w = dict(weights)
    for name, f in zip(layout.order, layout.weight_factors, strict=False):
        w[name] = weights[name] * f
    regions = guillotine_regions(free, layout.order, w, layout.cuts)
    options: dict[str, list[tuple[float, VehicleRoute, Sweep, NDArray[np.bool_]]]] = {}
    for v in problem.vehicles:
        opts = []
        for sw in _sweeps_for(regions[v.name], rng):
            if time.perf_counter() > deadline:
                return None
            for where in ("exit", "sweep_end"):
                vr = sweep_route(v, regions[v.name], sw, ctx, loiter_at=where)
                if vr is None:
                    continue
                cells = _route_cells(vr.route, v, ras)
                own = float(cells.sum()) - (0.0 if vr.on_time else 1e9)
                opts.append((own, vr, sw, cells))
                if vr.loiter_s <= 0 and vr.on_time:
                    break  # no loiter needed: the other variant is the same route
        if not opts:
            return None
        opts.sort(key=lambda o: -o[0])
        options[v.name] = opts
    _prefer_union(options, ras)
    choice = _choose_separated(options, problem, pairs, ctx.separation_m)
    if choice is None:
        return None
    routes = {n: options[n][choice[n]][1] for n in options}
    sweeps = {n: options[n][choice[n]][2] for n in options}
    score = _score([options[n][choice[n]][3] for n in options], ras)
    if not all(r.on_time for r in routes.values()):
        score -= 1.0
    return _Candidate(score, layout, regions, routes, sweeps)


def _search(problem: Problem, *, covered: BaseGeometry | None, time_limit_s: float, seed: int,
            max_layouts: int | None, keep: int = 3) -> tuple[list[_Candidate], dict[str, Any]]:
    t0 = time.perf_counter()
    ctx = _make_ctx(problem)
    ras = _make_raster(problem, covered)
    free = _free_area(problem, covered)
    weights = sweep_weights(problem)
    names = [v.name for v in problem.vehicles]
    pairs = _same_altitude_pairs(problem)
    rng = random.Random(seed)
    structured = _structured_layouts(problem, rng)
    best: list[_Candidate] = []
    tried = 0
    seen_layouts: set[Layout] = set()
    stopped_by = "layouts"
    while True:
        if max_layouts is not None and tried >= max_layouts:
            break
        if tried > 0 and time.perf_counter() - t0 > time_limit_s:
            stopped_by = "time"
            break
        if tried < len(structured):
            layout, sweep_rng = structured[tried], None
        elif best and rng.random() < 0.7:
            layout, sweep_rng = _mutate(rng.choice(best).layout, names, rng), rng
        else:
            layout, sweep_rng = _random_layout(names, rng), rng
        tried += 1
        if layout in seen_layouts:
            continue
        seen_layouts.add(layout)
        cand = _evaluate_layout(layout, free, weights, ctx, ras, sweep_rng, pairs,
                                deadline=t0 + time_limit_s if best else math.inf)
        if cand is None:
            continue
        best.append(cand)
        best.sort(key=lambda c: -c.score)
        del best[keep:]
        if len(names) == 1 and tried >= 8:
            break
    if stopped_by == "time" or (best and time.perf_counter() - t0 > time_limit_s):
        stopped_by = "time"
    stats = {"layouts_tried": float(tried), "search_s": time.perf_counter() - t0, "stopped_by": stopped_by,
             "raster_cell_m": ras.cell_m}
    return best, stats


def allocate_regions(problem: Problem, *, covered: BaseGeometry | None = None, time_limit_s: float = 5.0,
                     seed: int = 0, max_layouts: int | None = None) -> dict[str, BaseGeometry]:
    """Which part of Ω each vehicle should sweep (local metres): the best lawnmower layout found.

    Ω minus ``covered`` is split by guillotine cuts in proportion to each vehicle's sweep capacity; the
    split (order, cut directions, size factors) is the one whose lawnmower routes see the most, found by a
    seeded search within ``time_limit_s``. Every vehicle of ``problem`` gets a region (maybe empty).
    """
    best, _ = _search(problem, covered=covered, time_limit_s=time_limit_s, seed=seed, max_layouts=max_layouts,
                      keep=1)
    if not best:
        free = _free_area(problem, covered)
        names = [v.name for v in problem.vehicles]
        return guillotine_regions(free, names, sweep_weights(problem), [])
    return dict(best[0].regions)


#: Layouts per second of budget the default search plans for (four vehicles; a loaded 2-core machine does
#: 5-7): the search stops after that many layouts, so that the plan does not depend on the
#: machine's speed; the time limit only cuts it short on a slower machine ("stopped_by": "time").
LAYOUTS_PER_S_4_VEHICLES = 6.0


def default_layouts(search_s: float, n_vehicles: int) -> int:
    """How many layouts the default search evaluates for a search budget of ``search_s`` seconds."""
    return max(4, round(LAYOUTS_PER_S_4_VEHICLES * search_s * 4 / max(n_vehicles, 1)))


def plan_lawnmower(problem: Problem, *, time_limit_s: float | None = None, covered: BaseGeometry | None = None,
                   seed: int | None = None, max_layouts: int | None = None, dt_s: float = 10.0) -> Plan:
    """The lawnmower baseline plan for every vehicle of ``problem`` (see the module docstring).

    ``time_limit_s`` (default: the scenario's planner time limit) sizes the layout search (``max_layouts``,
    default :func:`default_layouts` of the budget, so the same scenario and seed give the same plan on any
    machine fast enough; the time limit still stops a slower one, diagnostics say which); ``covered`` is
    ground already seen (local metres), left out of the split and counted as seen; trajectories are sampled
    every ``dt_s`` seconds (finer on turns).
    """
    t_start = time.perf_counter()
    if not problem.vehicles:
        raise PlanningError("the problem has no vehicles to plan for")
    limit = problem.planner.time_limit_s if time_limit_s is None else time_limit_s
    seed = problem.planner.seed if seed is None else seed
    # Leave room for the exact evaluation of the finalists (about a second each on the paper scenario).
    search_limit = max(0.5, 0.85 * limit - 1.0)
    if max_layouts is None:
        max_layouts = default_layouts(search_limit, len(problem.vehicles))
    best, stats = _search(problem, covered=covered, time_limit_s=search_limit, seed=seed,
                          max_layouts=max_layouts)
    if not best:
        return Plan(METHOD, PlanStatus.INFEASIBLE, (), problem.planner, time.perf_counter() - t_start,
                    diagnostics={"reason": "no layout gave every vehicle a clear route to its exit", **stats})
    finalists = []
    for cand in best:
        t_eval = time.perf_counter()
        trajs = tuple(_trajectory(problem.vehicle(n), cand.routes[n].route, dt_s) for n in cand.routes)
        ev = evaluate(problem, trajs)
        finalists.append((ev.all_ok, ev.coverage_fraction, cand, trajs, ev))
        one_more = time.perf_counter() - t_eval
        if any(f[0] for f in finalists) and time.perf_counter() - t_start + one_more > limit:
            break
    finalists.sort(key=lambda f: (not f[0], -f[1]))
    ok, frac, cand, trajs, ev = finalists[0]
    t_cov, f_cov = _raster_timeline(problem, cand, covered)
    diag = {
        **stats,
        "raster_score": cand.score,
        "exact_coverage": frac,
        "finalists": [(f[1], f[0]) for f in finalists],
        "layout": {"order": list(cand.layout.order),
                   "cuts": [(c.k, round(math.degrees(c.angle_rad), 1)) for c in cand.layout.cuts],
                   "weight_factors": [round(f, 3) for f in cand.layout.weight_factors]},
        "vehicles": {n: {"region_km2": cand.regions[n].area / 1e6,
                         "region_bounds_m": [round(b) for b in cand.regions[n].bounds] if not
                         cand.regions[n].is_empty else [],
                         "lane_angle_deg": round(math.degrees(cand.sweeps[n].angle_rad), 1),
                         "lanes_total": r.lanes_total, "lanes_flown": round(r.lanes_flown, 2),
                         "sweep_km": r.sweep_m / 1000.0, "loiter_s": r.loiter_s, "on_time": r.on_time}
                     for n, r in cand.routes.items()},
        "checks": {c.name: c.ok for c in ev.checks},
    }
    status = PlanStatus.EXACT if ok else PlanStatus.APPROXIMATE
    return Plan(METHOD, status, trajs, problem.planner, time.perf_counter() - t_start, t_cov, f_cov, diag)


def _trajectory(v: Vehicle, route: Route, dt_s: float) -> Trajectory:
    return route_to_trajectory(v.name, route, speed_m_s=v.speed_m_s, t0_s=v.entry.t_s, dt_s=dt_s)


def _raster_timeline(problem: Problem, cand: _Candidate, covered: BaseGeometry | None, n_points: int = 40
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The planner's own (raster) coverage fraction over time: when each cell is first seen."""
    ras = _make_raster(problem, covered)
    nx, ny = ras.inside.shape
    first = np.full(nx * ny, np.inf)
    first[ras.seen0.ravel()] = -np.inf
    t_end = -np.inf
    for n, r in cand.routes.items():
        v = problem.vehicle(n)
        step = max(ras.cell_m, v.footprint_radius_m / 3.0)
        s = np.linspace(0.0, r.route.length_m, max(2, math.ceil(r.route.length_m / step) + 1))
        x, y, _h, _k = _poses_along(r.route, s)
        t = v.entry.t_s + s / v.speed_m_s
        t_end = max(t_end, float(t[-1]))
        i = np.floor((x - ras.x0) / ras.cell_m).astype(np.int64)
        j = np.floor((y - ras.y0) / ras.cell_m).astype(np.int64)
        tpl = ras.templates[n]
        ii = (i[:, None] + tpl[None, :, 0]).ravel()
        jj = (j[:, None] + tpl[None, :, 1]).ravel()
        tt = np.repeat(t, len(tpl))
        ok = (ii >= 0) & (ii < nx) & (jj >= 0) & (jj < ny)
        np.minimum.at(first, ii[ok] * ny + jj[ok], tt[ok])
    first[~ras.inside.ravel()] = np.inf
    t0 = min(problem.vehicle(n).entry.t_s for n in cand.routes)
    times = np.linspace(t0, t_end, n_points)
    frac = np.array([(first <= tk).sum() for tk in times], dtype=float) / max(ras.n_inside, 1)
    return times, frac
