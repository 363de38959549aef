"""McapLog: life cycle, one clock, atomic rename, and files that survive an exception or Ctrl-C."""

from __future__ import annotations

import json
import math
import os
import stat

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.log_support import read_back, validate_foxglove_messages
from tic3_mav.log import foxglove as fx
from tic3_mav.log.schemas import GEOJSON, LOCATION_FIX, foxglove_schema
from tic3_mav.log.writer import McapLog, MissionClock, encode, json_safe, stamp_ns

START = MissionClock.from_utc("2026-12-13T06:00:00Z")


def _fix(ns: int, lat: float = 25.5) -> dict:
    return fx.location_fix(ns, frame_id="a", lat_deg=lat, lon_deg=-90.0, alt_m=10.0, heading_rad_cw_north=0.5)


def test_clock_epoch_and_stamps() -> None:
    assert START.start_unix_ns == 1_797_141_600 * 10**9
    assert START.start_utc == "2026-12-13T06:00:00.000Z"
    assert START.ns(1.5) == START.start_unix_ns + 1_500_000_000
    assert START.stamp(0.25) == {"sec": 1_797_141_600, "nsec": 250_000_000}
    assert START.t_s(START.ns(123.456)) == pytest.approx(123.456)
    assert MissionClock.now().start_unix_ns % 10**9 == 0
    with pytest.raises(ValueError, match="time zone"):
        MissionClock.from_utc("2026-12-13T06:00:00")


@given(st.integers(min_value=0, max_value=2**63))
def test_stamp_ns_round_trip(ns: int) -> None:
    s = stamp_ns(ns)
    assert 0 <= s["nsec"] < 10**9 and s["sec"] * 10**9 + s["nsec"] == ns


def test_json_is_strict() -> None:
    assert json.loads(encode({"a": math.nan, "b": (1, 2), "c": b"\x01\x02", "d": float("inf")})) == {
        "a": None, "b": [1, 2], "c": [1, 2], "d": None}
    with pytest.raises(TypeError):
        json_safe(object())


def test_life_cycle_round_trip(tmp_path) -> None:
    path = tmp_path / "x.mcap"
    log = McapLog(path, clock=START).start()
    assert not path.exists(), "nothing under the final name before finish()"
    parts = [p for p in os.listdir(tmp_path) if p.endswith(".part")]
    assert len(parts) == 1 and parts[0].startswith("x.mcap.")  # visible: a killed run's log is not hidden
    for k in range(50):
        log.add("/vehicles/a/position", LOCATION_FIX, k * 10.0, _fix(START.ns(k * 10.0)))
    log.add("/area", GEOJSON, 0.0, fx.geojson_message([]))
    log.add_metadata("tic3.test", {"n": 3, "s": "x"})
    log.finish()
    assert path.exists() and not [p for p in os.listdir(tmp_path) if p.endswith(".part")]
    rb = read_back(path)
    assert rb.complete
    assert rb.counts == {"/vehicles/a/position": 50, "/area": 1}
    assert rb.first_ns["/vehicles/a/position"] == START.start_unix_ns
    assert rb.last_ns["/vehicles/a/position"] == START.ns(490.0)
    assert rb.metadata["tic3.time"]["mission_start_unix_ns"] == str(START.start_unix_ns)
    assert rb.metadata["tic3.test"] == {"n": "3", "s": "x"}
    assert json.loads(rb.schemas[LOCATION_FIX]) == foxglove_schema(LOCATION_FIX)
    assert validate_foxglove_messages(rb) == 51


def test_exception_leaves_a_readable_file_marked_incomplete(tmp_path) -> None:
    path = tmp_path / "x.mcap"
    with pytest.raises(RuntimeError, match="boom"), McapLog(path, clock=START) as log:
        for k in range(20):
            log.add("/vehicles/a/position", LOCATION_FIX, float(k), _fix(START.ns(k)))
        raise RuntimeError("boom")
    rb = read_back(path)
    assert not rb.complete
    assert rb.metadata["tic3.status"]["reason"] == "interrupted by RuntimeError: boom"
    assert rb.counts["/vehicles/a/position"] == 20


def test_ctrl_c_leaves_a_readable_file_marked_incomplete(tmp_path) -> None:
    path = tmp_path / "x.mcap"
    with pytest.raises(KeyboardInterrupt), McapLog(path, clock=START) as log:
        log.add("/vehicles/a/position", LOCATION_FIX, 0.0, _fix(START.ns(0)))
        raise KeyboardInterrupt
    rb = read_back(path)
    assert rb.metadata["tic3.status"]["complete"] == "false"
    assert rb.metadata["tic3.status"]["reason"] == "interrupted (Ctrl-C)"


def test_existing_file_untouched_until_finish(tmp_path) -> None:
    path = tmp_path / "x.mcap"
    path.write_bytes(b"old")
    log = McapLog(path, clock=START).start()
    log.add("/area", GEOJSON, 0.0, fx.geojson_message([]))
    assert path.read_bytes() == b"old"
    log.abort()
    assert path.read_bytes() == b"old" and os.listdir(tmp_path) == ["x.mcap"]


def _finished_log(path) -> None:
    with McapLog(path, clock=START) as log:
        log.add("/area", GEOJSON, 0.0, fx.geojson_message([]))


def test_new_file_gets_the_umask_mode_like_every_other_output(tmp_path) -> None:
    mask = os.umask(0o022)
    try:
        _finished_log(tmp_path / "x.mcap")
    finally:
        os.umask(mask)
    # mkstemp's 0600 would make plan.mcap the only file of a plan folder others cannot read
    assert stat.S_IMODE(os.stat(tmp_path / "x.mcap").st_mode) == 0o644


def test_replaced_file_keeps_its_mode(tmp_path) -> None:
    path = tmp_path / "x.mcap"
    path.write_bytes(b"old")
    os.chmod(path, 0o640)
    _finished_log(path)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o640 and path.read_bytes() != b"old"


def test_time_going_backwards(tmp_path) -> None:
    with McapLog(tmp_path / "r.mcap", clock=START) as log:
        log.add("/vehicles/a/position", LOCATION_FIX, 5.0, _fix(START.ns(5)))
        with pytest.raises(ValueError, match="earlier"):
            log.add("/vehicles/a/position", LOCATION_FIX, 4.0, _fix(START.ns(4)))
    with McapLog(tmp_path / "c.mcap", clock=START, on_backwards="clamp") as log:
        log.add("/vehicles/a/position", LOCATION_FIX, 5.0, _fix(START.ns(5)))
        assert log.add("/vehicles/a/position", LOCATION_FIX, 4.0, _fix(START.ns(4))) == START.ns(5)
    assert read_back(tmp_path / "c.mcap").last_ns["/vehicles/a/position"] == START.ns(5)


def test_one_schema_per_topic(tmp_path) -> None:
    with McapLog(tmp_path / "x.mcap", clock=START) as log:
        log.add("/area", GEOJSON, 0.0, fx.geojson_message([]))
        with pytest.raises(ValueError, match="already carries"):
            log.add("/area", LOCATION_FIX, 1.0, _fix(START.ns(1)))


def test_misuse_is_reported(tmp_path) -> None:
    log = McapLog(tmp_path / "x.mcap", clock=START)
    with pytest.raises(RuntimeError, match="not started"):
        log.add("/area", GEOJSON, 0.0, {"geojson": "{}"})
    log.start()
    log.finish()
    with pytest.raises(RuntimeError, match="finished"):
        log.add("/area", GEOJSON, 0.0, {"geojson": "{}"})
    with pytest.raises(ValueError):
        McapLog(tmp_path / "y.mcap", clock=START, on_backwards="drop")
