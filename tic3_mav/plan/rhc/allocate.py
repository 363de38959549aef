"""Region allocation for the receding-horizon planner: corridor vehicles get their best single-bend route,
the rest of Ω is allotted by a power diagram or a transport LP (``planner.allocation``).

Frame: local metres; areas in m².
"""

from __future__ import annotations

import math

import numpy as np
import pulp
from numpy.typing import NDArray

from tic3_mav.plan import milp
from tic3_mav.plan.grid import HexGrid
from tic3_mav.problem import Problem, Vehicle


def detour_m(v: Vehicle, xy_m: NDArray[np.float64]) -> NDArray[np.float64]:
    """Extra travel (m) vehicle ``v`` needs beyond its entry-exit distance to bring each cell into its footprint.

    min over points p at footprint radius r from the cell of d(entry, p) + d(p, exit) - d(entry, exit)
    (16 directions), floored at 0; 0 inside the corridor the straight entry-exit flight sees. A cell is
    reachable when this is within the vehicle's slack v·T - d(entry, exit).
    """
    ang = np.linspace(0.0, 2 * np.pi, 16, endpoint=False)
    r = v.footprint_radius_m
    px = xy_m[:, 0:1] + r * np.cos(ang)[None, :]
    py = xy_m[:, 1:2] + r * np.sin(ang)[None, :]
    d = np.hypot(px - v.entry.x_m, py - v.entry.y_m) + np.hypot(px - v.exit.x_m, py - v.exit.y_m)
    best = np.min(d, axis=1) - v.straight_line_to_exit_m
    # a cell within r of the straight corridor needs no detour at all
    ax, ay, bx, by = v.entry.x_m, v.entry.y_m, v.exit.x_m, v.exit.y_m
    dx, dy = bx - ax, by - ay
    t = np.clip(((xy_m[:, 0] - ax) * dx + (xy_m[:, 1] - ay) * dy) / max(dx * dx + dy * dy, 1e-9), 0.0, 1.0)
    near = np.hypot(xy_m[:, 0] - ax - t * dx, xy_m[:, 1] - ay - t * dy) <= r
    return np.where(near, 0.0, np.maximum(best, 0.0))


def corridor_route(problem: Problem, v: Vehicle, grid: HexGrid, seen: NDArray[np.bool_], *,
                   n_grid: int = 24, rank: int = 0) -> tuple[tuple[float, float], NDArray[np.bool_]]:
    """For a vehicle with little slack: the bend point b of the route entry → b → exit that sees most cells.

    Grid search over b inside Ω's bounds with |entry b| + |b exit| within the vehicle's travel, counting the
    unseen cells within the footprint radius of the polyline (reachable, outside no-fly cores). Returns b and
    the mask of cells that route sees.
    """
    L = v.speed_m_s * v.task_s * 0.97
    minx, miny, maxx, maxy = problem.area.bounds
    gx, gy = np.meshgrid(np.linspace(minx, maxx, n_grid), np.linspace(miny, maxy, n_grid))
    bx, by = gx.ravel(), gy.ravel()
    ok = np.hypot(bx - v.entry.x_m, by - v.entry.y_m) + np.hypot(bx - v.exit.x_m, by - v.exit.y_m) <= L
    bx, by = np.append(bx[ok], 0.5 * (v.entry.x_m + v.exit.x_m)), np.append(by[ok], 0.5 * (v.entry.y_m + v.exit.y_m))
    w = np.where(seen, 0.0, grid.weight_m2)
    c = grid.xy_m
    r = v.footprint_radius_m

    def seg_dist(ax: float, ay: float, qx: NDArray[np.float64], qy: NDArray[np.float64]) -> NDArray[np.float64]:
        dx, dy = qx - ax, qy - ay
        L2 = np.maximum(dx * dx + dy * dy, 1e-9)
        t = np.clip(((c[None, :, 0] - ax) * dx[:, None] + (c[None, :, 1] - ay) * dy[:, None]) / L2[:, None], 0, 1)
        return np.hypot(c[None, :, 0] - ax - t * dx[:, None], c[None, :, 1] - ay - t * dy[:, None])

    d1 = seg_dist(v.entry.x_m, v.entry.y_m, bx, by)
    d2 = seg_dist(v.exit.x_m, v.exit.y_m, bx, by)
    dmin = np.minimum(d1, d2)
    score = (dmin <= r) @ w
    # rank > 0: the rank-th best bend among those at least a footprint radius from every better one
    order = np.argsort(-np.asarray(score, dtype=float), kind="stable")
    chosen: list[int] = []
    for j in order.tolist():
        if all(math.hypot(bx[j] - bx[i], by[j] - by[i]) >= r for i in chosen):
            chosen.append(j)
        if len(chosen) > rank:
            break
    k = chosen[min(rank, len(chosen) - 1)]
    # cells the route's footprint reaches into (centre within r + cell radius) count as its own: a partly
    # seen edge cell is not worth another vehicle's trip
    return (float(bx[k]), float(by[k])), dmin[k] <= r + grid.radius_m


def allocate_regions(problem: Problem, grid: HexGrid, seen: NDArray[np.bool_], *,
                     efficiency: float = 1.0) -> tuple[NDArray[np.int64], dict[int, tuple[float, float]]]:
    """Allot each unseen cell to one vehicle (-1: none); corridor vehicles also get a bend point.

    Vehicles whose slack v·T - d(entry, exit) is under their footprint diameter can only sweep one corridor:
    each gets the best single-bend route (:func:`corridor_route`) and the cells it sees. The other cells go
    through a capacity-constrained transport LP (:func:`_transport`).
    """
    out = np.full(grid.n, -1, dtype=np.int64)
    bends: dict[int, tuple[float, float]] = {}
    taken = seen.copy()
    free = []
    order = sorted(range(len(problem.vehicles)), key=lambda i: problem.vehicles[i].speed_m_s
                   * problem.vehicles[i].task_s - problem.vehicles[i].straight_line_to_exit_m
                   - 2 * problem.vehicles[i].footprint_radius_m)
    for i in order:
        v = problem.vehicles[i]
        slack = v.speed_m_s * v.task_s - v.straight_line_to_exit_m
        if slack < 2.0 * v.footprint_radius_m:
            b, mask = corridor_route(problem, v, grid, taken)
            bends[i] = b
            mine = mask & ~taken
            out[mine] = i
            taken |= mask
        else:
            free.append(i)
    if free and problem.planner.rhc.allocation != "corridor":
        if problem.planner.rhc.allocation == "lp":
            sub = _transport(problem, grid, taken, free, efficiency=efficiency)
        else:
            sub = _power_split(problem, grid, taken, free, efficiency=efficiency)
        out[sub >= 0] = sub[sub >= 0]
    return _drop_thin(problem, grid, out), bends


def _drop_thin(problem: Problem, grid: HexGrid, region: NDArray[np.int64], *, keep: float = 0.4
               ) -> NDArray[np.int64]:
    """Free (-1) the region cells a pass of the owner's footprint would see few own cells around.

    Thin slivers of a region (a strip narrower than the footprint along another vehicle's swath) pull a
    vehicle into loops for little area; freed cells still count for whoever sees them.
    """
    out = region.copy()
    hex_area = 1.5 * math.sqrt(3.0) * grid.radius_m**2
    for i, v in enumerate(problem.vehicles):
        mine = np.nonzero(region == i)[0]
        if mine.size == 0:
            continue
        R = v.footprint_radius_m
        full = math.pi * R * R / hex_area
        pi, ci = grid.cells_within(grid.xy_m[mine, 0], grid.xy_m[mine, 1], R)
        own = region[ci] == i
        mass = np.bincount(pi[own], weights=grid.weight_m2[ci[own]] / (math.pi * grid.radius_m**2),
                           minlength=mine.size)
        out[mine[mass < keep * full * (math.pi * grid.radius_m**2) / hex_area]] = -1
    return out


def _corridor_distance(v: Vehicle, xy_m: NDArray[np.float64]) -> NDArray[np.float64]:
    ax, ay, bx, by = v.entry.x_m, v.entry.y_m, v.exit.x_m, v.exit.y_m
    dx, dy = bx - ax, by - ay
    t = np.clip(((xy_m[:, 0] - ax) * dx + (xy_m[:, 1] - ay) * dy) / max(dx * dx + dy * dy, 1e-9), 0.0, 1.0)
    return np.hypot(xy_m[:, 0] - ax - t * dx, xy_m[:, 1] - ay - t * dy)


def _power_split(problem: Problem, grid: HexGrid, seen: NDArray[np.bool_], vehicles: list[int], *,
                 efficiency: float = 1.0, iterations: int = 60) -> NDArray[np.int64]:
    """Allot unseen cells to ``vehicles`` by a capacity-balanced power diagram of their corridors.

    Cell c goes to argmin_i d(c, corridor_i)² - w_i, with the additive weights w_i adjusted (multiplicative
    updates) until each region's weight matches the vehicle's share of the sweep capacity 2r_i v_i T_i:
    regions are compact, contain their own corridor where it is free, and are sized to what the vehicle
    can sweep.
    """
    todo = np.nonzero(~seen)[0]
    out = np.full(grid.n, -1, dtype=np.int64)
    if todo.size == 0:
        return out
    veh = [problem.vehicles[i] for i in vehicles]
    xy = grid.xy_m[todo]
    w = grid.weight_m2[todo]
    D2 = np.array([_corridor_distance(v, xy) ** 2 for v in veh])
    cap = np.array([efficiency * v.sweep_capacity_m2 for v in veh]) * float(np.sum(grid.weight_m2)) / problem.area_m2
    target = cap * min(1.0, float(np.sum(w)) / float(np.sum(cap)))
    scale = float(np.median(D2)) + 1.0
    wt = np.zeros(len(veh))
    for _ in range(iterations):
        own = np.argmin(D2 - wt[:, None], axis=0)
        got = np.bincount(own, weights=w, minlength=len(veh))
        err = (target - got) / np.maximum(target, 1.0)
        if np.max(np.abs(err)) < 0.01:
            break
        wt = wt + 0.5 * scale * err
    own = np.argmin(D2 - wt[:, None], axis=0)
    out[todo] = np.asarray(vehicles)[own]
    return out


def _transport(problem: Problem, grid: HexGrid, seen: NDArray[np.bool_], vehicles: list[int], *,
               efficiency: float = 1.0) -> NDArray[np.int64]:
    """Allot each unseen cell to one of ``vehicles`` (indices; -1: none): a capacity-constrained transport LP.

    Minimise Σ w_c·detour_i(c)·a_ic subject to Σ_i a_ic = 1 per cell and Σ_c w_c·a_ic ≤ efficiency·2r_i v_i T_i
    per vehicle, with a_ic = 0 where vehicle i cannot reach cell c within its slack; each cell goes to its
    largest share. Vehicles then sweep regions that lie around their own entry-exit corridors.
    """
    todo = np.nonzero(~seen)[0]
    veh = [problem.vehicles[i] for i in vehicles]
    nv = len(veh)
    if todo.size == 0:
        return np.full(grid.n, -1, dtype=np.int64)
    xy = grid.xy_m[todo]
    w = grid.weight_m2[todo] / (np.pi * grid.radius_m**2)  # in cell units
    det = np.array([detour_m(v, xy) for v in veh])  # (nv, n)
    slack = np.array([v.speed_m_s * v.task_s - v.straight_line_to_exit_m for v in veh])
    feas = det <= slack[:, None]
    # capacities in cell units: the cells' weights over-count Ω by the covering density
    density = float(np.sum(grid.weight_m2)) / problem.area_m2
    cap = np.array([efficiency * v.sweep_capacity_m2 for v in veh]) * density / (np.pi * grid.radius_m**2)
    lp = pulp.LpProblem("tic3_regions", pulp.LpMinimize)
    a = {}
    for i in range(nv):
        for k in np.nonzero(feas[i])[0].tolist():
            a[i, k] = lp.add_variable(f"a_{i}_{k}", lowBound=0, upBound=1)
    # unassigned slack per cell (cells nobody can take, or over capacity) at a high price
    u = [lp.add_variable(f"u_{k}", lowBound=0, upBound=1) for k in range(len(todo))]
    scale = 1.0 / max(float(det[feas].max()) if feas.any() else 1.0, 1.0)
    lp += pulp.lpSum(float(w[k] * det[i, k] * scale) * var for (i, k), var in a.items()) + pulp.lpSum(
        10.0 * float(w[k]) * u[k] for k in range(len(todo)))
    per_cell: list[list[pulp.LpVariable]] = [[] for _ in range(len(todo))]
    per_veh: list[list[tuple[float, pulp.LpVariable]]] = [[] for _ in range(nv)]
    for (i, k), var in a.items():
        per_cell[k].append(var)
        per_veh[i].append((float(w[k]), var))
    for k in range(len(todo)):
        lp += pulp.lpSum(per_cell[k]) + u[k] == 1
    for i in range(nv):
        lp += pulp.lpSum(c * var for c, var in per_veh[i]) <= float(cap[i])
    lp.solve(milp.solver("cbc", time_limit_s=10))
    share = np.zeros((nv, len(todo)))
    for (i, k), var in a.items():
        share[i, k] = pulp.value(var) or 0.0
    out = np.full(grid.n, -1, dtype=np.int64)
    best = np.argmax(share, axis=0)
    has = share[best, np.arange(len(todo))] > 1e-6
    out[todo[has]] = np.asarray(vehicles)[best[has]]
    return out
