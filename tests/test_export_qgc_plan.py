"""QGroundControl .plan export, proven with MAVSDK's importer (ArduPilot and PX4 systems) and our reader."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import pytest

from tests.mavsdk_ground import from_mavsdk, mavsdk_ground_station, same_content
from tests.mission_fixtures import mixed_scenario, synthetic_plan
from tic3_mav.errors import ExportError
from tic3_mav.export.bundle import prepare_export
from tic3_mav.export.qgc_plan import plan_text, read_plan, read_plan_text, write_plan
from tic3_mav.mission import (
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    Mission,
    fence_from_items,
)


@pytest.fixture(scope="module", params=["paper", "mixed"])
def exports(request, paper_scenario, tmp_path_factory):
    """Missions for both firmwares: the paper fleet (fixed wings, a boat) or the mixed one (with a multirotor)."""
    s = paper_scenario if request.param == "paper" else mixed_scenario(tmp_path_factory.mktemp("mixed"))
    p = s.problem
    plan = synthetic_plan(p)
    return {fw: prepare_export(p, plan, firmware=fw) for fw in ("ardupilot", "px4")}


@pytest.fixture(scope="module")
def ardupilot_gcs():
    with mavsdk_ground_station(autopilot=3) as gs:
        yield gs


@pytest.fixture(scope="module")
def px4_gcs():
    with mavsdk_ground_station(autopilot=12) as gs:
        yield gs


def _assert_fence(mission: Mission, geofence_items: list) -> None:
    items = [from_mavsdk(i) for i in geofence_items]
    assert {i.command for i in items} <= {MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                                         MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION}
    back = fence_from_items(items)
    assert len(back) == len(mission.fence)
    for a, b in zip(back, mission.fence, strict=True):
        assert a.inclusion == b.inclusion
        assert len(a.vertices_latlon) == len(b.vertices_latlon)
        for (la, lo), (lb, lob) in zip(a.vertices_latlon, b.vertices_latlon, strict=True):
            assert round(la * 1e7) == round(lb * 1e7) and round(lo * 1e7) == round(lob * 1e7)


def test_mavsdk_imports_ardupilot_plan_item_by_item(exports, ardupilot_gcs, tmp_path: Path):
    for ve in exports["ardupilot"].vehicles:
        m = ve.mission
        f = write_plan(tmp_path / f"{m.vehicle}.plan", m)
        data = ardupilot_gcs.mission_raw.import_qgroundcontrol_mission(str(f))
        got = [from_mavsdk(i) for i in data.mission_items]
        assert len(got) == len(m.items), m.vehicle
        # ArduPilot: MAVSDK rebuilds home (seq 0) from plannedHomePosition, frame GLOBAL(_INT).
        assert got[0].command == 16 and got[0].frame in (0, 5)
        assert (got[0].x, got[0].y) == (m.items[0].x, m.items[0].y)
        assert math.isclose(got[0].z, m.home_alt_amsl_m, abs_tol=1e-3)
        for a, b in zip(got[1:], m.items[1:], strict=True):
            assert a.seq == b.seq
            assert a.current == b.current
            assert same_content(a, b) is None, (m.vehicle, b.seq, same_content(a, b))
        assert sum(i.current for i in got) == 1
        _assert_fence(m, data.geofence_items)
        assert data.rally_items == []


def test_mavsdk_imports_px4_plan_item_by_item(exports, px4_gcs, tmp_path: Path):
    for ve in exports["px4"].vehicles:
        m = ve.mission
        assert m.items[0].command != 16 or m.kind == "fixed_wing"  # no home item; a wing starts at a waypoint
        f = write_plan(tmp_path / f"{m.vehicle}.plan", m)
        data = px4_gcs.mission_raw.import_qgroundcontrol_mission(str(f))
        got = [from_mavsdk(i) for i in data.mission_items]
        assert len(got) == len(m.items), m.vehicle  # PX4: no home item
        for a, b in zip(got, m.items, strict=True):
            assert (a.seq, a.current) == (b.seq, b.current)
            assert same_content(a, b) is None, (m.vehicle, b.seq, same_content(a, b))
        _assert_fence(m, data.geofence_items)


def test_plan_structure_is_what_qgc_writes(paper_scenario):
    m = prepare_export(paper_scenario.problem, synthetic_plan(paper_scenario.problem)).vehicle("uav1").mission
    doc = json.loads(plan_text(m))
    assert doc["fileType"] == "Plan" and doc["version"] == 1 and doc["groundStation"] == "QGroundControl"
    ms = doc["mission"]
    assert ms["version"] == 2 and ms["firmwareType"] == 3 and ms["vehicleType"] == 1
    assert ms["globalPlanAltitudeMode"] == 1 and ms["cruiseSpeed"] == 111
    assert len(ms["plannedHomePosition"]) == 3
    assert doc["geoFence"]["version"] == 2 and doc["rallyPoints"]["version"] == 2
    assert [p["inclusion"] for p in doc["geoFence"]["polygons"]] == [True, False]
    for k, it in enumerate(ms["items"]):
        assert it["type"] == "SimpleItem" and it["doJumpId"] == k + 1
        assert it["autoContinue"] is True  # a JSON boolean: MAVSDK reads an integer 1 as 0
        assert len(it["params"]) == 7
    wp = next(it for it in ms["items"] if it["command"] == 16)
    assert wp["params"][3] is None  # yaw NaN -> null
    assert wp["AltitudeMode"] == 1 and wp["Altitude"] == 3000 and wp["frame"] == 3
    speed = next(it for it in ms["items"] if it["command"] == 178)
    assert speed["frame"] == 2 and "Altitude" not in speed and speed["params"][:3] == [0, 111, -1]
    assert "NaN" not in plan_text(m)


def test_plan_round_trip_is_exact(exports, tmp_path: Path):
    for fw in ("ardupilot", "px4"):
        for ve in exports[fw].vehicles:
            m = ve.mission
            back = read_plan(write_plan(tmp_path / f"{fw}-{m.vehicle}.plan", m), vehicle=m.vehicle, sysid=m.sysid)
            assert back.firmware == fw and back.kind == m.kind
            assert len(back.items) == len(m.items)
            for a, b in zip(back.items, m.items, strict=True):
                assert a.same_as(b), (fw, m.vehicle, a.first_difference(b))
            assert back.fence == tuple(replace(p, vertices_latlon=tuple((round(a, 7), round(b, 7))
                                                                        for a, b in p.vertices_latlon))
                                       for p in m.fence)


def test_mavsdk_rejects_what_we_reject_too(ardupilot_gcs):
    """An integer autoContinue is silently read as 0 by MAVSDK (the mission would stop at that item): our
    writer never emits it, and our reader refuses it with a message instead of uploading a stalling mission."""
    doc = {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
           "mission": {"version": 2, "firmwareType": 3, "vehicleType": 2, "cruiseSpeed": 5, "hoverSpeed": 5,
                       "plannedHomePosition": [47.0, 8.0, 400], "globalPlanAltitudeMode": 1,
                       "items": [{"type": "SimpleItem", "autoContinue": 1, "command": 16, "doJumpId": 1,
                                  "frame": 3, "params": [0, 0, 0, None, 47.001, 8.001, 50]}]},
           "geoFence": {"version": 2, "polygons": [], "circles": []}, "rallyPoints": {"version": 2, "points": []}}
    text = json.dumps(doc)
    got = ardupilot_gcs.mission_raw.import_qgroundcontrol_mission_from_string(text)
    assert got.mission_items[1].autocontinue == 0
    with pytest.raises(ExportError, match=r"items\[0\]\.autoContinue must be true or false .*got 1"):
        read_plan_text(text, vehicle="x")
    doc["mission"]["items"][0]["autoContinue"] = True
    assert read_plan_text(json.dumps(doc), vehicle="x").items[1].autocontinue == 1


@pytest.mark.parametrize("text, msg", [
    ("{", "not valid JSON"),
    ('{"fileType": "Mission"}', "fileType"),
    ('{"fileType": "Plan"}', "mission.items"),
    ('{"fileType": "Plan", "mission": {"items": [{"type": "ComplexItem"}]}}', "SimpleItem"),
    ('{"fileType": "Plan", "mission": {"items": [{"type": "SimpleItem", "params": [1]}]}}', "7 numbers"),
    # hand-edited files: every mistake is a message naming the item, never a traceback
    ('{"fileType": "Plan", "mission": {"items": [{"type": "SimpleItem", "command": 16, "autoContinue": true, '
     '"params": [0, 0, 0, 0, 47, 8, 50]}]}}', r"items\[0\] has no 'frame'"),
    ('{"fileType": "Plan", "mission": {"items": [{"type": "SimpleItem", "frame": 3, "command": 16, '
     '"autoContinue": true, "params": [0, 0, 0, null, null, 8, 50]}]}}', "has no latitude/longitude"),
    ('{"fileType": "Plan", "mission": {"items": [{"type": "SimpleItem", "frame": "x", "command": 16, '
     '"autoContinue": true, "params": [0, 0, 0, null, 47, 8, 50]}]}}', "must be integers"),
    ('{"fileType": "Plan", "mission": {"firmwareType": "px4", "items": []}}', "firmwareType"),
    ('{"fileType": "Plan", "mission": {"plannedHomePosition": [null, 8, 0], "items": []}}', "plannedHomePosition"),
    ('{"fileType": "Plan", "mission": {"items": []}, "geoFence": {"polygons": [7]}}', r"geoFence\.polygons\[0\]"),
    ('{"fileType": "Plan", "mission": {"items": []}, "rallyPoints": {"points": [[1, 2]]}}', "rallyPoints"),
])
def test_reader_names_the_problem(text, msg):
    with pytest.raises(ExportError, match=msg):
        read_plan_text(text, vehicle="v", source="f.plan")


def test_rally_points_come_back_from_mavsdk(exports, ardupilot_gcs, tmp_path: Path):
    from tic3_mav.mission import RallyPoint

    m = exports["ardupilot"].vehicles[0].mission
    m = replace(m, rally=(RallyPoint(m.home_lat_deg + 0.01, m.home_lon_deg, 80.0),
                          RallyPoint(m.home_lat_deg, m.home_lon_deg + 0.01, 90.0)))
    data = ardupilot_gcs.mission_raw.import_qgroundcontrol_mission(str(write_plan(tmp_path / "r.plan", m)))
    got = [from_mavsdk(i) for i in data.rally_items]
    want = m.rally_items()
    assert len(got) == 2
    for a, b in zip(got, want, strict=True):
        assert (a.x, a.y, a.command) == (b.x, b.y, b.command) and math.isclose(a.z, b.z)
