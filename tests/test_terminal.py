"""Tests of the terminal cost (eqs. 25-26), the visibility graph and the minimum time to the exit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, box

from tic3_mav.plan.terminal import exit_timer, inflate, terminal_cost, turn_then_straight_m, visibility_graph


def test_terminal_cost_cases():
    c = terminal_cost([1000.0, 600.0, 599.0, 10.0, 0.0, -0.1], t_safe_s=600.0, epsilon_s=1.0)
    assert c[0] == 0.0
    assert c[1] == pytest.approx(1 / 601)  # at t_safe itself the 1/(s+ε) branch applies
    assert c[2] == pytest.approx(1 / 600)
    assert c[3] == pytest.approx(1 / 11)
    assert c[4] == pytest.approx(1.0)
    assert math.isinf(c[5])


def test_shortest_path_around_a_square():
    sq = box(-100, -100, 100, 100)
    g = visibility_graph((0.0, 300.0), [sq])
    # from straight below, the path touches two corners: (±100, -100) then (±100, 100)
    d = float(g.distance_m(0.0, -300.0)[0])
    expected = math.hypot(100, 200) + 200 + math.hypot(100, 200)
    assert d == pytest.approx(expected)
    wps = g.waypoints(0.0, -300.0)
    assert len(wps) == 3 and wps[-1] == (0.0, 300.0)
    assert abs(wps[0][0]) == pytest.approx(100) and wps[0][1] == pytest.approx(-100)
    # a point with the goal in sight goes straight
    assert float(g.distance_m(300.0, 0.0)[0]) == pytest.approx(math.hypot(300, 300))


def test_path_along_an_edge_is_free():
    g = visibility_graph((100.0, 300.0), [box(-100, -100, 100, 100)])
    assert float(g.distance_m(100.0, -300.0)[0]) == pytest.approx(600.0)


def test_two_obstacles_and_inflation():
    obs = inflate([box(-100, -100, 100, 100), box(300, -500, 400, 500)], 10.0)
    assert len(obs) == 2
    assert obs[0].bounds == pytest.approx((-110, -110, 110, 110))
    g = visibility_graph((1000.0, 0.0), obs)
    d = float(g.distance_m(-500.0, 0.0)[0])
    assert d > 1500.0
    wps = [(-500.0, 0.0), *g.waypoints(-500.0, 0.0)]
    line = LineString(wps)
    for o in obs:
        assert line.intersection(o.buffer(-1e-6)).length < 1e-6


@settings(max_examples=40, deadline=None)
@given(x=st.floats(-1000, 1000), y=st.floats(-1000, 1000))
def test_path_never_crosses_the_obstacle(x, y):
    sq = box(-200, -50, 200, 50)
    g = visibility_graph((0.0, 400.0), [sq])
    if sq.contains(LineString([(x, y), (x, y)]).centroid):
        return
    wps = [(x, y), *g.waypoints(x, y)]
    assert LineString(wps).intersection(sq.buffer(-1e-6)).length < 1e-6
    assert float(g.distance_m(x, y)[0]) == pytest.approx(LineString(wps).length, rel=1e-9)


def test_turn_then_straight():
    # target straight ahead: no turn
    assert float(turn_then_straight_m(0, 0, 0, 1000, 0, 100)) == pytest.approx(1000)
    # target behind at distance: half turn then straight back, length πR + sqrt(d² - R²) with centre offset
    L = float(turn_then_straight_m(0, 0, 0, -1000, 0, 100))
    assert math.pi * 100 < L < math.pi * 100 + 1100
    # target 90° left on the circle: a quarter circle
    assert float(turn_then_straight_m(0, 0, 0, 100, 100, 100)) == pytest.approx(math.pi * 50, rel=1e-6)


def test_exit_timer_adds_the_turn():
    et = exit_timer((0.0, 10_000.0), [], speed_m_s=10.0, turn_radius_m=100.0, margin_m=100.0)
    ahead = float(et.min_time_s(0, 0, math.pi / 2)[0])
    behind = float(et.min_time_s(0, 0, -math.pi / 2)[0])
    assert ahead == pytest.approx(1000.0)
    assert behind > ahead + math.pi * 100 / 10 * 0.9
    et2 = exit_timer((0.0, 10_000.0), [box(-500, 4000, 500, 6000)], speed_m_s=10.0, turn_radius_m=100.0,
                     margin_m=100.0)
    assert float(et2.min_time_s(0, 0, math.pi / 2)[0]) > ahead
    assert np.isfinite(et2.min_time_s(550, 5000, 0.0)).all()  # within the margin, outside the no-fly core
