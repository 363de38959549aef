"""replay.mcap: flown positions, raw MAVLink both ways, exact flown coverage, same clock as the plan."""

from __future__ import annotations

import json
import math
import threading

import pytest
from pymavlink.dialects.v20 import common as mavlink

from tests.log_support import read_back, synthetic_missions, synthetic_plan, validate_foxglove_messages
from tic3_mav.evaluate import evaluate
from tic3_mav.geo import math_rad_to_compass_deg
from tic3_mav.log.plan_log import write_plan_mcap
from tic3_mav.log.replay_log import ReplayLogger
from tic3_mav.log.summary import mission_start_for_folder, mission_start_unix_ns, summarise_mcap
from tic3_mav.log.writer import MissionClock
from tic3_mav.scenario import load_scenario

START_NS = MissionClock.from_utc("2026-12-13T06:00:00Z").start_unix_ns


@pytest.fixture(scope="module")
def paper():
    sc = load_scenario("missions/tic3_paper.toml")
    plan = synthetic_plan(sc.problem, dt_s=10.0)
    return sc, plan, synthetic_missions(sc, plan)


def _fly(log: ReplayLogger, sc, plan, *, dt_s: float = 5.0, until_s: float | None = None, mav: bool = True) -> int:
    """Feed the logger what a simulator would: telemetry along the plan and MAVLink both ways."""
    f = sc.problem.frame
    mav_enc = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    n = 0
    for tr in plan.trajectories:
        v = sc.problem.vehicle(tr.vehicle)
        end = tr.end_t_s if until_s is None else min(tr.end_t_s, until_s)
        t = tr.start_t_s
        while t <= end:
            x, y = tr.position_at(t)
            lat, lon = f.point_to_wgs84(float(x), float(y))
            hdg = math_rad_to_compass_deg(float(tr.heading_rad[min(len(tr.t_s) - 1, int(t / (tr.t_s[1] - tr.t_s[0])))]))
            log.log_position(tr.vehicle, t, lat, lon, f.origin_alt_amsl_m + v.altitude_m, hdg)
            if mav:
                gpi = mavlink.MAVLink_global_position_int_message(int(t * 1000), int(lat * 1e7), int(lon * 1e7),
                                                                   int(v.altitude_m * 1000), int(v.altitude_m * 1000),
                                                                   0, 0, 0, int(hdg * 100))
                wire = mavlink.MAVLink(None, srcSystem=v.sysid, srcComponent=1)
                decoded = wire.decode(bytearray(gpi.pack(wire)))
                log.log_mavlink(tr.vehicle, "in", decoded, t)
                n += 1
            t += dt_s
        if mav:
            hb = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)
            hb.pack(mav_enc)
            log.log_mavlink(tr.vehicle, "out", hb, tr.start_t_s)
            item = mavlink.MAVLink_mission_item_int_message(v.sysid, 1, 0, 3, 16, 1, 1, math.nan, 2.0, 0, 0,
                                                            255000000, -900000000, 100.0, 0)
            item.pack(mav_enc)
            log.log_mavlink(tr.vehicle, "out", item, tr.start_t_s + 0.5)
            txt = mavlink.MAVLink_statustext_message(6, b"Mission: 1 WP", 0, 0)
            log.log_mavlink(tr.vehicle, "in", txt, tr.start_t_s + 1.0)
            n += 3
    return n


@pytest.fixture(scope="module")
def replay(paper, tmp_path_factory):
    sc, plan, missions = paper
    path = tmp_path_factory.mktemp("replay") / "replay.mcap"
    with ReplayLogger.open(path, scenario=sc, missions=missions, mission_start_unix_ns=START_NS,
                           position_period_s=10.0) as log:
        n_mav = _fly(log, sc, plan, dt_s=10.0)
        res = log.close({"result": "all missions complete"})
    return res, read_back(path), n_mav


def test_channels_and_counts(paper, replay) -> None:
    sc, plan, _missions = paper
    res, rb, n_mav = replay
    assert rb.complete and res.complete
    names = [v.name for v in sc.problem.vehicles]
    for n in names:
        for t in ("mission", "mission_items", "position", "footprint"):
            assert f"/vehicles/{n}/{t}" in rb.topics
        assert rb.topics[f"/mavlink/{n}/GLOBAL_POSITION_INT"] == "tic3.mavlink.GLOBAL_POSITION_INT"
        assert rb.counts[f"/mavlink/{n}/HEARTBEAT"] == 1 and rb.counts[f"/mavlink/{n}/MISSION_ITEM_INT"] == 1
        tr = plan.trajectory(n)
        # telemetry every 10 s, positions logged at most every 10 s
        assert rb.counts[f"/vehicles/{n}/position"] == math.floor(tr.end_t_s / 10.0) + 1
    for t in ("/area", "/no_fly", "/coverage", "/coverage/area", "/scene", "/tf"):
        assert t in rb.topics
    assert sum(n for t, n in rb.counts.items() if t.startswith("/mavlink/")) == n_mav
    assert rb.counts["/scene"] == 2  # the set-up at start, the flown paths at the end
    assert rb.first_ns["/area"] == START_NS


def test_foxglove_messages_validate(replay) -> None:
    _, rb, _ = replay
    assert validate_foxglove_messages(rb) > 1000


def test_mavlink_messages_carry_every_field_and_validate_against_their_schema(replay) -> None:
    import jsonschema

    _, rb, _ = replay
    for topic, schema_name in rb.topics.items():
        if not topic.startswith("/mavlink/"):
            continue
        schema = json.loads(rb.schemas[schema_name])
        validator = jsonschema.validators.validator_for(schema)(schema)
        for _, msg in rb.messages[topic]:
            validator.validate(msg)
    _, item = rb.messages["/mavlink/uav1/MISSION_ITEM_INT"][0]
    assert set(mavlink.MAVLink_mission_item_int_message.fieldnames) <= set(item)
    assert item["param1"] is None and item["x"] == 255000000 and item["_link"]["direction"] == "out"
    _, gpi = rb.messages["/mavlink/usv/GLOBAL_POSITION_INT"][3]
    assert gpi["_link"] == {**gpi["_link"], "direction": "in", "src_system": 3, "src_component": 1}
    _, txt = rb.messages["/mavlink/usv/STATUSTEXT"][0]
    assert txt["text"] == "Mission: 1 WP"


def test_flown_coverage_is_exact(paper, replay) -> None:
    sc, plan, _ = paper
    _res, rb, _ = replay
    cov = [m["fleet_fraction"] for _, m in rb.messages["/coverage"]]
    assert cov == sorted(cov)
    # flown = the plan sampled every 5 s: same coverage up to the chord error of 5 s samples
    assert cov[-1] == pytest.approx(evaluate(sc.problem, plan.trajectories).coverage_fraction, abs=2e-3)
    s = rb.metadata["tic3.summary"]
    assert float(s["flown_coverage_fraction"]) == pytest.approx(cov[-1], abs=1e-6)
    assert json.loads(s["run"]) == {"result": "all missions complete"}


def test_same_clock_as_plan(paper, replay, tmp_path) -> None:
    sc, plan, missions = paper
    res, rb, _ = replay
    write_plan_mcap(tmp_path / "plan.mcap", scenario=sc, plan=plan, missions=missions, mission_start_unix_ns=START_NS)
    assert mission_start_unix_ns(tmp_path / "plan.mcap") == START_NS == res.mission_start_unix_ns
    assert mission_start_for_folder(tmp_path) == START_NS
    (tmp_path / "plan.json").write_text(json.dumps({"mission_start_unix_ns": START_NS + 5}))
    assert mission_start_for_folder(tmp_path) == START_NS + 5
    plan_s = summarise_mcap(tmp_path / "plan.mcap")
    replay_s = summarise_mcap(rb.path)
    assert plan_s.channel("/vehicles/usv/position").first_ns == replay_s.channel("/vehicles/usv/position").first_ns


def test_interrupted_replay_is_readable_and_incomplete(paper, tmp_path) -> None:
    sc, plan, missions = paper
    path = tmp_path / "replay.mcap"
    with pytest.raises(KeyboardInterrupt), ReplayLogger.open(path, scenario=sc, missions=missions,
                                                              mission_start_unix_ns=START_NS) as log:
        _fly(log, sc, plan, dt_s=20.0, until_s=3000.0, mav=False)
        raise KeyboardInterrupt
    rb = read_back(path)
    assert not rb.complete and rb.metadata["tic3.status"]["reason"] == "interrupted (Ctrl-C)"
    assert rb.last_ns["/vehicles/usv/position"] == START_NS + 3000 * 10**9
    assert "/coverage" in rb.counts and rb.last_ns["/coverage"] == START_NS + 3000 * 10**9
    assert validate_foxglove_messages(rb) > 0


def test_threads_may_log_concurrently(paper, tmp_path) -> None:
    sc, _plan, _missions = paper
    path = tmp_path / "replay.mcap"
    log = ReplayLogger.open(path, scenario=sc, mission_start_unix_ns=START_NS, position_period_s=0)

    def feed(name: str) -> None:
        for k in range(300):
            log.log_mavlink(name, "in", mavlink.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3), k * 0.1)
            log.log_position(name, k * 0.1, 25.5, -90.0 + k * 1e-4, 100.0, None)

    threads = [threading.Thread(target=feed, args=(v.name,)) for v in sc.problem.vehicles]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    log.close()
    rb = read_back(path)
    for v in sc.problem.vehicles:
        assert rb.counts[f"/mavlink/{v.name}/HEARTBEAT"] == 300 and rb.counts[f"/vehicles/{v.name}/position"] == 300


def test_bad_input_is_reported(paper, tmp_path) -> None:
    sc, *_ = paper
    with ReplayLogger.open(tmp_path / "r.mcap", scenario=sc, mission_start_unix_ns=START_NS) as log:
        with pytest.raises(ValueError, match="unknown vehicle 'nobody'"):
            log.log_position("nobody", 0.0, 25.5, -90.0, 0.0)
        with pytest.raises(ValueError, match="direction"):
            log.log_mavlink("usv", "sideways", mavlink.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3), 0.0)
        log.log_position("usv", 1.0, math.nan, -90.0, 0.0)  # telemetry gap: ignored
    rb = read_back(tmp_path / "r.mcap")
    assert rb.complete and "/vehicles/usv/position" not in rb.counts


def test_replay_with_the_plan_beside_the_flight(paper, tmp_path) -> None:
    from tic3_mav.log import channels as ch
    from tic3_mav.log.plan_log import auto_position_period_s

    sc, plan, missions = paper
    path = tmp_path / "replay.mcap"
    with ReplayLogger.open(path, scenario=sc, missions=missions, plan=plan, mission_start_unix_ns=START_NS) as log:
        _fly(log, sc, plan, dt_s=60.0, until_s=1200.0, mav=False)
    rb = read_back(path)
    period = auto_position_period_s(max(tr.end_t_s for tr in plan.trajectories))
    for tr in plan.trajectories:
        t = f"/planned/vehicles/{tr.vehicle}/position"
        assert rb.counts[t] == len(ch.sample_times(tr.start_t_s, tr.end_t_s, period))
        assert rb.last_ns[t] == START_NS + round(tr.end_t_s * 1e9)
        assert rb.last_ns[f"/vehicles/{tr.vehicle}/position"] == START_NS + 1200 * 10**9
    for _, scene in rb.messages["/scene"]:
        assert {f"planned/{tr.vehicle}" for tr in plan.trajectories} <= {e["id"] for e in scene["entities"]}
    assert validate_foxglove_messages(rb) > 0
