"""The mapping planner: ``objective = "mapping"``: photogrammetric survey lanes for the fleet.

Stages (one module each): the ground to map (:func:`tic3_mav.overlap.mapping_target`: Ω without its holes and
without the no-fly zones' unmappable band) → boustrophedon cells with a lane heading per region
(:mod:`.regions`, :mod:`.cells`) → the fleet's shares of the cells (:mod:`.allocation`) → each vehicle's lanes
(:mod:`.lanes`) flown in boustrophedon order with Dubins turns, routes around no-fly zones and the exit on
time (:mod:`.routing`) → trajectories, checked with :func:`tic3_mav.evaluate.evaluate` (no-fly, same-altitude
separation, curvature, entry, exit within α_d/α_t). Allocations are tried best first until one keeps every
constraint; a vehicle that cannot finish its lanes on time is named in the diagnostics (status APPROXIMATE).

Deterministic (no randomness, no clock in the decisions). Frame: local metres; times in seconds from start.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry
from shapely.ops import unary_union

from tic3_mav.errors import PlanningError
from tic3_mav.evaluate import Evaluation, evaluate
from tic3_mav.geo import compass_deg_to_math_rad, math_rad_to_compass_deg
from tic3_mav.overlap import mapping_band_m, mapping_target
from tic3_mav.plan.dubins import route_to_trajectory
from tic3_mav.plan.mapping.allocation import Allocation, allocate, geometry_key, order_lanes
from tic3_mav.plan.mapping.lanes import LaneGrid, Region, lane_grid, make_region
from tic3_mav.plan.mapping.regions import choose_regions
from tic3_mav.plan.mapping.routing import LaneRoute, RoutingError, route_lanes
from tic3_mav.plan.mapping.survey import SurveyGeometry, survey_geometry
from tic3_mav.plan.types import Plan, PlanStatus, Trajectory
from tic3_mav.problem import CameraFootprint, Problem, Vehicle, VehicleKind

METHOD = "mapping"
#: Allocations (vehicle orders) built into trajectories and checked, at most.
MAX_CANDIDATES = 8
#: Re-allocation rounds that take lanes back from a vehicle that came out late.
REBALANCE_ROUNDS = 3
#: Trajectory sample spacing (s) on straights (turns are sampled finer, by heading).
SAMPLE_DT_S = 2.0


@dataclass(frozen=True, eq=False)
class Candidate:
    """One allocation flown: its routes, trajectories and the exact evaluation."""

    allocation: Allocation
    routes: dict[str, LaneRoute]
    trajectories: tuple[Trajectory, ...]
    evaluation: Evaluation

    @property
    def late(self) -> dict[str, float]:
        return {n: r.late_s for n, r in self.routes.items() if r.late_s > 0}

    def rank(self) -> tuple[int, int, float]:
        return (0 if self.evaluation.all_ok else 1, len(self.late), sum(self.late.values()))


class MappingPlanner:
    """The planner object ``plan()`` dispatches to for ``objective = "mapping"`` (see :func:`plan_mapping`)."""

    name = METHOD

    def plan(self, problem: Problem, *, time_limit_s: float, covered: BaseGeometry | None = None) -> Plan:
        return plan_mapping(problem, time_limit_s=time_limit_s, covered=covered)


def _obstacles(problem: Problem) -> dict[str, BaseGeometry]:
    from tic3_mav.plan.lawnmower import planned_margins

    _, margins = planned_margins(problem)
    out = {}
    for v in problem.vehicles:
        parts = [z.polygon.buffer(margins[v.name], join_style="mitre") if margins[v.name] > 0 else z.polygon
                 for z in problem.no_fly]
        obs = unary_union(parts) if parts else shapely.Polygon()
        shapely.prepare(obs)
        out[v.name] = obs
    return out


def _region_order(regions: tuple[Region, ...], problem: Problem) -> tuple[Region, ...]:
    """Regions chained nearest first from the fleet's mean entry: neighbours stay neighbours in the sweep."""
    if len(regions) <= 1:
        return regions
    here = shapely.Point(float(np.mean([v.entry.x_m for v in problem.vehicles])),
                         float(np.mean([v.entry.y_m for v in problem.vehicles])))
    left = list(regions)
    out = []
    while left:
        k = min(range(len(left)), key=lambda i: (left[i].ground.distance(here), left[i].index))
        r = left.pop(k)
        out.append(r)
        here = r.ground.centroid
    return tuple(out)


def _trajectory(v: Vehicle, r: LaneRoute) -> Trajectory:
    tr = route_to_trajectory(v.name, r.route, speed_m_s=v.speed_m_s, t0_s=v.entry.t_s, dt_s=SAMPLE_DT_S)
    if v.kind == VehicleKind.MULTIROTOR and tr.end_t_s < v.exit.t_s - 0.5:
        # a multirotor waits at its exit (the mission holds there: NAV_WAYPOINT param1)
        return Trajectory(v.name, np.append(tr.t_s, v.exit.t_s), np.append(tr.x_m, tr.x_m[-1]),
                          np.append(tr.y_m, tr.y_m[-1]), np.append(tr.heading_rad, tr.heading_rad[-1]),
                          np.append(tr.curvature_1_m, 0.0))
    return tr


def _fly(problem: Problem, alloc: Allocation, obstacles: dict[str, BaseGeometry]) -> Candidate | None:
    routes: dict[str, LaneRoute] = {}
    lanes = {share.vehicle: share.lanes for share in alloc.shares}
    for v in problem.vehicles:  # a vehicle without a camera has no lanes: it flies to its exit
        flown = order_lanes(v, lanes.get(v.name, ()), exact_turns=True)
        try:
            routes[v.name] = route_lanes(v, flown, obstacles[v.name], loiter=True)
        except (RoutingError, ValueError):
            return None
    trajs = tuple(_trajectory(problem.vehicle(n), routes[n]) for n in (v.name for v in problem.vehicles))
    return Candidate(alloc, routes, trajs, evaluate(problem, trajs))


def plan_mapping(problem: Problem, *, time_limit_s: float, covered: BaseGeometry | None = None) -> Plan:
    """The mapping plan for every vehicle of ``problem`` (see the module docstring). ``covered`` is not used
    (mapping needs overlapping photos, not ground seen once); ``time_limit_s`` only stops a slow machine
    between candidates (the candidates and their order are fixed by the problem)."""
    t0 = time.perf_counter()
    if not problem.vehicles:
        raise PlanningError("the problem has no vehicles to plan for")
    if problem.planner.keep_inside_area:
        raise PlanningError("objective = \"mapping\" turns outside the area (run-in, run-out, turns beyond its edge); "
                            "it cannot keep inside it: set [planner] keep_inside_area = false")
    cams = tuple(v for v in problem.vehicles if isinstance(v.footprint, CameraFootprint))
    if not cams:
        raise PlanningError("objective = \"mapping\" needs at least one vehicle with a camera footprint")
    geoms = {v.name: survey_geometry(problem, v) for v in cams}
    band = mapping_band_m(problem)
    target = mapping_target(problem, band_m=band)
    if target.is_empty:
        raise PlanningError("nothing to map: the no-fly zones and their unmappable band cover the whole area")
    ref = max(cams, key=lambda v: v.speed_m_s * v.task_s * geoms[v.name].spacing_m)
    heading = (None if problem.planner.lane_heading_deg is None
               else compass_deg_to_math_rad(problem.planner.lane_heading_deg))
    regions = _region_order(choose_regions(target, geoms[ref.name], heading_rad=heading,
                                           crosshatch=problem.planner.crosshatch), problem)
    regions = tuple(make_region(i, r.ground, r.heading_rad) for i, r in enumerate(regions))
    obstacles = _obstacles(problem)
    lane_obstacles = unary_union(list(obstacles.values())) if obstacles else None
    grids: dict[tuple[float, float, float, float], dict[int, LaneGrid]] = {}
    for v in cams:
        key = geometry_key(geoms[v.name])
        if key not in grids:
            grids[key] = {r.index: lane_grid(r, geoms[v.name], obstacles=lane_obstacles) for r in regions}

    budget = {v.name: v.task_s for v in cams}
    best: Candidate | None = None
    tried = 0
    for _ in range(REBALANCE_ROUNDS + 1):
        allocs = allocate(cams, geoms, regions, grids, budget_s=budget)
        round_best: Candidate | None = None
        for alloc in allocs[:MAX_CANDIDATES]:
            if tried and time.perf_counter() - t0 > time_limit_s:
                break
            cand = _fly(problem, alloc, obstacles)
            tried += 1
            if cand is None:
                continue
            if round_best is None or cand.rank() < round_best.rank():
                round_best = cand
            if cand.rank() == (0, 0, 0.0):
                break
        if round_best is not None and (best is None or round_best.rank() < best.rank()):
            best = round_best
        if best is None or not best.late:
            break
        if all(best.allocation.time_share.get(v.name, 0.0) > 0.97 or v.name in best.late for v in cams):
            break  # nobody has time to spare: the fleet lacks the capacity, say so
        for n, late in best.late.items():  # take lanes back from the late vehicles, and try again
            budget[n] = max(0.2 * problem.vehicle(n).task_s, budget[n] - 1.2 * late)
    if best is None:
        return Plan(METHOD, PlanStatus.INFEASIBLE, (), problem.planner, time.perf_counter() - t0,
                    diagnostics={"reason": "no clear route through the lanes for some vehicle (no-fly zones)"})
    diag = _diagnostics(problem, best, regions, grids, geoms, target, band, tried)
    ok = best.evaluation.all_ok and not best.late
    return Plan(METHOD, PlanStatus.EXACT if ok else PlanStatus.APPROXIMATE, best.trajectories, problem.planner,
                time.perf_counter() - t0, diagnostics=diag)


def _diagnostics(problem: Problem, best: Candidate, regions: tuple[Region, ...],
                 grids: dict[tuple[float, float, float, float], dict[int, LaneGrid]],
                 geoms: dict[str, SurveyGeometry], target: BaseGeometry, band: float, tried: int) -> dict[str, Any]:
    vehicles: dict[str, Any] = {}
    problems = []
    for v in problem.vehicles:
        r, g = best.routes[v.name], geoms.get(v.name)
        if g is None:
            vehicles[v.name] = {"lanes": 0, "photos_expected": 0, "lane_km": 0.0, "no_camera": True,
                                "flight_km": r.route.length_m / 1000.0, "late_s": r.late_s,
                                "can_finish": r.late_s <= 0, "triggers": []}
            continue
        lanes = [fl.lane for fl in r.lanes]
        windows = r.trigger_times_s(t0_s=v.entry.t_s, speed_m_s=v.speed_m_s)
        stations = [fl.lane.stations(forward=fl.forward) for fl in r.lanes]
        vehicles[v.name] = {
            "lanes": len(lanes), "photos_expected": sum(ln.photos for ln in lanes),
            "lane_km": sum(ln.photo_run_m for ln in lanes) / 1000.0,
            "flight_km": r.route.length_m / 1000.0, "loiter_km": r.loiter_m / 1000.0,
            "arrival_t_s": r.arrival_t_s, "late_s": r.late_s, "can_finish": r.late_s <= 0,
            "time_share_estimate": best.allocation.time_share.get(v.name),
            "spacing_m": g.spacing_m, "trigger_distance_m": g.trigger_m, "gsd_cm_px": g.gsd_cm_px,
            "footprint_m": [g.width_m, g.height_m], "turnaround_m": g.turnaround_m,
            "triggers": [[a, b] for a, b in windows],
            "trigger_points": [[s[1][0], s[1][1], s[2][0], s[2][1]] for s in stations],
            "lane_headings_deg": [math_rad_to_compass_deg(fl.lane.direction_rad(forward=fl.forward))
                                  for fl in r.lanes],
            "cells": len({(ln.region, ln.cell) for ln in lanes}),
        }
        if r.late_s > 0:
            problems.append(f"{v.name} cannot finish its {len(lanes)} lanes in its task time: it would reach its exit "
                            f"{r.late_s / 60:,.1f} min after the exit window closes (flight "
                            f"{r.route.length_m / 1000:,.1f} km at {v.speed_m_s:g} m/s in {v.task_s / 60:,.1f} min)")
    mapping = {
        "objective": "mapping", "side_overlap": problem.mission.side_overlap,
        "front_overlap": problem.mission.front_overlap, "no_fly_band_m": band,
        "target_km2": float(target.area) / 1e6,
        "regions": [{"heading_deg": math_rad_to_compass_deg(r.heading_rad) % 180.0,
                     "area_km2": float(r.ground.area) / 1e6,
                     "cells": {str(k): gr[r.index].cells for k, gr in enumerate(grids.values())}} for r in regions],
        "order": list(best.allocation.order), "candidates_flown": tried,
        "vehicles": vehicles, "problems": problems,
    }
    return {"mapping": mapping, "checks": {c.name: c.ok for c in best.evaluation.checks},
            "reason": "; ".join(problems) if problems else ""}
