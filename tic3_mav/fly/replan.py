"""Re-planning from the live state: the existing planner on a Problem whose vehicles start where they are.

:func:`replan_fleet` builds that Problem (each surviving vehicle's entry pose and time = its live state, lost
vehicles removed, no-fly zones that appeared added), passes the ground already seen by the flown tracks as
covered (the mechanism of ``tic3 plan --covered-from``), runs :func:`tic3_mav.plan.plan` inside the re-plan
budget, checks every hard constraint of the candidate (no-fly incl. the new zones, same-altitude separation,
exits within α_d/α_t, on the trajectories and on the waypoint paths the vehicles would fly) and compares the
predicted coverage with keeping the current missions. It returns a :class:`ReplanOutcome`; sending is the
controller's job. No I/O. Frame: the scenario's local metres; times: mission seconds.

The wall-time budget is kept two ways: the planner gets a time budget (:class:`tic3_mav.plan.Budget`, started
when the re-plan starts) that leaves ``reserve_s`` for the checks and the missions after it, and
:func:`replan_within` runs the whole re-plan in a child process that is ended when the budget is over (the
current missions then stay: "no plan within the budget"). :func:`warm_up_planner` loads the planner and its
compiled kernels once, before the flight, so no re-plan pays for imports or numba's compilation.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing as mp
import os
import signal
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from shapely.geometry.base import BaseGeometry

from tic3_mav.errors import Tic3Error
from tic3_mav.evaluate import covered_geometry, evaluate
from tic3_mav.mission import MAV_CMD_DO_CHANGE_SPEED, Mission
from tic3_mav.problem import NoFlyZone, Pose, Problem, Vehicle, VehicleKind
from tic3_mav.trajectory import Plan, Trajectory

#: Whether a re-plan's layout search starts half its fresh runs from the current plans' remaining routes (9713a79)
#: instead of the lawnmower start. Off: the uav2-lost re-plan of out/paper (88.83 %, t = 3000 s, deterministic
#: work) won back 43.3 / 43.5 / 41.6 % of uav2's share with it and 44.0 / 46.9 / 44.3 % without (work 5, work 30,
#: work 5 after b23f071): the warm runs ended lowest every time; the bench plan lost 1.1 points with it (40.3 vs
#: 41.4 %), the 88.03 % plan of the last session gained 3.9 (47.4 vs 43.5 %).
WARM_START = False


@dataclass(frozen=True)
class StartState:
    """Where a vehicle will be when its new mission takes over (local metres, radians, mission seconds)."""

    x_m: float
    y_m: float
    heading_rad: float
    t_s: float
    speed_m_s: float | None = None
    """The ground speed to plan it with (what it can really fly, learned in flight); None: its planned speed."""
    commanded_m_s: float | None = None
    """The speed its new mission commands to fly ``speed_m_s`` (inside its band); None: ``speed_m_s``."""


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
    phases_s: Mapping[str, float] = field(default_factory=dict)
    """Wall seconds of each part: ``setup`` (the problem, the coverage of keeping), ``plan`` (the planner),
    ``check`` (the candidate's evaluation), ``missions`` (waypoints, missions, their checks), ``compare``."""
    planner_budget: Mapping[str, Any] = field(default_factory=dict)
    """What the planner was given: ``mode`` "time" / "work", ``sizing_s``."""

    @property
    def within_budget(self) -> bool:
        """The re-plan (planning, checks, missions) took no longer than its wall-time budget."""
        return self.wall_s <= self.budget_s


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
    flying) at the speed it can fly, and ``new_zones`` added to the no-fly zones."""
    vehicles = []
    for v in problem.vehicles:
        s = starts.get(v.name)
        if s is None:
            continue
        speed = v.speed_m_s if s.speed_m_s is None else float(s.speed_m_s)
        # the band stays the vehicle's (the default one is relative to the speed)
        vehicles.append(replace(v, entry=Pose(s.x_m, s.y_m, s.heading_rad, s.t_s), launch="airborne",
                                speed_m_s=speed, speed_range_m_s=v.speed_band_m_s,
                                turn_radius_m=turn_radius_at_m(v, speed)))
    known = {z.name for z in problem.no_fly}
    zones = (*problem.no_fly, *(z for z in new_zones if z.name not in known))
    return replace(problem, vehicles=tuple(vehicles), no_fly=zones)


def turn_radius_at_m(v: Vehicle, speed_m_s: float) -> float:
    """The minimum turn radius (m) vehicle ``v`` can fly at ``speed_m_s``: a fixed wing's is bank-limited
    (r = v² / (g·tan φ), ArduPlane's ROLL_LIMIT_DEG), so the scenario's ``turn_radius_m`` at ``v.speed_m_s``
    grows with the square of the speed above it (a re-plan at the top of the band, 1.15x, turns 1.32x wider) and
    is kept below it; multirotors and surface vessels keep theirs."""
    if v.kind is not VehicleKind.FIXED_WING or speed_m_s <= v.speed_m_s:
        return v.turn_radius_m
    return v.turn_radius_m * (speed_m_s / v.speed_m_s) ** 2


def replan_fleet(problem: Problem, starts: Mapping[str, StartState], *, seen: BaseGeometry,
                 current: Mapping[str, Trajectory], fixed: Sequence[Trajectory] = (),
                 new_zones: Sequence[NoFlyZone] = (), budget_s: float, missions: Mapping[str, Mission],
                 fixed_tracks: Sequence[Trajectory] = (),
                 must_change: bool = False, min_gain: float = 1e-4, reserve_s: float | None = None,
                 planner_overrun: float = 1.0, work_s: float | None = None, started_s: float | None = None,
                 warm_start: bool = WARM_START) -> ReplanOutcome:
    """Re-plan the vehicles of ``starts`` (see the module docstring).

    ``seen``: ground already seen (local metres); ``current``: each re-planned vehicle's current planned
    trajectory (for the predicted coverage of keeping it); ``fixed``: the rest of the vehicles not re-planned
    (their remaining planned paths count as seen ahead); ``fixed_tracks``: where those vehicles are predicted
    to fly from their live state (their routes, holds and flight models: what the candidate must keep d_safe
    from, with ``fixed``); ``missions``: each vehicle's current mission (firmware, sysid, home).
    ``must_change``: the current missions break a hard constraint (a new no-fly zone across a
    path), so any feasible plan is better; otherwise the new plan must add at least ``min_gain`` of Ω's
    predicted coverage. The planner gets a time budget of what is left of ``budget_s`` (counted from
    ``started_s``, a ``time.time()``, default now) after ``reserve_s`` (default a quarter of the budget) for
    the checks and the missions, divided by ``planner_overrun`` (how much longer than its time budget the
    planner ran at the last re-plans on this machine). ``work_s``: plan with a fixed amount of work instead
    (:func:`tic3_mav.plan.plan`'s ``work_s``: the same plan on any machine under any load); the wall time is
    still measured against ``budget_s`` (and bounded by :func:`replan_within`). ``warm_start``: half of the
    layout's fresh runs start from the current plans' remaining routes (:data:`WARM_START`).
    """
    from tic3_mav.export.bundle import prepare_export
    from tic3_mav.plan import Budget, plan
    from tic3_mav.plan.layout.rounds import guide_points

    t_start = time.time() if started_s is None else float(started_s)
    t0 = time.monotonic() - (time.time() - t_start)
    phases: dict[str, float] = {}
    mark = [time.monotonic()]

    def lap(name: str) -> None:
        now = time.monotonic()
        phases[name] = round(phases.get(name, 0.0) + now - mark[0], 3)
        mark[0] = now

    names = tuple(sorted(starts))
    p2 = replan_problem(problem, starts, new_zones=new_zones)
    ahead = covered_geometry(problem, list(fixed), already_covered=seen) if fixed else seen
    keep = [r for n in names if (r := remaining(current[n], starts[n].t_s)) is not None] if current else []
    before = float(covered_geometry(problem, keep, already_covered=ahead).area) / problem.area_m2
    lap("setup")
    given: dict[str, Any] = {}

    def kept(reason: str, *, after: float | None = None, failed: tuple[str, ...] = ()) -> ReplanOutcome:
        lap("compare")
        return ReplanOutcome(False, reason, names, before, after, time.monotonic() - t0, budget_s,
                             failed_checks=failed, phases_s=dict(phases), planner_budget=given)

    if not p2.vehicles:
        return kept("no vehicle left to re-plan")
    reserve = 0.25 * budget_s if reserve_s is None else max(0.0, float(reserve_s))
    try:
        if work_s is not None:
            budget = Budget.from_limits(time_limit_s=1.0, work_s=work_s)
        else:
            planner_s = (budget_s - (time.time() - t_start) - reserve) / max(1.0, planner_overrun)
            if planner_s < 0.2:
                return kept(f"no plan within the budget: {budget_s:g} s leave no time to plan after "
                            f"{time.time() - t_start:.1f} s of setup and {reserve:.1f} s kept for the checks")
            budget = Budget.from_limits(time_limit_s=planner_s)
        given.update({"mode": budget.mode, "sizing_s": round(budget.sizing_s, 3)})
        # optionally the layout search also starts from the current plans' remaining routes (warm): what they got
        # right stays, and the annealing re-allots the ground the change freed (a lost vehicle's) from there
        warm = guide_points(p2, keep) if keep and warm_start else None
        new_plan: Plan = plan(p2, budget=budget, covered=ahead, start_routes=warm)
    except (Tic3Error, ValueError) as e:
        lap("plan")
        return kept(f"the planner found no plan: {e}")
    lap("plan")
    ev = evaluate(p2, new_plan.trajectories)
    lap("check")
    bad = tuple(f"{c.name}: {c.detail}" for c in ev.checks if not c.ok)
    if bad:
        return kept("no feasible plan within the budget (the candidate breaks " + "; ".join(bad) + ")", failed=bad)
    others = [*fixed, *fixed_tracks]
    bad = separation_from_fixed(problem, new_plan.trajectories, others)
    if bad:
        return kept("the candidate breaks separation from a vehicle not re-planned (" + "; ".join(bad) + ")",
                    failed=bad)
    fw = {missions[n].firmware for n in names}
    try:
        export = prepare_export(p2, new_plan, ev, firmware=fw.pop() if len(fw) == 1 else None)
    except (Tic3Error, ValueError) as e:
        lap("missions")
        return kept(f"the new plan could not be turned into missions: {e}")
    lap("missions")
    wp_bad = tuple(f"waypoints {c.name}: {c.detail}" for c in export.waypoint_evaluation.checks
                   if not c.ok and c.name in ("no_fly", "separation"))
    wp_bad += tuple(f"flown track {c.detail()}" for c in export.flown if not c.ok)
    wp_bad += tuple(f"waypoints {b}" for b in separation_from_fixed(
        problem, [ve.waypoints.as_trajectory() for ve in export.vehicles], others))
    if wp_bad:
        return kept("the new waypoint paths break " + "; ".join(wp_bad), failed=wp_bad)
    after = float(covered_geometry(problem, list(new_plan.trajectories), already_covered=ahead).area) / problem.area_m2
    if not must_change and after < before + min_gain:
        return kept(f"no gain: predicted coverage {100 * after:.2f} % vs {100 * before:.2f} % keeping the missions",
                    after=after)
    out_missions = {}
    for ve in export.vehicles:
        old = missions[ve.vehicle.name]
        st = starts[ve.vehicle.name]
        out_missions[ve.vehicle.name] = in_flight_mission(ve.mission, old, commanded_m_s=st.commanded_m_s)
    trajs = {tr.vehicle: tr for tr in new_plan.trajectories}
    lap("compare")
    return ReplanOutcome(True, "accepted", names, before, after, time.monotonic() - t0, budget_s,
                         missions=out_missions, trajectories=trajs, phases_s=dict(phases), planner_budget=given)


def reach_region(v: Vehicle, start: StartState) -> BaseGeometry:
    """The ground ``v`` can still see from ``start``: any path it can fly to within α_d of its exit by the exit
    time + α_t, at the top of its speed band, stays inside the ellipse |p − start| + |p − exit| ≤ that length
    + α_d; grown by its footprint radius (local metres)."""
    from shapely import affinity
    from shapely.geometry import Point

    ex = v.exit
    length = v.speed_band_m_s[1] * max(0.0, ex.t_s + ex.time_tolerance_s - start.t_s) + ex.distance_tolerance_m
    c = 0.5 * math.hypot(ex.x_m - start.x_m, ex.y_m - start.y_m)
    a = max(0.5 * length, c)
    b = math.sqrt(max(a * a - c * c, 0.0))
    ell = affinity.scale(Point(0.0, 0.0).buffer(1.0, quad_segs=32), max(a, 1e-3), max(b, 1e-3))
    ell = affinity.rotate(ell, math.atan2(ex.y_m - start.y_m, ex.x_m - start.x_m), origin=(0, 0), use_radians=True)
    ell = affinity.translate(ell, 0.5 * (start.x_m + ex.x_m), 0.5 * (start.y_m + ex.y_m))
    return ell.buffer(v.footprint_radius_m, quad_segs=16)


def choose_replanned(problem: Problem, starts: Mapping[str, StartState], t_s: float, *, about: Sequence[str],
                     lost: Sequence[str], planned: Mapping[str, Trajectory], seen: BaseGeometry,
                     min_share: float = 0.05) -> tuple[tuple[str, ...], str]:
    """Which of the vehicles of ``starts`` a re-plan changes, and why: the ones the triggers are ``about``
    (off track, late or early, crossing a new zone), every vehicle that can reach (:func:`reach_region`, at
    least ``min_share`` of it) the ground a ``lost`` vehicle's plan had still to see and no one else's plan
    sees, and with those every vehicle at the altitude of one of them (re-allotting ground is a joint plan,
    and the planner keeps separation among the vehicles it plans). The others keep their paths; the
    candidate is checked against them (:func:`separation_from_fixed`).
    Without a planned trajectory to judge by, every vehicle. ``t_s``: the mission time of the re-plan."""
    chosen = {n for n in about if n in starts}
    joint: set[str] = set()
    why = []
    for name in lost:
        tr = planned.get(name)
        if tr is None or any(planned.get(n) is None for n in starts):
            return tuple(sorted(starts)), "every vehicle (no plan to judge the lost ground by)"
        rest = remaining(tr, t_s)
        if rest is None:
            continue
        others = [r for n, t in planned.items() if n != name and n not in lost and (r := remaining(t, t_s)) is not None]
        ahead = covered_geometry(problem, others, already_covered=seen)
        unseen = covered_geometry(problem, [rest]).difference(ahead)
        if unseen.area <= 1e-6 * problem.area_m2:
            continue
        reach = [n for n in sorted(starts)
                 if reach_region(problem.vehicle(n), starts[n]).intersection(unseen).area >= min_share * unseen.area]
        joint.update(reach)
        why.append(f"{', '.join(reach) or 'no one'} can reach {name}'s unseen ground "
                   f"({100 * unseen.area / problem.area_m2:.1f} % of Ω)")
    alt = {problem.vehicle(n).altitude_m for n in joint}
    chosen |= joint | {n for n in starts if any(abs(problem.vehicle(n).altitude_m - a) < 1e-6 for a in alt)}
    return tuple(sorted(chosen)), "; ".join(why)


def separation_from_fixed(problem: Problem, new: Sequence[Trajectory], fixed: Sequence[Trajectory], *,
                          dt_s: float = 1.0) -> tuple[str, ...]:
    """Where the new trajectories come closer than d_safe to a same-altitude vehicle that keeps its path
    (``fixed``, its remaining planned path), sampled every ``dt_s`` over their common time."""
    import numpy as np

    out = []
    d_safe = problem.d_safe_m
    for a in new:
        va = problem.vehicle(a.vehicle)
        for b in fixed:
            vb = problem.vehicle(b.vehicle)
            if b.vehicle == a.vehicle or abs(va.altitude_m - vb.altitude_m) > 1e-6:
                continue
            lo, hi = max(a.t_s[0], b.t_s[0]), min(a.t_s[-1], b.t_s[-1])
            if hi <= lo:
                continue
            t = np.arange(lo, hi + dt_s, dt_s)
            d = np.hypot(np.interp(t, a.t_s, a.x_m) - np.interp(t, b.t_s, b.x_m),
                         np.interp(t, a.t_s, a.y_m) - np.interp(t, b.t_s, b.y_m))
            k = int(np.argmin(d))
            if d[k] < d_safe:
                out.append(f"{a.vehicle}/{b.vehicle} {d[k]:,.0f} m vs d_safe {d_safe:,.0f} m at t = {t[k]:.0f} s")
    return tuple(out)


def warm_up_planner(problem: Problem) -> float:
    """Load the planner, the exporter and the layout stage's compiled kernels in this process (numba compiles
    or loads them at their first call; worker processes forked later inherit them), by planning ``problem``
    with the smallest work in this process. Returns the wall seconds it took; errors are the planner's
    business at the first real re-plan."""
    from tic3_mav.export.bundle import prepare_export  # noqa: F401  (the import is the warm-up)
    from tic3_mav.plan import plan

    t0 = time.monotonic()
    quick = problem.with_planner(workers=1)
    with contextlib.suppress(Tic3Error, ValueError):
        plan(quick, work_s=0.2)
    return time.monotonic() - t0


def replan_within(budget_s: float, compute: Callable[..., ReplanOutcome], /, *,
                  while_waiting: Callable[[float], object] | None = None, **kwargs: Any) -> ReplanOutcome:
    """``compute(**kwargs)`` (:func:`replan_fleet`), ended when ``budget_s`` of wall time are over.

    It runs in a forked child process in its own process group (the planner's worker processes go with it),
    which is killed at the deadline: then the outcome is "no plan within the budget" and the current missions
    stay. ``while_waiting(s)`` is called while waiting (``tic3 fly`` keeps reading telemetry: it must return
    within about ``s`` seconds). Without ``fork`` (Windows) it runs in this process, bounded only by the
    planner's own clock.
    """
    t0 = time.monotonic()
    started_s = time.time()
    stop_s = budget_s - min(0.3, 0.1 * budget_s)  # ending and reaping the child takes a moment (more under load)
    if "fork" not in mp.get_all_start_methods():
        return compute(started_s=started_s, **kwargs)
    ctx = mp.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)
    child = ctx.Process(target=_child, args=(send, compute, {**kwargs, "started_s": started_s}), daemon=False)
    child.start()
    send.close()
    pid = child.pid
    assert pid is not None  # started
    with contextlib.suppress(OSError):
        os.setpgid(pid, pid)  # also done by the child: whichever runs first
    got: Any = None
    try:
        while True:
            left = stop_s - (time.monotonic() - t0)
            if left <= 0:
                break
            if while_waiting is None:
                if recv.poll(left):
                    break
            else:
                if recv.poll(min(left, 0.05)):
                    break
                while_waiting(0.05)
        if recv.poll(0):
            try:
                got = recv.recv()
            except (EOFError, OSError):
                got = ("error", "the re-plan process ended without a result")
    finally:
        if child.is_alive() and got is None:
            with contextlib.suppress(OSError):
                os.killpg(pid, signal.SIGKILL)
        child.join(5.0)
        if child.is_alive():  # its own group was not made yet: the child alone
            child.kill()
            child.join()
        recv.close()
    wall = time.monotonic() - t0
    names = tuple(sorted(kwargs.get("starts", {})))
    if got is not None and got[0] == "ok":
        out: ReplanOutcome = got[1]
        return replace(out, wall_s=wall)
    reason = (f"the re-plan failed: {got[1]}" if got is not None else
              f"no plan within the budget: the re-plan was stopped after {wall:.1f} s (budget {budget_s:g} s)")
    return ReplanOutcome(False, reason, names, None, None, wall, budget_s)


def _child(send: Any, compute: Callable[..., ReplanOutcome], kwargs: dict[str, Any]) -> None:
    with contextlib.suppress(OSError):
        os.setpgid(0, 0)
    try:
        out = compute(**kwargs)
        send.send(("ok", out))
    except BaseException as e:  # reported to the parent, which keeps the current missions
        send.send(("error", f"{type(e).__name__}: {e}"))
    finally:
        send.close()


def in_flight_mission(new: Mission, old: Mission, *, commanded_m_s: float | None = None) -> Mission:
    """``new`` as a replacement for the flying ``old``: same vehicle identity and home (ArduPilot's seq 0 is the
    vehicle's home, which an in-flight upload must not move), no item marked current but the first new leg, and
    the new plan's geofence (its envelope grown around the new paths, pop-up zones as exclusions).
    ``commanded_m_s``: the speed its DO_CHANGE_SPEED items command (the plan's speed is what it flies over the
    ground; a vehicle flying slow or fast is commanded what brings it there)."""
    items = list(new.items)
    if commanded_m_s is not None:
        items = [replace(it, param2=float(commanded_m_s)) if it.command == MAV_CMD_DO_CHANGE_SPEED and it.param2 > 0
                 else it for it in items]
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
