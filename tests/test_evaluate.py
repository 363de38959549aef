"""The independent evaluator: exact coverage of known geometry and every constraint check failing on a bad path."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import box

from tic3_mav.evaluate import coverage_fraction, coverage_timeline, evaluate, min_separation, swath
from tic3_mav.geo import LocalFrame
from tic3_mav.problem import DiskFootprint, ExitState, NoFlyZone, Pose, Problem, Vehicle, VehicleKind
from tic3_mav.trajectory import Trajectory


def straight(name: str, x0: float, y0: float, heading: float, speed: float, t1: float, dt: float = 1.0) -> Trajectory:
    t = np.arange(0.0, t1 + dt / 2, dt)
    return Trajectory(name, t, x0 + speed * t * math.cos(heading), y0 + speed * t * math.sin(heading),
                      np.full_like(t, heading), np.zeros_like(t))


def make_problem(*, d_safe: float = 50.0, no_fly: bool = True, alt_b: float = 100.0,
                 keep_inside: bool = False) -> Problem:
    def veh(name, x, sysid, alt):
        return Vehicle(name, VehicleKind.FIXED_WING, sysid, 10.0, 20.0, alt, DiskFootprint(50.0),
                       Pose(x, 0.0, math.pi / 2, 0.0), ExitState(x, 1000.0, 100.0, None, 10.0, 5.0))
    p = Problem("t", LocalFrame.at(47, 8), box(0, 0, 1000, 1000),
                (NoFlyZone("nf", box(450, 400, 550, 600)),) if no_fly else (),
                (veh("a", 200.0, 1, 100.0), veh("b", 800.0, 2, alt_b)), d_safe)
    return p.with_planner(keep_inside_area=keep_inside)


def test_coverage_of_a_straight_sweep_is_exact():
    p = make_problem()
    tr = straight("a", 200.0, 0.0, math.pi / 2, 10.0, 100.0)
    # A 100 m wide strip over the full 1000 m height; the caps fall outside the area.
    assert coverage_fraction(p, [tr]) == pytest.approx(100 * 1000 / 1e6, rel=1e-6)
    assert swath(tr, 50.0).area == pytest.approx(100 * 1000 + math.pi * 50**2, rel=1e-3)


def test_good_paths_pass_every_check():
    p = make_problem()
    ev = evaluate(p, [straight("a", 200, 0, math.pi / 2, 10, 100), straight("b", 800, 0, math.pi / 2, 10, 100)])
    assert ev.all_ok, [c.line() for c in ev.checks]
    assert ev.coverage_fraction == pytest.approx(0.2, rel=1e-6)
    assert ev.min_separation_m == pytest.approx(600.0)


def test_no_fly_check_fails_on_a_crossing_path():
    p = make_problem()
    ev = evaluate(p, [straight("a", 500, 0, math.pi / 2, 10, 100)], check_entry=False)
    c = ev.check("no_fly")
    assert not c.ok and c.margin == pytest.approx(-200.0, abs=1e-6)
    assert "a 200.0 m" in c.detail


def test_separation_check_fails_when_same_altitude_vehicles_meet():
    p = make_problem(d_safe=50.0, no_fly=False)
    a = straight("a", 200, 0, math.pi / 2, 10, 100)
    b = straight("b", 230, 0, math.pi / 2, 10, 100)
    ev = evaluate(p, [a, b], check_entry=False)
    assert not ev.check("separation").ok and ev.min_separation_m == pytest.approx(30.0)
    # Different altitudes never conflict.
    other_alt = make_problem(d_safe=50.0, no_fly=False, alt_b=200.0)
    assert evaluate(other_alt, [a, b], check_entry=False).check("separation").ok


def arc(radius: float, t1: float, *, kappa_claimed: float | None = None) -> Trajectory:
    """An exact left turn of ``radius`` at 10 m/s from (200, 0) heading north."""
    t = np.arange(0, t1 + 0.25, 0.5)
    h = math.pi / 2 + 10.0 * t / radius
    x = 200 + radius * (np.sin(h) - 1.0)
    y = -radius * np.cos(h)
    k = 1 / radius if kappa_claimed is None else kappa_claimed
    return Trajectory("a", t, x, y, h, np.full_like(t, k))


def test_curvature_check_passes_an_exact_turn_at_the_limit():
    p = make_problem(no_fly=False)
    assert evaluate(p, [arc(20.0, 10)], check_entry=False).check("curvature").ok


def test_curvature_check_fails_on_too_tight_a_turn():
    p = make_problem(no_fly=False)
    assert not evaluate(p, [arc(10.0, 10)], check_entry=False).check("curvature").ok  # radius 10 m < ρ = 20 m
    # ...even when the trajectory's curvature array claims it is gentle.
    assert not evaluate(p, [arc(10.0, 10, kappa_claimed=0.01)], check_entry=False).check("curvature").ok


def test_curvature_check_catches_a_lying_curvature_array():
    p = make_problem(no_fly=False)
    tr = straight("a", 200, 0, math.pi / 2, 10, 100)
    zig = Trajectory("a", tr.t_s, tr.x_m, tr.y_m, tr.heading_rad + np.where(np.arange(len(tr.t_s)) % 2, 1.0, 0.0),
                     tr.curvature_1_m)
    assert not evaluate(p, [zig], check_entry=False).check("curvature").ok


def test_entry_check_fails_on_a_wrong_start():
    p = make_problem(no_fly=False)
    assert not evaluate(p, [straight("a", 210, 0, math.pi / 2, 10, 100)]).check("entry").ok
    assert not evaluate(p, [straight("a", 200, 0, math.pi / 2 + 0.1, 10, 100)]).check("entry").ok


def test_exit_check_fails_when_late_or_far():
    p = make_problem(no_fly=False)
    assert not evaluate(p, [straight("a", 200, 0, math.pi / 2, 10, 90)]).check("exit").ok  # 100 m short, 10 s early
    assert not evaluate(p, [straight("a", 200, 0, math.pi / 2, 10.0 * 100 / 110, 110)]).check("exit").ok  # late


def test_inside_area_check_when_asked():
    p = make_problem(no_fly=False, keep_inside=True)
    tr = straight("a", 200, 0, math.pi / 2, 12, 100)  # overshoots the area by 200 m
    ev = evaluate(p, [tr])
    assert not ev.check("inside_area").ok and ev.check("inside_area").margin == pytest.approx(-200.0, abs=1e-6)


def test_coverage_timeline_is_monotonic_and_ends_at_total():
    p = make_problem(no_fly=False)
    trs = [straight("a", 200, 0, math.pi / 2, 10, 100), straight("b", 800, 0, math.pi / 2, 10, 100)]
    _, fleet, per = coverage_timeline(p, trs, n_points=11)
    assert np.all(np.diff(fleet) >= -1e-12)
    assert fleet[-1] == pytest.approx(coverage_fraction(p, trs), rel=1e-6)
    assert per["a"][-1] == pytest.approx(0.1, rel=1e-6)


def test_min_separation_none_without_shared_altitude():
    p = make_problem(alt_b=300.0)
    assert min_separation(p, [straight("a", 200, 0, 1.0, 10, 100), straight("b", 800, 0, 1.0, 10, 100)])[0] is None
