"""One vehicle's lawnmower route: entry, lanes joined by Dubins turns, the exit route cut so that it arrives
on time; and the separation between two same-altitude vehicles' routes.

Frame: local metres, headings in radians CCW from east, seconds from mission start.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry
from shapely.ops import unary_union

from tic3_mav.plan.dubins import (
    Pose2,
    Route,
    Segment,
    dubins_paths,
    dubins_to_point_paths,
    poses_along,
    route_to_trajectory,
)
from tic3_mav.plan.lawnmower.lanes import Sweep, cut_lanes, lanes
from tic3_mav.plan.safety import no_fly_margin_m, separation_margin_m
from tic3_mav.plan.transit import DistanceField, distance_field, loiter_until, route_clear, transit_route
from tic3_mav.problem import Problem, Vehicle
from tic3_mav.trajectory import Trajectory


@dataclass(frozen=True)
class RouteContext:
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


def route_context(problem: Problem) -> RouteContext:
    sep_margin, nofly_margin = planned_margins(problem)
    outside: list[BaseGeometry] = [problem.outside_area()] if problem.planner.safety.keep_inside_area else []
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
        if problem.planner.safety.keep_inside_area:
            allowed = problem.area.buffer(-margin)
        if problem.no_fly:
            allowed = allowed.difference(problem.no_fly_union.buffer(margin + nofly_margin[v.name]))
        fly[v.name] = allowed
    fields = {v.name: distance_field((v.exit.x_m, v.exit.y_m), obstacles[v.name], margin_m=3.0 * v.turn_radius_m)
              for v in problem.vehicles}
    return RouteContext(problem, obstacles, fly, fields, problem.d_safe_m + sep_margin)


def _connect(pose: Pose2, goal: Pose2, v: Vehicle, ctx: RouteContext) -> Route | None:
    for r in dubins_paths(pose, goal, v.turn_radius_m)[:4]:
        if route_clear(r, ctx.obstacles[v.name]):
            return r
    return transit_route(pose, (goal[0], goal[1]), v.turn_radius_m, ctx.obstacles[v.name], goal_heading=goal[2])


def _exit_route(pose: Pose2, v: Vehicle, ctx: RouteContext) -> Route | None:
    ex = (v.exit.x_m, v.exit.y_m)
    if v.exit.heading_rad is None:
        for r in dubins_to_point_paths(pose, ex, v.turn_radius_m):
            if route_clear(r, ctx.obstacles[v.name]):
                return r
        return transit_route(pose, ex, v.turn_radius_m, ctx.obstacles[v.name])
    return _connect(pose, (ex[0], ex[1], v.exit.heading_rad), v, ctx)


def _exit_estimate(pose: Pose2, v: Vehicle, ctx: RouteContext) -> float:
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


def sweep_route(v: Vehicle, region: BaseGeometry, sweep: Sweep, ctx: RouteContext, *, loiter_at: str = "exit"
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


def _positions(route: Route, v: Vehicle, t: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    s = np.clip((t - v.entry.t_s) * v.speed_m_s, 0.0, route.length_m)
    x, y, _h, _k = poses_along(route, s)
    return x, y


def route_separation_m(a: VehicleRoute, b: VehicleRoute, problem: Problem, dt_s: float = 1.0) -> float:
    va, vb = problem.vehicle(a.vehicle), problem.vehicle(b.vehicle)
    lo = max(va.entry.t_s, vb.entry.t_s)
    hi = min(va.entry.t_s + a.route.length_m / va.speed_m_s, vb.entry.t_s + b.route.length_m / vb.speed_m_s)
    if hi < lo:
        return math.inf
    t = np.arange(lo, hi + dt_s, dt_s)
    xa, ya = _positions(a.route, va, t)
    xb, yb = _positions(b.route, vb, t)
    return float(np.min(np.hypot(xa - xb, ya - yb)))


def same_altitude_pairs(problem: Problem) -> list[tuple[str, str]]:
    return [(a.name, b.name) for a, b in itertools.combinations(problem.vehicles, 2)
            if math.isclose(a.altitude_m, b.altitude_m, abs_tol=1e-6)]


def route_trajectory(v: Vehicle, route: Route, dt_s: float) -> Trajectory:
    return route_to_trajectory(v.name, route, speed_m_s=v.speed_m_s, t0_s=v.entry.t_s, dt_s=dt_s)
