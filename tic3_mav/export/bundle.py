"""The export stage: a Plan plus its Problem -> waypoints, missions and the waypoint-path evaluation.

``prepare_export(problem, plan, evaluation, *, firmware, tolerance_m) -> PlanExport`` is pure (no I/O);
the file writers in this package and :mod:`tic3_mav.export.folder` consume its result.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import shapely
from shapely.geometry import LineString, Polygon

from tic3_mav.errors import CapacityError
from tic3_mav.evaluate import Evaluation, evaluate
from tic3_mav.export.flown_timing import (
    commanded_speed_m_s,
    predict_flown,
    timing_speed_m_s,
    timing_warnings,
    with_commanded_speed,
)
from tic3_mav.export.flown_track import FLOWN_MARGIN_M, FlownTrackCheck, flown_track_check
from tic3_mav.mission import (
    ARDUPILOT_MAX_LOITER_TURNS_RADIUS_M,
    ARDUPLANE_MAX_ACCEPTANCE_M,
    Mission,
    fence_for_problem,
    flight_envelope,
    mission_capacity,
    to_mission,
)
from tic3_mav.problem import CameraFootprint, Problem, Vehicle, default_tolerance_m
from tic3_mav.trajectory import Plan, Trajectory, Waypoints
from tic3_mav.waypoints import (
    MAX_VERTEX_TURN_RAD,
    camera_triggers_between,
    camera_triggers_for_coverage,
    planned_loiters,
    to_corner_waypoints,
    to_waypoints,
    with_points_at,
)


def _extra(mission: Mission, key: str, default: float = 0.0) -> float:
    v = mission.extras.get(key, default)
    return float(v) if isinstance(v, int | float) else default


@dataclass(frozen=True, eq=False)
class VehicleExport:
    """One vehicle's planned trajectory, its waypoints and its mission."""

    vehicle: Vehicle
    trajectory: Trajectory
    waypoints: Waypoints
    mission: Mission

    @property
    def name(self) -> str:
        return self.vehicle.name

    def exit_error(self) -> dict[str, float]:
        """Distance (m) and time (s, + = late) of the trajectory's end from the exit state, and the waypoint
        path's estimated arrival time error (flying the legs at cruise speed, including any wait)."""
        v, tr = self.vehicle, self.trajectory
        d = math.hypot(tr.x_m[-1] - v.exit.x_m, tr.y_m[-1] - v.exit.y_m)
        dw = math.hypot(self.waypoints.x_m[-1] - v.exit.x_m, self.waypoints.y_m[-1] - v.exit.y_m)
        t_arrive = _extra(self.mission, "arrival_t_s", math.nan) + _extra(self.mission, "wait_at_exit_s")
        return {"trajectory_distance_m": d, "trajectory_time_s": tr.end_t_s - v.exit.t_s,
                "waypoints_distance_m": dw, "waypoints_time_s": t_arrive - v.exit.t_s}


@dataclass(frozen=True, eq=False)
class PlanExport:
    """Everything the plan folder is written from."""

    problem: Problem
    plan: Plan
    evaluation: Evaluation
    waypoint_evaluation: Evaluation
    vehicles: tuple[VehicleExport, ...]
    firmware: str
    altitude_frame: str
    tolerance_m: dict[str, float] = field(default_factory=dict)
    flown: tuple[FlownTrackCheck, ...] = ()
    """Each fixed wing's predicted flown track against the no-fly zones (:mod:`tic3_mav.export.flown_track`)."""

    @property
    def missions(self) -> list[Mission]:
        return [v.mission for v in self.vehicles]

    def vehicle(self, name: str) -> VehicleExport:
        for v in self.vehicles:
            if v.name == name:
                return v
        raise KeyError(name)

    @property
    def coverage_gap_points(self) -> float:
        """Trajectory coverage minus waypoint-path coverage, in percentage points."""
        return 100.0 * (self.evaluation.coverage_fraction - self.waypoint_evaluation.coverage_fraction)

    def waypoint_no_fly_ok(self) -> bool:
        """The waypoint legs and the predicted flown tracks (fixed wings' turns) keep out of every no-fly zone."""
        return self.waypoint_evaluation.check("no_fly").ok and self.flown_no_fly_ok()

    def flown_no_fly_ok(self) -> bool:
        return all(c.ok for c in self.flown)

    def warnings(self) -> list[str]:
        """Hazards of the missions that are not planner constraints: a return-to-launch (``end_action =
        "rtl"``) flies straight from the exit to home (the entry); through a no-fly zone that is a breach. An
        ArduPilot loiter wider than NAV_LOITER_TURNS stores (2550 m) is flown from waypoints (said here). A fixed
        wing's predicted flown track near a no-fly zone (:attr:`flown`). And multirotor missions flown open loop
        with ArduCopter's timing (:mod:`tic3_mav.export.flown_timing`): an exit missed by more than α_t, two
        same-altitude vehicles closer than d_safe."""
        out = timing_warnings(self.problem, [
            (ve.vehicle, predict_flown(ve.vehicle, ve.waypoints, commanded_speed_m_s(ve.mission)),
             float(ve.trajectory.end_t_s))
            for ve in self.vehicles if ve.vehicle.kind.value == "multirotor"])
        out += [f"{c.detail()}: its mission would take it there" for c in self.flown if not c.ok]
        for ve in self.vehicles:
            v = ve.vehicle
            if self.firmware == "ardupilot" and v.kind.value == "fixed_wing":
                wide = [lo for lo in planned_loiters(ve.trajectory)
                        if abs(lo.radius_m) > ARDUPILOT_MAX_LOITER_TURNS_RADIUS_M]
                if wide:
                    r, laps = max(abs(lo.radius_m) for lo in wide), sum(lo.turns for lo in wide)
                    out.append(f"{v.name}: {len(wide)} planned loiter(s) up to {r:,.0f} m radius, wider than "
                               f"ArduPilot's NAV_LOITER_TURNS stores ({ARDUPILOT_MAX_LOITER_TURNS_RADIUS_M:,.0f} m, "
                               f"AP_Mission): flown as waypoints around the planned circles ({laps} lap(s)) "
                               "instead of a loiter, so the planned radius and time are kept")
            if v.end_action != "rtl":
                continue
            leg = LineString([(ve.waypoints.x_m[-1], ve.waypoints.y_m[-1]), (v.entry.x_m, v.entry.y_m)])
            for z in self.problem.no_fly:
                inside = float(leg.intersection(z.polygon).length)
                if inside > 1e-6:
                    out.append(f"{v.name}: its return to launch flies straight from the exit to home and crosses "
                               f"the no-fly zone '{z.name}' ({inside:,.0f} m inside); choose another end_action "
                               "or an exit with a clear line home")
        return out

    def fence_summary(self) -> dict[str, Any]:
        """The fleet's geofence in numbers: polygon counts, how far (m) the inclusion polygon reaches beyond
        Ω's outline (grown to contain the planned flight) and how many of Ω's holes are fenced."""
        fence = self.vehicles[0].mission.fence if self.vehicles else ()
        frame, area = self.problem.frame, self.problem.area
        outer = Polygon(area.exterior)
        beyond = 0.0
        for f in fence:
            if f.inclusion and f.vertices_latlon:
                x, y = frame.to_local([p[0] for p in f.vertices_latlon], [p[1] for p in f.vertices_latlon])
                beyond = max(beyond, float(shapely.distance(outer, shapely.points(x, y)).max()))
        return {"inclusion_polygons": sum(1 for f in fence if f.inclusion),
                "exclusion_polygons": sum(1 for f in fence if not f.inclusion),
                "inclusion_beyond_area_m": beyond,
                "holes": len(area.interiors),
                "holes_fenced": len(fence) - sum(1 for f in fence if f.inclusion) - sum(
                    len(getattr(z.polygon, "geoms", [z.polygon])) for z in self.problem.no_fly)}

    def vehicle_rows(self) -> list[dict[str, Any]]:
        """Per-vehicle figures for tables and summary.json."""
        rows = []
        for ve in self.vehicles:
            v, tr, wp = ve.vehicle, ve.trajectory, ve.waypoints
            rows.append({
                "vehicle": v.name, "type": v.kind.value, "sysid": v.sysid,
                "waypoints": wp.count, "mission_items": len(ve.mission.items),
                "mission_capacity": mission_capacity(self.firmware, v.kind.value,
                                                     max_items=self.problem.mission.max_items),
                "launch": v.launch_mode, "launch_t_s": ve.mission.extras.get("launch_t_s"),
                "photos": wp.expected_photos() if wp.camera else None,
                "trigger_distance_m": wp.camera[0].distance_m if wp.camera else None,
                "gsd_cm_px": v.footprint.gsd_cm_px if isinstance(v.footprint, CameraFootprint) else None,
                "tolerance_m": wp.tolerance_m, "max_deviation_m": wp.max_deviation_m, "waypoint_style": wp.style,
                "no_fly_splits": wp.no_fly_splits,
                "flown_no_fly_distance_m": next((c.min_distance_m for c in self.flown if c.vehicle == v.name
                                                 and math.isfinite(c.min_distance_m)), None),
                "acceptance_radius_m": ve.mission.extras.get("acceptance_radius_m"),
                "trajectory_length_m": tr.length_m, "waypoint_path_length_m": wp.length_m,
                "flight_time_s": tr.duration_s,
                "waypoint_flight_time_s": wp.length_m / v.speed_m_s
                + _extra(ve.mission, "wait_at_exit_s"),
                "wait_at_exit_s": ve.mission.extras.get("wait_at_exit_s", 0.0),
                "coverage_trajectory": self.evaluation.per_vehicle_fraction.get(v.name),
                "coverage_waypoints": self.waypoint_evaluation.per_vehicle_fraction.get(v.name),
                "exit_error": ve.exit_error(),
            })
        return rows


def vehicle_tolerance_m(problem: Problem, vehicle: Vehicle,
                        tolerance_m: float | dict[str, float] | None = None) -> float:
    """The cross-track tolerance for one vehicle: the argument (one value, or per vehicle name), else the
    scenario's ``[mission] waypoint_tolerance``, else 2 % of the footprint radius."""
    if isinstance(tolerance_m, dict):
        tolerance_m = tolerance_m.get(vehicle.name)
    if tolerance_m is not None:
        return float(tolerance_m)
    return problem.mission.tolerance_m(vehicle)


def corner_clearance_m(problem: Problem, vehicle: Vehicle) -> float:
    """How near (m) a mission leg of a turn may come to a no-fly zone before the turn is flown from points of the
    planned path instead of its vertex (where the planned path keeps more; :func:`to_corner_waypoints`): the
    planner's no-fly margin, plus ρ for a fixed wing (it swings out of a turn at its minimum radius towards the
    vertex, which lies up to 0.41 ρ outside the arc: :mod:`tic3_mav.flown_track`)."""
    from tic3_mav.plan.safety import no_fly_margin_m

    m = no_fly_margin_m(problem, vehicle)
    return m + float(vehicle.turn_radius_m) if vehicle.kind.value == "fixed_wing" else m


def waypoints_for(vehicle: Vehicle, trajectory: Trajectory, *, tolerance_m: float,
                  no_fly: list[Polygon], firmware: str = "ardupilot", clearance_m: float = 0.0) -> Waypoints:
    """The waypoints an autopilot of this kind flies the planned path from: aircraft get the turn vertices
    (:func:`to_corner_waypoints`: ArduCopter/PX4 multirotors fly straight legs and turn at the vertex,
    ArduPlane/PX4 fixed wings start their turn at the vertex's acceptance radius; near a no-fly zone, within
    ``clearance_m``, points of the planned path where a vertex's legs would come closer than the path), surface
    vessels points of the path within the tolerance (:func:`to_waypoints`)."""
    if vehicle.kind.value == "fixed_wing":
        ardupilot = firmware == "ardupilot"
        return to_corner_waypoints(trajectory, tolerance_m=tolerance_m, no_fly=no_fly,
                                   max_acceptance_m=ARDUPLANE_MAX_ACCEPTANCE_M if ardupilot else None,
                                   hold_laps=True, clearance_m=clearance_m,
                                   max_loiter_radius_m=ARDUPILOT_MAX_LOITER_TURNS_RADIUS_M if ardupilot else None)
    if vehicle.kind.value == "multirotor":
        return to_corner_waypoints(trajectory, tolerance_m=tolerance_m, no_fly=no_fly, hold_laps=True,
                                   clearance_m=clearance_m)
    return to_waypoints(trajectory, tolerance_m=tolerance_m, no_fly=no_fly)


def trigger_distance_m(problem: Problem, vehicle: Vehicle) -> float | None:
    """Metres between photos of a camera vehicle: the along-track ground footprint (the image height: a
    landscape camera, image width across the track, as QGroundControl's Survey) times 1 - front overlap
    (``[mission] front_overlap``, default 0.75). None for a vehicle without a camera footprint."""
    fp = vehicle.footprint
    if not isinstance(fp, CameraFootprint):
        return None
    return fp.trigger_distance_m(problem.mission.front_overlap)


def with_camera_plan(problem: Problem, plan: Plan, vehicle: Vehicle, waypoints: Waypoints) -> Waypoints:
    """The waypoints with the camera plan of a camera vehicle: the planner's photo stretches when it gives them
    (``plan.diagnostics.mapping["vehicles"][name]["triggers"]``, ``[[t_on_s, t_off_s], ...]`` on the planned
    trajectory), else on over Ω and off on transits and at the exit (:func:`camera_triggers_for_coverage`)."""
    d = trigger_distance_m(problem, vehicle)
    if d is None or not d > 0:
        return waypoints
    mapping = plan.diagnostics.mapping
    mine = ((mapping or {}).get("vehicles") or {}).get(vehicle.name) if isinstance(mapping, dict) else None
    if isinstance(mine, dict) and mine.get("triggers"):
        dist = float(mine.get("trigger_distance_m") or mapping.get("trigger_distance_m") or d)  # type: ignore[union-attr]
        spans = [(float(a), float(b)) for a, b in mine["triggers"]]
        waypoints = with_points_at(waypoints, [t for span in spans for t in span])  # on and off on the lane
        return waypoints.with_camera(camera_triggers_between(waypoints, spans, distance_m=dist))
    return waypoints.with_camera(camera_triggers_for_coverage(waypoints, distance_m=d, area=problem.area,
                                                              footprint_radius_m=vehicle.footprint_radius_m))


#: Margin of :func:`estimate_mission_items` on its turn vertices (its lanes are the shortest a vehicle's share
#: of Ω allows; planned paths also bend around no-fly zones and each other). 1.25 before 2026-12-25: the paper
#: scenario's uav1 at work 2 then got a mission of 262 items against 239 expected (233 the plan before)
ESTIMATE_MARGIN = 1.5


def vertex_turn_rad(vehicle: Vehicle, firmware: str, *, tolerance_m: float | None = None) -> float:
    """The largest heading change one mission item stands for on a turn of the vehicle's turn radius ρ: a turn
    vertex covers at most 90° (:data:`tic3_mav.waypoints.MAX_VERTEX_TURN_RAD`), an ArduPlane vertex at most
    2·atan(255 m / ρ) (its acceptance radius ρ·tan(θ/2) is one byte); a surface vessel's path points (within the
    tolerance of the path) cover 2·acos(1 - tol / R) of an arc of radius R = max(ρ, footprint radius) (the gentle
    turns its receding-horizon plan makes)."""
    if vehicle.kind.value == "surface":
        tol = tolerance_m if tolerance_m is not None else default_tolerance_m(vehicle.footprint_radius_m)
        r = max(vehicle.turn_radius_m, vehicle.footprint_radius_m)
        return 2.0 * math.acos(max(-1.0, 1.0 - tol / r)) if tol < r else MAX_VERTEX_TURN_RAD
    if vehicle.kind.value == "fixed_wing" and firmware == "ardupilot":
        return min(MAX_VERTEX_TURN_RAD, 2.0 * math.atan(ARDUPLANE_MAX_ACCEPTANCE_M / vehicle.turn_radius_m))
    return MAX_VERTEX_TURN_RAD


#: Mission items per radian of a multirotor's receding-horizon turning (corner vertices: one per turn of up to
#: 90°, and its turns are short): measured 0.7-1.4 on missions/small_field.toml (tic3, tic3-paper, work 10).
MULTIROTOR_ITEMS_PER_RAD = 1.0


def estimate_mission_items(problem: Problem, vehicle: Vehicle, *, firmware: str | None = None,
                           mapping_lanes: int | None = None) -> int:
    """A planning-free, rather high estimate of a vehicle's mission size (for ``tic3 validate``; ``tic3 plan``
    prints the real count). A turn of θ takes ⌈θ / :func:`vertex_turn_rad`⌉ + 1 items.

    * mapping: ``mapping_lanes`` lanes (what the vehicle can fly of
      :func:`tic3_mav.plan.mapping.capacity.mapping_capacity`), each a run-in, two photo-run ends, a run-out,
      camera on and off, and a U-turn.
    * coverage, the most of:

      - lanes: the task's path v·T in lanes as long as the shorter of Ω's minimum rotated rectangle's short side
        and the short side of a 4:1 rectangle of the vehicle's share of Ω (its part of the fleet's sweep
        capacity; planned regions are no squares, and paths bend around no-fly zones), joined by U-turns (π of
        turning, πρ long), two quarter turns more for the transits from the entry and to the exit;
      - receding horizon (``tic3``, ``tic3-paper``; not fixed wings): turning all the time at its gentlest
        curvature level, radius R = max(ρ, planning_radius_factor·footprint radius): v·T / R radians, at
        :data:`MULTIROTOR_ITEMS_PER_RAD` for a multirotor, :func:`vertex_turn_rad` at R for a surface vessel;
      - ``tic3-paper``, fixed wings: its steps of δ (:func:`tic3_mav.plan.paper.paper_step_s`) each hold one
        curvature and make one transition: two turns of up to 90° per step;

      the turn items x :data:`ESTIMATE_MARGIN`.

    Plus home (ArduPilot), the entry / take-off, the speed change, the camera's on / off and the end action.
    Measured against ``tic3 plan --work 10`` of missions/*.toml (docs/missions.md): at least the real count
    for every vehicle and method, up to about 4x it (a lawnmower's multirotors)."""
    fw = firmware or problem.mission.firmware
    overhead = (1 if fw == "ardupilot" else 0) + 2 + (1 if vehicle.end_action != "none" else 0)
    if isinstance(vehicle.footprint, CameraFootprint):
        overhead += 2
    tol = problem.mission.tolerance_m(vehicle)
    dtheta = vertex_turn_rad(vehicle, fw, tolerance_m=tol)

    def turn(angle_rad: float) -> int:
        return math.ceil(angle_rad / dtheta - 1e-9) + 1

    if problem.planner.objective == "mapping" and mapping_lanes is not None:
        return overhead + mapping_lanes * (6 + turn(math.pi) - 2)
    kind, method = vehicle.kind.value, problem.planner.method
    path_m = vehicle.speed_m_s * vehicle.task_s
    rect = problem.area.minimum_rotated_rectangle
    xs, ys = rect.exterior.coords.xy
    short = min(math.hypot(xs[i + 1] - xs[i], ys[i + 1] - ys[i]) for i in range(2))
    share = vehicle.sweep_capacity_m2 / sum(v.sweep_capacity_m2 for v in problem.vehicles)
    lane_m = max(min(short, 0.5 * math.sqrt(share * problem.area_m2)), 1.0)
    uturns = math.ceil(path_m / (lane_m + math.pi * vehicle.turn_radius_m) - 1e-9)
    turns = [float(uturns * turn(math.pi) + 2 * turn(math.pi / 2))]
    if method != "lawnmower" and kind != "fixed_wing":
        r = max(vehicle.turn_radius_m, problem.planner.rhc.planning_radius_factor * vehicle.footprint_radius_m)
        per_rad = MULTIROTOR_ITEMS_PER_RAD if kind == "multirotor" else 1.0 / dtheta
        turns.append(path_m / r * per_rad)
    if method == "tic3-paper" and kind == "fixed_wing":
        from tic3_mav.plan.paper import paper_step_s

        turns.append(2.0 * math.ceil(vehicle.task_s / paper_step_s(problem) - 1e-9) * turn(math.pi / 2))
    return overhead + math.ceil(ESTIMATE_MARGIN * max(turns))


#: Each fitting step loosens the waypoint tolerance by this factor; the loosest tried is the footprint radius.
TOLERANCE_STEP = 1.5


def fit_waypoints(problem: Problem, plan: Plan, vehicle: Vehicle, trajectory: Trajectory, *, tolerance_m: float,
                  firmware: str, include_home: bool | None = None, clearance_m: float | None = None) -> Waypoints:
    """The vehicle's waypoints (with their camera plan) at ``tolerance_m``, loosened until its mission fits the
    autopilot's capacity (:func:`tic3_mav.mission.mission_capacity`, ``[mission] max_items``).

    Loosening drops first the vertices that stray least from the legs around them (Douglas-Peucker), i.e.
    where the simplification costs the least coverage; each step multiplies the tolerance by
    :data:`TOLERANCE_STEP`, up to the footprint radius. Raises :class:`CapacityError` (exit 1) naming the
    vehicle, the count and what to change when even that does not fit."""
    no_fly = [z.polygon for z in problem.no_fly]
    cap = mission_capacity(firmware, vehicle.kind.value, max_items=problem.mission.max_items)
    loosest = max(vehicle.footprint_radius_m, tolerance_m)
    tol = tolerance_m
    clear = corner_clearance_m(problem, vehicle) if clearance_m is None else clearance_m
    while True:
        wp = with_camera_plan(problem, plan, vehicle, waypoints_for(vehicle, trajectory, tolerance_m=tol,
                                                                    no_fly=no_fly, firmware=firmware,
                                                                    clearance_m=clear))
        n = len(to_mission(wp, vehicle, problem.frame, firmware=firmware,
                           altitude_frame=problem.mission.altitude_frame, include_home=include_home).items)
        if n <= cap:
            return wp
        if tol >= loosest:
            break
        tol = min(tol * TOLERANCE_STEP, loosest)
    where = "[mission] max_items" if problem.mission.max_items is not None else f"the {firmware} capacity"
    raise CapacityError(
        f"{vehicle.name}: its mission needs {n} items even with the waypoint tolerance loosened to {tol:,.1f} m "
        f"(the footprint radius), more than {where} of {cap} items; shorten its task (an earlier exit), plan it "
        "with fewer turns (--method lawnmower), or, if its autopilot stores more (ArduPilot on 32 KiB boards: "
        "1306), raise [mission] max_items")


def prepare_export(problem: Problem, plan: Plan, evaluation: Evaluation | None = None, *,
                   firmware: str | None = None, tolerance_m: float | dict[str, float] | None = None,
                   include_home: bool | None = None) -> PlanExport:
    """Waypoints (no leg through a no-fly zone), one mission per vehicle with the fleet's geofence (Ω grown to
    contain every planned path with its margin, no-fly zones excluded), and the exact evaluation of the
    waypoint paths. ``firmware`` defaults to the scenario's ``[mission]``."""
    fw = firmware or problem.mission.firmware
    alt_frame = problem.mission.altitude_frame
    if evaluation is None:
        evaluation = evaluate(problem, plan.trajectories)
    tols: dict[str, float] = {}
    legs: list[tuple[Vehicle, Trajectory, Waypoints]] = []
    flown: list[FlownTrackCheck] = []
    for tr in plan.trajectories:
        v = problem.vehicle(tr.vehicle)
        tol = vehicle_tolerance_m(problem, v, tolerance_m)
        wp = fit_waypoints(problem, plan, v, tr, tolerance_m=tol, firmware=fw, include_home=include_home)
        if v.kind.value == "fixed_wing" and problem.no_fly:
            wp, check = _keep_flown_clear(problem, plan, v, tr, wp, tolerance_m=tol, firmware=fw,
                                          include_home=include_home, alt_frame=alt_frame)
            flown.append(check)
        tols[v.name] = wp.tolerance_m
        legs.append((v, tr, wp))
    # One fence for the fleet, grown where the planned flight leaves Ω (else the autopilot aborts on a breach).
    fence = fence_for_problem(problem, envelopes=[flight_envelope(v, [tr.line(), wp.line()]) for v, tr, wp in legs])
    out: list[VehicleExport] = []
    for v, tr, wp in legs:
        mission = to_mission(wp, v, problem.frame, firmware=fw, altitude_frame=alt_frame, fence=fence,
                             include_home=include_home)
        if v.kind.value == "multirotor":  # the speed at which ArduCopter's flight keeps the planned arrival
            mission = with_commanded_speed(mission, timing_speed_m_s(v, wp, float(tr.end_t_s)))
        out.append(VehicleExport(v, tr, wp, mission))
    wp_eval = evaluate(problem, [ve.waypoints.as_trajectory() for ve in out], check_curvature=False)
    return PlanExport(problem, plan, evaluation, wp_eval, tuple(out), fw, alt_frame, tols, tuple(flown))


def _keep_flown_clear(problem: Problem, plan: Plan, v: Vehicle, tr: Trajectory, wp: Waypoints, *, tolerance_m: float,
                      firmware: str, include_home: bool | None, alt_frame: str) -> tuple[Waypoints, FlownTrackCheck]:
    """A fixed wing's waypoints whose predicted flown track keeps :data:`FLOWN_MARGIN_M` from every no-fly zone
    (:func:`flown_track_check`): when the first ones do not, the turns near the zones are flown from points of the
    planned path within a wider reach (every leg within 2ρ + the margin and the intrusion), the better of the two
    kept, with its check (the caller reports a check that still fails)."""
    def check_of(w: Waypoints) -> FlownTrackCheck:
        m = to_mission(w, v, problem.frame, firmware=firmware, altitude_frame=alt_frame, include_home=include_home)
        return flown_track_check(problem, v, w, m)

    check = check_of(wp)
    if check.ok:
        return wp, check
    wider = corner_clearance_m(problem, v) + v.turn_radius_m + FLOWN_MARGIN_M + max(0.0, -check.min_distance_m)
    try:
        wp2 = fit_waypoints(problem, plan, v, tr, tolerance_m=tolerance_m, firmware=firmware,
                            include_home=include_home, clearance_m=wider)
    except CapacityError:
        return wp, check
    check2 = check_of(wp2)
    return (wp2, check2) if check2.min_distance_m > check.min_distance_m else (wp, check)
