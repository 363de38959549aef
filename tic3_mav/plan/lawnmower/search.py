"""The lawnmower planner's entry (:func:`plan_lawnmower`): a seeded search over partitions (cut order and
orientation, lane direction, lane order, lane-end inset) scored on a raster, the best few measured exactly.
"""

from __future__ import annotations

import itertools
import math
import random
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from tic3_mav.errors import PlanningError
from tic3_mav.evaluate import evaluate
from tic3_mav.plan.lawnmower.lanes import Sweep
from tic3_mav.plan.lawnmower.partition import Cut, free_area, guillotine_regions, sweep_weights
from tic3_mav.plan.lawnmower.routes import (
    RouteContext,
    VehicleRoute,
    route_context,
    route_separation_m,
    route_trajectory,
    same_altitude_pairs,
    sweep_route,
)
from tic3_mav.plan.raster import CellRaster, cell_raster, cell_raster_coverage, cell_raster_timeline, route_cells
from tic3_mav.plan.termination import Budget
from tic3_mav.problem import Problem
from tic3_mav.trajectory import Plan, PlanDiagnostics, PlanStatus

METHOD = "lawnmower"


def _prefer_union(options: dict[str, list[tuple[float, VehicleRoute, Sweep, NDArray[np.bool_]]]],
                  ras: CellRaster, rounds: int = 2) -> None:
    """Reorder each vehicle's options (in place) so the first is the one adding most to the fleet's union.

    Coordinate ascent from every vehicle's own best: a sweep that mostly re-sees a neighbour's ground
    loses to one that sees new ground. On-time options always rank before late ones.
    """
    names = list(options)
    pick = {n: 0 for n in names}
    base = ras.seen0.ravel()
    for _ in range(rounds):
        changed = False
        for n in names:
            others = base.copy()
            for m in names:
                if m != n:
                    others |= options[m][pick[m]][3]
            gains = [float((o[3] & ~others).sum()) - (0.0 if o[1].on_time else 1e9) for o in options[n]]
            best = int(np.argmax(gains))
            if gains[best] > gains[pick[n]]:
                pick[n] = best
                changed = True
        if not changed:
            break
    for n in names:
        if pick[n]:
            opts = options[n]
            options[n] = [opts[pick[n]], *opts[:pick[n]], *opts[pick[n] + 1:]]


def _choose_separated(options: dict[str, list[tuple[float, VehicleRoute, Sweep, NDArray[np.bool_]]]],
                      problem: Problem, pairs: list[tuple[str, str]], need_m: float) -> dict[str, int] | None:
    """Each vehicle's best option such that every same-altitude pair stays ≥ ``need_m`` apart (d_safe + margin).

    Depth-first over the vehicles that share an altitude, options best first; None when no combination
    keeps them apart (within a bounded number of tries).
    """
    choice = {name: 0 for name in options}
    involved = sorted({n for p in pairs for n in p}, key=lambda n: [v.name for v in problem.vehicles].index(n))
    if not involved:
        return choice
    partners = {n: {b if a == n else a for a, b in pairs if n in (a, b)} for n in involved}
    need = need_m
    budget = [2000]
    sep_cache: dict[tuple[str, int, str, int], bool] = {}

    def ok(a: str, ia: int, b: str, ib: int) -> bool:
        key = (a, ia, b, ib) if a < b else (b, ib, a, ia)
        if key not in sep_cache:
            budget[0] -= 1
            sep_cache[key] = route_separation_m(options[a][ia][1], options[b][ib][1], problem) >= need
        return sep_cache[key]

    def rec(k: int) -> bool:
        if k == len(involved):
            return True
        n = involved[k]
        for i in range(len(options[n])):
            if budget[0] <= 0:
                return False
            if all(ok(n, i, m, choice[m]) for m in partners[n] if m in involved[:k]):
                choice[n] = i
                if rec(k + 1):
                    return True
        return False

    return choice if rec(0) else None


@dataclass(frozen=True)
class Partition:
    """One candidate split of Ω (the lawnmower's "layout" in its diagnostics): the order vehicles are cut in
    and the cuts."""

    order: tuple[str, ...]
    cuts: tuple[Cut, ...]
    weight_factors: tuple[float, ...] = ()


@dataclass
class _Candidate:
    score: float
    layout: Partition
    regions: dict[str, BaseGeometry]
    routes: dict[str, VehicleRoute]
    sweeps: dict[str, Sweep]


def _region_angles(region: BaseGeometry) -> list[float]:
    """Lane directions worth trying for a region: along its longest side, then across it."""
    if region.is_empty:
        return [0.0]
    rect = region.minimum_rotated_rectangle
    cs = np.asarray(rect.exterior.coords) if isinstance(rect, Polygon) else np.zeros((3, 2))
    e1, e2 = cs[1] - cs[0], cs[2] - cs[1]
    long_edge = e1 if np.hypot(*e1) >= np.hypot(*e2) else e2
    a = math.atan2(long_edge[1], long_edge[0]) % math.pi
    return [a, (a + math.pi / 2) % math.pi]


SOUTH_FIRST, WEST_FIRST = 0.0, 1.5 * math.pi


def _side_strip_layouts(problem: Problem) -> list[Partition]:
    """One vehicle takes a full-width strip along one side of Ω; the others share the rest in strips
    across it, in their natural order (e.g. a long-endurance plane sweeping the north edge)."""
    mid = {v.name: ((v.entry.x_m + v.exit.x_m) / 2, (v.entry.y_m + v.exit.y_m) / 2) for v in problem.vehicles}
    names = [v.name for v in problem.vehicles]
    n = len(names)
    if n < 3:
        return []
    out = []
    for name in names:
        others = [m for m in names if m != name]
        by_x = sorted(others, key=lambda m: mid[m][0])
        by_y = sorted(others, key=lambda m: mid[m][1])
        across_x = tuple(Cut(1, WEST_FIRST) for _ in range(n - 2))
        across_y = tuple(Cut(1, SOUTH_FIRST) for _ in range(n - 2))
        out.append(Partition((*by_x, name), (Cut(n - 1, SOUTH_FIRST), *across_x)))  # name along the north edge
        out.append(Partition((name, *by_x), (Cut(1, SOUTH_FIRST), *across_x)))  # south edge
        out.append(Partition((name, *by_y), (Cut(1, WEST_FIRST), *across_y)))  # west edge
        out.append(Partition((*by_y, name), (Cut(n - 1, WEST_FIRST), *across_y)))  # east edge
    return out


def _natural_orders(problem: Problem) -> list[tuple[tuple[str, ...], float]]:
    """Vehicle orders a user would pick: by the east (x) or north (y) position of the middle of each
    vehicle's entry and exit, for strips across that axis."""
    mid = {v.name: ((v.entry.x_m + v.exit.x_m) / 2, (v.entry.y_m + v.exit.y_m) / 2) for v in problem.vehicles}
    by_x = tuple(sorted(mid, key=lambda n: mid[n][0]))
    by_y = tuple(sorted(mid, key=lambda n: mid[n][1]))
    return [(by_x, WEST_FIRST), (by_y, SOUTH_FIRST)]


def _structured_layouts(problem: Problem, rng: random.Random, *, cap: int = 600) -> list[Partition]:
    """Strip splits and balanced two-level splits: the natural orders first, then (shuffled) every order
    for small fleets or ``cap`` random orders for large ones."""
    names = [v.name for v in problem.vehicles]
    n = len(names)
    first: list[Partition] = []
    for order, ang in _natural_orders(problem):
        first.append(Partition(order, tuple(Cut(1, ang) for _ in range(n - 1))))
        if n >= 3:
            k = n // 2
            first.append(Partition(order, (Cut(k, ang), *(Cut(max(1, m // 2), ang) for m in (k, n - k) if m > 1))))
    first += _side_strip_layouts(problem)
    if math.factorial(n) <= cap // 4:
        orders = [tuple(p) for p in itertools.permutations(names)]
    else:
        orders = []
        for _ in range(cap // 4):
            shuffled = names[:]
            rng.shuffle(shuffled)
            orders.append(tuple(shuffled))
    rest: list[Partition] = []
    for perm in orders:
        for ang in (math.pi / 2, 0.0):
            rest.append(Partition(perm, tuple(Cut(1, ang) for _ in range(n - 1))))
        if n >= 3:
            k = n // 2
            for a1, a2 in ((math.pi / 2, 0.0), (0.0, math.pi / 2)):
                rest.append(Partition(perm, (Cut(k, a1), *(Cut(max(1, m // 2), a2) for m in (k, n - k) if m > 1))))
    rng.shuffle(rest)
    return first + rest


def _random_layout(names: list[str], rng: random.Random) -> Partition:
    perm = names[:]
    rng.shuffle(perm)
    cuts = []
    for _ in range(len(names) - 1):
        cuts.append(Cut(rng.randint(1, max(1, len(names) - 1)),
                        rng.choice([0.0, math.pi / 2, math.pi, 1.5 * math.pi, rng.uniform(0, 2 * math.pi)])))
    factors = tuple(rng.uniform(0.75, 1.3) for _ in names)
    return Partition(tuple(perm), tuple(cuts), factors)


def _mutate(layout: Partition, names: list[str], rng: random.Random) -> Partition:
    """A neighbour of ``layout``: region sizes rescaled, a cut turned or moved, or two vehicles swapped."""
    order = list(layout.order)
    cuts = list(layout.cuts) or [Cut(1, 0.0) for _ in range(len(names) - 1)]
    factors = list(layout.weight_factors) or [1.0] * len(order)
    move = rng.random()
    if move < 0.5 or len(order) < 2:
        i = rng.randrange(len(factors))
        factors[i] = min(2.0, max(0.5, factors[i] * math.exp(rng.gauss(0.0, 0.12))))
    elif move < 0.7 and cuts:
        i = rng.randrange(len(cuts))
        ang = (cuts[i].angle_rad + rng.gauss(0.0, 0.15) if rng.random() < 0.6 else
               rng.choice([0.0, math.pi / 2, math.pi, 1.5 * math.pi]))
        cuts[i] = Cut(cuts[i].k, ang % (2 * math.pi))
    elif move < 0.85 and cuts:
        i = rng.randrange(len(cuts))
        cuts[i] = Cut(rng.randint(1, max(1, len(names) - 1)), cuts[i].angle_rad)
    else:
        i, j = rng.sample(range(len(order)), 2)
        order[i], order[j] = order[j], order[i]
        factors[i], factors[j] = factors[j], factors[i]
    return Partition(tuple(order), tuple(cuts), tuple(factors))


def _sweeps_for(region: BaseGeometry, rng: random.Random | None) -> list[Sweep]:
    angles = _region_angles(region)
    insets = (0.35,) if rng is None else (rng.choice([0.0, 0.2, 0.35, 0.5]),)
    return [Sweep(a, rev, flip, ins) for a in angles for rev in (False, True) for flip in (False, True)
            for ins in insets]


def _evaluate_layout(layout: Partition, free: BaseGeometry, weights: dict[str, float], ctx: RouteContext,
                     ras: CellRaster, rng: random.Random | None, pairs: list[tuple[str, str]],
                     deadline: float = math.inf
                     ) -> _Candidate | None:
    problem = ctx.problem
    w = dict(weights)
    for name, f in zip(layout.order, layout.weight_factors, strict=False):
        w[name] = weights[name] * f
    regions = guillotine_regions(free, layout.order, w, layout.cuts)
    options: dict[str, list[tuple[float, VehicleRoute, Sweep, NDArray[np.bool_]]]] = {}
    for v in problem.vehicles:
        opts = []
        for sw in _sweeps_for(regions[v.name], rng):
            if time.perf_counter() > deadline:
                return None
            for where in ("exit", "sweep_end"):
                vr = sweep_route(v, regions[v.name], sw, ctx, loiter_at=where)
                if vr is None:
                    continue
                cells = route_cells(vr.route, v, ras)
                own = float(cells.sum()) - (0.0 if vr.on_time else 1e9)
                opts.append((own, vr, sw, cells))
                if vr.loiter_s <= 0 and vr.on_time:
                    break  # no loiter needed: the other variant is the same route
        if not opts:
            return None
        opts.sort(key=lambda o: -o[0])
        options[v.name] = opts
    _prefer_union(options, ras)
    choice = _choose_separated(options, problem, pairs, ctx.separation_m)
    if choice is None:
        return None
    routes = {n: options[n][choice[n]][1] for n in options}
    sweeps = {n: options[n][choice[n]][2] for n in options}
    score = cell_raster_coverage([options[n][choice[n]][3] for n in options], ras)
    if not all(r.on_time for r in routes.values()):
        score -= 1.0
    return _Candidate(score, layout, regions, routes, sweeps)


def _search(problem: Problem, *, covered: BaseGeometry | None, time_limit_s: float, seed: int,
            max_layouts: int | None, keep: int = 3) -> tuple[list[_Candidate], dict[str, Any]]:
    t0 = time.perf_counter()
    ctx = route_context(problem)
    ras = cell_raster(problem, covered)
    free = free_area(problem, covered)
    weights = sweep_weights(problem)
    names = [v.name for v in problem.vehicles]
    pairs = same_altitude_pairs(problem)
    rng = random.Random(seed)
    structured = _structured_layouts(problem, rng)
    best: list[_Candidate] = []
    tried = 0
    seen_layouts: set[Partition] = set()
    stopped_by = "layouts"
    while True:
        if max_layouts is not None and tried >= max_layouts:
            break
        if tried > 0 and time.perf_counter() - t0 > time_limit_s:
            stopped_by = "time"
            break
        if tried < len(structured):
            layout, sweep_rng = structured[tried], None
        elif best and rng.random() < 0.7:
            layout, sweep_rng = _mutate(rng.choice(best).layout, names, rng), rng
        else:
            layout, sweep_rng = _random_layout(names, rng), rng
        tried += 1
        if layout in seen_layouts:
            continue
        seen_layouts.add(layout)
        cand = _evaluate_layout(layout, free, weights, ctx, ras, sweep_rng, pairs,
                                deadline=t0 + time_limit_s if best else math.inf)
        if cand is None:
            continue
        best.append(cand)
        best.sort(key=lambda c: -c.score)
        del best[keep:]
        if len(names) == 1 and tried >= 8:
            break
    if stopped_by == "time" or (best and time.perf_counter() - t0 > time_limit_s):
        stopped_by = "time"
    stats = {"layouts_tried": float(tried), "search_s": time.perf_counter() - t0, "stopped_by": stopped_by,
             "raster_cell_m": ras.cell_m}
    return best, stats


def allocate_regions(problem: Problem, *, covered: BaseGeometry | None = None, time_limit_s: float = 5.0,
                     seed: int = 0, max_layouts: int | None = None) -> dict[str, BaseGeometry]:
    """Which part of Ω each vehicle should sweep (local metres): the best lawnmower layout found.

    Ω minus ``covered`` is split by guillotine cuts in proportion to each vehicle's sweep capacity; the
    split (order, cut directions, size factors) is the one whose lawnmower routes see the most, found by a
    seeded search within ``time_limit_s``. Every vehicle of ``problem`` gets a region (maybe empty).
    """
    best, _ = _search(problem, covered=covered, time_limit_s=time_limit_s, seed=seed, max_layouts=max_layouts,
                      keep=1)
    if not best:
        free = free_area(problem, covered)
        names = [v.name for v in problem.vehicles]
        return guillotine_regions(free, names, sweep_weights(problem), [])
    return dict(best[0].regions)


#: Layouts per second of budget the default search plans for (four vehicles; a loaded 2-core machine does
#: 5-7): the search stops after that many layouts, so that the plan does not depend on the
#: machine's speed; the time limit only cuts it short on a slower machine ("stopped_by": "time").
LAYOUTS_PER_S_4_VEHICLES = 6.0


def default_layouts(search_s: float, n_vehicles: int) -> int:
    """How many layouts the default search evaluates for a search budget of ``search_s`` seconds."""
    return max(4, round(LAYOUTS_PER_S_4_VEHICLES * search_s * 4 / max(n_vehicles, 1)))


def plan_lawnmower(problem: Problem, budget_obj: Budget, *, covered: BaseGeometry | None = None,
                   seed: int | None = None, max_layouts: int | None = None, dt_s: float = 10.0) -> Plan:
    """The lawnmower baseline plan for every vehicle of ``problem`` (see the module docstring).

    ``budget_obj.sizing_s`` sizes the layout search (``max_layouts``, default :func:`default_layouts` of the
    budget, so the same scenario and seed give the same plan on any machine fast enough; a time budget still
    stops a slower one, diagnostics say which; a work budget never looks at the clock); ``covered`` is
    ground already seen (local metres), left out of the split and counted as seen; trajectories are sampled
    every ``dt_s`` seconds (finer on turns).
    """
    t_start = time.perf_counter()
    if not problem.vehicles:
        raise PlanningError("the problem has no vehicles to plan for")
    limit = budget_obj.sizing_s
    seed = problem.planner.seed if seed is None else seed
    # Leave room for the exact evaluation of the finalists (about a second each on the paper scenario).
    search_limit = max(0.5, 0.85 * limit - 1.0)
    if max_layouts is None:
        max_layouts = default_layouts(search_limit, len(problem.vehicles))
    best, stats = _search(problem, covered=covered, time_limit_s=search_limit if budget_obj.clock else math.inf,
                          seed=seed,
                          max_layouts=max_layouts)
    if not best:
        return Plan(METHOD, PlanStatus.INFEASIBLE, (), problem.planner, time.perf_counter() - t_start,
                    diagnostics=PlanDiagnostics.from_dict(
                        {"reason": "no layout gave every vehicle a clear route to its exit", **stats}))
    finalists = []
    for cand in best:
        t_eval = time.perf_counter()
        trajs = tuple(route_trajectory(problem.vehicle(n), cand.routes[n].route, dt_s) for n in cand.routes)
        ev = evaluate(problem, trajs)
        finalists.append((ev.all_ok, ev.coverage_fraction, cand, trajs, ev))
        one_more = time.perf_counter() - t_eval
        if budget_obj.clock and any(f[0] for f in finalists) and time.perf_counter() - t_start + one_more > limit:
            break
    finalists.sort(key=lambda f: (not f[0], -f[1]))
    ok, frac, cand, trajs, ev = finalists[0]
    t_cov, f_cov = cell_raster_timeline(problem, {n: r.route for n, r in cand.routes.items()}, covered)
    diag = {
        **stats,
        "raster_score": cand.score,
        "exact_coverage": frac,
        "finalists": [(f[1], f[0]) for f in finalists],
        "layout": {"order": list(cand.layout.order),
                   "cuts": [(c.k, round(math.degrees(c.angle_rad), 1)) for c in cand.layout.cuts],
                   "weight_factors": [round(f, 3) for f in cand.layout.weight_factors]},
        "vehicles": {n: {"region_km2": cand.regions[n].area / 1e6,
                         "region_bounds_m": [round(b) for b in cand.regions[n].bounds] if not
                         cand.regions[n].is_empty else [],
                         "lane_angle_deg": round(math.degrees(cand.sweeps[n].angle_rad), 1),
                         "lanes_total": r.lanes_total, "lanes_flown": round(r.lanes_flown, 2),
                         "sweep_km": r.sweep_m / 1000.0, "loiter_s": r.loiter_s, "on_time": r.on_time}
                     for n, r in cand.routes.items()},
        "checks": {c.name: c.ok for c in ev.checks},
    }
    status = PlanStatus.EXACT if ok else PlanStatus.APPROXIMATE
    return Plan(METHOD, status, trajs, problem.planner, time.perf_counter() - t_start, t_cov, f_cov,
                PlanDiagnostics.from_dict(diag))
