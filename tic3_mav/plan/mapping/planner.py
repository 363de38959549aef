"""The mapping planner: ``objective = "mapping"``: photogrammetric survey lanes for the fleet.

Stages (one module each): the ground to map (:func:`tic3_mav.overlap.mapping_target`: Ω without its holes and
without the no-fly zones' unmappable band) → boustrophedon cells with a lane heading per region
(:mod:`.regions`, :mod:`.cells`) → the fleet's shares of the cells (:mod:`.allocation`) → each vehicle's lanes
(:mod:`.lanes`) flown in boustrophedon order with Dubins turns, routes around no-fly zones and the exit on
time (:mod:`.routing`) → trajectories, checked with :func:`tic3_mav.evaluate.evaluate` (no-fly, same-altitude
separation, curvature, entry, exit within α_d/α_t). Allocations are tried best first until one keeps every
constraint; a vehicle that cannot finish its lanes on time is named in the diagnostics (status APPROXIMATE).

Deterministic: no randomness, and the candidates and their order follow from the problem; the clock only stops
the candidate loop when ``time_limit_s`` has passed (on a machine far slower than the few seconds a plan takes,
fewer candidates are flown). Frame: local metres; times in seconds from start.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from dataclasses import replace as dataclass_replace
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
from tic3_mav.plan.lawnmower.routes import planned_margins
from tic3_mav.plan.mapping.allocation import Allocation, allocate, geometry_key, order_lanes
from tic3_mav.plan.mapping.lanes import LaneGrid, Region, lane_grid, make_region
from tic3_mav.plan.mapping.regions import choose_regions
from tic3_mav.plan.mapping.routing import LaneRoute, RoutingError, route_lanes
from tic3_mav.plan.mapping.survey import SurveyGeometry, survey_geometry
from tic3_mav.problem import CameraFootprint, Problem, Vehicle, VehicleKind
from tic3_mav.trajectory import Plan, PlanDiagnostics, PlanStatus, Trajectory

METHOD = "mapping"
#: Allocations (vehicle orders) built into trajectories and checked, at most.
MAX_CANDIDATES = 8
#: Re-allocation rounds that take lanes back from a vehicle that came out late.
REBALANCE_ROUNDS = 3
#: Share of a multirotor's task time kept in reserve when the lanes are shared out: autopilots slow down at the
#: corners of a lawnmower (ArduCopter's waypoint navigation; the mock multirotors stop and turn on the spot,
#: about 1.4 s per corner), which a constant-speed Dubins plan does not see; an early multirotor waits at its
#: exit, which the autopilot times exactly.
MULTIROTOR_TIME_RESERVE = 0.05
#: Trajectory sample spacing (s) on straights (turns are sampled finer, by heading).
SAMPLE_DT_S = 2.0


@dataclass(frozen=True, eq=False)
class Candidate:
    """One allocation flown: its routes, trajectories and the exact evaluation."""

    allocation: Allocation
    routes: dict[str, LaneRoute]
    trajectories: tuple[Trajectory, ...]
    evaluation: Evaluation

    reserve_s: dict[str, float]
    parked_ok: bool = True  # separation also holds with finished vehicles parked at their last position

    @property
    def late(self) -> dict[str, float]:
        return {n: r.late_s for n, r in self.routes.items() if r.late_s > 0}

    def spare_s(self, problem: Problem) -> dict[str, float]:
        """Per vehicle: how long (s) before its exit time, less its reserve, it arrives (negative: short)."""
        return {n: problem.vehicle(n).exit.t_s - self.reserve_s.get(n, 0.0) - r.arrival_t_s
                for n, r in self.routes.items()}

    def rank(self, problem: Problem) -> tuple[int, int, float, float]:
        short = sum(max(0.0, -x) for x in self.spare_s(problem).values())
        ok = self.evaluation.all_ok and self.parked_ok
        return (0 if ok else 1, len(self.late), round(sum(self.late.values()), 3), round(short, 3))


class MappingPlanner:
    """The planner object ``plan()`` dispatches to for ``objective = "mapping"`` (see :func:`plan_mapping`)."""

    name = METHOD

    def plan(self, problem: Problem, *, time_limit_s: float, covered: BaseGeometry | None = None) -> Plan:
        return plan_mapping(problem, time_limit_s=time_limit_s, covered=covered)


def _obstacles(problem: Problem) -> dict[str, BaseGeometry]:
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


def _other_exits(problem: Problem) -> dict[str, BaseGeometry]:
    """Per vehicle: discs of radius d_safe + the separation margin around the exits of the other vehicles at its
    altitude (they wait there, or have landed, while it may still be flying), leaving out a disc that holds its
    own exit or entry."""
    sep, _ = planned_margins(problem)
    out: dict[str, BaseGeometry] = {}
    for v in problem.vehicles:
        mine = [shapely.Point(v.exit.x_m, v.exit.y_m), shapely.Point(v.entry.x_m, v.entry.y_m)]
        discs = [shapely.Point(o.exit.x_m, o.exit.y_m).buffer(problem.d_safe_m + sep, quad_segs=8)
                 for o in problem.vehicles if o.name != v.name and math.isclose(o.altitude_m, v.altitude_m)]
        discs = [d for d in discs if not any(d.covers(p) for p in mine)]
        out[v.name] = unary_union(discs) if discs else shapely.Polygon()
    return out


def check_constraints(problem: Problem, trajectories: tuple[Trajectory, ...]) -> Evaluation:
    """:func:`tic3_mav.evaluate.evaluate`'s constraint checks without its coverage (the swath unions cost most of
    the time and mapping does not use them): the same checks on a problem whose area is a point far away."""
    far = shapely.Point(-1e9, -1e9).buffer(1.0, quad_segs=1)
    return evaluate(dataclass_replace(problem, area=far), trajectories)


def parked_separation_ok(problem: Problem, trajectories: tuple[Trajectory, ...]) -> bool:
    """Same-altitude separation with every vehicle kept at its last position until the last one ends (a
    multirotor that has landed at its exit, a vessel at its mooring)."""
    from tic3_mav.evaluate import min_separation

    end = max(tr.end_t_s for tr in trajectories)
    longer = tuple(tr if tr.end_t_s >= end - 1e-9 else Trajectory(
        tr.vehicle, np.append(tr.t_s, end), np.append(tr.x_m, tr.x_m[-1]), np.append(tr.y_m, tr.y_m[-1]),
        np.append(tr.heading_rad, tr.heading_rad[-1]), np.append(tr.curvature_1_m, 0.0)) for tr in trajectories)
    sep, _ = min_separation(problem, longer)
    return sep is None or sep >= problem.d_safe_m - 1e-6


def _fly(problem: Problem, alloc: Allocation, obstacles: dict[str, BaseGeometry],
         reserve_s: dict[str, float], exits: dict[str, BaseGeometry]) -> Candidate | None:
    """The allocation flown: multirotors that would be early wait at their exit (the mission holds there, which
    the autopilot times exactly), others circle after their last lane; when waiting at the exits breaks the
    same-altitude separation, every vehicle circles after its last lane instead (in its own part of the survey)."""
    best: Candidate | None = None
    for hover in (True, False):
        routes: dict[str, LaneRoute] = {}
        lanes = {share.vehicle: share.lanes for share in alloc.shares}
        for v in problem.vehicles:  # a vehicle without a camera has no lanes: it flies to its exit
            flown = order_lanes(v, lanes.get(v.name, ()), exact_turns=True)
            try:
                routes[v.name] = route_lanes(v, flown, obstacles[v.name],
                                             loiter=not (hover and v.kind == VehicleKind.MULTIROTOR),
                                             exit_obstacles=exits[v.name])
            except (RoutingError, ValueError):
                return best
        trajs = tuple(_trajectory(problem.vehicle(n), routes[n]) for n in (v.name for v in problem.vehicles))
        cand = Candidate(alloc, routes, trajs, check_constraints(problem, trajs), reserve_s,
                         parked_separation_ok(problem, trajs))
        if best is None or cand.rank(problem) < best.rank(problem):
            best = cand
        if (cand.evaluation.check("separation").ok and cand.parked_ok) or not any(
                v.kind == VehicleKind.MULTIROTOR for v in problem.vehicles):
            break
    return best


def plan_mapping(problem: Problem, *, time_limit_s: float, covered: BaseGeometry | None = None) -> Plan:
    """The mapping plan for every vehicle of ``problem`` (see the module docstring). ``covered`` is not used
    (mapping needs overlapping photos, not ground seen once); ``time_limit_s`` only stops a slow machine
    between candidates (the candidates and their order are fixed by the problem)."""
    t0 = time.perf_counter()
    if not problem.vehicles:
        raise PlanningError("the problem has no vehicles to plan for")
    if problem.planner.safety.keep_inside_area:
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
    heading = (None if problem.planner.mapping.lane_heading_deg is None
               else compass_deg_to_math_rad(problem.planner.mapping.lane_heading_deg))
    regions = _region_order(choose_regions(target, geoms[ref.name], heading_rad=heading,
                                           crosshatch=problem.planner.mapping.crosshatch), problem)
    regions = tuple(make_region(i, r.ground, r.heading_rad) for i, r in enumerate(regions))
    obstacles = _obstacles(problem)
    exits = _other_exits(problem)
    lane_obstacles = unary_union(list(obstacles.values())) if obstacles else None
    grids: dict[tuple[float, float, float, float], dict[int, LaneGrid]] = {}
    for v in cams:
        key = geometry_key(geoms[v.name])
        if key not in grids:
            grids[key] = {r.index: lane_grid(r, geoms[v.name], obstacles=lane_obstacles) for r in regions}

    reserve = {v.name: MULTIROTOR_TIME_RESERVE * v.task_s if v.kind == VehicleKind.MULTIROTOR else 0.0 for v in cams}
    budget = {v.name: v.task_s - reserve[v.name] for v in cams}
    best: Candidate | None = None
    tried = 0
    for _ in range(REBALANCE_ROUNDS + 1):
        allocs = allocate(cams, geoms, regions, grids, budget_s=budget)
        round_best: Candidate | None = None
        for alloc in allocs[:MAX_CANDIDATES]:
            if tried and time.perf_counter() - t0 > time_limit_s:
                break
            cand = _fly(problem, alloc, obstacles, reserve, exits)
            tried += 1
            if cand is None:
                continue
            if round_best is None or cand.rank(problem) < round_best.rank(problem):
                round_best = cand
            if cand.rank(problem) == (0, 0, 0.0, 0.0):
                break
        improved = round_best is not None and (best is None or round_best.rank(problem) < best.rank(problem))
        if improved:
            best = round_best
        if best is None or not improved:
            break  # (a re-allocation that does not help ends the rounds)
        spare = {n: x for n, x in best.spare_s(problem).items() if n in budget}
        short = {n: -x for n, x in spare.items() if x < 0}
        if not short or not any(x > 30.0 for x in spare.values()):
            break  # on time with the reserves, or nobody has time to spare (then a late vehicle says so)
        for n, need in short.items():  # take lanes back from the vehicles short of time, and try again
            budget[n] = max(0.2 * problem.vehicle(n).task_s, budget[n] - 1.2 * need)
    if best is None:
        return Plan(METHOD, PlanStatus.INFEASIBLE, (), problem.planner, time.perf_counter() - t0,
                    diagnostics=PlanDiagnostics(
                        reason="no clear route through the lanes for some vehicle (no-fly zones)"))
    best = Candidate(best.allocation, best.routes, best.trajectories, evaluate(problem, best.trajectories),
                     best.reserve_s, best.parked_ok)
    diag = _diagnostics(problem, best, regions, grids, geoms, target, band, tried)
    ok = best.evaluation.all_ok and not best.late
    return Plan(METHOD, PlanStatus.EXACT if ok else PlanStatus.APPROXIMATE, best.trajectories, problem.planner,
                time.perf_counter() - t0, diagnostics=PlanDiagnostics.from_dict(diag))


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
