"""The compiled annealing loop (:mod:`tic3_mav.plan.layout.kernel`) against plain numpy and shapely."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, box

from tests.planning_fixtures import small_problem
from tic3_mav.evaluate import evaluate
from tic3_mav.plan.layout import anneal
from tic3_mav.plan.layout import kernel as K
from tic3_mav.plan.layout.anneal import INSET_PX, AnnealingState, forbidden_zones, optimise_layout
from tic3_mav.plan.layout.fly import fly_guides
from tic3_mav.plan.raster import pixel_raster

coord = st.floats(-50.0, 150.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(coord, coord, coord, coord, st.floats(0.5, 40.0))
def test_capsule_rows_are_the_pixels_within_r_of_the_segment(ax, ay, bx, by, r):
    """Row intervals of a capsule = the pixels whose centre is within r of the segment (brute force)."""
    x0, y0, px, nx, ny = -20.0, -30.0, 1.7, 80, 70
    got = K.capsule_count(ax, ay, bx, by, r, x0, y0, px, nx, ny)
    cx = x0 + (np.arange(nx) + 0.5) * px
    cy = y0 + (np.arange(ny) + 0.5) * px
    gx, gy = np.meshgrid(cx, cy)
    dx, dy = bx - ax, by - ay
    ll = dx * dx + dy * dy
    t = np.clip(((gx - ax) * dx + (gy - ay) * dy) / ll, 0, 1) if ll > 0 else np.zeros_like(gx)
    dist = np.hypot(gx - ax - t * dx, gy - ay - t * dy)
    assert np.all(got[dist <= r - 1e-9] == 1) and np.all(got[dist > r + 1e-9] == 0)


@settings(max_examples=60, deadline=None)
@given(coord, coord, coord, coord, st.floats(0.5, 40.0))
def test_a_capsule_stamps_the_same_pixels_either_way_round(ax, ay, bx, by, r):
    """A reversed leg (the 2-opt move reverses runs of waypoints) covers exactly the pixels it did."""
    grid = (-20.0, -30.0, 1.7, 80, 70)
    assert np.array_equal(K.capsule_count(ax, ay, bx, by, r, *grid), K.capsule_count(bx, by, ax, ay, r, *grid))


def test_separation_is_summed_again_only_after_the_changed_waypoint():
    """The running violation sums plus the samples from the first changed waypoint on equal the whole
    violation of the changed route, summed from scratch (the moves change a route from one waypoint on)."""
    rng = np.random.default_rng(7)
    n_veh, n_pts, need, dt = 3, 9, 25.0, 0.5
    sep_t = np.linspace(0.0, 60.0, 121)
    partners = np.array([[0, 1, 1], [1, 0, 0], [1, 0, 0]], dtype=np.int64)
    pts = rng.uniform(0, 100, (n_veh, n_pts, 2))
    speed, t_entry, heading0, rho = 20.0, 0.0, 0.0, 3.0
    pos_x, pos_y = np.zeros((n_veh, sep_t.size)), np.zeros((n_veh, sep_t.size))
    legs = np.zeros(n_pts)
    for k in range(n_veh):
        K.leg_lengths(pts[k], n_pts, heading0, rho, legs)
        K.guide_positions(pts[k], n_pts, legs, t_entry, speed, sep_t, pos_x[k], pos_y[k])
    cum = np.zeros((n_veh, n_veh, sep_t.size + 1))
    for k in range(n_veh):
        K.separation_cumulative(k, 0, partners, pos_x, pos_y, need, dt, cum)
    whole = np.zeros(n_veh)
    K.separation_violation(0, pos_x[0], pos_y[0], partners, pos_x, pos_y, need, dt, whole)
    assert whole[1] > 0 and np.allclose(cum[0, :, -1], whole, rtol=1e-12, atol=1e-9)
    for lo in (0, 3, 7):
        new = pts[0].copy()
        new[lo + 1] += rng.uniform(-30, 30, 2)
        K.leg_lengths(new, n_pts, heading0, rho, legs)
        nx_, ny_, tw = pos_x[0].copy(), pos_y[0].copy(), np.zeros(n_pts)
        q0 = K.positions_from(new, n_pts, legs, t_entry, speed, sep_t, lo, nx_, ny_, tw)
        fx, fy = np.zeros(sep_t.size), np.zeros(sep_t.size)
        K.guide_positions(new, n_pts, legs, t_entry, speed, sep_t, fx, fy)
        assert np.allclose(nx_, fx, atol=1e-6) and np.allclose(ny_, fy, atol=1e-6)
        part, full = np.zeros(n_veh), np.zeros(n_veh)
        K.violation_from(0, q0, nx_, ny_, partners, pos_x, pos_y, need, dt, cum, part)
        K.separation_violation(0, fx, fy, partners, pos_x, pos_y, need, dt, full)
        assert np.allclose(part, full, rtol=1e-9, atol=1e-6)


def test_segment_clear_matches_shapely():
    rng = np.random.default_rng(3)
    zone = box(20, 20, 60, 50).union(box(55, 40, 80, 90)).buffer(3.0, join_style="mitre")
    edges = K.edges_of(zone)
    for _ in range(400):
        a, b = rng.uniform(0, 100, 2), rng.uniform(0, 100, 2)
        want = not zone.intersects(LineString([a, b]))
        assert K.segment_clear(a[0], a[1], b[0], b[1], edges, len(edges)) == want


@pytest.mark.parametrize("p_reverse", [None, 0.3])
def test_compiled_search_score_is_the_recount_and_its_plan_keeps_every_constraint(p_reverse, monkeypatch):
    """The incremental raster score equals a recount of the final routes, the search is deterministic,
    respects the travel budget and the no-fly zones, and its flown plan keeps every constraint; also with
    the 2-opt move on (off by default)."""
    if p_reverse is not None:
        monkeypatch.setattr(anneal, "P_REVERSE", p_reverse)
    p = small_problem(layout=True)
    a = optimise_layout(p, iterations=3000, seed=5, engine="compiled")
    b = optimise_layout(p, iterations=3000, seed=5, engine="compiled")
    assert a.points_m == b.points_m and a.raster_coverage == b.raster_coverage and a.iterations == 3000
    ras = pixel_raster(p, None)
    ny, nx = ras.weight.shape
    fleet = np.zeros((ny, nx), dtype=bool)
    zones = forbidden_zones(p)
    for name, pts in a.points_m.items():
        v = p.vehicle(name)
        r = v.footprint_radius_m - INSET_PX * ras.px_m
        for (ax, ay), (bx, by) in itertools.pairwise(pts):
            fleet |= K.capsule_count(ax, ay, bx, by, r, ras.x0, ras.y0, ras.px_m, nx, ny) > 0
        search = AnnealingState(p, ras, zones, 0.005, [v])
        assert search.length_m(0, list(pts)) <= search.budget[0] + 1e-6
        assert zones[name].is_empty or not zones[name].intersects(LineString(pts))
    recount = float((ras.weight * fleet).sum()) / float(ras.weight.sum())
    assert math.isclose(recount, a.raster_coverage, rel_tol=1e-9, abs_tol=1e-9)
    trajs, _ = fly_guides(p, a)
    ev = evaluate(p, trajs)
    assert ev.all_ok, [c.line() for c in ev.checks if not c.ok]
    assert ev.coverage_fraction > 0.5


def test_compiled_search_is_as_good_as_the_reference_loop():
    """Same algorithm, different random stream: over a few seeds the compiled loop's raster score is on a
    par with the Python reference loop's (a broken move or penalty would show as a clear loss)."""
    p = small_problem(layout=True)
    comp = [optimise_layout(p, iterations=3000, seed=s, engine="compiled").raster_coverage for s in range(3)]
    ref = [optimise_layout(p, iterations=3000, seed=s, engine="reference").raster_coverage for s in range(3)]
    assert np.mean(comp) >= np.mean(ref) - 0.02


def test_compiled_search_stops_at_the_deadline():
    p = small_problem(layout=True)
    g = optimise_layout(p, iterations=10**7, seed=0, deadline=0.0, engine="compiled")
    assert g.iterations == 0  # the clock is looked at before every chunk of K.CHUNK proposals


def test_leg_lengths_of_a_changed_route_are_those_computed_from_scratch_to_the_bit():
    """The annealing computes only the legs a move changed (the others are the old ones, shifted after an insert
    or a delete); every leg and the sum equal a recount of the whole route exactly, for every kind of move."""
    rng = np.random.default_rng(11)
    heading0, rho, cap = 0.7, 40.0, 40
    for _ in range(300):
        n = int(rng.integers(2, 20))
        pts = np.zeros((cap, 2))
        pts[:n] = rng.uniform(0, 1000, (n, 2))
        old = np.zeros(cap)
        K.leg_lengths(pts, n, heading0, rho, old)
        new = pts.copy()
        kind = rng.integers(0, 4) if n > 3 else 0
        if kind == 0:  # insert after waypoint j
            j = int(rng.integers(0, n - 1))
            new[j + 2: n + 1] = pts[j + 1: n]
            new[j + 1] = rng.uniform(0, 1000, 2)
            m, lo, hi = n + 1, j, j + 1
        elif kind == 1:  # delete waypoint j
            j = int(rng.integers(1, n - 1))
            new[j: n - 1] = pts[j + 1: n]
            m, lo, hi = n - 1, j - 1, j + 1
        elif kind == 2:  # move a run j0..j1
            j0 = int(rng.integers(1, n - 1))
            j1 = min(n - 2, j0 + int(rng.integers(0, 3)))
            new[j0: j1 + 1] += rng.normal(0, 50, (j1 + 1 - j0, 2))
            m, lo, hi = n, j0 - 1, j1 + 1
        else:  # reverse a run j0..j1
            j0 = int(rng.integers(1, n - 2))
            j1 = min(n - 2, j0 + 1 + int(rng.integers(0, 3)))
            new[j0: j1 + 1] = pts[j0: j1 + 1][::-1]
            m, lo, hi = n, j0 - 1, j1 + 1
        want, got = np.zeros(cap), np.zeros(cap)
        total = K.leg_lengths(new, m, heading0, rho, want)
        assert K.leg_lengths_changed(new, m, heading0, rho, old, lo, hi, m - n, got) == total
        assert np.array_equal(got[: m - 1], want[: m - 1])
