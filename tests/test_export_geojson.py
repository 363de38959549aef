"""plan.geojson: RFC 7946 structure, [lon, lat] order, one feature of each kind per vehicle."""

from __future__ import annotations

import json

import pytest
import shapely
from shapely.geometry import shape

from tests.mission_fixtures import mixed_scenario, synthetic_plan
from tic3_mav.export.bundle import prepare_export
from tic3_mav.export.geojson import write_geojson


@pytest.fixture(scope="module")
def doc(tmp_path_factory):
    base = tmp_path_factory.mktemp("gj")
    s = mixed_scenario(base)
    ex = prepare_export(s.problem, synthetic_plan(s.problem))
    f = write_geojson(base / "plan.geojson", ex, scenario_name=s.name)
    return s, ex, json.loads(f.read_text(encoding="utf-8"))


def test_features_by_kind(doc):
    _s, _, gj = doc
    assert gj["type"] == "FeatureCollection"
    kinds = [(f["properties"]["kind"], f["properties"].get("vehicle")) for f in gj["features"]]
    assert ("area", None) in kinds and ("no_fly", None) in kinds
    for v in ("wing", "quad", "boat"):
        for k in ("waypoints", "trajectory", "swath", "entry", "exit"):
            assert (k, v) in kinds


def test_coordinates_are_lon_lat(doc):
    _s, _, gj = doc
    area = next(f for f in gj["features"] if f["properties"]["kind"] == "area")
    lon, lat = area["geometry"]["coordinates"][0][0]
    assert 8.4 < lon < 8.6 and 47.2 < lat < 47.4  # origin 47.3 N, 8.5 E


def test_waypoint_path_matches_the_mission(doc):
    _s, ex, gj = doc
    f = next(f for f in gj["features"] if f["properties"]["kind"] == "waypoints"
             and f["properties"]["vehicle"] == "quad")
    ve = ex.vehicle("quad")
    assert len(f["geometry"]["coordinates"]) == ve.waypoints.count == f["properties"]["count"]
    assert len(f["properties"]["t_s"]) == ve.waypoints.count
    lon, lat = f["geometry"]["coordinates"][-1]
    last = [it for it in ve.mission.items if it.command == 16][-1]
    assert (round(lat * 1e7), round(lon * 1e7)) == (last.x, last.y)


def test_geometries_are_valid(doc):
    _, _, gj = doc
    for f in gj["features"]:
        g = shape(f["geometry"])
        assert g.is_valid and not g.is_empty, f["properties"]
        assert shapely.get_num_coordinates(g) > 0
