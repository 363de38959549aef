"""The mock autopilot in flight as ArduPilot / PX4 are: a mission uploaded while flying AUTO replaces the old one
without a stop or a mode change (ArduPlane keeps its loaded target and index, ArduCopter restarts the current
index with its new content, PX4 jumps to the item marked current), MISSION_SET_CURRENT moves onto the new route,
and DO_CHANGE_SPEED follows ArduPlane's rules. Driven by a plain pymavlink ground station."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from sim.testing import running_fleet, sample_mission, spec_for
from tests.sim_gcs import Gcs
from tic3_mav.geo import LocalFrame
from tic3_mav.mission import deg_to_e7

pytestmark = pytest.mark.sim


def _run_to(fleet, t_s: float) -> None:
    fleet.hold_at(t_s)
    fleet.resume()
    assert fleet.wait_until(lambda f: f.paused, timeout_s=30.0)


def _moved(m, dx_m: float):
    """``m`` with every positional item after home shifted ``dx_m`` east (a different route)."""
    frame = LocalFrame.at(m.home_lat_deg, m.home_lon_deg)
    items = []
    for it in m.items:
        if it.seq > 0 and (it.x or it.y):
            x, y = frame.point_to_local(it.lat_deg, it.lon_deg)
            lat, lon = frame.point_to_wgs84(x + dx_m, y)
            it = replace(it, x=deg_to_e7(lat), y=deg_to_e7(lon))
        items.append(replace(it, current=0))
    return replace(m, items=tuple(items))


def _start(g: Gcs, fleet, m) -> None:
    assert g.upload(m.items) == 0
    assert g.command(300, 0, 0).result == 0  # MISSION_START (arms)


def test_arduplane_keeps_its_target_and_index_on_an_in_flight_upload_then_set_current_moves_it() -> None:
    m = sample_mission(kind="fixed_wing", legs=6, leg_m=800.0)
    with running_fleet([spec_for(m)], speedup=50.0, paused=True) as fleet:
        g = Gcs(fleet.urls()["uav1"])
        try:
            _start(g, fleet, m)
            _run_to(fleet, 60.0)
            ap = fleet.autopilot("uav1")
            seq0, target0 = fleet.call(lambda: (ap.model.current_seq, ap.model._target))
            assert seq0 >= 3 and ap.mode == "AUTO"
            new = _moved(m, 3000.0)
            assert g.upload(new.items) == 0
            seq1, target1 = fleet.call(lambda: (ap.model.current_seq, ap.model._target))
            assert ap.mode == "AUTO" and seq1 == seq0 and target1 is target0  # still flying the loaded target
            assert [it.x for it in g.download()] == [it.x for it in ap.mission_items]
            assert ap.mission_items[seq0].x == new.items[seq0].x
            # MISSION_SET_CURRENT (the message) onto the new route's next leg
            g.c.mav.mission_set_current_send(g.target, 1, seq0 + 1)
            cur = None
            for _ in range(20):
                cur = g.recv(["MISSION_CURRENT"], 1.0)
                if cur is not None and cur.seq == seq0 + 1:
                    break
            assert cur is not None and cur.seq == seq0 + 1 and cur.mission_state == 3  # active
            _run_to(fleet, 200.0)
            st = fleet.call(lambda: ap.model.state)
            assert ap.mode == "AUTO" and st.x_m > 1500.0, "the vehicle should be on the route moved 3 km east"
        finally:
            g.close()


def test_arducopter_restarts_the_current_index_with_its_new_content() -> None:
    m = sample_mission(kind="multirotor", legs=4, leg_m=400.0, speed_m_s=10.0)
    with running_fleet([spec_for(m)], speedup=50.0, paused=True) as fleet:
        g = Gcs(fleet.urls()["uav1"])
        try:
            _start(g, fleet, m)
            _run_to(fleet, 40.0)
            ap = fleet.autopilot("uav1")
            seq0 = fleet.call(lambda: ap.model.current_seq)
            new = _moved(m, 500.0)
            assert g.upload(new.items) == 0
            seq1, target = fleet.call(lambda: (ap.model.current_seq, ap.model._target))
            assert seq1 == seq0 and target is None  # re-targeted at the same index
            _run_to(fleet, 45.0)
            tgt = fleet.call(lambda: ap.model._target)
            x_new, _y, _ = fleet.call(lambda: ap.model.item_local(new.items[seq0]))
            assert tgt is not None and tgt.seq == seq0 and math.isclose(tgt.x_m, x_new, abs_tol=1e-6)
        finally:
            g.close()


def test_px4_jumps_to_the_uploaded_item_marked_current() -> None:
    m = sample_mission(kind="multirotor", firmware="px4", legs=4, leg_m=400.0, speed_m_s=10.0)
    with running_fleet([spec_for(m)], speedup=50.0, paused=True) as fleet:
        g = Gcs(fleet.urls()["uav1"])
        try:
            assert g.upload(m.items) == 0
            assert g.command(176, 1, 4, 4).result == 0  # AUTO.MISSION
            _run_to(fleet, 20.0)
            ap = fleet.autopilot("uav1")
            new = _moved(m, 200.0)
            items = tuple(replace(it, current=int(it.seq == 6)) for it in new.items)
            assert g.upload(items) == 0
            assert fleet.call(lambda: ap.model.current_seq) == 6 and ap.mode == "AUTO"
        finally:
            g.close()


def test_do_change_speed_follows_arduplane_rules() -> None:
    m = sample_mission(kind="fixed_wing", speed_m_s=20.0)
    with running_fleet([spec_for(m)], speedup=50.0, paused=True) as fleet:
        g = Gcs(fleet.urls()["uav1"])
        try:
            FAILED, ACCEPTED = 4, 0
            assert g.command(178, 0, 24.0, -1).result == FAILED  # not in AUTO / GUIDED: a GCS speed is ignored
            _start(g, fleet, m)
            ap = fleet.autopilot("uav1")
            assert g.command(178, 0, 24.0, -1).result == ACCEPTED
            assert fleet.call(lambda: ap.model.speed_setpoint_m_s) == 24.0
            assert g.command(178, 0, 45.0, -1).result == FAILED  # above AIRSPEED_MAX (1.5 x cruise)
            assert g.command(178, 0, -2.0, -1).result == ACCEPTED  # back to cruise
            assert fleet.call(lambda: ap.model.speed_setpoint_m_s) == 20.0
            _run_to(fleet, 10.0)
            hud = g.recv(["VFR_HUD"], 3.0)
            assert hud is not None and hud.airspeed == pytest.approx(20.0, abs=0.5)
        finally:
            g.close()


def test_a_cleared_or_restarted_mission_on_the_ground_still_starts_at_the_first_item() -> None:
    m = sample_mission(kind="surface", legs=2)
    with running_fleet([spec_for(m)], paused=True) as fleet:
        g = Gcs(fleet.urls()["uav1"])
        try:
            assert g.upload(m.items) == 0
            assert g.upload(_moved(m, 50.0).items) == 0
            ap = fleet.autopilot("uav1")
            assert fleet.call(lambda: ap.model.current_seq) == ap.model.first_seq
        finally:
            g.close()


