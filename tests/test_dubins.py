"""Dubins paths (plan/dubins.py): known lengths, exact end points, bounded curvature, sampling."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tic3_mav.plan.dubins import (
    Route,
    Segment,
    dubins_paths,
    dubins_shortest,
    dubins_to_point,
    dubins_to_point_paths,
    mod2pi,
    route_to_trajectory,
    sample_route,
)

RHO = 2500.0


coord = st.floats(-30_000, 30_000, allow_nan=False)


heading = st.floats(-math.pi, math.pi, allow_nan=False)


radius = st.floats(50.0, 5000.0, allow_nan=False)


def _pose_err(a, b) -> tuple[float, float]:
    return math.hypot(a[0] - b[0], a[1] - b[1]), abs(math.remainder(a[2] - b[2], 2 * math.pi))


@pytest.mark.parametrize(
    ("goal", "length"),
    [
        ((10_000.0, 0.0, 0.0), 10_000.0),  # straight ahead
        ((RHO, RHO, math.pi / 2), math.pi * RHO / 2),  # a left quarter circle
        ((0.0, 2 * RHO, math.pi), math.pi * RHO),  # a left half circle (U-turn)
        ((0.0, -2 * RHO, math.pi), math.pi * RHO),  # a right half circle
        ((0.0, 0.0, math.pi), 7 * math.pi / 3 * RHO),  # reversal on the spot: the classic CCC 7πρ/3
        ((0.0, 0.0, 0.0), 0.0),  # already there
        ((0.0, 6 * RHO, math.pi), math.pi * RHO + 4 * RHO),  # U-turn onto a lane 6ρ away: C S C
    ],
)
def test_known_lengths(goal, length):
    p = dubins_shortest((0.0, 0.0, 0.0), goal, RHO)
    assert p.length_m == pytest.approx(length, abs=1e-6)
    d, h = _pose_err(p.end_pose(), goal)
    assert d < 1e-6 and h < 1e-9


def _lsl_rsr_reference(start, goal, rho):
    """Independent construction of the LSL and RSR lengths from the tangent between turning circles."""
    out = {}
    for sgn, word in ((1.0, "LSL"), (-1.0, "RSR")):
        c1 = (start[0] - sgn * rho * math.sin(start[2]), start[1] + sgn * rho * math.cos(start[2]))
        c2 = (goal[0] - sgn * rho * math.sin(goal[2]), goal[1] + sgn * rho * math.cos(goal[2]))
        psi = math.atan2(c2[1] - c1[1], c2[0] - c1[0])
        a1 = mod2pi(sgn * (psi - start[2]))
        a2 = mod2pi(sgn * (goal[2] - psi))
        out[word] = rho * (a1 + a2) + math.dist(c1, c2)
    return out


@settings(max_examples=200, deadline=None)
@given(coord, coord, heading, coord, coord, heading, radius)
def test_random_poses_end_exactly_and_shortest(x0, y0, h0, x1, y1, h1, rho):
    start, goal = (x0, y0, h0), (x1, y1, h1)
    paths = dubins_paths(start, goal, rho)
    assert paths, "some Dubins word always exists"
    scale = math.hypot(x1 - x0, y1 - y0) + rho
    for p in paths:
        d, h = _pose_err(p.end_pose(), goal)
        assert d <= 1e-6 * scale and h <= 1e-6
        assert p.max_abs_curvature_1_m <= 1 / rho * (1 + 1e-12)
    shortest = paths[0]
    # No path is shorter than the straight line, up to the end-point tolerance the paths are held to.
    assert shortest.length_m >= math.hypot(x1 - x0, y1 - y0) - 1e-6 * scale
    ref = _lsl_rsr_reference(start, goal, rho)
    assert shortest.length_m <= min(ref.values()) + 1e-6 * scale
    by_word = {p.word: p.length_m for p in paths}
    for word, length in ref.items():
        if word in by_word:  # the closed form and the construction agree (up to a full circle at 2π)
            diff = abs(by_word[word] - length)
            assert diff <= 1e-6 * scale or abs(diff - 2 * math.pi * rho) <= 1e-6 * scale


@settings(max_examples=100, deadline=None)
@given(coord, coord, heading, coord, coord, radius)
def test_to_point_reaches_point_and_beats_fixed_headings(x0, y0, h0, x1, y1, rho):
    start = (x0, y0, h0)
    p = dubins_to_point(start, (x1, y1), rho)
    e = p.end_pose()
    scale = math.hypot(x1 - x0, y1 - y0) + rho
    assert math.hypot(e[0] - x1, e[1] - y1) <= 1e-6 * scale
    assert p.max_abs_curvature_1_m <= 1 / rho * (1 + 1e-12)
    # The free-heading optimum is no longer than the best of many fixed final headings.
    grid = min(dubins_shortest(start, (x1, y1, a), rho).length_m for a in np.linspace(-math.pi, math.pi, 73))
    assert p.length_m <= grid + 1e-6 * scale
    assert p.length_m >= math.hypot(x1 - x0, y1 - y0) - 1e-6


def test_to_point_inside_turning_circle_uses_cc():
    # A point just to the left, inside the left turning circle: no LS path exists; the answer is a CC/RS.
    paths = dubins_to_point_paths((0.0, 0.0, 0.0), (500.0, 800.0), RHO)
    assert all(p.word != "LS" for p in paths)
    assert min(p.word for p in paths[:1]) in {"RL", "RS"}


@settings(max_examples=60, deadline=None)
@given(coord, coord, heading, coord, coord, heading, st.sampled_from([(111.0, 2500.0), (55.0, 600.0), (11.0, 300.0)]),
       st.floats(0.5, 20.0))
def test_sampled_trajectory_is_flyable(x0, y0, h0, x1, y1, h1, vr, dt):
    speed, rho = vr
    p = dubins_shortest((x0, y0, h0), (x1, y1, h1), rho)
    tr = route_to_trajectory("v", p, speed_m_s=speed, t0_s=100.0, dt_s=dt)
    assert tr.t_s[0] == 100.0
    assert tr.x_m[0] == pytest.approx(x0, abs=1e-9) and tr.y_m[0] == pytest.approx(y0, abs=1e-9)
    assert math.remainder(tr.heading_rad[0] - h0, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
    assert math.hypot(tr.x_m[-1] - x1, tr.y_m[-1] - y1) < 1e-6 * (abs(x1 - x0) + abs(y1 - y0) + rho)
    if p.length_m > 0:  # a zero-length route still makes a valid two-sample trajectory
        assert tr.t_s[-1] == pytest.approx(100.0 + p.length_m / speed, rel=1e-12)
    assert np.all(np.diff(tr.t_s) > 0) or len(tr.t_s) == 2
    assert np.all(np.diff(tr.t_s) <= dt + 1e-9)
    assert np.max(np.abs(tr.curvature_1_m)) <= 1 / rho * (1 + 1e-12)
    # The geometry agrees with the curvature bound the evaluator applies (heading change over chord length).
    ds = np.hypot(np.diff(tr.x_m), np.diff(tr.y_m))
    dh = np.abs(np.diff(np.unwrap(tr.heading_rad)))
    m = ds > 1e-6
    if np.any(m):
        assert np.max(dh[m] / ds[m]) * rho <= 1 + 1e-3
    # Speed is constant: chord over time never exceeds the speed.
    assert np.all(ds <= speed * np.diff(tr.t_s) * (1 + 1e-9) + 1e-9)


def test_sample_curvature_follows_segments():
    r = Route((0.0, 0.0, 0.0), (Segment(1 / RHO, 1000.0), Segment(0.0, 2000.0), Segment(-1 / RHO, 1000.0)))
    t, _x, _y, _h, k = sample_route(r, speed_m_s=100.0, t0_s=0.0, dt_s=1.0)
    assert set(np.round(k * RHO, 9)) == {1.0, 0.0, -1.0}
    assert k[0] == pytest.approx(1 / RHO) and k[np.searchsorted(t, 10.0)] == 0.0
    assert t[-1] == pytest.approx(40.0)




@settings(max_examples=50, deadline=None)
@given(coord, coord, heading, coord, coord, heading, st.floats(0.0, 1.0))
def test_split_and_bounds(x0, y0, h0, x1, y1, h1, frac):
    r = dubins_shortest((x0, y0, h0), (x1, y1, h1), RHO)
    head, rest = r.split(frac * r.length_m)
    assert head.length_m + rest.length_m == pytest.approx(r.length_m, abs=1e-6)
    e = rest.end_pose()
    assert math.hypot(e[0] - x1, e[1] - y1) < 1e-5 * (r.length_m + RHO)
    assert head.end_pose()[:2] == pytest.approx(rest.start[:2], abs=1e-9)
    bx0, by0, bx1, by1 = r.bounds()
    xy = r.polyline(max_step_m=100.0)
    assert np.all(xy[:, 0] >= bx0 - 1e-6) and np.all(xy[:, 0] <= bx1 + 1e-6)
    assert np.all(xy[:, 1] >= by0 - 1e-6) and np.all(xy[:, 1] <= by1 + 1e-6)


def test_to_point_at_the_start_is_not_a_full_circle():
    """Hypothesis found it: a point 4e-9 m beside the start gave a 961 m circle (RS) instead of ~0."""
    p = dubins_to_point((0.0, 0.0, 0.0), (0.0, 3.811093650786558e-09), 153.0)
    assert p.length_m < 1e-6
