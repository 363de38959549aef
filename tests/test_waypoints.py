"""Waypoints from trajectories: deviation within tolerance, turns keep points, no new no-fly entries."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, Point, box

from tic3_mav.plan.dubins import Route, Segment, dubins_to_point, route_to_trajectory
from tic3_mav.plan.transit import transit_route
from tic3_mav.trajectory import Trajectory, Waypoints
from tic3_mav.waypoints import refine_arcs, to_waypoints


def leg_deviation(tr: Trajectory, wp) -> float:
    """Largest distance of a trajectory sample to the waypoint leg flown at that sample's time (independent
    of the implementation: uses times, not indices)."""
    worst = 0.0
    for t, x, y in zip(tr.t_s, tr.x_m, tr.y_m, strict=True):
        i = int(np.clip(np.searchsorted(wp.t_s, t, side="right") - 1, 0, wp.count - 2))
        leg = LineString([(wp.x_m[i], wp.y_m[i]), (wp.x_m[i + 1], wp.y_m[i + 1])])
        d = leg.distance(Point(x, y))
        if i > 0 and abs(t - wp.t_s[i]) < 1e-9:  # a waypoint itself belongs to both legs
            d = 0.0
        worst = max(worst, d)
    return worst


def _route(seed_pts, radius_m: float, zone, *, avoid: bool) -> Route | None:
    pose = (0.0, 0.0, 0.3)
    route = None
    for px, py in seed_pts:
        goal = (px * radius_m, py * radius_m)
        if avoid:
            if zone.buffer(radius_m).contains(Point(goal)):
                continue
            leg = transit_route(pose, goal, radius_m, [zone], margin_m=0.3 * radius_m)
        else:
            leg = dubins_to_point(pose, goal, radius_m)
        if leg is None:
            return None
        route = leg if route is None else route.then(leg)
        pose = route.end_pose()
    return route


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    radius_m=st.floats(5.0, 3000.0),
    pts=st.lists(st.tuples(st.floats(-25, 25), st.floats(-25, 25)), min_size=1, max_size=5),
    zone_xy=st.tuples(st.floats(-15, 15), st.floats(-15, 15)),
    zone_wh=st.tuples(st.floats(1, 10), st.floats(1, 10)),
    tol_factor=st.floats(0.01, 3.0),
    avoid=st.booleans(),
)
def test_waypoint_path_stays_within_tolerance_and_out_of_avoided_zones(radius_m, pts, zone_xy, zone_wh,
                                                                        tol_factor, avoid):
    zone = box(zone_xy[0] * radius_m, zone_xy[1] * radius_m, (zone_xy[0] + zone_wh[0]) * radius_m,
               (zone_xy[1] + zone_wh[1]) * radius_m)
    if zone.buffer(0.2 * radius_m).contains(Point(0, 0)):
        return
    route = _route(pts, radius_m, zone, avoid=avoid)
    if route is None or route.length_m < 1e-3:
        return
    tr = route_to_trajectory("v", route, speed_m_s=20.0, t0_s=0.0, dt_s=max(1.0, radius_m / 100))
    tol = tol_factor * radius_m
    wp = to_waypoints(tr, tolerance_m=tol, no_fly=[zone])
    assert wp.max_deviation_m <= tol + 1e-6
    assert leg_deviation(tr, wp) <= tol + 1e-6
    assert (wp.x_m[0], wp.y_m[0], wp.x_m[-1], wp.y_m[-1]) == (tr.x_m[0], tr.y_m[0], tr.x_m[-1], tr.y_m[-1])
    assert np.all(np.diff(wp.t_s) > 0)
    traj_inside = tr.line().intersection(zone).length
    if traj_inside <= 1e-9:
        assert wp.line().intersection(zone).length <= 1e-6, "a leg enters a no-fly zone the trajectory avoided"


def _circle_route(radius_m: float, turns: float) -> Route:
    return Route((0.0, 0.0, 0.0), (Segment(0.0, 1000.0), Segment(1.0 / radius_m, 2 * math.pi * radius_m * turns)),
                 "SL")


def _circle_trajectory(radius_m: float, turns: float, *, dt_s: float = 1.0, max_turn_rad: float = 0.05) -> Trajectory:
    return route_to_trajectory("c", _circle_route(radius_m, turns), speed_m_s=10.0, t0_s=0.0, dt_s=dt_s,
                               max_turn_rad=max_turn_rad)


def test_turns_keep_a_point_every_30_degrees():
    tr = _circle_trajectory(200.0, 1.0)
    wp = to_waypoints(tr, tolerance_m=50.0)  # the tolerance alone would allow ~ 80° per leg
    h = np.unwrap(wp.heading_rad)
    assert np.max(np.abs(np.diff(h))) <= math.radians(30.0) + 0.06
    assert wp.count >= 12


def test_straight_line_reduces_to_its_ends():
    t = np.linspace(0, 100, 101)
    tr = Trajectory("s", t, 10 * t, 5 * t, np.full(101, math.atan2(5, 10)), np.zeros(101))
    wp = to_waypoints(tr, tolerance_m=0.5)
    assert wp.count == 2 and wp.max_deviation_m < 1e-9


def test_coarse_arcs_are_refined_on_the_true_arc():
    fine = _circle_trajectory(500.0, 0.5, dt_s=1.0)
    # 400 m (46°) between samples on the arc; samples at the segment boundaries, as the planners sample.
    coarse = _circle_trajectory(500.0, 0.5, dt_s=40.0, max_turn_rad=1.0)
    ref = refine_arcs(coarse, tolerance_m=2.0)
    assert len(ref.t_s) > len(coarse.t_s)
    # The refined points lie on the planned arc: compare with the finely sampled trajectory.
    assert float(shapely.distance(shapely.points(ref.xy), fine.line()).max()) < 0.05
    assert float(shapely.distance(shapely.points(fine.xy), ref.line()).max()) < 0.5
    wp = to_waypoints(coarse, tolerance_m=2.0)
    assert leg_deviation(fine, wp) <= 2.0 + 0.1


def test_no_fly_repair_adds_points():
    tr = _circle_trajectory(300.0, 0.5)
    plain = to_waypoints(tr, tolerance_m=200.0, max_turn_rad=math.pi)
    # A small zone on the leg that cuts deepest inside the arc: the trajectory passes outside it.
    mids = (plain.xy[:-1] + plain.xy[1:]) / 2.0
    gap = shapely.distance(shapely.points(mids), tr.line())
    k = int(np.argmax(gap))
    assert gap[k] > 10.0
    zone = Point(mids[k]).buffer(0.5 * gap[k])
    legs = plain.line()
    assert tr.line().intersection(zone).length == 0 and legs.intersection(zone).length > 0
    fixed = to_waypoints(tr, tolerance_m=200.0, max_turn_rad=math.pi, no_fly=[zone])
    assert fixed.no_fly_splits > 0 and fixed.count > plain.count
    assert fixed.line().intersection(zone).length <= 1e-6


def test_bad_tolerance_is_refused():
    with pytest.raises(ValueError, match="tolerance"):
        to_waypoints(_circle_trajectory(100.0, 0.2), tolerance_m=0.0)


def test_as_trajectory_keeps_times_and_positions():
    tr = _circle_trajectory(100.0, 1.0)
    wp = to_waypoints(tr, tolerance_m=1.0)
    w = wp.as_trajectory()
    assert np.array_equal(w.t_s, wp.t_s) and np.array_equal(w.x_m, wp.x_m)
    assert w.start_t_s == tr.start_t_s and w.end_t_s == tr.end_t_s


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    radius_m=st.floats(5.0, 3000.0),
    pts=st.lists(st.tuples(st.floats(-25, 25), st.floats(-25, 25)), min_size=1, max_size=4),
    tol_factor=st.floats(0.05, 3.0),
    max_turn=st.floats(0.3, math.pi),
    where=st.floats(0.1, 0.9),
    size=st.floats(0.1, 0.95),
)
def test_zone_placed_on_a_leg_is_avoided_after_repair(radius_m, pts, tol_factor, max_turn, where, size):
    """A no-fly zone put between a leg and the path it replaces (so the trajectory avoids it and the
    plain waypoint path does not) must be avoided by the repaired waypoints, within the tolerance."""
    route = _route(pts, radius_m, Point(1e9, 1e9).buffer(1), avoid=False)
    if route is None or route.length_m < radius_m:
        return
    tr = route_to_trajectory("v", route, speed_m_s=20.0, t0_s=0.0, dt_s=max(1.0, radius_m / 100))
    tol = tol_factor * radius_m
    plain = to_waypoints(tr, tolerance_m=tol, max_turn_rad=max_turn)
    pts_on_legs = plain.xy[:-1] + where * (plain.xy[1:] - plain.xy[:-1])
    gap = shapely.distance(shapely.points(pts_on_legs), tr.line())
    k = int(np.argmax(gap))
    if gap[k] < 1e-3 * radius_m:
        return
    zone = Point(pts_on_legs[k]).buffer(size * gap[k])
    assert tr.line().intersection(zone).length == 0
    assert plain.line().intersection(zone).length > 0
    fixed = to_waypoints(tr, tolerance_m=tol, max_turn_rad=max_turn, no_fly=[zone])
    assert fixed.no_fly_splits > 0
    assert fixed.line().intersection(zone).length <= 1e-6
    assert fixed.max_deviation_m <= tol + 1e-6 and leg_deviation(tr, fixed) <= tol + 1e-6


def test_legs_made_by_the_turn_split_keep_the_tolerance():
    """Regression: 100 samples of a planned uav1 path (paper scenario, columns t, x, y, heading, curvature)
    where Douglas-Peucker kept a long chord over three gentle turns and the turn split then made a shorter
    chord, which no one checked, 324 m from the path against a 300 m tolerance."""
    import json
    from pathlib import Path

    rows = np.array(json.loads((Path(__file__).parent / "fixtures" / "uav1_turn_split_rows.json").read_text()))
    tr = Trajectory("uav1", *(rows[:, k] for k in range(5)))
    wp = to_waypoints(tr, tolerance_m=300.0)
    assert wp.max_deviation_m <= 300.0
    ref = wp.reference
    for a, b in zip(wp.index[:-1], wp.index[1:], strict=True):
        seg = LineString([(ref.x_m[a], ref.y_m[a]), (ref.x_m[b], ref.y_m[b])])
        assert max(seg.distance(Point(ref.x_m[i], ref.y_m[i])) for i in range(a, b + 1)) <= 300.0 + 1e-6


# ------------------------------------------------------------------------------------------- camera plan


def _zigzag() -> Waypoints:
    """Five waypoints: a transit (0→1) outside the area, two legs over it (1→2→3), a transit out (3→4)."""
    x = np.array([-500.0, 0.0, 300.0, 300.0, 900.0])
    y = np.array([0.0, 0.0, 0.0, 100.0, 100.0])
    d = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    tr = Trajectory("cam", d / 10.0, x, y, np.zeros(5), np.zeros(5))
    return Waypoints("cam", tr.t_s, x, y, tr.heading_rad, np.arange(5), 0.5, 0.0, tr)


def test_coverage_camera_plan_is_on_over_the_area_and_off_on_transits_and_at_the_exit() -> None:
    from tic3_mav.trajectory import CameraTrigger
    from tic3_mav.waypoints import camera_triggers_for_coverage

    wp = _zigzag()
    assert wp.count == 5
    trig = camera_triggers_for_coverage(wp, distance_m=20.0, area=box(0, -50, 300, 150), footprint_radius_m=10.0)
    # legs 0→1 and 3→4 only touch the area's edge at one end (half a footprint disk): transits, camera off
    assert trig == (CameraTrigger(1, 20.0), CameraTrigger(3, 0.0))
    cam = wp.with_camera(trig)
    # on over 1→2 (300 m) and 2→3 (100 m): one photo at once + 400/20
    assert cam.camera_legs_m() == [(20.0, 400.0)] and cam.expected_photos() == 21
    # leg 2→3 runs 10 m beyond the area's edge at x = 280 (its strip misses it): off after waypoint 2
    near = camera_triggers_for_coverage(wp, distance_m=20.0, area=box(20, -50, 280, 150), footprint_radius_m=10.0)
    assert near == (CameraTrigger(1, 20.0), CameraTrigger(2, 0.0))
    assert camera_triggers_for_coverage(wp, distance_m=20.0, area=box(5000, 0, 5100, 10), footprint_radius_m=10.0) == ()


def test_camera_plan_between_times_rounds_outwards_and_merges() -> None:
    from tic3_mav.trajectory import CameraTrigger
    from tic3_mav.waypoints import camera_triggers_between

    wp = _zigzag()  # waypoint times 0, 50, 80, 90, 150 s
    assert list(np.round(wp.t_s)) == [0, 50, 80, 90, 150]
    assert camera_triggers_between(wp, [(55.0, 79.0)], distance_m=5.0) == (CameraTrigger(1, 5.0), CameraTrigger(2, 0.0))
    merged = camera_triggers_between(wp, [(50.0, 80.0), (80.0, 90.0)], distance_m=5.0)
    assert merged == (CameraTrigger(1, 5.0), CameraTrigger(3, 0.0))
    with pytest.raises(ValueError):
        wp.with_camera([CameraTrigger(9, 5.0)])
    with pytest.raises(ValueError):
        CameraTrigger(0, float("nan"))


# ------------------------------------------------------------------------------------- turn vertices


def _u_turn(radius_m: float = 10.0, *, laps: float = 0.0) -> Trajectory:
    """200 m north, (``laps`` full left circles), a left U-turn of radius ρ, 200 m south; 10 m/s."""
    segs = [Segment(0.0, 200.0)]
    if laps:
        segs.append(Segment(1.0 / radius_m, laps * 2 * math.pi * radius_m))
    segs += [Segment(1.0 / radius_m, math.pi * radius_m), Segment(0.0, 200.0)]
    return route_to_trajectory("u", Route((0.0, 0.0, math.pi / 2), tuple(segs)), speed_m_s=10.0, t0_s=0.0,
                               dt_s=0.5)


def test_a_u_turn_becomes_two_vertices_whose_acceptance_starts_the_planned_turn() -> None:
    from tic3_mav.waypoints import to_corner_waypoints

    wp = to_corner_waypoints(_u_turn(10.0), tolerance_m=0.5)
    assert wp.style == "corners" and wp.count == 4
    # (the quarter-turn split falls on the sample nearest 90°: samples every 0.05 rad of turn)
    assert np.allclose(wp.xy, [[0, 0], [0, 210], [-20, 210], [-20, 0]], atol=0.5)
    # ρ·tan(90°/2) = ρ: the distance from each vertex to where the planned turn begins / ends
    assert wp.acceptance_m is not None and np.allclose(wp.acceptance_m[1:3], 10.0, atol=0.5)
    assert wp.max_deviation_m == pytest.approx(10.0 * (1 - math.cos(math.pi / 4)), abs=0.25)
    assert np.all(np.diff(wp.t_s) > 0)


def test_a_turn_beyond_the_autopilots_reach_is_cut_into_sub_turns_within_it() -> None:
    """ArduPlane holds at most 255 m of acceptance: with a cap of 5 m and ρ = 10 m, each quarter turn (needing 10 m)
    becomes two vertices of 45° needing ρ·tan(22.5°) = 4.14 m, still on the planned turn's outer polygon."""
    from tic3_mav.waypoints import to_corner_waypoints

    wp = to_corner_waypoints(_u_turn(10.0), tolerance_m=0.5, max_acceptance_m=5.0)
    assert wp.count == 6
    assert wp.acceptance_m is not None and np.all(wp.acceptance_m[1:5] <= 5.0)
    assert np.allclose(wp.acceptance_m[1:5], 10 * math.tan(math.pi / 8), atol=0.25)
    centre = np.array([-10.0, 200.0])
    assert np.allclose(np.hypot(*(wp.xy[1:5] - centre).T), 10.0 / math.cos(math.pi / 8), atol=0.5)


def test_whole_loiter_laps_become_a_hover_of_their_duration() -> None:
    from tic3_mav.waypoints import to_corner_waypoints

    tr = _u_turn(10.0, laps=2)
    wp = to_corner_waypoints(tr, tolerance_m=0.5, hold_laps=True)
    assert wp.hold_s is not None
    k = int(np.argmax(wp.hold_s))
    assert wp.hold_s[k] == pytest.approx(2 * 2 * math.pi * 10.0 / 10.0, abs=0.6)  # two laps at 10 m/s
    assert np.allclose(wp.xy[k], [0.0, 200.0], atol=1e-6)  # where the laps begin and end
    assert wp.count == 5  # start, hover point, the U-turn's two vertices, end
    plain = to_corner_waypoints(tr, tolerance_m=0.5)
    assert plain.hold_s is None and plain.count > wp.count  # without holds the laps are drawn as squares

