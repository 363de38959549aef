"""Flying the guide routes: Dubins legs through each vehicle's guide waypoints, then the timed final
approach keeping separation from the vehicles flown before.

Frame: local metres, seconds from mission start.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry
from shapely.ops import unary_union

from tic3_mav.errors import PlanningError
from tic3_mav.plan import dubins, transit
from tic3_mav.plan.dubins import Route, route_to_trajectory, sample_route
from tic3_mav.plan.layout.anneal import XY, GuideRoutes
from tic3_mav.plan.safety import route_obstacles, separation_margin_m, timed_exit_route
from tic3_mav.problem import Problem, Vehicle
from tic3_mav.trajectory import Trajectory


def _obstacles(problem: Problem, v: Vehicle) -> BaseGeometry:
    """No-fly zones grown by the planned clearance (less where the entry or exit is closer), Ω's outside if kept
    in; one prepared geometry."""

    parts = route_obstacles(problem, v, [(v.entry.x_m, v.entry.y_m), (v.exit.x_m, v.exit.y_m)])
    obs = unary_union(parts) if parts else Polygon()
    shapely.prepare(obs)
    return obs


def guide_route(problem: Problem, v: Vehicle, waypoints: Sequence[XY], *, avoid: Sequence[Trajectory] = ()
                ) -> tuple[Route, int]:
    """A flyable route for ``v``: Dubins legs through the guide's waypoints, then the timed exit approach.

    Each leg is the shortest clear Dubins path to the next waypoint (heading free), or the clear transit
    around the no-fly zones; while the exit cannot be reached on time from the last waypoint, waypoints are
    dropped from the end (the first one dropped is tried at 3/4, 1/2 and 1/4 of its leg first). Returns the
    route and the number of waypoints kept. Raises PlanningError when even the direct route to the exit
    fails (the same as every planner would). The final approach keeps d_safe + the separation margin from
    the ``avoid`` trajectories (same-altitude vehicles flown already) when some timed approach can.
    """
    obs = _obstacles(problem, v)
    start: dubins.Pose2 = (v.entry.x_m, v.entry.y_m, v.entry.heading_rad)
    pts = [(float(p[0]), float(p[1])) for p in waypoints]
    score = _separation_score(problem, v, avoid)

    def exit_route(pose: dubins.Pose2, t_s: float) -> dubins.Route:
        return timed_exit_route(problem, v, pose, t_s, score=None if score is None else lambda r: score(r, t_s))

    legs: list[dubins.Route] = []

    def fly_to(p: XY) -> bool:
        leg = transit.transit_route(legs[-1].end_pose() if legs else start, p, v.turn_radius_m, obs)
        if leg is not None:
            legs.append(leg)
        return leg is not None

    for p in pts:
        if not fly_to(p):
            break
    n_full = len(legs)
    shortened = False
    while True:
        pose = legs[-1].end_pose() if legs else start
        t0 = v.entry.t_s + sum(leg.length_m for leg in legs) / v.speed_m_s
        try:
            tail: dubins.Route | None = exit_route(pose, t0)
        except PlanningError:
            if not legs:
                raise
            tail = None
        if tail is not None and (t0 + tail.length_m / v.speed_m_s <= v.exit.t_s + v.exit.time_tolerance_s
                                 or not legs):
            route = tail
            for leg in reversed(legs):
                route = leg.then(route)
            return route, len(legs)
        # late from here: drop the last waypoint; the first time, try stopping part way along its leg instead
        legs.pop()
        if not shortened and len(legs) < n_full and len(legs) < len(pts):
            shortened = True
            a = legs[-1].end_pose()[:2] if legs else start[:2]
            b = pts[len(legs)]
            for f in (0.75, 0.5, 0.25):
                q = (a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]))
                n0 = len(legs)
                if fly_to(q):
                    pose = legs[-1].end_pose()
                    t1 = v.entry.t_s + sum(leg.length_m for leg in legs) / v.speed_m_s
                    try:
                        tl = exit_route(pose, t1)
                    except PlanningError:
                        tl = None
                    if tl is not None and t1 + tl.length_m / v.speed_m_s <= v.exit.t_s + v.exit.time_tolerance_s:
                        route = tl
                        for leg in reversed(legs):
                            route = leg.then(route)
                        return route, n0
                    del legs[n0:]


def _separation_score(problem: Problem, v: Vehicle, avoid: Sequence[Trajectory]
                      ) -> Callable[[Route, float], float] | None:
    """score(route, t0_s): the least distance (m) beyond d_safe + margin from ``avoid`` along the route."""

    if not avoid:
        return None
    need = problem.d_safe_m + separation_margin_m(problem)

    def score(route: Route, t0_s: float) -> float:
        t, x, y, _h, _k = sample_route(route, speed_m_s=v.speed_m_s, t0_s=t0_s, dt_s=0.5)
        worst = math.inf
        for o in avoid:
            ox, oy = o.position_at(t)
            worst = min(worst, float(np.min(np.hypot(x - ox, y - oy))))
        return worst - need

    return score


def fly_guides(problem: Problem, guides: GuideRoutes, *, dt_s: float = 10.0) -> tuple[tuple[Trajectory, ...],
                                                                                     dict[str, int]]:
    """The guide routes as flyable trajectories (:func:`guide_route`), sampled every ``dt_s`` (finer on turns),
    and per vehicle the number of guide waypoints kept."""

    trajs: list[Trajectory] = []
    kept = {}
    for name in guides.points_m:
        v = problem.vehicle(name)
        partners = [tr for tr in trajs if math.isclose(problem.vehicle(tr.vehicle).altitude_m, v.altitude_m,
                                                       abs_tol=1e-6)]
        route, k = guide_route(problem, v, guides.interior(name), avoid=partners)
        kept[name] = k
        trajs.append(route_to_trajectory(name, route, speed_m_s=v.speed_m_s, t0_s=v.entry.t_s, dt_s=dt_s))
    return tuple(trajs), kept
