"""Measuring a flight from what the ground station recorded: flown tracks, exit arrival, the flown checks.

Frame: the scenario's local metres (the vehicle's home frame without a scenario); times: mission seconds.
Coverage and no-fly intrusion come from :mod:`tic3_mav.evaluate` on the flown tracks, never from a plan.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np
from shapely.geometry import LineString

from sim.geofence import FenceBreach
from sim.vehicle import VehicleSpec
from tic3_mav.evaluate import Check, evaluate, no_fly_intrusion_m
from tic3_mav.fly.faults import PopUpZone
from tic3_mav.fly.result import ReplayResult, VehicleReplay
from tic3_mav.link.telemetry import VehicleRecord
from tic3_mav.mission import Mission
from tic3_mav.problem import Problem, Vehicle
from tic3_mav.scenario import Scenario
from tic3_mav.trajectory import Trajectory


def flown_track(rec: VehicleRecord, problem: Problem | None, spec: VehicleSpec, *, start_t_s: float = 0.0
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
    time (margin: the unused share of the tighter tolerance, as tic3_mav.evaluate's planned exit check); a lost
    vehicle is named as lost and not judged."""
    ok = True
    margin = math.inf
    parts = []
    for r in vehicles:
        x = problem.vehicle(r.vehicle).exit
        if r.lost_t_s is not None:  # a lost vehicle is reported as lost, not as a missed exit
            parts.append(f"{r.vehicle} lost at {r.lost_t_s:,.0f} s")
            continue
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


def popup_check(tracks: Sequence[Trajectory], zones: Sequence[PopUpZone]) -> Check:
    """The pop-up no-fly check: no flown length inside a zone's interior after the zone appeared (margin: minus
    the length inside, m)."""
    parts = []
    total = 0.0
    for z in zones:
        for tr in tracks:
            keep = tr.t_s >= z.appears_t_s - 1e-9
            if keep.sum() < 2:
                continue
            inside = float(LineString(np.column_stack([tr.x_m[keep], tr.y_m[keep]])).intersection(z.polygon).length)
            if inside > 0.5:
                total += inside
                parts.append(f"{tr.vehicle} {inside:,.0f} m inside {z.name} after t = {z.appears_t_s:g} s")
    detail = "; ".join(parts) if parts else (
        f"no vehicle inside {', '.join(z.name for z in zones)} after it appeared")
    return Check("no_fly_new", total <= 0.5, -total, "m", detail)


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


def measure_flight(scenario: Scenario | None, missions: Sequence[Mission], specs: Sequence[VehicleSpec],
             records: dict[str, VehicleRecord], urls: dict[str, str], uploads: dict[str, Any],
             start_times: dict[str, float], fences: dict[str, tuple[tuple[FenceBreach, ...], int]] | None = None,
             *, dt: float,
             speedup: float | None, via: str, wall_s: float, sim_s: float, upload_wall_s: float,
             planned: dict[str, Any], lost: Mapping[str, float] | None = None,
             popups: Sequence[PopUpZone] = ()) -> ReplayResult:
    """The flight measured from the records: per-vehicle exit errors, exact flown coverage and the flown checks
    (``lost``: {vehicle: last mission time heard}; ``popups``: zones checked from their appearance on)."""
    lost = lost or {}
    problem = scenario.problem if scenario is not None else None
    out = []
    tracks = []
    for m, s in zip(missions, specs, strict=True):
        rec = records[s.name]
        tr = flown_track(rec, problem, s, start_t_s=start_times.get(s.name, 0.0))
        lost_t = lost.get(s.name)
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
                ok = (lost_t is None and rec.complete and err_m <= v.exit.distance_tolerance_m
                      and abs(err_t) <= v.exit.time_tolerance_s)
                intrusion = no_fly_intrusion_m(problem, tr)
        up = uploads.get(s.name)
        breaches, n_fence = (fences or {}).get(s.name, ((), 0))
        out.append(VehicleReplay(
            vehicle=s.name, sysid=s.sysid, url=urls[s.name], track=tr, completed=rec.complete,
            completion_t_s=rec.completed_t_s, exit_arrival_t_s=t_exit, exit_error_m=err_m, exit_time_error_s=err_t,
            within_exit_tolerance=ok,
            no_fly_intrusion_m=intrusion, mission_items=len(m.items), reached_items=len(set(rec.reached)),
            upload=up.to_dict() if up is not None and hasattr(up, "to_dict") else {},
            fence_breaches=tuple(breaches), fence_polygons=n_fence, lost_t_s=lost_t))
    ev = None
    if problem is not None and tracks:
        ev = evaluate(problem.with_vehicles([tr.vehicle for tr in tracks]), tracks, check_curvature=False,
                      check_entry=False)
        # The evaluator's exit check judges where a path ends (here: after landing / loitering); the flown exit
        # is the arrival within α_d (exit_reached_t_s), so that check is replaced by the replay's own.
        checks = (*(c for c in ev.checks if c.name != "exit"), exit_check(out, problem))
        ev = replace(ev, checks=checks)
    all_checks = (*(ev.checks if ev is not None else ()), fence_check(out))
    if popups:
        all_checks = (*all_checks, popup_check(tracks, popups))
    if ev is not None:
        ev = replace(ev, checks=all_checks)
    return ReplayResult(scenario=scenario.name if scenario is not None else "", vehicles=tuple(out), evaluation=ev,
                        checks=all_checks,
                        planned=planned, wall_s=wall_s, sim_s=sim_s, step_s=dt, speedup=speedup, via=via,
                        upload_wall_s=upload_wall_s)
