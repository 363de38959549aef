"""The compiled annealing loop (:mod:`tic3_mav.plan.anneal_kernel`) against plain numpy and shapely."""

from __future__ import annotations

import math

import numpy as np
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, box

from tests.test_rhc import small_problem
from tic3_mav.evaluate import evaluate
from tic3_mav.plan import anneal_kernel as K
from tic3_mav.plan.layout import fly_guides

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
    inside = dist <= r - 1e-9
    outside = dist > r + 1e-9
    assert np.all(got[inside] == 1) and np.all(got[outside] == 0)


def test_segment_clear_matches_shapely():
    rng = np.random.default_rng(3)
    zone = box(20, 20, 60, 50).union(box(55, 40, 80, 90)).buffer(3.0, join_style="mitre")
    edges = K._edges(zone)
    for _ in range(400):
        a, b = rng.uniform(0, 100, 2), rng.uniform(0, 100, 2)
        want = not zone.intersects(LineString([a, b]))
        assert K._clear(a[0], a[1], b[0], b[1], edges, len(edges)) == want


def test_layout_search_score_is_the_recount_and_plans_keep_every_constraint():
    """The incremental raster score equals a recount of the final routes, the search is deterministic,
    respects the travel budget and its flown plan keeps every constraint."""
    p = small_problem(layout=True)
    a = K.optimise_layout_fast(p, iterations=3000, seed=5)
    b = K.optimise_layout_fast(p, iterations=3000, seed=5)
    assert a.points_m == b.points_m and a.raster_coverage == b.raster_coverage
    from tic3_mav.plan import layout as L

    ras = L._raster(p, None)
    ny, nx = ras.weight.shape
    fleet = np.zeros((ny, nx), dtype=bool)
    for name, pts in a.points_m.items():
        v = p.vehicle(name)
        r = v.footprint_radius_m - 0.5 * ras.px_m
        for (ax, ay), (bx, by) in zip(pts[:-1], pts[1:], strict=True):
            fleet |= K.capsule_count(ax, ay, bx, by, r, ras.x0, ras.y0, ras.px_m, nx, ny) > 0
        search = L._Search(p, ras, L._forbidden(p), 0.005, [v])
        assert search.length_m(0, list(pts)) <= search.budget[0] + 1e-6
        line = LineString(pts)
        zone = L._forbidden(p)[name]
        assert zone.is_empty or not zone.intersects(line)
    recount = float((ras.weight * fleet).sum()) / float(ras.weight.sum())
    assert math.isclose(recount, a.raster_coverage, rel_tol=1e-9, abs_tol=1e-9)
    trajs, _ = fly_guides(p, a)
    ev = evaluate(p, trajs)
    assert ev.all_ok, [c.line() for c in ev.checks if not c.ok]
    assert ev.coverage_fraction > 0.5
    shapely.prepare(p.area)
