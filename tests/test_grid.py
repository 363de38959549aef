"""Tests of the hexagonal disk covering of Ω, its weights and the footprint lookups."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Point, Polygon, box

from tic3_mav.plan.grid import hex_grid

L_SHAPE = Polygon([(0, 0), (10_000, 0), (10_000, 4_000), (4_000, 4_000), (4_000, 9_000), (0, 9_000)])


def test_disks_cover_the_area_and_all_meet_it():
    g = hex_grid(L_SHAPE, 300.0)
    disks = shapely.buffer(shapely.points(g.xy_m), g.radius_m, quad_segs=32)
    union = shapely.unary_union(disks)
    assert L_SHAPE.difference(union).area < 1e-6 * L_SHAPE.area
    assert np.all(shapely.distance(L_SHAPE, shapely.points(g.xy_m)) <= g.radius_m + 1e-9)


def test_weights_are_disk_area_inside_omega():
    g = hex_grid(L_SHAPE, 300.0)
    full = math.pi * 300.0**2
    assert np.all(g.weight_m2 <= full * (1 + 1e-9))
    rng = np.random.default_rng(0)
    for i in rng.choice(g.n, 40, replace=False):
        exact = Point(g.xy_m[i]).buffer(300.0, quad_segs=256).intersection(L_SHAPE).area
        assert g.weight_m2[i] == pytest.approx(exact, rel=2e-3, abs=1.0)
    # hexagonal covering density: Σ disk area / Ω area → 2π/(3√3) ≈ 1.209 for a large area
    big = hex_grid(box(0, 0, 100_000, 100_000), 300.0)
    assert big.weight_m2.sum() / 1e10 == pytest.approx(2 * math.pi / (3 * math.sqrt(3)), rel=2e-3)


@settings(max_examples=30, deadline=None)
@given(x=st.floats(-1000, 11_000), y=st.floats(-1000, 10_000), d=st.floats(0.0, 2500.0))
def test_bucket_lookup_equals_brute_force(x, y, d):
    g = hex_grid(L_SHAPE, 300.0)
    pi, ci = g.cells_within(np.array([x]), np.array([y]), d)
    brute = np.nonzero(np.hypot(g.xy_m[:, 0] - x, g.xy_m[:, 1] - y) <= d)[0]
    assert np.all(pi == 0)
    assert sorted(ci.tolist()) == brute.tolist()


def test_footprint_sees_only_cells_inside_it():
    g = hex_grid(L_SHAPE, 300.0)
    xs = np.array([2000.0, 7000.0])
    ys = np.array([2000.0, 2000.0])
    pi, ci = g.seen_by_disk(xs, ys, 1500.0)  # the paper's rule: the cell's disk inside the footprint
    for p, c in zip(pi, ci, strict=True):
        assert Point(xs[p], ys[p]).buffer(1500.0 + 1e-6).contains(Point(g.xy_m[c]).buffer(300.0, quad_segs=8))
    # the centre rule (inset 0) sees strictly more
    pi0, _ = g.seen_by_disk(xs, ys, 1500.0, inset=0.0)
    assert len(pi0) > len(pi)


def test_cells_in_geometry():
    g = hex_grid(L_SHAPE, 300.0)
    m = g.cells_in_geometry(box(0, 0, 3000, 3000))
    assert np.all(g.xy_m[m, 0] <= 3000 + 300) and np.all(g.xy_m[m, 1] <= 3000 + 300)
    assert m.sum() > 0.8 * 9e6 / (1.5 * math.sqrt(3) * 300**2)
    assert not g.cells_in_geometry(Polygon()).any()


def test_paper_cell_rule_on_a_hand_computed_grid():
    """Eq. 19 on a grid worked out by hand: r = 1, so disk centres sit √3 apart along a row and rows 1.5
    apart (odd rows shifted by √3/2); every lattice neighbour of a centre is exactly √3 away. A footprint of
    radius R at a centre contains a cell's disk iff the cell's centre is within R - r: with R = 1 + √3 that is
    the centre cell and its six neighbours (7 cells), with R a hair smaller only the centre cell, and the
    rule is applied once (the pre-fix double inset, R - 2r = √3 - 1, saw only the centre even at R = 1 + √3)."""
    g = hex_grid(box(0.0, 0.0, 12.0, 12.0), 1.0)
    assert g.dx_m == pytest.approx(math.sqrt(3.0)) and g.dy_m == pytest.approx(1.5)
    row, col = 4, 3  # an even row: centre (x0 + 3·√3, y0 + 4·1.5)
    cx, cy = g.centre(np.array([row]), np.array([col]))
    centre = int(g.index[row, col])
    assert centre >= 0
    # its six lattice neighbours (even row: the rows above and below are shifted left by half a column)
    hand = {(row, col - 1), (row, col + 1), (row - 1, col - 1), (row - 1, col), (row + 1, col - 1), (row + 1, col)}
    want = {centre} | {int(g.index[r, c]) for r, c in hand}
    assert -1 not in want and len(want) == 7
    for r_, c_ in hand:
        nx, ny = g.centre(np.array([r_]), np.array([c_]))
        assert math.hypot(float(nx[0] - cx[0]), float(ny[0] - cy[0])) == pytest.approx(math.sqrt(3.0))
    big = 1.0 + math.sqrt(3.0) + 1e-9
    _, seen = g.seen_by_disk(cx, cy, big)
    assert set(seen.tolist()) == want
    _, seen = g.seen_by_disk(cx, cy, big - 2e-6)
    assert set(seen.tolist()) == {centre}
    # each seen disk lies inside the footprint disk, and no other cell's does (eq. 19 checked with shapely)
    foot = Point(float(cx[0]), float(cy[0])).buffer(big, quad_segs=256)
    inside = {i for i in range(g.n) if foot.buffer(1e-6).contains(Point(*g.xy_m[i]).buffer(1.0, quad_segs=64))}
    assert inside == want
