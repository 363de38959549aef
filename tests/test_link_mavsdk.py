"""The MAVSDK MissionRaw transport (the default), against the autopilot test double."""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from tests.link_double import Behaviour, make_mission
from tic3_mav import link

pytestmark = pytest.mark.usefixtures("quiet_mavsdk")



def _up(mission, d, **kw):
    kw.setdefault("timeout_s", 3.0)
    kw.setdefault("transfer_retries", 0)
    return link.upload(mission, d.url_for_gcs, via="mavsdk", **kw)


@pytest.mark.parametrize("tcp", [False, True])
def test_mavsdk_upload_mission_fence_rally_verified(autopilot_double, tcp):
    d = autopilot_double(tcp=tcp)
    m = make_mission()
    progress: list[link.TransferProgress] = []
    r = _up(m, d, progress=progress.append)
    assert r.via == "mavsdk" and r.verified is True
    assert (r.mission_items, r.fence_items, r.rally_items) == (40, 7, 1)
    assert len(d.state.stored[0]) == 40 and len(d.state.stored[1]) == 7 and len(d.state.stored[2]) == 1
    mission_steps = [p.done for p in progress if p.stage == "mission"]
    assert mission_steps and mission_steps[-1] == 40  # per item, seen on the wire by MavlinkDirect


def test_mavsdk_ardupilot_home_is_not_compared(autopilot_double):
    d = autopilot_double(Behaviour(autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                   home_overwrite=(473900000, 85400000, 401.5)))
    r = _up(make_mission(firmware="ardupilot"), d)
    assert r.verified is True and "ArduPilot replaces the uploaded home" in r.verify_note


def test_mavsdk_no_heartbeat(autopilot_double):
    d = autopilot_double(Behaviour(silent=True))
    with pytest.raises(link.NoHeartbeatError) as e:
        _up(make_mission(), d, timeout_s=0.8)
    assert f"udpout://127.0.0.1:{d.port}: no autopilot heartbeat within 0.8 s; heard nothing" in str(e.value)


def test_mavsdk_heartbeat_from_other_component_is_not_an_autopilot(autopilot_double):
    d = autopilot_double(Behaviour(heartbeat_compid=42))
    with pytest.raises(link.NoHeartbeatError) as e:
        _up(make_mission(), d, timeout_s=1.5)
    msg = str(e.value)
    assert "sysid 1 components [42]" in msg and "MAVSDK needs a HEARTBEAT from component 1" in msg


def test_mavsdk_sysid_mismatch(autopilot_double):
    d = autopilot_double(Behaviour(sysid=5))
    with pytest.raises(link.SysidMismatchError) as e:
        _up(make_mission(sysid=2), d)
    assert "system id 5" in str(e.value) and "--sysid 5" in str(e.value)
    assert d.state.received_count == 0


def test_mavsdk_item_rejected_names_result_and_item(autopilot_double):
    d = autopilot_double(Behaviour(reject_seq=7, reject_result=mavlink.MAV_MISSION_UNSUPPORTED_FRAME))
    with pytest.raises(link.ItemRejectedError) as e:
        _up(make_mission(), d)
    msg = str(e.value)
    assert "rejected mission item seq 7 (NAV_WAYPOINT, command 16) with MAV_MISSION_UNSUPPORTED_FRAME" in msg
    assert "The partial mission was cleared" in msg and 0 in d.state.clears


def test_mavsdk_fence_not_supported(autopilot_double):
    d = autopilot_double(Behaviour(fence_supported=False))
    with pytest.raises(link.FenceNotSupportedError) as e:
        _up(make_mission(), d)
    assert "does not support geofence upload" in str(e.value) and "--no-fence" in str(e.value)
    assert d.state.stored[0] == []


@pytest.mark.slow
def test_mavsdk_link_drop_fails_clearly(autopilot_double):
    d = autopilot_double(Behaviour(drop_after_seq=10))
    t = time.monotonic()
    with pytest.raises(link.LinkLostError) as e:
        _up(make_mission(fence=False, rally=False), d, transfer_retries=1)
    msg = str(e.value)
    assert "link lost during mission transfer after item 11/40" in msg and "Gave up after 2 attempts" in msg
    assert "may hold a partial mission" in msg
    # failed, not hung: within 10x what MAVSDK spends on two attempts (0.5 s x 6 sends of the last message
    # each, as the transport's docstring says); a ratio of the protocol's budget, like test_link_pymavlink's
    assert time.monotonic() - t < 10.0 * 2 * (5 + 1) * 0.5


def test_mavsdk_refuses_signing_key(autopilot_double):
    d = autopilot_double()
    with pytest.raises(link.SigningError, match=r"MAVSDK 4\.x does not implement MAVLink 2 message signing"):
        _up(make_mission(), d, signing_key=bytes(32))


def test_mavsdk_tap_is_refused(autopilot_double):
    d = autopilot_double()
    with pytest.raises(link.LinkError, match="tap needs the pymavlink transport"):
        _up(make_mission(), d, tap=lambda *a: None)


def test_mavsdk_download_verify_start(autopilot_double):
    d = autopilot_double()
    m = make_mission()
    _up(m, d)
    got = link.download(d.url_for_gcs, via="mavsdk", sysid=1, timeout_s=3)
    assert len(got.mission) == 40 and len(got.fence) == 7 and len(got.rally) == 1
    assert link.verify(m, d.url_for_gcs, via="mavsdk", timeout_s=3).verified
    assert link.start(d.url_for_gcs, via="mavsdk", sysid=1, timeout_s=3) == 40
    assert d.state.armed and d.state.started
