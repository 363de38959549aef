"""Photo-overlap measurement (tic3_mav/overlap.py), checked against shapely and hand-made photo grids."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Point, box

from tic3_mav.overlap import (
    Photo,
    mapping_band_m,
    mapping_target,
    measure_overlap,
    photos_along,
    strips_of,
    whole_count,
)
from tic3_mav.problem import CameraFootprint
from tic3_mav.trajectory import Trajectory

W, H = 100.0, 60.0  # footprint across, along


def grid_photos(x0: float, x1: float, y0: float, y1: float, *, side: float, front: float, reach: float = 1.0,
                skip_strip: int | None = None) -> list[Photo]:
    """Lanes along x every W(1 - side), photos every H(1 - front), reaching ``reach`` footprints past the box."""
    d, t = W * (1 - side), H * (1 - front)
    out: list[Photo] = []
    ys = np.arange(y0 - reach * W / 2, y1 + reach * W / 2 + d, d)
    for k, y in enumerate(ys):
        if k == skip_strip:
            continue
        xs = np.arange(x0 - reach * H, x1 + reach * H + t, t)
        if k % 2:
            xs = xs[::-1]
        h = 0.0 if k % 2 == 0 else math.pi
        for x in xs:
            out.append(Photo(f"v{k % 2}", len(out), float(len(out)), float(x), float(y), h, W, H))
    return out


def test_whole_counts() -> None:
    assert whole_count(0.7) == 3 and whole_count(0.75) == 4 and whole_count(0.0) == 1 and whole_count(0.8) == 5


def test_a_regular_grid_meets_its_overlaps_everywhere() -> None:
    target = box(0, 0, 500, 300)
    photos = grid_photos(0, 500, 0, 300, side=0.7, front=0.75)
    r = measure_overlap(target, photos, side_overlap=0.7, front_overlap=0.75, resolution_m=2.0)
    assert r.fraction_at_overlap == 1.0 and r.overlap_met
    assert r.min_front_overlap == pytest.approx(0.75, abs=1e-9)
    assert r.min_side_overlap == pytest.approx(0.7, abs=1e-9)
    assert r.under == () and r.under_m2 == 0.0
    assert r.median_photos_per_point >= 12


def test_a_missing_strip_leaves_ground_under_and_says_where() -> None:
    target = box(0, 0, 500, 300)
    photos = grid_photos(0, 500, 0, 300, side=0.7, front=0.75, skip_strip=6)
    r = measure_overlap(target, photos, side_overlap=0.7, front_overlap=0.75)
    assert r.fraction_at_overlap < 1.0 and not r.overlap_met
    d = W * 0.3
    y_gap = -W / 2 + 6 * d
    assert r.under and all(y_gap - W / 2 - 2 <= u["miny_m"] and u["maxy_m"] <= y_gap + W / 2 + 2 for u in r.under)
    assert r.under_m2 == pytest.approx((1 - r.fraction_at_overlap) * r.map.inside.sum() * 4.0)


def test_lower_overlap_than_requested_is_caught_pairwise() -> None:
    target = box(0, 0, 500, 300)
    photos = grid_photos(0, 500, 0, 300, side=0.6, front=0.75)  # lanes too far apart for 0.7
    r = measure_overlap(target, photos, side_overlap=0.7, front_overlap=0.75)
    assert r.min_side_overlap == pytest.approx(0.6, abs=1e-9) and not r.overlap_met


@functools.cache
def _grid_measure() -> tuple[list[Photo], object]:
    photos = grid_photos(0, 500, 0, 300, side=0.7, front=0.75)
    return photos, measure_overlap(box(0, 0, 500, 300), photos, side_overlap=0.7, front_overlap=0.75,
                                   resolution_m=5.0)


@settings(max_examples=40, deadline=None)
@given(st.floats(0, 500), st.floats(0, 300))
def test_photo_count_matches_shapely(x: float, y: float) -> None:
    photos, r = _grid_measure()
    m = r.map  # type: ignore[attr-defined]
    j = min(int((x - m.x0_m) / m.resolution_m), m.counts.shape[1] - 1)
    i = min(int((y - m.y0_m) / m.resolution_m), m.counts.shape[0] - 1)
    px, py = m.x0_m + (j + 0.5) * m.resolution_m, m.y0_m + (i + 0.5) * m.resolution_m
    rects = shapely.polygons([list(p.rectangle().exterior.coords) for p in photos])
    assert m.counts[i, j] == int(shapely.covers(rects, Point(px, py)).sum())


def test_strips_split_on_turns_and_gaps() -> None:
    photos = grid_photos(0, 200, 0, 100, side=0.7, front=0.75)
    strips = strips_of(photos)
    assert all(len({round(p.y_m, 6) for p in s}) == 1 for s in strips)  # one lane each
    assert len(strips) == len({round(p.y_m, 6) for p in photos})


def test_two_short_lanes_flown_the_same_way_one_after_the_other_are_two_strips() -> None:
    """One vehicle flies a lane eastward, steps back and across by less than a footprint height and flies the next
    lane eastward too (as a route around a no-fly zone can): two strips, so each counts for side overlap."""
    t = H * 0.25
    a = [Photo("v", k, float(k), float(x), 0.0, 0.0, W, H) for k, x in enumerate(np.arange(0.0, 4 * t, t))]
    n = len(a)
    b = [Photo("v", n + k, float(n + k), float(x), 0.3 * W, 0.0, W, H)
         for k, x in enumerate(np.arange(2 * t, 6 * t, t))]  # starts behind a's last photo, 0.3 W beside it
    assert math.hypot(b[0].x_m - a[-1].x_m, b[0].y_m - a[-1].y_m) < H  # near enough for the gap rule alone
    strips = strips_of([*a, *b])
    assert [len(s) for s in strips] == [len(a), len(b)]
    # a lane that goes on straight ahead stays one strip
    assert len(strips_of(a)) == 1


def test_photos_along_fire_every_trigger_distance_from_the_start() -> None:
    t = np.linspace(0, 100, 201)
    tr = Trajectory("a", t, 10 * t, np.zeros_like(t), np.zeros_like(t), np.zeros_like(t))
    cam = CameraFootprint(13.2, 8.8, 8.8, 5472, 3648, 100.0)
    ph = photos_along(tr, [(10.0, 50.0)], trigger_distance_m=25.0, camera=cam, step_m=0.5)
    xs = [p.x_m for p in ph]
    assert xs[0] == pytest.approx(100.0)
    assert np.all(np.diff(xs) >= 25.0 - 1e-9) and np.all(np.diff(xs) <= 25.5 + 1e-9)
    assert xs[-1] <= 500.0 and len(ph) == 17


def test_the_target_leaves_out_holes_and_a_band_around_no_fly_zones(small_field_mapping) -> None:
    p = small_field_mapping.problem
    band = mapping_band_m(p)
    target = mapping_target(p)
    assert band > 40.0
    assert target.area < p.area.area
    zone = p.no_fly[0].polygon
    assert target.distance(zone) == pytest.approx(band, abs=1.0)
    assert not target.intersects(shapely.Polygon(p.area.interiors[0]).buffer(-1))


def test_photos_round_trip_through_a_replay_log(tmp_path, small_field_mapping) -> None:
    """CAMERA_FEEDBACK logged by the replay logger, read back with the mcap reader, become photos in the frame."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    from tic3_mav.log.photos import read_camera_feedback
    from tic3_mav.log.replay_log import ReplayLogger
    from tic3_mav.overlap import photos_from_feedback

    s = small_field_mapping
    frame = s.problem.frame
    pts = [(100.0, 200.0, 90.0), (130.0, 200.0, 90.0), (400.0, 800.0, 270.0)]
    path = tmp_path / "replay.mcap"
    with ReplayLogger.open(path, scenario=s) as log:
        for k, (x, y, yaw) in enumerate(pts):
            lat, lon = frame.point_to_wgs84(x, y)
            msg = mavlink2.MAVLink_camera_feedback_message(
                int(10e6 * (k + 1)), 1, 0, k, round(lat * 1e7), round(lon * 1e7), 99.0, 90.0, 0.0, 0.0, yaw,
                6.6, 0, k + 1)
            log.log_mavlink("quad1", "in", msg, 10.0 * (k + 1))
    fb = read_camera_feedback(path)
    assert list(fb) == ["quad1"] and len(fb["quad1"]) == 3
    photos = photos_from_feedback(s.problem, "quad1", fb["quad1"])
    for p, (x, y, yaw) in zip(photos, pts, strict=True):
        assert p.x_m == pytest.approx(x, abs=0.02) and p.y_m == pytest.approx(y, abs=0.02)
        assert math.degrees(p.heading_rad) % 360 == pytest.approx((90 - yaw) % 360)
        assert p.width_m == pytest.approx(180.0) and p.height_m == pytest.approx(120.0)
    assert [p.t_s for p in photos] == [10.0, 20.0, 30.0]
