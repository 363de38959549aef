"""The mock's mission protocol and commands through pymavlink's mavutil (plain MAVLink, no tic3 code)."""

from __future__ import annotations

import time

import pytest
from pymavlink import mavutil

from sim.autopilot import AutopilotOptions, LinkFaults
from sim.mission_protocol import (
    MAV_MISSION_ACCEPTED,
    MAV_MISSION_INVALID_PARAM1,
    MAV_MISSION_OPERATION_CANCELLED,
    MAV_MISSION_UNSUPPORTED,
    MissionProtocolOptions,
)
from sim.testing import running_fleet, sample_mission, spec_for
from tests.sim_gcs import Gcs
from tic3_mav.mission import MissionItem

pytestmark = pytest.mark.sim


def same(a, b) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert x.first_difference(y) is None, (x.seq, x.first_difference(y))


@pytest.fixture
def one_vehicle(request):
    """(fleet, Gcs) for the sample mission's vehicle; options via indirect parametrisation."""
    opts = getattr(request, "param", None) or AutopilotOptions()
    mission = sample_mission()
    with running_fleet([spec_for(mission)], options=opts, paused=True) as fleet:
        gcs = Gcs(fleet.urls()["uav1"])
        try:
            yield fleet, gcs, mission
        finally:
            gcs.close()


def test_heartbeat_identifies_an_ardupilot_plane_autopilot(one_vehicle) -> None:
    _, gcs, _ = one_vehicle
    hb = gcs.hb
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert hb.type == mavutil.mavlink.MAV_TYPE_FIXED_WING
    assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert gcs.c.WIRE_PROTOCOL_VERSION == "2.0" or hb.get_msgbuf()[0] == 0xFD


def test_autopilot_version_capabilities_home_and_unknown_command(one_vehicle) -> None:
    _, gcs, mission = one_vehicle
    ack = gcs.command(512, 148)
    assert ack.result == 0
    v = gcs.recv(["AUTOPILOT_VERSION"], 2)
    for cap in ("MISSION_INT", "MAVLINK2", "MISSION_FENCE", "MISSION_RALLY", "COMMAND_INT"):
        assert v.capabilities & getattr(mavutil.mavlink, f"MAV_PROTOCOL_CAPABILITY_{cap}")
    assert gcs.command(520).result == 0 and gcs.recv(["AUTOPILOT_VERSION"], 2) is not None
    assert gcs.command(512, 242).result == 0
    home = gcs.recv(["HOME_POSITION"], 2)
    assert abs(home.latitude * 1e-7 - mission.home_lat_deg) < 1e-7
    assert gcs.command(31337).result == mavutil.mavlink.MAV_RESULT_UNSUPPORTED


def test_upload_download_clear_for_mission_fence_and_rally(one_vehicle) -> None:
    fleet, gcs, mission = one_vehicle
    for items, mtype in ((mission.items, 0), (mission.fence_items(), 1), (mission.rally_items(), 2)):
        assert gcs.upload(items, mtype) == MAV_MISSION_ACCEPTED
        same(items, gcs.download(mtype))
    gcs.c.mav.mission_clear_all_send(1, 1, 1)
    assert gcs.recv(["MISSION_ACK"]).type == MAV_MISSION_ACCEPTED
    assert gcs.download(0) and fleet.call(lambda: fleet.autopilot(1).missions.plans[1]) == ()


def test_legacy_mission_item_upload_and_request_download(one_vehicle) -> None:
    _, gcs, mission = one_vehicle
    assert gcs.upload(mission.items, 0, legacy=True) == MAV_MISSION_ACCEPTED
    got = gcs.download(0, legacy=True)
    # MISSION_ITEM carries float32 degrees (the reason it is deprecated): one float32 ulp at 47° is 3.8e-6°.
    for a, b in zip(mission.items, got, strict=True):
        assert (a.command, a.frame, a.seq) == (b.command, b.frame, b.seq)
        assert abs(a.x - b.x) <= 40 and abs(a.y - b.y) <= 40


@pytest.mark.parametrize("one_vehicle", [AutopilotOptions(mission=MissionProtocolOptions(reject_item={3: 6}))],
                         indirect=True)
def test_reject_item_k_ends_the_upload_with_that_result_and_keeps_the_old_plan(one_vehicle) -> None:
    _fleet, gcs, mission = one_vehicle
    assert gcs.upload(mission.items[:3], 0) == MAV_MISSION_ACCEPTED
    assert gcs.upload(mission.items, 0) == MAV_MISSION_INVALID_PARAM1
    assert len(gcs.download(0)) == 3


def test_bad_items_get_the_matching_mission_result(one_vehicle) -> None:
    _, gcs, mission = one_vehicle
    bad = list(mission.items)
    bad[2] = MissionItem(2, 3, 4242, 0, 1, 0, 0, 0, 0, bad[2].x, bad[2].y, 10.0)
    assert gcs.upload(tuple(bad), 0) == MAV_MISSION_UNSUPPORTED
    frame_bad = list(mission.items)
    frame_bad[1] = MissionItem(1, 1, 16, 0, 1, 0, 0, 0, 0, 0, 0, 10.0)  # MAV_FRAME_LOCAL_NED
    assert gcs.upload(tuple(frame_bad), 0) == 2  # MAV_MISSION_UNSUPPORTED_FRAME
    fence = list(mission.fence_items())
    fence[0] = MissionItem(0, 0, 5001, 0, 1, 2.0, 0, 0, 0, fence[0].x, fence[0].y, 0.0, 1)
    assert gcs.upload(tuple(fence), 1) == MAV_MISSION_INVALID_PARAM1


def test_vehicle_rerequests_a_lost_item_and_cancels_after_its_retries(one_vehicle) -> None:
    _, gcs, _mission = one_vehicle
    gcs.c.mav.mission_count_send(1, 1, 3, 0)
    seen = []
    t0 = time.monotonic()
    while True:
        m = gcs.recv(["MISSION_REQUEST_INT", "MISSION_ACK"], 10)
        assert m is not None
        if m.get_type() == "MISSION_ACK":
            assert m.type == MAV_MISSION_OPERATION_CANCELLED
            break
        seen.append(m.seq)
    assert seen == [0] * len(seen) and len(seen) == 1 + MissionProtocolOptions().max_retries
    # it waited its item timeout before each re-request (a timer never fires early; a loaded machine only
    # makes it later, which is no failure of the protocol: the count of re-requests above is the check)
    assert time.monotonic() - t0 >= 0.9 * MissionProtocolOptions().item_timeout_s * MissionProtocolOptions().max_retries


def test_mavutil_uploads_starts_and_follows_the_mission_to_the_end(one_vehicle) -> None:
    fleet, gcs, mission = one_vehicle
    assert gcs.upload(mission.items, 0) == MAV_MISSION_ACCEPTED
    assert gcs.command(400, 1).result == 0
    assert gcs.command(300, 0, len(mission.items) - 1).result == 0
    fleet.resume()
    reached = []
    states = set()
    end = time.monotonic() + 30
    while time.monotonic() < end:
        m = gcs.recv(["MISSION_ITEM_REACHED", "MISSION_CURRENT", "HEARTBEAT"], 1)
        if m is None:
            continue
        if m.get_type() == "MISSION_ITEM_REACHED":
            reached.append(m.seq)
        elif m.get_type() == "HEARTBEAT":
            states.add(m.custom_mode)
        elif m.mission_state == 5:
            assert m.seq == len(mission.items) - 1 and m.total == len(mission.items) - 1
            break
    else:
        raise AssertionError(f"mission never completed; reached {reached}")
    assert reached[-1] == len(mission.items) - 1 and reached == sorted(set(reached))
    assert 10 in states  # ArduPlane AUTO


@pytest.mark.parametrize("one_vehicle", [AutopilotOptions(faults=LinkFaults(0.2, 0.2, seed=3))], indirect=True)
def test_plain_protocol_upload_survives_20_percent_loss_both_ways(one_vehicle) -> None:
    fleet, gcs, _mission = one_vehicle
    items = sample_mission(legs=8).items
    assert gcs.upload(items, 0, timeout_s=0.5) == MAV_MISSION_ACCEPTED
    same(items, gcs.download(0, timeout_s=0.3))
    c = fleet.call(lambda: dict(fleet.autopilot(1).counters))
    assert c["rx_dropped"] > 5 and c["tx_dropped"] > 5


def test_rtl_land_loiter_commands_change_mode() -> None:
    mission = sample_mission(kind="multirotor", speed_m_s=8.0)
    # speed-up, not lock-step: this client does not read while it waits, and lock-step would wait for it
    with running_fleet([spec_for(mission)], speedup=40.0) as fleet:
        gcs = Gcs(fleet.urls()["uav1"])
        try:
            assert gcs.upload(mission.items, 0) == 0
            assert gcs.command(300).result == 0
            assert fleet.wait_until(lambda f: f.autopilot(1).model.state.alt_m > 50, timeout_s=10)
            assert gcs.command(17).result == 0 and fleet.call(lambda: fleet.autopilot(1).mode) == "LOITER"
            assert gcs.command(20).result == 0 and fleet.call(lambda: fleet.autopilot(1).mode) == "RTL"
            assert fleet.wait_until(lambda f: not f.autopilot(1).armed, timeout_s=20), "RTL should land and disarm"
            ap = fleet.autopilot(1)
            assert fleet.call(lambda: (abs(ap.model.state.x_m) < 1.5 and abs(ap.model.state.y_m) < 1.5))
        finally:
            gcs.close()
