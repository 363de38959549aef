"""One receding-horizon run (:func:`plan_once`): stage after stage, expand every deciding vehicle's
sequences, solve the stage IP, fly the first steps; a vehicle with no feasible sequence flies its timed
final approach.

Frame: local metres, seconds from mission start.
"""

from __future__ import annotations

import math
import time

import numpy as np
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

from tic3_mav.errors import PlanningError
from tic3_mav.evaluate import evaluate
from tic3_mav.plan.grid import HexGrid, default_cell_radius_m, hex_grid
from tic3_mav.plan.primitives import concatenate, sample_segments
from tic3_mav.plan.rhc.allocate import allocate_regions
from tic3_mav.plan.rhc.expand import expand
from tic3_mav.plan.rhc.setup import (
    RunState,
    SequenceTree,
    VehicleState,
    check_entry_pose,
    shorter_horizon,
    vehicle_setup,
)
from tic3_mav.plan.rhc.stage_ip import solve_stage
from tic3_mav.plan.safety import final_approach
from tic3_mav.plan.termination import ProgressFn
from tic3_mav.problem import PlannerSettings, Pose, Problem
from tic3_mav.trajectory import Plan, PlanDiagnostics, PlanStatus, Trajectory


def commit_steps(st: VehicleState, tree: SequenceTree, leaf: int, steps: int, seen: NDArray[np.bool_],
                 grid: HexGrid) -> None:
    """Fly the first ``steps`` steps of the chosen leaf: append segments, move the state, mark cells seen."""
    su = st.setup
    prims = su.prims
    q = tree.step_samples
    k = min(steps, tree.depth)
    lev = st.level
    for j in range(k):
        nl = int(tree.leaf_levels[leaf, j])
        st.segments.extend(prims.step_segments(lev, nl))
        lev = nl
    xs = tree.leaf_x[leaf, : k * q]
    ys = tree.leaf_y[leaf, : k * q]
    ts = tree.leaf_t[leaf, : k * q]
    # exact end pose: integrate the committed steps (samples of the tree are exact, the heading too)
    end_pose = _end_pose(st, tree, leaf, k)
    st.x, st.y, st.th = end_pose
    st.t = st.t + k * prims.step_s
    st.level = lev
    st.decisions.append((st.t, st.x, st.y, st.th, st.level))
    st.ct.append(ts)
    st.cx.append(xs)
    st.cy.append(ys)
    _, ci = grid.seen_by_disk(xs, ys, su.seen_radius_m)
    seen[ci] = True
    cells = tree.leaf_cells[leaf]
    st.intent = cells[~seen[cells]]
    st.target = None if tree.leaf_target is None else (float(tree.leaf_target[leaf, 0]),
                                                        float(tree.leaf_target[leaf, 1]))


def _end_pose(st: VehicleState, tree: SequenceTree, leaf: int, k: int) -> tuple[float, float, float]:
    prims = st.setup.prims
    x, y, th, lev = np.array([st.x]), np.array([st.y]), np.array([st.th]), st.level
    for j in range(k):
        nl = int(tree.leaf_levels[leaf, j])
        xa, ya, tha = prims.advance_step(x, y, th, np.array([lev]), np.array([nl]), np.array([[prims.step_s]]))
        x, y, th, lev = xa[:, 0], ya[:, 0], tha[:, 0], nl
    return float(x[0]), float(y[0]), float(th[0])


def fly_final_approach(ctx: RunState, st: VehicleState) -> None:
    """Fly to the exit now: a Dubins route around the no-fly zones, timed to arrive within α_t of t_exit.

    The route keeps the vehicle's no-fly margin (the same grown zones the sequences were checked against)
    and, where some timing of it can, d_safe + the separation margin from the committed paths of the
    same-altitude vehicles.
    """
    v = st.setup.vehicle
    same_alt = [o for o in ctx.states if o is not st
                and math.isclose(o.setup.vehicle.altitude_m, v.altitude_m, abs_tol=1e-6)]
    others = [o.committed(since_t_s=st.t) for o in same_alt]
    others = [c for c in others if c[0][-1] >= st.t]
    st.final = final_approach(ctx.problem, v, (st.x, st.y, st.th), st.t, margin_m=st.setup.no_fly_margin_m,
                              others=others, separation_m=ctx.sep_need_m)
    st.done = True


def trajectory_of(st: VehicleState) -> Trajectory:
    v = st.setup.vehicle
    parts = []
    start = v.entry
    if st.prefix is not None:
        parts.append(st.prefix)
        pre = st.prefix
        start = Pose(float(pre.x_m[-1]), float(pre.y_m[-1]), float(pre.heading_rad[-1]), pre.end_t_s)
    if st.segments:
        parts.append(sample_segments(v.name, start, v.speed_m_s, st.segments, max_spacing_m=2000.0))
    if st.final is not None:
        parts.append(st.final)
    if not parts:
        raise PlanningError(f"vehicle {v.name!r}: no trajectory")
    tr = concatenate(parts) if len(parts) > 1 else parts[0]
    return Trajectory(tr.vehicle, tr.t_s, tr.x_m, tr.y_m, np.unwrap(tr.heading_rad), tr.curvature_1_m)


def plan_once(problem: Problem, *, wall_s: float, covered: BaseGeometry | None,
               progress: ProgressFn | None, fixed: dict[str, Trajectory] | None = None,
               resume: dict[str, tuple[Trajectory, list]] | None = None) -> Plan:
    """One receding-horizon run with the problem's settings.

    ``fixed``: trajectories of some of the problem's vehicles that are kept as they are; their ground counts
    as seen and same-altitude vehicles keep d_safe from them (used by the best-response refinement).
    ``resume``: per vehicle, a trajectory and its decision states [t, x, y, heading, level] up to the one
    to resume from (the last): the trajectory up to that time is kept and the vehicle is planned on from there.
    """
    fixed = fixed or {}
    resume = resume or {}
    t_start = time.perf_counter()
    s: PlannerSettings = problem.planner
    budget = float(wall_s)  # wall seconds: past them the horizon shrinks (inf: never)
    if not problem.vehicles:
        raise PlanningError("the problem has no vehicles to plan for")
    r = default_cell_radius_m(problem)
    grid = hex_grid(problem.area, r)
    seen = np.zeros(grid.n, dtype=bool)
    if covered is not None and not covered.is_empty:
        seen |= grid.cells_in_geometry(covered)
    region, bends = allocate_regions(problem, grid, seen) if s.rhc.regions else (None, {})
    ctx = RunState(problem, grid, region)
    ctx.bends = {problem.vehicles[i].name: b for i, b in bends.items()}
    ctx.corridor = frozenset(ctx.bends)
    ctx.seen = seen
    states = []
    for v in problem.vehicles:
        su = vehicle_setup(problem, v, grid)
        check_entry_pose(ctx, v)
        states.append(VehicleState(su, v.entry.x_m, v.entry.y_m, v.entry.heading_rad, v.entry.t_s, su.prims.m))
    for st in states:
        if st.name in resume:
            tr, decided = resume[st.name]
            t_r, x_r, y_r, _th_r, lev_r = decided[-1]
            lev_r = int(lev_r)
            keep = tr.t_s <= t_r + 1e-9
            st.prefix = Trajectory(tr.vehicle, tr.t_s[keep], tr.x_m[keep], tr.y_m[keep], tr.heading_rad[keep],
                                   tr.curvature_1_m[keep])
            gap_m = math.hypot(st.prefix.x_m[-1] - x_r, st.prefix.y_m[-1] - y_r)
            if abs(st.prefix.end_t_s - t_r) > 1e-6 or gap_m > 1.0:
                raise PlanningError(f"vehicle {st.name!r}: cannot resume at t = {t_r:.1f} s (no sample there)")
            # continue exactly from the kept path's last sample (same pose as the decision state)
            st.x, st.y, st.th = float(st.prefix.x_m[-1]), float(st.prefix.y_m[-1]), float(st.prefix.heading_rad[-1])
            st.t, st.level = float(st.prefix.end_t_s), lev_r
            st.ct, st.cx, st.cy = [st.prefix.t_s], [st.prefix.x_m], [st.prefix.y_m]
            ts = np.arange(tr.start_t_s, t_r, 0.5 * grid.radius_m / st.setup.vehicle.speed_m_s)
            fx, fy = tr.position_at(np.append(ts, t_r))
            _, ci = grid.seen_by_disk(fx, fy, st.setup.seen_radius_m)
            seen[ci] = True
            continue
        kept = fixed.get(st.name)
        if kept is None:
            continue
        tr = kept
        st.done = True
        st.final = tr
        st.ct, st.cx, st.cy = [tr.t_s], [tr.x_m], [tr.y_m]
        v = st.setup.vehicle
        # the planner's own seen rule along the fixed path, sampled at most half a cell apart
        ts = np.arange(tr.start_t_s, tr.end_t_s, 0.5 * grid.radius_m / v.speed_m_s)
        fx, fy = tr.position_at(np.append(ts, tr.end_t_s))
        _, ci = grid.seen_by_disk(fx, fy, st.setup.seen_radius_m)
        seen[ci] = True
    ctx.states = states
    diag: dict = {"stages": 0, "ip_solves": 0, "ip_enumerated": 0, "separable_stages": 0,
                  "ip_solve_s": [], "ip_sizes": [],
                  "cell_radius_m": r, "cells": grid.n, "degraded": False,
                  "safety_margins": {"separation_m": round(ctx.sep_need_m - problem.d_safe_m, 3),
                                     "no_fly_m": {st.name: round(st.setup.no_fly_margin_m, 3) for st in states}},
                  "vehicles": {st.name: {"step_s": st.setup.prims.step_s, "hold_s": st.setup.prims.hold_s,
                                         "transition_s": st.setup.prims.transition_s,
                                         "max_planning_curvature_1_m": float(st.setup.prims.levels_1_m[-1]),
                                         "horizon_steps": st.setup.horizon} for st in states}}
    total_w = float(grid.weight_m2.sum())
    cov_t: list[float] = [0.0]
    cov_f: list[float] = [float(grid.weight_m2[seen].sum()) / total_w]
    n_est = sum(max(1, math.ceil(st.setup.vehicle.task_s / st.setup.prims.step_s)) for st in states)
    stage = 0
    while True:
        active = [st for st in states if not st.done]
        if not active:
            break
        t_now = min(st.t for st in active)
        ctx.states_done = {st.name: st.done for st in states}
        deciders = [st for st in active if st.t <= t_now + 1e-6]
        elapsed = time.perf_counter() - t_start
        late = elapsed > budget
        if late and not diag["degraded"]:
            diag["degraded"] = True
            diag["degraded_at_stage"] = stage
        trees: list[SequenceTree] = []
        tstates: list[VehicleState] = []
        for st in deciders:
            others = [o for o in states if o is not st]
            if late:
                st.setup = shorter_horizon(st.setup)
            tree = expand(ctx, st, seen, others, ctx.value_for(st, states))
            if tree is None:
                fly_final_approach(ctx, st)
                mark_final(st, seen, grid)
                continue
            trees.append(tree)
            tstates.append(st)
        if trees:
            left = max(0.05, budget - (time.perf_counter() - t_start))
            values = [ctx.value_for(st, states) for st in tstates]
            ip_s = min(left, max(1.0, 0.1 * budget))
            picks = solve_stage(ctx, trees, tstates, values, time_limit_s=ip_s if math.isfinite(ip_s) else None,
                                diag=diag)
            for st, tree, k in zip(tstates, trees, picks, strict=True):
                commit_steps(st, tree, k, s.rhc.execute_steps, seen, grid)
        stage += 1
        frac = float(grid.weight_m2[seen].sum()) / total_w
        cov_t.append(t_now)
        cov_f.append(frac)
        if progress is not None:
            progress(stage, max(n_est, stage), frac, budget - (time.perf_counter() - t_start))
    diag["stages"] = stage
    trajs = tuple(fixed[st.name] if st.name in fixed else trajectory_of(st) for st in states)
    runtime = time.perf_counter() - t_start
    status = PlanStatus.TIMEOUT if diag["degraded"] else PlanStatus.EXACT
    diag["exit_error"] = {}
    for tr in trajs:
        ex = problem.vehicle(tr.vehicle).exit
        d = math.hypot(tr.x_m[-1] - ex.x_m, tr.y_m[-1] - ex.y_m)
        dt = tr.end_t_s - ex.t_s
        diag["exit_error"][tr.vehicle] = {"distance_m": round(d, 1), "time_s": round(dt, 1)}
        if d > ex.distance_tolerance_m or abs(dt) > ex.time_tolerance_s:
            status = PlanStatus.APPROXIMATE
    diag["planner_cell_coverage"] = cov_f[-1]
    diag["decision_states"] = {st.name: [[float(a) for a in d[:4]] + [int(d[4])] for d in st.decisions]
                               for st in states}
    for st in states:  # a resumed vehicle keeps its earlier decisions
        if st.name in resume:
            diag["decision_states"][st.name] = [list(d) for d in resume[st.name][1]] + diag["decision_states"][st.name]
    # constraint margins from the independent evaluator (positive = satisfied)
    ev = evaluate(problem, trajs)
    diag["margins"] = {c.name: {"ok": c.ok, "margin": (None if not math.isfinite(c.margin) else round(c.margin, 3)),
                                "unit": c.unit} for c in ev.checks}
    diag["exact_coverage"] = round(ev.coverage_fraction, 5)
    if not ev.all_ok:
        status = PlanStatus.APPROXIMATE
    diag["ip_solve_s_total"] = round(float(sum(diag["ip_solve_s"])), 3)
    return Plan(method="tic3", status=status, trajectories=trajs, settings=s, runtime_s=runtime,
                coverage_t_s=np.asarray(cov_t), coverage_fraction=np.asarray(cov_f),
                diagnostics=PlanDiagnostics.from_dict(diag))


def mark_final(st: VehicleState, seen: NDArray[np.bool_], grid: HexGrid) -> None:
    if st.final is None:
        return
    tr = st.final
    _, ci = grid.seen_by_disk(tr.x_m, tr.y_m, st.setup.seen_radius_m)
    seen[ci] = True
    st.ct.append(tr.t_s)
    st.cx.append(tr.x_m)
    st.cy.append(tr.y_m)
