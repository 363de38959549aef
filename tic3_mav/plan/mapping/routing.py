"""A vehicle's flight through its lanes: entry, each lane straight (run-in, photo run, run-out), Dubins turns
between lanes (around the no-fly zones when a turn would enter one), the route to the exit, and a loiter
when it arrives early. The camera trigger windows are kept as arc lengths along the route.

Frame: local metres (x east, y north); headings in radians CCW from east; times in seconds from mission start.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Sequence
from dataclasses import dataclass

from shapely.geometry.base import BaseGeometry

from tic3_mav.plan.dubins import Pose2, Route, Segment, dubins_paths, dubins_shortest, dubins_to_point_paths
from tic3_mav.plan.mapping.lanes import Lane
from tic3_mav.plan.transit import loiter_until, route_clear, transit_route
from tic3_mav.problem import Vehicle


@dataclass(frozen=True)
class FlownLane:
    """A lane as flown: which lane, in which direction."""

    lane: Lane
    forward: bool


@dataclass(frozen=True)
class LaneRoute:
    """A vehicle's route and, per lane, the arc lengths (m from the route start) where the trigger is switched
    on (first photo) and off; ``late_s`` > 0 when even the direct route arrives after the exit tolerance."""

    vehicle: str
    route: Route
    lanes: tuple[FlownLane, ...]
    trigger_s_m: tuple[tuple[float, float], ...]
    arrival_t_s: float
    loiter_m: float
    late_s: float

    def trigger_times_s(self, *, t0_s: float, speed_m_s: float) -> list[tuple[float, float]]:
        return [(t0_s + a / speed_m_s, t0_s + b / speed_m_s) for a, b in self.trigger_s_m]


class RoutingError(ValueError):
    """No clear route exists between two points of a vehicle's flight (no-fly zones block it)."""


def _connect(pose: Pose2, goal: Pose2, radius_m: float, obstacles: BaseGeometry) -> Route:
    for r in dubins_paths(pose, goal, radius_m)[:6]:
        if route_clear(r, obstacles):
            return r
    r2 = transit_route(pose, (goal[0], goal[1]), radius_m, obstacles, goal_heading=goal[2])
    if r2 is None:
        raise RoutingError(f"no clear route from ({pose[0]:.0f}, {pose[1]:.0f}) to ({goal[0]:.0f}, {goal[1]:.0f})")
    return r2


def _to_exit(pose: Pose2, v: Vehicle, obstacles: BaseGeometry) -> Route:
    ex = (v.exit.x_m, v.exit.y_m)
    if v.exit.heading_rad is not None:
        return _connect(pose, (ex[0], ex[1], v.exit.heading_rad), v.turn_radius_m, obstacles)
    for r in dubins_to_point_paths(pose, ex, v.turn_radius_m):
        if route_clear(r, obstacles):
            return r
    r2 = transit_route(pose, ex, v.turn_radius_m, obstacles)
    if r2 is None:
        raise RoutingError(f"{v.name}: no clear route to the exit")
    return r2


def route_lanes(v: Vehicle, lanes: Sequence[FlownLane], obstacles: BaseGeometry, *, loiter: bool = True,
                exit_obstacles: BaseGeometry | None = None) -> LaneRoute:
    """Fly ``lanes`` in order from the vehicle's entry pose to its exit. A vehicle that would be early circles
    after its last lane (in its own part of the survey, away from the others) when ``loiter``; otherwise (a
    multirotor) it waits at the exit, which the trajectory adds as a hover. ``exit_obstacles`` are kept clear
    from the last lane to the exit too (the other vehicles' exits, where they wait or have landed)."""
    pose: Pose2 = (v.entry.x_m, v.entry.y_m, v.entry.heading_rad)
    route = Route(pose, (), "entry")
    triggers: list[tuple[float, float]] = []
    for fl in lanes:
        a, b, c, d = fl.lane.stations(forward=fl.forward)
        h = fl.lane.direction_rad(forward=fl.forward)
        leg = _connect(route.end_pose(), (a[0], a[1], h), v.turn_radius_m, obstacles)
        route = _join(route, leg)
        s0 = route.length_m
        run_in = math.dist(a, b)
        photo = math.dist(b, c)
        run_out = math.dist(c, d)
        straight = Route(route.end_pose(), (Segment(0.0, run_in), Segment(0.0, photo), Segment(0.0, run_out)), "lane")
        route = _join(route, straight)
        triggers.append((s0 + run_in, s0 + run_in + photo))
    last_lane_end = route.length_m
    final = obstacles if exit_obstacles is None or exit_obstacles.is_empty else obstacles.union(exit_obstacles)
    try:
        route = _join(route, _to_exit(route.end_pose(), v, final))
    except RoutingError:
        route = _join(route, _to_exit(route.end_pose(), v, obstacles))
    arrive = v.entry.t_s + route.length_m / v.speed_m_s
    late = arrive - (v.exit.t_s + v.exit.time_tolerance_s)
    loiter_m = 0.0
    if late <= 0 and loiter:
        before = route.length_m
        with contextlib.suppress(ValueError):  # no clear loiter: stays early, the exit check says so
            route = loiter_until(route, speed_m_s=v.speed_m_s, t0_s=v.entry.t_s, due_t_s=v.exit.t_s,
                                 tolerance_s=0.5 * v.exit.time_tolerance_s, radius_m=v.turn_radius_m,
                                 obstacles=obstacles, at_m=last_lane_end if lanes else None)
        loiter_m = route.length_m - before
    return LaneRoute(v.name, route, tuple(lanes), tuple(triggers), arrive, loiter_m, max(0.0, late))


def _join(a: Route, b: Route) -> Route:
    if not a.segments:
        return Route(a.start, b.segments, b.word)
    return a.then(b, tolerance_m=1e-3)


def turn_length_m(a: Pose2, b: Pose2, radius_m: float) -> float:
    """Length (m) of the shortest Dubins path between two poses (obstacles ignored): the cost model."""
    return dubins_shortest(a, b, radius_m).length_m
