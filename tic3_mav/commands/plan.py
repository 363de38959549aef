"""``tic3 plan SCENARIO --out DIR``: plan, evaluate exactly, turn into missions and write the plan folder.

Writes DIR/<vehicle>.plan, DIR/<vehicle>.waypoints, DIR/plan.geojson, DIR/summary.json, DIR/plan.json,
DIR/scenario.toml and DIR/plan.mcap. Prints coverage (trajectory and waypoint path, exact), runtime, the
constraint checks and a per-vehicle table; ``--json`` prints summary.json's content on stdout instead.
Exit 0 when every hard constraint holds, 1 when one fails (the files are written either way), 2 on bad
input.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from tic3_mav.checks import MAX_QUANTITY_SI, number_arg
from tic3_mav.commands import add_output_flags
from tic3_mav.errors import ExportError, PlanningError, ScenarioError
from tic3_mav.evaluate import Evaluation, covered_geometry, evaluate
from tic3_mav.export.bundle import PlanExport, prepare_export
from tic3_mav.export.folder import (
    PlanFolder,
    check_out_dir,
    check_referenced_files,
    read_plan_folder,
    write_plan_folder,
)
from tic3_mav.geo import LocalFrame
from tic3_mav.mission import launch_t_s
from tic3_mav.scenario import Scenario, load_scenario
from tic3_mav.trajectory import PlanStatus


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plan", help="plan a scenario and write its missions (QGC .plan, .waypoints, GeoJSON, MCAP)",
        description="Plan cooperative coverage for a scenario, evaluate it exactly, turn the trajectories into "
        "MAVLink missions and write the plan folder DIR: <vehicle>.plan (QGroundControl), <vehicle>.waypoints "
        "(Mission Planner), plan.geojson, summary.json, plan.json, scenario.toml and plan.mcap (Foxglove). "
        "Exits 1 when a hard constraint fails (files are still written), 2 on bad input.")
    p.add_argument("scenario", help="scenario file (TOML, see docs/scenario.md)")
    p.add_argument("--out", "-o", required=True, metavar="DIR", help="plan folder to write")
    p.add_argument("--vehicles", metavar="A,B", help="plan only these vehicles (comma-separated names)")
    p.add_argument("--covered-from", metavar="DIR",
                   help="a previous plan folder whose coverage counts as already seen")
    p.add_argument("--method", choices=("tic3", "tic3-paper", "lawnmower"), help="planner (default: the scenario's)")
    p.add_argument("--time-limit", type=float, metavar="S",
                   help="wall-clock budget of this command in seconds: the planner gets what is left after the "
                        "start-up and a reserve for measuring and writing the plan folder")
    p.add_argument("--work", type=float, metavar="N",
                   help="instead of a time budget, a fixed amount of work: what the planner does in N seconds on "
                        "its cost model's reference machine, never stopped by the clock (bit-identical plans on "
                        "any machine)")
    p.add_argument("--solver", choices=("cbc", "highs"), help="IP solver for tic3 (default: the scenario's)")
    p.add_argument("--seed", type=number_arg(integer=True, lo=0, hi=2**63 - 1), metavar="N",
                   help="random seed (default: the scenario's)")
    p.add_argument("--firmware", choices=("ardupilot", "px4"),
                   help="mission style: ArduPilot (home at seq 0) or PX4 (no home item); default: the scenario's")
    p.add_argument("--tolerance", type=float, metavar="M",
                   help="waypoint cross-track tolerance in metres (default: 2%% of each footprint radius)")
    p.add_argument("--no-mcap", action="store_true", help="do not write DIR/plan.mcap")
    p.add_argument("--force", action="store_true",
                   help="write into DIR even if it exists and is not a tic3 plan folder")
    add_output_flags(p)
    p.set_defaults(func=run)


#: --tolerance ceiling (m): a waypoint cross-track tolerance beyond this is not a tolerance.
MAX_TOLERANCE_M = 100_000.0


def _restrict(scenario: Scenario, names: str | None) -> Scenario:
    if names is None:
        return scenario
    wanted = [n.strip() for n in names.split(",") if n.strip()]
    known = [v.name for v in scenario.problem.vehicles]
    unknown = [n for n in wanted if n not in known]
    if not wanted:
        raise ScenarioError([f"--vehicles {names!r}: no vehicle named (the scenario {scenario.path} has "
                             f"{', '.join(known)})"])
    if unknown:
        raise ScenarioError([f"{scenario.path}: --vehicles: unknown vehicle(s) {', '.join(unknown)}"
                             f" (the scenario has {', '.join(known)})"])
    if len(set(wanted)) != len(wanted):
        raise ScenarioError([f"{scenario.path}: --vehicles: a vehicle is named twice"])
    return replace(scenario, problem=scenario.problem.with_vehicles(wanted))


def _move_frame(geom: BaseGeometry, src: LocalFrame, dst: LocalFrame) -> BaseGeometry:
    """A geometry in ``src``'s local metres expressed in ``dst``'s (through WGS84)."""
    if (src.origin_lat_deg, src.origin_lon_deg) == (dst.origin_lat_deg, dst.origin_lon_deg):
        return geom

    def fn(xy: np.ndarray) -> np.ndarray:
        lat, lon = src.to_wgs84(xy[:, 0], xy[:, 1])
        x, y = dst.to_local(lat, lon)
        return np.column_stack([x, y])

    return shapely.transform(geom, fn)


def covered_from(folder: str, scenario: Scenario) -> BaseGeometry:
    """Ground already seen by a previous plan folder's trajectories, in this scenario's local frame."""
    prev_s, prev_plan = read_plan_folder(folder)
    both = sorted({tr.vehicle for tr in prev_plan.trajectories} & {v.name for v in scenario.problem.vehicles})
    if both:  # the same vehicle cannot fly both plans; most likely --vehicles was forgotten
        print(f"tic3 plan: warning: --covered-from {folder} already plans {', '.join(both)}, which this plan "
              "plans again (restrict it with --vehicles)", file=sys.stderr)
    seen = covered_geometry(prev_s.problem, prev_plan.trajectories)
    return _move_frame(seen, prev_s.frame, scenario.frame)


def _progress_printer(enabled: bool) -> Callable[[int, int, float, float], None] | None:
    if not enabled:
        return None
    t0 = time.monotonic()

    def show(stage: int, n_stages: int, coverage: float, time_left_s: float) -> None:
        left = f", {max(0.0, time_left_s):,.0f} s of budget left" if math.isfinite(time_left_s) else ""
        print(f"\r  stage {stage}/{n_stages}: coverage {100 * coverage:5.1f} %{left}, "
              f"{time.monotonic() - t0:,.0f} s   ", end="", file=sys.stderr, flush=True)

    return show


#: what ``tic3 plan`` keeps back from ``--time-limit`` for its work after planning (missions, plan folder,
#: MCAP; the exact evaluation is the planner's own since 2026-12-25): 0.6 s plus 0.15 s per vehicle, at most
#: 30 % of the limit (paper scenario, 2-core machine: 1.3 s after planning at load ~4 on 2026-12-16 with
#: 0.75 + 0.2/vehicle; the work after planning then took 2.05 s of CPU at load ~9 and takes 1.6 s now: the
#: evaluation is not repeated, plan.mcap computes its coverage timeline once, 2026-12-25)
WRITE_RESERVE_S = 0.6
WRITE_RESERVE_PER_VEHICLE_S = 0.15

#: the start-up (interpreter, imports, scenario, planner modules) of ``tic3 plan`` on a quiet 2-core machine; a
#: slower start-up means a loaded machine, and the writing reserve grows by the same factor (load ~11: the
#: start-up took 1.4 s and the writing 2.9 s)
STARTUP_MODEL_S = 1.0


def planning_budget_s(time_limit_s: float, n_vehicles: int, *, started_s: float) -> float:
    """The planner's share of a command budget of ``time_limit_s`` wall seconds, ``started_s`` of which the
    start-up has used already (imports, scenario): the rest less :data:`WRITE_RESERVE_S` and a per-vehicle
    reserve (times how much slower than :data:`STARTUP_MODEL_S` the start-up was), at most 30 % of the limit,
    never below 60 % of the limit (a budget too short for the start-up still plans)."""
    slow = max(1.0, started_s / STARTUP_MODEL_S)
    reserve = min(0.3 * time_limit_s, slow * (WRITE_RESERVE_S + WRITE_RESERVE_PER_VEHICLE_S * n_vehicles))
    return max(0.6 * time_limit_s, time_limit_s - max(0.0, started_s) - reserve)


def process_age_s() -> float:
    """Wall seconds since this process started (Linux /proc; 0 where that is not available)."""
    try:
        with open("/proc/self/stat") as f:
            start_ticks = float(f.read().rsplit(")", 1)[1].split()[19])
        with open("/proc/uptime") as f:
            uptime_s = float(f.read().split()[0])
        return max(0.0, uptime_s - start_ticks / os.sysconf("SC_CLK_TCK"))
    except (OSError, ValueError, IndexError):
        return 0.0


def run(args: argparse.Namespace) -> int:
    scenario = _restrict(load_scenario(args.scenario), args.vehicles)
    out = Path(args.out)
    check_out_dir(out, force=args.force)  # refuse before spending the planning budget
    check_referenced_files(scenario)
    problem = scenario.problem
    changes: dict[str, Any] = {}
    for key, field in (("method", "method"), ("solver", "solver"), ("seed", "seed")):
        if getattr(args, key) is not None:
            changes[field] = getattr(args, key)
    if args.time_limit is not None:
        if not 0 < args.time_limit <= MAX_QUANTITY_SI["time"]:
            raise ScenarioError([f"--time-limit must be a positive number of seconds, got {args.time_limit}"])
        changes["time_limit_s"] = args.time_limit
    if args.work is not None and not 0 < args.work <= MAX_QUANTITY_SI["time"]:
        raise ScenarioError([f"--work must be a positive number (model seconds), got {args.work}"])
    if args.tolerance is not None and not 0 < args.tolerance <= MAX_TOLERANCE_M:
        raise ScenarioError([f"--tolerance must be a number of metres in (0, {MAX_TOLERANCE_M:g}], "
                             f"got {args.tolerance}"])
    if changes:
        problem = problem.with_planner(**changes)
        scenario = replace(scenario, problem=problem)
    covered = None
    if args.covered_from:
        try:
            covered = covered_from(args.covered_from, scenario)
        except ExportError as e:  # a flag naming a folder that is not a plan folder: bad input, before planning
            raise ScenarioError([f"--covered-from {args.covered_from}: {e}"]) from None

    from tic3_mav.plan import plan as run_planner

    show = not args.quiet and not args.json and sys.stderr.isatty()
    if show:
        budget = (f"work {args.work:g} model s" if args.work is not None
                  else f"budget {problem.planner.budget.time_limit_s:g} s")
        print(f"tic3 plan: {scenario.name}, {len(problem.vehicles)} vehicles, method {problem.planner.method}, "
              f"{budget}", file=sys.stderr)
    t0 = time.perf_counter()
    budget_note: dict[str, Any] = {}
    if args.work is None and args.time_limit is not None:
        # --time-limit is the command's wall time: the planner gets what start-up left, less the writing
        started = time.monotonic() - float(getattr(args, "started_monotonic", time.monotonic()))
        limit = planning_budget_s(args.time_limit, len(problem.vehicles), started_s=started)
        budget_note = {"time_limit_s": args.time_limit, "planning_budget_s": round(limit, 2)}
        problem = problem.with_planner(time_limit_s=limit)
    # the budget: problem.planner.budget.time_limit_s (the scenario's, or from --time-limit above), or --work
    plan = run_planner(problem, covered=covered, progress=_progress_printer(show), work_s=args.work)
    wall_s = time.perf_counter() - t0
    if show:
        print(file=sys.stderr)
    if plan.status == PlanStatus.INFEASIBLE or not plan.trajectories:
        why = plan.diagnostics.reason or "no trajectories"
        raise PlanningError(f"{scenario.path}: the planner found no plan ({why})")

    evaluation = evaluate(problem, plan.trajectories)
    export = prepare_export(problem, plan, evaluation, firmware=args.firmware, tolerance_m=args.tolerance)
    start_ns = (time.time_ns() // 1_000_000_000) * 1_000_000_000
    extra: dict[str, Any] = {"mission_start_unix_ns": start_ns, "planning_wall_s": wall_s, **budget_note}
    if args.covered_from:
        extra["covered_from"] = str(args.covered_from)
        extra["coverage_with_covered_from"] = float(
            covered_geometry(problem, plan.trajectories, already_covered=covered).area) / problem.area_m2
    mapping_ok = True
    if problem.planner.objective == "mapping":
        from tic3_mav.export.mapping import mapping_figures

        figures = mapping_figures(problem, plan, [ve.waypoints for ve in export.vehicles])
        extra["mapping"] = figures.summary()
        mapping_ok = figures.overlap.overlap_met and plan.status == PlanStatus.EXACT
    folder = write_plan_folder(out, scenario, plan, evaluation, export=export, force=True, extra=extra)
    mcap_path = None
    if not args.no_mcap:
        mcap_path = _write_mcap(out / "plan.mcap", scenario, export, evaluation, start_ns)
    layout_path = _write_layout(out / "foxglove_layout.json", scenario) if mcap_path else None

    ok = evaluation.all_ok and export.waypoint_no_fly_ok() and mapping_ok
    if args.json:
        doc = dict(folder.summary)
        doc["ok"] = ok
        doc["files"] = [str(f) for f in folder.files] + [str(f) for f in (mcap_path, layout_path) if f]
        doc["removed"] = [str(f) for f in folder.removed if not f.exists()]
        print(json.dumps(doc, indent=2))
    elif not args.quiet:
        print(report_text(scenario, folder, mcap_path))
        if layout_path:
            print(f"Foxglove: open {mcap_path} and import the layout {layout_path}")
    return 0 if ok else 1


def _write_mcap(path: Path, scenario: Scenario, export: PlanExport, evaluation: Evaluation,
                start_ns: int) -> Path:
    from tic3_mav.log import write_plan_mcap

    try:
        write_plan_mcap(path, scenario=scenario, plan=export.plan, missions=export.missions,
                        evaluation=evaluation, mission_start_unix_ns=start_ns)
    except OSError as e:
        raise ExportError(f"cannot write {path}: {e.strerror or e}") from None
    return path


def _write_layout(path: Path, scenario: Scenario) -> Path | None:
    """DIR/foxglove_layout.json for this scenario's vehicles and map view, the first time only: a layout
    the user has adjusted in that file is never overwritten (delete it to get a fresh one)."""
    from tic3_mav.log import write_foxglove_layout

    if path.exists():
        return path
    try:
        return write_foxglove_layout(path, scenario.problem)
    except OSError as e:
        raise ExportError(f"cannot write {path}: {e.strerror or e}") from None


def report_text(scenario: Scenario, folder: PlanFolder, mcap_path: Path | None) -> str:
    """The human-readable result of ``tic3 plan``."""
    ex = folder.export
    ev, wev = ex.evaluation, ex.waypoint_evaluation
    plan = ex.plan
    lines = [
        f"{scenario.name}: {plan.method} plan, status {plan.status.value}, planner runtime {plan.runtime_s:,.1f} s",
        f"coverage (exact): trajectories {100 * ev.coverage_fraction:.2f} %, waypoint paths "
        f"{100 * wev.coverage_fraction:.2f} % ({ex.coverage_gap_points:+.2f} points lost)",
    ]
    if "coverage_with_covered_from" in folder.summary:
        lines.append(f"coverage with --covered-from: {100 * folder.summary['coverage_with_covered_from']:.2f} %")
    if "mapping" in folder.summary:
        lines += mapping_lines(folder.summary["mapping"])
    lines.append("constraints (planned trajectories):")
    lines += ["  " + c.line() for c in ev.checks]
    wnf = wev.check("no_fly")
    mark = "ok  " if wnf.ok else "FAIL"
    lines.append(f"  {mark} {'no_fly (waypoint legs)':<22} margin {wnf.margin:,.2f} {wnf.unit}  {wnf.detail}")
    airborne = [ve.name for ve in ex.vehicles
                if ve.vehicle.kind.value == "fixed_wing" and ve.vehicle.launch_mode == "airborne"]
    if airborne:
        lines.append(f"note: {', '.join(airborne)} start in the air over their entry at the entry time (launch = "
                     "\"airborne\", the paper's assumption); for a runway start set launch = \"ground\" on the "
                     "vehicle: its mission then takes off and climbs out to reach the entry at that time")
    ground = [(ve.name, launch_t_s(ve.vehicle)) for ve in ex.vehicles if ve.vehicle.launch_mode == "ground"
              and ve.vehicle.kind.value == "fixed_wing"]
    for name, t in ground:
        lines.append(f"launch: {name} takes off at t = {t:,.0f} s to be over its entry on time")
    fs = folder.summary.get("geofence") or {}
    lines += [f"WARNING {w}" for w in folder.summary.get("warnings") or []]
    grown = fs.get("inclusion_beyond_area_m", 0) >= 0.5  # (not the 1e-7° rounding of an unchanged outline)
    if grown or fs.get("holes_fenced", 0) < fs.get("holes", 0):
        msg = "geofence: every no-fly zone excluded"
        if grown:
            msg += (f"; the inclusion polygon reaches up to {_m(fs['inclusion_beyond_area_m'])} beyond the area "
                    "to contain the planned paths")
        if fs.get("holes_fenced", 0) < fs.get("holes", 0):
            msg += (f"; {fs['holes'] - fs['holes_fenced']} of the area's {fs['holes']} holes not fenced "
                    "(a path crosses them)")
        lines.append(msg)
    rows = ex.vehicle_rows()
    cams = any(r["gsd_cm_px"] is not None for r in rows)
    lines.append(f"  {'vehicle':<10} {'type':<10} {'wpts':>5} {'items':>5} {'max dev':>9} {'tol':>8} "
                 f"{'length':>10} {'flight':>10} {'cov traj':>8} {'cov wpts':>8} {'exit err':>14}"
                 + (f" {'photos':>7} {'GSD':>11}" if cams else ""))
    for r in rows:
        e = r["exit_error"]
        cam = ""
        if cams:
            cam = (f" {'-' if r['photos'] is None else format(r['photos'], ','):>7} "
                   f"{'-' if r['gsd_cm_px'] is None else format(r['gsd_cm_px'], '.2f') + ' cm/px':>11}")
        lines.append(
            f"  {r['vehicle']:<10} {r['type']:<10} {r['waypoints']:>5} {r['mission_items']:>5} "
            f"{_m(r['max_deviation_m']):>9} {_m(r['tolerance_m']):>8} {_m(r['trajectory_length_m']):>10} "
            f"{r['flight_time_s'] / 60:>6.1f} min {100 * (r['coverage_trajectory'] or 0):>7.2f}% "
            f"{100 * (r['coverage_waypoints'] or 0):>7.2f}% {_m(e['trajectory_distance_m']):>7}/"
            f"{signed_s(e['trajectory_time_s'])} s" + cam)
    wide = [r["vehicle"] for r in rows
            if r.get("waypoint_style") == "corners" and r["type"] == "fixed_wing"
            and r["max_deviation_m"] > r["tolerance_m"]]
    if wide:  # (a multirotor turns on the spot at its vertices: its max dev is what it flies)
        lines.append(f"note: max dev of {', '.join(wide)} (fixed-wing corner missions) is measured to the straight "
                     "legs between turn vertices: the autopilot starts each turn at its acceptance radius and flies "
                     "loiters as NAV_LOITER_TURNS circles, so the gap at a turn or loiter is flown, not lost; "
                     "`tic3 simulate` measures the flown path")
    rewritten = {f.name for f in folder.files} | ({mcap_path.name} if mcap_path else set())
    gone = sorted(f.name for f in folder.removed if f.name not in rewritten)
    if gone:
        lines.append("removed what belonged to the previous plan in this folder: " + ", ".join(gone))
    lines.append(f"wrote {folder.path}/: " + ", ".join(sorted({f.name for f in folder.files if f.parent == folder.path}
                                                             | ({mcap_path.name} if mcap_path else set()))))
    return "\n".join(lines)


def mapping_lines(m: dict[str, Any]) -> list[str]:
    """The mapping figures of summary.json for people: overlap achieved, photos, ground under, QGC baseline."""
    o = m["overlap"]
    met = "met" if o["overlap_met"] else "NOT met"
    lines = [f"mapping: {100 * o['fraction_at_overlap']:.2f} % of {o['target_km2']:.3f} km² at side "
             f"{o['side_overlap']:.2f} / front {o['front_overlap']:.2f} ({met}; >= {o['n_side']} strips x "
             f"{o['n_front']} photos per point, median {o['median_photos_per_point']:.0f} photos), min measured "
             f"front {_pct(o['min_front_overlap'])} side {_pct(o['min_side_overlap'])}; {m['photos']} photos, "
             f"survey done at {m['survey_done_s'] / 60:,.1f} min"]
    if m.get("problems"):
        lines[-1] += (f"\n  (if flown to the end; with the photos taken by each vehicle's exit time: "
                      f"{100 * m['fraction_at_overlap_in_time']:.2f} %)")
    for u in o.get("under") or []:
        lines.append(f"  under the requested overlap: {u['area_m2']:,.0f} m² around "
                     f"({u['x_m']:,.0f}, {u['y_m']:,.0f}) m")
    for name, v in m["vehicles"].items():
        gsd = f"{v['gsd_cm_px']:.2f} cm/px" if v.get("gsd_cm_px") else "n/a"
        lines.append(f"  {name}: {v['lanes']} lanes, {v['lane_km'] or 0:,.1f} km of photo runs, {v['photos']} photos, "
                     f"GSD {gsd}" + ("" if v.get("can_finish", True) else "  CANNOT FINISH ITS LANES"))
    for p in m.get("problems") or []:
        lines.append(f"  {p}")
    b = m.get("qgc_baseline")
    if b:
        lines.append(f"QGC Survey baseline ({b['vehicle']} alone, same camera and overlaps): {b['lanes']} lanes, "
                     f"{b['photos']} photos, {b['time_to_finish_s'] / 60:,.1f} min, "
                     f"{100 * b['fraction_at_overlap']:.2f} % at the requested overlap"
                     + (f", {b['no_fly_m']:,.0f} m inside no-fly zones" if b.get("no_fly_m") else ""))
    return lines


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.3f}"


def signed_s(t_s: float) -> str:
    """Whole seconds with a sign, never "-0" ("+0", "-3", "+14")."""
    return f"{round(t_s):+d}" if math.isfinite(t_s) else "n/a"


def _m(x: float) -> str:
    return f"{x / 1000:,.2f} km" if abs(x) >= 10_000 else f"{x:,.1f} m"
