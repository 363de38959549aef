"""The objective terms of a sequence beyond the newly seen area (eq. 24): the weighted terminal cost
(eqs. 25-26), the cost-to-go toward uncovered ground and the heading value.

Areas in m², frame local metres.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from tic3_mav.plan.grid import open_mass_fraction
from tic3_mav.plan.rhc.setup import RunState, VehicleState, index_of_vehicle
from tic3_mav.plan.terminal import terminal_cost


def sequence_costs(ctx: RunState, st: VehicleState, seen: NDArray[np.bool_], values: NDArray[np.float64] | None,
               cells: list[NDArray[np.int64]], slack: NDArray[np.float64], px: NDArray[np.float64],
               py: NDArray[np.float64], pth: NDArray[np.float64], t_s: float, *, heading: bool) -> NDArray[np.float64]:
    """Terminal cost (eqs. 25-26, weighted) + cost-to-go - heading value of sequences ending at (px, py, pth)."""
    s = ctx.problem.planner
    su = st.setup
    cost = su.terminal_weight_m2_s * terminal_cost(slack, t_safe_s=s.horizon.t_safe_s, epsilon_s=s.horizon.epsilon_s)
    if s.rhc.cost_to_go > 0:
        cost = cost + s.rhc.cost_to_go * cost_to_go_m2(ctx, st, seen, px, py, t_s)
    if heading and s.rhc.heading_value > 0 and values is not None:
        cost = cost - s.rhc.heading_value * heading_values_m2(ctx, st, seen, values, cells, px, py, pth)
    return cost


def heading_values_m2(ctx: RunState, st: VehicleState, seen: NDArray[np.bool_], values: NDArray[np.float64],
                   leaf_cells: list[NDArray[np.int64]], x: NDArray[np.float64], y: NDArray[np.float64],
                   th: NDArray[np.float64]) -> NDArray[np.float64]:
    """Value (m²) of the unseen cells a straight flight from each leaf's end pose would see next.

    The flight lasts one horizon (clipped to Ω's neighbourhood); cells already in the leaf do not count.
    Rewards sequences that end pointing into uncovered ground rather than at covered ground or a boundary.
    """
    su = st.setup
    length = min(su.horizon, 3) * su.prims.step_s * su.vehicle.speed_m_s
    n = max(2, math.ceil(length / min(ctx.grid.radius_m, 0.5 * su.vehicle.footprint_radius_m)))
    s = length * np.arange(1, n + 1) / n
    xs = x[:, None] + np.cos(th)[:, None] * s[None, :]
    ys = y[:, None] + np.sin(th)[:, None] * s[None, :]
    pi, ci = ctx.grid.seen_by_disk(xs.ravel(), ys.ravel(), su.seen_radius_m)
    leaf = pi // n
    keep = ~seen[ci]
    leaf, ci = leaf[keep], ci[keep]
    out = np.zeros(len(x))
    if leaf.size == 0:
        return out
    key = np.unique(leaf * ctx.grid.n + ci)
    leaf, ci = key // ctx.grid.n, key % ctx.grid.n
    for k in range(len(x)):
        m = leaf == k
        c = ci[m]
        if leaf_cells[k].size:
            c = c[~np.isin(c, leaf_cells[k])]
        out[k] = values[c].sum()
    return out


def cost_to_go_m2(ctx: RunState, st: VehicleState, seen: NDArray[np.bool_], x: NDArray[np.float64],
                y: NDArray[np.float64], t_s: float) -> NDArray[np.float64]:
    """Area (m²) swept over covered ground while transiting from (x, y) at ``t_s`` to the next uncovered cell.

    Candidate cells: uncovered cells of the vehicle's allotted region (any uncovered cell once its region is
    done) that it can still visit and reach its exit from in time, "thick" ones first (``thin_target``). The
    next cell minimises the transit d(p, c) - r. Corridor vehicles (see
    :func:`tic3_mav.plan.rhc.allocate.allocate_regions`) instead pay the route length through their bend point.
    """
    grid = ctx.grid
    su = st.setup
    v = su.vehicle
    per_m = su.sweep_rate_m2_s / v.speed_m_s
    b = ctx.bends.get(st.name)
    ex = v.exit
    if b is not None:
        if math.hypot(st.x - b[0], st.y - b[1]) < 0.25 * v.footprint_radius_m:
            del ctx.bends[st.name]
        else:
            return per_m * (np.hypot(x - b[0], y - b[1]) + math.hypot(b[0] - ex.x_m, b[1] - ex.y_m))
    r = su.seen_radius_m
    budget = v.speed_m_s * (ex.t_s - t_s)
    # slivers at the edge of Ω are not worth a trip: targets are cells at least a third inside Ω
    todo = ~seen & ctx.reachable_for(st) & (grid.weight_m2 >= np.pi * grid.radius_m**2 / 3.0)
    dexit = np.hypot(grid.xy_m[:, 0] - ex.x_m, grid.xy_m[:, 1] - ex.y_m)
    if ctx.region is not None:
        me = index_of_vehicle(ctx, st)
        for name in ctx.corridor:
            k = [u.name for u in ctx.problem.vehicles].index(name)
            if k != me and not ctx.states_done.get(name, False):
                todo = todo & (ctx.region != k)
        mine = todo & (ctx.region == me)
        if np.any(mine):
            todo = mine
    thin = ctx.problem.planner.rhc.thin_target
    if thin > 0 and np.any(todo):
        # a pass over the target should see a fair share of a footprint's worth of open cells; tested on
        # the cells nearest the sequences' ends first (the target is the nearest thick one), then on all
        cand = np.nonzero(todo)[0]
        dn = np.min((x[:, None] - grid.xy_m[cand, 0][None, :]) ** 2 + (y[:, None] - grid.xy_m[cand, 1][None, :]) ** 2,
                    axis=0)
        near = cand[np.argsort(dn, kind="stable")[:96]]
        frac = open_mass_fraction(grid, todo, su.seen_radius_m, at=near)
        if not np.any(frac[near] >= thin) and len(near) < len(cand):
            frac = open_mass_fraction(grid, todo, su.seen_radius_m)
            thick = todo & (frac >= thin)
        else:
            thick = np.zeros(grid.n, dtype=bool)
            thick[near[frac[near] >= thin]] = True
        if np.any(thick):
            todo = thick
    if not np.any(todo):
        ctx.last_targets = None
        return np.zeros(len(x))
    idx = np.nonzero(todo)[0]
    c = grid.xy_m[idx]
    d = np.sqrt((x[:, None] - c[None, :, 0]) ** 2 + (y[:, None] - c[None, :, 1]) ** 2)
    hop = np.maximum(d - r, 0.0)
    late = hop + np.maximum(dexit[idx] - r, 0.0)[None, :] > budget
    score = np.where(late, np.inf, hop)
    best = np.min(score, axis=1)
    ctx.last_targets = c[np.argmin(score, axis=1)]
    if not np.all(np.isfinite(best)):
        return np.where(np.isfinite(best), per_m * best, 0.0) if np.any(np.isfinite(best)) else np.zeros(len(x))
    return per_m * best
