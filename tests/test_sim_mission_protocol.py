"""The vehicle side of the mission protocol in memory (no sockets): invariants over random plans and losses."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim.mission_protocol import (
    MAV_MISSION_ACCEPTED,
    MAV_MISSION_OPERATION_CANCELLED,
    MissionProtocolOptions,
    MissionServer,
)
from tic3_mav.mission import MissionItem

pytestmark = pytest.mark.sim

GCS = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
VEH = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)


def wire(msg, sender):
    """Pack and parse back, as the socket would: the receiver sees exactly the wire bytes."""
    data = msg.pack(sender)
    return mavlink2.MAVLink(None).parse_char(bytearray(data))


items_st = st.lists(
    st.builds(lambda cmd, p1, p2, lat, lon, z, fr: (cmd, p1, p2, lat, lon, z, fr),
              st.sampled_from([16, 19, 21, 22, 178]), st.floats(0, 300, width=32), st.floats(0, 100, width=32),
              st.integers(-900_000_000, 900_000_000), st.integers(-1_800_000_000, 1_800_000_000),
              st.floats(-100, 5000, width=32), st.sampled_from([0, 3, 10])),
    min_size=1, max_size=40)


def make_items(raw, mtype: int = 0) -> tuple[MissionItem, ...]:
    return tuple(MissionItem(i, fr, cmd, int(i == 0), 1, p1, p2, 0.0, math.nan, lat, lon, z, mtype)
                 for i, (cmd, p1, p2, lat, lon, z, fr) in enumerate(raw))


def run_upload(server: MissionServer, items, *, loss: float, seed: int, max_time_s: float = 60.0) -> int | None:
    """Drive an upload the way a spec-following GCS does, over a lossy in-memory link; returns the ACK."""
    rng = random.Random(seed)
    now = 0.0
    inbox: list = []  # vehicle -> GCS

    def to_vehicle(msg) -> None:
        if rng.random() >= loss:
            server.handle(wire(msg, GCS), lambda m: inbox.append(m) if rng.random() >= loss else None, now)

    to_vehicle(GCS.mission_count_encode(1, 1, len(items), 0))
    last_activity = now
    while now < max_time_s:
        now += 0.05
        server.poll(now)
        while inbox:
            m = wire(inbox.pop(0), VEH)
            last_activity = now
            if m.get_type() == "MISSION_ACK":
                return int(m.type)
            it = items[m.seq]
            to_vehicle(GCS.mission_item_int_encode(1, 1, it.seq, it.frame, it.command, it.current, it.autocontinue,
                                                   it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, 0))
        if now - last_activity > 1.5:  # the GCS's own timeout: repeat the count (or the last item)
            last_activity = now
            if server.upload is None and server.plans[0] != items:
                to_vehicle(GCS.mission_count_encode(1, 1, len(items), 0))
            elif server.upload is None:
                to_vehicle(GCS.mission_item_int_encode(1, 1, len(items) - 1, items[-1].frame, items[-1].command,
                                                       items[-1].current, 1, items[-1].param1, items[-1].param2,
                                                       0.0, math.nan, items[-1].x, items[-1].y, items[-1].z, 0))
    return None


def same(a, b) -> bool:
    return len(a) == len(b) and all(x.first_difference(y) is None for x, y in zip(a, b, strict=True))


@settings(max_examples=40, deadline=None)
@given(raw=items_st, loss=st.sampled_from([0.0, 0.1, 0.2]), seed=st.integers(0, 10_000))
def test_upload_either_stores_exactly_what_was_sent_or_keeps_the_old_plan(raw, loss: float, seed: int) -> None:
    old = make_items([(16, 0, 0, 1, 1, 10, 3)])
    server = MissionServer(VEH, options=MissionProtocolOptions(max_retries=20))
    server.plans[0] = old
    items = make_items(raw)
    ack = run_upload(server, items, loss=loss, seed=seed)
    if ack == MAV_MISSION_ACCEPTED:
        assert same(server.plans[0], items)
    else:
        assert ack in (None, MAV_MISSION_OPERATION_CANCELLED)
        assert same(server.plans[0], old) or same(server.plans[0], items)  # items: only the final ACK was lost


@settings(max_examples=30, deadline=None)
@given(raw=items_st)
def test_download_returns_the_stored_plan_item_for_item(raw) -> None:
    server = MissionServer(VEH)
    items = make_items(raw)
    server.plans[0] = items
    got = []
    replies: list = []
    server.handle(wire(GCS.mission_request_list_encode(1, 1, 0), GCS), replies.append, 0.0)
    count = wire(replies.pop(), VEH)
    assert count.get_type() == "MISSION_COUNT" and count.count == len(items)
    for seq in range(count.count):
        server.handle(wire(GCS.mission_request_int_encode(1, 1, seq, 0), GCS), replies.append, 0.0)
        m = wire(replies.pop(), VEH)
        got.append(MissionItem(m.seq, m.frame, m.command, m.current, m.autocontinue, m.param1, m.param2, m.param3,
                               m.param4, m.x, m.y, m.z, m.mission_type))
    server.handle(wire(GCS.mission_ack_encode(1, 1, 0, 0), GCS), replies.append, 0.0)
    assert server.download is None and same(got, items)


def _loiter(seq: int, turns: float, radius_m: float, xtrack: float = 1.0) -> MissionItem:
    return MissionItem(seq, 3, 18, int(seq == 1), 1, turns, 0.0, radius_m, xtrack, 473977420, 85455940, 120.0)


def _download(server: MissionServer, *, legacy: bool = False) -> tuple[list, list]:
    """(items, other messages) of a download by MISSION_REQUEST_INT, or by legacy MISSION_REQUEST."""
    replies: list = []
    server.handle(wire(GCS.mission_request_list_encode(1, 1, 0), GCS), replies.append, 0.0)
    count = wire(replies.pop(), VEH).count
    items, other = [], []
    for seq in range(count):
        req = GCS.mission_request_encode(1, 1, seq, 0) if legacy else GCS.mission_request_int_encode(1, 1, seq, 0)
        server.handle(wire(req, GCS), replies.append, 0.0)
        for m in (wire(r, VEH) for r in replies):
            (items if m.get_type().startswith("MISSION_ITEM") else other).append(m)
        replies.clear()
    return items, other


#: (turns, radius, xtrack) sent -> what ArduPilot 4.5 returns (AP_Mission.cpp: turns in the low byte of p1, 0 < N < 1
#: as N x 256 with a flag; radius in the high byte, above 255 m / 10 with a flag; xtrack as param4 > 0).
#: -1752.4 -> -1750 is what ArduPlane 4.5.6 SITL returned.
ARDUPILOT_LOITER_TURNS = [((35.0, -1752.4, 1.0), (35.0, -1750.0, 1.0)), ((2.0, 200.4, 1.0), (2.0, 200.0, 1.0)),
                          ((3.0, 255.0, 0.0), (3.0, 255.0, 0.0)), ((1.0, 255.5, 1.0), (1.0, 250.0, 1.0)),
                          ((1.0, 3000.0, 1.0), (1.0, 2550.0, 1.0)), ((0.5, -80.0, 0.0), (0.5, -80.0, 0.0)),
                          ((300.0, 80.0, 0.3), (255.0, 80.0, 1.0)), ((2.7, 0.9, 1.0), (2.0, 0.0, 1.0))]


def test_an_ardupilot_vehicle_keeps_a_loiter_turns_item_as_ardupilot_stores_it() -> None:
    sent = (MissionItem(0, 0, 16, 0, 1, 0, 0, 0, 0, 473977420, 85455940, 400.0),
            *(_loiter(i + 1, *s) for i, (s, _) in enumerate(ARDUPILOT_LOITER_TURNS)))
    as_sent, as_stored = [a for a, _ in ARDUPILOT_LOITER_TURNS], [b for _, b in ARDUPILOT_LOITER_TURNS]
    for storage, expected in ((True, as_stored), (False, as_sent)):  # False: PX4 keeps the floats
        server = MissionServer(VEH, options=MissionProtocolOptions(ardupilot_storage=storage))
        assert run_upload(server, sent, loss=0.0, seed=1) == MAV_MISSION_ACCEPTED
        flown = [(it.param1, it.param3, it.param4) for it in server.plans[0][1:]]  # what the vehicle flies
        got, _ = _download(server)
        downloaded = [(m.param1, m.param3, m.param4) for m in got[1:]]
        want = [tuple(float(np.float32(v)) for v in e) for e in expected]
        assert flown == want and downloaded == want, storage


def test_a_legacy_mission_request_gets_a_legacy_mission_item_from_ardupilot_and_px4() -> None:
    """ArduPilot (MissionItemProtocol::handle_mission_request) and PX4 (handle_mission_request: float mode) answer
    MISSION_REQUEST with MISSION_ITEM; ArduPilot converts 1e-7 degree integers with float32 arithmetic and warns
    once. (Before: the mock answered MISSION_ITEM_INT.)"""
    items = (MissionItem(0, 0, 16, 0, 1, 0, 0, 0, 0, 473977423, 85455947, 400.0),
             MissionItem(1, 3, 16, 1, 1, 0, 0, 0, 0, -353632611, 1491652300, 120.0),
             MissionItem(2, 2, 178, 0, 1, 0, 20.0, -1, 0, 0, 0, 0.0))
    for ardupilot in (True, False):
        server = MissionServer(VEH, options=MissionProtocolOptions(ardupilot_storage=ardupilot))
        server.plans[0] = items
        for rnd in range(2):
            got, other = _download(server, legacy=True)
            assert [m.get_type() for m in got] == ["MISSION_ITEM"] * 3
            for m, it in zip(got, items, strict=True):
                assert (m.seq, m.command, m.frame) == (it.seq, it.command, it.frame)
                if ardupilot:
                    assert m.x == float(np.float32(it.x) * np.float32(1e-7))
                else:
                    assert m.x == float(np.float32(it.x * 1e-7))
            warned = [m.text for m in other if m.get_type() == "STATUSTEXT"]
            assert warned == (["got MISSION_REQUEST; use MISSION_REQUEST_INT!"] if ardupilot and rnd == 0 else [])
        got, other = _download(server)
        assert [m.get_type() for m in got] == ["MISSION_ITEM_INT"] * 3
        assert (got[1].x, got[1].y) == (-353632611, 1491652300)


def test_a_legacy_mission_item_upload_to_ardupilot_truncates_its_float32_degrees() -> None:
    """AP_Mission::convert_MISSION_ITEM_to_MISSION_ITEM_INT: ``packet.x * 1.0e7f`` (float32), truncated to int32."""
    server = MissionServer(VEH, options=MissionProtocolOptions(ardupilot_storage=True))
    replies: list = []
    server.handle(wire(GCS.mission_count_encode(1, 1, 1, 0), GCS), replies.append, 0.0)
    server.handle(wire(GCS.mission_item_encode(1, 1, 0, 3, 16, 1, 1, 0, 0, 0, 0, -35.3632611, 149.16523, 50.0, 0), GCS),
                  replies.append, 0.0)
    assert wire(replies[-1], VEH).type == MAV_MISSION_ACCEPTED
    (it,) = server.plans[0]
    assert (it.x, it.y) == tuple(int(np.float32(d) * np.float32(1e7)) for d in (-35.3632611, 149.16523))
