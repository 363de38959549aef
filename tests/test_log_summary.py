"""summarise_mcap: channels, counts, time range and metadata read back with the mcap library."""

from __future__ import annotations

import json

import pytest

from tests.log_support import read_back, synthetic_missions, synthetic_plan
from tic3_mav.log import McapReadError, format_summary, print_summary, summarise_mcap, write_plan_mcap
from tic3_mav.log.writer import McapLog, MissionClock
from tic3_mav.scenario import load_scenario

START_NS = MissionClock.from_utc("2026-12-13T06:00:00Z").start_unix_ns


@pytest.fixture(scope="module")
def plan_mcap(tmp_path_factory):
    sc = load_scenario("missions/small_field.toml")
    plan = synthetic_plan(sc.problem, dt_s=5.0)
    path = tmp_path_factory.mktemp("s") / "plan.mcap"
    write_plan_mcap(path, scenario=sc, plan=plan, missions=synthetic_missions(sc, plan), mission_start_unix_ns=START_NS)
    return sc, plan, path


def test_summary_matches_an_independent_read(plan_mcap) -> None:
    sc, plan, path = plan_mcap
    s = summarise_mcap(path)
    rb = read_back(path, keep=False)
    assert {c.topic: c.message_count for c in s.channels} == dict(rb.counts)
    assert {c.topic: c.schema for c in s.channels} == rb.topics
    ranges = {t: (rb.first_ns[t], rb.last_ns[t]) for t in rb.counts}
    assert {c.topic: (c.first_ns, c.last_ns) for c in s.channels} == ranges
    assert s.message_count == sum(rb.counts.values())
    assert s.start_ns == START_NS and s.end_ns == START_NS + round(max(t.end_t_s for t in plan.trajectories) * 1e9)
    assert s.complete is True and s.mission_start_unix_ns == START_NS and s.crc_checked
    assert s.compression == ("zstd",) and s.chunk_count >= 1
    assert "foxglove.LocationFix" in s.schemas and s.library.startswith("tic3-mav/")
    assert s.metadata["tic3.scenario"]["text"] == sc.text


def test_format_and_print(plan_mcap, capsys) -> None:
    sc, _, path = plan_mcap
    text = format_summary(summarise_mcap(path))
    assert "complete" in text and "CRCs ok" in text and "/vehicles/" in text
    assert "mission start 2026-12-13T06:00" in text
    assert print_summary(path, as_json=True) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["complete"] is True and d["mission_start_unix_ns"] == START_NS
    assert "text" not in d["metadata"].get("tic3.scenario", {}) or len(sc.text) <= 2000


def test_incomplete_file_is_reported(tmp_path) -> None:
    path = tmp_path / "x.mcap"
    with pytest.raises(KeyboardInterrupt), McapLog(path, clock=MissionClock(START_NS)):
        raise KeyboardInterrupt
    s = summarise_mcap(path)
    assert s.complete is False and "INCOMPLETE (interrupted (Ctrl-C))" in format_summary(s)


def test_unreadable_files(tmp_path, capsys) -> None:
    with pytest.raises(McapReadError, match="no such file"):
        summarise_mcap(tmp_path / "missing.mcap")
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    with pytest.raises(McapReadError, match=r"bad\.mcap: not an MCAP file"):
        summarise_mcap(bad)
    assert print_summary(bad) == 1
    out = capsys.readouterr()
    assert "bad.mcap" in out.err and out.out == ""  # errors on stderr, stdout stays clean for --json
    with pytest.raises(McapReadError, match="is a folder"):
        summarise_mcap(tmp_path)


def test_truncated_file_is_reported(plan_mcap, tmp_path) -> None:
    _, _, path = plan_mcap
    cut = tmp_path / "cut.mcap"
    for size in (1000, path.stat().st_size // 2, path.stat().st_size - 3):
        cut.write_bytes(path.read_bytes()[:size])
        with pytest.raises(McapReadError, match=r"cut\.mcap: incomplete MCAP file: it ends without the MCAP footer"):
            summarise_mcap(cut)


def test_corrupted_chunk_fails_the_crc(plan_mcap, tmp_path) -> None:
    _, _, path = plan_mcap
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0xFF
    bad = tmp_path / "flip.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(McapReadError):
        summarise_mcap(bad)


def test_command_line_reader_closing_the_pipe_is_no_traceback(plan_mcap) -> None:
    import subprocess
    import sys

    _, _, path = plan_mcap
    for _ in range(3):  # `python -m tic3_mav.log plan.mcap | head -1`: the reader goes away early
        p = subprocess.Popen([sys.executable, "-m", "tic3_mav.log", str(path), str(path), str(path)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        p.stdout.read(10)
        p.stdout.close()
        err = p.stderr.read().decode()
        p.stderr.close()
        assert p.wait(timeout=60) == 0 and "Traceback" not in err, err
