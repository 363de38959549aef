"""prepare_export: the geofence exported with the missions never cuts through the planned flight.

A breach aborts a real mission (ArduPilot/PX4 fence action: RTL or land), so every planned trajectory
point and waypoint must lie inside the inclusion polygon, with a margin, and outside every exclusion
polygon, read back from the MAVLink fence items the vehicles receive.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon

from tests.mission_fixtures import MIXED_SCENARIO
from tic3_mav.export.bundle import prepare_export
from tic3_mav.mission import MAX_GROWN_FENCE_VERTICES, fence_from_items, fence_margin_m
from tic3_mav.scenario import load_scenario
from tic3_mav.trajectory import Plan, PlanStatus, Trajectory

HOLE = "holes = [[[2000, 300], [2200, 300], [2200, 500], [2000, 500]]]"


def _scenario(tmp_path, *, keep_inside: bool = False):
    text = MIXED_SCENARIO.replace("polygon = [[0, 0], [3000, 0], [3000, 2000], [0, 2000]]",
                                  "polygon = [[0, 0], [3000, 0], [3000, 2000], [0, 2000]]\n" + HOLE, 1)
    if keep_inside:
        text += "\n[planner]\nkeep_inside_area = true\n"
    p = tmp_path / "holed.toml"
    p.write_text(text, encoding="utf-8")
    return load_scenario(p)


def _polyline(name: str, pts: list[tuple[float, float]], speed_m_s: float) -> Trajectory:
    xs, ys = [], []
    for (x0, y0), (x1, y1) in itertools.pairwise(pts):
        n = max(2, int(math.hypot(x1 - x0, y1 - y0) // 5))
        xs += list(np.linspace(x0, x1, n, endpoint=False))
        ys += list(np.linspace(y0, y1, n, endpoint=False))
    xs.append(pts[-1][0])
    ys.append(pts[-1][1])
    x, y = np.array(xs), np.array(ys)
    step = np.hypot(np.diff(x), np.diff(y))
    t = np.concatenate([[0.0], np.cumsum(step) / speed_m_s])
    h = np.arctan2(np.diff(y, append=y[-1] + (y[-1] - y[-2])), np.diff(x, append=x[-1] + (x[-1] - x[-2])))
    return Trajectory(name, t, x, y, h, np.zeros_like(t))


def _plan(problem) -> Plan:
    # The multirotor leaves the field 120 m to the south and crosses the hole; the boat stays inside.
    quad = problem.vehicle("quad")
    boat = problem.vehicle("boat")
    trs = (
        _polyline("quad", [(quad.entry.x_m, quad.entry.y_m), (600, -120), (1100, 200), (2100, 400),
                           (2600, 800), (quad.exit.x_m, quad.exit.y_m)], quad.speed_m_s),
        _polyline("boat", [(boat.entry.x_m, boat.entry.y_m), (2900, 1800), (boat.exit.x_m, boat.exit.y_m)],
                  boat.speed_m_s),
    )
    return Plan("test", PlanStatus.EXACT, trs, problem.planner, 0.0, np.array([0.0]), np.array([0.0]))


def _fence_local(problem, mission):
    """The fence as the vehicle gets it (MAVLink fence items), back in local metres."""
    out = []
    for f in fence_from_items(list(mission.fence_items())):
        lat = [p[0] for p in f.vertices_latlon]
        lon = [p[1] for p in f.vertices_latlon]
        x, y = problem.frame.to_local(lat, lon)
        out.append((f.inclusion, Polygon(np.column_stack([x, y]))))
    return out


def test_fence_contains_every_planned_path_that_leaves_the_area(tmp_path):
    sc = _scenario(tmp_path)
    problem = sc.problem.with_vehicles(["quad", "boat"])
    export = prepare_export(problem, _plan(problem))
    for ve in export.vehicles:
        fence = _fence_local(problem, ve.mission)
        inclusion = [p for inc, p in fence if inc]
        exclusion = [p for inc, p in fence if not inc]
        assert len(inclusion) == 1
        margin = fence_margin_m(ve.vehicle)
        for other in export.vehicles:
            for line in (other.trajectory.line(), other.waypoints.line()):
                assert inclusion[0].buffer(1e-3).covers(line.buffer(0.99 * margin)), other.name
                assert all(not z.intersects(line) for z in exclusion), other.name
        # the no-fly block is still excluded; the crossed hole is not (it is only not to be covered)
        assert any(z.buffer(1.0).covers(problem.no_fly[0].polygon) for z in exclusion)
        assert not any(z.intersects(Polygon(problem.area.interiors[0])) for z in exclusion)
        # and the grown outline stays close to the field: nothing the flight does not need
        assert inclusion[0].area < Polygon(problem.area.exterior).area * 1.10
        assert len(inclusion[0].exterior.coords) < 60
    fs = export.fence_summary()
    assert fs["inclusion_beyond_area_m"] >= 120 + fence_margin_m(problem.vehicle("quad")) - 1
    assert (fs["holes"], fs["holes_fenced"], fs["exclusion_polygons"]) == (1, 0, 1)


def test_fence_is_the_area_when_paths_stay_inside(tmp_path):
    sc = _scenario(tmp_path)
    problem = sc.problem.with_vehicles(["boat"])
    plan = _plan(sc.problem.with_vehicles(["quad", "boat"]))
    plan = Plan("test", PlanStatus.EXACT, plan.trajectories[1:], problem.planner, 0.0, np.array([0.0]),
                np.array([0.0]))
    export = prepare_export(problem, plan)
    fence = _fence_local(problem, export.vehicles[0].mission)
    assert export.fence_summary()["inclusion_beyond_area_m"] < 0.05
    assert export.fence_summary()["holes_fenced"] == 1
    inc = next(p for i, p in fence if i)
    assert shapely.equals_exact(shapely.normalize(inc), shapely.normalize(Polygon(problem.area.exterior)), 0.01)
    # the hole nobody flies over keeps its exclusion fence
    assert sum(1 for i, _ in fence if not i) == 2


def test_keep_inside_area_keeps_the_area_fence(tmp_path):
    # (the planner keeps such paths inside Ω and out of its holes; the evaluator flags any that are not)
    sc = _scenario(tmp_path, keep_inside=True)
    problem = sc.problem.with_vehicles(["quad", "boat"])
    fence = _fence_local(problem, prepare_export(problem, _plan(problem)).vehicles[0].mission)
    inc = next(p for i, p in fence if i)
    assert inc.area == pytest.approx(Polygon(problem.area.exterior).area, rel=1e-4)  # 1e-7° items
    assert sum(1 for i, _ in fence if not i) == 2  # hole and no-fly block


def test_a_path_bulging_out_many_times_still_gives_a_fence_autopilots_can_store(tmp_path):
    # a lawnmower-like multirotor path turning 30 times just outside the south edge
    sc = _scenario(tmp_path)
    problem = sc.problem.with_vehicles(["quad"])
    quad = problem.vehicle("quad")
    pts = [(quad.entry.x_m, quad.entry.y_m)]
    for i in range(30):
        x = 150 + 90 * i
        pts += [(x, 200), (x, -40 - 3 * (i % 4)), (x + 45, -40), (x + 45, 200)]
    pts.append((quad.exit.x_m, quad.exit.y_m))
    tr = _polyline("quad", pts, quad.speed_m_s)
    plan = Plan("test", PlanStatus.EXACT, (tr,), problem.planner, 0.0, np.array([0.0]), np.array([0.0]))
    export = prepare_export(problem, plan)
    fence = _fence_local(problem, export.vehicles[0].mission)
    inc = next(p for i, p in fence if i)
    assert len(inc.exterior.coords) - 1 <= MAX_GROWN_FENCE_VERTICES  # PX4 keeps 64 fence items in all
    assert inc.buffer(1e-3).covers(tr.line().buffer(0.99 * fence_margin_m(quad)))
    assert inc.buffer(1e-3).covers(export.vehicles[0].waypoints.line())
    # the path reaches 49 m out; simplifying (tol up to 4 margins, outline grown by 1.5 tol) adds at most 6 more
    assert export.fence_summary()["inclusion_beyond_area_m"] < 49 + 7 * fence_margin_m(quad)


def test_a_return_to_launch_through_a_no_fly_zone_is_a_warning(tmp_path):
    from tests.mission_fixtures import mixed_scenario, synthetic_plan

    sc = mixed_scenario(tmp_path)
    # the boat ends with RTL: straight from its exit (100, 1900) to home (2900, 100), across the no-fly block
    export = prepare_export(sc.problem, synthetic_plan(sc.problem))
    # (the synthetic quad's mission is also predicted late flown by ArduCopter: tests/test_copter_timing.py)
    warnings = [w for w in export.warnings() if "return to launch" in w]
    assert len(warnings) == 1 and warnings[0].startswith("boat:") and "'block'" in warnings[0]
    quiet = sc.problem.with_vehicles(["wing", "quad"])
    plan = synthetic_plan(quiet)
    assert [w for w in prepare_export(quiet, plan).warnings() if "return to launch" in w] == []


def test_an_ardupilot_loiter_wider_than_loiter_turns_stores_is_flown_from_waypoints_and_said(paper_scenario):
    """The synthetic paper plan waits on loiters of up to 4ρ = 10 km (loiter_until); ArduPilot's NAV_LOITER_TURNS
    keeps at most 2550 m (AP_Mission.cpp: radius / 10 in one byte), so such a loiter is not sent as one (it would
    be flown at 2550 m, elsewhere and for another time): its laps keep their turn vertices and are flown from
    waypoints around the planned circles (the mission's path as long as the plan's, within 1 %), and the export
    says so. Narrower loiters stay NAV_LOITER_TURNS with the radius ArduPilot stores exactly. PX4 keeps the float
    radius."""
    from tests.mission_fixtures import synthetic_plan
    from tic3_mav.waypoints import planned_loiters

    plan = synthetic_plan(paper_scenario.problem)
    ap = prepare_export(paper_scenario.problem, plan, firmware="ardupilot")
    wide = [w for w in ap.warnings() if "NAV_LOITER_TURNS" in w]
    assert [w.split(":")[0] for w in wide] == ["uav1", "uav2"]
    assert all("2,550 m" in w and "flown as waypoints" in w for w in wide)
    for ve in ap.vehicles:
        assert all(abs(lo.radius_m) <= 2550.0 for lo in ve.waypoints.loiters)
        laps_m = sum(2 * math.pi * abs(lo.radius_m) * lo.turns for lo in ve.waypoints.loiters)
        if any(abs(lo.radius_m) > 2550.0 for lo in planned_loiters(ve.trajectory)):
            assert not ve.waypoints.loiters
            assert (ve.waypoints.length_m + laps_m) / ve.trajectory.length_m == pytest.approx(1.0, abs=0.01)
        for lo, it in zip(ve.waypoints.loiters, [it for it in ve.mission.items if it.command == 18], strict=True):
            assert abs(it.param3) == math.ceil(abs(lo.radius_m) / 10) * 10 and (it.param3 < 0) == (lo.radius_m < 0)
    px4 = prepare_export(paper_scenario.problem, plan, firmware="px4")
    assert [len(ve.waypoints.loiters) for ve in px4.vehicles if ve.name in ("uav1", "uav2")] == [1, 1]
    assert not [w for w in px4.warnings() if "NAV_LOITER_TURNS" in w]
