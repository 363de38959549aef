"""The stage integer program: one sequence per deciding vehicle, maximising newly seen weight minus the
sequences' costs, with same-altitude conflict constraints (exact: separable stages and small IPs are
enumerated, larger ones go to CBC or HiGHS through PuLP).
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from collections.abc import Iterator

import numpy as np
import pulp
from numpy.typing import NDArray

from tic3_mav.plan import milp
from tic3_mav.plan.rhc.setup import RunState, SequenceTree, VehicleState


def solve_stage(ctx: RunState, trees: list[SequenceTree], states: list[VehicleState],
                values: list[NDArray[np.float64]], *, time_limit_s: float | None, diag: dict) -> list[int]:
    """Pick one leaf per deciding vehicle: the stage IP (exact; separates when nothing couples them).

    ``time_limit_s``: the solver's wall limit (None: none); past it the best own value is taken."""
    n = len(trees)
    # contested cells: seen by leaves of two or more vehicles
    owner_sets = [np.unique(np.concatenate(t.leaf_cells)) if t.leaf_cells else np.zeros(0, np.int64) for t in trees]
    if n > 1:
        allc = np.concatenate(owner_sets)
        uc, cnt = np.unique(allc, return_counts=True)
        contested = uc[cnt > 1]
    else:
        contested = np.zeros(0, dtype=np.int64)
    # conflicts between same-altitude deciding vehicles
    conflicts: list[tuple[int, int, int, int]] = []
    dsafe = ctx.sep_need_m
    for a in range(n):
        for b in range(a + 1, n):
            va, vb = states[a].setup.vehicle, states[b].setup.vehicle
            if not math.isclose(va.altitude_m, vb.altitude_m, abs_tol=1e-6):
                continue
            ta, tb = trees[a], trees[b]
            # compare at a's sample times (interpolating b)
            lo = max(ta.leaf_t[0, 0], tb.leaf_t[0, 0])
            hi = min(ta.leaf_t[0, -1], tb.leaf_t[0, -1])
            if hi < lo:
                continue
            tt = ta.leaf_t[0][(ta.leaf_t[0] >= lo) & (ta.leaf_t[0] <= hi)]
            ax = np.array([np.interp(tt, ta.leaf_t[i], ta.leaf_x[i]) for i in range(len(ta.leaf_t))])
            ay = np.array([np.interp(tt, ta.leaf_t[i], ta.leaf_y[i]) for i in range(len(ta.leaf_t))])
            bx = np.array([np.interp(tt, tb.leaf_t[j], tb.leaf_x[j]) for j in range(len(tb.leaf_t))])
            by = np.array([np.interp(tt, tb.leaf_t[j], tb.leaf_y[j]) for j in range(len(tb.leaf_t))])
            dmin = np.min(np.hypot(ax[:, None, :] - bx[None, :, :], ay[:, None, :] - by[None, :, :]), axis=2)
            for i, j in zip(*np.nonzero(dmin < dsafe * 1.05), strict=True):
                conflicts.append((a, int(i), b, int(j)))
    cset = set(contested.tolist())
    coef = []
    for t, wv in zip(trees, values, strict=True):
        vals = np.empty(len(t.leaf_cells))
        for i, cells in enumerate(t.leaf_cells):
            own = cells[~np.isin(cells, contested)] if cset else cells
            vals[i] = wv[own].sum() - t.leaf_cost[i]
        coef.append(vals)
    grid_w = np.max(np.array(values), axis=0)
    if len(contested) == 0 and not conflicts:
        diag["separable_stages"] += 1
        return [int(np.argmax(c)) for c in coef]
    sizes = [len(t.leaf_cells) for t in trees]
    if math.prod(sizes) <= ctx.problem.planner.rhc.ip_enumerate_max:
        diag["ip_enumerated"] += 1
        return _enumerate_stage(trees, coef, contested, grid_w, conflicts)
    # the IP
    scale = 1.0 / max(float(grid_w.max()), 1.0)
    prob = pulp.LpProblem("tic3_stage", pulp.LpMaximize)
    x = [[prob.add_variable(f"x_{a}_{i}", cat="Binary") for i in range(len(trees[a].leaf_cells))] for a in range(n)]
    ys = {int(c): prob.add_variable(f"y_{int(c)}", lowBound=0, upBound=1) for c in contested}
    seers: dict[int, list[pulp.LpVariable]] = {c: [] for c in ys}
    for a in range(n):
        for i, cells in enumerate(trees[a].leaf_cells):
            for c in cells[np.isin(cells, contested)].tolist():
                seers[c].append(x[a][i])
    obj = pulp.lpSum(float(coef[a][i]) * scale * x[a][i] for a in range(n) for i in range(len(x[a])))
    obj += pulp.lpSum(float(grid_w[c]) * scale * ys[c] for c in ys)
    prob += obj
    for a in range(n):
        prob += pulp.lpSum(x[a]) == 1
    for c, yv in ys.items():
        prob += yv <= pulp.lpSum(seers[c])
    for a, i, b, j in conflicts:
        prob += x[a][i] + x[b][j] <= 1
    solver_name = ctx.problem.planner.horizon.solver
    t0 = time.perf_counter()
    if solver_name == "highs":
        with quiet_stdout():  # highspy prints its banner on every model, whatever msg says
            prob.solve(milp.solver("highs", time_limit_s=time_limit_s))
    else:
        prob.solve(milp.solver("cbc", time_limit_s=time_limit_s))
    dt = time.perf_counter() - t0
    diag["ip_solves"] += 1
    diag["ip_solve_s"].append(round(dt, 4))
    diag["ip_sizes"].append({"binaries": sum(len(r) for r in x), "cells": len(ys), "conflicts": len(conflicts)})
    pick = []
    for a in range(n):
        got = [pulp.value(xv) or 0.0 for xv in x[a]]
        k = int(np.argmax(got))
        if got[k] < 0.5:  # no integer solution reported (time limit): fall back to the best own value
            k = int(np.argmax(coef[a]))
        pick.append(k)
    return pick


@contextlib.contextmanager
def quiet_stdout() -> Iterator[None]:
    """Silence the process's stdout (file descriptor 1) for a solver library that writes to it directly."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def _enumerate_stage(trees: list[SequenceTree], coef: list[NDArray[np.float64]], contested: NDArray[np.int64],
                     grid_w: NDArray[np.float64], conflicts: list[tuple[int, int, int, int]]) -> list[int]:
    """The stage IP solved exactly by enumerating every combination (small instances: no solver start-up).

    Same model as the PuLP IP: Σ own coefficients + the weight of each contested cell seen by a chosen
    sequence, over combinations that violate no conflict constraint; ties go to the first combination.
    """
    n = len(trees)
    sizes = [len(t.leaf_cells) for t in trees]
    grids = np.meshgrid(*[np.arange(k) for k in sizes], indexing="ij")
    combo = np.stack([g.ravel() for g in grids], axis=1)  # (K, n)
    total = np.zeros(len(combo))
    for a in range(n):
        total += coef[a][combo[:, a]]
    if len(contested):
        pos = {int(c): j for j, c in enumerate(contested.tolist())}
        seen_any = np.zeros((len(combo), len(contested)), dtype=bool)
        for a, t in enumerate(trees):
            cover = np.zeros((sizes[a], len(contested)), dtype=bool)
            for i, cells in enumerate(t.leaf_cells):
                js = [pos[c] for c in cells.tolist() if c in pos]
                cover[i, js] = True
            seen_any |= cover[combo[:, a]]
        total += seen_any.astype(float) @ grid_w[contested]
    for a, i, b, j in conflicts:
        total[(combo[:, a] == i) & (combo[:, b] == j)] = -np.inf
    k = int(np.argmax(total))
    if not np.isfinite(total[k]):  # every combination conflicts: the least bad own choice per vehicle
        return [int(np.argmax(c)) for c in coef]
    return [int(v) for v in combo[k]]
