"""The in-flight controller: follows every vehicle's live state over MAVLink and keeps the fleet on its plan.

Every ``period_s`` of mission time it looks at each vehicle still flying (position, heading, mission item, mode
from HEARTBEAT / GLOBAL_POSITION_INT / MISSION_CURRENT) and

1. **keeps its schedule**: it learns how the vehicle really flies (speed error and wind, :mod:`.schedule`),
   predicts its exit arrival along the rest of its mission and commands the speed inside its band
   (``speed_range_m_s``) that brings it there on time (MAV_CMD_DO_CHANGE_SPEED);
2. **re-plans** (:mod:`.replan`) when that is not enough or the world changed: see :class:`ReplanSettings`.

The same object drives the mock fleet (``tic3 simulate --replan``, the clock held while it looks) and real
endpoints (``tic3 fly``). Frame: the scenario's local metres; times: mission seconds.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tic3_mav.copter_timing import COPTER_ACCEL_M_S2
from tic3_mav.evaluate import covered_geometry
from tic3_mav.fly.faults import PopUpZone
from tic3_mav.fly.live import live_vehicle
from tic3_mav.fly.replan import (
    ReplanOutcome,
    StartState,
    choose_replanned,
    off_track_m,
    remaining,
    replan_fleet,
    replan_within,
    takeover_seq,
    warm_up_planner,
)
from tic3_mav.fly.result import ReplayResult
from tic3_mav.fly.schedule import (
    FlightModel,
    choose_speed,
    error_rate_m_s,
    fit_flight_model,
    flight_time_s,
    margined_separation_m,
    predict_track,
    separated_speed,
)
from tic3_mav.link.telemetry import TelemetryRecorder, VehicleRecord
from tic3_mav.mission import MAV_CMD_DO_CHANGE_SPEED, Mission
from tic3_mav.problem import NoFlyZone, Problem, Vehicle, VehicleKind
from tic3_mav.trajectory import Plan, Trajectory

MAV_CMD_DO_SET_MISSION_CURRENT = 224
SPRINT_MARGIN = 0.02
#: A multirotor's cruise factor is this quantile of its flown speed ratios (the corner model times the rest).
COPTER_CRUISE_QUANTILE = 0.75
#: Before its predictions have been checked, a vehicle's predicted position is taken to drift this share of its
#: speed per second of look-ahead (then: the largest drift measured, :meth:`_Tracked.error_rate_m_s`).
PREDICTION_ERROR_PRIOR = 0.02
#: Predictions kept per vehicle, and measured errors kept.
PREDICTIONS_KEPT, ERRORS_KEPT = 12, 60
"""The share of its speed band below the top a sprint (a re-plan after a loss) plans a survivor at: a little slack
for schedule keeping (at the very top, a predicted +52 s at the exit made the paper row's sprint plan unsendable)."""

#: A lost vehicle's re-plan stopped at its budget is tried again at the next looks, this many times in all (each
#: try with less for the planner): without one the survivors never take over its ground (3 tries were all stopped
#: at load ~9 on out/paper: 72.2 % flown instead of 79.5 %).
LOSS_RETRIES = 6


def replan_reserve_s(budget_s: float, after_plan_s: float | None) -> float:
    """The wall seconds a re-plan keeps out of the planner's budget for the checks and the missions after it:
    1.5 x what they took at the last re-plan, between a tenth and half of the budget; a quarter of it before any
    was measured. (Not scaled with the vehicles re-planned: on out/paper at load 6-9 a 1-vehicle re-plan's took
    0.30 s and the 3-vehicle loss re-plan's after it 0.30 s too — fixed costs; scaled, the reserve took 0.9 s
    from the planner.)"""
    if after_plan_s is None:
        return 0.25 * budget_s
    return min(0.5 * budget_s, max(0.1 * budget_s, 1.5 * after_plan_s))


#: Navigation commands whose position the route to the exit passes through.
_ROUTE_COMMANDS = frozenset({16, 17, 18, 19, 21, 22, 31, 82})
MISSION_STATE_ACTIVE = 3


@dataclass(frozen=True)
class ControlSettings:
    """How the controller behaves (mission seconds unless named otherwise).

    ``period_s``: how often it looks; ``keep_schedule``: command speeds; ``replan``: allow route changes
    (:mod:`tic3_mav.fly.replan`); ``min_speed_step``: smallest speed change worth a command (fraction);
    ``fit_window_s``: how much flown track the flight model is fitted to; ``settle_s``: no speed command for the
    schedule in the last this-many seconds before the exit time (the vehicle is on its final approach), only the
    ones that keep it separated from the other vehicles.
    """

    period_s: float = 30.0
    keep_schedule: bool = True
    replan: bool = False
    min_speed_step: float = 0.003
    fit_window_s: float = 1800.0
    settle_s: float = 60.0
    replan_every_s: float = 600.0
    replan_budget_s: float = 5.0
    replan_work_s: float | None = None
    """Plan each re-plan with this fixed amount of work (reproducible under any load) instead of the clock."""
    lost_after_s: float = 10.0
    lead_s: float | None = 0.0
    """How far ahead of the look the new missions take over (mission s): 0 on the mock fleet (its clock is held
    while the controller plans and uploads); None (``tic3 fly``): what the re-plan and the uploads are expected
    to take (the last re-plan's wall time, else the budget, plus the last upload's), in mission seconds."""
    min_task_left_s: float = 120.0
    sprint_after_loss: bool = True
    """A re-plan after a vehicle is lost plans the survivors it changes at the top of their speed band (as fast as
    their commands may make them, within their exits): the fleet has lost sweep capacity, and the band is what
    the scenario allows. False: at their planned speed."""
    max_loss_to_fix: float = 0.005
    """When the triggers predict a hard constraint broken (an exit outside α_t, separation), a re-plan that keeps
    every constraint is sent even if it predicts up to this fraction of Ω less coverage than keeping the
    missions (which would break it)."""
    via: str = "pymavlink"
    upload_timeout_s: float = 10.0


@dataclass
class _Tracked:
    """What the controller keeps per vehicle (mutable, the controller's own)."""

    vehicle: Vehicle
    mission: Mission
    route_xy: list[tuple[float, float] | None]
    commanded_m_s: float
    speed_log: list[tuple[float, float]] = field(default_factory=list)
    start_t_s: float = 0.0
    saturated: bool = False
    predicted_error_s: float = 0.0
    trajectory: Trajectory | None = None
    dropped: str | None = None
    hold_began_t_s: dict[int, float] = field(default_factory=dict)
    planned_speed_m_s: float | None = None
    """The ground speed its current plan was made with (None: its scenario speed)."""
    separation_conflict: str | None = None
    """Set when no speed inside the band keeps its predicted separation from a same-altitude vehicle."""
    predictions: list[tuple[float, Any, Any, Any]] = field(default_factory=list)
    """Its predicted tracks (made at, t, x, y) of the last looks, checked against where it really is then."""
    prediction_errors: list[tuple[float, float]] = field(default_factory=list)
    """(look-ahead s, error m) of those predictions: the prediction-error margin of the separation check."""

    def error_rate_m_s(self) -> float:
        """How fast its predicted position drifts from the real one (m/s; a prior of 2 % of its speed)."""
        return error_rate_m_s(self.prediction_errors, prior_m_s=PREDICTION_ERROR_PRIOR * self.vehicle.speed_m_s)


class ClosedLoop:
    """The closed-loop controller (see the module docstring); a :class:`tic3_mav.fly.controller.Controller`."""

    def __init__(self, problem: Problem, plan: Plan | None, missions: Sequence[Mission], *,
                 settings: ControlSettings | None = None) -> None:
        self.problem = problem
        self.plan = plan
        self.settings = settings or ControlSettings()
        self.period_s = self.settings.period_s
        self.missions = {m.vehicle: m for m in missions}
        self.tracked: dict[str, _Tracked] = {}
        planned = {tr.vehicle: tr for tr in plan.trajectories} if plan is not None else {}
        for m in missions:
            v = problem.vehicle(m.vehicle)
            self.tracked[m.vehicle] = _Tracked(v, m, self._route_points(m), m.cruise_speed_m_s,
                                               trajectory=planned.get(m.vehicle))
        self.zones_known: dict[str, PopUpZone] = {}
        self.lost_known: set[str] = set()
        self.trigger_vehicles: frozenset[str] = frozenset()
        self.zones_unresolved: set[str] = set()
        self.loss_retries: dict[str, int] = {}
        """Lost vehicles whose re-plan was stopped at its budget: re-planned again at the next look
        (:data:`LOSS_RETRIES` tries)."""
        """Zones across a planned path that no re-plan has resolved yet (re-tried at every look)."""
        self.hard_break_predicted = False
        """The last drift triggers predict a hard constraint broken (an exit outside α_t, separation): a
        feasible re-plan may then cost up to ``max_loss_to_fix`` of Ω's predicted coverage."""
        """The vehicles the last triggers were about (lost, off track, late or early, crossing a new zone)."""
        self.last_replan_t_s = 0.0
        self.retry_after_t_s = 0.0
        self.recorder: TelemetryRecorder | None = None
        self.urls: Mapping[str, str] = {}
        self.events: list[dict[str, Any]] = []
        self.replans: list[dict[str, Any]] = []
        self.looks = 0
        self.wall_s = 0.0
        self.warm_up_s: float | None = None
        self.after_plan_s: float | None = None
        """How long the checks and missions after the planner took at the last re-plan (wall s): the reserve
        the next re-plan keeps out of the planner's budget (:func:`replan_reserve_s`)."""
        self.planner_overrun = 1.0
        self.mission_rate = 1.0
        """Mission seconds per wall second (``tic3 fly`` measures it: 1 on real vehicles, more on a fast mock)."""
        self.last_replan_wall_s: float | None = None
        self.last_upload_wall_s: float | None = None
        """How much longer than its time budget the planner ran at the last re-plans (≥ 1): the next one gets
        its share divided by it, so that the whole re-plan ends inside ``replan_budget_s``."""
        self.while_waiting: Callable[[float], object] | None = None  # its result is not used
        """Called while a re-plan runs (``tic3 fly`` reads telemetry meanwhile; the mock fleet's clock is held)."""

    # ---------------------------------------------------------------------------------------- protocol
    def begin(self, recorder: TelemetryRecorder, urls: Mapping[str, str], start_times: Mapping[str, float]) -> None:
        self.recorder = recorder
        self.urls = urls
        for name, tr in self.tracked.items():
            tr.start_t_s = float(start_times.get(name, 0.0))
            tr.speed_log = [(tr.start_t_s, tr.commanded_m_s)]
        if self.settings.replan and self.warm_up_s is None:
            # imports and the layout kernels' compilation once, now, instead of inside the first re-plan's budget
            self.warm_up_s = warm_up_planner(self.problem)

    def look(self, t_s: float, *, lost: Mapping[str, float], news: Sequence[PopUpZone]) -> None:
        assert self.recorder is not None, "begin() first"
        t0 = time.monotonic()
        self.looks += 1
        for name, tr in self.tracked.items():
            rec = self.recorder.records[name]
            if name in lost or tr.dropped or rec.complete or rec.mission_state != MISSION_STATE_ACTIVE:
                continue
            if self.settings.keep_schedule:
                self._keep_schedule(t_s, name, tr, rec)
        triggers, must_change = self.replan_triggers(t_s, lost, news)
        if triggers and self.settings.replan:
            self._replan(t_s, triggers, must_change=must_change)
        self.wall_s += time.monotonic() - t0

    def missions_now(self) -> list[Mission]:
        """The mission each vehicle holds now (the last one sent and verified)."""
        return [tr.mission for tr in self.tracked.values()]

    # -------------------------------------------------------------------------------------- triggers
    def replan_triggers(self, t_s: float, lost: Mapping[str, float], news: Sequence[PopUpZone]
                  ) -> tuple[list[str], bool]:
        """Why a re-plan is due now (empty: not due) and whether the current missions break a hard constraint."""
        assert self.recorder is not None
        events: list[str] = []
        drift: list[str] = []
        must_change = False
        ev_who: set[str] = set()  # the vehicles each kind of trigger is about
        drift_who: set[str] = set()
        for name in sorted(self.loss_retries):
            if name not in set(lost) - self.lost_known:
                ev_who.add(name)
                events.append(f"lost: {name} (again: the last re-plan was stopped at its budget)")
        for name in sorted(set(lost) - self.lost_known):
            self.lost_known.add(name)
            ev_who.add(name)
            events.append(f"lost: {name} silent since {lost[name]:.0f} s")
        for name, tr in self.tracked.items():
            rec = self.recorder.records[name]
            if name in lost or tr.dropped or rec.complete or not rec.heartbeats:
                continue
            if rec.mission_state == MISSION_STATE_ACTIVE and not rec.base_mode & 4:  # MAV_MODE_FLAG_AUTO_ENABLED
                tr.dropped = "left AUTO"
                ev_who.add(name)
                events.append(f"lost: {name} left AUTO (custom mode {rec.custom_mode})")
                continue
            v = tr.vehicle
            if tr.saturated and abs(tr.predicted_error_s) > 0.5 * v.exit.time_tolerance_s:
                drift_who.add(name)
                drift.append(f"exit: {name} predicted {tr.predicted_error_s:+.0f} s at its exit even at the edge of "
                             f"its speed band (α_t {v.exit.time_tolerance_s:g} s)")
            if tr.separation_conflict is not None:
                drift_who.add(name)
                drift.append(tr.separation_conflict)
            live = live_vehicle(rec, self.problem.frame)
            if live is not None and tr.trajectory is not None:
                tol = 2.0 * _tolerance_m(v)
                off = off_track_m(tr.trajectory, live.x_m, live.y_m, t_s)
                route = self.route_from(tr, rec)
                if off > tol and route is not None and len(route) >= 3:
                    # following its own mission legs (corner cutting) is not off track: the nearest of both
                    legs = _polyline_distance_m(route[1:3] if rec.current_seq > 0 else route[1:], live.x_m, live.y_m)
                    prev = tr.route_xy[rec.current_seq - 1] if 0 < rec.current_seq <= len(tr.route_xy) else None
                    if prev is not None:
                        legs = min(legs, _polyline_distance_m([prev, route[1]], live.x_m, live.y_m))
                    off = min(off, legs)
                if off > tol:
                    drift_who.add(name)
                    drift.append(f"off_track: {name} {off:,.0f} m from its planned path (2 x tolerance {tol:,.0f} m)")
        for z in news:
            if z.name in self.zones_known:
                continue
            self.zones_known[z.name] = z
            crossing = [n for n, tr in self.tracked.items() if tr.trajectory is not None and n not in lost
                        and (r := remaining(tr.trajectory, t_s)) is not None and r.line().intersects(z.polygon)]
            must_change |= bool(crossing)
            ev_who.update(crossing)
            if crossing:
                self.zones_unresolved.add(z.name)
            events.append(f"no_fly: {z.name} appeared" + (f" across {', '.join(crossing)}'s path" if crossing else ""))
        if not events and self.zones_unresolved:
            # a zone across a path whose re-plan kept the missions: they still break it, so again at every look
            for zname in sorted(self.zones_unresolved):
                z = self.zones_known[zname]
                crossing = [n for n, tr in self.tracked.items() if tr.trajectory is not None and n not in lost
                            and not tr.dropped and (r := remaining(tr.trajectory, t_s)) is not None
                            and r.line().intersects(z.polygon)]
                if crossing:
                    must_change = True
                    ev_who.update(crossing)
                    events.append(f"no_fly: {zname} still across {', '.join(crossing)}'s path (the last re-plan "
                                  "kept the missions)")
                else:
                    self.zones_unresolved.discard(zname)
        periodic = (t_s - self.last_replan_t_s >= self.settings.replan_every_s and bool(drift))
        self.hard_break_predicted = False
        if events:
            self.trigger_vehicles = frozenset(ev_who)
            return events, must_change
        if drift and (t_s >= self.retry_after_t_s or periodic):
            self.trigger_vehicles = frozenset(drift_who)
            self.hard_break_predicted = any(d.startswith(("exit:", "separation:")) for d in drift)
            return drift, False
        self.trigger_vehicles = frozenset()
        return [], False

    # ------------------------------------------------------------------------------------------ re-plan
    def _replan(self, t_s: float, triggers: list[str], *, must_change: bool) -> None:
        assert self.recorder is not None
        recs = self.recorder.records
        starts: dict[str, StartState] = {}
        fixed = []
        for name, tr in self.tracked.items():
            rec = recs[name]
            gone = name in self.lost_known or tr.dropped is not None
            if gone or rec.complete:
                continue
            live = live_vehicle(rec, self.problem.frame)
            t_left = tr.vehicle.exit.t_s - t_s
            if live is None or t_left < self.settings.min_task_left_s or rec.mission_state != MISSION_STATE_ACTIVE:
                if tr.trajectory is not None and (r := remaining(tr.trajectory, t_s)) is not None:
                    fixed.append(r)
                continue
            lead = self.lead_s()
            sprint = self.settings.sprint_after_loss and any(
                n in self.lost_known or self.tracked[n].dropped for n in self.trigger_vehicles)
            ahead = self.route_ahead(tr, rec, t_s) if tr.vehicle.kind == VehicleKind.MULTIROTOR else None
            speed, commanded = self.plan_speed(tr, self.flight_model(tr, rec, t_s), sprint=sprint,
                                               route=ahead.points if ahead is not None else None)
            starts[name] = StartState(live.x_m + lead * live.ground_speed_m_s * math.cos(live.heading_rad),
                                      live.y_m + lead * live.ground_speed_m_s * math.sin(live.heading_rad),
                                      live.heading_rad, t_s + lead, speed_m_s=speed, commanded_m_s=commanded)
        seen = covered_geometry(self.problem, self.flown_tracks(t_s)) if self.tracked else None
        planned = {n: tr.trajectory for n, tr in self.tracked.items() if tr.trajectory is not None}
        lost_now = sorted(n for n in self.trigger_vehicles if n in self.lost_known or self.tracked[n].dropped)
        chosen, why = choose_replanned(self.problem, starts, t_s, about=sorted(self.trigger_vehicles - set(lost_now)),
                                       lost=lost_now, planned=planned, seen=seen)
        if not chosen and starts and not lost_now:
            chosen = tuple(sorted(starts))  # nothing specific (a zone across no one's path): everyone
        for name in sorted(set(starts) - set(chosen)):  # these keep their missions: their paths count as ahead
            if (r := remaining(planned[name], t_s) if name in planned else None) is not None:
                fixed.append(r)
            del starts[name]
        current = {n: self.tracked[n].trajectory for n in starts if self.tracked[n].trajectory is not None}
        fixed_tracks = self.predicted_tracks(t_s, exclude=set(starts))
        zones = [NoFlyZone(z.name, z.polygon) for z in self.zones_known.values()]
        budget_s = self.settings.replan_budget_s
        reserve_s = replan_reserve_s(budget_s, self.after_plan_s)
        outcome = replan_within(budget_s, replan_fleet, while_waiting=self.while_waiting,
                                problem=self.problem, starts=starts, seen=seen, current=current, fixed=fixed,
                                new_zones=zones, budget_s=budget_s, reserve_s=reserve_s, fixed_tracks=fixed_tracks,
                                planner_overrun=self.planner_overrun, work_s=self.settings.replan_work_s,
                                missions={n: self.tracked[n].mission for n in starts}, must_change=must_change,
                                min_gain=-self.settings.max_loss_to_fix if self.hard_break_predicted else 1e-4)
        self.last_replan_wall_s = outcome.wall_s
        if "plan" in outcome.phases_s:
            self.after_plan_s = sum(v for k, v in outcome.phases_s.items() if k not in ("setup", "plan"))
            if outcome.planner_budget.get("mode") == "time":  # how far past its time budget the planner ran
                ratio = float(outcome.phases_s["plan"]) / max(1e-3, float(outcome.planner_budget["sizing_s"]))
                self.planner_overrun = max(1.0, min(4.0, 0.5 * self.planner_overrun + 0.5 * ratio))
        elif not outcome.accepted and outcome.reason.startswith("no plan within the budget"):
            self.planner_overrun = min(4.0, 1.5 * self.planner_overrun)  # stopped: give the planner less next time
        entry: dict[str, Any] = {
            "t_s": t_s, "triggers": triggers, "vehicles": list(outcome.vehicles),
            "coverage_before": outcome.coverage_before, "coverage_after": outcome.coverage_after,
            "wall_s": outcome.wall_s, "budget_s": outcome.budget_s, "within_budget": outcome.within_budget,
            "phases_s": dict(outcome.phases_s), "planner_budget": dict(outcome.planner_budget),
            "reserve_s": round(reserve_s, 3), "planner_overrun": round(self.planner_overrun, 3),
            "plan_speeds_m_s": {n: s.speed_m_s for n, s in starts.items() if s.speed_m_s is not None},
            "chosen_because": why, "sent": False, "kept": None, "uploads": {}}
        self.last_replan_t_s = t_s
        stopped = not outcome.accepted and outcome.reason.startswith("no plan within the budget")
        for name in lost_now:
            tries = self.loss_retries.pop(name, 0) + 1
            if stopped and tries < LOSS_RETRIES:
                self.loss_retries[name] = tries
        if outcome.accepted:
            late = self.exits_missed_by(outcome, t_s)
            if late:
                outcome = replace(outcome, accepted=False, reason="the new routes cannot reach their exits in time "
                                  "either (" + "; ".join(late) + ")", missions={}, trajectories={})
            elif not must_change:
                close = self.separation_missed_by(outcome, t_s)
                entry["predicted_flown_separation_m"] = close[1]
                if close[0]:
                    outcome = replace(outcome, accepted=False, reason=close[0], missions={}, trajectories={})
        self.retry_after_t_s = t_s + self.settings.replan_every_s  # drift waits this long after any re-plan
        if not outcome.accepted:
            entry["kept"] = f"current missions kept: {outcome.reason}"
            self.replans.append(entry)
            return
        sent_any = False
        for name, new in outcome.missions.items():
            res = self.send_in_flight(name, new)
            entry["uploads"][name] = res
            self.last_upload_wall_s = float(res.get("wall_s") or 0.0)
            if res["ok"]:
                sent_any = True
                tr = self.tracked[name]
                tr.mission = new
                tr.route_xy = self._route_points(new)
                tr.trajectory = outcome.trajectories.get(name, tr.trajectory)
                tr.planned_speed_m_s = starts[name].speed_m_s if name in starts else tr.planned_speed_m_s
                recs[name].reached.clear()
                recs[name].reached_t_s.clear()
                tr.hold_began_t_s.clear()
                tr.separation_conflict = None
                tr.predictions.clear()  # of the old route
                for it in new.items[res["current_seq"]:]:  # a speed item before the next leg resets the speed
                    if it.command == MAV_CMD_DO_CHANGE_SPEED and it.param2 > 0:
                        tr.commanded_m_s = float(it.param2)
                        tr.speed_log.append((t_s, tr.commanded_m_s))
                    if it.x or it.y:
                        break
        entry["sent"] = sent_any
        if not all(u["ok"] for u in entry["uploads"].values()):
            failed = [n for n, u in entry["uploads"].items() if not u["ok"]]
            entry["kept"] = f"upload failed for {', '.join(failed)}: their previous missions keep flying"
        self.replans.append(entry)

    def _new_route_ahead(self, name: str, m: Mission) -> tuple[_Tracked, VehicleRecord, RouteAhead] | None:
        """Vehicle ``name``'s tracking state, its telemetry record and the route ahead of it if new mission ``m``
        took over (from the item it takes over at, from its live pose); None without a live pose."""
        assert self.recorder is not None
        tr = self.tracked[name]
        rec = self.recorder.records[name]
        live = live_vehicle(rec, self.problem.frame)
        if live is None:
            return None
        probe = _Tracked(tr.vehicle, m, self._route_points(m), tr.commanded_m_s)
        return tr, rec, self._route_ahead_from(probe, live, takeover_seq(m), None)

    def exits_missed_by(self, outcome: ReplanOutcome, t_s: float) -> list[str]:
        """The new missions of ``outcome`` whose route as the vehicle will fly it (its waypoints from the item it
        takes over at, holds and loiter laps, as schedule keeping predicts them), under its learned flight model
        at the best speed of its band, still misses the exit by more than α_t — a re-plan that would only trade
        one predicted miss for another is not sent. (Not the planned trajectory: in a 20 m/s wind the paper's
        tactical was sent a plan whose trajectory fitted and whose waypoint route arrived +206 s late.)"""
        assert self.recorder is not None
        out = []
        for name, m in outcome.missions.items():
            got = self._new_route_ahead(name, m)
            if got is None:
                continue
            tr, rec, ahead = got
            v = tr.vehicle
            choice = choose_speed(ahead.points, now_t_s=t_s + self.lead_s(), exit_t_s=v.exit.t_s,
                                  model=self.flight_model(tr, rec, t_s), band_m_s=v.speed_band_m_s,
                                  wait_s=ahead.wait_s, loiter_m=ahead.loiter_m)
            if choice.saturated and abs(choice.predicted_error_s) > v.exit.time_tolerance_s:
                out.append(f"{name} predicted {choice.predicted_error_s:+.0f} s at its exit at the edge of its band "
                           f"(α_t {v.exit.time_tolerance_s:g} s)")
        return out

    def separation_missed_by(self, outcome: ReplanOutcome, t_s: float) -> tuple[str, dict[str, float | None]]:
        """Why the new missions of ``outcome`` are not sent for separation ("" when they may be): flown as schedule
        keeping predicts them (each new route from the item it takes over at, under its learned flight model at the
        speed its schedule asks; every other vehicle along its current route, or where it ended), two same-altitude
        vehicles come closer than d_safe, and closer than keeping the current missions is predicted to bring them.
        The planner keeps separation on its own timing, which a multirotor does not fly (ArduCopter's corners): on
        the small field a re-plan of all three quads at t = 30 s, sent, put quad1 5 m from quad2 at t = 92 s, and the
        first prediction after it already said 3 m. Also returns both predicted smallest separations (m)."""
        assert self.recorder is not None
        names = set(outcome.missions)
        others = self.predicted_tracks(t_s, exclude=names)
        until = max(tr.vehicle.exit.t_s + tr.vehicle.exit.time_tolerance_s for tr in self.tracked.values()) + 120.0
        v_max = max(max(tr.vehicle.speed_band_m_s) for tr in self.tracked.values())
        dt = min(10.0, max(0.5, self.problem.d_safe_m / (4.0 * v_max)))
        new, keep = [], []
        for name, m in outcome.missions.items():
            got = self._new_route_ahead(name, m)
            if got is None:
                continue
            tr, rec, ahead = got
            model = self.flight_model(tr, rec, t_s)
            v = tr.vehicle
            t0 = t_s + self.lead_s()
            choice = choose_speed(ahead.points, now_t_s=t0, exit_t_s=v.exit.t_s, model=model,
                                  band_m_s=v.speed_band_m_s, wait_s=ahead.wait_s, loiter_m=ahead.loiter_m)
            t, x, y = predict_track(ahead.points, ahead.holds_s, now_t_s=t0, commanded_m_s=choice.speed_m_s,
                                    model=model, until_t_s=until, dt_s=dt)
            new.append(Trajectory(name, t, x, y, np.zeros(len(t)), np.zeros(len(t))))
            now = self.route_ahead(tr, rec, t_s)
            if now is not None:
                t, x, y = predict_track(now.points, now.holds_s, now_t_s=t_s, commanded_m_s=tr.commanded_m_s,
                                        model=model, until_t_s=until, dt_s=dt)
                keep.append(Trajectory(name, t, x, y, np.zeros(len(t)), np.zeros(len(t))))
        got_new, where = _closest_same_altitude(self.problem, [*new, *others], names, dt)
        got_keep, _ = _closest_same_altitude(self.problem, [*keep, *others], names, dt)
        sep = {"new": None if math.isinf(got_new) else round(got_new, 1),
               "keeping": None if math.isinf(got_keep) else round(got_keep, 1)}
        d_safe = self.problem.d_safe_m
        if got_new < d_safe and got_new < got_keep - 1.0:
            keeping = "no conflict" if math.isinf(got_keep) else f"{got_keep:,.0f} m"
            return (f"the new routes, flown as predicted, come closer than d_safe ({where}: {got_new:,.0f} m vs "
                    f"d_safe {d_safe:,.0f} m; keeping the missions {keeping})"), sep
        return "", sep

    def lead_s(self) -> float:
        """Mission seconds between the look and the new missions taking over (:attr:`ControlSettings.lead_s`)."""
        if self.settings.lead_s is not None:
            return self.settings.lead_s
        plan_s = self.settings.replan_budget_s if self.last_replan_wall_s is None else min(
            self.settings.replan_budget_s, self.last_replan_wall_s)
        if self.last_replan_wall_s is None and self.settings.replan_work_s is not None:
            plan_s = min(plan_s, 1.0 + 2.0 * self.settings.replan_work_s)  # the work's model seconds, with room
        upload_s = 2.0 if self.last_upload_wall_s is None else self.last_upload_wall_s
        return self.mission_rate * (plan_s + upload_s)

    def predicted_tracks(self, t_s: float, *, exclude: set[str]) -> list[Trajectory]:
        """Where every vehicle still out (not lost, not in ``exclude``) is predicted to be from ``t_s`` until
        the last exit (+ α_t + 2 min): along its route at its commanded speed and flight model, or where it
        is when its mission has ended (hovering, landed or circling at its exit). Scenario frame."""
        assert self.recorder is not None
        until = max(tr.vehicle.exit.t_s + tr.vehicle.exit.time_tolerance_s for tr in self.tracked.values()) + 120.0
        out = []
        for n, o in self.tracked.items():
            if n in exclude or n in self.lost_known or o.dropped:
                continue
            rec = self.recorder.records[n]
            live = live_vehicle(rec, self.problem.frame)
            if live is None:
                continue
            dt = min(10.0, max(0.5, self.problem.d_safe_m / (4.0 * max(o.vehicle.speed_band_m_s))))
            ahead = self.route_ahead(o, rec, t_s) if rec.mission_state == MISSION_STATE_ACTIVE and not rec.complete \
                else None
            if ahead is None:
                t = np.array([t_s, until])
                x, y = np.full(2, live.x_m), np.full(2, live.y_m)
            else:
                t, x, y = predict_track(ahead.points, ahead.holds_s, now_t_s=t_s, commanded_m_s=o.commanded_m_s,
                                        model=self.flight_model(o, rec, t_s), until_t_s=until, dt_s=dt)
            out.append(Trajectory(n, t, x, y, np.zeros(len(t)), np.zeros(len(t))))
        return out

    def send_in_flight(self, name: str, new: Mission) -> dict[str, Any]:
        """Upload ``new`` to the flying vehicle (verified by download, nothing cleared on failure), then move it
        onto the new route with DO_SET_MISSION_CURRENT; on failure upload the previous mission again."""
        from tic3_mav.link import upload as link_upload
        from tic3_mav.link.types import LinkError

        assert self.recorder is not None
        tr = self.tracked[name]
        seq = takeover_seq(new)
        url = self.urls[name]
        t0 = time.monotonic()
        try:
            res = link_upload(new, url, via=self.settings.via, timeout_s=self.settings.upload_timeout_s,
                              fence=bool(new.fence), rally=False, transfer_retries=0, clear_on_failure=False)
        except LinkError as e:
            restored = self._restore(name, tr.mission, url)
            return {"ok": False, "error": str(e), "restored": restored, "wall_s": time.monotonic() - t0,
                    "current_seq": None}
        ack = self._set_current(name, seq)
        return {"ok": bool(res.verified) and ack == 0, "verified": res.verified, "items": len(new.items),
                "mission": [[it.seq, it.command, it.x, it.y] for it in new.items],
                "current_seq": seq, "set_current_result": ack, "wall_s": time.monotonic() - t0}

    def _set_current(self, name: str, seq: int) -> int | None:
        """DO_SET_MISSION_CURRENT (ArduPilot and PX4 jump to the item at once, no mode change); when its ACK is
        missing, MISSION_CURRENT reporting the item confirms it."""
        assert self.recorder is not None
        wait_s = max(6.0, self.settings.upload_timeout_s)  # hang guards: a loaded link answers late
        ack = self.recorder.command(name, MAV_CMD_DO_SET_MISSION_CURRENT, (float(seq), 0.0), timeout_s=wait_s)
        if ack is None:
            rec = self.recorder.records[name]
            end = time.monotonic() + wait_s / 2
            while time.monotonic() < end and rec.current_seq != seq:
                self.recorder.poll(0.05)
            if rec.current_seq == seq:
                return 0
        return ack

    def _restore(self, name: str, old: Mission, url: str) -> str:
        """After a failed in-flight upload: the previous mission again, at the item the vehicle was flying."""
        from tic3_mav.link import upload as link_upload
        from tic3_mav.link.types import LinkError

        assert self.recorder is not None
        rec = self.recorder.records[name]
        seq = rec.current_seq
        try:
            link_upload(old, url, via=self.settings.via, timeout_s=self.settings.upload_timeout_s, fence=False,
                        rally=False, clear_on_failure=False)
        except LinkError as e:
            return f"restoring the previous mission failed too: {e}"
        self._set_current(name, seq)
        return f"previous mission uploaded again, continuing at item {seq}"

    def flown_tracks(self, t_s: float) -> list[Trajectory]:
        """Every vehicle's flown track up to ``t_s`` (scenario frame), lost ones included."""
        assert self.recorder is not None
        out = []
        for name, tr in self.tracked.items():
            rec = self.recorder.records[name]
            t = np.frombuffer(rec.t_s, dtype=float)
            keep = (t >= tr.start_t_s - 1e-6) & (t <= t_s + 1e-6)
            if keep.sum() < 2:
                continue
            x, y = self.problem.frame.to_local(np.frombuffer(rec.lat_deg, dtype=float)[keep],
                                               np.frombuffer(rec.lon_deg, dtype=float)[keep])
            tt = t[keep]
            h = np.arctan2(np.gradient(y), np.gradient(x))
            out.append(Trajectory(name, tt.copy(), np.asarray(x, float), np.asarray(y, float), h, np.zeros(len(tt))))
        return out

    def finish(self, result: ReplayResult) -> ReplayResult:
        speed_cmds = [e for e in self.events if e["kind"] == "speed"]
        summary = {"period_s": self.period_s, "looks": self.looks, "wall_s": self.wall_s,
                   "warm_up_s": self.warm_up_s,
                   "keep_schedule": self.settings.keep_schedule, "replan": self.settings.replan,
                   "speed_commands": len(speed_cmds), "events": self.events,
                   "speed_bands_m_s": {n: list(tr.vehicle.speed_band_m_s) for n, tr in self.tracked.items()}}
        return replace(result, controller=summary, replans=tuple(self.replans))

    # -------------------------------------------------------------------------------------- schedule
    def _keep_schedule(self, t_s: float, name: str, tr: _Tracked, rec: VehicleRecord) -> None:
        v = tr.vehicle
        t_left = v.exit.t_s - t_s
        ahead = self.route_ahead(tr, rec, t_s)
        if ahead is None:
            return
        model = self.flight_model(tr, rec, t_s)
        self._check_predictions(t_s, tr, rec)
        choice = None
        if t_left > self.settings.settle_s:
            choice = choose_speed(ahead.points, now_t_s=t_s, exit_t_s=v.exit.t_s, model=model,
                                  band_m_s=v.speed_band_m_s, wait_s=ahead.wait_s, loiter_m=ahead.loiter_m)
            tr.saturated = choice.saturated
            tr.predicted_error_s = choice.predicted_error_s
            wanted = choice.speed_m_s
        else:
            # the final approach (or late, past its exit time): its schedule is left alone, but separation is still
            # kept by a speed change when one can, and when none keeps the margin, the speed that keeps the vehicles
            # farthest apart (the small field's exits: a late quad passing over the pad where another one is
            # landing, at the same exit time; no check here let quad1 come 6-8 m from quad2 there)
            wanted = tr.commanded_m_s
        if abs(wanted - tr.commanded_m_s) <= self.settings.min_speed_step * v.speed_m_s:
            wanted = tr.commanded_m_s  # on schedule: only a separation conflict ahead changes its speed
        # checked even when on schedule: a conflict ahead with another vehicle is fixed by a speed change when one can
        speed, sep = self.separation_safe_speed(t_s, name, wanted, ahead, model, widest=choice is None)
        if abs(speed - tr.commanded_m_s) <= self.settings.min_speed_step * v.speed_m_s:
            return
        speed_type = 0 if v.kind == VehicleKind.FIXED_WING else 1  # airspeed for planes, ground speed otherwise
        assert self.recorder is not None
        result = self.recorder.command(name, MAV_CMD_DO_CHANGE_SPEED, (speed_type, speed, -1.0))
        ok = result == 0
        self.events.append({"kind": "speed", "t_s": t_s, "vehicle": name, "from_m_s": tr.commanded_m_s,
                            "to_m_s": speed, "wanted_m_s": wanted, "accepted": ok, "result": result,
                            "predicted_arrival_t_s": None if choice is None else choice.predicted_arrival_t_s,
                            "predicted_error_s": None if choice is None else choice.predicted_error_s,
                            "saturated": None if choice is None else choice.saturated,
                            "final_approach": choice is None,
                            "predicted_separation_m": sep,
                            "model": {"factor": model.factor, "wind_e_m_s": model.wind_e_m_s,
                                      "wind_n_m_s": model.wind_n_m_s}})
        if ok:
            tr.commanded_m_s = speed
            tr.speed_log.append((t_s, speed))
            tr.predictions.clear()  # made at the old speed

    def _check_predictions(self, t_s: float, tr: _Tracked, rec: VehicleRecord) -> None:
        """Compare the vehicle's earlier predicted tracks with where it is now; keep the errors."""
        live = live_vehicle(rec, self.problem.frame)
        if live is None:
            return
        for made, t, x, y in tr.predictions:
            if t_s - made >= 1.0 and len(t) and t[0] <= t_s <= t[-1]:
                err = math.hypot(float(np.interp(t_s, t, x)) - live.x_m, float(np.interp(t_s, t, y)) - live.y_m)
                tr.prediction_errors.append((t_s - made, err))
        del tr.prediction_errors[:-ERRORS_KEPT]

    def separation_safe_speed(self, t_s: float, name: str, wanted_m_s: float, ahead: RouteAhead,
                              model: FlightModel, *, widest: bool = False) -> tuple[float, float | None]:
        """The speed to command instead of ``wanted_m_s`` so that the vehicle's predicted track (its route,
        holds and flight model) keeps d_safe plus a margin from every other same-altitude vehicle's predicted
        track (at the speed it is commanded now; a vehicle that ended its mission stays where it is), or at
        least no less than flying on at its current speed keeps (:func:`~tic3_mav.fly.schedule.separated_speed`).
        A predicted separation below d_safe sets :attr:`_Tracked.separation_conflict` (a re-plan trigger: the
        route, not the speed, is the problem). Returns the speed and the predicted smallest separation (m; None
        without a same-altitude vehicle)."""
        assert self.recorder is not None
        me = self.tracked[name]
        v = me.vehicle
        others = []
        for n, o in self.tracked.items():
            if n == name or n in self.lost_known or o.dropped or abs(o.vehicle.altitude_m - v.altitude_m) > 1e-6:
                continue
            rec = self.recorder.records[n]
            live = live_vehicle(rec, self.problem.frame)
            if live is None:
                continue
            oa = self.route_ahead(o, rec, t_s) if rec.mission_state == MISSION_STATE_ACTIVE and not rec.complete \
                else None
            others.append((n, o, rec, oa, live))
        if not others:
            me.separation_conflict = None
            return wanted_m_s, None
        d_safe = self.problem.d_safe_m
        need = d_safe + max(0.25 * d_safe, 2.0 * _tolerance_m(v))
        v_max = max(max(v.speed_band_m_s), *(max(o.vehicle.speed_band_m_s) for _, o, *_ in others))
        dt = min(10.0, max(0.5, d_safe / (4.0 * v_max)))
        until = v.exit.t_s + v.exit.time_tolerance_s + 120.0
        tracks: list[tuple[str, tuple[NDArray[np.float64], ...] | None, float, float]] = []
        for n, o, rec, oa, live in others:
            if oa is None:  # done (landed, hovering or circling at its exit): where it is
                tracks.append((n, None, live.x_m, live.y_m))
            else:
                om = self.flight_model(o, rec, t_s)
                tracks.append((n, predict_track(oa.points, oa.holds_s, now_t_s=t_s, commanded_m_s=o.commanded_m_s,
                                                model=om, until_t_s=until, dt_s=dt), 0.0, 0.0))

        rate_me = me.error_rate_m_s()
        rates = {n: self.tracked[n].error_rate_m_s() if tk is not None else 0.0 for n, tk, _, _ in tracks}

        def separation(speed: float) -> tuple[float, float, str]:
            """(smallest distance less the prediction errors expected then, smallest distance, where)."""
            t, x, y = predict_track(ahead.points, ahead.holds_s, now_t_s=t_s, commanded_m_s=speed, model=model,
                                    until_t_s=until, dt_s=dt)
            best, raw, who = math.inf, math.inf, ""
            for n, tk, sx, sy in tracks:
                if tk is None:
                    d = np.hypot(x - sx, y - sy)
                else:
                    k = min(len(t), len(tk[0]))
                    d = np.hypot(x[:k] - tk[1][:k], y[:k] - tk[2][:k])
                if not len(d):
                    continue
                eff, _ = margined_separation_m(t, d, now_t_s=t_s, rate_m_s=rate_me + rates[n])
                best = min(best, eff)
                if float(np.min(d)) < raw:
                    raw, who = float(np.min(d)), f"{n} at t = {t[int(np.argmin(d))]:.0f} s"
            return best, raw, who

        seps: dict[float, tuple[float, float, str]] = {}

        def sep_m(speed: float) -> float:
            if speed not in seps:
                seps[speed] = separation(speed)
            return seps[speed][0]

        speed, _ = separated_speed(wanted_m_s, me.commanded_m_s, v.speed_band_m_s, sep_m, need_m=need, widest=widest)
        _, sep, who = seps[speed] if speed in seps else separation(speed)
        me.separation_conflict = None
        if sep < d_safe:  # predicted closer than d_safe whatever the command: the route is the problem
            me.separation_conflict = (f"separation: {name} predicted {sep:,.0f} m from {who} "
                                      f"(d_safe {d_safe:,.0f} m)")
        t, x, y = predict_track(ahead.points, ahead.holds_s, now_t_s=t_s, commanded_m_s=speed, model=model,
                                until_t_s=until, dt_s=max(dt, 2.0))
        me.predictions.append((t_s, t, x, y))
        del me.predictions[:-PREDICTIONS_KEPT]
        return speed, sep

    def plan_speed(self, tr: _Tracked, model: FlightModel, *, sprint: bool = False,
                   route: Sequence[tuple[float, float]] | None = None) -> tuple[float | None, float | None]:
        """The ground speed a re-plan plans the vehicle with and the speed its mission then commands.

        Its planned speed when its band can make it fly that over the ground, else the band's nearest edge: a
        slow vehicle (it flies f × commanded) or one in a wind is planned as fast as it really flies, so the new
        plan's timing, and the separation kept on it, is what it flies. Over the ground means the mean (the
        harmonic one: equal lengths in every direction) of the ground speeds the learned flight model gives in
        all directions. ``sprint``: near the band's top (:data:`SPRINT_MARGIN` of the band kept for schedule
        keeping). A multirotor (``model.accel_m_s2``) is planned at the mean speed it flies along ``route`` (the
        rest of its current mission) with ArduCopter's corners and acceleration (:mod:`tic3_mav.copter_timing`):
        the planner times it at constant speed, so a new plan at the cruise speed would again arrive late.
        (None, None): at its scenario speed."""
        v = tr.vehicle
        if model.samples < 10:
            return None, None
        lo, hi = v.speed_band_m_s
        dirs = np.linspace(0.0, 2.0 * math.pi, 24, endpoint=False)
        pts = list(route or [])
        length = sum(math.dist(a, b) for a, b in itertools.pairwise(pts))
        copter = model.accel_m_s2 is not None and len(pts) >= 3 and length > 0

        def ground(cmd: float) -> float:
            if copter:
                return length / max(flight_time_s(pts, cmd, model), 1e-6)
            return float(len(dirs) / sum(1.0 / model.ground_speed_along_m_s(float(d), cmd) for d in dirs))

        planned = tr.planned_speed_m_s or v.speed_m_s  # what its current plan flies (a sprint's, after a loss)
        top = hi - SPRINT_MARGIN * (hi - lo) if sprint else hi
        target = ground(top) if sprint else min(max(planned, ground(lo)), ground(hi))
        if abs(target - v.speed_m_s) <= 0.005 * v.speed_m_s:
            return None, None
        a, b = lo, hi  # the command that flies ``target`` over the ground (ground() rises with the command)
        for _ in range(40):
            mid = 0.5 * (a + b)
            a, b = (mid, b) if ground(mid) < target else (a, mid)
        return target, 0.5 * (a + b)

    def flight_model(self, tr: _Tracked, rec: VehicleRecord, t_s: float) -> FlightModel:
        """The vehicle's flight model fitted to its recent track (scenario frame)."""
        t = np.frombuffer(rec.t_s, dtype=float)
        keep = (t >= max(tr.start_t_s, t_s - self.settings.fit_window_s)) & (t <= t_s + 1e-6)
        if keep.sum() < 3:
            return FlightModel()
        lat = np.frombuffer(rec.lat_deg, dtype=float)[keep]
        lon = np.frombuffer(rec.lon_deg, dtype=float)[keep]
        hdg = np.frombuffer(rec.heading_deg, dtype=float)[keep]
        x, y = self.problem.frame.to_local(lat, lon)
        heading = np.radians(90.0 - np.where(np.isfinite(hdg), hdg, 0.0))
        times = [s for s, _ in tr.speed_log]
        speeds = [v for _, v in tr.speed_log]
        idx = np.searchsorted(np.asarray(times), t[keep], side="right") - 1
        commanded = np.asarray(speeds)[np.clip(idx, 0, len(speeds) - 1)]
        if tr.vehicle.kind == VehicleKind.MULTIROTOR:  # timed as ArduCopter flies: corners, acceleration
            return replace(fit_flight_model(t[keep], x, y, heading, commanded, fit_wind=False,
                                            cruise_quantile=COPTER_CRUISE_QUANTILE), accel_m_s2=COPTER_ACCEL_M_S2)
        return fit_flight_model(t[keep], x, y, heading, commanded,
                                fit_wind=tr.vehicle.kind == VehicleKind.FIXED_WING)

    # ---------------------------------------------------------------------------------------- routes
    def _route_points(self, m: Mission) -> list[tuple[float, float] | None]:
        """Each mission item's position in the scenario frame (None for items without one)."""
        out: list[tuple[float, float] | None] = []
        for it in m.items:
            if it.command in _ROUTE_COMMANDS and (it.x or it.y):
                out.append(self.problem.frame.point_to_local(it.lat_deg, it.lon_deg))
            else:
                out.append(None)
        return out

    def route_from(self, tr: _Tracked, rec: VehicleRecord) -> list[tuple[float, float]] | None:
        """The polyline the vehicle still flies to its exit: its position, the mission's positions from the
        current item on (up to the last one farther than α_d from the exit), the exit point."""
        ahead = self.route_ahead(tr, rec, None)
        return None if ahead is None else ahead.points

    def route_ahead(self, tr: _Tracked, rec: VehicleRecord, t_s: float | None) -> RouteAhead | None:
        """:meth:`route_from` with what the vehicle will wait on the way: each point's hold (NAV_WAYPOINT's
        param1, NAV_LOITER_TIME; the current item's hold counted from when the vehicle got there) and the
        length of the loiter laps ahead (NAV_LOITER_TURNS)."""
        live = live_vehicle(rec, self.problem.frame)
        if live is None:
            return None
        return self._route_ahead_from(tr, live, max(rec.current_seq, 0), t_s)

    def _route_ahead_from(self, tr: _Tracked, live: Any, seq: int, t_s: float | None) -> RouteAhead:
        ex = tr.vehicle.exit
        pts = tr.route_xy
        last_far = -1
        first = 1 if tr.mission.firmware == "ardupilot" else 0  # ArduPilot's seq 0 is home
        for i, p in enumerate(pts):
            if p is not None and i >= first and math.hypot(p[0] - ex.x_m, p[1] - ex.y_m) > ex.distance_tolerance_m:
                last_far = i
        route = [(live.x_m, live.y_m)]
        holds = [0.0]
        loiter_m = 0.0
        near_m = max(5.0, 2.0 * _tolerance_m(tr.vehicle))
        for i in range(seq, last_far + 1):
            p = pts[i] if i < len(pts) else None
            if p is None:
                continue
            it = tr.mission.items[i]
            hold = float(it.param1) if it.command in (16, 19) and it.param1 > 0 else 0.0
            if it.command == 18:
                loiter_m += abs(float(it.param1)) * 2.0 * math.pi * abs(float(it.param3))
            if i == seq and hold > 0 and t_s is not None and math.hypot(live.x_m - p[0], live.y_m - p[1]) <= near_m:
                began = tr.hold_began_t_s.setdefault(i, t_s)
                hold = max(0.0, hold - (t_s - began))
            route.append(p)
            holds.append(hold)
        # the waits at the items within α_d of the exit (a hover over the pad until the exit time) count too
        end_wait = 0.0
        for i in range(max(seq, last_far + 1), len(tr.mission.items)):
            it = tr.mission.items[i]
            p = pts[i] if i < len(pts) else None
            if it.command in (16, 19) and it.param1 > 0 and p is not None:
                hold = float(it.param1)
                if i == seq and t_s is not None and math.hypot(live.x_m - p[0], live.y_m - p[1]) <= near_m:
                    hold = max(0.0, hold - (t_s - tr.hold_began_t_s.setdefault(i, t_s)))
                end_wait += hold
        route.append((ex.x_m, ex.y_m))
        holds.append(end_wait)
        return RouteAhead(route, holds, float(sum(holds)), loiter_m)


@dataclass(frozen=True)
class RouteAhead:
    """What a vehicle still flies to its exit (scenario frame): ``points`` (its position first), ``holds_s`` at
    each point, their sum ``wait_s``, and ``loiter_m`` of loiter laps."""

    points: list[tuple[float, float]]
    holds_s: list[float]
    wait_s: float
    loiter_m: float


def _closest_same_altitude(problem: Problem, tracks: Sequence[Trajectory], about: set[str], dt_s: float
                           ) -> tuple[float, str]:
    """The smallest distance (m) between two same-altitude ``tracks`` one of which is in ``about``, sampled every
    ``dt_s`` over their common time, and where ("a/b at t = … s"); inf when no such pair shares a time."""
    best, where = math.inf, ""
    for i, a in enumerate(tracks):
        va = problem.vehicle(a.vehicle)
        for b in tracks[i + 1:]:
            if a.vehicle not in about and b.vehicle not in about:
                continue
            if a.vehicle == b.vehicle or abs(va.altitude_m - problem.vehicle(b.vehicle).altitude_m) > 1e-6:
                continue
            lo, hi = max(a.t_s[0], b.t_s[0]), min(a.t_s[-1], b.t_s[-1])
            if hi < lo:
                continue
            t = np.arange(lo, hi + 0.5 * dt_s, dt_s)
            d = np.hypot(np.interp(t, a.t_s, a.x_m) - np.interp(t, b.t_s, b.x_m),
                         np.interp(t, a.t_s, a.y_m) - np.interp(t, b.t_s, b.y_m))
            k = int(np.argmin(d))
            if d[k] < best:
                best, where = float(d[k]), f"{a.vehicle}/{b.vehicle} at t = {t[k]:.0f} s"
    return best, where


def _tolerance_m(v: Vehicle) -> float:
    """The waypoint tolerance of the off-track trigger: the acceptance radius the vehicle's missions give their
    waypoints (:func:`tic3_mav.mission.acceptance_radius_m`), the distance the autopilot itself counts as "at"
    a waypoint."""
    from tic3_mav.mission import acceptance_radius_m

    return float(acceptance_radius_m(v))


def _polyline_distance_m(pts: Sequence[tuple[float, float]], x_m: float, y_m: float) -> float:
    """Distance from (x, y) to the polyline ``pts`` (local metres)."""
    best = math.inf
    for (ax, ay), (bx, by) in itertools.pairwise(pts):
        dx, dy = bx - ax, by - ay
        L2 = dx * dx + dy * dy
        u = 0.0 if L2 < 1e-12 else max(0.0, min(1.0, ((x_m - ax) * dx + (y_m - ay) * dy) / L2))
        best = min(best, math.hypot(ax + u * dx - x_m, ay + u * dy - y_m))
    return best
