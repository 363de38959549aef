"""tic3_mav.log.recover: the partial log of a killed run becomes a finished, indexed MCAP file, read back with
the mcap library's own readers (indexed reader, stream reader with CRCs, summary section)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import NonSeekingReader, make_reader

from tests.conftest import REPO
from tic3_mav.log import foxglove as fx
from tic3_mav.log.__main__ import main as log_main
from tic3_mav.log.recover import (
    PART_RE,
    RecoveryError,
    interrupted_logs,
    recover_log,
    target_of,
    writer_alive,
)
from tic3_mav.log.schemas import LOCATION_FIX
from tic3_mav.log.summary import summarise_mcap
from tic3_mav.log.writer import McapLog, MissionClock

START = MissionClock.from_utc("2026-12-13T06:00:00Z")


def _fix(t_s: float) -> dict:
    return fx.location_fix(START.ns(t_s), frame_id="a", lat_deg=25.5, lon_deg=-90.0, alt_m=10.0,
                           heading_rad_cw_north=0.5)


def read_every_message(path: Path) -> tuple[int, int, dict[str, int]]:
    """(messages via the indexed reader, via the CRC-checking stream reader, the summary's statistics)."""
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None and summary.chunk_indexes
        indexed = sum(1 for _ in reader.iter_messages())
        stats = {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}
    with open(path, "rb") as f:
        streamed = sum(1 for _ in NonSeekingReader(f, validate_crcs=True).iter_messages())
    return indexed, streamed, stats


def messages_in_partial(part: Path) -> int:
    """What the partial file of a killed writer holds: the messages the mcap library's own stream reader
    yields from it before the torn end (every whole chunk; the chunk being written when it died is lost)."""
    n = 0
    with open(part, "rb") as f:
        try:
            for _ in NonSeekingReader(f, validate_crcs=True).iter_messages(log_time_order=False):  # as stored
                n += 1
        except Exception:  # the torn end of the file (EndOfFile, a short record): what follows is lost
            pass
    return n


def _killed_copy(log: McapLog, tmp_path: Path) -> Path:
    """What a SIGKILL leaves: the partial file as it is on disk now, its writer gone."""
    part = next(p for p in tmp_path.iterdir() if PART_RE.match(p.name))
    dead = tmp_path / part.name.replace(".part", "x.part")
    shutil.copy(part, dead)
    return dead


def test_the_partial_file_is_visible_locked_and_named_after_its_target(tmp_path) -> None:
    log = McapLog(tmp_path / "x.mcap", clock=START).start()
    (part,) = [p for p in tmp_path.iterdir() if p.name.endswith(".part")]
    assert part.name.startswith("x.mcap.") and target_of(part) == tmp_path / "x.mcap"
    assert writer_alive(part) and interrupted_logs(tmp_path) == []
    with pytest.raises(RecoveryError, match="still running"):
        recover_log(part)
    log.finish()
    assert not part.exists() and (tmp_path / "x.mcap").is_file()


def test_a_flushed_log_loses_nothing_before_its_last_flush(tmp_path) -> None:
    log = McapLog(tmp_path / "x.mcap", clock=START, chunk_size=1 << 30).start()
    for k in range(300):
        log.add("/vehicles/a/position", LOCATION_FIX, float(k), _fix(k))
    log.flush()
    for k in range(300, 320):  # still in the chunk being built: lost when the process dies now
        log.add("/vehicles/a/position", LOCATION_FIX, float(k), _fix(k))
    dead = _killed_copy(log, tmp_path)
    log.abort()
    assert messages_in_partial(dead) == 300
    r = recover_log(dead)
    assert r.messages == 300 and not dead.exists() and r.path.name.startswith("x.recovered-")
    indexed, streamed, stats = read_every_message(r.path)
    assert indexed == streamed == 300 and stats == {"/vehicles/a/position": 300}
    s = summarise_mcap(r.path)
    assert s.complete is False and s.metadata["tic3.status"]["messages"] == "300"
    assert s.mission_start_unix_ns == START.start_unix_ns  # the tic3.time record came along
    assert s.channel("/vehicles/a/position").last_ns == START.ns(299)


def test_flush_period_bounds_the_loss(tmp_path, monkeypatch) -> None:
    """With flush_period_s the chunk in progress goes to disk once that much wall time passed (clock faked)."""
    import tic3_mav.log.writer as writer

    now = [1000.0]
    monkeypatch.setattr(writer.time, "monotonic", lambda: now[0])
    log = McapLog(tmp_path / "x.mcap", clock=START, chunk_size=1 << 30, flush_period_s=2.0).start()
    for k in range(100):
        now[0] += 0.1  # 10 messages per (fake) second: a flush every 20 messages
        log.add("/vehicles/a/position", LOCATION_FIX, float(k), _fix(k))
    dead = _killed_copy(log, tmp_path)
    log.abort()
    assert recover_log(dead).messages >= 100 - 20


def test_the_next_log_in_the_folder_recovers_a_dead_one(tmp_path) -> None:
    log = McapLog(tmp_path / "replay.mcap", clock=START).start()
    for k in range(10):
        log.add("/vehicles/a/position", LOCATION_FIX, float(k), _fix(k))
    log.flush()
    dead = _killed_copy(log, tmp_path)
    log.abort()  # (the copy stands for the file of a killed process: unlocked)
    nxt = McapLog(tmp_path / "replay.mcap", clock=START).start()
    assert [r.messages for r in nxt.recovered] == [10] and not dead.exists()
    nxt.finish()
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names[0] == "replay.mcap" and names[1].startswith("replay.recovered-") and len(names) == 2


def test_recover_refuses_what_is_not_an_mcap_and_never_overwrites(tmp_path, capsys) -> None:
    junk = tmp_path / "replay.mcap.abcd.part"
    junk.write_bytes(b"not an mcap at all")
    assert log_main(["recover", str(junk)]) == 2
    assert "not an MCAP file" in capsys.readouterr().err and junk.exists()
    log = McapLog(tmp_path / "y.mcap", clock=START).start()
    log.add("/vehicles/a/position", LOCATION_FIX, 0.0, _fix(0))
    log.flush()
    dead = _killed_copy(log, tmp_path)
    log.abort()
    (tmp_path / "taken.mcap").write_bytes(b"x")
    assert log_main(["recover", str(dead), "--out", str(tmp_path / "taken.mcap")]) == 2
    assert "exists" in capsys.readouterr().err and (tmp_path / "taken.mcap").read_bytes() == b"x"


@pytest.mark.slow
@pytest.mark.sim
def test_sigkill_mid_replay_then_recover_and_read_every_message(mini_plan: Path, tmp_path: Path, capsys) -> None:
    """The issue's case: ``tic3 simulate`` killed outright mid-flight; its log is recovered and every message
    it holds is read with the mcap library, through the index, the CRC-checked stream and the summary."""
    folder = tmp_path / "plan"
    shutil.copytree(mini_plan, folder)
    for f in folder.glob("replay.*"):
        f.unlink()
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-m", "tic3_mav.cli", "simulate", str(folder), "--speedup", "20",
                             "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env,
                            start_new_session=True)
    try:
        # kill once the flight is being logged: the partial file has grown at least three times (set-up, then
        # periodic flushes of flown telemetry); bounded by the process ending on its own (then we failed)
        sizes: list[int] = []
        deadline = time.monotonic() + 240  # only a guard against a hang, not a measurement
        while len(set(sizes)) < 4 and proc.poll() is None and time.monotonic() < deadline:
            parts = [p for p in folder.iterdir() if PART_RE.match(p.name)]
            if parts:
                sizes.append(parts[0].stat().st_size)
            time.sleep(0.2)
        assert proc.poll() is None, "tic3 simulate ended before it could be killed mid-replay: " + \
            proc.stderr.read().decode(errors="replace")[-2000:]
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    assert not (folder / "replay.mcap").exists()
    (part,) = [p for p in folder.iterdir() if PART_RE.match(p.name)]
    assert not part.name.startswith(".")  # the user sees it
    held = messages_in_partial(part)
    assert held > 0, "the killed run's partial file holds flushed messages"

    assert log_main(["recover", str(folder)]) == 0
    out = capsys.readouterr().out
    (rec,) = folder.glob("replay.recovered-*.mcap")
    assert f"-> {rec}" in out and not part.exists()
    indexed, streamed, stats = read_every_message(rec)
    s = summarise_mcap(rec)
    assert indexed == streamed == sum(stats.values()) == s.message_count == held
    assert s.complete is False and "recovered from the partial file" in s.metadata["tic3.status"]["reason"]
    flown = [c for c in s.channels if c.topic.startswith("/vehicles/") and c.topic.endswith("/position")]
    assert flown and all(c.message_count > 0 for c in flown), "flown positions are in the recovered log"
    # and tic3 itself reads it
    assert log_main([str(rec)]) == 0 and "INCOMPLETE" in capsys.readouterr().out
