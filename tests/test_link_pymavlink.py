"""The pymavlink mission-protocol client, proved against MAVSDK's MissionRawServer and a test double."""

from __future__ import annotations

import math
import os
import threading
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from tests.link_double import Behaviour, DoubleAutopilot, free_port, make_mission
from tic3_mav import link
from tic3_mav.errors import LinkError
from tic3_mav.link.mavlink_io import MavlinkLink
from tic3_mav.link.pymavlink_transport import ProtocolTiming
from tic3_mav.mission import MissionItem

FAST = ProtocolTiming(default_timeout_s=0.3, item_timeout_s=0.1, retries=2, command_timeout_s=0.4,
                      command_retries=1)
#: How many times its own budget a failing transfer may take before a test calls it hung: a ratio, so a
#: loaded 2-core machine (sockets and threads starved for seconds) cannot fail a test of the protocol.
SLACK = 10.0


def transfer_budget_s(t: ProtocolTiming, *, attempts: int) -> float:
    """What the protocol may spend on a transfer that fails: each attempt's silence before giving up (the
    spec's resends x item timeout, and the first answer's timeout), then the clear it tries."""
    return attempts * (t.item_budget_s + t.default_timeout_s) + (t.retries + 1) * t.default_timeout_s


@pytest.fixture(autouse=True)
def _no_thread_left(request):
    """Against the test double, the client's reader threads end with the transfer (checked after the doubles
    are closed)."""
    if "autopilot_double" not in request.fixturenames:
        yield
        return
    before = threading.active_count()
    yield
    assert threading.active_count() <= before


def _up(mission, d, **kw):
    kw.setdefault("timing", FAST)
    kw.setdefault("timeout_s", 3.0)
    kw.setdefault("transfer_retries", 1)
    return link.upload(mission, d.url_for_gcs, via="pymavlink", **kw)


# ---- proved against code no one here wrote ---------------------------------------------------------------

@pytest.fixture
def mission_raw_server():
    from mavsdk import ComponentType, Configuration, Mavsdk, log_subscribe
    from mavsdk.plugins.mission_raw_server import MissionRawServer
    log_subscribe(lambda *a: True)
    port = free_port()
    srv = Mavsdk(Configuration.create_with_component_type(ComponentType.AUTOPILOT))
    assert srv.add_any_connection(f"udpin://127.0.0.1:{port}") == 0
    server = MissionRawServer(srv.server_component())
    received: list = []
    done = threading.Event()

    def on_mission(result, plan, _ud):
        received.append((result, plan.mission_items))
        done.set()

    server.subscribe_incoming_mission(on_mission)
    yield f"udpout://127.0.0.1:{port}", received, done
    srv.destroy()


def test_pymavlink_upload_to_mavsdk_mission_raw_server_receives_exactly_the_items(mission_raw_server):
    url, received, done = mission_raw_server
    mission = make_mission(n=60, fence=False, rally=False)
    progress: list[link.TransferProgress] = []
    r = link.upload(mission, url, via="pymavlink", timeout_s=5.0, progress=progress.append)
    assert done.wait(3.0)
    result, items = received[0]
    assert result.name == "SUCCESS"
    assert len(items) == len(mission.items)
    for want, got in zip(mission.items, items, strict=True):
        got_item = MissionItem(got.seq, got.frame, got.command, got.current, got.autocontinue, got.param1,
                               got.param2, got.param3, got.param4, got.x, got.y, got.z, got.mission_type)
        assert want.first_difference(got_item) is None, (want.seq, want.first_difference(got_item))
    assert r.verified is True and r.mission_items == 60  # MissionRawServer also serves the download
    sent = [p.done for p in progress if p.stage == "mission"]
    assert sent == list(range(1, 61))


# ---- against the test double ----------------------------------------------------------------------------

@pytest.mark.parametrize("tcp", [False, True])
def test_upload_mission_fence_rally_and_verify(autopilot_double, tcp):
    d = autopilot_double(tcp=tcp)
    m = make_mission()
    r = _up(m, d)
    assert (r.mission_items, r.fence_items, r.rally_items) == (40, 7, 1)
    assert r.verified is True and r.difference is None and r.via == "pymavlink"
    assert len(d.state.stored[0]) == 40 and len(d.state.stored[1]) == 7 and len(d.state.stored[2]) == 1
    assert d.state.stored[1][0][2] == 5001 and d.state.stored[1][4][2] == 5002


def test_ardupilot_home_at_seq0_is_overwritten_and_not_compared(autopilot_double):
    d = autopilot_double(Behaviour(autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                   home_overwrite=(473900000, 85400000, 401.5)))
    m = make_mission(firmware="ardupilot")
    r = _up(m, d)
    assert r.verified is True
    assert "seq 0 (home) not compared" in r.verify_note
    assert d.state.stored[0][0][9] == 473900000  # the vehicle's own home, not ours


def test_verification_reports_first_difference_and_clears(autopilot_double):
    # A PX4 vehicle that rewrites seq 0 the way ArduPilot does: not expected for PX4, so it is a difference.
    d = autopilot_double(Behaviour(home_overwrite=(473900000, 85400000, 401.5)))
    with pytest.raises(link.VerificationError) as e:
        _up(make_mission(firmware="px4"), d)
    msg = str(e.value)
    assert "verification failed: mission seq 0 (command 16)" in msg and "cleared" in msg
    assert e.value.result is not None and e.value.result.verified is False
    assert 0 in d.state.clears


def test_no_heartbeat_names_endpoint_and_what_was_heard(autopilot_double):
    d = autopilot_double(Behaviour(silent=True))
    t = time.monotonic()
    with pytest.raises(link.NoHeartbeatError) as e:
        _up(make_mission(), d, timeout_s=0.6)
    # gave up on its own timeout, not a longer one of its own: a ratio to that budget (not seconds)
    assert time.monotonic() - t < SLACK * 0.6
    assert f"udpout://127.0.0.1:{d.port}: no autopilot heartbeat within 0.6 s; heard nothing" in str(e.value)


def test_no_heartbeat_lists_non_autopilot_heard(autopilot_double):
    d = autopilot_double(Behaviour(sysid=7, compid=190, autopilot=mavlink.MAV_AUTOPILOT_INVALID, mav_type=6))
    with pytest.raises(link.NoHeartbeatError) as e:
        _up(make_mission(), d, timeout_s=1.2)
    assert "heard sysid 7 comp 190 (GCS)" in str(e.value)


def test_sysid_mismatch_then_override(autopilot_double):
    d = autopilot_double(Behaviour(sysid=3))
    with pytest.raises(link.SysidMismatchError) as e:
        _up(make_mission(sysid=1), d)
    msg = str(e.value)
    assert "system id 3" in msg and "plan names sysid 1" in msg and "--sysid 3" in msg
    assert d.state.received_count == 0
    r = _up(make_mission(sysid=1), d, sysid=3)
    assert r.sysid == 3 and r.verified


def test_item_rejected_names_result_seq_command_and_clears(autopilot_double):
    d = autopilot_double(Behaviour(reject_seq=5, reject_result=mavlink.MAV_MISSION_INVALID_PARAM2))
    with pytest.raises(link.ItemRejectedError) as e:
        _up(make_mission(), d)
    msg = str(e.value)
    assert "rejected mission item seq 5 (NAV_WAYPOINT, command 16) with MAV_MISSION_INVALID_PARAM2" in msg
    assert "The partial mission was cleared" in msg
    assert e.value.seq == 5 and e.value.command == 16 and e.value.result == "MAV_MISSION_INVALID_PARAM2"
    assert d.state.clears == [0] and d.state.stored[0] == []


def test_link_drop_mid_transfer_retries_then_says_partial_mission(autopilot_double):
    d = autopilot_double(Behaviour(drop_after_seq=10))
    t = time.monotonic()
    with pytest.raises(link.LinkLostError) as e:
        _up(make_mission(), d)
    msg = str(e.value)
    assert "link lost during mission upload: no answer after item 11/40" in msg
    assert "Gave up after 2 attempts" in msg
    assert "may hold a partial mission" in msg and "clearing it failed" in msg
    assert time.monotonic() - t < SLACK * transfer_budget_s(FAST, attempts=2)


def test_fence_not_supported_by_capabilities_uploads_nothing(autopilot_double):
    caps = Behaviour().capabilities & ~mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    d = autopilot_double(Behaviour(capabilities=caps))
    with pytest.raises(link.FenceNotSupportedError) as e:
        _up(make_mission(), d)
    assert "does not support geofences" in str(e.value) and "--no-fence" in str(e.value)
    assert d.state.received_count == 0
    r = _up(make_mission(), d, fence=False)
    assert r.fence_items == 0 and r.verified


def test_fence_refused_with_mav_mission_unsupported(autopilot_double):
    d = autopilot_double(Behaviour(fence_supported=False))
    with pytest.raises(link.FenceNotSupportedError) as e:
        _up(make_mission(), d)
    assert "MAV_MISSION_UNSUPPORTED for the fence" in str(e.value) and "no mission was uploaded" in str(e.value)
    assert d.state.stored[0] == []


KEY = bytes(range(32))


def test_signing_required_unsigned_is_ignored_with_hint(autopilot_double):
    d = autopilot_double(Behaviour(require_signing=KEY))
    with pytest.raises(link.LinkLostError) as e:
        _up(make_mission(), d, transfer_retries=0)
    assert "signs its messages (MAVLink 2 signing)" in str(e.value) and "--signing-key" in str(e.value)
    assert d.state.unsigned_rejected > 0 and d.state.stored[0] == []


def test_signing_with_right_key_uploads_and_signs_everything(autopilot_double):
    d = autopilot_double(Behaviour(require_signing=KEY))
    signed: list[bool] = []
    r = _up(make_mission(), d, signing_key=KEY,
            tap=lambda direction, msg, t: signed.append(bool(msg.get_msgbuf()[2] & 1)) if direction == "tx" else None)
    assert r.verified and r.signed
    assert signed and all(signed)
    assert len(d.state.stored[0]) == 40


def test_signing_with_wrong_key_reports_bad_signatures(autopilot_double):
    d = autopilot_double(Behaviour(require_signing=KEY))
    with pytest.raises(link.NoHeartbeatError) as e:
        _up(make_mission(), d, signing_key=bytes(32), timeout_s=1.2)
    assert "bad MAVLink signature" in str(e.value) and "wrong --signing-key" in str(e.value)


def test_signing_key_file_path_is_accepted(autopilot_double, tmp_path):
    passphrase = "correct horse battery staple"
    d = autopilot_double(Behaviour(require_signing=link.key_from_passphrase(passphrase)))
    f = tmp_path / "key.txt"
    f.write_text(passphrase + "\n")
    assert _up(make_mission(), d, signing_key=f).verified


def test_legacy_mission_request_answered_with_item_int_when_supported(autopilot_double):
    d = autopilot_double(Behaviour(legacy_requests=True))
    taps: list[str] = []
    r = _up(make_mission(), d, tap=lambda di, m, t: taps.append(f"{di}:{m.get_type()}"))
    assert r.verified
    assert "rx:MISSION_REQUEST" in taps and "tx:MISSION_ITEM_INT" in taps and "tx:MISSION_ITEM" not in taps


def test_legacy_mission_request_without_mission_int_gets_float_items(autopilot_double):
    caps = Behaviour().capabilities & ~mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    d = autopilot_double(Behaviour(legacy_requests=True, capabilities=caps))
    taps: list[str] = []
    m = make_mission(fence=False, rally=False)
    _up(m, d, verify=False, tap=lambda di, msg, t: taps.append(f"{di}:{msg.get_type()}"))
    assert "tx:MISSION_ITEM" in taps and "tx:MISSION_ITEM_INT" not in taps
    for want, got in zip(m.items, d.state.stored[0], strict=True):
        assert abs(got[9] - want.x) < 50 and abs(got[10] - want.y) < 50  # float32 degrees: ~0.5 m


def test_tap_sees_both_directions_with_wall_clock_times(autopilot_double):
    d = autopilot_double()
    seen: list[tuple[str, str, float]] = []
    t0 = time.time()
    _up(make_mission(fence=False, rally=False), d, tap=lambda di, m, t: seen.append((di, m.get_type(), t)))
    kinds = {(di, k) for di, k, _ in seen}
    assert {("rx", "HEARTBEAT"), ("tx", "HEARTBEAT"), ("tx", "MISSION_COUNT"), ("rx", "MISSION_REQUEST_INT"),
            ("rx", "MISSION_ACK"), ("tx", "MISSION_REQUEST_LIST"), ("rx", "MISSION_ITEM_INT")} <= kinds
    assert sum(1 for di, k, _ in seen if (di, k) == ("tx", "MISSION_ITEM_INT")) >= 40
    assert all(t0 - 1 <= t <= time.time() + 1 for *_, t in seen)


def test_download_start_and_clear(autopilot_double):
    d = autopilot_double()
    m = make_mission()
    _up(m, d)
    got = link.download(d.url_for_gcs, via="pymavlink", sysid=1, timing=FAST, timeout_s=3)
    assert len(got.mission) == 40 and len(got.fence) == 7 and len(got.rally) == 1
    assert got.info.capabilities is not None
    assert link.verify(m, d.url_for_gcs, via="pymavlink", timing=FAST, timeout_s=3).verified
    assert link.start(d.url_for_gcs, via="pymavlink", sysid=1, timing=FAST, timeout_s=3) == 40
    assert d.state.armed and d.state.started
    link.clear(d.url_for_gcs, via="pymavlink", sysid=1, timing=FAST, timeout_s=3)
    with pytest.raises(LinkError, match="holds no mission; nothing to start"):
        link.start(d.url_for_gcs, via="pymavlink", sysid=1, timing=FAST, timeout_s=3)


def test_upload_with_start_arms_and_starts(autopilot_double):
    d = autopilot_double()
    r = _up(make_mission(), d, start=True)
    assert r.started and d.state.started


def test_unanswered_commands_fail_clearly(autopilot_double):
    d = autopilot_double(Behaviour(answer_commands=False))
    with pytest.raises(link.CommandError, match="no COMMAND_ACK for COMPONENT_ARM_DISARM"):
        _up(make_mission(), d, start=True)


def test_tcp_connection_refused_is_clear():
    port = free_port(1)
    with pytest.raises(LinkError, match=f"tcpout://127.0.0.1:{port}: connection refused"):
        link.upload(make_mission(), f"tcpout://127.0.0.1:{port}", via="pymavlink", timeout_s=1)


def test_serial_link_reads_heartbeat_through_a_pty():
    master, slave = os.openpty()
    try:
        lk = MavlinkLink(link.parse_url(f"serial://{os.ttyname(slave)}:57600"), heartbeat=False)
        try:
            vehicle = mavlink.MAVLink(None, srcSystem=4, srcComponent=1)
            msg = vehicle.heartbeat_encode(1, 3, 0, 0, 3)
            os.write(master, msg.pack(vehicle))
            got = lk.recv_until(lambda m: m.get_type() == "HEARTBEAT", 2.0)
            assert got is not None and got.get_srcSystem() == 4 and got.autopilot == 3
        finally:
            lk.close()
    finally:
        os.close(master)
        os.close(slave)


def test_nan_params_survive_the_round_trip(autopilot_double):
    d = autopilot_double()
    m = make_mission(fence=False, rally=False)
    _up(m, d)
    assert all(math.isnan(it[8]) for it in d.state.stored[0])


def test_empty_mission_is_refused_before_connecting():
    from dataclasses import replace
    with pytest.raises(LinkError, match="uav1: the mission has no items"):
        link.upload(replace(make_mission(), items=()), "udpin://127.0.0.1:1", via="pymavlink")


_f32 = st.floats(-1e5, 1e5, width=32, allow_nan=False)
_item_fields = st.tuples(st.sampled_from([0, 2, 3, 10]), st.sampled_from([16, 17, 19, 21, 22, 178, 206]),
                         st.booleans(), _f32, _f32, _f32, st.one_of(_f32, st.just(float("nan"))),
                         st.integers(-900_000_000, 900_000_000), st.integers(-1_800_000_000, 1_800_000_000),
                         st.floats(-500, 5000, width=32))


@pytest.fixture(scope="module")
def shared_session():
    d = DoubleAutopilot(Behaviour())
    s = link.open_session(d.url_for_gcs, via="pymavlink", sysid=1, timeout_s=3.0, timing=FAST)
    yield s
    s.close()
    d.close()


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(fields=st.lists(_item_fields, min_size=1, max_size=30), mission_type=st.sampled_from([0, 1, 2]))
def test_round_trip_over_the_wire_is_exact(shared_session, fields, mission_type):
    items = tuple(MissionItem(i, fr, cmd, int(i == 0), int(ac), p1, p2, p3, p4, x, y, z, mission_type)
                  for i, (fr, cmd, ac, p1, p2, p3, p4, x, y, z) in enumerate(fields))
    shared_session.upload_items(items, mission_type)
    got = shared_session.download_items(mission_type)
    assert len(got) == len(items)
    for a, b in zip(items, got, strict=True):
        assert a.first_difference(b) is None


@pytest.mark.parametrize("via", ["pymavlink", "mavsdk"])
def test_udpin_vehicle_sends_to_us(autopilot_double, via):
    """SITL style: the vehicle sends to the ground station's UDP port; we listen (udpin)."""
    gcs_port = free_port()
    d = autopilot_double(gcs_port=gcs_port)
    r = link.upload(make_mission(), f"udpin://127.0.0.1:{gcs_port}", via=via, timeout_s=3.0, timing=FAST)
    assert r.verified and len(d.state.stored[0]) == 40


def test_exported_plan_files_reach_mission_raw_server_exactly(mission_raw_server, tmp_path):
    """The missions helper's exported uav1.plan, read back and uploaded: MAVSDK's server gets every item."""
    from tests.link_double import write_paper_folder
    from tic3_mav.export.folder import load_missions
    url, received, done = mission_raw_server
    mission = next(m for m in load_missions(write_paper_folder(tmp_path / "paper")) if m.vehicle == "uav1")
    link.upload(mission, url, via="pymavlink", timeout_s=5.0, sysid=1, fence=False, rally=False)
    assert done.wait(3.0)
    _result, items = received[-1]
    assert len(items) == len(mission.items) > 10
    for want, got in zip(mission.items, items, strict=True):
        got_item = MissionItem(got.seq, got.frame, got.command, got.current, got.autocontinue, got.param1,
                               got.param2, got.param3, got.param4, got.x, got.y, got.z, got.mission_type)
        assert want.first_difference(got_item) is None


def test_lost_final_ack_is_confirmed_by_download_not_cleared(autopilot_double):
    d = autopilot_double(Behaviour(drop_final_ack=True))
    r = _up(make_mission(fence=False, rally=False), d)
    assert r.verified and len(d.state.stored[0]) == 40 and d.state.clears == []
    assert r.warnings == ("no final MISSION_ACK for the mission; confirmed by downloading it",)


@pytest.mark.parametrize("via", ["pymavlink", "mavsdk"])
def test_two_vehicles_sending_to_one_udp_port_each_get_their_own_mission(autopilot_double, via):
    """A shared ground-station port (udpin) with two autopilots: the right sysid is picked and answered."""
    gcs_port = free_port()
    d1 = autopilot_double(Behaviour(sysid=1), gcs_port=gcs_port)
    d2 = autopilot_double(Behaviour(sysid=2), gcs_port=gcs_port)
    url = f"udpin://127.0.0.1:{gcs_port}"
    r = link.upload(make_mission(sysid=2), url, via=via, timeout_s=3.0, timing=FAST)
    assert r.sysid == 2 and r.verified
    assert len(d2.state.stored[0]) == 40 and d1.state.stored[0] == [] and d1.state.received_count == 0


@pytest.mark.parametrize("via", ["pymavlink", "mavsdk"])
def test_port_already_in_use_is_explained(via):
    import socket
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        port = busy.getsockname()[1]
        with pytest.raises(LinkError, match="already listen"):
            link.upload(make_mission(), f"udpin://127.0.0.1:{port}", via=via, timeout_s=1.0)


@pytest.mark.parametrize("via", ["pymavlink", "mavsdk"])
def test_arming_refused_is_named_and_nothing_starts(autopilot_double, via):
    d = autopilot_double(Behaviour(arm_result=mavlink.MAV_RESULT_DENIED))
    with pytest.raises(link.CommandError) as e:
        link.upload(make_mission(), d.url_for_gcs, via=via, timeout_s=3.0, timing=FAST, start=True)
    assert "refused" in str(e.value) and ("MAV_RESULT_DENIED" in str(e.value) or "COMMAND_DENIED" in str(e.value))
    assert not d.state.started and len(d.state.stored[0]) == 40


@pytest.mark.parametrize(("autopilot", "mav_type", "mode"), [
    (mavlink.MAV_AUTOPILOT_PX4, mavlink.MAV_TYPE_FIXED_WING, (1.0, 4.0, 4.0)),
    (mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, mavlink.MAV_TYPE_QUADROTOR, (1.0, 3.0, 0.0)),
    (mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, mavlink.MAV_TYPE_SURFACE_BOAT, (1.0, 10.0, 0.0)),
])
def test_start_falls_back_to_auto_mode_when_mission_start_is_unsupported(autopilot_double, autopilot, mav_type, mode):
    d = autopilot_double(Behaviour(autopilot=autopilot, mav_type=mav_type, mission_start_supported=False))
    fw = "px4" if autopilot == mavlink.MAV_AUTOPILOT_PX4 else "ardupilot"  # (other firmware is refused)
    r = _up(make_mission(firmware=fw), d, start=True, verify=False)
    assert r.started and d.state.started and d.state.mode_params == mode
