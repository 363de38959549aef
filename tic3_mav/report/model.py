"""What a report shows, computed once: the inputs bundle and the summary figures every renderer uses.

Frame: local metres (x east, y north) as in :class:`~tic3_mav.problem.Problem`; times in seconds from
mission start. Coverage is always the exact figure from :mod:`tic3_mav.evaluate`, never the planner's
cell count.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from shapely.ops import unary_union

from tic3_mav.evaluate import Evaluation, coverage_fraction, coverage_timeline, evaluate, swath
from tic3_mav.mission import (
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_MISSION_TYPE_MISSION,
    Mission,
    camera_plan_figures,
)
from tic3_mav.problem import CameraFootprint, Problem
from tic3_mav.trajectory import Plan, Trajectory

#: Mission commands that put a position on the vehicle's path (drawn as waypoints).
NAV_COMMANDS = frozenset({MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_LAND,
                          MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_LOITER_UNLIM})


@dataclass(frozen=True, eq=False)
class WaypointPath:
    """One vehicle's mission waypoints in the local frame (metres), with their WGS84 position and seq."""

    vehicle: str
    seq: tuple[int, ...]
    command: tuple[int, ...]
    x_m: NDArray[np.float64]
    y_m: NDArray[np.float64]
    lat_deg: NDArray[np.float64]
    lon_deg: NDArray[np.float64]

    def __len__(self) -> int:
        return len(self.seq)

    def as_trajectory(self, speed_m_s: float, *, start_t_s: float = 0.0) -> Trajectory | None:
        """The straight-leg path through the waypoints flown at ``speed_m_s`` (None with < 2 distinct points)."""
        xy = np.column_stack([self.x_m, self.y_m])
        if len(xy) == 0:
            return None
        keep = np.concatenate([[True], np.hypot(*np.diff(xy, axis=0).T) > 1e-6])
        xy = xy[keep]
        if len(xy) < 2:
            return None
        d = np.hypot(*np.diff(xy, axis=0).T)
        t = start_t_s + np.concatenate([[0.0], np.cumsum(d)]) / speed_m_s
        h = np.arctan2(np.diff(xy[:, 1]), np.diff(xy[:, 0]))
        h = np.append(h, h[-1])
        return Trajectory(self.vehicle, t, xy[:, 0].copy(), xy[:, 1].copy(), h, np.zeros(len(t)))


def waypoint_path(problem: Problem, mission: Mission) -> WaypointPath:
    """The positional mission items of ``mission`` (home at seq 0 skipped on ArduPilot) in the local frame."""
    items = [it for it in mission.items if it.mission_type == MAV_MISSION_TYPE_MISSION and it.command in NAV_COMMANDS
             and not (it.x == 0 and it.y == 0)]
    if mission.firmware == "ardupilot":
        items = [it for it in items if it.seq != 0]
    lat = np.array([it.lat_deg for it in items], dtype=float)
    lon = np.array([it.lon_deg for it in items], dtype=float)
    if len(items):
        x, y = problem.frame.to_local(lat, lon)
        x, y = np.atleast_1d(x), np.atleast_1d(y)
    else:
        x = y = np.zeros(0)
    return WaypointPath(mission.vehicle, tuple(it.seq for it in items), tuple(it.command for it in items),
                        x, y, lat, lon)


@dataclass(frozen=True, eq=False)
class ReportInput:
    """Everything a report is made from: the problem, the plan, its missions and (optionally) a replay.

    ``flown`` holds the tracks recorded by ``tic3 simulate`` (local frame), empty when there is no replay.
    """

    name: str
    problem: Problem
    plan: Plan
    missions: tuple[Mission, ...] = ()
    flown: tuple[Trajectory, ...] = ()
    description: str = ""
    replay_source: str = ""
    flown_exit: dict[str, tuple[float, float]] = field(default_factory=dict)
    """Per vehicle, replay.json's (exit_error_m, exit_time_error_s): the sim's arrival within α_d, used
    instead of the flown track's end (which is after landing / loitering) when present."""
    replans: tuple[tuple[float, tuple[str, ...], bool], ...] = ()
    """The closed loop's re-plans from replay.json: (mission time s, vehicles re-planned, sent)."""

    @property
    def has_replay(self) -> bool:
        return bool(self.flown)

    def extent_m(self) -> tuple[float, float, float, float]:
        """(minx, miny, maxx, maxy) in local metres of the area and every planned or flown path."""
        minx, miny, maxx, maxy = self.problem.area.bounds
        for tr in (*self.plan.trajectories, *self.flown):
            minx, miny = min(minx, float(tr.x_m.min())), min(miny, float(tr.y_m.min()))
            maxx, maxy = max(maxx, float(tr.x_m.max())), max(maxy, float(tr.y_m.max()))
        return minx, miny, maxx, maxy


@dataclass(frozen=True)
class VehicleRow:
    """One line of the summary table (lengths m, times s, fractions of Ω in 0..1)."""

    vehicle: str
    kind: str
    sysid: int
    waypoints: int | None
    path_length_m: float
    flight_time_s: float
    task_s: float
    exit_error_m: float
    exit_time_error_s: float
    exit_ok: bool
    coverage_fraction: float
    unique_fraction: float | None = None
    waypoint_coverage_fraction: float | None = None
    flown_length_m: float | None = None
    flown_coverage_fraction: float | None = None
    flown_exit_error_m: float | None = None
    flown_exit_time_error_s: float | None = None
    photos: int | None = None
    """Photos the mission's DO_SET_CAM_TRIGG_DIST items take (None: no camera triggering)."""
    gsd_cm_px: float | None = None
    """Ground sampling distance of a camera footprint, cm per pixel (None: not a camera)."""


@dataclass(frozen=True)
class Timeline:
    """Exact coverage fraction of Ω at times ``t_s``: the fleet and each vehicle alone."""

    t_s: NDArray[np.float64]
    fleet: NDArray[np.float64]
    per_vehicle: dict[str, NDArray[np.float64]]


@dataclass(frozen=True, eq=False)
class Summary:
    """The report's figures: per vehicle rows, fleet numbers, the constraint checks and timelines."""

    name: str
    method: str
    status: str
    runtime_s: float
    rows: tuple[VehicleRow, ...]
    evaluation: Evaluation
    sweep_ceiling_fraction: float
    d_safe_m: float
    waypoint_coverage_fraction: float | None = None
    waypoint_evaluation: Evaluation | None = None
    flown_evaluation: Evaluation | None = None
    timeline: Timeline | None = None
    flown_timeline: Timeline | None = None
    planner_coverage_fraction: float | None = None
    extra: dict[str, object] = field(default_factory=dict)

    @property
    def coverage_fraction(self) -> float:
        return self.evaluation.coverage_fraction

    def to_dict(self) -> dict[str, object]:
        """A JSON-ready dict (fractions 0..1, metres, seconds; None for what is not known)."""

        def ev(e: Evaluation | None) -> dict[str, object] | None:
            if e is None:
                return None
            return {"coverage_fraction": e.coverage_fraction, "covered_area_m2": e.covered_area_m2,
                    "per_vehicle_fraction": e.per_vehicle_fraction, "min_separation_m": _finite(e.min_separation_m),
                    "no_fly_intrusion_m": e.no_fly_intrusion_m, "all_ok": e.all_ok,
                    "checks": [{"name": c.name, "ok": c.ok, "margin": _finite(c.margin), "unit": c.unit,
                                "detail": c.detail} for c in e.checks]}

        return {
            "name": self.name, "method": self.method, "status": self.status, "runtime_s": self.runtime_s,
            "coverage_fraction": self.coverage_fraction,
            "waypoint_coverage_fraction": self.waypoint_coverage_fraction,
            "flown_coverage_fraction": self.flown_evaluation.coverage_fraction if self.flown_evaluation else None,
            "planner_coverage_fraction": self.planner_coverage_fraction,
            "sweep_ceiling_fraction": self.sweep_ceiling_fraction,
            "fraction_of_ceiling": self.coverage_fraction / self.sweep_ceiling_fraction
            if self.sweep_ceiling_fraction > 0 else None,
            "d_safe_m": self.d_safe_m,
            "vehicles": [{k: (_finite(v) if isinstance(v, float) else v) for k, v in r.__dict__.items()}
                         for r in self.rows],
            "planned": ev(self.evaluation), "waypoint_path": ev(self.waypoint_evaluation),
            "flown": ev(self.flown_evaluation),
        }


def _finite(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else v


def _exit_error(problem: Problem, tr: Trajectory) -> tuple[float, float, bool]:
    x = problem.vehicle(tr.vehicle).exit
    d = math.hypot(float(tr.x_m[-1]) - x.x_m, float(tr.y_m[-1]) - x.y_m)
    dt = tr.end_t_s - x.t_s
    return d, dt, d <= x.distance_tolerance_m + 1e-6 and abs(dt) <= x.time_tolerance_s + 1e-6


def _unique_fractions(problem: Problem, trajectories: Sequence[Trajectory]) -> dict[str, float]:
    """Per vehicle, the fraction of Ω that it alone sees (its swath minus every other vehicle's)."""
    seen = {tr.vehicle: swath(tr, problem.vehicle(tr.vehicle).footprint_radius_m).intersection(problem.area)
            for tr in trajectories}
    out = {}
    for name, g in seen.items():
        others = [h for k, h in seen.items() if k != name]
        only = g.difference(unary_union(others)) if others else g
        out[name] = float(only.area) / problem.area_m2
    return out


def _timeline(problem: Problem, trajectories: Sequence[Trajectory], n_points: int) -> Timeline:
    t, fleet, per = coverage_timeline(problem, trajectories, n_points=n_points)
    return Timeline(t, fleet, per)


def summarise(inp: ReportInput, *, timeline_points: int = 48, progress: object = None) -> Summary:
    """Evaluate the planned trajectories, the mission waypoint paths and the flown tracks exactly.

    ``progress`` (optional) is called with a short text before each expensive step.
    """
    say = progress if callable(progress) else (lambda _msg: None)
    p = inp.problem
    say("evaluating the planned trajectories")
    ev = evaluate(p, inp.plan.trajectories)
    wps = {m.vehicle: waypoint_path(p, m) for m in inp.missions}
    wp_trs = []
    for name, w in wps.items():
        try:
            v = p.vehicle(name)
        except KeyError:
            continue
        tr = w.as_trajectory(v.speed_m_s, start_t_s=v.entry.t_s)
        if tr is not None:
            wp_trs.append(tr)
    wp_ev = None
    wp_cov: dict[str, float] = {}
    if wp_trs:
        say("evaluating the mission waypoint paths")
        wp_ev = evaluate(p, wp_trs, check_curvature=False, check_entry=False)
        wp_cov = wp_ev.per_vehicle_fraction
    flown_ev = None
    flown = {tr.vehicle: tr for tr in inp.flown}
    if inp.flown:
        say("evaluating the flown tracks")
        flown_ev = evaluate(p, inp.flown, check_curvature=False, check_entry=False)
    unique = _unique_fractions(p, inp.plan.trajectories)
    photos = {m.vehicle: camera_plan_figures(m) for m in inp.missions}
    rows = []
    for tr in inp.plan.trajectories:
        v = p.vehicle(tr.vehicle)
        d, dt, ok = _exit_error(p, tr)
        f = flown.get(tr.vehicle)
        fd = _exit_error(p, f) if f is not None else None
        if f is not None and v.name in inp.flown_exit:
            fd = (*inp.flown_exit[v.name], True)
        rows.append(VehicleRow(
            vehicle=v.name, kind=v.kind.value, sysid=v.sysid,
            waypoints=len(wps[v.name]) if v.name in wps else None,
            path_length_m=tr.length_m, flight_time_s=tr.duration_s, task_s=v.task_s,
            exit_error_m=d, exit_time_error_s=dt, exit_ok=ok,
            coverage_fraction=ev.per_vehicle_fraction.get(v.name, 0.0), unique_fraction=unique.get(v.name),
            waypoint_coverage_fraction=wp_cov.get(v.name),
            flown_length_m=f.length_m if f is not None else None,
            flown_coverage_fraction=flown_ev.per_vehicle_fraction.get(v.name) if flown_ev and f is not None else None,
            flown_exit_error_m=fd[0] if fd else None, flown_exit_time_error_s=fd[1] if fd else None,
            photos=photos[v.name][0] if photos.get(v.name, (0, None))[1] is not None else None,
            gsd_cm_px=v.footprint.gsd_cm_px if isinstance(v.footprint, CameraFootprint) else None,
        ))
    say("computing the coverage timeline")
    tl = _timeline(p, inp.plan.trajectories, timeline_points)
    ftl = None
    if inp.flown:
        say("computing the flown coverage timeline")
        ftl = _timeline(p, inp.flown, timeline_points)
    cells = inp.plan.coverage_fraction
    return Summary(
        name=inp.name, method=inp.plan.method, status=str(inp.plan.status.value), runtime_s=inp.plan.runtime_s,
        rows=tuple(rows), evaluation=ev, sweep_ceiling_fraction=p.sweep_ceiling_fraction, d_safe_m=p.d_safe_m,
        waypoint_coverage_fraction=wp_ev.coverage_fraction if wp_ev else None, waypoint_evaluation=wp_ev,
        flown_evaluation=flown_ev, timeline=tl, flown_timeline=ftl,
        planner_coverage_fraction=float(cells[-1]) if len(cells) else None,
    )


def exact_coverage(problem: Problem, trajectories: Sequence[Trajectory]) -> float:
    """Exact fraction of Ω seen along ``trajectories`` (a re-export for tools and tests)."""
    return coverage_fraction(problem, trajectories)
