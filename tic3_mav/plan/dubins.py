"""Dubins paths for constant-speed vehicles: shortest paths between poses and to points, and sampling.

Frame: local metres (x east, y north); headings in radians CCW from east; curvature in 1/m, signed
(positive = turning left). A path is a :class:`Route`: a start pose and a sequence of constant-curvature
:class:`Segment` s (arcs of radius ≥ ρ and straights), so poses along it are exact (closed form) and it can
be sampled into :class:`~tic3_mav.trajectory.Trajectory` arrays at any resolution.

Provided:

- :func:`dubins_paths` / :func:`dubins_shortest`: the six Dubins words (LSL, RSR, LSR, RSL, RLR, LRL)
  between two poses for a turn radius;
- :func:`dubins_to_point`: shortest path to a point with a free final heading (CS or CC words);
- :func:`sample_route` / :func:`route_to_trajectory`: time-stamped samples at a constant speed;

Routes around obstacles and loiters to arrive on time: :mod:`tic3_mav.plan.transit`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from shapely.geometry import LineString

from tic3_mav.trajectory import Trajectory

TWO_PI = 2.0 * math.pi


#: A planar pose: (x_m, y_m, heading_rad).
Pose2 = tuple[float, float, float]


def mod2pi(a: float) -> float:
    """``a`` wrapped to [0, 2π)."""
    r = math.fmod(a, TWO_PI)
    if r < 0:
        r += TWO_PI
    return 0.0 if r >= TWO_PI - 1e-10 else r  # a whole turn up to rounding is no turn


def wrap_pi(a: float) -> float:
    """``a`` wrapped to [-π, π)."""
    return mod2pi(a + math.pi) - math.pi


@dataclass(frozen=True)
class Segment:
    """A piece of constant curvature (1/m, + left) and length (m ≥ 0)."""

    curvature_1_m: float
    length_m: float


def advance(pose: Pose2, curvature_1_m: float, length_m: float) -> Pose2:
    """The pose reached after ``length_m`` metres at constant curvature, exactly (closed form)."""
    x, y, h = pose
    k = curvature_1_m
    if abs(k * length_m) < 1e-12:
        return (x + length_m * math.cos(h), y + length_m * math.sin(h), h + k * length_m)
    h1 = h + k * length_m
    return (x + (math.sin(h1) - math.sin(h)) / k, y - (math.cos(h1) - math.cos(h)) / k, h1)


@dataclass(frozen=True)
class Route:
    """A path given by a start pose and constant-curvature segments; ``word`` names it (e.g. "LSL")."""

    start: Pose2
    segments: tuple[Segment, ...]
    word: str = ""

    @property
    def length_m(self) -> float:
        return float(sum(s.length_m for s in self.segments))

    @property
    def max_abs_curvature_1_m(self) -> float:
        return max((abs(s.curvature_1_m) for s in self.segments if s.length_m > 0), default=0.0)

    def end_pose(self) -> Pose2:
        p = self.start
        for s in self.segments:
            p = advance(p, s.curvature_1_m, s.length_m)
        return (p[0], p[1], wrap_pi(p[2]))

    def then(self, other: Route, *, tolerance_m: float = 1e-3) -> Route:
        """This route followed by ``other``, which must start where this one ends (position and heading)."""
        e = self.end_pose()
        d = math.hypot(e[0] - other.start[0], e[1] - other.start[1])
        dh = abs(wrap_pi(e[2] - other.start[2]))
        if d > tolerance_m or dh > 1e-6:
            raise ValueError(f"route does not continue: gap {d:.3g} m, heading jump {math.degrees(dh):.3g}°")
        return Route(self.start, self.segments + other.segments, (self.word + "+" + other.word).strip("+"))

    def pose_at(self, s_m: float) -> Pose2:
        """Pose after ``s_m`` metres along the route (clamped to its ends)."""
        p = self.start
        left = max(0.0, s_m)
        for seg in self.segments:
            if left <= seg.length_m:
                return advance(p, seg.curvature_1_m, left)
            p = advance(p, seg.curvature_1_m, seg.length_m)
            left -= seg.length_m
        return p

    def truncated(self, s_m: float) -> Route:
        """The first ``s_m`` metres of the route."""
        out: list[Segment] = []
        left = max(0.0, s_m)
        for seg in self.segments:
            if left <= 0:
                break
            take = min(seg.length_m, left)
            out.append(Segment(seg.curvature_1_m, take))
            left -= take
        return Route(self.start, tuple(out), self.word)

    def split(self, s_m: float) -> tuple[Route, Route]:
        """The route cut ``s_m`` metres along: (the part before, the part after, starting where it ends)."""
        head = self.truncated(s_m)
        rest: list[Segment] = []
        left = max(0.0, s_m)
        for seg in self.segments:
            if left >= seg.length_m:
                left -= seg.length_m
                continue
            rest.append(Segment(seg.curvature_1_m, seg.length_m - left))
            left = 0.0
        return head, Route(head.end_pose(), tuple(rest), self.word)

    def bounds(self) -> tuple[float, float, float, float]:
        """A box (minx, miny, maxx, maxy) containing the route: segment ends, and whole circles for arcs."""
        xs, ys = [self.start[0]], [self.start[1]]
        p = self.start
        for seg in self.segments:
            q = advance(p, seg.curvature_1_m, seg.length_m)
            xs.append(q[0])
            ys.append(q[1])
            if seg.curvature_1_m != 0:
                rad = 1.0 / abs(seg.curvature_1_m)
                cx = p[0] - math.sin(p[2]) / seg.curvature_1_m
                cy = p[1] + math.cos(p[2]) / seg.curvature_1_m
                xs += [cx - rad, cx + rad]
                ys += [cy - rad, cy + rad]
            p = q
        return min(xs), min(ys), max(xs), max(ys)

    def polyline(self, *, max_step_m: float, max_turn_rad: float = 0.05) -> NDArray[np.float64]:
        """(n, 2) positions along the route, spaced ≤ ``max_step_m`` and ≤ ``max_turn_rad`` of heading."""
        s, _ = _sample_s(self, max_step_m=max_step_m, max_turn_rad=max_turn_rad)
        x, y, _h, _k = poses_along(self, s)
        return np.column_stack([x, y])

    def line(self, *, max_step_m: float | None = None, max_turn_rad: float = 0.05) -> LineString:
        """The route as a shapely LineString (densified on arcs; straights keep only their end points)."""
        step = max_step_m if max_step_m is not None else max(self.length_m, 1.0)
        xy = self.polyline(max_step_m=step, max_turn_rad=max_turn_rad)
        keep = np.concatenate([[True], np.any(np.abs(np.diff(xy, axis=0)) > 1e-9, axis=1)])
        xy = xy[keep]
        if len(xy) < 2:
            xy = np.vstack([xy, xy + 1e-9])
        return LineString(xy)


_WORDS = ("LSL", "RSR", "LSR", "RSL", "RLR", "LRL")


def _word_params(word: str, alpha: float, beta: float, d: float) -> tuple[float, float, float] | None:
    """Normalised segment lengths (t, p, q) of a Dubins word (Shkel & Lumelsky's closed forms)."""
    sa, sb, ca, cb = math.sin(alpha), math.sin(beta), math.cos(alpha), math.cos(beta)
    cab = math.cos(alpha - beta)
    if word == "LSL":
        p2 = 2 + d * d - 2 * cab + 2 * d * (sa - sb)
        p2 = 0.0 if -1e-10 < p2 < 0 else p2
        if p2 < 0:
            return None
        tmp = math.atan2(cb - ca, d + sa - sb)
        return mod2pi(-alpha + tmp), math.sqrt(p2), mod2pi(beta - tmp)
    if word == "RSR":
        p2 = 2 + d * d - 2 * cab + 2 * d * (sb - sa)
        p2 = 0.0 if -1e-10 < p2 < 0 else p2
        if p2 < 0:
            return None
        tmp = math.atan2(ca - cb, d - sa + sb)
        return mod2pi(alpha - tmp), math.sqrt(p2), mod2pi(-beta + tmp)
    if word == "LSR":
        p2 = -2 + d * d + 2 * cab + 2 * d * (sa + sb)
        p2 = 0.0 if -1e-10 < p2 < 0 else p2
        if p2 < 0:
            return None
        p = math.sqrt(p2)
        tmp = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, p)
        return mod2pi(-alpha + tmp), p, mod2pi(-beta + tmp)
    if word == "RSL":
        p2 = d * d - 2 + 2 * cab - 2 * d * (sa + sb)
        p2 = 0.0 if -1e-10 < p2 < 0 else p2
        if p2 < 0:
            return None
        p = math.sqrt(p2)
        tmp = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, p)
        return mod2pi(alpha - tmp), p, mod2pi(beta - tmp)
    if word == "RLR":
        c = (6.0 - d * d + 2 * cab + 2 * d * (sa - sb)) / 8.0
        c = max(-1.0, min(1.0, c)) if abs(c) < 1 + 1e-10 else c
        if abs(c) > 1:
            return None
        p = mod2pi(TWO_PI - math.acos(c))
        t = mod2pi(alpha - math.atan2(ca - cb, d - sa + sb) + p / 2.0)
        return t, p, mod2pi(alpha - beta - t + p)
    if word == "LRL":
        c = (6.0 - d * d + 2 * cab + 2 * d * (sb - sa)) / 8.0
        c = max(-1.0, min(1.0, c)) if abs(c) < 1 + 1e-10 else c
        if abs(c) > 1:
            return None
        p = mod2pi(TWO_PI - math.acos(c))
        t = mod2pi(-alpha - math.atan2(ca - cb, d + sa - sb) + p / 2.0)
        return t, p, mod2pi(beta - alpha - t + p)
    raise ValueError(word)


def _letter_curvature(letter: str, radius_m: float) -> float:
    return {"L": 1.0 / radius_m, "R": -1.0 / radius_m, "S": 0.0}[letter]


def _close(a: Pose2, b: Pose2, scale_m: float) -> bool:
    tol = 1e-6 * max(1.0, scale_m)
    return math.hypot(a[0] - b[0], a[1] - b[1]) <= tol and abs(wrap_pi(a[2] - b[2])) <= 1e-6


def dubins_paths(start: Pose2, goal: Pose2, radius_m: float) -> list[Route]:
    """Every feasible Dubins word from ``start`` to ``goal`` for turn radius ``radius_m``, shortest first.

    Each candidate is checked by integrating it exactly and comparing its end with ``goal``.
    """
    if radius_m <= 0:
        raise ValueError(f"turn radius must be positive, got {radius_m}")
    dx, dy = goal[0] - start[0], goal[1] - start[1]
    big_d = math.hypot(dx, dy)
    d = big_d / radius_m
    phi = math.atan2(dy, dx) if big_d > 0 else 0.0
    alpha, beta = mod2pi(start[2] - phi), mod2pi(goal[2] - phi)
    out: list[Route] = []
    for w in _WORDS:
        prm = _word_params(w, alpha, beta, d)
        if prm is None:
            continue
        segs = tuple(Segment(_letter_curvature(c, radius_m), v * radius_m) for c, v in zip(w, prm, strict=True))
        r = Route(start, tuple(s for s in segs if s.length_m > 1e-9), w)
        if _close(r.end_pose(), goal, big_d + radius_m):
            out.append(r)
    out.sort(key=lambda r: r.length_m)
    return out


def dubins_shortest(start: Pose2, goal: Pose2, radius_m: float) -> Route:
    """The shortest Dubins path from ``start`` to ``goal`` (poses) for turn radius ``radius_m``."""
    paths = dubins_paths(start, goal, radius_m)
    if not paths:  # pragma: no cover - one of the six words always exists
        raise ValueError("no Dubins path found")
    return paths[0]


def dubins_to_point_paths(start: Pose2, xy: tuple[float, float], radius_m: float) -> list[Route]:
    """Paths from ``start`` to the point ``xy`` with free final heading (words LS, RS, LR, RL), shortest first.

    The shortest path to a point is a turn then a straight (CS) or two opposite turns (CC, when the point
    lies inside a turning circle). Each candidate is verified by exact integration.
    """
    if radius_m <= 0:
        raise ValueError(f"turn radius must be positive, got {radius_m}")
    x, y, h = start
    px, py = xy
    near = math.hypot(px - x, py - y)
    if near <= 1e-7 * max(1.0, radius_m):  # already there (to rounding): not a full circle back to it
        return [Route(start, (Segment(0.0, near),), "S")]
    out: list[Route] = []
    for sgn, letter in ((1.0, "L"), (-1.0, "R")):
        k = sgn / radius_m
        cx, cy = x - sgn * radius_m * math.sin(h), y + sgn * radius_m * math.cos(h)
        vx, vy = px - cx, py - cy
        dist = math.hypot(vx, vy)
        beta0 = h - sgn * math.pi / 2.0
        if dist >= radius_m:  # CS
            straight = math.sqrt(max(0.0, dist * dist - radius_m * radius_m))
            beta1 = math.atan2(vy, vx) - sgn * math.atan2(straight, radius_m)
            arc = mod2pi(sgn * (beta1 - beta0))
            if arc > TWO_PI - 1e-9:
                arc = 0.0
            segs = [Segment(k, arc * radius_m), Segment(0.0, straight)]
            out.append(Route(start, tuple(s for s in segs if s.length_m > 1e-9), letter + "S"))
        if radius_m <= dist <= 3.0 * radius_m or dist < radius_m:  # CC: tangent to a second, opposite circle
            # Centre c2 with |c2 - c1| = 2ρ and |c2 - p| = ρ.
            if not (radius_m - 1e-9 <= dist <= 3.0 * radius_m + 1e-9) or dist < 1e-12:
                continue
            a = (4 * radius_m**2 - radius_m**2 + dist * dist) / (2 * dist)
            hh = math.sqrt(max(0.0, 4 * radius_m**2 - a * a))
            ux, uy = vx / dist, vy / dist
            for side in (1.0, -1.0):
                c2x = cx + a * ux - side * hh * uy
                c2y = cy + a * uy + side * hh * ux
                tx, ty = (cx + c2x) / 2.0, (cy + c2y) / 2.0
                beta1 = math.atan2(ty - cy, tx - cx)
                arc1 = mod2pi(sgn * (beta1 - beta0))
                g0 = math.atan2(ty - c2y, tx - c2x)
                g1 = math.atan2(py - c2y, px - c2x)
                arc2 = mod2pi(-sgn * (g1 - g0))
                segs = [Segment(k, arc1 * radius_m), Segment(-k, arc2 * radius_m)]
                other = "R" if letter == "L" else "L"
                out.append(Route(start, tuple(s for s in segs if s.length_m > 1e-9), letter + other))
    scale = math.hypot(px - x, py - y) + radius_m
    good = []
    for r in out:
        e = r.end_pose()
        if math.hypot(e[0] - px, e[1] - py) <= 1e-6 * max(1.0, scale):
            good.append(r)
    good.sort(key=lambda r: r.length_m)
    return good


def dubins_to_point(start: Pose2, xy: tuple[float, float], radius_m: float) -> Route:
    """The shortest path from ``start`` to the point ``xy``, final heading free."""
    paths = dubins_to_point_paths(start, xy, radius_m)
    if not paths:  # pragma: no cover - CS exists on the side whose circle does not contain the point
        raise ValueError("no path to point found")
    return paths[0]


def _sample_s(route: Route, *, max_step_m: float, max_turn_rad: float) -> tuple[NDArray[np.float64], list[int]]:
    """Arc-length stations along the route (always including segment boundaries) and each one's segment."""
    stations: list[float] = [0.0]
    seg_of: list[int] = []
    s0 = 0.0
    for i, seg in enumerate(route.segments):
        if seg.length_m <= 0:
            continue
        n = max(1, math.ceil(seg.length_m / max_step_m - 1e-9))
        if seg.curvature_1_m != 0:
            n = max(n, math.ceil(abs(seg.curvature_1_m) * seg.length_m / max_turn_rad - 1e-9))
        for j in range(1, n + 1):
            stations.append(s0 + seg.length_m * j / n)
            seg_of.append(i)
        s0 += seg.length_m
    if not seg_of:
        seg_of.append(0)
    seg_of.append(seg_of[-1])  # the last station takes the last segment's curvature
    return np.asarray(stations), seg_of


def poses_along(route: Route, s: NDArray[np.float64]
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Exact poses and curvature at arc-length stations ``s`` (a station on a boundary takes the next segment)."""
    segs = [sg for sg in route.segments if sg.length_m > 0]
    s = np.asarray(s, dtype=float)
    if not segs:
        n = len(s)
        return (np.full(n, route.start[0]), np.full(n, route.start[1]), np.full(n, route.start[2]), np.zeros(n))
    starts = [route.start]
    for sg in segs[:-1]:
        starts.append(advance(starts[-1], sg.curvature_1_m, sg.length_m))
    base = np.concatenate([[0.0], np.cumsum([sg.length_m for sg in segs])[:-1]])
    idx = np.clip(np.searchsorted(base, s + 1e-9, side="right") - 1, 0, len(segs) - 1)
    x0 = np.array([p[0] for p in starts])[idx]
    y0 = np.array([p[1] for p in starts])[idx]
    h0 = np.array([p[2] for p in starts])[idx]
    k = np.array([sg.curvature_1_m for sg in segs])[idx]
    ds = np.clip(s - base[idx], 0.0, np.array([sg.length_m for sg in segs])[idx])
    h = h0 + k * ds
    straight = np.abs(k * ds) < 1e-12
    kk = np.where(straight, 1.0, k)
    x = np.where(straight, x0 + ds * np.cos(h0), x0 + (np.sin(h) - np.sin(h0)) / kk)
    y = np.where(straight, y0 + ds * np.sin(h0), y0 - (np.cos(h) - np.cos(h0)) / kk)
    return x, y, h, k


def sample_route(route: Route, *, speed_m_s: float, t0_s: float, dt_s: float, max_turn_rad: float = 0.05
                 ) -> tuple[NDArray[np.float64], ...]:
    """Samples (t_s, x_m, y_m, heading_rad, curvature_1_m) of the route flown at ``speed_m_s`` from ``t0_s``.

    Samples are at most ``dt_s`` apart and at most ``max_turn_rad`` of heading apart on arcs (so the chord
    of a sampled arc is within 0.01 % of its length), and include every segment boundary; the curvature of
    a sample is that of the segment starting there. Headings are wrapped to [-π, π).
    """
    if speed_m_s <= 0 or dt_s <= 0:
        raise ValueError("speed and dt must be positive")
    s, _ = _sample_s(route, max_step_m=speed_m_s * dt_s, max_turn_rad=max_turn_rad)
    x, y, h, k = poses_along(route, s)
    h = (h + math.pi) % TWO_PI - math.pi
    return t0_s + s / speed_m_s, x, y, h, k


def route_to_trajectory(vehicle: str, route: Route, *, speed_m_s: float, t0_s: float, dt_s: float,
                        max_turn_rad: float = 0.05) -> Trajectory:
    """The route as a :class:`Trajectory` of ``vehicle`` (see :func:`sample_route`)."""
    t, x, y, h, k = sample_route(route, speed_m_s=speed_m_s, t0_s=t0_s, dt_s=dt_s, max_turn_rad=max_turn_rad)
    if len(t) < 2:
        t = np.array([t0_s, t0_s + 1e-6])
        x, y, h, k = (np.repeat(a[:1], 2) for a in (x, y, h, k))
    return Trajectory(vehicle, t, x, y, h, k)
