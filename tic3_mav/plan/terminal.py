"""Terminal cost of the receding horizon (eqs. 25-26): minimum time to the exit around the no-fly zones.

T_i(γ, exit) is the length of the shortest path from γ to the exit that avoids the no-fly polygons inflated
by a margin (a visibility graph over the inflated polygons' vertices, Dijkstra from the exit), plus the
turn the vehicle needs to face its first waypoint (a turn-then-straight leg of radius ρ), over the speed.
The cost is 0 when the slack t_exit - (t + T_i) exceeds t_safe, 1/(slack + ε) below it, and infinite
(the sequence is pruned) when the slack is negative.

Frame: local metres, seconds.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import LineString, Polygon
from shapely.geometry.base import BaseGeometry


def terminal_cost(slack_s: ArrayLike, *, t_safe_s: float, epsilon_s: float) -> NDArray[np.float64]:
    """Eq. 26: 0 above ``t_safe_s``, 1/(slack + ε) in [0, t_safe], +inf below 0 (units 1/s)."""
    s = np.asarray(slack_s, dtype=float)
    with np.errstate(divide="ignore"):
        c = np.where(s > t_safe_s, 0.0, 1.0 / (np.maximum(s, 0.0) + epsilon_s))
    return np.where(s < 0, np.inf, c)


def inflate(polygons: Sequence[Polygon], margin_m: float) -> list[Polygon]:
    """Polygons grown by ``margin_m`` with mitred corners (few vertices), merged where they overlap."""
    if not polygons:
        return []
    grown = shapely.unary_union([p.buffer(margin_m, join_style="mitre", mitre_limit=2.0) for p in polygons])
    return list(getattr(grown, "geoms", [grown]))


@dataclass(frozen=True, eq=False)
class VisibilityGraph:
    """Shortest obstacle-avoiding distances to one goal point, around ``obstacles`` (local metres).

    ``nodes`` (k, 2) are the obstacles' vertices; ``dist_m`` their shortest distance to the goal;
    ``next_node`` the next node on that path (-1 = straight to the goal).
    """

    goal: tuple[float, float]
    obstacles: tuple[Polygon, ...]
    nodes: NDArray[np.float64]
    dist_m: NDArray[np.float64]
    next_node: NDArray[np.int64]
    cores: BaseGeometry | None = None

    def _blocked(self, x: NDArray[np.float64], y: NDArray[np.float64], tx: NDArray[np.float64],
                 ty: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Whether each segment (x, y) -> (tx, ty) passes through an obstacle's interior.

        A segment with an end inside an inflated obstacle (a vehicle within the margin) is tested against
        the obstacle's core (the uninflated no-fly polygons) instead, so it can still leave.
        """
        if not self.obstacles:
            return np.zeros(np.broadcast(x, tx).shape, dtype=bool)
        xb, yb, txb, tyb = np.broadcast_arrays(x, y, tx, ty)
        coords = np.stack([np.stack([xb, yb], -1), np.stack([txb, tyb], -1)], axis=-2).reshape(-1, 2, 2)
        lines = shapely.linestrings(coords)
        p0 = shapely.points(coords[:, 0, :])
        p1 = shapely.points(coords[:, 1, :])
        out = np.zeros(len(lines), dtype=bool)
        for ob, shrunk in zip(self.obstacles, _shrunk(self.obstacles), strict=True):
            hit = shapely.intersects(shrunk, lines)
            end_in = shapely.contains(shrunk, p0) | shapely.contains(shrunk, p1)
            if np.any(end_in) and self.cores is not None:
                core = shapely.intersection(ob, self.cores)
                idx = np.nonzero(end_in)[0]
                hit[idx] = (shapely.intersects(core.buffer(-1e-6 * max(1.0, _margin(ob))), lines[idx])
                            if not core.is_empty else False)
            out |= hit
        return out.reshape(xb.shape)

    def distance_m(self, x_m: ArrayLike, y_m: ArrayLike) -> NDArray[np.float64]:
        """Shortest obstacle-avoiding distance from each point to the goal (straight-line pieces), metres."""
        x = np.atleast_1d(np.asarray(x_m, dtype=float))
        y = np.atleast_1d(np.asarray(y_m, dtype=float))
        gx, gy = self.goal
        best = np.hypot(gx - x, gy - y)
        if not self.obstacles:
            return best
        direct_blocked = self._blocked(x, y, np.full_like(x, gx), np.full_like(y, gy))
        if np.any(direct_blocked):
            idx = np.nonzero(direct_blocked)[0]
            best[idx] = np.inf
            nx, ny = self.nodes[:, 0], self.nodes[:, 1]
            bl = self._blocked(x[idx, None], y[idx, None], nx[None, :], ny[None, :])
            d = np.hypot(nx[None, :] - x[idx, None], ny[None, :] - y[idx, None]) + self.dist_m[None, :]
            d = np.where(bl, np.inf, d)
            best[idx] = np.min(d, axis=1)
        return best

    def waypoints(self, x_m: float, y_m: float) -> list[tuple[float, float]]:
        """The shortest path's waypoints from (x_m, y_m) to the goal (excluding the start, including the goal)."""
        gx, gy = self.goal
        if not self._blocked(np.array([x_m]), np.array([y_m]), np.array([gx]), np.array([gy]))[0]:
            return [self.goal]
        nx, ny = self.nodes[:, 0], self.nodes[:, 1]
        bl = self._blocked(np.full(len(nx), x_m), np.full(len(nx), y_m), nx, ny)
        d = np.where(bl, np.inf, np.hypot(nx - x_m, ny - y_m) + self.dist_m)
        k = int(np.argmin(d))
        if not np.isfinite(d[k]):
            return [self.goal]
        out = []
        while k >= 0:
            out.append((float(nx[k]), float(ny[k])))
            k = int(self.next_node[k])
        out.append(self.goal)
        return out


def _margin(poly: Polygon) -> float:
    minx, miny, maxx, maxy = poly.bounds
    return max(maxx - minx, maxy - miny)


def _shrunk(obstacles: Sequence[Polygon]) -> list[BaseGeometry]:
    """Obstacles shrunk by a hair so that segments along an edge or through a vertex count as free."""
    return [ob.buffer(-1e-6 * max(1.0, _margin(ob))) for ob in obstacles]


def visibility_graph(goal: tuple[float, float], obstacles: Sequence[Polygon], *,
                     cores: BaseGeometry | None = None) -> VisibilityGraph:
    """Build the visibility graph of the obstacles' vertices and run Dijkstra from ``goal``.

    ``cores``: the uninflated no-fly area, used for segments that start or end inside an obstacle.
    """
    obs = tuple(o for o in obstacles if not o.is_empty)
    verts: list[tuple[float, float]] = []
    for o in obs:
        for ring in (o.exterior, *o.interiors):
            verts.extend((float(c[0]), float(c[1])) for c in list(ring.coords)[:-1])
    nodes = np.asarray(verts, dtype=float).reshape(-1, 2)
    g = VisibilityGraph(goal, obs, nodes, np.zeros(len(nodes)), np.full(len(nodes), -1, dtype=np.int64), cores)
    k = len(nodes)
    if k == 0:
        return g
    # vertices strictly inside another obstacle can never be on a shortest path
    alive = np.ones(k, dtype=bool)
    pts = shapely.points(nodes)
    for sh in _shrunk(obs):
        alive &= ~shapely.contains(sh, pts)
    ii, jj = np.triu_indices(k, 1)
    blocked = g._blocked(nodes[ii, 0], nodes[ii, 1], nodes[jj, 0], nodes[jj, 1])
    adj: list[list[tuple[int, float]]] = [[] for _ in range(k)]
    for a, b, bl in zip(ii.tolist(), jj.tolist(), blocked.tolist(), strict=True):
        if bl or not (alive[a] and alive[b]):
            continue
        d = math.dist(nodes[a], nodes[b])
        adj[a].append((b, d))
        adj[b].append((a, d))
    to_goal = g._blocked(nodes[:, 0], nodes[:, 1], np.full(k, goal[0]), np.full(k, goal[1]))
    dist = np.full(k, np.inf)
    nxt = np.full(k, -1, dtype=np.int64)
    heap: list[tuple[float, int, int]] = []
    for a in range(k):
        if alive[a] and not to_goal[a]:
            d = math.dist(nodes[a], goal)
            dist[a] = d
            heap.append((d, a, -1))
    heapq.heapify(heap)
    done = np.zeros(k, dtype=bool)
    while heap:
        d, a, via = heapq.heappop(heap)
        if done[a] or d > dist[a]:
            continue
        done[a] = True
        nxt[a] = via
        for b, w in adj[a]:
            nd = d + w
            if nd < dist[b] - 1e-9:
                dist[b] = nd
                heapq.heappush(heap, (nd, b, a))
    return VisibilityGraph(goal, obs, nodes, dist, nxt, cores)


def turn_then_straight_m(x_m: ArrayLike, y_m: ArrayLike, heading_rad: ArrayLike, tx_m: ArrayLike, ty_m: ArrayLike,
                         radius_m: float) -> NDArray[np.float64]:
    """Length of the shortest turn-then-straight path (radius ``radius_m``) from a pose to a point, metres.

    This is the shortest Dubins path to a point with free final heading whenever the point lies outside the
    turning circle on its side; a point inside both circles gets the longer way round (an upper bound).
    """
    x, y, th, tx, ty = (np.asarray(a, dtype=float) for a in (x_m, y_m, heading_rad, tx_m, ty_m))
    best = None
    for side in (1.0, -1.0):
        cx = x - side * radius_m * np.sin(th)
        cy = y + side * radius_m * np.cos(th)
        dcx, dcy = tx - cx, ty - cy
        dc = np.hypot(dcx, dcy)
        tang = np.sqrt(np.maximum(dc * dc - radius_m * radius_m, 0.0))
        # heading of the tangent line leaving the circle toward the target
        ang_c = np.arctan2(dcy, dcx)
        beta = np.arcsin(np.clip(radius_m / np.maximum(dc, 1e-9), -1.0, 1.0))
        out_heading = ang_c + side * beta
        turn = np.mod(side * (out_heading - th), 2 * np.pi)
        length = radius_m * turn + tang
        length = np.where(dc < radius_m, radius_m * 2 * np.pi + np.hypot(tx - x, ty - y) + 2 * radius_m, length)
        best = length if best is None else np.minimum(best, length)
    assert best is not None
    return best


@dataclass(frozen=True, eq=False)
class ExitTimer:
    """T_i: minimum time (s) from poses to one vehicle's exit: visibility-graph distance plus the first turn."""

    graph: VisibilityGraph
    speed_m_s: float
    turn_radius_m: float

    def min_time_s(self, x_m: ArrayLike, y_m: ArrayLike, heading_rad: ArrayLike) -> NDArray[np.float64]:
        x = np.atleast_1d(np.asarray(x_m, dtype=float))
        y = np.atleast_1d(np.asarray(y_m, dtype=float))
        th = np.atleast_1d(np.asarray(heading_rad, dtype=float))
        d = self.graph.distance_m(x, y)
        straight = np.hypot(self.graph.goal[0] - x, self.graph.goal[1] - y)
        # the first turn: measured to the goal when it is in sight, else to the next waypoint (approximately)
        extra = np.zeros_like(d)
        direct = np.isclose(d, straight, rtol=1e-9, atol=1e-6)
        if np.any(direct):
            extra[direct] = turn_then_straight_m(x[direct], y[direct], th[direct], self.graph.goal[0],
                                                 self.graph.goal[1], self.turn_radius_m) - straight[direct]
        if np.any(~direct):
            extra[~direct] = np.pi * self.turn_radius_m + 2 * self.turn_radius_m
        return (d + np.maximum(extra, 0.0)) / self.speed_m_s


def exit_timer(goal: tuple[float, float], no_fly: Sequence[Polygon], *, speed_m_s: float, turn_radius_m: float,
               margin_m: float) -> ExitTimer:
    """An :class:`ExitTimer` around the no-fly polygons inflated by ``margin_m``."""
    cores = shapely.unary_union(list(no_fly)) if no_fly else None
    return ExitTimer(visibility_graph(goal, inflate(list(no_fly), margin_m), cores=cores), speed_m_s, turn_radius_m)


def segment_clear(line: LineString, obstacles: Sequence[BaseGeometry]) -> bool:
    """True when ``line`` does not enter any obstacle's interior."""
    return not any(line.intersects(o) and line.intersection(o).length > 1e-6 for o in obstacles)
