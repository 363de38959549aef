"""Upload through both transports to the sim helper's mock autopilots (sim/), failures included."""

from __future__ import annotations

import pytest

from sim.autopilot import AutopilotOptions
from sim.mission_protocol import MAV_MISSION_INVALID_PARAM1, MissionProtocolOptions
from tests.conftest import sim_fleet as fleet_of
from tests.conftest import sim_spec as spec
from tests.link_double import make_mission
from tic3_mav import link
from tic3_mav.link.pymavlink_transport import ProtocolTiming

pytestmark = [pytest.mark.sim, pytest.mark.usefixtures("quiet_mavsdk")]
FAST = ProtocolTiming(default_timeout_s=0.4, item_timeout_s=0.15, retries=3, command_timeout_s=0.5)
KEY = bytes(range(100, 132))


@pytest.mark.parametrize("via", ["mavsdk", "pymavlink"])
@pytest.mark.parametrize("firmware", ["ardupilot", "px4"])
def test_upload_to_sim_mock_verified_by_download(via, firmware):
    m = make_mission(firmware=firmware)
    with fleet_of([spec(m)]) as f:
        r = link.upload(m, f.urls()[m.vehicle], via=via, timeout_s=5.0)
        assert r.verified is True and r.difference is None
        assert (r.mission_items, r.fence_items, r.rally_items) == (40, 7, 1)
        held = f.call(lambda: f.autopilot(m.vehicle).mission_items)
        assert len(held) == 40
        start = 1 if firmware == "ardupilot" else 0
        for want, got in zip(m.items[start:], held[start:], strict=True):
            assert want.first_difference(got, ignore_current=True) is None
        if firmware == "ardupilot":
            assert "ArduPilot replaces" in r.verify_note


def test_sim_silent_vehicle():
    m = make_mission()
    with fleet_of([spec(m)], AutopilotOptions(silent=True)) as f, \
            pytest.raises(link.NoHeartbeatError, match="no autopilot heartbeat within 1 s; heard nothing"):
        link.upload(m, f.urls()[m.vehicle], via="pymavlink", timeout_s=1.0)


@pytest.mark.parametrize("via", ["mavsdk", "pymavlink"])
def test_sim_other_sysid(via):
    m = make_mission(sysid=1)
    with fleet_of([spec(m, sysid=9)]) as f, \
            pytest.raises(link.SysidMismatchError, match=r"system id 9, but the plan names sysid 1.*--sysid 9"):
        link.upload(m, f.urls()[m.vehicle], via=via, timeout_s=4.0)


@pytest.mark.parametrize("via", ["mavsdk", "pymavlink"])
def test_sim_rejects_item_k(via):
    m = make_mission()
    opts = AutopilotOptions(mission=MissionProtocolOptions(reject_item={12: MAV_MISSION_INVALID_PARAM1}))
    with fleet_of([spec(m)], opts) as f:
        with pytest.raises(link.ItemRejectedError) as e:
            link.upload(m, f.urls()[m.vehicle], via=via, timeout_s=4.0, timing=FAST if via == "pymavlink" else None)
        assert "mission item seq 12 (NAV_WAYPOINT, command 16) with MAV_MISSION_INVALID_PARAM1" in str(e.value)
        assert "cleared" in str(e.value)
        assert f.call(lambda: f.autopilot(m.vehicle).mission_items) == ()


@pytest.mark.parametrize("via", ["mavsdk", "pymavlink"])
def test_sim_without_fence_support(via):
    m = make_mission()
    opts = AutopilotOptions(mission=MissionProtocolOptions(reject_mission_types=frozenset({1})))
    with fleet_of([spec(m)], opts) as f:
        with pytest.raises(link.FenceNotSupportedError, match="--no-fence"):
            link.upload(m, f.urls()[m.vehicle], via=via, timeout_s=4.0)
        r = link.upload(m, f.urls()[m.vehicle], via=via, timeout_s=4.0, fence=False)
        assert r.verified and r.fence_items == 0


def test_sim_requires_signing_and_ignores_unsigned_uploads():
    m = make_mission()
    with fleet_of([spec(m)], AutopilotOptions(signing_key=KEY)) as f:
        url = f.urls()[m.vehicle]
        with pytest.raises(link.LinkLostError, match="signs its messages"):
            link.upload(m, url, via="pymavlink", timeout_s=4.0, timing=FAST, transfer_retries=0)
        assert f.call(lambda: f.autopilot(m.vehicle).mission_items) == ()


def test_sim_signing_refused_by_mavsdk_transport():
    m = make_mission()
    with fleet_of([spec(m)], AutopilotOptions(signing_key=KEY)) as f, pytest.raises(link.SigningError):
        link.upload(m, f.urls()[m.vehicle], via="mavsdk", timeout_s=4.0, signing_key=KEY)


def test_sim_signed_upload_with_the_right_key():
    m = make_mission()
    with fleet_of([spec(m)], AutopilotOptions(signing_key=KEY)) as f:
        r = link.upload(m, f.urls()[m.vehicle], via="pymavlink", timeout_s=3.0, signing_key=KEY)
        assert r.verified and r.signed


def test_sim_tcp_link_drop_mid_upload_reconnects_and_retries():
    m = make_mission(fence=False, rally=False)
    with fleet_of([spec(m)]) as f:
        ap = f.autopilot(m.vehicle)
        dropped: list[bool] = []

        def tap(direction, msg, _t):
            if direction == "tx" and msg.get_type() == "MISSION_ITEM_INT" and msg.seq == 15 and not dropped:
                dropped.append(True)
                f.call(ap.drop_link)  # the vehicle closes our TCP connection mid-transfer

        r = link.upload(m, f.urls()[m.vehicle], via="pymavlink", timeout_s=4.0, timing=FAST, tap=tap)
        assert dropped and r.verified and r.retries >= 1


def test_sim_tcp_link_dropping_every_time_fails_clearly():
    m = make_mission(fence=False, rally=False)
    with fleet_of([spec(m)]) as f:
        ap = f.autopilot(m.vehicle)

        def tap(direction, msg, _t):
            if direction == "tx" and msg.get_type() == "MISSION_ITEM_INT" and msg.seq == 15:
                f.call(ap.drop_link)

        with pytest.raises(link.LinkLostError) as e:
            link.upload(m, f.urls()[m.vehicle], via="pymavlink", timeout_s=4.0, timing=FAST, tap=tap,
                        transfer_retries=1)
        msg = str(e.value)
        assert ("closed the TCP connection" in msg or "reset by the other side" in msg) and \
            "Gave up after 2 attempts" in msg
        assert "The partial mission was cleared from the vehicle" in msg  # reconnected to clear it
        assert f.call(lambda: f.autopilot(m.vehicle).mission_items) == ()


@pytest.mark.parametrize("via", ["mavsdk", "pymavlink"])
def test_sim_start_after_upload(via):
    m = make_mission()
    with fleet_of([spec(m)]) as f:
        r = link.upload(m, f.urls()[m.vehicle], via=via, timeout_s=4.0, start=True)
        assert r.started
        assert f.wait_until(lambda fl: fl.autopilot(m.vehicle).mission_started, timeout_s=3.0)


@pytest.mark.slow
@pytest.mark.parametrize("via", ["pymavlink", "mavsdk"])
def test_sim_twenty_percent_packet_loss_both_ways_still_uploads_and_verifies(via):
    from sim.autopilot import LinkFaults
    m = make_mission()
    opts = AutopilotOptions(faults=LinkFaults(drop_in_fraction=0.2, drop_out_fraction=0.2, seed=11))
    with fleet_of([spec(m)], opts) as f:
        r = link.upload(m, f.urls()[m.vehicle], via=via, timeout_s=5.0)
        assert r.verified is True
        counters = f.call(lambda: dict(f.autopilot(m.vehicle).counters))
        assert counters["rx_dropped"] > 0 and counters["tx_dropped"] > 0  # the loss did happen, both ways
        if via == "pymavlink":
            # our own transport resent what was lost; MAVSDK resends each message itself (0.5 s x 5) and only a
            # whole transfer restarted on TIMEOUT counts as a retry there, which 20 % loss need not cause
            assert r.retries > 0
        held = f.call(lambda: f.autopilot(m.vehicle).mission_items)
        assert all(a.first_difference(b, ignore_current=True) is None for a, b in zip(m.items[1:], held[1:],
                                                                                       strict=True))


@pytest.mark.parametrize("via", ["mavsdk", "pymavlink"])
def test_sim_drop_link_after_items_is_survived_by_a_retry(via):
    m = make_mission(fence=False, rally=False)
    with fleet_of([spec(m)], AutopilotOptions(drop_link_after_items=15)) as f:
        r = link.upload(m, f.urls()[m.vehicle], via=via, timeout_s=4.0)
        assert r.verified and r.retries >= 1


def test_the_link_counts_inbound_loss_from_sequence_gaps():
    """MavlinkLink.inbound_loss_fraction: packets missing from a sender's MAVLink sequence numbers."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    class _Buf:
        data = b""

        def write(self, b):
            self.data += b

    enc = mavlink.MAVLink(_Buf(), srcSystem=7, srcComponent=1)
    sent = []
    for k in range(200):
        enc.file.data = b""
        enc.heartbeat_send(2, 3, 0, 0, 0)
        if k % 5 != 4:  # every fifth packet lost
            sent.append(enc.file.data)
    dec = mavlink.MAVLink(None)
    from tic3_mav.link.mavlink_io import MavlinkLink

    lk = MavlinkLink.__new__(MavlinkLink)
    lk._rx_seq, lk.rx_seq_count, lk.rx_seq_gaps = {}, 0, 0
    assert lk.inbound_loss_fraction() is None
    for data in sent:
        for m in dec.parse_buffer(data) or []:
            lk._count_seq(m)
    assert lk.inbound_loss_fraction() == pytest.approx(0.2, abs=0.01)


@pytest.mark.parametrize(("loss", "resends", "sends"), [(None, 3, 4), (0.0, 3, 4), (0.01, 5, 6), (0.2, 3, 14),
                                                        (0.2, 20, 21), (0.6, 3, 20)])
def test_a_lossy_link_gets_the_resends_it_needs(loss, resends, sends):
    """The spec's resends on a clean link; on a lossy one as many as make a lost request a 1e-6 event."""
    from types import SimpleNamespace

    from tic3_mav.link.pymavlink_transport import PymavlinkSession

    fake = SimpleNamespace(timing=ProtocolTiming(), link=SimpleNamespace(inbound_loss_fraction=lambda: loss))
    assert PymavlinkSession._sends(fake, resends) == sends  # type: ignore[arg-type]


@pytest.mark.slow
def test_commands_over_a_thirty_percent_lossy_link_all_get_through():
    """30 % of the packets lost each way: a command and its ACK both arrive only half the time, so the spec's
    4 sends would lose about one command in 15 (30 commands: 9 runs in 10 fail); the measured loss buys the
    resends that make it one in a million."""
    import time

    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from sim.autopilot import LinkFaults

    m = make_mission(fence=False, rally=False)
    opts = AutopilotOptions(faults=LinkFaults(drop_in_fraction=0.3, drop_out_fraction=0.3, seed=3))
    timing = ProtocolTiming(command_timeout_s=0.25, command_retries=3)
    with fleet_of([spec(m)], opts) as f:
        s = link.open_session(f.urls()[m.vehicle], via="pymavlink", timeout_s=10.0, timing=timing)
        try:
            guard = time.monotonic() + 120  # hang guard only
            while s.link.inbound_loss_fraction() is None and time.monotonic() < guard:
                s.link.poll(0.1)  # the vehicle's telemetry gives the estimate its packets
            loss = s.link.inbound_loss_fraction()
            assert loss is not None and 0.15 < loss < 0.45
            assert s._sends(timing.command_retries) == timing.max_sends
            for _ in range(30):
                s.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        finally:
            s.close()
