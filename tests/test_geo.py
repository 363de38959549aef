"""Geo-referencing: round trips, distances against pyproj's geodesic, scalar and array paths."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tic3_mav.geo import LocalFrame, compass_deg_to_math_rad, geodesic_distance_m, math_rad_to_compass_deg

origins = st.tuples(st.floats(-70, 70), st.floats(-180, 180))
within_500km = st.tuples(st.floats(0, 500e3), st.floats(0, 2 * math.pi))


@settings(max_examples=200, deadline=None)
@given(origin=origins, polar=within_500km)
def test_round_trip_below_1_mm_within_500_km(origin, polar):
    frame = LocalFrame.at(*origin)
    r, a = polar
    x, y = r * math.cos(a), r * math.sin(a)
    lat, lon = frame.point_to_wgs84(x, y)
    x2, y2 = frame.point_to_local(lat, lon)
    assert math.hypot(x2 - x, y2 - y) < 1e-3


@settings(max_examples=200, deadline=None)
@given(origin=origins, a=within_500km, b=within_500km)
def test_local_distances_match_geodesic_within_0_1_percent_at_300_km(origin, a, b):
    """Within 150 km of the origin, any two points (up to 300 km apart) agree with the ellipsoid to 0.1 %."""
    frame = LocalFrame.at(*origin)
    pts = []
    for r, ang in (a, b):
        r = r * 150e3 / 500e3
        pts.append((r * math.cos(ang), r * math.sin(ang)))
    (x1, y1), (x2, y2) = pts
    local = math.hypot(x2 - x1, y2 - y1)
    if local < 1000:
        return
    lat1, lon1 = frame.point_to_wgs84(x1, y1)
    lat2, lon2 = frame.point_to_wgs84(x2, y2)
    geo = geodesic_distance_m(lat1, lon1, lat2, lon2)
    assert abs(local - geo) / geo < 1e-3


def test_distance_from_origin_is_exact():
    frame = LocalFrame.at(25.5, -90.0)
    lat, lon = frame.point_to_wgs84(300e3, 0.0)
    assert geodesic_distance_m(25.5, -90.0, lat, lon) == pytest.approx(300e3, abs=1e-3)


def test_axis_order_east_north():
    frame = LocalFrame.at(25.5, -90.0)
    lat, lon = frame.point_to_wgs84(10e3, 0.0)
    assert lat == pytest.approx(25.5, abs=1e-3) and lon > -90.0  # x is east
    lat, lon = frame.point_to_wgs84(0.0, 10e3)
    assert lat > 25.5 and lon == pytest.approx(-90.0, abs=1e-9)  # y is north
    # 1 degree of latitude near 25.5° N is about 110.8 km (known value).
    x, y = frame.point_to_local(26.0, -90.0)
    assert x == pytest.approx(0.0, abs=1e-6) and y == pytest.approx(55.4e3, rel=2e-3)


def test_array_and_scalar_paths_agree():
    frame = LocalFrame.at(51.979, 5.62)
    xs = np.array([0.0, 100.0, -2500.0, 40e3])
    ys = np.array([0.0, -50.0, 3000.0, -10e3])
    lat, lon = frame.to_wgs84(xs, ys)
    for i in range(len(xs)):
        la, lo = frame.point_to_wgs84(xs[i], ys[i])
        assert la == lat[i] and lo == lon[i]


def test_invalid_origin_is_refused():
    with pytest.raises(ValueError):
        LocalFrame.at(95.0, 0.0)


@pytest.mark.parametrize("compass,math_rad", [(0, math.pi / 2), (90, 0.0), (180, -math.pi / 2), (270, math.pi)])
def test_heading_conversions(compass, math_rad):
    assert abs(math.remainder(compass_deg_to_math_rad(compass) - math_rad, 2 * math.pi)) < 1e-12
    assert math_rad_to_compass_deg(compass_deg_to_math_rad(compass)) == pytest.approx(compass % 360)
