"""The vehicle side of the mission protocol in memory (no sockets): invariants over random plans and losses."""

from __future__ import annotations

import math
import random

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
