"""Routes around obstacles and arriving on time, built from Dubins paths (:mod:`tic3_mav.plan.dubins`).

- :func:`route_clear`: whether a route keeps out of every obstacle's interior (shapely);
- :func:`shortest_polyline` / :func:`distance_field`: the visibility-graph shortest way around polygons;
- :func:`transit_route`: that way flown with Dubins legs, verified clear;
- :func:`loiter_until`: lengthen a route (loiter circles at its end, or a wider approach) so that a vehicle
  arriving early reaches its end within a time tolerance of when it is due.

Frame: local metres (x east, y north); headings in radians CCW from east.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import LineString, Point, Polygon
from shapely.geometry.base import BaseGeometry
from shapely.ops import unary_union

from tic3_mav.plan.dubins import TWO_PI, Pose2, Route, Segment, advance, dubins_paths, dubins_to_point_paths


def _as_union(obstacles: Sequence[BaseGeometry] | BaseGeometry | None) -> BaseGeometry:
    if obstacles is None:
        return Polygon()
    if isinstance(obstacles, BaseGeometry):
        return obstacles
    obs = [o for o in obstacles if not o.is_empty]
    return unary_union(obs) if obs else Polygon()


def route_clear(route: Route, obstacles: Sequence[BaseGeometry] | BaseGeometry | None) -> bool:
    """True when no part of the route lies inside an obstacle's interior (touching a boundary is allowed)."""
    obs = _as_union(obstacles)
    if obs.is_empty:
        return True
    ax0, ay0, ax1, ay1 = route.bounds()
    parts = getattr(obs, "geoms", [obs])
    if all(ax1 < b[0] or ax0 > b[2] or ay1 < b[1] or ay0 > b[3] for b in (g.bounds for g in parts)):
        return True
    # Segment by segment: a straight is tested exactly; an arc is clear when its whole turning circle is
    # (chords of it stay inside that disk too); the other arcs are tested as sampled polylines.
    straights: list[tuple[tuple[float, float], tuple[float, float]]] = []
    centres: list[tuple[float, float]] = []
    arcs: list[tuple[Pose2, Segment]] = []
    p = route.start
    for seg in route.segments:
        if seg.length_m <= 0:
            continue
        q = advance(p, seg.curvature_1_m, seg.length_m)
        if seg.curvature_1_m == 0:
            straights.append(((p[0], p[1]), (q[0], q[1])))
        else:
            k = seg.curvature_1_m
            centres.append((p[0] - math.sin(p[2]) / k, p[1] + math.cos(p[2]) / k))
            arcs.append((p, seg))
        p = q
    if straights:
        lines = shapely.linestrings(np.asarray(straights, dtype=float))
        for ln in lines[shapely.intersects(lines, obs)]:
            if float(ln.intersection(obs).length) > 1e-6:
                return False
    if centres:
        d = shapely.distance(shapely.points(np.asarray(centres, dtype=float)), obs)
        for (p0, seg), dc in zip(arcs, d, strict=True):
            if dc > 1.0 / abs(seg.curvature_1_m):
                continue
            line = Route(p0, (seg,)).line()
            if line.intersects(obs) and float(line.intersection(obs).length) > 1e-6:
                return False
    return True


def _visible(a: tuple[float, float], b: tuple[float, float], blocker: BaseGeometry) -> bool:
    if blocker.is_empty:
        return True
    seg = LineString([a, b]) if a != b else Point(a)
    return not seg.intersects(blocker)


def shortest_polyline(start_xy: tuple[float, float], goal_xy: tuple[float, float],
                      obstacles: Sequence[BaseGeometry] | BaseGeometry | None, *, margin_m: float
                      ) -> list[tuple[float, float]] | None:
    """Shortest polyline from ``start_xy`` to ``goal_xy`` around the obstacles inflated by ``margin_m``.

    Visibility graph over the inflated polygons' vertices, Dijkstra on Euclidean lengths. Edges between
    vertices must stay out of the obstacles inflated by half the margin; edges from the start or to the goal
    only out of the obstacles shrunk to the clearance that point has. Returns the list of points (start and
    goal included) or None when the goal cannot be reached.
    """
    obs = _as_union(obstacles)
    if obs.is_empty:
        return [start_xy, goal_xy]
    inflated = obs.buffer(margin_m, join_style="mitre", mitre_limit=1.5)
    half = obs.buffer(0.5 * margin_m, join_style="mitre", mitre_limit=1.5).buffer(-1e-6 * max(1.0, margin_m))
    shapely.prepare(half)
    polys = list(getattr(inflated, "geoms", [inflated]))
    verts: list[tuple[float, float]] = []
    for p in polys:
        for ring in [p.exterior, *p.interiors]:
            verts.extend((float(cx), float(cy)) for cx, cy in list(ring.coords)[:-1])

    def end_blocker(pt: tuple[float, float]) -> BaseGeometry:
        c = float(obs.distance(Point(pt)))
        g = obs.buffer(min(0.5 * margin_m, 0.9 * c)) if c > 0 else obs
        g = g.buffer(-1e-6 * max(1.0, margin_m))
        shapely.prepare(g)
        return g

    b_start = half if _far(start_xy, obs, margin_m) else end_blocker(start_xy)
    b_goal = half if _far(goal_xy, obs, margin_m) else end_blocker(goal_xy)
    nodes = [start_xy, goal_xy, *verts]
    n = len(nodes)
    adj: list[list[tuple[int, float]]] = [[] for _ in range(n)]
    pts = np.asarray(nodes, dtype=float)
    ii, jj = np.triu_indices(n, k=1)
    lines = shapely.linestrings(np.stack([pts[ii], pts[jj]], axis=1))
    blocked = np.zeros(len(ii), dtype=bool)
    rules = ((ii == 0, b_start), (ii == 1, b_goal), (ii >= 2, half), ((ii == 0) & (jj == 1), b_goal))
    for mask, blocker in rules:
        if np.any(mask) and not blocker.is_empty:
            blocked[mask] |= shapely.intersects(lines[mask], blocker)
    for i, j in zip(ii[~blocked].tolist(), jj[~blocked].tolist(), strict=True):
        w = math.dist(nodes[i], nodes[j])
        adj[i].append((j, w))
        adj[j].append((i, w))
    dist = [math.inf] * n
    prev = [-1] * n
    dist[0] = 0.0
    pq = [(0.0, 0)]
    while pq:
        d, u = heapq.heappop(pq)
        if d > dist[u]:
            continue
        if u == 1:
            break
        for v, w in adj[u]:
            if d + w < dist[v]:
                dist[v] = d + w
                prev[v] = u
                heapq.heappush(pq, (d + w, v))
    if math.isinf(dist[1]):
        return None
    path = [1]
    while path[-1] != 0:
        path.append(prev[path[-1]])
    return [nodes[i] for i in reversed(path)]


@dataclass(frozen=True)
class DistanceField:
    """Shortest polyline distances (m) to a goal from the corners of obstacles inflated by a margin.

    ``distance_m(xy)`` is then the length of the shortest polyline from any point to the goal around the
    inflated obstacles (through the corners it can see), in microseconds per query.
    """

    goal: tuple[float, float]
    corners: NDArray[np.float64]  # (m, 2)
    togo_m: NDArray[np.float64]  # (m,), inf when a corner cannot reach the goal
    obstacles: BaseGeometry

    def distance_m(self, xy: tuple[float, float]) -> float:
        if self.obstacles.is_empty or not LineString([xy, self.goal]).intersects(self.obstacles):
            return math.dist(xy, self.goal)
        if len(self.corners) == 0:
            return math.inf
        lines = shapely.linestrings([[xy, (float(c[0]), float(c[1]))] for c in self.corners])
        blocked = shapely.intersects(lines, self.obstacles)
        d = np.hypot(self.corners[:, 0] - xy[0], self.corners[:, 1] - xy[1]) + self.togo_m
        d[blocked] = np.inf
        return float(d.min())


def distance_field(goal_xy: tuple[float, float], obstacles: Sequence[BaseGeometry] | BaseGeometry | None, *,
                   margin_m: float) -> DistanceField:
    """Dijkstra from ``goal_xy`` over the visibility graph of the obstacles' corners inflated by ``margin_m``.

    Visibility is tested against the obstacles themselves (shrunk by a millimetre so that touching counts
    as clear), so the distances are lower bounds of any route keeping the margin.
    """
    obs = _as_union(obstacles)
    if obs.is_empty:
        return DistanceField(goal_xy, np.zeros((0, 2)), np.zeros(0), obs)
    inflated = obs.buffer(margin_m, join_style="mitre", mitre_limit=1.5)
    verts: list[tuple[float, float]] = []
    for p in getattr(inflated, "geoms", [inflated]):
        for ring in [p.exterior, *p.interiors]:
            verts.extend((float(cx), float(cy)) for cx, cy in list(ring.coords)[:-1])
    blocker = obs.buffer(-1e-3)
    shapely.prepare(blocker)
    nodes = [goal_xy, *verts]
    n = len(nodes)
    dist = [math.inf] * n
    dist[0] = 0.0
    done = [False] * n
    for _ in range(n):
        u = min((i for i in range(n) if not done[i]), key=lambda i: dist[i], default=None)
        if u is None or math.isinf(dist[u]):
            break
        done[u] = True
        for w in range(n):
            if done[w] or w == u:
                continue
            nd = dist[u] + math.dist(nodes[u], nodes[w])
            if nd < dist[w] and _visible(nodes[u], nodes[w], blocker):
                dist[w] = nd
    shapely.prepare(obs)
    return DistanceField(goal_xy, np.asarray(verts, dtype=float).reshape(-1, 2), np.asarray(dist[1:]), blocker)


def _far(pt: tuple[float, float], obs: BaseGeometry, margin_m: float) -> bool:
    return float(obs.distance(Point(pt))) >= 0.5 * margin_m


def _clear_leg(start: Pose2, xy: tuple[float, float], radius_m: float, obs: BaseGeometry,
               goal_heading: float | None) -> Route | None:
    if goal_heading is None:
        cands = dubins_to_point_paths(start, xy, radius_m)
    else:
        cands = dubins_paths(start, (xy[0], xy[1], goal_heading), radius_m)
    for r in cands:
        if route_clear(r, obs):
            return r
    return None


def transit_route(start: Pose2, goal_xy: tuple[float, float], radius_m: float,
                  obstacles: Sequence[BaseGeometry] | BaseGeometry | None, *, goal_heading: float | None = None,
                  margin_m: float | None = None) -> Route | None:
    """A flyable route from ``start`` to ``goal_xy`` (heading free, or ``goal_heading``) avoiding obstacles.

    The direct Dubins path when it is clear; otherwise the visibility-graph shortest polyline around the
    obstacles (inflated by ``margin_m``, default 3ρ) flown with Dubins legs to each corner. Every leg is
    verified with shapely; the margin grows (×2, three times) when a leg cannot be made clear. Returns None
    when no clear route was found (the caller decides what to do then).
    """
    obs = _as_union(obstacles)
    direct = _clear_leg(start, goal_xy, radius_m, obs, goal_heading)
    if obs.is_empty or direct is not None:
        return direct
    margin = margin_m if margin_m is not None else 3.0 * radius_m
    for _ in range(4):
        pts = shortest_polyline((start[0], start[1]), goal_xy, obs, margin_m=margin)
        if pts is not None:
            route = _follow(start, pts[1:], radius_m, obs, goal_heading)
            if route is not None:
                return route
        margin *= 2.0
    return None


def _follow(start: Pose2, pts: list[tuple[float, float]], radius_m: float, obs: BaseGeometry,
            goal_heading: float | None) -> Route | None:
    route: Route | None = None
    pose = start
    for i, p in enumerate(pts):
        last = i == len(pts) - 1
        leg = _clear_leg(pose, p, radius_m, obs, goal_heading if last else None)
        if leg is None:
            return None
        route = leg if route is None else route.then(leg)
        pose = leg.end_pose()
    return route


def loiter_circle(pose: Pose2, radius_m: float, *, turns: float = 1.0, left: bool = True) -> Route:
    """``turns`` full circles of ``radius_m`` from ``pose`` (tangent to the heading), back to ``pose``."""
    k = (1.0 if left else -1.0) / radius_m
    return Route(pose, (Segment(k, TWO_PI * radius_m * turns),), "loiter")


def loiter_until(route: Route, *, speed_m_s: float, t0_s: float, due_t_s: float, tolerance_s: float,
                 radius_m: float, max_loiter_radius_m: float | None = None,
                 obstacles: Sequence[BaseGeometry] | BaseGeometry | None = None, at_m: float | None = None,
                 keep_end_heading: bool = False) -> Route:
    """``route`` made long enough that, flown from ``t0_s``, it ends within ``tolerance_s`` of ``due_t_s``.

    A vehicle that would arrive early circles near the end: whole circles of radius in
    [ρ, ``max_loiter_radius_m``] (default 4ρ) at the final pose, sized so that the wasted time matches; when
    the wait is shorter than one minimum circle (and beyond the tolerance) the final approach is widened
    instead (a via point beside it, chosen so the arrival falls inside the tolerance). Loiters that would
    enter an obstacle are tried on the other side. The route is returned unchanged when it is on time or
    late (lateness cannot be fixed here). ``at_m`` loiters that far along the route instead of at its end
    (circles only, no widening). ``keep_end_heading`` makes a widened approach end with the route's final
    heading too (for exits with a prescribed heading). Raises ValueError when no fix was found.
    """
    arrive = t0_s + route.length_m / speed_m_s
    wait = due_t_s - arrive
    if wait <= tolerance_s:
        return route
    obs = _as_union(obstacles)
    rmax = max_loiter_radius_m if max_loiter_radius_m is not None else 4.0 * radius_m
    rmax = max(rmax, radius_m)
    extra = wait * speed_m_s  # metres to waste, aiming at the due time exactly
    head, rest = route.split(route.length_m if at_m is None else at_m)
    end = head.end_pose()
    n_min = max(1, math.ceil(extra / (TWO_PI * rmax)))
    tried_circle = False
    for n in range(n_min, n_min + 4):  # the widest circles first, then tighter ones (down to ρ)
        r = extra / (TWO_PI * n)
        if r < radius_m:
            break
        tried_circle = True
        for left in (True, False):
            if route_clear(loiter_circle(end, r, turns=1, left=left), obs):  # n turns cover the same ground
                c = loiter_circle(end, r, turns=n, left=left)
                return head.then(c).then(rest) if rest.segments else head.then(c)
    if at_m is not None or tried_circle:
        where = f"{at_m:,.0f} m along the route" if at_m is not None else "the end of the route"
        raise ValueError(f"no clear loiter of {extra:,.0f} m at {where}")
    # Waits shorter than one circle: widen the last approach through a via point beside it (heading free).
    return _stretch(route, extra_m=extra, tol_m=tolerance_s * speed_m_s, radius_m=radius_m, obs=obs,
                    end_heading=route.end_pose()[2] if keep_end_heading else None)


def _stretch(route: Route, *, extra_m: float, tol_m: float, radius_m: float, obs: BaseGeometry,
             end_heading: float | None = None) -> Route:
    """Lengthen ``route`` by ``extra_m`` (± ``tol_m``) by re-flying its tail through a via point beside it."""
    target = route.length_m + extra_m
    end = route.end_pose()
    best: Route | None = None
    best_err = math.inf
    for back in (0.25, 0.5, 0.75, 1.0):
        s_cut = max(0.0, route.length_m - back * max(extra_m, 8 * radius_m) * 1.5)
        head = route.truncated(s_cut)
        p0 = head.end_pose()
        mx, my = (p0[0] + end[0]) / 2, (p0[1] + end[1]) / 2
        dx, dy = end[0] - p0[0], end[1] - p0[1]
        length = math.hypot(dx, dy) or 1.0
        nx, ny = -dy / length, dx / length
        for side in (1.0, -1.0):
            offs = np.linspace(0.0, extra_m + 4 * radius_m, 25)
            for off in offs:
                via = (mx + side * off * nx, my + side * off * ny)
                leg1 = _clear_leg(p0, via, radius_m, obs, None)
                if leg1 is None:
                    continue
                leg2 = _clear_leg(leg1.end_pose(), (end[0], end[1]), radius_m, obs, end_heading)
                if leg2 is None:
                    continue
                cand = head.then(leg1).then(leg2)
                err = abs(cand.length_m - target)
                if err < best_err:
                    best, best_err = cand, err
                if err <= 0.5 * tol_m:
                    return cand
    if best is not None and best_err <= tol_m:
        return best
    raise ValueError(f"could not lengthen the route by {extra_m:,.0f} m within ±{tol_m:,.0f} m")
