"""Foxglove message builders: frames, axis order, headings and quaternions, checked numerically."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon, box

from tests.log_support import fixture_validators
from tic3_mav.geo import LocalFrame, math_rad_to_compass_deg
from tic3_mav.log import __main__ as log_main
from tic3_mav.log import foxglove as fx

FRAME = LocalFrame.at(47.0, 8.0)
VALID = fixture_validators()


@settings(max_examples=40, deadline=None)
@given(st.floats(-20_000, 20_000), st.floats(-20_000, 20_000), st.floats(1, 5_000), st.floats(1, 5_000))
def test_polygon_round_trips_through_lon_lat(x: float, y: float, w: float, h: float) -> None:
    poly = box(x, y, x + w, y + h).difference(box(x + w / 4, y + h / 4, x + w / 2, y + h / 2))
    g = fx.geometry_lonlat(FRAME, poly)
    assert g is not None and g["type"] == "Polygon" and len(g["coordinates"]) == 2  # exterior + hole
    ring = g["coordinates"][0]
    back = [FRAME.point_to_local(lat, lon) for lon, lat in ring]  # GeoJSON is [lon, lat]
    for (bx, by), (ox, oy) in zip(back, poly.exterior.coords, strict=True):
        assert math.hypot(bx - ox, by - oy) < 0.02  # 1e-7 degree rounding: about 1 cm
    VALID["foxglove.GeoJSON"].validate(fx.geojson_message([fx.feature(g, {"name": "p"})]))


@given(st.floats(-10, 10))
def test_heading_conventions(h: float) -> None:
    fox = fx.math_to_foxglove_heading(h)
    assert 0 <= fox < 2 * math.pi
    assert math.degrees(fox) == pytest.approx(math_rad_to_compass_deg(h), abs=1e-6) or \
        abs(math.degrees(fox) - math_rad_to_compass_deg(h)) == pytest.approx(360, abs=1e-6)


def test_east_is_90_degrees_and_quaternion_is_unit() -> None:
    assert fx.math_to_foxglove_heading(0.0) == pytest.approx(math.pi / 2)  # east
    assert fx.math_to_foxglove_heading(math.pi / 2) == pytest.approx(0.0)  # north
    q = fx.quat_yaw(1.0)
    assert q["x"] ** 2 + q["y"] ** 2 + q["z"] ** 2 + q["w"] ** 2 == pytest.approx(1.0)
    VALID["foxglove.FrameTransform"].validate(fx.frame_transform(5, "a", x_m=1, y_m=2, z_m=3, yaw_rad=1.0))


def test_empty_and_degenerate_geometry() -> None:
    assert fx.geometry_lonlat(FRAME, Polygon()) is None
    msg = fx.geojson_message([fx.feature(None, {})])
    assert json.loads(msg["geojson"]) == {"type": "FeatureCollection", "features": []}
    assert fx.polygon_lines(Polygon(), z_m=0, rgba_color=fx.rgba(1, 1, 1)) == []


def test_location_fix_validates_and_drops_nan_heading() -> None:
    m = fx.location_fix(1_000_000_123, frame_id="a", lat_deg=47, lon_deg=8, alt_m=500, heading_rad_cw_north=math.nan)
    assert "heading" not in m and m["timestamp"] == {"sec": 1, "nsec": 123}
    VALID["foxglove.LocationFix"].validate(m)


def test_scene_entities_validate() -> None:
    e = fx.vehicle_marker(10, "a", index=3, footprint_radius_m=100, size_m=20)
    VALID["foxglove.SceneUpdate"].validate(fx.scene_update([e]))


def test_module_main_prints(tmp_path, capsys) -> None:
    assert log_main.main([str(tmp_path / "none.mcap")]) == 1
    assert "no such file" in capsys.readouterr().err
