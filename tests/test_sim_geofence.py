"""The mock autopilot's geofence: breaches recorded (which polygon, when, how far), reported in the replay;
with fence_action="rtl" a pre-arm check (STATUSTEXT + COMMAND_ACK DENIED) and RTL on a breach."""

from __future__ import annotations

from dataclasses import replace

import pytest
from pymavlink import mavutil

from sim.autopilot import AutopilotOptions
from sim.geofence import FenceMonitor
from sim.testing import running_fleet, sample_mission, spec_for
from tests.sim_gcs import Gcs
from tic3_mav.fly.document import replay_document
from tic3_mav.fly.replay import run_replay
from tic3_mav.geo import LocalFrame
from tic3_mav.mission import MAV_MISSION_TYPE_FENCE, FencePolygon

pytestmark = pytest.mark.sim


def _square(frame: LocalFrame, x0: float, y0: float, x1: float, y1: float, *, inclusion: bool) -> FencePolygon:
    return FencePolygon(inclusion, tuple(frame.point_to_wgs84(x, y) for x, y in
                                         [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]))


def test_fence_monitor_records_each_breach_with_polygon_times_and_depth() -> None:
    m = sample_mission()
    frame = LocalFrame.at(m.home_lat_deg, m.home_lon_deg)
    fence = (_square(frame, -100, -100, 100, 100, inclusion=True), _square(frame, 20, -10, 40, 10, inclusion=False))
    fm = FenceMonitor.from_items(replace(m, fence=fence).fence_items(), frame)
    assert fm.violated(0.0, 0.0) == [] and fm.violated(30.0, 0.0) == [1] and fm.violated(130.0, 0.0) == [0]
    started = []
    for t, x in enumerate([0, 10, 25, 30, 35, 50, 90, 110, 120, 90]):
        started += fm.update(float(t), float(x), 0.0)
    assert [(b.polygon, b.start_t_s) for b in started] == [(1, 2.0), (0, 7.0)]
    b1, b0 = fm.breaches
    assert (b1.polygon, b1.inclusion, b1.start_t_s, b1.end_t_s) == (1, False, 2.0, 5.0)
    assert b1.depth_m == pytest.approx(10.0, abs=0.1)  # at x = 30 the exclusion boundary is 10 m away
    assert (b0.polygon, b0.inclusion, b0.start_t_s, b0.end_t_s) == (0, True, 7.0, 9.0)
    assert b0.depth_m == pytest.approx(20.0, abs=0.1)


def test_a_flight_through_an_exclusion_zone_is_a_failed_geofence_check() -> None:
    """The sample lawnmower's first leg runs x = 0 from y = 0 to 600 m: an exclusion zone across it is
    crossed and reported (default fence_action: report only, the mission still completes)."""
    m = sample_mission(kind="surface", speed_m_s=10.0, legs=2)
    frame = LocalFrame.at(m.home_lat_deg, m.home_lon_deg)
    fence = (m.fence[0], _square(frame, -30, 200, 30, 260, inclusion=False))
    r = run_replay(None, None, [replace(m, fence=fence)], sim_time_limit_s=600.0, wall_time_limit_s=60.0)
    assert r.all_complete
    v = r.vehicles[0]
    assert v.fence_polygons == 2 and len(v.fence_breaches) == 1
    b = v.fence_breaches[0]
    assert b.polygon == 1 and not b.inclusion and 15.0 < b.start_t_s < 30.0 and b.end_t_s is not None
    assert b.depth_m == pytest.approx(30.0, abs=3.0)
    assert [c.name for c in r.failed_checks] == ["geofence"]
    doc = replay_document(r)
    assert doc["vehicles"][0]["fence_breaches"][0]["kind"] == "exclusion"
    assert {c["name"]: c["ok"] for c in doc["checks"]} == {"geofence": False}
    # the same flight with its own fence only: nothing breached
    ok = run_replay(None, None, [m], sim_time_limit_s=600.0, wall_time_limit_s=60.0)
    assert ok.vehicles[0].fence_breaches == () and ok.failed_checks == ()


def _upload_fence(g: Gcs, m) -> None:
    assert g.upload(m.fence_items(), MAV_MISSION_TYPE_FENCE) == 0


def _statustexts(g: Gcs, timeout_s: float = 1.0) -> list[str]:
    out = []
    while (msg := g.recv(["STATUSTEXT"], timeout_s)) is not None:
        out.append(msg.text)
        timeout_s = 0.2
    return out


def test_arming_inside_an_exclusion_zone_is_denied_when_the_fence_is_enforced() -> None:
    m = sample_mission(kind="multirotor", speed_m_s=5.0)
    frame = LocalFrame.at(m.home_lat_deg, m.home_lon_deg)
    m = replace(m, fence=(m.fence[0], _square(frame, -20, -20, 20, 20, inclusion=False)))  # home inside
    enforce = AutopilotOptions(fence_action="rtl")
    with running_fleet([spec_for(m)], options=enforce, speedup=1.0) as fleet:
        g = Gcs(fleet.urls()["uav1"])
        try:
            _upload_fence(g, m)
            g.c.mav.command_long_send(g.target, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            texts, ack = [], None
            while ack is None and (msg := g.recv(["STATUSTEXT", "COMMAND_ACK"], 2.0)) is not None:
                if msg.get_type() == "STATUSTEXT":
                    texts.append(msg.text)
                elif msg.command == 400:
                    ack = msg
            assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_DENIED
            assert any("PreArm: vehicle inside exclusion fence 1" in t for t in texts), texts
            assert g.upload(m.items) == 0
            assert g.command(300).result == mavutil.mavlink.MAV_RESULT_DENIED  # MISSION_START would arm too
            assert not fleet.call(lambda: fleet.autopilot(1).armed)
        finally:
            g.close()
    with running_fleet([spec_for(m)], speedup=1.0) as fleet:  # default: report only, arming allowed
        g = Gcs(fleet.urls()["uav1"])
        try:
            _upload_fence(g, m)
            assert g.command(400, 1).result == mavutil.mavlink.MAV_RESULT_ACCEPTED
        finally:
            g.close()


def test_fence_action_rtl_returns_on_a_breach() -> None:
    m = sample_mission(kind="surface", speed_m_s=10.0, legs=2)
    frame = LocalFrame.at(m.home_lat_deg, m.home_lon_deg)
    m = replace(m, fence=(m.fence[0], _square(frame, -30, 200, 30, 260, inclusion=False)))
    with running_fleet([spec_for(m)], options=AutopilotOptions(fence_action="rtl")) as fleet:
        g = Gcs(fleet.urls()["uav1"])
        try:
            _upload_fence(g, m)
            assert g.upload(m.items) == 0
            assert g.command(300).result == mavutil.mavlink.MAV_RESULT_ACCEPTED
            ap = fleet.autopilot(1)
            assert fleet.wait_until(lambda f: bool(ap.fence_breaches), timeout_s=20.0)
            assert fleet.call(lambda: ap.mode) == "RTL"
            assert any("Fence breach: exclusion polygon 1" in t for t in _statustexts(g, 2.0))
        finally:
            g.close()


def test_fence_action_must_be_known() -> None:
    with pytest.raises(ValueError, match="fence_action"):
        AutopilotOptions(fence_action="explode")
