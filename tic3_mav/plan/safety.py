"""Safety margins and exit routes every planner shares (TIC³'s receding horizon and layout stages, the lawnmower).

The margins size how far planned paths keep from no-fly zones and same-altitude vehicles so that the exported
waypoint legs, flown by a real autopilot, still keep the hard constraints; the timed exit route is the
Dubins final approach that arrives within α_t of the exit time.

Frame: local metres (x east, y north), headings in radians CCW from east, seconds from mission start.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from tic3_mav.errors import PlanningError
from tic3_mav.plan import dubins, transit
from tic3_mav.problem import Problem, Vehicle
from tic3_mav.trajectory import Trajectory

#: Cross-track error allowed for in the separation margin: half a second of flight at cruise speed.
ALONG_TRACK_ERROR_S = 0.5


#: An autopilot's fence margin (ArduPilot FENCE_MARGIN defaults to 2 m) added to the no-fly margin.
FENCE_MARGIN_M = 2.0


def separation_margin_m(problem: Problem) -> float:
    """Metres beyond d_safe the planner keeps same-altitude vehicles apart (``planner.separation_margin_m``).

    Default: max(10 % of d_safe, 2 x (waypoint tolerance + :data:`ALONG_TRACK_ERROR_S` of flight)) over the
    vehicles that share an altitude with another: each of two vehicles flies its waypoint legs within the
    tolerance of the plan (cross-track) and may run a little early or late along it.
    """
    s = problem.planner
    if s.safety.separation_margin_m is not None:
        return float(s.safety.separation_margin_m)
    worst = 0.0
    for v in problem.vehicles:
        if any(o is not v and math.isclose(o.altitude_m, v.altitude_m, abs_tol=1e-6) for o in problem.vehicles):
            worst = max(worst, problem.mission.tolerance_m(v) + ALONG_TRACK_ERROR_S * v.speed_m_s)
    return max(0.1 * problem.d_safe_m, 2.0 * worst)


def no_fly_margin_m(problem: Problem, v: Vehicle) -> float:
    """Planned clearance (m) of vehicle ``v``'s paths to every no-fly zone (``planner.no_fly_margin_m``).

    Default: max(0.1·ρ, 2 x waypoint tolerance) + :data:`FENCE_MARGIN_M`: the exported waypoint legs stay
    within the tolerance of the planned path and the autopilot tracks them within about as much again; a
    tenth of the turn radius covers turns overshooting in wind; the autopilot's own fence margin on top.
    """
    s = problem.planner
    if s.safety.no_fly_margin_m is not None:
        return float(s.safety.no_fly_margin_m)
    return max(0.1 * v.turn_radius_m, 2.0 * problem.mission.tolerance_m(v)) + FENCE_MARGIN_M


def route_obstacles(problem: Problem, v: Vehicle, near: Sequence[tuple[float, float]], *,
                    margin_m: float | None = None) -> list[BaseGeometry]:
    """What a route of ``v`` must not enter (local metres): the no-fly zones grown by ``margin_m`` (default
    :func:`no_fly_margin_m`; less where a point of ``near`` is closer than that: 0.9 x its distance), and
    Ω's outside when ``planner.keep_inside_area`` asks for it."""
    m = no_fly_margin_m(problem, v) if margin_m is None else float(margin_m)
    obstacles: list[BaseGeometry] = []
    if problem.no_fly and m > 0:
        raw = problem.no_fly_union
        m = min(m, 0.9 * min(float(raw.distance(shapely.Point(p))) for p in near))
        obstacles.append(raw.buffer(m, join_style="mitre", mitre_limit=2.0) if m > 0 else raw)
    else:
        obstacles.extend(z.polygon for z in problem.no_fly)
    if problem.planner.safety.keep_inside_area:
        obstacles.append(problem.outside_area())
    return obstacles


def timed_exit_route(problem: Problem, v: Vehicle, pose: tuple[float, float, float], t0_s: float, *,
                     margin_m: float | None = None,
                     score: Callable[[dubins.Route], float] | None = None) -> dubins.Route:
    """A clear Dubins route from ``pose`` at ``t0_s`` to ``v``'s exit arriving within half of α_t of t_exit.

    The shortest transit (:func:`transit.transit_route`) lengthened by :func:`transit.loiter_until`; when that
    cannot hit the window (a wait shorter than a loiter circle), an initial turn of angle φ (radius ρ to 2ρ,
    either side) is prepended and φ scanned: the route's length varies continuously with φ from the shortest
    transit to one full circle longer, so some φ lands in the window. The no-fly zones are grown by
    ``margin_m`` (default :func:`no_fly_margin_m`; less where the pose or the exit is closer than that).
    When no direct transit exists (a pose facing a zone) the pre-turn scan also looks for one. ``score``
    (e.g. a separation margin) accepts a timed route when it is >= 0; when none is, the best scored one.
    Raises PlanningError when there is no route.
    """
    ex = v.exit
    obstacles = route_obstacles(problem, v, [(pose[0], pose[1]), (ex.x_m, ex.y_m)], margin_m=margin_m)
    tol = 0.5 * ex.time_tolerance_s
    goal = (ex.x_m, ex.y_m)

    def transit_from(p: tuple[float, float, float]) -> dubins.Route | None:
        return transit.transit_route(p, goal, v.turn_radius_m, obstacles, goal_heading=ex.heading_rad)

    circle_s = 2 * np.pi * v.turn_radius_m / v.speed_m_s

    def timed(route: dubins.Route, *, short_waits: bool = True) -> dubins.Route | None:
        arrive = t0_s + route.length_m / v.speed_m_s
        if abs(arrive - ex.t_s) <= tol:
            return route
        if arrive > ex.t_s:
            return None
        if not short_waits and ex.t_s - arrive < circle_s:
            return None  # the caller's turn-angle scan handles waits shorter than a loiter circle
        try:
            out = transit.loiter_until(route, speed_m_s=v.speed_m_s, t0_s=t0_s, due_t_s=ex.t_s, tolerance_s=tol,
                                      radius_m=v.turn_radius_m, obstacles=obstacles)
        except ValueError:
            return None
        return out if abs(t0_s + out.length_m / v.speed_m_s - ex.t_s) <= tol + 1e-6 else None

    def scan(*, want_timed: bool) -> Iterator[dubins.Route]:
        for scale in (1.0, 1.5, 2.0):
            radius = scale * v.turn_radius_m
            for left in (True, False):
                k = (1.0 if left else -1.0) / radius
                for phi in np.linspace(0.0, 2 * np.pi, 145)[1:]:
                    pre = dubins.Route(pose, (dubins.Segment(k, float(phi) * radius),), "turn")
                    if not transit.route_clear(pre, obstacles):
                        continue
                    rest = transit_from(pre.end_pose())
                    if rest is None:
                        continue
                    if not want_timed:
                        yield pre.then(rest)
                        return
                    got = timed(pre.then(rest), short_waits=False)
                    if got is not None:
                        yield got

    base = transit_from(pose)
    if base is None:
        # facing a zone: turn first (on a clear circle) until a transit exists
        base = next(scan(want_timed=False), None)
    if base is None:
        raise PlanningError(f"vehicle {v.name!r}: no route to its exit avoiding the no-fly zones from "
                            f"({pose[0]:.0f}, {pose[1]:.0f}) m at t = {t0_s:.0f} s")
    if t0_s + base.length_m / v.speed_m_s > ex.t_s + ex.time_tolerance_s:
        raise PlanningError(f"vehicle {v.name!r}: cannot reach its exit by t = {ex.t_s:.0f} s "
                            f"(needs {base.length_m / v.speed_m_s:.0f} s from t = {t0_s:.0f} s)")
    first: dubins.Route | None = timed(base)
    best: tuple[float, dubins.Route] | None = None
    if first is not None:
        if score is None:
            return first
        best = (score(first), first)
        if best[0] >= 0:
            return first
    for n_seen, got in enumerate(scan(want_timed=True)):
        if score is None:
            return got
        sc = score(got)
        if sc >= 0:
            return got
        if best is None or sc > best[0]:
            best = (sc, got)
        if n_seen >= 48:  # enough alternatives tried
            break
    # last resort: the best timed route, else the shortest transit arriving early (reported by the exit check)
    return best[1] if best is not None else base


def final_approach(problem: Problem, v: Vehicle, pose: tuple[float, float, float], t0_s: float, *,
                   margin_m: float, others: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]],
                   separation_m: float) -> Trajectory:
    """``v``'s timed final approach from ``pose`` at ``t0_s`` (:func:`timed_exit_route`, no-fly zones grown by
    ``margin_m``), sampled every 0.2 ρ/v (0.5 to 5 s): where some timing of the route can, it keeps
    ``separation_m`` from the ``others``' committed samples (t_s, x_m, y_m arrays of same-altitude vehicles)."""
    dt = max(0.5, min(5.0, 0.2 * v.turn_radius_m / v.speed_m_s))

    def separation(route: dubins.Route) -> float:
        """Smallest distance to a committed same-altitude path minus the planned separation (m)."""
        if not others:
            return math.inf
        tr = dubins.route_to_trajectory(v.name, route, speed_m_s=v.speed_m_s, t0_s=t0_s, dt_s=dt)
        worst = math.inf
        for ot, ox, oy in others:
            oxi = np.interp(tr.t_s, ot, ox, left=np.nan, right=np.nan)
            oyi = np.interp(tr.t_s, ot, oy, left=np.nan, right=np.nan)
            d = np.hypot(tr.x_m - oxi, tr.y_m - oyi)
            d = d[~np.isnan(d)]
            if d.size:
                worst = min(worst, float(d.min()))
        return worst - separation_m

    route = timed_exit_route(problem, v, pose, t0_s, margin_m=margin_m, score=separation if others else None)
    return dubins.route_to_trajectory(v.name, route, speed_m_s=v.speed_m_s, t0_s=t0_s, dt_s=dt)
