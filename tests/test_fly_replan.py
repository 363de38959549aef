"""Re-planning in flight (tic3_mav.fly.replan, tic3_mav.fly.closed_loop): each trigger, the no-feasible-plan
fallback, a failed in-flight upload (the previous mission keeps flying), and a lost vehicle's ground won back
on the mock fleet."""

from __future__ import annotations

import json
import math
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Polygon

from tic3_mav.cli import main
from tic3_mav.fly.closed_loop import SPRINT_MARGIN, ClosedLoop, ControlSettings
from tic3_mav.fly.faults import PopUpZone
from tic3_mav.fly.replan import StartState, replan_fleet
from tic3_mav.link.telemetry import VehicleRecord
from tic3_mav.mission import MAV_CMD_DO_CHANGE_SPEED
from tic3_mav.trajectory import Trajectory


@pytest.fixture(scope="module")
def mini(mini_plan: Path):
    from tic3_mav.export.folder import load_missions, read_plan_folder

    scenario, plan = read_plan_folder(mini_plan)
    return scenario, plan, load_missions(mini_plan)


class _Recorder:
    """The records a TelemetryRecorder keeps, filled by hand (what the ground station would have seen)."""

    def __init__(self, names: list[str]) -> None:
        self.records = {n: VehicleRecord(n, i + 1) for i, n in enumerate(names)}


def _see(rec: VehicleRecord, frame, t_s: float, x_m: float, y_m: float, *, auto: bool = True) -> None:
    lat, lon = frame.point_to_wgs84(x_m, y_m)
    for arr, v in ((rec.t_s, t_s), (rec.lat_deg, lat), (rec.lon_deg, lon), (rec.alt_amsl_m, 100.0),
                   (rec.heading_deg, 0.0)):
        arr.append(v)
    rec.last_t_s, rec.current_seq, rec.mission_state, rec.heartbeats = t_s, 3, 3, 5
    rec.base_mode = 128 | 1 | (4 if auto else 0)


def _loop(mini, **settings) -> tuple[ClosedLoop, _Recorder]:
    scenario, plan, missions = mini
    loop = ClosedLoop(scenario.problem, plan, missions, settings=ControlSettings(keep_schedule=False, **settings))
    rec = _Recorder([m.vehicle for m in missions])
    loop.begin(rec, {}, {})  # type: ignore[arg-type]
    for name, tr in loop.tracked.items():  # every vehicle exactly where its plan has it at t = 100 s
        traj = tr.trajectory
        assert traj is not None
        _see(rec.records[name], scenario.frame, 100.0, float(np.interp(100.0, traj.t_s, traj.x_m)),
             float(np.interp(100.0, traj.t_s, traj.y_m)))
    return loop, rec


def test_no_trigger_while_the_fleet_flies_its_plan(mini) -> None:
    loop, _ = _loop(mini)
    assert loop.replan_triggers(100.0, {}, []) == ([], False)


def test_a_lost_vehicle_triggers_once(mini) -> None:
    loop, _ = _loop(mini)
    trig, _ = loop.replan_triggers(100.0, {"b": 90.0}, [])
    assert trig == ["lost: b silent since 90 s"]
    assert loop.replan_triggers(130.0, {"b": 90.0}, []) == ([], False)


def test_leaving_auto_counts_as_lost(mini) -> None:
    loop, rec = _loop(mini)
    rec.records["a"].base_mode &= ~4
    trig, _ = loop.replan_triggers(100.0, {}, [])
    assert len(trig) == 1 and trig[0].startswith("lost: a left AUTO") and loop.tracked["a"].dropped


def test_a_projected_exit_miss_beyond_half_alpha_t_triggers(mini) -> None:
    loop, _ = _loop(mini)
    tr = loop.tracked["a"]
    tr.saturated, tr.predicted_error_s = True, 0.4 * tr.vehicle.exit.time_tolerance_s
    assert loop.replan_triggers(100.0, {}, []) == ([], False)
    tr.predicted_error_s = 0.6 * tr.vehicle.exit.time_tolerance_s
    trig, must = loop.replan_triggers(100.0, {}, [])
    assert len(trig) == 1 and trig[0].startswith("exit: a predicted +") and not must


def test_off_track_beyond_twice_the_acceptance_radius_triggers(mini) -> None:
    scenario, _, _ = mini
    loop, rec = _loop(mini)
    r = rec.records["b"]
    x, y = scenario.frame.to_local(np.array([r.lat_deg[-1]]), np.array([r.lon_deg[-1]]))
    _see(r, scenario.frame, 101.0, float(x[0]) + 500.0, float(y[0]))
    trig, _ = loop.replan_triggers(101.0, {}, [])
    assert len(trig) == 1 and trig[0].startswith("off_track: b")


def test_a_new_no_fly_zone_across_a_path_triggers_and_forces_a_change(mini) -> None:
    loop, _ = _loop(mini)
    across = PopUpZone("storm", Polygon([(0, 300), (2000, 300), (2000, 700), (0, 700)]), 100.0)
    aside = PopUpZone("far", Polygon([(5000, 5000), (5100, 5000), (5100, 5100)]), 100.0)
    trig, must = loop.replan_triggers(100.0, {}, [aside])
    assert trig == ["no_fly: far appeared"] and not must
    trig, must = loop.replan_triggers(100.0, {}, [aside, across])
    assert len(trig) == 1 and trig[0].startswith("no_fly: storm appeared across") and must


def test_drift_re_plans_again_only_every_replan_every_s(mini) -> None:
    loop, _ = _loop(mini, replan_every_s=300.0)
    tr = loop.tracked["a"]
    tr.saturated, tr.predicted_error_s = True, tr.vehicle.exit.time_tolerance_s
    loop.retry_after_t_s, loop.last_replan_t_s = 400.0, 100.0  # a re-plan at 100 s was kept
    assert loop.replan_triggers(200.0, {}, [])[0] == []
    assert loop.replan_triggers(400.0, {}, [])[0]


def test_no_feasible_plan_keeps_the_current_missions(mini) -> None:
    """A vehicle 1.5 km from its exit with 5 s left: no plan reaches the exit in time; nothing is sent."""
    scenario, plan, missions = mini
    p = scenario.problem
    v = p.vehicle("a")
    cur = {tr.vehicle: tr for tr in plan.trajectories}
    start = StartState(v.exit.x_m - 1500.0, v.exit.y_m - 900.0, 0.0, v.exit.t_s - 5.0)
    out = replan_fleet(p, {"a": start}, seen=Polygon(), current={"a": cur["a"]}, budget_s=1.0,
                       missions={m.vehicle: m for m in missions})
    assert not out.accepted and not out.missions
    assert "no feasible plan" in out.reason or "no plan" in out.reason, out.reason


def test_a_replan_uses_the_live_state_and_the_ground_already_seen(mini) -> None:
    scenario, plan, missions = mini
    p = scenario.problem
    cur = {tr.vehicle: tr for tr in plan.trajectories}
    a = cur["a"]
    t = 200.0
    i = int(np.searchsorted(a.t_s, t))
    start = StartState(float(a.x_m[i]), float(a.y_m[i]), float(a.heading_rad[i]), float(a.t_s[i]))
    seen_tr = Trajectory("a", a.t_s[: i + 1], a.x_m[: i + 1], a.y_m[: i + 1], a.heading_rad[: i + 1],
                         a.curvature_1_m[: i + 1])
    from tic3_mav.evaluate import covered_geometry

    seen = covered_geometry(p, [seen_tr])
    out = replan_fleet(p, {"a": start}, seen=seen, current={"a": a}, budget_s=2.0,
                       missions={m.vehicle: m for m in missions}, must_change=True)
    assert out.accepted, out.reason
    new = out.trajectories["a"]
    assert new.t_s[0] == pytest.approx(start.t_s) and math.hypot(new.x_m[0] - start.x_m, new.y_m[0] - start.y_m) < 1
    m = out.missions["a"]
    assert m.items[0].x == missions[0].items[0].x or m.firmware != "ardupilot"  # home unchanged
    assert sum(it.current for it in m.items) == 1


@pytest.mark.sim
def test_a_failed_in_flight_upload_keeps_the_previous_mission_flying(mini) -> None:
    from sim.autopilot import AutopilotOptions
    from sim.mission_protocol import MissionProtocolOptions
    from sim.testing import running_fleet, sample_mission, spec_for
    from tests.sim_gcs import Gcs
    from tic3_mav.link.telemetry import TelemetryRecorder

    scenario = mini[0]
    old = sample_mission(vehicle="a", home_lat_deg=47.0, home_lon_deg=8.0, legs=1, leg_m=3000.0)
    new = sample_mission(vehicle="a", home_lat_deg=47.0, home_lon_deg=8.0, legs=4, leg_m=500.0)
    assert len(old.items) <= 5 < len(new.items)
    opts = AutopilotOptions(mission=MissionProtocolOptions(reject_item={5: 1}))  # item 5 -> MAV_MISSION_ERROR
    with running_fleet([spec_for(old)], options=opts, speedup=20.0, paused=True) as fleet:
        url = fleet.urls()["a"]
        g = Gcs(url)
        try:
            assert g.upload(old.items) == 0 and g.command(300, 0, 0).result == 0
            fleet.resume()
            with TelemetryRecorder([("a", 1, url)]) as rec:
                loop = ClosedLoop(scenario.problem, None, [old], settings=ControlSettings(upload_timeout_s=5.0))
                loop.begin(rec, {"a": url}, {"a": 0.0})
                end = time.monotonic() + 5
                while rec.records["a"].mission_state != 3 and time.monotonic() < end:
                    rec.poll(0.05)
                res = loop.send_in_flight("a", new)
                assert not res["ok"] and "item seq 5" in res["error"], res["error"]
                assert res["restored"].startswith("previous mission uploaded again"), res["restored"]
            held = g.download()
            assert [(it.command, it.x, it.y) for it in held[1:]] == [(it.command, it.x, it.y) for it in old.items[1:]]
            ap = fleet.autopilot("a")
            assert ap.mode == "AUTO" and ap.mission_state == 3
        finally:
            g.close()


@pytest.mark.sim
def test_closed_loop_wins_back_a_lost_vehicles_ground(mini_plan: Path, tmp_path: Path, capsys) -> None:
    folder = tmp_path / "p"
    shutil.copytree(mini_plan, folder)
    main(["simulate", str(folder), "--no-mcap", "--json", "--lose", "b@300"])
    open_doc = json.loads((folder / "replay.json").read_text())
    # a fixed work, and a budget that is a hang guard only: the same re-plan under any load
    rc = main(["simulate", str(folder), "--json", "--lose", "b@300", "--replan", "--replan-work", "2",
               "--replan-budget", "300"])
    capsys.readouterr()
    doc = json.loads((folder / "replay.json").read_text())
    # replay.mcap: the re-plan on /replans as a foxglove.Log that Foxglove's own schema accepts, the new mission
    import jsonschema
    from mcap.reader import make_reader

    from tests.log_support import FIXTURE_SCHEMAS

    log_schema = json.loads((FIXTURE_SCHEMAS / "foxglove.Log.json").read_text())
    with open(folder / "replay.mcap", "rb") as f:
        msgs = [(sch.name, json.loads(m.data)) for sch, _c, m in make_reader(f).iter_messages(topics=["/replans"])]
    assert msgs and msgs[0][0] == "foxglove.Log" and "lost: b" in msgs[0][1]["message"]
    for _, body in msgs:
        jsonschema.validate(body, log_schema)
    # tic3 report marks it
    from tic3_mav.commands.report import replan_marks

    assert replan_marks(doc) == ((pytest.approx(lost_t := doc["replans"][0]["t_s"]), ("a",), True),)
    assert main(["report", str(folder)]) == 0 and lost_t > 300
    assert rc == 0, [c for c in doc["checks"] if not c["ok"]]
    lost = [r for r in doc["replans"] if any(t.startswith("lost: b") for t in r["triggers"])]
    assert lost and lost[0]["vehicles"] == ["a"] and lost[0]["sent"] and lost[0]["uploads"]["a"]["verified"]
    assert doc["fleet"]["coverage_fraction"] > open_doc["fleet"]["coverage_fraction"]
    assert all(c["ok"] for c in doc["checks"])


def _sleeper(*, started_s: float, pid_file: str, **_: object):
    """A re-plan that never ends, with a worker process of its own (as the planner's pool has)."""
    import subprocess
    import sys

    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
    Path(pid_file).write_text(str(child.pid))
    time.sleep(600)


def _quick(*, started_s: float, starts: dict, **_: object):
    from tic3_mav.fly.replan import ReplanOutcome

    return ReplanOutcome(True, "accepted", tuple(sorted(starts)), 0.1, 0.2, 0.0, 1.0, phases_s={"plan": 0.0})


def _broken(*, started_s: float, **_: object):
    raise RuntimeError("the planner fell over")


def test_a_replan_past_its_budget_is_stopped_with_its_workers_and_the_missions_stay(tmp_path: Path) -> None:
    """replan_within ends the re-plan's process group at the budget: the outcome keeps the current missions
    and says why, and no process of it is left (its own worker included)."""
    import os

    from tic3_mav.fly.replan import replan_within

    pid_file = tmp_path / "worker.pid"
    waited = []
    out = replan_within(1.0, _sleeper, while_waiting=waited.append, pid_file=str(pid_file), starts={"a": None})
    assert not out.accepted and out.reason.startswith("no plan within the budget"), out.reason
    assert out.vehicles == ("a",) and waited  # telemetry would have been read meanwhile
    worker = int(pid_file.read_text())
    end = time.monotonic() + 30.0  # a hang guard: SIGKILL is immediate, reaping may lag under load
    while time.monotonic() < end:
        try:
            os.kill(worker, 0)
        except ProcessLookupError:
            break
        with open(f"/proc/{worker}/stat") as f:  # a zombie waiting for init is gone too
            if f.read().split(") ")[1].startswith("Z"):
                break
        time.sleep(0.05)
    else:
        pytest.fail(f"the re-plan's worker {worker} is still running")
    ok = replan_within(60.0, _quick, starts={"a": None, "b": None})
    assert ok.accepted and ok.vehicles == ("a", "b") and ok.coverage_after == 0.2
    bad = replan_within(60.0, _broken, starts={"a": None})
    assert not bad.accepted and "the planner fell over" in bad.reason


def test_a_slow_vehicle_is_re_planned_at_the_speed_it_can_fly(mini) -> None:
    """A vehicle flying 0.8 x its commands cannot reach its planned 20 m/s inside its band (±15 %): the re-plan
    plans it at 0.8 x the band's top over the ground, and its mission commands the band's top."""
    from tic3_mav.fly.schedule import FlightModel

    loop, _ = _loop(mini)
    tr = loop.tracked["a"]
    lo, hi = tr.vehicle.speed_band_m_s
    assert loop.plan_speed(tr, FlightModel(1.0, samples=50)) == (None, None)
    assert loop.plan_speed(tr, FlightModel(1.05, samples=50)) == (None, None)  # the band absorbs 5 %
    ground, cmd = loop.plan_speed(tr, FlightModel(0.8, samples=50))
    assert ground == pytest.approx(0.8 * hi) and cmd == pytest.approx(hi)
    ground, cmd = loop.plan_speed(tr, FlightModel(1.3, samples=50))
    assert ground == pytest.approx(1.3 * lo) and cmd == pytest.approx(lo)
    assert loop.plan_speed(tr, FlightModel(0.8, samples=3)) == (None, None)  # too little flown to tell
    # a 12 m/s wind: even the band's top flies less than 20 m/s on average over the ground
    ground, cmd = loop.plan_speed(tr, FlightModel(1.0, 12.0, 0.0, samples=50))
    assert ground < tr.vehicle.speed_m_s and cmd == pytest.approx(hi, rel=1e-6)
    assert loop.plan_speed(tr, FlightModel(1.0, 3.0, 0.0, samples=50)) == (None, None)  # a light wind: as planned
    # after a loss: near the band's top (SPRINT_MARGIN of the band kept for schedule keeping)
    ground, cmd = loop.plan_speed(tr, FlightModel(1.0, samples=50), sprint=True)
    assert ground == pytest.approx(hi - SPRINT_MARGIN * (hi - lo)) and cmd == pytest.approx(ground)
    assert ground > tr.vehicle.speed_m_s


def test_a_fixed_wing_re_planned_faster_than_planned_turns_as_wide_as_its_bank_limit_allows(mini) -> None:
    """r = v² / (g·tan φ): a fixed wing re-planned at 1.1x its planned speed is planned with 1.21x its turn radius;
    at or below its planned speed it keeps the scenario's radius."""
    from tic3_mav.fly.replan import replan_problem, turn_radius_at_m

    scenario, _plan, _missions = mini
    problem = scenario.problem
    v = next(v for v in problem.vehicles if v.kind.value == "fixed_wing")
    start = StartState(v.entry.x_m, v.entry.y_m, v.entry.heading_rad, 100.0, speed_m_s=1.1 * v.speed_m_s)
    p2 = replan_problem(problem, {v.name: start})
    (v2,) = p2.vehicles
    assert v2.speed_m_s == pytest.approx(1.1 * v.speed_m_s)
    assert v2.turn_radius_m == pytest.approx(1.21 * v.turn_radius_m)
    slow = StartState(v.entry.x_m, v.entry.y_m, v.entry.heading_rad, 100.0, speed_m_s=0.9 * v.speed_m_s)
    assert replan_problem(problem, {v.name: slow}).vehicles[0].turn_radius_m == v.turn_radius_m
    from dataclasses import replace
    for kind in ("multirotor", "surface"):
        other = replace(v, kind=type(v.kind)(kind))
        assert turn_radius_at_m(other, 1.3 * v.speed_m_s) == v.turn_radius_m


def test_only_the_vehicles_a_trigger_is_about_or_that_can_reach_a_lost_one_s_ground_are_re_planned(mini) -> None:
    from shapely.geometry import Polygon

    from tic3_mav.fly.replan import choose_replanned, reach_region

    scenario, plan, _ = mini
    p = scenario.problem
    planned = {tr.vehicle: tr for tr in plan.trajectories}
    starts = {n: StartState(float(np.interp(100.0, tr.t_s, tr.x_m)), float(np.interp(100.0, tr.t_s, tr.y_m)),
                            0.0, 100.0) for n, tr in planned.items()}
    assert choose_replanned(p, starts, 100.0, about=["a"], lost=[], planned=planned, seen=Polygon())[0] == ("a",)
    chosen, why = choose_replanned(p, {"a": starts["a"]}, 100.0, about=[], lost=["b"], planned=planned,
                                   seen=Polygon())
    reach = reach_region(p.vehicle("a"), starts["a"])
    assert reach.contains(Polygon([(1000, 0), (2000, 0), (2000, 1000), (1000, 1000)]))  # 20 m/s for 500 s: all of Ω
    assert chosen == ("a",) and "a can reach b's unseen ground" in why
    # a vehicle with 5 s left (α_t included) reaches nothing beyond its own way to the exit
    ex = p.vehicle("a").exit
    late = StartState(ex.x_m - 100.0, ex.y_m, 0.0, ex.t_s + ex.time_tolerance_s - 5.0)
    assert reach_region(p.vehicle("a"), late).area < 0.05 * p.area_m2


def test_a_predicted_separation_conflict_triggers_a_re_plan_that_may_cost_a_little_coverage(mini) -> None:
    """When no speed of its band keeps a vehicle d_safe from another one (schedule keeping sets the conflict),
    the next look re-plans that vehicle, and the re-plan may trade up to max_loss_to_fix of Ω to fix it."""
    loop, _ = _loop(mini, replan_every_s=300.0)
    loop.tracked["a"].separation_conflict = "separation: a predicted 12 m from b at t = 400 s (d_safe 30 m)"
    trig, must = loop.replan_triggers(130.0, {}, [])
    assert trig == ["separation: a predicted 12 m from b at t = 400 s (d_safe 30 m)"] and not must
    assert loop.trigger_vehicles == {"a"} and loop.hard_break_predicted
    loop.tracked["a"].separation_conflict = None
    assert loop.replan_triggers(160.0, {}, [])[0] == [] and not loop.hard_break_predicted


def test_tic3_fly_takes_over_where_the_vehicle_will_be_when_the_new_mission_arrives(mini) -> None:
    """The lead (mission seconds from the look to the new missions taking over) is the expected re-plan and
    upload wall time times the mission-time rate: 1 on real vehicles, 10 on a --speedup 10 mock."""
    loop, _ = _loop(mini, lead_s=None, replan_budget_s=5.0)
    loop.mission_rate = 10.0
    assert loop.lead_s() == pytest.approx(10.0 * (5.0 + 2.0))  # nothing measured yet: the budget
    worked, _ = _loop(mini, lead_s=None, replan_budget_s=60.0, replan_work_s=0.3)
    assert worked.lead_s() == pytest.approx(1.0 * (1.6 + 2.0))  # a work budget: its model seconds, with room
    loop.last_replan_wall_s, loop.last_upload_wall_s = 3.0, 0.5
    assert loop.lead_s() == pytest.approx(10.0 * 3.5)
    assert _loop(mini)[0].lead_s() == 0.0  # the mock fleet's clock is held while it plans


def test_predicted_tracks_after_the_last_exit_still_have_two_samples(mini) -> None:
    """A vehicle still flying after every exit time + α_t + 2 min (the small field's quad1 at 0.8x flew +514 s
    late open loop): the other vehicles' predicted tracks are still trajectories (a ValueError stopped the whole
    closed-loop run at its re-plan before)."""
    loop, _ = _loop(mini)
    last = max(tr.vehicle.exit.t_s + tr.vehicle.exit.time_tolerance_s for tr in loop.tracked.values()) + 120.0
    tracks = loop.predicted_tracks(last + 300.0, exclude=set())
    assert {tr.vehicle for tr in tracks} == set(loop.tracked)
    assert all(len(tr.t_s) >= 2 and tr.t_s[0] == last + 300.0 for tr in tracks)


def test_separation_is_still_kept_by_speed_on_the_final_approach(mini, monkeypatch) -> None:
    """In the last settle_s before its exit time (and after it, when late) a vehicle's schedule is left alone, but a
    speed change that keeps it separated from another vehicle is still sent (the small field's slow quad1 passed
    6 m from quad2 landing at its pad in the last minute, when no check ran), and the event says it is one."""
    loop, rec = _loop(mini)
    sent: list[tuple[str, int, tuple[float, ...]]] = []
    rec.command = lambda name, cmd, params, **_: sent.append((name, cmd, params)) or 0  # type: ignore[attr-defined]
    a = loop.tracked["a"]
    asked: list[float] = []

    def conflict(t_s, name, wanted_m_s, ahead, model, *, widest=False):
        assert widest  # no margin kept by any speed: the one that keeps them farthest apart
        asked.append(wanted_m_s)
        return wanted_m_s + 1.5, 31.0  # what keeps it d_safe from the other one

    monkeypatch.setattr(loop, "separation_safe_speed", conflict)
    monkeypatch.setattr("tic3_mav.fly.closed_loop.choose_speed", lambda *a, **k: pytest.fail("schedule not left alone"))
    for t_s in (a.vehicle.exit.t_s - 0.5 * loop.settings.settle_s, a.vehicle.exit.t_s + 20.0):  # final approach, late
        sent.clear()
        asked.clear()
        before = a.commanded_m_s
        loop._keep_schedule(t_s, "a", a, rec.records["a"])
        assert asked == [before]  # its current speed is what the separation check starts from
        assert sent == [("a", MAV_CMD_DO_CHANGE_SPEED, (0, before + 1.5, -1.0))]
        ev = loop.events[-1]
        assert ev["final_approach"] and ev["to_m_s"] == before + 1.5 and ev["predicted_error_s"] is None


def test_the_reserve_after_the_planner_is_what_the_last_checks_took_with_room() -> None:
    from tic3_mav.fly.closed_loop import replan_reserve_s

    assert replan_reserve_s(5.0, None) == 1.25  # nothing measured: a quarter
    assert replan_reserve_s(5.0, 0.1) == 0.5  # at least a tenth
    assert replan_reserve_s(5.0, 0.9) == pytest.approx(1.35)  # 0.9 s measured, x 1.5
    assert replan_reserve_s(5.0, 2.0) == 2.5  # at most half


def test_a_lost_vehicles_re_plan_stopped_at_its_budget_is_tried_again_with_less_for_the_planner(mini, monkeypatch):
    """Every look re-plans the loss again while its re-plan is stopped at the budget, LOSS_RETRIES times in all,
    each with the planner's share divided by a larger overrun."""
    from tic3_mav.fly import closed_loop
    from tic3_mav.fly.replan import ReplanOutcome

    loop, rec = _loop(mini, replan=True, replan_budget_s=5.0)
    loop.after_plan_s = 0.02  # a small re-plan measured before
    calls: list[tuple[float, float]] = []

    def stopped(budget_s, compute, /, *, while_waiting=None, **kw):
        calls.append((kw["reserve_s"], kw["planner_overrun"]))
        return ReplanOutcome(False, "no plan within the budget: the re-plan was stopped after 4.8 s (budget 5 s)",
                             tuple(sorted(kw["starts"])), None, None, 4.8, budget_s)

    monkeypatch.setattr(closed_loop, "replan_within", stopped)
    for k in range(closed_loop.LOSS_RETRIES + 3):
        t = 130.0 + 30.0 * k
        _see(rec.records["a"], loop.problem.frame, t, *rec_xy(loop, "a", t))
        loop.look(t, lost={"b": 100.0}, news=[])
    assert len(calls) == closed_loop.LOSS_RETRIES  # then the missions stay (the loss is not re-planned forever)
    assert all(r == pytest.approx(0.5) for r, _ in calls)  # the reserve measured before
    overruns = [o for _, o in calls]
    assert overruns == sorted(overruns) and overruns[0] == 1.0 and overruns[-1] == 4.0
    assert [r["triggers"][0].startswith("lost: b") for r in loop.replans] == [True] * closed_loop.LOSS_RETRIES


def rec_xy(loop, name: str, t_s: float) -> tuple[float, float]:
    traj = loop.tracked[name].trajectory
    return float(np.interp(t_s, traj.t_s, traj.x_m)), float(np.interp(t_s, traj.t_s, traj.y_m))


def test_new_routes_that_would_fly_into_another_vehicle_are_not_sent(mini) -> None:
    """A candidate whose new route, flown as schedule keeping predicts it, passes over a same-altitude vehicle
    (here one parked where the new route goes) is not sent when keeping the missions keeps them farther apart."""
    from dataclasses import replace as dc_replace

    from tic3_mav.fly.replan import ReplanOutcome

    scenario, plan, missions = mini
    va = scenario.problem.vehicle("a")
    problem = dc_replace(scenario.problem, vehicles=tuple(
        v if v.name == "a" else dc_replace(v, altitude_m=va.altitude_m) for v in scenario.problem.vehicles))
    loop = ClosedLoop(problem, plan, missions, settings=ControlSettings(keep_schedule=False))
    rec = _Recorder([m.vehicle for m in missions])
    loop.begin(rec, {}, {})  # type: ignore[arg-type]
    ta = loop.tracked["a"].trajectory
    _see(rec.records["a"], problem.frame, 100.0, float(np.interp(100.0, ta.t_s, ta.x_m)),
         float(np.interp(100.0, ta.t_s, ta.y_m)))
    old = loop.tracked["a"].mission
    pts = [(i, p) for i, p in enumerate(loop.tracked["a"].route_xy) if p is not None and i > 3]
    k, (px, py) = pts[len(pts) // 2]
    from tic3_mav.fly.closed_loop import _polyline_distance_m

    route = [p for p in loop.tracked["a"].route_xy if p is not None]
    q = next(c for c in ((px + dx, py + dy) for dx, dy in ((150, -150), (-150, 150), (200, 0), (0, 200), (-200, 0)))
             if _polyline_distance_m(route, *c) > 100.0)  # off a's current route
    _see(rec.records["b"], problem.frame, 100.0, *q)
    rec.records["b"].mission_state = 0  # b is done: it stays where it is
    lat, lon = problem.frame.point_to_wgs84(*q)
    items = list(old.items)
    items[k] = dc_replace(items[k], x=round(lat * 1e7), y=round(lon * 1e7))
    through_b = dc_replace(old, items=tuple(items))
    bad = ReplanOutcome(True, "accepted", ("a",), 0.5, 0.6, 1.0, 5.0, missions={"a": through_b})
    why, sep = loop.separation_missed_by(bad, 100.0)
    assert why.startswith("the new routes, flown as predicted, come closer than d_safe (a/b at t = "), why
    assert "keeping the missions" in why
    assert sep["new"] < problem.d_safe_m < sep["keeping"]
    same = ReplanOutcome(True, "accepted", ("a",), 0.5, 0.6, 1.0, 5.0, missions={"a": old})
    assert loop.separation_missed_by(same, 100.0)[0] == ""  # no closer than keeping: may be sent
