"""Replay a plan folder over real MAVLink: mock fleet up, missions uploaded with tic3_mav.link, started
together, flown, recorded, and measured exactly (tic3_mav.evaluate) against the plan's own figures.

Ground-station code driving the test range in :mod:`sim` (mock autopilots behind sockets): the vehicles are
reached only over MAVLink. :func:`run_replay` does the whole run and returns a :class:`ReplayResult`;
:func:`tic3_mav.fly.document.replay_document` makes the ``replay.json`` content from it. The CLI
(``tic3 simulate``) only parses, calls and prints.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from sim.autopilot import AutopilotOptions, LinkFaults
from sim.fleet import Fleet
from tic3_mav.fly.controller import Controller
from tic3_mav.fly.faults import FlightFaults
from tic3_mav.fly.live import DEFAULT_LOST_AFTER_S, lost_vehicles, silent_vehicles
from tic3_mav.fly.measure import measure_flight
from tic3_mav.fly.result import ReplayProgressFn, ReplayResult, SimulationError
from tic3_mav.fly.specs import choose_step_s, mcap_position_period_s, position_period_s, spec_from
from tic3_mav.link.fleet import FleetTransferError, start_fleet, upload_fleet
from tic3_mav.link.telemetry import MSG_GLOBAL_POSITION_INT, TelemetryRecorder
from tic3_mav.mission import Mission, launch_t_s
from tic3_mav.scenario import Scenario
from tic3_mav.trajectory import Plan


def _upload_all(missions: Sequence[Mission], urls: dict[str, str], *, via: str, timeout_s: float,
                tap_for: Any) -> dict[str, Any]:
    try:
        return upload_fleet(missions, urls, via=via, timeout_s=timeout_s, tap_for=tap_for)
    except FleetTransferError as e:
        raise SimulationError(f"upload to the simulated {e.vehicle} failed: {e.cause}") from None


def _start_all(missions: Sequence[Mission], urls: dict[str, str], *, via: str, timeout_s: float) -> None:
    try:
        start_fleet(missions, urls, via=via, timeout_s=timeout_s)
    except FleetTransferError as e:
        raise SimulationError(f"starting the simulated {e.vehicle} failed: {e.cause}") from None


def run_replay(scenario: Scenario | None, plan: Plan | None, missions: Sequence[Mission], *,
               speedup: float | None = None, via: str = "pymavlink", step_s: float | None = None,
               faults: LinkFaults | None = None, sim_time_limit_s: float | None = None,
               wall_time_limit_s: float = 600.0, upload_timeout_s: float = 15.0,
               progress: ReplayProgressFn | None = None, mcap_path: str | Path | None = None,
               log_telemetry: bool = False, planned: dict[str, Any] | None = None,
               mission_start_unix_ns: int | None = None, flight_faults: FlightFaults | None = None,
               lost_after_s: float = DEFAULT_LOST_AFTER_S, controller: Controller | None = None) -> ReplayResult:
    """Fly ``missions`` on a mock fleet and measure the flown tracks (see the module docstring).

    ``wall_time_limit_s``: the flight stops (vehicles left incomplete) once this much wall time has passed
    since the call began: fleet start, uploads, starts and flight all count; an upload already running is
    not interrupted (each waits at most ``upload_timeout_s`` for a heartbeat), and measuring and writing
    replay.mcap afterwards are not limited. ``speedup`` None = lock-step as fast as possible. Missions all
    start at simulated t = 0 (the clock is
    held while they are uploaded and started). ``mcap_path`` writes the replay MCAP through
    :class:`tic3_mav.log.replay_log.ReplayLogger` (positions, mission-protocol and command traffic both ways;
    every telemetry message too with ``log_telemetry``; the plan's paths beside them, on the plan's clock
    ``mission_start_unix_ns`` when given).

    ``flight_faults``: wind, lost vehicles, speed errors, pop-up no-fly zones (:mod:`tic3_mav.fly.faults`). A
    vehicle silent for ``lost_after_s`` of mission time while the others report is counted lost (its flight
    ends there). ``controller``: the closed loop (:class:`tic3_mav.fly.controller.Controller`): the clock is
    held every ``controller.period_s`` of mission time (and at each pop-up zone's time), the telemetry read up
    to that instant, and the controller looks and acts (speed commands, in-flight uploads) before it runs on.
    """
    if not missions:
        raise SimulationError("the plan folder has no missions to fly")
    problem = scenario.problem if scenario is not None else None
    vehicles = {v.name: v for v in problem.vehicles} if problem is not None else {}
    ff = flight_faults or FlightFaults()
    specs = [spec_from(m, vehicles.get(m.vehicle), problem) for m in missions]
    specs = [replace(s, speed_factor=ff.speed_factor.get(s.name, 1.0)) for s in specs]
    dt = step_s if step_s is not None else choose_step_s(specs, missions)
    if sim_time_limit_s is None:
        ends = [v.exit.t_s + v.exit.time_tolerance_s for v in vehicles.values()] or [3600.0]
        sim_time_limit_s = 1.25 * max(ends) + 600.0
    opts = [AutopilotOptions(endpoints=("tcp:127.0.0.1:0",), faults=faults or LinkFaults(),
                             lost_at_s=ff.lost_at_s.get(s.name)) for s in specs]
    t_wall0 = time.monotonic()
    logger = None
    if mcap_path is not None and scenario is not None:
        from tic3_mav.log.replay_log import ReplayLogger

        logger = ReplayLogger.open(mcap_path, scenario=scenario, missions=list(missions), plan=plan,
                                   mission_start_unix_ns=mission_start_unix_ns,
                                   position_period_s=mcap_position_period_s(problem))
    sim_clock = {"t": 0.0}
    try:
        with Fleet(specs, options=opts, step_s=dt, speedup=speedup, paused=True,
                   sim_time_limit_s=sim_time_limit_s, wind=ff.wind) as fleet:
            urls = fleet.urls()

            def tap_for(name: str) -> Any:
                def tap(direction: str, msg: Any, _t: float) -> None:
                    # the link's "tx" is what the ground station sent to the vehicle: "out" of the GCS
                    assert logger is not None
                    logger.log_mavlink(name, "out" if direction == "tx" else "in", msg, sim_clock["t"])
                return tap

            t_up = time.monotonic()
            uploads = _upload_all(missions, urls, via=via, timeout_s=upload_timeout_s,
                                  tap_for=tap_for if logger is not None else None)
            upload_wall_s = time.monotonic() - t_up
            # Vehicles start at their entry times: those at t = 0 now, the others when the held clock gets there.
            # ground-launched fixed wings start their take-off earlier, to be over the entry at the entry time
            entry_t = {m.vehicle: (launch_t_s(vehicles[m.vehicle]) if m.vehicle in vehicles else 0.0)
                       for m in missions}
            groups = sorted({round(t / dt) * dt for t in entry_t.values()})
            pending = [[m for m in missions if abs(round(entry_t[m.vehicle] / dt) * dt - g) < 1e-9] for g in groups]
            start_times = dict.fromkeys(entry_t, 0.0)
            if groups[0] <= 0.0:
                _start_all(pending.pop(0), urls, via=via, timeout_s=upload_timeout_s)
                groups.pop(0)
            ticks = _Ticks(controller.period_s if controller is not None else None,
                           [z.appears_t_s for z in ff.popups] if controller is not None else [])
            fleet.hold_at(_next_hold(groups, ticks))
            fast = speedup is None or speedup > 20
            quiet = {0: 0.0 if fast else 1.0, 1: 0.1, 24: 0.0, 30: 0.0, 74: 0.2, 42: 0.1 if fast else 1.0}
            noisy = {"GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD", "SYS_STATUS", "GPS_RAW_INT", "HEARTBEAT"}

            def on_message(name: str, m: Any) -> None:
                if logger is None:
                    return
                kind = m.get_type()
                t = sim_clock["t"]
                if kind == "GLOBAL_POSITION_INT":
                    t = m.time_boot_ms / 1000.0
                    sim_clock["t"] = max(sim_clock["t"], t)
                    logger.log_position(name, t, m.lat * 1e-7, m.lon * 1e-7, m.alt / 1000.0,
                                        None if m.hdg == 65535 else m.hdg / 100.0)
                if log_telemetry or kind not in noisy:
                    logger.log_mavlink(name, "in", m, t)

            def on_send(name: str, m: Any) -> None:
                if logger is not None:
                    logger.log_mavlink(name, "out", m, sim_clock["t"])

            recorder = TelemetryRecorder([(s.name, s.sysid, urls[s.name]) for s in specs], on_message=on_message,
                                         on_send=on_send)
            with recorder:
                pos_period_s = position_period_s(problem, specs, dt)
                recorder.set_rates({MSG_GLOBAL_POSITION_INT: 1.0 / pos_period_s, **quiet})
                fleet.resume()
                end = t_wall0 + wall_time_limit_s  # the limit counts the fleet start and the uploads too
                last_report = 0.0
                expected = max([v.exit.t_s for v in vehicles.values()] or [0.0])
                last_data = time.monotonic()
                lost: dict[str, float] = {}
                logged_replans = 0
                t_fly_wall = time.monotonic()
                listening_since = t_fly_wall

                def clock_rate() -> float:
                    """Mission seconds per wall second so far (the fleet runs as fast as it can)."""
                    return max(1.0, fleet.t_s / max(time.monotonic() - t_fly_wall, 1e-3))
                if controller is not None:
                    controller.begin(recorder, urls, start_times)
                while not all(r.complete or r.name in lost for r in recorder.records.values()):
                    if recorder.poll(0.05):
                        last_data = time.monotonic()
                    if fleet.paused and (groups or ticks.due(fleet.t_s + dt)):
                        t_hold = fleet.t_s  # the hold instant, to the step
                        if groups and groups[0] <= t_hold + dt + 1e-9:
                            groups.pop(0)
                            group = pending.pop(0)
                            _start_all(group, urls, via=via, timeout_s=upload_timeout_s)
                            for m in group:
                                start_times[m.vehicle] = t_hold
                        if controller is not None and ticks.due(t_hold + dt):
                            ticks.passed(t_hold + dt)
                            _drain_to(recorder, t_hold, lost, pos_period_s + dt)
                            # Drained at a held instant, every vehicle still answering has reported it: one that
                            # has been silent for lost_after_s of mission time is lost (exact, as the clock).
                            lost.update(silent_vehicles(recorder.records.values(), t_hold, lost_after_s, lost))
                            lost.update(lost_vehicles(recorder.records.values(), lost_after_s, lost,
                                                      now_wall_s=time.monotonic(), sim_rate=clock_rate(),
                                                      listening_since_wall_s=listening_since))
                            controller.look(t_hold, lost=dict(lost),
                                            news=[z for z in ff.popups if z.appears_t_s <= t_hold + 1e-9])
                            listening_since = time.monotonic()
                            if logger is not None:
                                logged_replans = _log_controller(logger, controller, logged_replans)
                        fleet.hold_at(_next_hold(groups, ticks))
                        fleet.resume()
                    lost.update(lost_vehicles(recorder.records.values(), lost_after_s, lost,
                                              now_wall_s=time.monotonic(), sim_rate=clock_rate(),
                                              listening_since_wall_s=listening_since))
                    now = time.monotonic()
                    if fleet.error is not None:
                        raise SimulationError(f"the simulator failed: {fleet.error!r}")
                    # Stop on what the ground station has seen, not on the fleet's clock (which runs ahead
                    # by whatever is still in the sockets): every unfinished vehicle reported the time limit,
                    # or the fleet stopped at the limit and nothing more arrives.
                    seen = unfinished_seen_t_s([r for r in recorder.records.values() if r.name not in lost])
                    stalled = fleet.t_s >= sim_time_limit_s and now - last_data > 1.0
                    if now > end or seen >= sim_time_limit_s or stalled:
                        break
                    if progress is not None and now - last_report > 0.2:
                        last_report = now
                        progress(fleet.t_s, expected, {r.name: (r.current_seq, r.total, r.complete)
                                                       for r in recorder.records.values()})
                # The loop can end (the fleet at its time limit, nothing more arriving) before a silent vehicle
                # has been silent for the wall-clock floor of lost_vehicles: on a fast machine that takes
                # less than MIN_SILENCE_WALL_S. Judged in mission time at the end, exactly as at a held instant:
                # an unfinished vehicle whose last report is lost_after_s older than what the fleet reached.
                t_seen = max((r.last_t_s for r in recorder.records.values() if len(r.t_s)), default=0.0)
                lost.update(silent_vehicles(recorder.records.values(), t_seen, lost_after_s, lost))
                if progress is not None:
                    progress(fleet.t_s, expected, {r.name: (r.current_seq, r.total, r.complete)
                                                   for r in recorder.records.values()})
                sim_s = fleet.t_s
                fleet.pause()
                recorder.poll(0.05)
                fences = fleet.call(lambda: {ap.spec.name: (ap.fence_breaches, len(ap.fence.polygons))
                                             for ap in fleet.autopilots})
            records = dict(recorder.records)
            warnings = tuple(fleet.handler_errors)
    except BaseException:
        if logger is not None:
            logger.close(complete=False, reason="simulation failed")
        raise
    flown_missions = controller.missions_now() if controller is not None else list(missions)
    result = measure_flight(scenario, flown_missions, specs, records, urls, uploads, start_times, fences, dt=dt,
                            speedup=speedup, via=via, wall_s=time.monotonic() - t_wall0, sim_s=sim_s,
                            upload_wall_s=upload_wall_s, planned=planned or {}, lost=lost, popups=ff.popups)
    result = replace(result, faults=ff.to_dict() if ff.any else {})
    if controller is not None:
        result = controller.finish(result)
    result = replace(result, sim_warnings=warnings)
    if logger is not None:
        summary = {"replay": "all missions complete" if result.all_complete else "some missions incomplete",
                   "coverage_flown": result.coverage_fraction}
        t_close = time.monotonic()
        logger.close(summary)
        result = replace(result, mcap_close_s=time.monotonic() - t_close)
        result = replace(result, mcap_path=str(logger.path))
    return result


def _log_controller(logger: Any, controller: Controller, done: int) -> int:
    """The controller's new re-plans into replay.mcap: one /replans line each, the missions it sent."""
    replans = list(getattr(controller, "replans", []))
    for r in replans[done:]:
        sent = [n for n, u in r["uploads"].items() if u.get("ok")]
        state = f"sent to {', '.join(sent)}" if sent else (r.get("kept") or "kept")
        before, after = r.get("coverage_before"), r.get("coverage_after")
        cov = "" if before is None else f"; predicted coverage {100 * before:.2f} %" + (
            "" if after is None else f" -> {100 * after:.2f} %")
        logger.log_replan(r["t_s"], f"re-plan at {r['t_s']:.0f} s ({'; '.join(r['triggers'])}): {state}{cov}; "
                          f"{r['wall_s']:.1f} s wall of {r['budget_s']:g} s", level=2 if sent else 3)
        if sent:
            logger.log_missions([m for m in controller.missions_now() if m.vehicle in sent], r["t_s"])
    return len(replans)


class _Ticks:
    """When the controller looks: every ``period_s`` of mission time, and at each extra instant."""

    def __init__(self, period_s: float | None, extra_t_s: Sequence[float]) -> None:
        self.period_s = period_s
        self.next_t_s = period_s if period_s is not None else None
        self.extra = sorted(extra_t_s)

    def upcoming(self) -> float | None:
        c = [t for t in (self.next_t_s, self.extra[0] if self.extra else None) if t is not None]
        return min(c) if c else None

    def due(self, t_s: float) -> bool:
        u = self.upcoming()
        return u is not None and u <= t_s + 1e-9

    def passed(self, t_s: float) -> None:
        while self.next_t_s is not None and self.period_s is not None and self.next_t_s <= t_s + 1e-9:
            self.next_t_s += self.period_s
        while self.extra and self.extra[0] <= t_s + 1e-9:
            self.extra.pop(0)


def _next_hold(groups: Sequence[float], ticks: _Ticks) -> float | None:
    c = [t for t in (groups[0] if groups else None, ticks.upcoming()) if t is not None]
    return min(c) if c else None


def _drain_to(recorder: TelemetryRecorder, t_s: float, lost: Mapping[str, float], step_s: float,
              *, wall_timeout_s: float = 2.0) -> None:
    """Read telemetry until every vehicle still flying has reported the held instant ``t_s`` (the clock is held,
    so nothing newer comes); a silent vehicle gives up after ``wall_timeout_s``."""
    end = time.monotonic() + wall_timeout_s
    while time.monotonic() < end:
        behind = [r for r in recorder.records.values()
                  if not r.complete and r.name not in lost and r.last_t_s < t_s - step_s - 1e-6]
        if not behind:
            return
        recorder.poll(0.02)


def unfinished_seen_t_s(records: Any) -> float:
    """The latest simulated time the recorder has seen from every unfinished vehicle (0 when all finished:
    the last one may complete inside the poll just made)."""
    return min((r.last_t_s for r in records if not r.complete), default=0.0)
