"""plan.mcap: every channel, counts, time ranges, official schemas, exact coverage, size, interruption."""

from __future__ import annotations

import json

import pytest

from tests.log_support import read_back, synthetic_missions, synthetic_plan, validate_foxglove_messages
from tic3_mav.evaluate import evaluate
from tic3_mav.log import channels as ch
from tic3_mav.log import plan_log
from tic3_mav.log.plan_log import write_plan_mcap
from tic3_mav.log.writer import MissionClock
from tic3_mav.scenario import load_scenario

START_NS = MissionClock.from_utc("2026-12-13T06:00:00Z").start_unix_ns


@pytest.fixture(scope="module")
def paper():
    sc = load_scenario("missions/tic3_paper.toml")
    plan = synthetic_plan(sc.problem)
    return sc, plan, synthetic_missions(sc, plan), evaluate(sc.problem, plan.trajectories)


@pytest.fixture(scope="module")
def paper_mcap(paper, tmp_path_factory):
    sc, plan, missions, ev = paper
    path = tmp_path_factory.mktemp("plan") / "plan.mcap"
    res = write_plan_mcap(path, scenario=sc, plan=plan, missions=missions, evaluation=ev,
                          mission_start_unix_ns=START_NS)
    return res, read_back(path)


def test_every_channel_with_its_schema(paper, paper_mcap) -> None:
    sc, *_ = paper
    res, rb = paper_mcap
    want = {"/area": "foxglove.GeoJSON", "/no_fly": "foxglove.GeoJSON", "/coverage": "tic3.Coverage",
            "/coverage/area": "foxglove.GeoJSON", "/scene": "foxglove.SceneUpdate", "/tf": "foxglove.FrameTransforms"}
    for v in sc.problem.vehicles:
        want |= {f"/vehicles/{v.name}/mission": "foxglove.GeoJSON",
                 f"/vehicles/{v.name}/mission_items": "tic3.MissionItemIntList",
                 f"/vehicles/{v.name}/position": "foxglove.LocationFix",
                 f"/vehicles/{v.name}/footprint": "foxglove.GeoJSON"}
    assert rb.topics == want
    assert res.topics == want
    assert res.complete and rb.complete
    assert res.message_count == sum(rb.counts.values())


def test_counts_and_time_ranges(paper, paper_mcap) -> None:
    _sc, plan, *_ = paper
    _, rb = paper_mcap
    end_s = max(tr.end_t_s for tr in plan.trajectories)
    period = plan_log.auto_position_period_s(end_s)
    for tr in plan.trajectories:
        t = f"/vehicles/{tr.vehicle}/position"
        assert rb.counts[t] == len(ch.sample_times(tr.start_t_s, tr.end_t_s, period))
        assert rb.first_ns[t] == START_NS + round(tr.start_t_s * 1e9)
        assert rb.last_ns[t] == START_NS + round(tr.end_t_s * 1e9)
        assert rb.counts[f"/vehicles/{tr.vehicle}/footprint"] == rb.counts["/coverage/area"]
    assert rb.counts["/coverage"] == plan_log.COVERAGE_POINTS
    assert rb.counts["/coverage/area"] == len(range(0, plan_log.COVERAGE_POINTS, plan_log.FOOTPRINT_EVERY))
    assert rb.counts["/tf"] == len(ch.sample_times(0.0, end_s, period))
    for t in ("/area", "/no_fly", "/scene"):
        assert rb.counts[t] == 1 and rb.first_ns[t] == START_NS
    assert rb.last_ns["/coverage"] == START_NS + round(end_s * 1e9)
    assert min(rb.first_ns.values()) == START_NS


def test_messages_validate_against_foxglove_schemas(paper_mcap) -> None:
    _, rb = paper_mcap
    n_foxglove = sum(n for t, n in rb.counts.items() if rb.topics[t].startswith("foxglove."))
    assert validate_foxglove_messages(rb) == n_foxglove


def test_positions_are_wgs84_along_the_plan(paper, paper_mcap) -> None:
    sc, plan, *_ = paper
    _, rb = paper_mcap
    f = sc.problem.frame
    tr = plan.trajectory("usv")
    for ns, msg in rb.messages["/vehicles/usv/position"][::97]:
        t = (ns - START_NS) * 1e-9
        x, y = tr.position_at(t)
        assert f.point_to_local(msg["latitude"], msg["longitude"]) == pytest.approx((float(x), float(y)), abs=0.01)
        assert msg["timestamp"]["sec"] * 10**9 + msg["timestamp"]["nsec"] == ns
        assert 0 <= msg["heading"] < 6.2832


def test_geojson_is_lon_lat(paper, paper_mcap) -> None:
    _sc, *_ = paper
    _, rb = paper_mcap
    area = json.loads(rb.messages["/area"][0][1]["geojson"])
    ring = area["features"][0]["geometry"]["coordinates"][0]
    lons, lats = zip(*ring, strict=True)
    assert min(lons) < -90 < max(lons) and min(lats) < 25.5 < max(lats)  # origin 25.5 N, 90 W
    mission = json.loads(rb.messages["/vehicles/uav1/mission"][0][1]["geojson"])
    seqs = [f["properties"]["seq"] for f in mission["features"] if f["geometry"]["type"] == "Point"]
    assert seqs == list(range(len(seqs))) and seqs


def test_mission_items_carry_every_field(paper, paper_mcap) -> None:
    _, _, missions, _ = paper
    _, rb = paper_mcap
    m = missions[0]
    msg = rb.messages[f"/vehicles/{m.vehicle}/mission_items"][0][1]
    assert msg["mission_count"] == len(m.items) == len(msg["mission"])
    for it, d in zip(m.items, msg["mission"], strict=True):
        assert (d["seq"], d["frame"], d["command"], d["current"], d["autocontinue"], d["x"], d["y"],
                d["mission_type"], d["target_system"]) == (it.seq, it.frame, it.command, it.current,
                                                           it.autocontinue, it.x, it.y, it.mission_type, m.sysid)
        assert d["param4"] is None if it.param4 != it.param4 else d["param4"] == it.param4
    assert msg["fence_count"] == len(m.fence_items()) == len(msg["fence"])


def test_coverage_is_the_evaluators(paper, paper_mcap) -> None:
    _sc, _plan, _, ev = paper
    _, rb = paper_mcap
    cov = [m for _, m in rb.messages["/coverage"]]
    fr = [c["fleet_fraction"] for c in cov]
    assert fr == sorted(fr) and 0 <= fr[0] < fr[-1]  # at t = 0 each footprint disk is already seen
    assert fr[-1] == pytest.approx(ev.coverage_fraction, abs=2e-5)  # slice-wise vs whole-path buffering
    for name, f in ev.per_vehicle_fraction.items():
        assert cov[-1]["per_vehicle_fraction"][name] == pytest.approx(f, abs=2e-5)
    last_area = json.loads(rb.messages["/coverage/area"][-1][1]["geojson"])["features"][0]["properties"]["fraction"]
    assert last_area == pytest.approx(ev.coverage_fraction, abs=2e-5)


def test_metadata_records(paper, paper_mcap) -> None:
    sc, plan, _, ev = paper
    _, rb = paper_mcap
    md = rb.metadata
    assert md["tic3.scenario"]["text"] == sc.text
    assert md["tic3.tool"]["name"] == "tic3-mav" and md["tic3.tool"]["foxglove_schemas"] == "@foxglove/schemas@2.1.0"
    assert json.loads(md["tic3.planner"]["settings"])["time_limit_s"] == sc.problem.planner.budget.time_limit_s
    assert md["tic3.planner"]["method"] == plan.method
    assert float(md["tic3.summary"]["coverage_fraction"]) == pytest.approx(ev.coverage_fraction, abs=1e-6)
    assert md["tic3.time"]["mission_start_unix_ns"] == str(START_NS)
    assert md["tic3.time"]["mission_start_utc"] == "2026-12-13T06:00:00.000Z"


def test_scene_draws_everything(paper, paper_mcap) -> None:
    sc, *_ = paper
    _, rb = paper_mcap
    ids = {e["id"] for e in rb.messages["/scene"][0][1]["entities"]}
    names = [v.name for v in sc.problem.vehicles]
    assert {"area", "no_fly/restricted"} | {f"path/{n}" for n in names} | {f"mission/{n}" for n in names} \
        | {f"vehicle/{n}" for n in names} == ids
    tf = rb.messages["/tf"][0][1]["transforms"]
    assert {t["child_frame_id"] for t in tf} == set(names) and {t["parent_frame_id"] for t in tf} == {"local"}


def test_paper_plan_size_and_reported_write_time(paper_mcap) -> None:
    res, _ = paper_mcap
    assert res.size_bytes < 50e6
    assert res.write_s > 0  # reported; how fast is a benchmark (docs/mcap.md), not a test of this machine


def test_interrupted_plan_write_is_readable_and_incomplete(paper, tmp_path, monkeypatch) -> None:
    sc, plan, missions, ev = paper

    def boom(*a, **k):
        raise RuntimeError("evaluator failed")

    monkeypatch.setattr(plan_log, "coverage_series", boom)
    path = tmp_path / "plan.mcap"
    with pytest.raises(RuntimeError, match="evaluator failed"):
        write_plan_mcap(path, scenario=sc, plan=plan, missions=missions, evaluation=ev, mission_start_unix_ns=START_NS)
    rb = read_back(path)
    assert not rb.complete and "evaluator failed" in rb.metadata["tic3.status"]["reason"]
    assert rb.metadata["tic3.scenario"]["text"] == sc.text
    assert rb.counts["/area"] == 1 and rb.counts["/scene"] == 1 and "/coverage" not in rb.counts


def test_bad_period(paper, tmp_path) -> None:
    sc, plan, _missions, _ev = paper
    with pytest.raises(ValueError, match="position_period_s"):
        write_plan_mcap(tmp_path / "p.mcap", scenario=sc, plan=plan, position_period_s=0)
    assert not (tmp_path / "p.mcap").exists()


def test_plan_write_interrupted_mid_stream(paper, tmp_path, monkeypatch) -> None:
    sc, plan, missions, ev = paper
    real = plan_log.McapLog.add_at_ns

    def add_then_stop(self, *a, **k):
        if self.message_count == 1000:
            raise KeyboardInterrupt
        return real(self, *a, **k)

    monkeypatch.setattr(plan_log.McapLog, "add_at_ns", add_then_stop)
    path = tmp_path / "plan.mcap"
    with pytest.raises(KeyboardInterrupt):
        write_plan_mcap(path, scenario=sc, plan=plan, missions=missions, evaluation=ev, mission_start_unix_ns=START_NS)
    rb = read_back(path)
    assert sum(rb.counts.values()) == 1000
    assert rb.metadata["tic3.status"] == {**rb.metadata["tic3.status"], "complete": "false",
                                          "reason": "interrupted (Ctrl-C)", "messages": "1000"}
    assert validate_foxglove_messages(rb) > 0


@pytest.mark.slow
def test_paper_lawnmower_plan_with_real_missions(tmp_path) -> None:
    """The real baseline planner and the real mission builder on the paper scenario: under 50 MB, valid."""
    from tic3_mav.mission import fence_for_problem, to_mission
    from tic3_mav.plan.lawnmower.search import plan_lawnmower
    from tic3_mav.plan.termination import Budget
    from tic3_mav.problem import default_tolerance_m
    from tic3_mav.waypoints import to_waypoints

    sc = load_scenario("missions/tic3_paper.toml")
    p = sc.problem
    plan = plan_lawnmower(p, Budget.from_limits(time_limit_s=5))
    missions = [to_mission(to_waypoints(tr, tolerance_m=default_tolerance_m(p.vehicle(tr.vehicle).footprint_radius_m),
                                        no_fly=[z.polygon for z in p.no_fly]),
                           p.vehicle(tr.vehicle), p.frame, fence=fence_for_problem(p))
                for tr in plan.trajectories]
    ev = evaluate(p, plan.trajectories)
    res = write_plan_mcap(tmp_path / "plan.mcap", scenario=sc, plan=plan, missions=missions, evaluation=ev)
    rb = read_back(res.path)
    assert res.size_bytes < 50e6 and rb.complete
    n_foxglove = sum(n for t, n in rb.counts.items() if rb.topics[t].startswith("foxglove."))
    assert validate_foxglove_messages(rb) == n_foxglove
    assert rb.messages["/coverage"][-1][1]["fleet_fraction"] == pytest.approx(ev.coverage_fraction, abs=2e-5)
    for m in missions:
        items = rb.messages[f"/vehicles/{m.vehicle}/mission_items"][0][1]
        assert [d["command"] for d in items["mission"]] == [it.command for it in m.items]
        assert [d["seq"] for d in items["mission"]] == list(range(len(m.items)))


def test_plan_without_trajectories(tmp_path) -> None:
    """An infeasible plan still gets a reviewable file: area, no-fly zones, scene and metadata."""
    from tic3_mav.trajectory import Plan, PlanStatus

    sc = load_scenario("missions/small_field.toml")
    plan = Plan("tic3", PlanStatus.INFEASIBLE, (), sc.problem.planner, runtime_s=0.1)
    res = write_plan_mcap(tmp_path / "plan.mcap", scenario=sc, plan=plan, mission_start_unix_ns=START_NS)
    rb = read_back(res.path)
    assert rb.complete and set(rb.counts) == {"/area", "/no_fly", "/scene"}
    assert rb.metadata["tic3.planner"]["status"] == "infeasible"
    assert validate_foxglove_messages(rb) == 3
