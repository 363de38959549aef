"""The global layout: which vehicle sweeps which ground, in an order that ends at its exit.

TIC³'s receding-horizon IP sees a few steps ahead; on a large area that is myopic (vehicles meander over
ground another vehicle will see, then dash to the exit). This stage gives it the global view: every
vehicle gets a *guide route*, a polyline from its entry through free waypoints to its exit, and the
routes of the whole fleet are chosen together to maximise the area of Ω their footprints sweep (the union,
so overlap between vehicles costs what it should), subject to each vehicle's travel budget v·T (with an
allowance for its turns) and to no leg crossing a no-fly zone grown by the planned clearance plus the turn
radius.

The search is simulated annealing over the waypoints (move one, move a run of them, insert, delete), scored
incrementally on a square raster of Ω (pixel = a fifth of the smallest footprint radius, at most
:data:`MAX_PIXELS` pixels). Seeded and sized by an iteration count (not by the clock): the same problem and
seed give the same layout on any machine.

Frame: local metres (x east, y north); times in seconds.
"""

from __future__ import annotations

import itertools
import math
import random
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import LineString, Polygon
from shapely.geometry.base import BaseGeometry
from shapely.ops import unary_union

from tic3_mav.errors import PlanningError
from tic3_mav.plan import dubins
from tic3_mav.plan.dubins import Route, route_to_trajectory, sample_route
from tic3_mav.plan.lawnmower import plan_lawnmower
from tic3_mav.plan.safety import no_fly_margin_m, route_obstacles, separation_margin_m, timed_exit_route
from tic3_mav.problem import Problem, Vehicle
from tic3_mav.trajectory import Plan, Trajectory

MAX_PIXELS = 40_000
XY = tuple[float, float]


@dataclass(frozen=True)
class GuideRoutes:
    """Per vehicle, the guide polyline (local metres) from entry to exit, and the raster score of the fleet."""

    points_m: dict[str, tuple[XY, ...]]
    raster_coverage: float
    iterations: int

    def interior(self, name: str) -> tuple[XY, ...]:
        """The free waypoints of vehicle ``name`` (the polyline without its entry and exit)."""
        return self.points_m[name][1:-1]


@dataclass
class _Raster:
    x0: float
    y0: float
    px_m: float
    weight: NDArray[np.float64]  # (ny, nx): area (m²) of the pixel counted in the objective (inside Ω, unseen)
    cx: NDArray[np.float64]  # pixel centre x per column
    cy: NDArray[np.float64]  # pixel centre y per row


def _raster(problem: Problem, covered: BaseGeometry | None, *, pixels_per_radius: float = 5.0) -> _Raster:
    rmin = min(v.footprint_radius_m for v in problem.vehicles)
    minx, miny, maxx, maxy = problem.area.bounds
    px = max(rmin / pixels_per_radius, math.sqrt((maxx - minx) * (maxy - miny) / MAX_PIXELS))
    nx = max(1, math.ceil((maxx - minx) / px))
    ny = max(1, math.ceil((maxy - miny) / px))
    cx = minx + (np.arange(nx) + 0.5) * px
    cy = miny + (np.arange(ny) + 0.5) * px
    gx, gy = np.meshgrid(cx, cy)
    inside = shapely.contains_xy(problem.area, gx, gy)
    if covered is not None and not covered.is_empty:
        inside &= ~shapely.contains_xy(covered, gx, gy)
    return _Raster(minx, miny, px, inside.astype(float) * px * px, cx, cy)


def _budget_m(v: Vehicle, reserve: float) -> float:
    return v.speed_m_s * (v.exit.t_s - v.entry.t_s) * (1.0 - reserve)


class _Search:
    """Incremental state of the annealing: per-vehicle segment counts and the fleet's pixel counts."""

    def __init__(self, problem: Problem, ras: _Raster, forbidden: dict[str, BaseGeometry], reserve: float,
                 vehicles: Sequence[Vehicle]) -> None:
        self.problem = problem
        self.ras = ras
        self.forbidden = forbidden
        self.vehicles = list(vehicles)
        self.budget = [_budget_m(v, reserve) for v in self.vehicles]
        ny, nx = ras.weight.shape
        self.cnt = [np.zeros((ny, nx), dtype=np.int32) for _ in self.vehicles]
        self.fleet = np.zeros((ny, nx), dtype=np.int32)
        self.pts: list[list[XY]] = []
        self.score = 0.0
        self._separation_model()

    # -- separation of same-altitude vehicles ----------------------------------------------------------

    def _separation_model(self) -> None:
        """Same-altitude partners, the distance they are planned apart, and the common sample times.

        A guide is timed as flown at constant speed along its model length (:meth:`leg_lengths_m`), holding
        its entry before it starts and its exit after it arrives (a multirotor lands, a
        fixed-wing loiters there). The planned distance is d_safe + the planner's separation margin + two
        seconds of flight of the faster vehicle (flown Dubins timing differs from this model a little).
        """

        vs = self.vehicles
        self.partners: list[list[int]] = [[j for j, o in enumerate(vs) if j != k and math.isclose(
            o.altitude_m, v.altitude_m, abs_tol=1e-6)] for k, v in enumerate(vs)]
        self.pos: list[tuple[NDArray[np.float64], NDArray[np.float64]] | None] = [None] * len(vs)
        self.viol = np.zeros((len(vs), len(vs)))
        self.sep_t = np.zeros(0)
        self.need_m = 0.0
        if not any(self.partners):
            return
        self.need_m = self.problem.d_safe_m + separation_margin_m(self.problem) + 2.0 * max(
            v.speed_m_s for k, v in enumerate(vs) if self.partners[k])
        t0 = min(v.entry.t_s for v in vs)
        t1 = max(v.exit.t_s for v in vs)
        dt = min(self.need_m / (2.0 * v.speed_m_s) for k, v in enumerate(vs) if self.partners[k])
        n = int(min(6000, max(2, math.ceil((t1 - t0) / dt) + 1)))
        self.sep_t = np.linspace(t0, t1, n)
        self.sep_dt = (t1 - t0) / max(1, n - 1)

    def positions(self, k: int, pts: Sequence[XY], legs_m: NDArray[np.float64] | None = None
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Model positions of vehicle ``k`` along ``pts`` at the common sample times (see above); ``legs_m``:
        its :meth:`leg_lengths_m` when the caller has them already."""
        v = self.vehicles[k]
        p = np.asarray(pts)
        legs = self.leg_lengths_m(k, pts) if legs_m is None else legs_m
        tw = v.entry.t_s + np.concatenate([[0.0], np.cumsum(legs)]) / v.speed_m_s
        return np.interp(self.sep_t, tw, p[:, 0]), np.interp(self.sep_t, tw, p[:, 1])

    def violation(self, k: int, pos: tuple[NDArray[np.float64], NDArray[np.float64]]) -> NDArray[np.float64]:
        """Per partner j: ∫ max(0, need - distance) dt (m·s) between ``k`` at ``pos`` and ``j``'s current guide."""
        out = np.zeros(len(self.vehicles))
        for j in self.partners[k]:
            pj = self.pos[j]
            if pj is None:
                continue
            gap = self.need_m - np.hypot(pos[0] - pj[0], pos[1] - pj[1])
            out[j] = float(np.clip(gap, 0.0, None).sum()) * self.sep_dt
        return out

    def set_positions(self, k: int, pos: tuple[NDArray[np.float64], NDArray[np.float64]],
                      viol: NDArray[np.float64]) -> None:
        self.pos[k] = pos
        self.viol[k, :] = viol
        self.viol[:, k] = viol

    # -- geometry ----------------------------------------------------------------------------------

    def _bbox(self, segs: Sequence[tuple[XY, XY]], r: float) -> tuple[slice, slice] | None:
        ras = self.ras
        xs = [p[0] for s in segs for p in s]
        ys = [p[1] for s in segs for p in s]
        ny, nx = ras.weight.shape
        i0 = max(0, math.floor((min(xs) - r - ras.x0) / ras.px_m))
        i1 = min(nx, math.ceil((max(xs) + r - ras.x0) / ras.px_m) + 1)
        j0 = max(0, math.floor((min(ys) - r - ras.y0) / ras.px_m))
        j1 = min(ny, math.ceil((max(ys) + r - ras.y0) / ras.px_m) + 1)
        if i0 >= i1 or j0 >= j1:
            return None
        return slice(j0, j1), slice(i0, i1)

    def _seg_mask(self, a: XY, b: XY, r: float, box: tuple[slice, slice]) -> NDArray[np.bool_]:
        x = self.ras.cx[box[1]][None, :]
        y = self.ras.cy[box[0]][:, None]
        dx, dy = b[0] - a[0], b[1] - a[1]
        ll = dx * dx + dy * dy
        if ll <= 0.0:
            return (x - a[0]) ** 2 + (y - a[1]) ** 2 <= r * r
        t = np.clip(((x - a[0]) * dx + (y - a[1]) * dy) / ll, 0.0, 1.0)
        return (x - a[0] - t * dx) ** 2 + (y - a[1] - t * dy) ** 2 <= r * r

    def leg_lengths_m(self, k: int, pts: Sequence[XY]) -> NDArray[np.float64]:
        """Flown length of each leg: the turn-then-straight Dubins path (radius ρ) to its end point, starting
        with the heading of the leg before (the entry heading for the first); a point inside the turning
        circle costs a full circle more. Vectorised; the exact flown route differs by the heading error of
        taking the previous leg's direction for the heading there."""
        v = self.vehicles[k]
        rho = v.turn_radius_m
        p = np.asarray(pts)
        d = np.diff(p, axis=0)
        ell = np.hypot(d[:, 0], d[:, 1])
        head = np.arctan2(d[:, 1], d[:, 0])
        start = np.concatenate([[v.entry.heading_rad], head[:-1]])
        rel = head - start
        bx, by = ell * np.cos(rel), np.abs(ell * np.sin(rel))
        dy = by - rho
        dd = np.hypot(bx, dy)
        t = np.sqrt(np.maximum(dd * dd - rho * rho, 0.0))
        phi = (np.arctan2(dy, bx) + np.arctan2(rho, t)) % (2 * np.pi)
        out = rho * phi + t
        return np.where(dd < rho * (1 - 1e-9), 2 * np.pi * rho + ell, out)

    def length_m(self, k: int, pts: Sequence[XY]) -> float:
        """Model flown length of the guide (:meth:`leg_lengths_m` summed)."""
        return float(self.leg_lengths_m(k, pts).sum())

    def clear(self, k: int, a: XY, b: XY) -> bool:
        f = self.forbidden[self.vehicles[k].name]
        return f.is_empty or not f.intersects(LineString([a, b]))

    # -- incremental scoring -------------------------------------------------------------------------

    def delta(self, k: int, old: Sequence[tuple[XY, XY]], new: Sequence[tuple[XY, XY]]
              ) -> tuple[float, tuple[slice, slice] | None, NDArray[np.int32] | None]:
        # a pixel counts when its centre is half a pixel inside the footprint: sweeps exactly 2r apart on the
        # raster leave slivers the exact (continuous) coverage sees, so lanes are made to overlap a little
        r = self.vehicles[k].footprint_radius_m - 0.5 * self.ras.px_m
        box = self._bbox(list(old) + list(new), r)
        if box is None:
            return 0.0, None, None
        cnt = self.cnt[k][box]
        sub = cnt.copy()
        for a, b in old:
            sub -= self._seg_mask(a, b, r, box)
        for a, b in new:
            sub += self._seg_mask(a, b, r, box)
        was = cnt > 0
        now = sub > 0
        fl = self.fleet[box]
        nf = fl - was + now
        d = float((self.ras.weight[box] * ((nf > 0).astype(float) - (fl > 0))).sum())
        return d, box, sub

    def apply(self, k: int, box: tuple[slice, slice] | None, sub: NDArray[np.int32] | None, d: float) -> None:
        if box is None or sub is None:
            return
        was = self.cnt[k][box] > 0
        self.cnt[k][box] = sub
        self.fleet[box] += (sub > 0).astype(np.int32) - was
        self.score += d

    def set_route(self, k: int, pts: list[XY]) -> None:
        old = list(zip(self.pts[k][:-1], self.pts[k][1:], strict=True)) if k < len(self.pts) else []
        new = list(itertools.pairwise(pts))
        d, box, sub = self.delta(k, old, new)
        self.apply(k, box, sub, d)
        if self.partners[k]:
            pos = self.positions(k, pts)
            self.set_positions(k, pos, self.violation(k, pos))
        if k < len(self.pts):
            self.pts[k] = pts
        else:
            self.pts.append(pts)


def _forbidden(problem: Problem) -> dict[str, BaseGeometry]:

    out: dict[str, BaseGeometry] = {}
    outside: BaseGeometry = problem.outside_area() if problem.planner.keep_inside_area else Polygon()
    for v in problem.vehicles:
        grow = no_fly_margin_m(problem, v) + 1.5 * v.turn_radius_m
        parts: list[BaseGeometry] = []
        for z in problem.no_fly:
            g = z.polygon.buffer(grow, join_style="mitre")
            # never forbid the vehicle's own entry or exit
            for p in ((v.entry.x_m, v.entry.y_m), (v.exit.x_m, v.exit.y_m)):
                d = float(z.polygon.distance(shapely.Point(p)))
                if d < grow:
                    g = z.polygon.buffer(0.9 * d, join_style="mitre") if d > 0 else z.polygon
            parts.append(g)
        if problem.planner.keep_inside_area:
            parts.append(outside.buffer(v.turn_radius_m))
        f = unary_union(parts) if parts else Polygon()
        shapely.prepare(f)
        out[v.name] = f
    return out


def _initial(problem: Problem, v: Vehicle, search: _Search, k: int, *, lead_m: float) -> list[XY]:
    """Entry, a point ``lead_m`` ahead along the entry heading (leaving the entry as the vehicle must), exit."""
    e = (v.entry.x_m, v.entry.y_m)
    x = (v.exit.x_m, v.exit.y_m)
    ahead = (e[0] + lead_m * math.cos(v.entry.heading_rad), e[1] + lead_m * math.sin(v.entry.heading_rad))
    pts = [e, ahead, x]
    if search.length_m(k, pts) <= search.budget[k] and search.clear(k, e, ahead) and search.clear(k, ahead, x):
        return pts
    return [e, x]


def optimise_layout(problem: Problem, *, iterations: int, seed: int = 0, covered: BaseGeometry | None = None,
                    init: Mapping[str, Sequence[XY]] | None = None, reserve: float = 0.005,
                    vehicles: Sequence[str] | None = None, penalty_start: float = 0.3,
                    hard_share: float = 0.15, pixels_per_radius: float = 5.0,
                    temp_start: float = 2e-3, sigma_start: float = 0.15,
                    deadline: float | None = None, size_moves: bool = True) -> GuideRoutes:
    """Guide routes for the fleet by simulated annealing (``iterations`` proposals; deterministic per seed).

    ``init`` gives starting interior waypoints per vehicle (default: straight to the exit); ``reserve`` is the
    fraction of each vehicle's travel v·T kept back for what the polyline does not model (Dubins turns longer
    than the model's, the timed final approach). ``deadline`` (time.time()) is a safety cut for a machine much
    slower than the cost model: the annealing then stops early and ``GuideRoutes.iterations`` says where.
    """
    rng = random.Random(seed)
    ras = _raster(problem, covered, pixels_per_radius=pixels_per_radius)
    vs = [problem.vehicle(n) for n in vehicles] if vehicles else list(problem.vehicles)
    search = _Search(problem, ras, _forbidden(problem), reserve, vs)
    for k, v in enumerate(vs):
        start_pts: list[XY]
        if init and v.name in init:
            start_pts = [(v.entry.x_m, v.entry.y_m), *[(float(p[0]), float(p[1])) for p in init[v.name]],
                         (v.exit.x_m, v.exit.y_m)]
        else:
            start_pts = _initial(problem, v, search, k, lead_m=2.0 * v.footprint_radius_m)
        search.set_route(k, start_pts)
    minx, miny, maxx, maxy = problem.area.bounds
    span = max(maxx - minx, maxy - miny)
    total = float(ras.weight.sum())
    t_hi, t_lo = temp_start * total, 2e-6 * total
    sig_hi, sig_lo = sigma_start * span, 0.5 * min(v.footprint_radius_m for v in vs)
    # moves scale with the vehicle's footprint (a 70 km radar and a 10 km camera move by different amounts)
    r_ref = max(v.footprint_radius_m for v in vs)
    sig_scale = [math.sqrt(v.footprint_radius_m / r_ref) if size_moves else 1.0 for v in vs]
    cap = np.array([2 * v.footprint_radius_m * s for v, s in zip(vs, search.budget, strict=True)])
    pick = cap / cap.sum()
    # The travel budget is a penalty while annealing (2r·excess·λ, λ growing from penalty_start to 50), so
    # paths can pass through slightly-too-long shapes; the last hard_share of the iterations keep it hard.
    lengths = [search.length_m(k, search.pts[k]) for k in range(len(vs))]
    rate = [2.0 * v.footprint_radius_m for v in vs]
    n_hard = int(hard_share * iterations)

    fits = all(ln <= b for ln, b in zip(lengths, search.budget, strict=True)) and not search.viol.any()
    best_score = search.score if fits else -math.inf
    # separation violations (m·s) cost what the vehicle would sweep meanwhile, per metre of intrusion
    sep_rate = [2.0 * v.footprint_radius_m * v.speed_m_s / max(search.need_m, 1.0) for v in vs]
    best_pts = [list(p) for p in search.pts]

    def excess(k: int, length: float) -> float:
        return max(0.0, length - search.budget[k]) * rate[k]

    done = iterations
    for it in range(iterations):
        if deadline is not None and it % 2000 == 0 and time.time() > deadline:
            done = it
            break
        frac = it / max(1, iterations - 1)
        temp = t_hi * (t_lo / t_hi) ** frac
        sig = sig_hi * (sig_lo / sig_hi) ** frac
        hard = it >= iterations - n_hard
        lam = penalty_start * (50.0 / penalty_start) ** frac
        k = int(rng.choices(range(len(vs)), weights=pick)[0])
        sig_k = sig * sig_scale[k]
        pts = search.pts[k]
        n_in = len(pts) - 2
        u = rng.random()
        new: list[XY] = list(pts)
        if n_in == 0 or u < 0.25:  # insert a waypoint on a leg
            j = rng.randrange(len(pts) - 1)
            a, b = pts[j], pts[j + 1]
            f = rng.random()
            q = (a[0] + f * (b[0] - a[0]) + rng.gauss(0, sig_k), a[1] + f * (b[1] - a[1]) + rng.gauss(0, sig_k))
            new.insert(j + 1, q)
            lo, hi = j, j + 1
        elif u < 0.35 and n_in >= 1:  # delete one
            j = rng.randrange(1, len(pts) - 1)
            del new[j]
            lo, hi = j - 1, j + 1
        elif u < 0.5 and n_in >= 2:  # translate a run of waypoints
            j0 = rng.randrange(1, len(pts) - 1)
            j1 = min(len(pts) - 2, j0 + rng.randrange(1, 4))
            dx, dy = rng.gauss(0, sig_k), rng.gauss(0, sig_k)
            for j in range(j0, j1 + 1):
                new[j] = (pts[j][0] + dx, pts[j][1] + dy)
            lo, hi = j0 - 1, j1 + 1
        else:  # move one waypoint
            j = rng.randrange(1, len(pts) - 1)
            new[j] = (pts[j][0] + rng.gauss(0, sig_k), pts[j][1] + rng.gauss(0, sig_k))
            lo, hi = j - 1, j + 1
        # the changed legs: old ones between lo..hi of pts, new ones between lo..(hi + len change) of new
        dn = len(new) - len(pts)
        old_legs = list(zip(pts[lo:hi], pts[lo + 1:hi + 1], strict=True))
        new_legs = list(zip(new[lo:hi + dn], new[lo + 1:hi + dn + 1], strict=True))
        if any(not (minx - span <= p[0] <= maxx + span and miny - span <= p[1] <= maxy + span)
               for p in new[lo + 1:hi + dn]):
            continue
        legs = search.leg_lengths_m(k, new)
        length = float(legs.sum())
        pen_old, pen_new = excess(k, lengths[k]), excess(k, length)
        if hard and pen_new > 0 and pen_new >= pen_old:
            continue
        if any(not search.clear(k, a, b) for a, b in new_legs):
            continue
        if search.partners[k]:
            pos = search.positions(k, new, legs)
            viol = search.violation(k, pos)
            sep_old, sep_new = float(search.viol[k].sum()), float(viol.sum())
            if hard and sep_new > 0 and sep_new >= sep_old:
                continue
        else:
            sep_old = sep_new = 0.0
        d, box, sub = search.delta(k, old_legs, new_legs)
        dj = d - lam * (pen_new - pen_old) - lam * sep_rate[k] * (sep_new - sep_old)
        if dj >= 0 or rng.random() < math.exp(dj / temp):
            search.apply(k, box, sub, d)
            search.pts[k] = new
            lengths[k] = length
            if search.partners[k]:
                search.set_positions(k, pos, viol)
            if d > 0 and search.score > best_score and all(
                    ln <= b for ln, b in zip(lengths, search.budget, strict=True)) and not search.viol.any():
                best_score, best_pts = search.score, [list(p) for p in search.pts]
    if best_score > search.score + 1e-6:  # annealing wandered off: return the best layout it saw
        for k in range(len(vs)):
            search.set_route(k, best_pts[k])
            lengths[k] = search.length_m(k, best_pts[k])
    for k in range(len(vs)):  # still too long (rare): drop waypoints from the end until it fits
        while lengths[k] > search.budget[k] and len(search.pts[k]) > 2:
            search.set_route(k, search.pts[k][:-2] + search.pts[k][-1:])
            lengths[k] = search.length_m(k, search.pts[k])
    return GuideRoutes({v.name: tuple(search.pts[k]) for k, v in enumerate(vs)},
                       search.score / max(total, 1.0), done)


# --- From guide polylines to flyable routes ------------------------------------------------------------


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
        leg = dubins.transit_route(legs[-1].end_pose() if legs else start, p, v.turn_radius_m, obs)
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


# --- The layout search: several seeded annealing runs, in worker processes --------------------------------

#: annealing proposals per second of one core the search is sized with (measured about 4,000/s on the paper
#: scenario on a 2-core AMD EPYC; sizing is by this model, never by the clock, so plans are deterministic)
ITERATIONS_PER_S = 4000.0
#: model cost (s) of the lawnmower plan the fresh runs start from, x sqrt(vehicles) (its layouts are fewer
#: for a larger fleet, :func:`lawnmower_layouts`: measured 2.4 s for 4 vehicles, 2.6 s for 8)
LAWNMOWER_INIT_S = 1.2
#: model cost (s) per vehicle of flying one run's layout and measuring it exactly
EVALUATE_S = 0.06
#: iterations of a fresh run (from the lawnmower plan or from the direct route) and of one reheat of a
#: continued run (lower temperature, smaller moves: annealing again from a good layout keeps improving it)
FRESH_ITERATIONS = 24_000
REHEAT_ITERATIONS = 25_000
REHEAT_TEMP_START = 2e-4
REHEAT_SIGMA_START = 0.04
#: at most this many waypoints per vehicle taken from the lawnmower plan (the simplification coarsens until so)
MAX_INIT_WAYPOINTS = 200


@dataclass(frozen=True)
class LayoutRun:
    """One annealing run of the search.

    ``init``: "lawnmower" (start from a quick lawnmower plan), "direct" (straight to the exit) or "continue"
    (``reheats`` low-temperature runs from the ``parent``-th best layout of the first round).
    """

    seed: int
    init: str
    iterations: int
    reheats: int = 0
    parent: int = -1

    @property
    def model_s(self) -> float:
        return self.iterations * max(1, self.reheats) / ITERATIONS_PER_S


def lawnmower_layouts(n_vehicles: int) -> int:
    """Layouts the lawnmower start tries: 12 for four vehicles, fewer for more (its cost grows with the fleet)."""
    return max(2, min(12, 48 // max(1, n_vehicles)))


def layout_rounds(budget_s: float, *, workers: int, seed: int, n_vehicles: int = 4
                  ) -> tuple[list[LayoutRun], list[LayoutRun]]:
    """The runs of a layout search of ``budget_s`` wall time on ``workers`` parallel workers (model time),
    decided up front (callers pass the planned parallelism, not the CPU count, so the plan does not depend
    on the machine).

    Every fresh run starts from the same quick lawnmower plan (computed once before the runs,
    :data:`LAWNMOWER_INIT_S` x √vehicles) with its own seed, and every run's layout is flown and measured
    exactly after it (:data:`EVALUATE_S` per vehicle); both are serial and come off the budget first. Round
    one: two fresh runs per worker when the budget holds them and the reheats after, else one per worker using
    the whole budget. Round two: the best ``workers`` layouts of round one continued with reheats for the
    rest of the budget.
    """
    w = max(1, workers)
    serial_s = LAWNMOWER_INIT_S * math.sqrt(max(1, n_vehicles))
    fresh_s = FRESH_ITERATIONS / ITERATIONS_PER_S
    reheat_s = REHEAT_ITERATIONS / ITERATIONS_PER_S
    two_rounds = budget_s - serial_s - EVALUATE_S * n_vehicles * (3 * w + 1)
    if two_rounds < 2 * fresh_s + reheat_s:
        left = budget_s - serial_s - EVALUATE_S * n_vehicles * (w + 1)
        its = max(2000, int(left * ITERATIONS_PER_S))
        return [LayoutRun(seed + k, "lawnmower", its) for k in range(w)], []
    budget_s = two_rounds
    first = [LayoutRun(seed + k, "lawnmower", FRESH_ITERATIONS) for k in range(2 * w)]
    spent = sum(r.model_s for r in first) / w
    n_reheats = max(1, int((budget_s - spent) / reheat_s))
    second = [LayoutRun(seed + 2 * w + k, "continue", REHEAT_ITERATIONS, n_reheats, k) for k in range(w)]
    return first, second


def lawnmower_init(problem: Problem, *, covered: BaseGeometry | None, seed: int) -> dict[str, list[XY]]:
    """Interior waypoints of a quick lawnmower plan, simplified to its turn points (:func:`lawnmower_start`)."""
    return lawnmower_start(problem, covered=covered, seed=seed)[0]


def lawnmower_start(problem: Problem, *, covered: BaseGeometry | None, seed: int
                    ) -> tuple[dict[str, list[XY]], Plan]:
    """A quick lawnmower plan (:func:`lawnmower_layouts`) and its interior waypoints, simplified to its turn
    points."""

    lp = plan_lawnmower(problem, covered=covered, max_layouts=lawnmower_layouts(len(problem.vehicles)), seed=seed)
    out: dict[str, list[XY]] = {}
    info = lp.diagnostics.get("vehicles", {})
    for tr in lp.trajectories:
        v = problem.vehicle(tr.vehicle)
        # the sweep only: a vehicle done early loiters at its exit, and circles are no guide
        loiter_s = float(info.get(tr.vehicle, {}).get("loiter_s", 0.0) or 0.0)
        sweep = tr.until(tr.end_t_s - loiter_s) if 0 < loiter_s < tr.duration_s else tr
        # turn points only (a multirotor's tiny turn radius would keep every sample of its turns)
        tol = max(2.0 * v.turn_radius_m, 0.25 * v.footprint_radius_m)
        c = list(LineString(sweep.xy).simplify(tol).coords)
        while len(c) > MAX_INIT_WAYPOINTS:
            tol *= 2.0
            c = list(LineString(sweep.xy).simplify(tol).coords)
        out[tr.vehicle] = [(float(p[0]), float(p[1])) for p in c[1:-1]]
    return out, lp


def run_layout(problem: Problem, run: LayoutRun, covered: BaseGeometry | None, deadline: float | None,
               start: GuideRoutes | None = None, init: dict[str, list[XY]] | None = None
               ) -> GuideRoutes | PlanningError:
    """One run of the search (top level, for worker processes); planning errors are returned, not raised.

    A "continue" run anneals ``run.reheats`` times from ``start`` (each from the previous one's result); a
    "lawnmower" run from ``init`` (:func:`lawnmower_init`, computed here when not given); "direct" from the
    entry straight to the exit.
    """
    try:
        if run.init == "continue":
            if start is None:
                raise PlanningError("a continued layout run needs the layout it continues")
            g = start
            done = 0
            for r in range(run.reheats):
                g = optimise_layout(problem, iterations=run.iterations, seed=run.seed * 1000 + r, covered=covered,
                                    init={n: g.interior(n) for n in g.points_m}, deadline=deadline,
                                    temp_start=REHEAT_TEMP_START, sigma_start=REHEAT_SIGMA_START)
                done += g.iterations
                if g.iterations < run.iterations:
                    break
            return GuideRoutes(g.points_m, g.raster_coverage, done)
        if run.init == "lawnmower" and init is None:
            init = lawnmower_init(problem, covered=covered, seed=run.seed)
        return optimise_layout(problem, iterations=run.iterations, seed=run.seed, covered=covered,
                               init=init if run.init == "lawnmower" else None, deadline=deadline)
    except PlanningError as e:
        return e


def raster_timeline(problem: Problem, trajectories: Sequence[Trajectory], covered: BaseGeometry | None, *,
                    n_points: int = 40) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The planner's own (raster) coverage fraction of Ω over time: when each pixel is first seen (ground
    already ``covered`` counts as seen from the start)."""
    ras = _raster(problem, None)
    ny, nx = ras.weight.shape
    first = np.full((ny, nx), np.inf)
    if covered is not None and not covered.is_empty:
        gx, gy = np.meshgrid(ras.cx, ras.cy)
        first[shapely.contains_xy(covered, gx, gy)] = -np.inf
    t_end = max(tr.end_t_s for tr in trajectories)
    t0 = min(tr.start_t_s for tr in trajectories)
    for tr in trajectories:
        r = problem.vehicle(tr.vehicle).footprint_radius_m
        k = math.ceil(r / ras.px_m) + 1
        gi, gj = np.meshgrid(np.arange(-k, k + 1), np.arange(-k, k + 1))
        di, dj = gi.ravel(), gj.ravel()
        # samples about a pixel apart along the path; a pixel is seen when its centre is within r of one
        s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(tr.x_m), np.diff(tr.y_m)))])
        ss = np.linspace(0.0, s[-1], max(2, math.ceil(s[-1] / ras.px_m) + 1))
        x, y, t = np.interp(ss, s, tr.x_m), np.interp(ss, s, tr.y_m), np.interp(ss, s, tr.t_s)
        i = np.floor((x - ras.x0) / ras.px_m).astype(np.int64)
        j = np.floor((y - ras.y0) / ras.px_m).astype(np.int64)
        ii = (i[:, None] + di[None, :]).ravel()
        jj = (j[:, None] + dj[None, :]).ravel()
        tt = np.repeat(t, len(di))
        ok = (ii >= 0) & (ii < nx) & (jj >= 0) & (jj < ny)
        ii, jj, tt = ii[ok], jj[ok], tt[ok]
        px_x = ras.x0 + (ii + 0.5) * ras.px_m
        px_y = ras.y0 + (jj + 0.5) * ras.px_m
        near = (px_x - np.repeat(x, len(di))[ok]) ** 2 + (px_y - np.repeat(y, len(di))[ok]) ** 2 <= r * r
        ii, jj, tt = ii[near], jj[near], tt[near]
        ok = slice(None)
        np.minimum.at(first, (jj[ok], ii[ok]), tt[ok])
    total = float(ras.weight.sum()) or 1.0
    times = np.linspace(t0, t_end, n_points)
    frac = np.array([float(ras.weight[first <= tk].sum()) / total for tk in times])
    return times, frac
