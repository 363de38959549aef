"""Independent evaluation of trajectories: exact coverage (shapely) and the hard-constraint checks.

Works on paths alone (any sequence of :class:`~tic3_mav.trajectory.Trajectory`: planned, waypoint
paths or flown tracks); it never reads a planner's cell bookkeeping, so it can catch planner mistakes.
Frame: local metres; times in seconds from mission start.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import LineString, Point
from shapely.geometry.base import BaseGeometry
from shapely.ops import unary_union

from tic3_mav.problem import Problem
from tic3_mav.trajectory import Trajectory

#: Segments per quarter circle when buffering paths by footprint disks: the polygon approximation
#: under-estimates a disk's area by < 0.05 % at 32.
BUFFER_QUAD_SEGS = 32
#: Points per piece when buffering a path (pieces share their end points, so the union is exact).
SWATH_CHUNK = 64


@dataclass(frozen=True)
class Check:
    """One hard-constraint check: ``ok`` with the worst margin found (positive = satisfied), and details."""

    name: str
    ok: bool
    margin: float
    unit: str
    detail: str = ""

    def line(self) -> str:
        mark = "ok  " if self.ok else "FAIL"
        return f"{mark} {self.name:<22} margin {format_margin(self.margin, self.unit)}  {self.detail}".rstrip()


def format_margin(margin: float, unit: str) -> str:
    """A check margin for people: '∞', no '-0.00', thousands separators, the unit."""
    if not math.isfinite(margin):
        return "∞" if margin > 0 else "-∞"
    text = f"{margin:,.2f}"
    if text.lstrip("-") == "0.00":
        text = "0.00"
    return f"{text} {unit}"


@dataclass(frozen=True)
class Evaluation:
    """Exact coverage of Ω by the fleet's footprints along the paths, and every constraint check."""

    coverage_fraction: float
    covered_area_m2: float
    area_m2: float
    per_vehicle_fraction: dict[str, float]
    checks: tuple[Check, ...]
    min_separation_m: float | None = None
    no_fly_intrusion_m: float = 0.0
    extra: dict[str, float] = field(default_factory=dict)

    @property
    def all_ok(self) -> bool:
        return all(c.ok for c in self.checks)

    def check(self, name: str) -> Check:
        for c in self.checks:
            if c.name == name:
                return c
        raise KeyError(name)


def swath(trajectory: Trajectory, radius_m: float) -> BaseGeometry:
    """The ground seen by a disk footprint of ``radius_m`` swept along the trajectory (local metres)."""
    xy = trajectory.xy
    keep = np.concatenate([[True], np.any(np.abs(np.diff(xy, axis=0)) > 1e-9, axis=1)])
    xy = xy[keep]
    if len(xy) < 2:
        return Point(xy[0]).buffer(radius_m, quad_segs=BUFFER_QUAD_SEGS)
    if len(xy) <= SWATH_CHUNK:
        return LineString(xy).buffer(radius_m, quad_segs=BUFFER_QUAD_SEGS)
    # Buffering a long self-overlapping line (loiter circles, lanes crossing) in one piece is very slow in
    # GEOS (tens of seconds); the union of buffered overlapping chunks is the same set, in milliseconds.
    step = SWATH_CHUNK - 1
    chunks = [LineString(xy[i:i + SWATH_CHUNK]) for i in range(0, len(xy) - 1, step)]
    return unary_union(shapely.buffer(chunks, radius_m, quad_segs=BUFFER_QUAD_SEGS))


def covered_geometry(problem: Problem, trajectories: Sequence[Trajectory], *, until_t_s: float | None = None,
                     already_covered: BaseGeometry | None = None) -> BaseGeometry:
    """The part of Ω seen by the fleet along the given trajectories (optionally only up to ``until_t_s``)."""
    parts = []
    for tr in trajectories:
        part = tr if until_t_s is None else tr.until(until_t_s)
        if until_t_s is not None and until_t_s < tr.start_t_s:
            continue
        parts.append(swath(part, problem.vehicle(tr.vehicle).footprint_radius_m))
    if already_covered is not None:
        parts.append(already_covered)
    if not parts:
        return shapely.Polygon()
    return unary_union(parts).intersection(problem.area)


def coverage_fraction(problem: Problem, trajectories: Sequence[Trajectory], **kw: object) -> float:
    """Fraction of Ω's area seen, exactly (up to the buffer's polygonisation), from the paths."""
    return float(covered_geometry(problem, trajectories, **kw).area) / problem.area_m2  # type: ignore[arg-type]


def coverage_timeline(problem: Problem, trajectories: Sequence[Trajectory], *, n_points: int = 40
                      ) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Exact fleet coverage fraction at ``n_points`` times from mission start to the last trajectory end.

    Returns (t_s, fleet_fraction, per-vehicle fraction) arrays. Each vehicle's swath is built in time
    slices and accumulated, so the cost is about one buffer per slice.
    """
    t_end = max(tr.end_t_s for tr in trajectories)
    t0 = min(tr.start_t_s for tr in trajectories)
    times = np.linspace(t0, t_end, n_points)
    fleet = np.zeros(n_points)
    per = {tr.vehicle: np.zeros(n_points) for tr in trajectories}
    acc_fleet: BaseGeometry = shapely.Polygon()
    acc = {tr.vehicle: shapely.Polygon() for tr in trajectories}
    prev_t = t0
    for k, t in enumerate(times):
        pieces = []
        for tr in trajectories:
            r = problem.vehicle(tr.vehicle).footprint_radius_m
            sl = _slice(tr, prev_t, t)
            if sl is None:
                continue
            sw = swath(sl, r).intersection(problem.area)
            acc[tr.vehicle] = acc[tr.vehicle].union(sw)
            pieces.append(sw)
        if pieces:
            acc_fleet = unary_union([acc_fleet, *pieces])
        fleet[k] = acc_fleet.area / problem.area_m2
        for name in per:
            per[name][k] = acc[name].area / problem.area_m2
        prev_t = t
    return times, fleet, per


def _slice(tr: Trajectory, t0: float, t1: float) -> Trajectory | None:
    """The part of ``tr`` between t0 and t1 (positions interpolated at the cut), or None when disjoint."""
    t0, t1 = max(t0, tr.start_t_s), min(t1, tr.end_t_s)
    if t1 < t0:
        return None
    if t1 - t0 < 1e-9:
        t1 = t0 + 1e-9
    inner = (tr.t_s > t0) & (tr.t_s < t1)
    ts = np.concatenate([[t0], tr.t_s[inner], [t1]])
    x, y = tr.position_at(ts)
    zero = np.zeros_like(ts)
    return Trajectory(tr.vehicle, ts, x, y, zero, zero)


def min_separation(problem: Problem, trajectories: Sequence[Trajectory], *, dt_s: float = 1.0
                   ) -> tuple[float | None, str]:
    """Smallest distance between any two same-altitude vehicles at common times (sampled every ``dt_s``).

    Returns (distance_m or None when no pair shares an altitude or a time window, the pair and time).
    """
    best: float | None = None
    where = ""
    by_name = {tr.vehicle: tr for tr in trajectories}
    for a, b in itertools.combinations(by_name, 2):
        va, vb = problem.vehicle(a), problem.vehicle(b)
        if not math.isclose(va.altitude_m, vb.altitude_m, abs_tol=1e-6):
            continue
        ta, tb = by_name[a], by_name[b]
        lo, hi = max(ta.start_t_s, tb.start_t_s), min(ta.end_t_s, tb.end_t_s)
        if hi < lo:
            continue
        ts = np.arange(lo, hi + dt_s * 0.5, dt_s)
        xa, ya = ta.position_at(ts)
        xb, yb = tb.position_at(ts)
        d = np.hypot(xa - xb, ya - yb)
        k = int(np.argmin(d))
        if best is None or d[k] < best:
            best = float(d[k])
            where = f"{a}/{b} at t = {ts[k]:.0f} s"
    return best, where


def no_fly_intrusion_m(problem: Problem, trajectory: Trajectory) -> float:
    """Length (m) of the trajectory's polyline inside any no-fly zone's interior (0 when it stays out)."""
    if not problem.no_fly:
        return 0.0
    line = trajectory.line()
    total = 0.0
    for z in problem.no_fly:
        inter = line.intersection(z.polygon)
        # Touching a boundary is allowed: only a positive length inside counts.
        total += float(inter.length)
    return total


#: the last evaluation handed over by :func:`remember` (problem, trajectories, result): the same objects
#: evaluated again with the default options get it back instead of a second identical computation
_REMEMBERED: list[tuple[Problem, tuple[Trajectory, ...], Evaluation]] = []


def remember(problem: Problem, trajectories: Sequence[Trajectory], evaluation: Evaluation) -> None:
    """Keep ``evaluation`` (computed by :func:`evaluate` with its default options, here or in a worker process
    on a copy of ``problem``) for these very objects: the planner measured its winning plan already, and the
    caller's ``evaluate`` of the same plan returns it (``tic3 plan`` evaluated the plan twice)."""
    _REMEMBERED[:] = [(problem, tuple(trajectories), evaluation)]


def _remembered(problem: Problem, trajectories: Sequence[Trajectory]) -> Evaluation | None:
    if not _REMEMBERED:
        return None
    p, trs, ev = _REMEMBERED[0]
    if p is problem and len(trs) == len(trajectories) and all(a is b for a, b in zip(trs, trajectories, strict=True)):
        return ev
    return None


def evaluate(problem: Problem, trajectories: Sequence[Trajectory], *, separation_dt_s: float = 1.0,
             check_curvature: bool = True, check_entry: bool = True) -> Evaluation:
    """Exact coverage and every hard-constraint check for the given paths.

    Checks: ``no_fly`` (no length inside a no-fly interior), ``separation`` (same-altitude pairs ≥ d_safe,
    sampled every ``separation_dt_s``), ``curvature`` (|κ| ≤ 1/ρ, from the trajectory's curvature and from
    its geometry), ``entry`` (the trajectory starts at the entry pose), ``exit`` (ends within α_d and
    α_t of the exit), and ``inside_area`` when the planner settings ask for ``keep_inside_area``.
    The same problem and trajectory objects given to :func:`remember` get the remembered result (default
    options only).
    """
    if separation_dt_s == 1.0 and check_curvature and check_entry:
        known = _remembered(problem, trajectories)
        if known is not None:
            return known
    covered = covered_geometry(problem, trajectories)
    per = {tr.vehicle: float(swath(tr, problem.vehicle(tr.vehicle).footprint_radius_m)
                            .intersection(problem.area).area) / problem.area_m2 for tr in trajectories}
    checks: list[Check] = []

    intr = {tr.vehicle: no_fly_intrusion_m(problem, tr) for tr in trajectories}
    worst = max(intr.values(), default=0.0)
    bad = [f"{k} {v:.1f} m" for k, v in intr.items() if v > 1e-6]
    clearance = min((_clearance(problem, tr) for tr in trajectories), default=math.inf)
    checks.append(Check("no_fly", not bad, -worst if bad else clearance, "m",
                        ("inside: " + ", ".join(bad)) if bad else "min clearance to a no-fly zone"))

    sep, where = min_separation(problem, trajectories, dt_s=separation_dt_s)
    if sep is None:
        checks.append(Check("separation", True, math.inf, "m", "no two vehicles share an altitude"))
    else:
        checks.append(Check("separation", sep >= problem.d_safe_m - 1e-6, sep - problem.d_safe_m, "m",
                            f"min {sep:,.0f} m vs d_safe {problem.d_safe_m:,.0f} m ({where})"))

    if check_curvature:
        worst_ratio, who = 0.0, ""
        for tr in trajectories:
            v = problem.vehicle(tr.vehicle)
            ratio = max(float(np.max(np.abs(tr.curvature_1_m))), _geometric_curvature(tr)) * v.turn_radius_m
            if ratio > worst_ratio:
                worst_ratio, who = ratio, tr.vehicle
        checks.append(Check("curvature", worst_ratio <= 1.0 + 1e-3, 1.0 - worst_ratio, "of 1/ρ",
                            f"max |κ|·ρ = {worst_ratio:.4f} ({who})"))

    if check_entry:
        worst_d, worst_h, who = 0.0, 0.0, ""
        for tr in trajectories:
            e = problem.vehicle(tr.vehicle).entry
            d = math.hypot(tr.x_m[0] - e.x_m, tr.y_m[0] - e.y_m)
            h = abs(math.remainder(float(tr.heading_rad[0]) - e.heading_rad, 2 * math.pi))
            dt = abs(tr.start_t_s - e.t_s)
            if d + dt + h > worst_d + worst_h:
                worst_d, worst_h, who = d + dt, h, tr.vehicle
        detail = (f"every trajectory starts at its entry pose (within {max(worst_d, 1e-9):.1g} m)"
                  if not who else f"worst start offset {worst_d:.3g} m / {math.degrees(worst_h):.3g}° ({who})")
        checks.append(Check("entry", worst_d <= 1e-3 and worst_h <= 1e-6, -worst_d, "m", detail))

    exit_errs = []
    ok = True
    margin = math.inf
    for tr in trajectories:
        x = problem.vehicle(tr.vehicle).exit
        d = math.hypot(tr.x_m[-1] - x.x_m, tr.y_m[-1] - x.y_m)
        dt = tr.end_t_s - x.t_s
        this_ok = d <= x.distance_tolerance_m + 1e-6 and abs(dt) <= x.time_tolerance_s + 1e-6
        ok &= this_ok
        # Margin as the unused share of the tighter tolerance (1 = dead on, 0 = at a tolerance, < 0 outside).
        share_t = 1.0 - abs(dt) / x.time_tolerance_s if x.time_tolerance_s > 0 else (1.0 if abs(dt) < 1e-6 else -1.0)
        margin = min(margin, 1.0 - d / x.distance_tolerance_m, share_t)
        dt_text = "+0" if abs(dt) < 0.5 else f"{dt:+.0f}"
        exit_errs.append(f"{tr.vehicle} {d:,.0f} m / {dt_text} s")
    checks.append(Check("exit", ok, margin, "of α_d/α_t", "; ".join(exit_errs)))

    if problem.planner.safety.keep_inside_area:
        outside = {tr.vehicle: float(tr.line().difference(problem.area.buffer(1e-6)).length) for tr in trajectories}
        w = max(outside.values(), default=0.0)
        checks.append(Check("inside_area", w <= 1e-6, -w, "m",
                            ", ".join(f"{k} {v:.0f} m outside" for k, v in outside.items() if v > 1e-6)))

    return Evaluation(
        coverage_fraction=float(covered.area) / problem.area_m2,
        covered_area_m2=float(covered.area),
        area_m2=problem.area_m2,
        per_vehicle_fraction=per,
        checks=tuple(checks),
        min_separation_m=sep,
        no_fly_intrusion_m=worst,
    )


def _clearance(problem: Problem, tr: Trajectory) -> float:
    if not problem.no_fly:
        return math.inf
    return float(min(tr.line().distance(z.polygon) for z in problem.no_fly))


def _geometric_curvature(tr: Trajectory) -> float:
    """Largest curvature implied by the samples, 1/m: heading change over arc length, and the turn between
    consecutive chords over their mean length. Catches a trajectory whose curvature array lies about its shape."""
    dx, dy = np.diff(tr.x_m), np.diff(tr.y_m)
    ds = np.hypot(dx, dy)
    mask = ds > 1e-6
    if not np.any(mask):
        return 0.0
    dh = np.abs(np.diff(np.unwrap(tr.heading_rad)))
    # A chord of an arc with heading change dh has length 2·sin(dh/2)/κ: exact for circular arcs.
    from_heading = float(np.max(2.0 * np.sin(np.minimum(dh[mask], np.pi) / 2.0) / ds[mask]))
    px, py = tr.x_m[np.r_[True, mask]], tr.y_m[np.r_[True, mask]]
    if len(px) < 3:
        return from_heading
    # Menger curvature of consecutive sample triples: exact for points on a circle.
    ax, ay = px[1:-1] - px[:-2], py[1:-1] - py[:-2]
    bx, by = px[2:] - px[1:-1], py[2:] - py[1:-1]
    cross = np.abs(ax * by - ay * bx)
    denom = np.hypot(ax, ay) * np.hypot(bx, by) * np.hypot(px[2:] - px[:-2], py[2:] - py[:-2])
    ok = denom > 1e-12
    from_points = float(np.max(2.0 * cross[ok] / denom[ok])) if np.any(ok) else 0.0
    return max(from_heading, from_points)
