"""Re-planning from the live state: the existing planner on a Problem whose vehicles start where they are.

:func:`replan_fleet` builds that Problem (each surviving vehicle's entry pose and time = its live state, lost
vehicles removed, no-fly zones that appeared added), passes the ground already seen by the flown tracks as
covered (the mechanism of ``tic3 plan --covered-from``), runs :func:`tic3_mav.plan.plan` inside the re-plan
budget, checks every hard constraint of the candidate (no-fly incl. the new zones, same-altitude separation,
exits within α_d/α_t, on the trajectories and on the waypoint paths the vehicles would fly) and compares the
predicted coverage with keeping the current missions. It returns a :class:`ReplanOutcome`; sending is the
controller's job. No I/O. Frame: the scenario's local metres; times: mission seconds.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

from shapely.geometry.base import BaseGeometry

from tic3_mav.errors import Tic3Error
from tic3_mav.evaluate import covered_geometry, evaluate
from tic3_mav.mission import Mission
from tic3_mav.problem import NoFlyZone, Pose, Problem
from tic3_mav.trajectory import Plan, Trajectory


@dataclass(frozen=True)
class StartState:
    """Where a vehicle will be when its new mission takes over (local metres, radians, mission seconds)."""

    x_m: float
    y_m: float
    heading_rad: float
    t_s: float


@dataclass(frozen=True)
class ReplanOutcome:
    """One re-plan: ``accepted`` with the new missions, or why the current missions stay."""

    accepted: bool
    reason: str
    vehicles: tuple[str, ...]
    coverage_before: float | None
    coverage_after: float | None
    wall_s: float
    budget_s: float
    missions: Mapping[str, Mission] = field(default_factory=dict)
    trajectories: Mapping[str, Trajectory] = field(default_factory=dict)
    failed_checks: tuple[str, ...] = ()


def remaining(tr: Trajectory, t_s: float) -> Trajectory | None:
    """The part of ``tr`` from ``t_s`` on (None when it ended before)."""
    keep = tr.t_s >= t_s - 1e-9
    if keep.sum() < 2:
        return None
    return Trajectory(tr.vehicle, tr.t_s[keep], tr.x_m[keep], tr.y_m[keep], tr.heading_rad[keep],
                      tr.curvature_1_m[keep])


def replan_problem(problem: Problem, starts: Mapping[str, StartState], *, new_zones: Sequence[NoFlyZone] = ()
                   ) -> Problem:
    """``problem`` with only the vehicles of ``starts``, each entering at its start state (airborne: it is
    flying), and ``new_zones`` added to the no-fly zones."""
    vehicles = []
    for v in problem.vehicles:
        s = starts.get(v.name)
        if s is None:
            continue
        vehicles.append(replace(v, entry=Pose(s.x_m, s.y_m, s.heading_rad, s.t_s), launch="airborne"))
    known = {z.name for z in problem.no_fly}
    zones = (*problem.no_fly, *(z for z in new_zones if z.name not in known))
    return replace(problem, vehicles=tuple(vehicles), no_fly=zones)


def replan_fleet(problem: Problem, starts: Mapping[str, StartState], *, seen: BaseGeometry,
                 current: Mapping[str, Trajectory], fixed: Sequence[Trajectory] = (),
                 new_zones: Sequence[NoFlyZone] = (), budget_s: float, missions: Mapping[str, Mission],
                 must_change: bool = False, min_gain: float = 1e-4, planner_share: float = 0.6,
                 work_s: float | None = None) -> ReplanOutcome:
    """Re-plan the vehicles of ``starts`` (see the module docstring).

    ``seen``: ground already seen (local metres); ``current``: each re-planned vehicle's current planned
    trajectory (for the predicted coverage of keeping it); ``fixed``: the rest of the vehicles not re-planned
    (their remaining planned paths count as seen ahead); ``missions``: each vehicle's current mission (firmware,
    sysid, home). ``must_change``: the current missions break a hard constraint (a new no-fly zone across a
    path), so any feasible plan is better; otherwise the new plan must add at least ``min_gain`` of Ω's
    predicted coverage. The planner gets ``planner_share`` of the budget; the checks and missions the rest.
    ``work_s``: plan with a fixed amount of work instead (:func:`tic3_mav.plan.plan`'s ``work_s``: the same plan
    on any machine under any load; the wall time is still measured against ``budget_s``).
    """
    from tic3_mav.export.bundle import prepare_export
    from tic3_mav.plan import plan

    t0 = time.monotonic()
    names = tuple(sorted(starts))
    p2 = replan_problem(problem, starts, new_zones=new_zones)
    ahead = covered_geometry(problem, list(fixed), already_covered=seen) if fixed else seen
    keep = [r for n in names if (r := remaining(current[n], starts[n].t_s)) is not None] if current else []
    before = float(covered_geometry(problem, keep, already_covered=ahead).area) / problem.area_m2

    def kept(reason: str, *, after: float | None = None, failed: tuple[str, ...] = ()) -> ReplanOutcome:
        return ReplanOutcome(False, reason, names, before, after, time.monotonic() - t0, budget_s, failed_checks=failed)

    if not p2.vehicles:
        return kept("no vehicle left to re-plan")
    try:
        if work_s is not None:
            new_plan: Plan = plan(p2, work_s=work_s, covered=ahead)
        else:
            new_plan = plan(p2, time_limit_s=max(0.5, planner_share * budget_s), covered=ahead)
    except (Tic3Error, ValueError) as e:
        return kept(f"the planner found no plan: {e}")
    ev = evaluate(p2, new_plan.trajectories)
    bad = tuple(f"{c.name}: {c.detail}" for c in ev.checks if not c.ok)
    if bad:
        return kept("no feasible plan within the budget (the candidate breaks " + "; ".join(bad) + ")", failed=bad)
    fw = {missions[n].firmware for n in names}
    try:
        export = prepare_export(p2, new_plan, ev, firmware=fw.pop() if len(fw) == 1 else None)
    except (Tic3Error, ValueError) as e:
        return kept(f"the new plan could not be turned into missions: {e}")
    wp_bad = tuple(f"waypoints {c.name}: {c.detail}" for c in export.waypoint_evaluation.checks
                   if not c.ok and c.name in ("no_fly", "separation"))
    if wp_bad:
        return kept("the new waypoint paths break " + "; ".join(wp_bad), failed=wp_bad)
    after = float(covered_geometry(problem, list(new_plan.trajectories), already_covered=ahead).area) / problem.area_m2
    if not must_change and after < before + min_gain:
        return kept(f"no gain: predicted coverage {100 * after:.2f} % vs {100 * before:.2f} % keeping the missions",
                    after=after)
    out_missions = {}
    for ve in export.vehicles:
        old = missions[ve.vehicle.name]
        out_missions[ve.vehicle.name] = in_flight_mission(ve.mission, old)
    trajs = {tr.vehicle: tr for tr in new_plan.trajectories}
    return ReplanOutcome(True, "accepted", names, before, after, time.monotonic() - t0, budget_s,
                         missions=out_missions, trajectories=trajs)


def in_flight_mission(new: Mission, old: Mission) -> Mission:
    """``new`` as a replacement for the flying ``old``: same vehicle identity and home (ArduPilot's seq 0 is the
    vehicle's home, which an in-flight upload must not move), no item marked current but the first new leg, and
    the new plan's geofence (its envelope grown around the new paths, pop-up zones as exclusions)."""
    items = list(new.items)
    if old.firmware == "ardupilot" and items and old.items:
        h = old.items[0]
        items[0] = replace(items[0], x=h.x, y=h.y, z=h.z, frame=h.frame)
    first = takeover_seq(replace(new, items=tuple(items)))
    items = [replace(it, current=int(it.seq == first)) for it in items]
    return replace(new, items=tuple(items), sysid=old.sysid, home_lat_deg=old.home_lat_deg,
                   home_lon_deg=old.home_lon_deg, home_alt_amsl_m=old.home_alt_amsl_m, rally=old.rally)


def takeover_seq(m: Mission) -> int:
    """The item a flying vehicle continues at in its new mission: the one after the first positional item (that
    one is the start state itself, where the vehicle already is)."""
    start = 1 if m.firmware == "ardupilot" else 0
    for it in m.items[start:]:
        if it.x or it.y:
            return min(it.seq + 1, len(m.items) - 1)
    return start


def off_track_m(tr: Trajectory, x_m: float, y_m: float, t_s: float, *, window_s: float = 600.0) -> float:
    """Distance from (x, y) to the planned path near time ``t_s`` (the samples within ±``window_s``)."""
    import numpy as np

    keep = np.abs(tr.t_s - t_s) <= window_s
    if keep.sum() < 2:
        keep = np.ones(len(tr.t_s), bool)
    xs, ys = tr.x_m[keep], tr.y_m[keep]
    ax, ay, bx, by = xs[:-1], ys[:-1], xs[1:], ys[1:]
    dx, dy = bx - ax, by - ay
    L2 = np.maximum(dx * dx + dy * dy, 1e-12)
    u = np.clip(((x_m - ax) * dx + (y_m - ay) * dy) / L2, 0.0, 1.0)
    return float(np.min(np.hypot(ax + u * dx - x_m, ay + u * dy - y_m))) if len(ax) else math.inf
