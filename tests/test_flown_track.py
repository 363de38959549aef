"""The flown track of fixed-wing missions (tic3_mav/flown_track.py, export/flown_track.py): the turns a plane flies
from its corner waypoints, checked against the no-fly zones before a mission is written or sent."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, box

from tests.conftest import MINIMAL_SCENARIO
from tic3_mav.flown_track import predict_corner_track
from tic3_mav.mission import corner_acceptance_m, to_mission
from tic3_mav.plan.dubins import Route, Segment, route_to_trajectory
from tic3_mav.trajectory import Plan, PlanStatus, Trajectory
from tic3_mav.waypoints import to_corner_waypoints

FIXTURE = Path(__file__).parent / "fixtures" / "flown_track" / "replan_2opt_a.json"


def _signed_distance(zone, x, y) -> float:
    d = shapely.distance(zone.boundary, shapely.points(x, y))
    return float(np.min(np.where(shapely.contains_xy(zone, x, y), -d, d)))


@pytest.fixture(scope="module")
def replan_case(tmp_path_factory):
    """The re-plan of vehicle a that flew 25.7 m into 'tower' (fixture's "about"): its problem and plan."""
    from dataclasses import replace

    from tic3_mav.fly.replan import StartState, replan_problem
    from tic3_mav.scenario import load_scenario

    d = tmp_path_factory.mktemp("flown")
    (d / "mini.toml").write_text(MINIMAL_SCENARIO, encoding="utf-8")
    s = load_scenario(d / "mini.toml")
    doc = json.loads(FIXTURE.read_text())
    start = StartState(**doc["start"])
    problem = replan_problem(s.problem, {"a": start})
    # planned (fba44ad) with the scenario's 50 m turn radius at 22.9 m/s; re-plans now use the bank-limited radius
    # at that speed (fly.replan.turn_radius_at_m, 65 m), so the vehicle is set back to what the plan was made for
    problem = replace(problem, vehicles=tuple(replace(v, turn_radius_m=50.0) if v.name == "a" else v
                                              for v in problem.vehicles))
    tr = Trajectory("a", *(np.asarray(doc[k], dtype=float) for k in ("t_s", "x_m", "y_m", "heading_rad",
                                                                      "curvature_1_m")))
    plan = Plan("test", PlanStatus.EXACT, (tr,), problem.planner, 0.0, np.array([0.0]), np.array([0.0]))
    return problem, plan


def _fly_mock(problem, mission) -> tuple[np.ndarray, np.ndarray]:
    """The test range's mock plane flying ``mission`` from its entry (local metres of the problem)."""
    from sim.vehicle import VehicleModel
    from tic3_mav.fly.specs import spec_from

    mdl = VehicleModel(spec_from(mission, problem.vehicle(mission.vehicle), problem))
    mdl.set_mission(mission.items)
    assert mdl.start_mission()
    xs, ys = [], []
    while not mdl.mission_complete and len(xs) < 20_000:
        mdl.step(0.05)
        xs.append(mdl.state.x_m)
        ys.append(mdl.state.y_m)
    lat, lon = mdl.frame.to_wgs84(np.array(xs), np.array(ys))
    return problem.frame.to_local(lat, lon)


def test_the_re_plan_that_flew_into_a_zone_now_gets_a_mission_that_keeps_out(replan_case) -> None:
    """The planned path keeps 16.5 m from 'tower'; the corner mission made from it before (turn vertices 0.41 ρ
    outside their arcs, 6 m from the zone) was flown into it by the mock plane. prepare_export now replaces the
    vertices near the zone by points of the planned path: the mock flies it > 10 m clear, and the predicted flown
    track says so."""
    from tic3_mav.export.bundle import prepare_export

    problem, plan = replan_case
    zone = problem.no_fly[0].polygon
    tr = plan.trajectories[0]
    v = problem.vehicle("a")
    assert zone.distance(tr.line()) > 15.0
    # what the exporter made before: the vertices alone (no clearance rule) — flown into the zone
    old = to_corner_waypoints(tr, tolerance_m=problem.mission.tolerance_m(v), no_fly=[zone], max_acceptance_m=255.0,
                              hold_laps=True)
    old_mission = to_mission(old, v, problem.frame)
    assert _signed_distance(zone, *_fly_mock(problem, old_mission)) < 0.0
    export = prepare_export(problem, plan)
    ve = export.vehicle("a")
    flown = _signed_distance(zone, *_fly_mock(problem, ve.mission))
    assert flown > 10.0
    (check,) = export.flown
    assert check.ok and check.zone == "tower" and check.min_distance_m == pytest.approx(flown, abs=3.0)
    assert export.waypoint_no_fly_ok() and not any("flown track" in w for w in export.warnings())
    assert export.vehicle_rows()[0]["flown_no_fly_distance_m"] == pytest.approx(check.min_distance_m)


def test_the_predicted_track_is_the_mock_planes(replan_case) -> None:
    """predict_corner_track flies the mock plane's lateral law: on the old corner mission (swinging into the zone)
    both tracks agree within 3.5 m everywhere."""
    problem, plan = replan_case
    zone = problem.no_fly[0].polygon
    v = problem.vehicle("a")
    wp = to_corner_waypoints(plan.trajectories[0], tolerance_m=problem.mission.tolerance_m(v), no_fly=[zone],
                             max_acceptance_m=255.0, hold_laps=True)
    m = to_mission(wp, v, problem.frame)
    acc = [min(math.trunc(it.param2), 255) for it in m.items[1:] if it.command == 16]
    px, py = predict_corner_track(wp.x_m, wp.y_m, acc, turn_radius_m=v.turn_radius_m, speed_m_s=m.cruise_speed_m_s)
    fx, fy = _fly_mock(problem, m)
    assert LineString(np.column_stack([px, py])).hausdorff_distance(LineString(np.column_stack([fx, fy]))) < 3.5
    assert _signed_distance(zone, px, py) < 0.0


def _loop_beside(gap_m: float, rho: float = 50.0) -> Trajectory:
    """150 m heading south-west, then 1¼ left circles of radius ρ whose westmost point is ``gap_m`` east of x = 1100
    (the zone's edge), then 200 m south-east: the turn vertex of the quarter from SW to SE lies 0.41 ρ west of the
    arc, towards the zone."""
    h0 = -3 * math.pi / 4
    cx, cy = 1100 + gap_m + rho, 500.0
    sx, sy = cx - rho * math.cos(h0 + math.pi / 2), cy - rho * math.sin(h0 + math.pi / 2)
    x0, y0 = sx - 150 * math.cos(h0), sy - 150 * math.sin(h0)
    segs = (Segment(0.0, 150.0), Segment(1 / rho, 2.5 * math.pi * rho), Segment(0.0, 200.0))
    return route_to_trajectory("a", Route((x0, y0, h0), segs), speed_m_s=20.0, t0_s=0.0, dt_s=0.5)


def test_corner_legs_near_a_zone_keep_the_planned_paths_clearance() -> None:
    zone = box(900, 400, 1100, 600)
    tr = _loop_beside(25.0)
    assert zone.distance(tr.line()) == pytest.approx(25.0, abs=0.1)
    plain = to_corner_waypoints(tr, tolerance_m=1.2, no_fly=[zone])
    assert zone.distance(plain.line()) < 5.0  # the vertex, 20.7 m outside the arc
    kept = to_corner_waypoints(tr, tolerance_m=1.2, no_fly=[zone], clearance_m=57.0)
    assert zone.distance(kept.line()) >= 25.0 - 1.2
    assert kept.count > plain.count
    far = to_corner_waypoints(_loop_beside(200.0), tolerance_m=1.2, no_fly=[zone], clearance_m=57.0)
    assert far.count == to_corner_waypoints(_loop_beside(200.0), tolerance_m=1.2, no_fly=[zone]).count
    acc = corner_acceptance_m(kept.acceptance_m, 40.0, list(kept.leg_lengths_m), firmware="ardupilot")
    px, py = predict_corner_track(kept.x_m, kept.y_m, acc, turn_radius_m=50.0, speed_m_s=20.0)
    assert _signed_distance(zone, px, py) > 20.0


def test_a_plan_whose_flown_turns_enter_a_zone_is_reported_and_fails_the_command(replan_case) -> None:
    """When even points of the planned path cannot keep the flown track out (here the plane's turns are
    tighter on paper than it flies: the mission is flown at 1.6x the planned turn radius), the export says so:
    a failing flown check naming vehicle and zone, a warning, and waypoint_no_fly_ok() False (tic3 plan exits 1;
    a re-plan keeps the current missions)."""
    from dataclasses import replace

    from tic3_mav.export.bundle import prepare_export

    problem, plan = replan_case
    wide = replace(problem, vehicles=tuple(replace(v, turn_radius_m=80.0) if v.name == "a" else v
                                           for v in problem.vehicles))
    export = prepare_export(wide, plan)
    (check,) = export.flown
    assert not check.ok and check.zone == "tower"
    assert not export.waypoint_no_fly_ok()
    assert any(w.startswith("a: the predicted flown track") and "'tower'" in w for w in export.warnings())


def _wide_s_curve(rho: float = 2500.0, turns: int = 6) -> Trajectory:
    """A tic3-paper-like fixed wing (ρ 2.5 km, 111 m/s): 3 km straights joined by alternating 90° turns."""
    segs: list[Segment] = [Segment(0.0, 3000.0)]
    for k in range(turns):
        segs += [Segment((1 if k % 2 == 0 else -1) / rho, 0.5 * math.pi * rho), Segment(0.0, 3000.0)]
    return route_to_trajectory("uav", Route((0.0, 0.0, 0.0), tuple(segs)), speed_m_s=111.0, t0_s=0.0, dt_s=2.0)


def _max_deviation(tr: Trajectory, px: np.ndarray, py: np.ndarray) -> float:
    flown = LineString(np.column_stack([px, py]))
    return max(float(shapely.distance(tr.line(), shapely.points(px, py)).max()),
               float(shapely.distance(flown, shapely.points(tr.x_m, tr.y_m)).max()))


def test_a_wide_turn_radius_is_flown_from_fewer_sub_turns_within_the_tolerance() -> None:
    """ArduPlane holds at most 255 m of acceptance: a 2.5 km turn flown exactly needs a vertex per 11.6° (8 per
    quarter turn). A sub-turn as wide as starting it late keeps within the tolerance (33° at 300 m) takes 3 per
    quarter turn, and the predicted flight stays within the tolerance of the planned path."""
    import tic3_mav.waypoints as W

    tr = _wide_s_curve()
    tol = 300.0
    assert math.degrees(W.widest_sub_turn_rad(2500.0, 255.0)) == pytest.approx(11.65, abs=0.01)
    wide = W.widest_sub_turn_rad(2500.0, 255.0, tol)
    assert (2500.0 * math.tan(wide / 2) - 255.0) * math.sin(wide) == pytest.approx(tol, rel=1e-6)
    assert W.widest_sub_turn_rad(50.0, 255.0, tol) == pytest.approx(math.pi / 2)  # within reach: no split

    def flown(w):
        acc = corner_acceptance_m(w.acceptance_m, 222.0, list(w.leg_lengths_m), firmware="ardupilot")
        return predict_corner_track(w.x_m, w.y_m, [math.trunc(a) for a in acc], turn_radius_m=2500.0,
                                    speed_m_s=111.0, dt_s=0.5)

    wp = to_corner_waypoints(tr, tolerance_m=tol, max_acceptance_m=255.0)
    assert wp.count == 2 + 6 * 3
    assert _max_deviation(tr, *flown(wp)) <= tol + 10.0
    exact = to_corner_waypoints(tr, tolerance_m=1e-6, max_acceptance_m=255.0)  # no slack: 8 per quarter turn
    assert exact.count == 2 + 6 * 8
    assert _max_deviation(tr, *flown(exact)) <= tol
