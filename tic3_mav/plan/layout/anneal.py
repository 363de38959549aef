"""The layout stage's search: simulated annealing over the fleet's guide routes, scored incrementally on a
pixel raster of Ω (:class:`AnnealingState`), seeded and sized by an iteration count (never by the clock).

Frame: local metres (x east, y north).
"""

from __future__ import annotations

import contextlib
import itertools
import math
import random
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import LineString, Polygon
from shapely.geometry.base import BaseGeometry
from shapely.ops import unary_union

from tic3_mav.plan.layout import kernel
from tic3_mav.plan.raster import PixelRaster, pixel_raster
from tic3_mav.plan.safety import no_fly_margin_m, separation_margin_m
from tic3_mav.problem import Problem, Vehicle

XY = tuple[float, float]

#: a raster pixel counts as seen when its centre is this many pixels inside a footprint: 0 is the unbiased
#: pixel-centre estimate, but the annealing then places lanes where slivers between them fall between pixel
#: centres (the exact coverage sees the slivers); 0.5 (before 2026-12-16) made lanes overlap more than needed.
#: Single annealing runs (73,000 proposals, paper scenario, exact coverage, mean of seeds 3-6): 0.5 with
#: temp_start 2e-3 86.7 %, 0.25 with 5e-4 88.2 %, 0 with 5e-4 88.1 %
INSET_PX = 0.25

#: the fresh runs' starting temperature (x the raster's total weight; 2e-3 before 2026-12-16). The whole
#: pipeline at work 10 with INSET_PX 0.25 (exact %): 5e-4 / 1e-3 / 2e-3 -> paper 89.2 / 89.5 / 88.1,
#: bench_bay 65.8 / 66.3 / 69.4, bench_one_altitude 67.8 / 68.5 / 68.3, 16 vehicles 88.6 / 87.9 / -
#: (before: 88.4, 66.5, 68.5, 87.5); one seed each, so differences of 1-3 points elsewhere than on the paper
#: scenario are within the run-to-run spread
TEMP_START = 1e-3

#: the share of proposals that reverse a run of a guide's waypoints (2-opt: the route visits the same ground in
#: the other order, only the two legs at the ends of the run change), taken from the single-waypoint moves;
#: runs of 2-8 waypoints. 24,000 proposals from the lawnmower start + one reheat, mean raster score over
#: seeds (2026-12-25): paper 87.31 -> 87.56 % (18 seeds), bench_one_altitude 66.19 -> 67.44 % (8),
#: bench_bay 64.31 -> 64.26 % (18: within the seed spread). Off by default (0): with it, the closed-loop re-plan
#: of tests/test_fly_replan (mini scenario, work 2) gave a layout whose mission, flown by the mock autopilot,
#: entered the no-fly zone by 10 m (the plan itself kept every constraint): the flown track's margin near sharp
#: turns needs fixing before this move can be the default
P_REVERSE = 0.0
MAX_REVERSE_RUN = 8


@dataclass(frozen=True)
class GuideRoutes:
    """Per vehicle, the guide polyline (local metres) from entry to exit, and the raster score of the fleet."""

    points_m: dict[str, tuple[XY, ...]]
    raster_coverage: float
    iterations: int

    def interior(self, name: str) -> tuple[XY, ...]:
        """The free waypoints of vehicle ``name`` (the polyline without its entry and exit)."""
        return self.points_m[name][1:-1]


def separation_times(vehicles: Sequence[Vehicle], has_partner: Sequence[bool], need_m: float
                     ) -> tuple[NDArray[np.float64], float]:
    """The common sample times of the same-altitude separation model and their spacing: every
    ``need_m / 2v`` of the fastest vehicle with a partner (at most 6,000), from the first entry to the last
    exit *of the vehicles with a partner* (every other vehicle's time is irrelevant; before 2026-12-25 the
    span was the whole fleet's: the paper scenario's USV, exiting at 26,700 s, made 63 % of the samples
    fall after both UAVs had reached their exits, where nothing a move does changes the distance)."""
    sv = [v for v, h in zip(vehicles, has_partner, strict=True) if h]
    t0 = min(v.entry.t_s for v in sv)
    t1 = max(v.exit.t_s for v in sv)
    dt = min(need_m / (2.0 * v.speed_m_s) for v in sv)
    n = int(min(6000, max(2, math.ceil((t1 - t0) / dt) + 1)))
    return np.linspace(t0, t1, n), (t1 - t0) / max(1, n - 1)


def _budget_m(v: Vehicle, reserve: float) -> float:
    return v.speed_m_s * (v.exit.t_s - v.entry.t_s) * (1.0 - reserve)


class AnnealingState:
    """Incremental state of the annealing: per-vehicle segment counts and the fleet's pixel counts."""

    def __init__(self, problem: Problem, ras: PixelRaster, forbidden: dict[str, BaseGeometry], reserve: float,
                 vehicles: Sequence[Vehicle], inset_px: float | None = None) -> None:
        self.problem = problem
        self.inset_px = INSET_PX if inset_px is None else inset_px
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
        self.sep_t, self.sep_dt = separation_times(vs, [bool(p) for p in self.partners], self.need_m)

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
        # a pixel counts when its centre is INSET_PX pixels inside the footprint (docs of INSET_PX)
        r = self.vehicles[k].footprint_radius_m - self.inset_px * self.ras.px_m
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


def forbidden_zones(problem: Problem) -> dict[str, BaseGeometry]:

    out: dict[str, BaseGeometry] = {}
    outside: BaseGeometry = problem.outside_area() if problem.planner.safety.keep_inside_area else Polygon()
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
        if problem.planner.safety.keep_inside_area:
            parts.append(outside.buffer(v.turn_radius_m))
        f = unary_union(parts) if parts else Polygon()
        shapely.prepare(f)
        out[v.name] = f
    return out


#: the fleet size the schedule's temperature and step sizes (TEMP_START, sigma_start) were chosen for
SCHEDULE_VEHICLES = 4


def _schedule_scale(n_vehicles: int) -> tuple[float, float]:
    """Factors on the schedule's temperature (× the raster's weight) and step sizes (× the area's span) for a
    fleet of more than SCHEDULE_VEHICLES: a move changes one vehicle's swath, so what it can win or lose is
    about a vehicle's share of Ω, not Ω. The temperature scales with SCHEDULE_VEHICLES / n, the step sizes
    with its square root (16 copies of the paper's fleet side by side annealed 4x hotter than the paper's
    four, with moves twice as long for the same vehicles); fleets of four or fewer are unchanged."""
    share = min(1.0, SCHEDULE_VEHICLES / max(1, n_vehicles))
    return share, math.sqrt(share)


def _initial(problem: Problem, v: Vehicle, search: AnnealingState, k: int, *, lead_m: float) -> list[XY]:
    """Entry, a point ``lead_m`` ahead along the entry heading (leaving the entry as the vehicle must), exit."""
    e = (v.entry.x_m, v.entry.y_m)
    x = (v.exit.x_m, v.exit.y_m)
    ahead = (e[0] + lead_m * math.cos(v.entry.heading_rad), e[1] + lead_m * math.sin(v.entry.heading_rad))
    pts = [e, ahead, x]
    if search.length_m(k, pts) <= search.budget[k] and search.clear(k, e, ahead) and search.clear(k, ahead, x):
        return pts
    return [e, x]


def _optimise_compiled(problem: Problem, *, iterations: int, seed: int, covered: BaseGeometry | None,
                       init: Mapping[str, Sequence[XY]] | None, reserve: float, vehicles: Sequence[str] | None,
                       penalty_start: float, hard_share: float, pixels_per_radius: float, temp_start: float,
                       sigma_start: float, deadline: float | None, size_moves: bool, inset_px: float = INSET_PX,
                       fill_until: float | None = None) -> GuideRoutes:
    """:func:`optimise_layout` with the compiled loop (:mod:`.kernel`): the same moves, penalties, schedule and
    raster score (a pixel counts when its centre is ``inset_px`` pixels inside a footprint); numba's generator
    instead of Python's, so the runs differ from the reference loop's, not in kind. The clock (``deadline``)
    is looked at between chunks of :data:`~.kernel.CHUNK` proposals; with ``fill_until`` also the pace, to
    end the schedule there (:func:`optimise_layout`)."""
    planned = iterations
    ras = pixel_raster(problem, covered, pixels_per_radius=pixels_per_radius)
    vs = [problem.vehicle(n) for n in vehicles] if vehicles else list(problem.vehicles)
    nveh = len(vs)
    forbidden = forbidden_zones(problem)
    ref = AnnealingState(problem, ras, forbidden, reserve, vs)  # its length model and clearance for the start
    starts: list[list[XY]] = []
    for k, v in enumerate(vs):
        if init and v.name in init:
            starts.append([(v.entry.x_m, v.entry.y_m), *[(float(p[0]), float(p[1])) for p in init[v.name]],
                           (v.exit.x_m, v.exit.y_m)])
        else:
            starts.append(_initial(problem, v, ref, k, lead_m=2.0 * v.footprint_radius_m))
    cap = max(64, 2 * max(len(s) for s in starts) + 64)
    pts = np.zeros((nveh, cap, 2))
    n_pts = np.zeros(nveh, dtype=np.int64)
    ny, nx = ras.weight.shape
    cnt = np.zeros((nveh, ny, nx), dtype=np.int32)
    fleet = np.zeros((ny, nx), dtype=np.int32)
    scratch = np.zeros((ny, nx), dtype=np.int32)
    weight = np.ascontiguousarray(ras.weight, dtype=float)
    radius = np.array([v.footprint_radius_m - inset_px * ras.px_m for v in vs])
    score = np.zeros(1)
    # the first use in this process compiles (or loads from numba's cache) every kernel: one process at a time
    lock = contextlib.ExitStack()
    lock.enter_context(kernel.compile_lock(not kernel.anneal_chunk.signatures))
    for k in range(nveh):
        p = np.asarray(starts[k], dtype=float)
        score[0] += kernel.set_route(k, pts, n_pts, p, len(p), cnt, fleet, weight, radius, ras.x0, ras.y0,
                                     ras.px_m, scratch)
    rho = np.array([v.turn_radius_m for v in vs])
    heading0 = np.array([v.entry.heading_rad for v in vs])
    speed = np.array([v.speed_m_s for v in vs])
    t_entry = np.array([v.entry.t_s for v in vs])
    budget = np.array(ref.budget)
    legs = np.zeros(cap)
    leg_len = np.zeros((nveh, cap))
    lengths = np.array([kernel.leg_lengths(pts[k], int(n_pts[k]), heading0[k], rho[k], leg_len[k])
                        for k in range(nveh)])
    edge_list = [kernel.edges_of(forbidden[v.name]) for v in vs]
    me = max(1, max(len(e) for e in edge_list))
    edges = np.zeros((nveh, me, 4))
    n_edges = np.zeros(nveh, dtype=np.int64)
    for k, e in enumerate(edge_list):
        edges[k, : len(e)] = e
        n_edges[k] = len(e)
    # same-altitude separation model (as layout._Search._separation_model)
    partners = np.array([[int(j != k and math.isclose(o.altitude_m, v.altitude_m, abs_tol=1e-6))
                          for j, o in enumerate(vs)] for k, v in enumerate(vs)], dtype=np.int64).reshape(nveh, nveh)
    has_partner = np.asarray(partners.any(axis=1), dtype=bool)
    need, sep_dt = 0.0, 1.0
    sep_t = np.zeros(2)
    if has_partner.any():
        need = problem.d_safe_m + separation_margin_m(problem) + 2.0 * max(
            v.speed_m_s for k, v in enumerate(vs) if has_partner[k])
        sep_t, sep_dt = separation_times(vs, [bool(h) for h in has_partner], need)
    pos_x = np.zeros((nveh, sep_t.size))
    pos_y = np.zeros((nveh, sep_t.size))
    viol = np.zeros((nveh, nveh))
    for k in range(nveh):
        if has_partner[k]:
            kernel.leg_lengths(pts[k], int(n_pts[k]), heading0[k], rho[k], legs)
            kernel.guide_positions(pts[k], int(n_pts[k]), legs, t_entry[k], speed[k], sep_t, pos_x[k], pos_y[k])
    # per pair, the running sum of the violation over the sample times (a move changes a route from one of
    # its waypoints on: only the samples after it are summed again)
    sep_cum = np.zeros((nveh, nveh, sep_t.size + 1) if has_partner.any() else (nveh, nveh, 1))
    for k in range(nveh):
        if has_partner[k]:
            kernel.separation_cumulative(k, 0, partners, pos_x, pos_y, need, sep_dt, sep_cum)
    viol[:, :] = sep_cum[:, :, -1] if has_partner.any() else 0.0
    minx, miny, maxx, maxy = problem.area.bounds
    span = max(maxx - minx, maxy - miny)
    bounds = np.array([minx, miny, maxx, maxy, span])
    total = float(ras.weight.sum())
    t_share, s_share = _schedule_scale(len(vs))
    t_hi, t_lo = temp_start * total * t_share, 2e-6 * total * t_share
    sig_hi, sig_lo = sigma_start * span * s_share, 0.5 * min(v.footprint_radius_m for v in vs)
    r_ref = max(v.footprint_radius_m for v in vs)
    sig_scale = np.array([math.sqrt(v.footprint_radius_m / r_ref) if size_moves else 1.0 for v in vs])
    capw = np.array([2 * v.footprint_radius_m * b for v, b in zip(vs, budget, strict=True)])
    pick_cum = np.cumsum(capw / capw.sum())
    pick_cum[-1] = 1.0
    rate = np.array([2.0 * v.footprint_radius_m for v in vs])
    sep_rate = np.array([2.0 * v.footprint_radius_m * v.speed_m_s / max(need, 1.0) for v in vs])
    n_hard = int(hard_share * iterations)
    fits = bool(np.all(lengths <= budget)) and not viol.any()
    best = np.array([score[0] if fits else -math.inf])
    best_pts = pts.copy()
    best_n = n_pts.copy()
    try:  # no proposals: only builds the compiled loop for these argument types (inside the lock)
        kernel.anneal_chunk(int(seed), True, 0, 0, iterations, pts, n_pts, lengths, leg_len, budget, rate, radius, rho,
                            heading0, t_entry, speed, sig_scale, pick_cum, edges, n_edges, partners, has_partner,
                            sep_t, float(sep_dt), float(need), sep_rate, pos_x, pos_y, viol, sep_cum, cnt, fleet,
                            weight, ras.x0, ras.y0, ras.px_m, bounds, t_hi, t_lo, sig_hi, sig_lo, penalty_start, n_hard,
                            score, best, best_pts, best_n, scratch, P_REVERSE, MAX_REVERSE_RUN)
    finally:
        lock.close()
    done = iterations
    it = 0
    t_loop = time.time()
    while it < iterations:
        now = time.time()
        if deadline is not None and now > deadline:
            done = it
            break
        if fill_until is not None and it > 0 and now > t_loop:
            # a time budget: the schedule is stretched or shrunk to end at fill_until at the pace measured so far
            # (a loaded machine still cools every run down instead of stopping it at a high temperature)
            pace = it / (now - t_loop)
            iterations = max(it + kernel.CHUNK, int(it + pace * max(0.0, fill_until - now)))
            iterations = min(iterations, FILL_MAX_FACTOR * planned)
            n_hard = int(hard_share * iterations)
            done = iterations
        it1 = min(iterations, it + kernel.CHUNK)
        kernel.anneal_chunk(int(seed), it == 0, it, it1, iterations, pts, n_pts, lengths, leg_len, budget, rate,
                     radius, rho, heading0, t_entry, speed, sig_scale, pick_cum, edges, n_edges, partners, has_partner,
                     sep_t,
                     float(sep_dt), float(need), sep_rate, pos_x, pos_y, viol, sep_cum, cnt, fleet, weight, ras.x0,
                     ras.y0, ras.px_m, bounds, t_hi, t_lo, sig_hi, sig_lo, penalty_start, n_hard, score, best, best_pts,
                     best_n, scratch, P_REVERSE, MAX_REVERSE_RUN)
        it = it1
    if best[0] > score[0] + 1e-6:  # annealing wandered off: the best layout it saw
        for k in range(nveh):
            score[0] += kernel.set_route(k, pts, n_pts, best_pts[k, : best_n[k]].copy(), int(best_n[k]), cnt,
                                         fleet, weight, radius, ras.x0, ras.y0, ras.px_m, scratch)
            lengths[k] = kernel.leg_lengths(pts[k], int(n_pts[k]), heading0[k], rho[k], legs)
    for k in range(nveh):  # still too long (rare): drop waypoints from the end until it fits
        while lengths[k] > budget[k] and n_pts[k] > 2:
            n = int(n_pts[k])
            p = np.concatenate([pts[k, : n - 2], pts[k, n - 1: n]])
            score[0] += kernel.set_route(k, pts, n_pts, p, n - 1, cnt, fleet, weight, radius, ras.x0, ras.y0, ras.px_m,
                                  scratch)
            lengths[k] = kernel.leg_lengths(pts[k], int(n_pts[k]), heading0[k], rho[k], legs)
    routes = {v.name: tuple((float(x), float(y)) for x, y in pts[k, : n_pts[k]]) for k, v in enumerate(vs)}
    return GuideRoutes(routes, float(score[0]) / max(total, 1.0), done)




#: a run filling a time budget (``fill_until``) makes at most this many times its planned proposals
FILL_MAX_FACTOR = 4

#: the annealing loop optimise_layout runs by default: "compiled" (:mod:`.kernel`) or "reference" (Python)
ENGINE = "compiled"


def optimise_layout(problem: Problem, *, iterations: int, seed: int = 0, covered: BaseGeometry | None = None,
                    init: Mapping[str, Sequence[XY]] | None = None, reserve: float = 0.005,
                    vehicles: Sequence[str] | None = None, penalty_start: float = 0.3,
                    hard_share: float = 0.15, pixels_per_radius: float = 5.0,
                    temp_start: float = TEMP_START, sigma_start: float = 0.15,
                    deadline: float | None = None, size_moves: bool = True, engine: str | None = None,
                    inset_px: float = INSET_PX, fill_until: float | None = None) -> GuideRoutes:
    """Guide routes for the fleet by simulated annealing (``iterations`` proposals; deterministic per seed).

    ``engine``: "compiled" (default, :data:`ENGINE`: the loop in :mod:`.kernel`) or "reference" (the loop
    below, in Python; the same algorithm, a different random stream). With a finite ``deadline`` (a time
    budget) and the compiled loop not built yet (the first run after installing) the reference loop runs.

    ``init`` gives starting interior waypoints per vehicle (default: straight to the exit); ``reserve`` is the
    fraction of each vehicle's travel v·T kept back for what the polyline does not model (Dubins turns longer
    than the model's, the timed final approach). ``deadline`` (time.time()) is a safety cut for a machine much
    slower than the cost model: the annealing then stops early and ``GuideRoutes.iterations`` says where.
    ``inset_px``: a raster pixel counts as seen when its centre is this many pixels inside a footprint
    (:data:`INSET_PX`). ``fill_until`` (time.time(), time budgets only; the compiled loop): the run's length
    follows the clock instead of ``iterations``: between chunks the schedule is re-sized to end there at the
    pace measured so far (at most :data:`FILL_MAX_FACTOR` x ``iterations``), so a run on a loaded machine
    still completes its cooling and a run on a fast one uses its time; not deterministic, like every time
    budget (work budgets never pass it).
    """
    eng = engine or ENGINE
    if eng == "compiled" and engine is None and deadline is not None and math.isfinite(deadline) and not kernel.ready():
        eng = "reference"  # a time budget cannot wait for the one-off compilation (work budgets can)
    if eng == "compiled":
        return _optimise_compiled(problem, iterations=iterations, seed=seed, covered=covered, init=init,
                                  reserve=reserve, vehicles=vehicles, penalty_start=penalty_start,
                                  hard_share=hard_share, pixels_per_radius=pixels_per_radius, temp_start=temp_start,
                                  sigma_start=sigma_start, deadline=deadline, size_moves=size_moves,
                                  inset_px=inset_px, fill_until=fill_until)
    rng = random.Random(seed)
    ras = pixel_raster(problem, covered, pixels_per_radius=pixels_per_radius)
    vs = [problem.vehicle(n) for n in vehicles] if vehicles else list(problem.vehicles)
    search = AnnealingState(problem, ras, forbidden_zones(problem), reserve, vs, inset_px)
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
    t_share, s_share = _schedule_scale(len(vs))
    t_hi, t_lo = temp_start * total * t_share, 2e-6 * total * t_share
    sig_hi, sig_lo = sigma_start * span * s_share, 0.5 * min(v.footprint_radius_m for v in vs)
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
