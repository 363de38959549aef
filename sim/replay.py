"""Replay a plan folder over real MAVLink: mock fleet up, missions uploaded with tic3_mav.link, started
together, flown, recorded, and measured exactly (tic3_mav.evaluate) against the plan's own figures.

:func:`build_fleet_specs` turns the plan folder's missions (and its scenario's vehicles) into
:class:`~sim.vehicle.VehicleSpec`; :func:`run_replay` does the whole run and returns a
:class:`ReplayResult`; :func:`replay_document` makes the ``replay.json`` content from it. The CLI
(``tic3 simulate``) only parses, calls and prints.
"""

from __future__ import annotations

import json
import math
import socket
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from sim.autopilot import AutopilotOptions, LinkFaults
from sim.fleet import Fleet
from sim.geofence import FenceBreach
from sim.recorder import MSG_GLOBAL_POSITION_INT, TelemetryRecorder, VehicleRecord
from sim.vehicle import VehicleSpec
from tic3_mav.errors import LinkError, Tic3Error
from tic3_mav.evaluate import Check, Evaluation, evaluate, no_fly_intrusion_m
from tic3_mav.mission import Mission
from tic3_mav.plan.types import Plan, Trajectory
from tic3_mav.problem import Problem, Vehicle
from tic3_mav.scenario import Scenario

REPLAY_FORMAT = "tic3-replay"
REPLAY_VERSION = 1
SITL_BASE_PORT = 5760
SITL_PORT_STEP = 10

ProgressFn = Callable[[float, float, dict[str, tuple[int, int, bool]]], None]
"""progress(sim_t_s, expected_end_s, {vehicle: (current_seq, total, complete)})."""


class SimulationError(Tic3Error):
    """The replay could not run (no free port, upload failed, vehicles never finished, ...)."""


@dataclass(frozen=True)
class VehicleReplay:
    """One vehicle's flown result (local metres of the scenario frame, seconds of mission time)."""

    vehicle: str
    sysid: int
    url: str
    track: Trajectory | None
    completed: bool
    completion_t_s: float | None
    exit_arrival_t_s: float | None
    exit_error_m: float | None
    exit_time_error_s: float | None
    within_exit_tolerance: bool
    no_fly_intrusion_m: float
    mission_items: int
    reached_items: int
    upload: dict[str, Any] = field(default_factory=dict)
    fence_breaches: tuple[FenceBreach, ...] = ()
    fence_polygons: int = 0


@dataclass(frozen=True)
class ReplayResult:
    """The outcome of :func:`run_replay`."""

    scenario: str
    vehicles: tuple[VehicleReplay, ...]
    evaluation: Evaluation | None
    planned: dict[str, Any]
    wall_s: float
    sim_s: float
    step_s: float
    speedup: float | None
    via: str
    upload_wall_s: float
    mcap_path: str | None = None
    sim_warnings: tuple[str, ...] = ()
    mcap_close_s: float = 0.0
    checks: tuple[Check, ...] = ()
    """The flown hard-constraint checks: no_fly, separation (evaluator), exit (arrival within α_d/α_t),
    geofence (the mock autopilots' own fence checks); without a scenario only geofence."""

    @property
    def all_complete(self) -> bool:
        return all(v.completed for v in self.vehicles)

    @property
    def failed_checks(self) -> tuple[Check, ...]:
        """The flown hard-constraint checks that failed (no-fly, separation, exit, geofence)."""
        return tuple(c for c in self.checks if not c.ok)

    @property
    def coverage_fraction(self) -> float | None:
        return None if self.evaluation is None else self.evaluation.coverage_fraction


# ----------------------------------------------------------------------------------------- set-up


def spec_from(mission: Mission, vehicle: Vehicle | None, problem: Problem | None) -> VehicleSpec:
    """The simulated vehicle for ``mission``: limits and entry heading from the scenario vehicle when known.

    The vehicle boots at its scenario entry point (converted to WGS84), heading as the entry pose says;
    without a scenario it boots at home heading to its first waypoint.
    """
    from sim.testing import spec_for

    if vehicle is None or problem is None:
        return spec_for(mission)
    lat, lon = problem.frame.point_to_wgs84(vehicle.entry.x_m, vehicle.entry.y_m)
    return VehicleSpec(name=mission.vehicle, sysid=mission.sysid, kind=mission.kind,
                       home_lat_deg=mission.home_lat_deg, home_lon_deg=mission.home_lon_deg,
                       home_alt_amsl_m=mission.home_alt_amsl_m, cruise_speed_m_s=vehicle.speed_m_s,
                       turn_radius_m=vehicle.turn_radius_m, altitude_m=mission.altitude_m,
                       initial_heading_rad=vehicle.entry.heading_rad, firmware=mission.firmware,
                       start_lat_deg=lat, start_lon_deg=lon)


def choose_step_s(specs: Sequence[VehicleSpec], missions: Sequence[Mission]) -> float:
    """A fixed step fine enough for every vehicle: ≤ 1/10 of its time to turn one radian and ≤ half its
    smallest acceptance radius travelled per step; between 0.02 s and 1 s."""
    dt = 1.0
    for s, m in zip(specs, missions, strict=True):
        v = s.cruise_speed_m_s
        if s.turn_radius_m > 0:
            dt = min(dt, 0.1 * s.turn_radius_m / v)
        accepts = [it.param2 for it in m.items if it.command == 16 and it.param2 > 0]
        acc = min(accepts) if accepts else s.acceptance_radius_m
        dt = min(dt, 0.5 * acc / v)
    return float(min(1.0, max(0.02, dt)))


def sitl_port_free(port: int, host: str = "127.0.0.1") -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def endpoints_for(n: int, *, base_port: int = SITL_BASE_PORT, host: str = "127.0.0.1", udp_gcs: str | None = None
                  ) -> list[tuple[str, ...]]:
    """Endpoint strings per vehicle: TCP ``base_port`` + 10·i (ArduPilot SITL's 5760 + 10·i; an error if one
    is taken), or free ports when ``base_port`` is 0; plus ``udpout:HOST:PORT`` to a ground station."""
    out = []
    for i in range(n):
        port = base_port + SITL_PORT_STEP * i if base_port else 0
        if port and not sitl_port_free(port, host):
            raise SimulationError(f"TCP port {port} on {host} is in use (another SITL or tic3 simulate?); "
                                  "stop it or choose other ports with --base-port (0 = any free port)")
        eps = [f"tcp:{host}:{port}"]
        if udp_gcs:
            eps.append(f"udpout:{udp_gcs}")
        out.append(tuple(eps))
    return out


# ----------------------------------------------------------------------------------------- the run


def _upload_all(missions: Sequence[Mission], urls: dict[str, str], *, via: str, timeout_s: float,
                tap_for: Callable[[str], Any] | None) -> dict[str, Any]:
    """Upload every mission in parallel through tic3_mav.link (the one upload implementation)."""
    from tic3_mav import link

    results: dict[str, Any] = {}
    errors: dict[str, BaseException] = {}

    def one(m: Mission) -> None:
        url = "tcpout://" + urls[m.vehicle].removeprefix("tcp:")
        try:
            tap = tap_for(m.vehicle) if (tap_for is not None and via == "pymavlink") else None
            results[m.vehicle] = link.upload(m, url, via=via, timeout_s=timeout_s, tap=tap)
        except BaseException as e:  # re-raised below, in the caller's thread
            errors[m.vehicle] = e

    threads = [threading.Thread(target=one, args=(m,), name=f"upload-{m.vehicle}") for m in missions]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        name, e = next(iter(errors.items()))
        if isinstance(e, LinkError):
            raise SimulationError(f"upload to the simulated {name} failed: {e}") from None
        raise e
    return results


def _start_all(missions: Sequence[Mission], urls: dict[str, str], *, via: str, timeout_s: float) -> None:
    from tic3_mav import link

    for m in missions:
        url = "tcpout://" + urls[m.vehicle].removeprefix("tcp:")
        try:
            link.start(url, via=via, sysid=m.sysid, timeout_s=timeout_s)
        except LinkError as e:
            raise SimulationError(f"starting the simulated {m.vehicle} failed: {e}") from None


def position_period_s(problem: Problem | None, specs: Sequence[VehicleSpec], step_s: float) -> float:
    """How often positions are recorded: a tenth of the smallest footprint radius travelled, in [step, 1 s]."""
    period = 1.0
    if problem is not None:
        for s in specs:
            with_fp = [v for v in problem.vehicles if v.name == s.name]
            if with_fp:
                period = min(period, 0.1 * with_fp[0].footprint_radius_m / s.cruise_speed_m_s)
    return max(step_s, min(1.0, period))


def mcap_position_period_s(problem: Problem | None) -> float:
    """Positions in replay.mcap: about 3000 per vehicle over the longest task, at most one per second
    (the flown coverage still uses every recorded sample)."""
    longest = max((v.exit.t_s for v in problem.vehicles), default=0.0) if problem is not None else 0.0
    return max(1.0, longest / 3000.0)


def run_replay(scenario: Scenario | None, plan: Plan | None, missions: Sequence[Mission], *,
               speedup: float | None = None, via: str = "pymavlink", step_s: float | None = None,
               faults: LinkFaults | None = None, sim_time_limit_s: float | None = None,
               wall_time_limit_s: float = 600.0, upload_timeout_s: float = 15.0,
               progress: ProgressFn | None = None, mcap_path: str | Path | None = None,
               log_telemetry: bool = False, planned: dict[str, Any] | None = None,
               mission_start_unix_ns: int | None = None) -> ReplayResult:
    """Fly ``missions`` on a mock fleet and measure the flown tracks (see the module docstring).

    ``wall_time_limit_s``: the flight stops (vehicles left incomplete) once this much wall time has passed
    since the call began: fleet start, uploads, starts and flight all count; an upload already running is
    not interrupted (each waits at most ``upload_timeout_s`` for a heartbeat), and measuring and writing
    replay.mcap afterwards are not limited. ``speedup`` None = lock-step as fast as possible. Missions all
    start at simulated t = 0 (the clock is
    held while they are uploaded and started). ``mcap_path`` writes the replay MCAP through
    :class:`tic3_mav.log.replay.ReplayLogger` (positions, mission-protocol and command traffic both ways;
    every telemetry message too with ``log_telemetry``; the plan's paths beside them, on the plan's clock
    ``mission_start_unix_ns`` when given).
    """
    if not missions:
        raise SimulationError("the plan folder has no missions to fly")
    problem = scenario.problem if scenario is not None else None
    vehicles = {v.name: v for v in problem.vehicles} if problem is not None else {}
    specs = [spec_from(m, vehicles.get(m.vehicle), problem) for m in missions]
    dt = step_s if step_s is not None else choose_step_s(specs, missions)
    if sim_time_limit_s is None:
        ends = [v.exit.t_s + v.exit.time_tolerance_s for v in vehicles.values()] or [3600.0]
        sim_time_limit_s = 1.25 * max(ends) + 600.0
    opts = [AutopilotOptions(endpoints=("tcp:127.0.0.1:0",), faults=faults or LinkFaults())] * len(specs)
    t_wall0 = time.monotonic()
    logger = None
    if mcap_path is not None and scenario is not None:
        from tic3_mav.log.replay import ReplayLogger

        logger = ReplayLogger.open(mcap_path, scenario=scenario, missions=list(missions), plan=plan,
                                   mission_start_unix_ns=mission_start_unix_ns,
                                   position_period_s=mcap_position_period_s(problem))
    sim_clock = {"t": 0.0}
    try:
        with Fleet(specs, options=opts, step_s=dt, speedup=speedup, paused=True,
                   sim_time_limit_s=sim_time_limit_s) as fleet:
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
            entry_t = {m.vehicle: (vehicles[m.vehicle].entry.t_s if m.vehicle in vehicles else 0.0) for m in missions}
            groups = sorted({round(t / dt) * dt for t in entry_t.values()})
            pending = [[m for m in missions if abs(round(entry_t[m.vehicle] / dt) * dt - g) < 1e-9] for g in groups]
            start_times = dict.fromkeys(entry_t, 0.0)
            if groups[0] <= 0.0:
                _start_all(pending.pop(0), urls, via=via, timeout_s=upload_timeout_s)
                groups.pop(0)
            if groups:
                fleet.hold_at(groups[0])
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
                recorder.set_rates({MSG_GLOBAL_POSITION_INT: 1.0 / position_period_s(problem, specs, dt), **quiet})
                fleet.resume()
                end = t_wall0 + wall_time_limit_s  # the limit counts the fleet start and the uploads too
                last_report = 0.0
                expected = max([v.exit.t_s for v in vehicles.values()] or [0.0])
                last_data = time.monotonic()
                while not recorder.all_complete:
                    if recorder.poll(0.05):
                        last_data = time.monotonic()
                    if groups and fleet.paused:
                        groups.pop(0)
                        group = pending.pop(0)
                        _start_all(group, urls, via=via, timeout_s=upload_timeout_s)
                        for m in group:
                            start_times[m.vehicle] = fleet.t_s
                        fleet.hold_at(groups[0] if groups else None)
                        fleet.resume()
                    now = time.monotonic()
                    if fleet.error is not None:
                        raise SimulationError(f"the simulator failed: {fleet.error!r}")
                    # Stop on what the ground station has seen, not on the fleet's clock (which runs ahead
                    # by whatever is still in the sockets): every unfinished vehicle reported the time limit,
                    # or the fleet stopped at the limit and nothing more arrives.
                    seen = unfinished_seen_t_s(recorder.records.values())
                    stalled = fleet.t_s >= sim_time_limit_s and now - last_data > 1.0
                    if now > end or seen >= sim_time_limit_s or stalled:
                        break
                    if progress is not None and now - last_report > 0.2:
                        last_report = now
                        progress(fleet.t_s, expected, {r.name: (r.current_seq, r.total, r.complete)
                                                       for r in recorder.records.values()})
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
    result = _measure(scenario, missions, specs, records, urls, uploads, start_times, fences, dt=dt, speedup=speedup,
                      via=via,
                      wall_s=time.monotonic() - t_wall0, sim_s=sim_s, upload_wall_s=upload_wall_s,
                      planned=planned or {})
    result = replace(result, sim_warnings=warnings)
    if logger is not None:
        summary = {"replay": "all missions complete" if result.all_complete else "some missions incomplete",
                   "coverage_flown": result.coverage_fraction}
        t_close = time.monotonic()
        logger.close(summary)
        result = replace(result, mcap_close_s=time.monotonic() - t_close)
        result = replace(result, mcap_path=str(logger.path))
    return result


def unfinished_seen_t_s(records: Any) -> float:
    """The latest simulated time the recorder has seen from every unfinished vehicle (0 when all finished:
    the last one may complete inside the poll just made)."""
    return min((r.last_t_s for r in records if not r.complete), default=0.0)


def _track(rec: VehicleRecord, problem: Problem | None, spec: VehicleSpec, *, start_t_s: float = 0.0
           ) -> Trajectory | None:
    """The flown track from the vehicle's start to mission completion, in the scenario frame (or the
    vehicle's home frame)."""
    t = np.frombuffer(rec.t_s, dtype=float)
    lat = np.frombuffer(rec.lat_deg, dtype=float)
    lon = np.frombuffer(rec.lon_deg, dtype=float)
    hdg = np.frombuffer(rec.heading_deg, dtype=float)
    if start_t_s > 0:
        keep = t >= start_t_s - 1e-6
        t, lat, lon, hdg = t[keep], lat[keep], lon[keep], hdg[keep]
    if len(t) < 2:
        return None
    if problem is not None:
        x, y = problem.frame.to_local(lat, lon)
    else:
        from tic3_mav.geo import LocalFrame

        x, y = LocalFrame.at(spec.home_lat_deg, spec.home_lon_deg).to_local(lat, lon)
    if rec.completed_t_s is not None:
        keep = t <= rec.completed_t_s + 1e-6
        if keep.sum() >= 2:
            t, x, y, hdg = t[keep], x[keep], y[keep], hdg[keep]
    heading = np.radians(90.0 - hdg)
    heading = np.where(np.isfinite(heading), heading, np.arctan2(np.gradient(y), np.gradient(x)))
    heading = np.remainder(heading + np.pi, 2 * np.pi) - np.pi
    ds = np.hypot(np.diff(x), np.diff(y))
    dh = np.diff(np.unwrap(heading))
    kappa = np.zeros(len(t))
    kappa[1:] = np.where(ds > 1e-6, dh / np.maximum(ds, 1e-6), 0.0)
    return Trajectory(spec.name, t.copy(), np.asarray(x, float), np.asarray(y, float), heading, kappa)


#: Items that end at the exit: the last of them reached is the vehicle's arrival at its exit (what follows
#: is the end action: LAND, RTL). LOITER_TIME reports reached when its time is up, LOITER_UNLIM on arrival.
_EXIT_ITEMS = frozenset({16, 17, 19})


def exit_arrival_t_s(mission: Mission, rec: VehicleRecord) -> float | None:
    """Mission time at which the vehicle reached the last waypoint / loiter item of its mission."""
    for it in reversed(mission.items):
        if it.command in _EXIT_ITEMS and (it.x or it.y):
            return rec.reached_t_s.get(it.seq)
    return None


def exit_reached_t_s(mission: Mission, rec: VehicleRecord, tr: Trajectory, v: Vehicle, problem: Problem) -> float:
    """When the vehicle was at its exit point within α_d (mission time, s), for the exit time error.

    Considered: the flown samples within α_d of the exit after the vehicle reached the last waypoint of its
    mission farther than α_d from the exit (the start of the track when there is none: a vehicle starting
    near its exit must first leave). Of those, the one nearest the exit time: a late vehicle is timed at its
    first arrival within α_d; an early one that waits at the exit (a multirotor's hold, a plane's loiter
    passing through the exit point) at the exit time itself, or its pass nearest to it. A vehicle that never
    comes within α_d is timed at its closest approach (its distance check fails). The mission's completion
    (after a landing, a final loiter) does not count.
    """
    r = v.exit.distance_tolerance_m
    t_from = float(tr.t_s[0])
    way = [it for it in mission.items if it.command in _APPROACH_ITEMS and (it.x or it.y) and it.seq in rec.reached_t_s]
    if way:
        xs, ys = problem.frame.to_local(np.array([it.x * 1e-7 for it in way]), np.array([it.y * 1e-7 for it in way]))
        for it, x, y in zip(reversed(way), np.atleast_1d(xs)[::-1], np.atleast_1d(ys)[::-1], strict=True):
            if math.hypot(float(x) - v.exit.x_m, float(y) - v.exit.y_m) > r:
                t_from = float(rec.reached_t_s[it.seq])
                break
    after = tr.t_s >= t_from - 1e-9
    if not after.any():
        after[-1] = True
    t = tr.t_s[after]
    d = np.hypot(tr.x_m[after] - v.exit.x_m, tr.y_m[after] - v.exit.y_m)
    inside = np.flatnonzero(d <= r)
    if not len(inside):
        return float(t[int(np.argmin(d))])
    return float(t[inside[int(np.argmin(np.abs(t[inside] - v.exit.t_s)))]])


#: Items whose reaching marks the approach to the exit (waypoints, take-off), not the loiters that end a mission.
_APPROACH_ITEMS = frozenset({16, 22})


def exit_check(vehicles: Sequence[VehicleReplay], problem: Problem) -> Check:
    """The flown exit check: every vehicle completed and reached its exit within α_d, within α_t of the exit
    time (margin: the unused share of the tighter tolerance, as tic3_mav.evaluate's planned exit check)."""
    ok = True
    margin = math.inf
    parts = []
    for r in vehicles:
        x = problem.vehicle(r.vehicle).exit
        if r.exit_error_m is None or r.exit_time_error_s is None:
            ok = False
            margin = min(margin, -1.0)
            parts.append(f"{r.vehicle} no flown track")
            continue
        d, dt = r.exit_error_m, r.exit_time_error_s
        ok &= r.within_exit_tolerance
        share_t = 1.0 - abs(dt) / x.time_tolerance_s if x.time_tolerance_s > 0 else (1.0 if abs(dt) < 1e-6 else -1.0)
        share_d = 1.0 - d / x.distance_tolerance_m if x.distance_tolerance_m > 0 else (1.0 if d < 1e-6 else -1.0)
        margin = min(margin, share_d, share_t)
        dt_text = "+0" if abs(dt) < 0.5 else f"{dt:+.0f}"
        parts.append(f"{r.vehicle} {d:,.0f} m / {dt_text} s" + ("" if r.completed else " (incomplete)"))
    return Check("exit", ok, margin, "of α_d/α_t", "; ".join(parts))


def fence_check(vehicles: Sequence[VehicleReplay]) -> Check:
    """The geofence check of the flight: no mock autopilot saw its position breach its uploaded fence (margin:
    minus the deepest breach, m)."""
    if not any(r.fence_polygons for r in vehicles):
        return Check("geofence", True, math.inf, "m", "no geofence uploaded")
    bad = [(r.vehicle, b) for r in vehicles for b in r.fence_breaches]
    if not bad:
        return Check("geofence", True, math.inf, "m", "no vehicle breached its uploaded fence")
    worst = max(b.depth_m for _, b in bad)
    detail = "; ".join(f"{name} {b.describe()}" for name, b in bad[:6])
    if len(bad) > 6:
        detail += f"; {len(bad) - 6} more"
    return Check("geofence", False, -worst, "m", detail)


def exit_distance_m(tr: Trajectory, v: Vehicle) -> float:
    """How close the flown track came to the exit point while the exit was due: the smallest distance over
    the samples within ±α_t of the exit time, the final position included (a vehicle that finished early
    is judged where it ended)."""
    window = np.abs(tr.t_s - v.exit.t_s) <= v.exit.time_tolerance_s
    window[-1] = True
    d = np.hypot(tr.x_m[window] - v.exit.x_m, tr.y_m[window] - v.exit.y_m)
    return float(np.min(d))


def _measure(scenario: Scenario | None, missions: Sequence[Mission], specs: Sequence[VehicleSpec],
             records: dict[str, VehicleRecord], urls: dict[str, str], uploads: dict[str, Any],
             start_times: dict[str, float], fences: dict[str, tuple[tuple[FenceBreach, ...], int]] | None = None,
             *, dt: float,
             speedup: float | None, via: str, wall_s: float, sim_s: float, upload_wall_s: float,
             planned: dict[str, Any]) -> ReplayResult:
    problem = scenario.problem if scenario is not None else None
    out = []
    tracks = []
    for m, s in zip(missions, specs, strict=True):
        rec = records[s.name]
        tr = _track(rec, problem, s, start_t_s=start_times.get(s.name, 0.0))
        err_m = err_t = t_exit = None
        ok = False
        intrusion = 0.0
        if tr is not None:
            tracks.append(tr)
            t_exit = exit_arrival_t_s(m, rec)
            if problem is not None:
                v = problem.vehicle(s.name)
                t_exit = exit_reached_t_s(m, rec, tr, v, problem)
                err_m = exit_distance_m(tr, v)
                err_t = t_exit - v.exit.t_s
                ok = rec.complete and err_m <= v.exit.distance_tolerance_m and abs(err_t) <= v.exit.time_tolerance_s
                intrusion = no_fly_intrusion_m(problem, tr)
        up = uploads.get(s.name)
        breaches, n_fence = (fences or {}).get(s.name, ((), 0))
        out.append(VehicleReplay(
            vehicle=s.name, sysid=s.sysid, url=urls[s.name], track=tr, completed=rec.complete,
            completion_t_s=rec.completed_t_s, exit_arrival_t_s=t_exit, exit_error_m=err_m, exit_time_error_s=err_t,
            within_exit_tolerance=ok,
            no_fly_intrusion_m=intrusion, mission_items=len(m.items), reached_items=len(set(rec.reached)),
            upload=up.to_dict() if up is not None and hasattr(up, "to_dict") else {},
            fence_breaches=tuple(breaches), fence_polygons=n_fence))
    ev = None
    if problem is not None and tracks:
        ev = evaluate(problem.with_vehicles([tr.vehicle for tr in tracks]), tracks, check_curvature=False,
                      check_entry=False)
        # The evaluator's exit check judges where a path ends (here: after landing / loitering); the flown exit
        # is the arrival within α_d (exit_reached_t_s), so that check is replaced by the replay's own.
        checks = (*(c for c in ev.checks if c.name != "exit"), exit_check(out, problem))
        ev = replace(ev, checks=checks)
    all_checks = (*(ev.checks if ev is not None else ()), fence_check(out))
    if ev is not None:
        ev = replace(ev, checks=all_checks)
    return ReplayResult(scenario=scenario.name if scenario is not None else "", vehicles=tuple(out), evaluation=ev,
                        checks=all_checks,
                        planned=planned, wall_s=wall_s, sim_s=sim_s, step_s=dt, speedup=speedup, via=via,
                        upload_wall_s=upload_wall_s)


# ------------------------------------------------------------------------------------------- output


def planned_figures(plan_dir: Path) -> dict[str, Any]:
    """The plan's own coverage figures from DIR/summary.json (empty when it is missing)."""
    try:
        doc = json.loads((plan_dir / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    cov = doc.get("coverage") or {}
    checks = {c.get("name"): c for c in doc.get("checks") or [] if isinstance(c, dict)}
    sep = checks.get("separation", {})
    return {"coverage_trajectory": cov.get("trajectory"), "coverage_waypoints": cov.get("waypoints"),
            "separation_margin_m": sep.get("margin")}


def check_dicts(checks: Sequence[Check]) -> list[dict[str, Any]]:
    """Checks as JSON (an infinite margin as null)."""
    return [{"name": c.name, "ok": c.ok, "margin": c.margin if math.isfinite(c.margin) else None, "unit": c.unit,
             "detail": c.detail} for c in checks]


def replay_document(r: ReplayResult, *, plan_dir: str = "") -> dict[str, Any]:
    """The content of DIR/replay.json."""
    def num(v: float | None) -> float | None:
        return None if v is None or not math.isfinite(v) else float(v)

    vehicles = []
    for v in r.vehicles:
        tr = v.track
        vehicles.append({
            "vehicle": v.vehicle, "sysid": v.sysid, "endpoint": v.url, "completed": v.completed,
            "completion_t_s": num(v.completion_t_s), "exit_arrival_t_s": num(v.exit_arrival_t_s),
            "exit_error_m": num(v.exit_error_m),
            "exit_time_error_s": num(v.exit_time_error_s), "within_exit_tolerance": v.within_exit_tolerance,
            "no_fly_intrusion_m": num(v.no_fly_intrusion_m), "mission_items": v.mission_items,
            "reached_items": v.reached_items,
            "flown_length_m": num(tr.length_m) if tr is not None else None,
            "upload": v.upload,
            "fence_polygons": v.fence_polygons,
            "fence_breaches": [b.to_dict() for b in v.fence_breaches],
            "track": {"t_s": [], "x_m": [], "y_m": [], "heading_rad": []} if tr is None else {
                "t_s": np.round(tr.t_s, 3).tolist(), "x_m": np.round(tr.x_m, 2).tolist(),
                "y_m": np.round(tr.y_m, 2).tolist(), "heading_rad": np.round(tr.heading_rad, 5).tolist()},
        })
    fleet: dict[str, Any] = {}
    diff: dict[str, Any] = {}
    if r.evaluation is not None:
        ev = r.evaluation
        fleet = {"coverage_fraction": ev.coverage_fraction, "covered_area_km2": ev.covered_area_m2 / 1e6,
                 "per_vehicle_fraction": ev.per_vehicle_fraction,
                 "min_same_altitude_separation_m": num(ev.min_separation_m),
                 "checks": check_dicts(r.checks)}
        for key in ("coverage_trajectory", "coverage_waypoints"):
            planned = r.planned.get(key)
            if isinstance(planned, int | float):
                diff[key.replace("coverage_", "coverage_points_vs_")] = 100.0 * (ev.coverage_fraction - planned)
    return {
        "format": REPLAY_FORMAT, "version": REPLAY_VERSION, "scenario": r.scenario, "plan_dir": plan_dir,
        "all_complete": r.all_complete, "wall_s": r.wall_s, "upload_wall_s": r.upload_wall_s, "sim_s": r.sim_s,
        "step_s": r.step_s, "speedup": r.speedup, "via": r.via, "mcap": r.mcap_path,
        "mcap_close_s": r.mcap_close_s,
        "checks": check_dicts(r.checks), "fleet": fleet, "planned": r.planned, "difference": diff,
        "sim_warnings": list(r.sim_warnings),
        "vehicles": vehicles,
    }
