"""Sequence enumeration: the feasible curvature sequences of one vehicle over its horizon at one stage
(pruned for no-fly zones, Ω, same-altitude separation, exit reachability and an escape circle).

Frame: local metres, seconds from mission start.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

from tic3_mav.plan.rhc.objective import sequence_costs
from tic3_mav.plan.rhc.setup import RunState, SequenceTree, VehicleState


def expand(ctx: RunState, st: VehicleState, seen: NDArray[np.bool_], others: list[VehicleState],
            values: NDArray[np.float64] | None = None) -> SequenceTree | None:
    """Enumerate the feasible sequences of ``st`` over its horizon (depth shrinks when none reach it)."""
    su = st.setup
    prims = su.prims
    v = su.vehicle
    nlev = len(prims.levels_1_m)
    q = len(su.sample_tau_s)
    grid = ctx.grid
    # nodes of the current depth (vectorised)
    px, py, pth = np.array([st.x]), np.array([st.y]), np.array([st.th])
    plev = np.array([st.level])
    hist_lev = np.zeros((1, 0), dtype=np.int64)
    hist_t = np.zeros((1, 0))
    hist_x = np.zeros((1, 0))
    hist_y = np.zeros((1, 0))
    hist_cells: list[NDArray[np.int64]] = [np.zeros(0, dtype=np.int64)]
    t0 = st.t
    best: tuple | None = None
    same_alt = [o for o in others if math.isclose(o.setup.vehicle.altitude_m, v.altitude_m, abs_tol=1e-6)]
    for d in range(1, su.horizon + 1):
        dl = np.array([-1, 0, 1])
        par = np.repeat(np.arange(len(px)), 3)
        clev = np.repeat(plev, 3) + np.tile(dl, len(px))
        ok = (clev >= 0) & (clev < nlev)
        par, clev = par[ok], clev[ok]
        tau = np.broadcast_to(su.sample_tau_s, (len(par), q))
        xs, ys, ths = prims.advance_step(px[par], py[par], pth[par], plev[par], clev, tau)
        ts = t0 + (d - 1) * prims.step_s + tau
        valid = np.ones(len(par), dtype=bool)
        nf_block, inside = ctx.blockers(su.clearance_m)
        if nf_block is not None or inside is not None:
            coords = np.concatenate([np.stack([px[par], py[par]], -1)[:, None, :], np.stack([xs, ys], -1)], axis=1)
            lines = shapely.linestrings(coords)
            if nf_block is not None:
                valid &= ~shapely.intersects(nf_block, lines)
            if inside is not None:
                # the start may sit on Ω's edge (an entry): the samples must be well inside, the first chord inside
                valid &= shapely.contains(inside, shapely.linestrings(np.stack([xs, ys], -1)))
                valid &= shapely.covers(ctx.area_cover, shapely.linestrings(coords[:, :2, :]))
        ex, ey, eth = xs[:, -1], ys[:, -1], ths[:, -1]
        t_end = t0 + d * prims.step_s
        slack = v.exit.t_s - t_end - su.timer.min_time_s(ex, ey, eth)
        valid &= slack >= 0
        grown = ctx.grown_no_fly(su.no_fly_margin_m)
        if grown is not None:
            # every step end is a possible start of the final approach: it must keep a way out (a turning
            # circle of radius ρ clear of the grown no-fly zones, on which the vehicle can turn to any heading)
            valid &= escape_clear(grown, ex, ey, eth, v.turn_radius_m)
        for o in same_alt:
            ot, ox, oy = o.committed(since_t_s=float(ts[0, 0]))
            if ot[-1] < ts[0, 0]:
                continue
            oxi = np.interp(ts, ot, ox, left=np.nan, right=np.nan)
            oyi = np.interp(ts, ot, oy, left=np.nan, right=np.nan)
            dist = np.hypot(xs - oxi, ys - oyi)
            close = np.nanmin(np.where(np.isnan(dist), np.inf, dist), axis=1) < ctx.sep_need_m * 1.05
            valid &= ~close
        if not np.any(valid):
            break
        keep = np.nonzero(valid)[0]
        par, clev = par[keep], clev[keep]
        xs, ys, ths, ts, slack = xs[keep], ys[keep], ths[keep], ts[keep], slack[keep]
        pi, ci = grid.seen_by_disk(xs.ravel(), ys.ravel(), su.seen_radius_m)
        node = pi // q
        m = ~seen[ci]
        node, ci = node[m], ci[m]
        order = np.argsort(node, kind="stable")
        node, ci = node[order], ci[order]
        bounds = np.searchsorted(node, np.arange(len(keep) + 1))
        new_cells = [np.unique(ci[bounds[k]:bounds[k + 1]]) for k in range(len(keep))]
        hist_cells = [np.union1d(hist_cells[p], new_cells[k]) for k, p in enumerate(par.tolist())]
        hist_lev = np.concatenate([hist_lev[par], clev[:, None]], axis=1)
        hist_t = np.concatenate([hist_t[par], ts], axis=1)
        hist_x = np.concatenate([hist_x[par], xs], axis=1)
        hist_y = np.concatenate([hist_y[par], ys], axis=1)
        px, py, pth, plev = xs[:, -1], ys[:, -1], ths[:, -1], clev
        beam = ctx.problem.planner.rhc.beam_width
        if beam > 0 and len(hist_cells) > beam and d < su.horizon and values is not None:
            # beam search: keep the best partial sequences (same score as the leaves, heading term aside)
            cost = sequence_costs(ctx, st, seen, values, hist_cells, slack, px, py, pth, t0 + d * prims.step_s,
                              heading=False)
            score = np.array([values[c].sum() for c in hist_cells]) - cost
            top = np.sort(np.argsort(-score, kind="stable")[:beam])
            hist_cells = [hist_cells[k] for k in top.tolist()]
            hist_lev, hist_t, hist_x, hist_y = hist_lev[top], hist_t[top], hist_x[top], hist_y[top]
            px, py, pth, plev, slack = px[top], py[top], pth[top], plev[top], slack[top]
        best = (hist_lev, hist_cells, slack, hist_t, hist_x, hist_y, px, py, pth, d)
    if best is None:
        return None
    hist_lev, leaf_cells, slack, hist_t, hist_x, hist_y, px, py, pth, d = best
    ctx.last_targets = None
    cost = sequence_costs(ctx, st, seen, values, leaf_cells, slack, px, py, pth, t0 + d * prims.step_s, heading=True)
    return SequenceTree(hist_lev, leaf_cells, cost, hist_t, hist_x, hist_y, q, d, ctx.last_targets)


def escape_clear(grown: BaseGeometry, x: NDArray[np.float64], y: NDArray[np.float64], th: NDArray[np.float64],
                  radius_m: float) -> NDArray[np.bool_]:
    """Per pose: whether its left or its right turning circle of ``radius_m`` keeps out of ``grown``."""
    sn, cs = np.sin(th), np.cos(th)
    ok = np.zeros(len(x), dtype=bool)
    for side in (1.0, -1.0):
        c = shapely.points(np.stack([x - side * radius_m * sn, y + side * radius_m * cs], axis=-1))
        ok |= shapely.distance(grown, c) >= radius_m * (1.0 + 1e-6)
    return ok
