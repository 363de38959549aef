"""The fleet's shares of the survey: the regions laid end to end across their lanes (a sweep, metres of
cross-track extent σ), cut into one contiguous share per vehicle so that every vehicle's flight (entry, its
lanes, exit) takes the same fraction of its task time; the shares so follow capacity (speed, endurance,
footprint) and where each vehicle starts and ends. Vehicle orders along the sweep, and its direction, are
tried; the allocation with the lowest largest time fraction comes first.

A vehicle flies the lanes of its own grid whose positions fall in its share. Neighbours with the same survey
geometry share one grid (a cut falls between two lanes: nothing is flown twice); next to a vehicle with
another camera a share takes ``n_side`` lanes' worth more so that the ground at the cut is mapped by its own
lanes.

Frame: lane frames of the regions (w across the lanes, metres); times in seconds.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

from tic3_mav.plan.mapping.lanes import Lane, LaneGrid, Region
from tic3_mav.plan.mapping.routing import FlownLane, turn_length_m
from tic3_mav.plan.mapping.survey import SurveyGeometry
from tic3_mav.problem import Vehicle

#: Bisection steps for the time fraction and for each cut.
BALANCE_STEPS = 12
#: Vehicle orders tried: every permutation up to this fleet size, else a few heuristic orders.
MAX_PERMUTED_FLEET = 4


@dataclass(frozen=True)
class Share:
    """One vehicle's part [σ0, σ1] of the sweep (metres) and the lanes it flies there, in sweep order."""

    vehicle: str
    sigma0_m: float
    sigma1_m: float
    lanes: tuple[Lane, ...]


@dataclass(frozen=True)
class Allocation:
    """The shares, the vehicle order along the sweep, and each vehicle's estimated flight time over its task time."""

    order: tuple[str, ...]
    reverse: bool
    shares: tuple[Share, ...]
    time_share: dict[str, float]

    @property
    def worst_time_share(self) -> float:
        return max(self.time_share.values(), default=0.0)


def geometry_key(g: SurveyGeometry) -> tuple[float, float, float, float]:
    """Vehicles whose lanes are interchangeable (same spacing, footprint, trigger): they share a grid."""
    return (round(g.spacing_m, 6), round(g.width_m, 6), round(g.height_m, 6), round(g.trigger_m, 6))


def sweep_starts(regions: Sequence[Region]) -> list[float]:
    out = [0.0]
    for r in regions:
        out.append(out[-1] + r.width_m)
    return out


def select_lanes(regions: Sequence[Region], grids: dict[int, LaneGrid], starts: Sequence[float], s0: float,
                 s1: float, *, reverse: bool = False, grow0_m: float = 0.0, grow1_m: float = 0.0) -> tuple[Lane, ...]:
    """The grid lanes whose sweep position σ lies in [s0 - grow0, s1 + grow1), regions in the given order, σ
    running up each region's w (down it when ``reverse``). A lane beyond its region's side counts at that side;
    the outermost lanes of the sweep's two ends belong to the shares at those ends."""
    total = starts[-1]
    lo = -math.inf if s0 <= 1e-9 else s0 - grow0_m
    hi = math.inf if s1 >= total - 1e-9 else s1 + grow1_m
    out: list[Lane] = []
    for i, reg in enumerate(regions):
        grid = grids[reg.index]
        rows = list(zip(grid.positions_m, grid.lanes, strict=True))
        for w, row in (reversed(rows) if reverse else rows):
            local = (reg.w_max_m - w) if reverse else (w - reg.w_min_m)
            sigma = starts[i] + min(max(local, 0.0), reg.width_m - 1e-9)
            if i == 0 and local < 0:
                sigma = -math.inf
            if i == len(regions) - 1 and local > reg.width_m:
                sigma = math.inf
            if lo <= sigma < hi or (sigma == math.inf and hi == math.inf) or (sigma == -math.inf and lo == -math.inf):
                out.extend(row)
    return tuple(out)


def order_lanes(v: Vehicle, lanes: Sequence[Lane], *, exact_turns: bool = False) -> list[FlownLane]:
    """The lanes flown cell by cell (cells in the order they first appear), boustrophedon inside each cell
    (alternating directions), each cell entered from the end and side (4 choices) that makes the flight from
    the entry, between cells and to the exit shortest (dynamic programming; transits as straight lines)."""
    cells: dict[tuple[int, int], list[Lane]] = {}
    for ln in lanes:
        cells.setdefault((ln.region, ln.cell), []).append(ln)
    pieces = [sorted(c, key=lambda ln: ln.w_m) for c in cells.values()]
    if not pieces:
        return []
    options: list[list[tuple[list[FlownLane], float]]] = []
    for group in pieces:
        opts = []
        for rev_w, first_fwd in itertools.product((False, True), (True, False)):
            seq = list(reversed(group)) if rev_w else list(group)
            flown = [FlownLane(ln, first_fwd ^ (k % 2 == 1)) for k, ln in enumerate(seq)]
            opts.append((flown, _inner_length_m(v, flown, exact=exact_turns)))
        options.append(opts)
    start = (v.entry.x_m, v.entry.y_m)
    end = (v.exit.x_m, v.exit.y_m)
    dp: list[list[tuple[float, int]]] = []
    for k, opts in enumerate(options):
        row = []
        for flown, inner in opts:
            a = flown[0].lane.stations(forward=flown[0].forward)[0]
            if k == 0:
                row.append((math.dist(start, a) + inner, -1))
            else:
                best = min(((dp[k - 1][j][0] + math.dist(_end(options[k - 1][j][0]), a), j)
                            for j in range(len(options[k - 1]))), key=lambda t: t[0])
                row.append((best[0] + inner, best[1]))
        dp.append(row)
    last = min(range(len(options[-1])), key=lambda o: dp[-1][o][0] + math.dist(_end(options[-1][o][0]), end))
    choice = [last]
    for k in range(len(options) - 1, 0, -1):
        choice.append(dp[k][choice[-1]][1])
    choice.reverse()
    return [fl for k, o in enumerate(choice) for fl in options[k][o][0]]


def _end(flown: list[FlownLane]) -> tuple[float, float]:
    return flown[-1].lane.stations(forward=flown[-1].forward)[3]


def _inner_length_m(v: Vehicle, flown: list[FlownLane], *, exact: bool) -> float:
    total = sum(fl.lane.flown_m for fl in flown)
    rho = v.turn_radius_m
    for a, b in itertools.pairwise(flown):
        pa = a.lane.stations(forward=a.forward)[3]
        pb = b.lane.stations(forward=b.forward)[0]
        if exact:
            total += turn_length_m((pa[0], pa[1], a.lane.direction_rad(forward=a.forward)),
                                   (pb[0], pb[1], b.lane.direction_rad(forward=b.forward)), rho)
        else:
            off = math.dist(pa, pb)
            total += math.pi * rho + max(0.0, off - 2 * rho) if off >= 2 * rho else (2 * math.pi - 1.0) * rho
    return total


def flight_length_m(v: Vehicle, flown: Sequence[FlownLane]) -> float:
    """Estimated flight (m): entry to the first lane, the lanes and the turns between them, the last lane to
    the exit (straight lines for the transits, no obstacles)."""
    if not flown:
        return math.dist((v.entry.x_m, v.entry.y_m), (v.exit.x_m, v.exit.y_m))
    a = flown[0].lane.stations(forward=flown[0].forward)[0]
    b = flown[-1].lane.stations(forward=flown[-1].forward)[3]
    return (math.dist((v.entry.x_m, v.entry.y_m), a) + _inner_length_m(v, list(flown), exact=False)
            + math.dist(b, (v.exit.x_m, v.exit.y_m)))


def _orders(vehicles: Sequence[Vehicle]) -> list[tuple[Vehicle, ...]]:
    if len(vehicles) <= MAX_PERMUTED_FLEET:
        return list(itertools.permutations(vehicles))
    by_x = tuple(sorted(vehicles, key=lambda v: (v.entry.x_m, v.entry.y_m)))
    by_y = tuple(sorted(vehicles, key=lambda v: (v.entry.y_m, v.entry.x_m)))
    return [tuple(vehicles), by_x, by_y]


def allocate(vehicles: Sequence[Vehicle], geometries: dict[str, SurveyGeometry], regions: Sequence[Region],
             grids: dict[tuple[float, float, float, float], dict[int, LaneGrid]], *,
             budget_s: dict[str, float] | None = None) -> list[Allocation]:
    """Shares of the sweep for every vehicle order tried (both sweep directions), best (lowest largest time
    fraction) first. ``grids[geometry_key][region index]`` are the lane grids; ``budget_s`` overrides a
    vehicle's task time (to take lanes back from one that came out late)."""
    budget = {v.name: (budget_s or {}).get(v.name, v.task_s) for v in vehicles}
    out: list[Allocation] = []
    for reverse in (False, True):
        regs = list(reversed(regions)) if reverse else list(regions)
        starts = sweep_starts(regs)
        total = starts[-1]
        for order in _orders(vehicles):
            keys = [geometry_key(geometries[v.name]) for v in order]

            def lanes_of(k: int, s0: float, s1: float, keys: list[tuple[float, float, float, float]] = keys,
                         order: tuple[Vehicle, ...] = order, regs: list[Region] = regs,
                         starts: list[float] = starts, reverse: bool = reverse) -> tuple[Lane, ...]:
                g = geometries[order[k].name]
                grow = g.cross_extension_m + g.spacing_m
                g0 = grow if k > 0 and keys[k - 1] != keys[k] else 0.0
                g1 = grow if k < len(order) - 1 and keys[k + 1] != keys[k] else 0.0
                return select_lanes(regs, grids[keys[k]], starts, s0, s1, reverse=reverse, grow0_m=g0, grow1_m=g1)

            memo: dict[tuple[int, tuple[Lane, ...]], float] = {}

            def time_of(k: int, s0: float, s1: float, order: tuple[Vehicle, ...] = order,
                        lanes_of=lanes_of, memo=memo) -> float:
                v = order[k]
                lanes = lanes_of(k, s0, s1)
                key = (k, lanes)
                if key not in memo:
                    memo[key] = flight_length_m(v, order_lanes(v, lanes)) / v.speed_m_s
                return memo[key]

            def cuts_for(lam: float, order: tuple[Vehicle, ...] = order, total: float = total,
                         time_of=time_of) -> list[float] | None:
                cuts = [0.0]
                for k, v in enumerate(order[:-1]):
                    s0 = cuts[-1]
                    lo, hi = s0, total
                    if time_of(k, s0, hi) <= lam * budget[v.name]:
                        lo = hi
                    else:
                        for _ in range(BALANCE_STEPS):
                            mid = 0.5 * (lo + hi)
                            if time_of(k, s0, mid) <= lam * budget[v.name]:
                                lo = mid
                            else:
                                hi = mid
                    cuts.append(lo)
                cuts.append(total)
                k = len(order) - 1
                return cuts if time_of(k, cuts[-2], total) <= lam * budget[order[k].name] else None

            lo_l, hi_l = 0.0, 4.0
            best_cuts = cuts_for(hi_l)
            if best_cuts is None:
                best_cuts = [total * k / len(order) for k in range(len(order) + 1)]
            else:
                for _ in range(BALANCE_STEPS):
                    mid = 0.5 * (lo_l + hi_l)
                    c = cuts_for(mid)
                    if c is None:
                        lo_l = mid
                    else:
                        hi_l, best_cuts = mid, c
            shares, ratio = [], {}
            for k, v in enumerate(order):
                s0, s1 = best_cuts[k], best_cuts[k + 1]
                shares.append(Share(v.name, s0, s1, lanes_of(k, s0, s1)))
                ratio[v.name] = time_of(k, s0, s1) / max(budget[v.name], 1e-9)
            out.append(Allocation(tuple(v.name for v in order), reverse, tuple(shares), ratio))
    out.sort(key=lambda a: (round(a.worst_time_share, 4), a.reverse, a.order))
    return out
