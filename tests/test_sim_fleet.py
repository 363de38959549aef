"""The fleet: several vehicles on one clock, every endpoint kind, speed-up vs lock-step, clean shutdown."""

from __future__ import annotations

import socket
import threading
import time

import pytest
from pymavlink import mavutil

from sim.autopilot import AutopilotOptions
from sim.fleet import Fleet
from sim.testing import running_fleet, sample_mission, spec_for
from tests.link_double import free_port
from tests.sim_gcs import Gcs

pytestmark = pytest.mark.sim


def test_each_vehicle_has_its_own_sysid_and_port_and_nothing_is_left_behind() -> None:
    missions = [sample_mission(vehicle=f"v{i}", sysid=i + 1) for i in range(3)]
    before = threading.active_count()
    with running_fleet([spec_for(m) for m in missions], paused=True) as fleet:
        urls = fleet.urls()
        assert len(set(urls.values())) == 3
        for i, m in enumerate(missions):
            g = Gcs(urls[m.vehicle])
            try:
                assert g.hb.get_srcSystem() == i + 1
            finally:
                g.close()
        ports = [int(u.rsplit(":", 1)[1]) for u in urls.values()]
    assert threading.active_count() <= before
    for p in ports:  # every listening socket is closed: the ports can be bound again
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind(("127.0.0.1", p))


def test_duplicate_sysids_are_refused() -> None:
    m = sample_mission()
    with pytest.raises(ValueError, match="unique"):
        Fleet([spec_for(m), spec_for(m)])


def test_speedup_runs_simulated_time_n_times_wall_time() -> None:
    m = sample_mission()
    with running_fleet([spec_for(m)], speedup=20.0) as fleet:
        t0, s0 = time.monotonic(), fleet.t_s
        time.sleep(1.0)
        rate = (fleet.t_s - s0) / (time.monotonic() - t0)
    # paced: never ahead of 20x wall time; behind only when the machine is starved (then it catches up as it
    # can), so the lower bound is a ratio far below the pace, not the pace itself
    assert 20.0 * 0.2 <= rate <= 20.0 * 1.1


def test_paused_clock_holds_while_heartbeats_continue() -> None:
    m = sample_mission()
    with running_fleet([spec_for(m)], paused=True) as fleet:
        g = Gcs(fleet.urls()["uav1"])
        try:
            assert g.recv(["HEARTBEAT"], 2.0) is not None
            assert fleet.t_s == 0.0
            fleet.resume()
            time.sleep(0.3)
            assert fleet.t_s > 0.0
        finally:
            g.close()


def test_lock_step_replays_are_deterministic() -> None:
    """Same mission, started while the clock is held: the same flown positions, run after run."""
    m = sample_mission(kind="fixed_wing")
    finals = []
    for _ in range(2):
        with running_fleet([spec_for(m)], paused=True) as fleet:
            g = Gcs(fleet.urls()["uav1"])
            try:
                assert g.upload(m.items) == 0
                assert g.command(300).result == 0
                fleet.resume()
                assert fleet.wait_until(lambda f: f.autopilot(1).model.mission_complete, timeout_s=30)
                fleet.pause()
                ap = fleet.autopilot(1)
                finals.append(fleet.call(lambda ap=ap: ap.completion_state))
            finally:
                g.close()
    assert finals[0] is not None and finals[0] == finals[1]


def test_udpout_to_a_ground_station_port_and_udpin() -> None:
    gcs_port = free_port()
    m = sample_mission()
    opts = AutopilotOptions(endpoints=(f"udpout:127.0.0.1:{gcs_port}", "udpin:127.0.0.1:0"))
    with running_fleet([spec_for(m)], options=opts, paused=True) as fleet:
        ap = fleet.autopilot(1)
        # 1) the GCS listens; the vehicle sends to it and answers on the same path
        listen = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255)
        try:
            assert listen.wait_heartbeat(timeout=3) is not None
            listen.mav.command_long_send(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)
            assert listen.recv_match(type="AUTOPILOT_VERSION", blocking=True, timeout=3) is not None
        finally:
            listen.close()
        # 2) the vehicle listens (udpin); a GCS that sends first is answered
        port = ap.endpoints[1].port
        out = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=254)
        try:
            out.mav.heartbeat_send(6, 8, 0, 0, 0)
            assert out.wait_heartbeat(timeout=3) is not None
        finally:
            out.close()


def test_tap_sees_every_raw_packet_both_ways() -> None:
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    seen: list[tuple[str, bytes, int]] = []
    m = sample_mission()
    fleet = Fleet([spec_for(m)], paused=True, tap=lambda d, data, _w, _t, sysid: seen.append((d, data, sysid)))
    with fleet:
        g = Gcs(fleet.urls()["uav1"])
        try:
            assert g.command(512, 148).result == 0
        finally:
            g.close()
    parser = mavlink2.MAVLink(None)
    kinds = {(d, parser.decode(bytearray(data)).get_type()) for d, data, _ in seen}
    assert ("rx", "COMMAND_LONG") in kinds and ("tx", "COMMAND_ACK") in kinds and ("tx", "HEARTBEAT") in kinds
    assert {s for _, _, s in seen} == {1}
