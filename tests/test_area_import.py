"""Areas and no-fly zones drawn in QGroundControl (.plan) or a GIS (GeoJSON), read into scenarios."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tic3_mav.area_import import read_polygons
from tic3_mav.errors import ScenarioError
from tic3_mav.scenario import load_scenario

# A plan shaped as QGroundControl 4.x writes it: a Survey complex item (version 5, polygon of the survey
# area) with its TransectStyleComplexItem block, plus an inclusion fence and an exclusion fence.
FIELD = [[47.3990, 8.5400], [47.3990, 8.5560], [47.4080, 8.5560], [47.4080, 8.5400]]
NOFLY = [[47.4020, 8.5460], [47.4020, 8.5490], [47.4040, 8.5490], [47.4040, 8.5460]]
QGC_SURVEY_PLAN = {
    "fileType": "Plan",
    "geoFence": {"circles": [], "polygons": [], "version": 2},
    "groundStation": "QGroundControl",
    "mission": {
        "cruiseSpeed": 15, "firmwareType": 12, "globalPlanAltitudeMode": 1, "hoverSpeed": 5,
        "items": [
            {"AMSLAltAboveTerrain": None, "Altitude": 50, "AltitudeMode": 1, "autoContinue": True, "command": 22,
             "doJumpId": 1, "frame": 3, "params": [0, 0, 0, None, 47.3991, 8.5401, 50], "type": "SimpleItem"},
            {"TransectStyleComplexItem": {
                "CameraCalc": {"AdjustedFootprintFrontal": 25, "AdjustedFootprintSide": 25, "CameraName": "Manual",
                               "DistanceToSurface": 50, "DistanceToSurfaceRelative": True, "version": 1},
                "CameraShots": 0, "CameraTriggerInTurnAround": True, "FollowTerrain": False, "HoverAndCapture": False,
                "Items": [], "Refly90Degrees": False, "TurnAroundDistance": 10, "VisualTransectPoints": [],
                "version": 1},
             "angle": 0, "complexItemType": "survey", "entryLocation": 0, "flyAlternateTransects": False,
             "polygon": FIELD, "splitConcavePolygons": False, "type": "ComplexItem", "version": 5},
        ],
        "plannedHomePosition": [47.3991, 8.5401, 420], "vehicleType": 2, "version": 2},
    "rallyPoints": {"points": [], "version": 2},
    "version": 1,
}


def _fence_plan() -> dict:
    doc = json.loads(json.dumps(QGC_SURVEY_PLAN))
    doc["geoFence"]["polygons"] = [{"inclusion": True, "polygon": FIELD, "version": 1},
                                   {"inclusion": False, "polygon": NOFLY, "version": 1}]
    return doc


def _scenario(tmp_path: Path, area: str, no_fly: str = "") -> Path:
    text = f"""
name = "imported"
[frame]
origin_lat_deg = 47.399
origin_lon_deg = 8.54
length_unit = "m"
[area]
{area}
{no_fly}
[fleet]
d_safe_m = 10
[[vehicles]]
name = "q"
type = "multirotor"
speed_m_s = 8
turn_radius_m = 5
altitude_m = 50
footprint = {{ type = "disk", radius_m = 30 }}
entry = {{ lat_deg = 47.3995, lon_deg = 8.5405, heading_deg = 0, t_s = 0 }}
exit = {{ lat_deg = 47.4075, lon_deg = 8.5550, t_min = 20 }}
"""
    p = tmp_path / "s.toml"
    p.write_text(text, encoding="utf-8")
    return p


def test_survey_polygon_becomes_the_area(tmp_path):
    (tmp_path / "survey.plan").write_text(json.dumps(QGC_SURVEY_PLAN, indent=4), encoding="utf-8")
    s = load_scenario(_scenario(tmp_path, 'qgc_plan = "survey.plan"'))
    # 0.009° lat x 0.016° lon at 47.4° N: about 1001 m x 1204 m.
    assert s.problem.area_m2 == pytest.approx(1001 * 1204, rel=0.01)


def test_fence_polygons_give_area_and_no_fly(tmp_path):
    (tmp_path / "fence.plan").write_text(json.dumps(_fence_plan(), indent=4), encoding="utf-8")
    s = load_scenario(_scenario(tmp_path, 'qgc_plan = "fence.plan"',
                                '[[no_fly]]\nname = "tower"\nqgc_plan = "fence.plan"\nlayer = "exclusion"'))
    assert len(s.problem.no_fly) == 1
    assert s.problem.no_fly[0].polygon.area == pytest.approx(222.4 * 226.0, rel=0.02)
    assert s.problem.area.contains(s.problem.no_fly[0].polygon)


def test_plan_with_comment_lines_is_read(tmp_path):
    text = json.dumps(_fence_plan(), indent=4).replace('"fileType"', '// exported by hand\n    "fileType"', 1)
    f = tmp_path / "c.plan"
    f.write_text(text, encoding="utf-8")
    polys = read_polygons(f, kind="qgc_plan")
    assert polys[0][0] == [tuple(p) for p in FIELD]


def test_our_own_plan_export_round_trips_its_fence(tmp_path, paper_scenario):
    from tic3_mav.export.qgc_plan import write_plan
    from tic3_mav.mission import Mission, fence_for_problem

    fence = fence_for_problem(paper_scenario.problem)
    m = Mission("x", 1, "fixed_wing", "ardupilot", 25.5, -90.0, 0.0, 100.0, (), fence)
    f = write_plan(tmp_path / "x.plan", m)
    inc = read_polygons(f, kind="qgc_plan")
    exc = read_polygons(f, kind="qgc_plan", layer="exclusion")
    assert inc[0][0] == [(round(a, 7), round(b, 7)) for a, b in fence[0].vertices_latlon]
    assert len(exc) == 1 and len(exc[0][0]) == 4


def test_geojson_from_a_gis(tmp_path):
    # QGIS-style export: a crs member, MultiPolygon with a hole, 3D coordinates, a feature without geometry.
    ring = [[lon, lat, 0.0] for lat, lon in FIELD] + [[FIELD[0][1], FIELD[0][0], 0.0]]
    hole = [[lon, lat] for lat, lon in NOFLY] + [[NOFLY[0][1], NOFLY[0][0]]]
    gj = {"type": "FeatureCollection", "name": "fields",
          "crs": {"type": "name", "properties": {"name": "urn:ogc:def:crs:OGC:1.3:CRS84"}},
          "features": [
              {"type": "Feature", "properties": {"name": "note"}, "geometry": None},
              {"type": "Feature", "properties": {"name": "north field"},
               "geometry": {"type": "MultiPolygon", "coordinates": [[ring, hole[::-1]]]}}]}
    (tmp_path / "f.geojson").write_text(json.dumps(gj), encoding="utf-8")
    s = load_scenario(_scenario(tmp_path, 'geojson = "f.geojson"\nlayer = "north field"'))
    assert len(s.problem.area.interiors) == 1
    assert s.problem.area_m2 == pytest.approx(1001 * 1204 - 222.4 * 226.0, rel=0.02)


def test_geojson_layer_not_found_lists_names(tmp_path):
    gj = {"type": "Feature", "properties": {"name": "a"},
          "geometry": {"type": "Polygon", "coordinates": [[[8.54, 47.399], [8.556, 47.399], [8.556, 47.408]]]}}
    (tmp_path / "g.geojson").write_text(json.dumps(gj), encoding="utf-8")
    with pytest.raises(ScenarioError, match=r"named 'b' \(feature names: a\)"):
        load_scenario(_scenario(tmp_path, 'geojson = "g.geojson"\nlayer = "b"'))


def test_geojson_with_lat_lon_swapped_is_refused(tmp_path):
    gj = {"type": "Polygon", "coordinates": [[[47.4, 100.0], [47.41, 100.0], [47.41, 100.1]]]}
    f = tmp_path / "bad.geojson"
    f.write_text(json.dumps(gj), encoding="utf-8")
    with pytest.raises(ValueError, match="longitude first"):
        read_polygons(f, kind="geojson")


def test_plan_without_polygons_is_refused(tmp_path):
    doc = json.loads(json.dumps(QGC_SURVEY_PLAN))
    doc["mission"]["items"] = doc["mission"]["items"][:1]
    f = tmp_path / "none.plan"
    f.write_text(json.dumps(doc), encoding="utf-8")
    with pytest.raises(ValueError, match="no inclusion geofence polygon or Survey polygon"):
        read_polygons(f, kind="qgc_plan")
    with pytest.raises(ValueError, match="layer must be"):
        read_polygons(f, kind="qgc_plan", layer="north")
