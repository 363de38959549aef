"""``tic3 validate FILE|DIR``: check a scenario file, or a plan folder the way every command that reads one
does; print every problem (exit 2) or a one-screen summary (exit 0)."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING

from tic3_mav.commands import add_output_flags
from tic3_mav.scenario import Scenario, describe, load_scenario

if TYPE_CHECKING:
    from tic3_mav.plan.mapping.capacity import MappingCapacity


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("validate", help="check a scenario file (or a plan folder) and summarise it",
                       description="Check a scenario file. Prints every problem found (file, key, vehicle) and "
                       "exits 2, or prints a summary of the scenario and exits 0. Given a plan folder (written by "
                       "'tic3 plan'), checks it as export/simulate/upload/report read it: scenario.toml, "
                       "plan.json, summary.json and every <vehicle>.plan.")
    p.add_argument("scenario", help="scenario file (TOML, see docs/scenario.md), or a plan folder")
    add_output_flags(p)
    p.set_defaults(func=run)


def mission_rows(s: Scenario, mapping: MappingCapacity | None = None) -> list[dict[str, object]]:
    """Per vehicle: its launch, its autopilot's mission capacity and the estimated mission size (for a mapping
    scenario from its lanes in ``mapping``, :func:`tic3_mav.plan.mapping.capacity.mapping_capacity`: as many as
    the vehicle could fly alone, at most all of them)."""
    from tic3_mav.export.bundle import estimate_mission_items
    from tic3_mav.mission import mission_capacity

    p = s.problem
    fw = p.mission.firmware
    lanes = {c.vehicle: math.ceil(c.lanes * min(1.0, c.share) - 1e-9) for c in mapping.vehicles} if mapping else {}
    return [{"vehicle": v.name, "launch": v.launch_mode, "firmware": fw,
             "capacity_items": mission_capacity(fw, v.kind.value, max_items=p.mission.max_items),
             "expected_items": estimate_mission_items(p, v, mapping_lanes=lanes.get(v.name))} for v in p.vehicles]


def mission_lines(rows: list[dict[str, object]]) -> list[str]:
    out = ["  missions (expected items: a rather high estimate from lanes, U-turns and the autopilot's turn "
           "vertices; tic3 plan prints the real count):"]
    for r in rows:
        over = int(str(r["expected_items"])) > int(str(r["capacity_items"]))
        out.append(f"    {r['vehicle']:<10} launch {r['launch']:<8} expected ~{r['expected_items']} items, "
                   f"{r['firmware']} holds {r['capacity_items']}" + ("  (may be over: tic3 plan loosens the "
                                                                   "waypoint tolerance to fit)" if over else ""))
    return out


def run(args: argparse.Namespace) -> int:
    if Path(args.scenario).is_dir():
        return _run_plan_folder(args)
    s = load_scenario(args.scenario)  # a ScenarioError is printed by tic3_mav.cli (also as JSON with --json)
    cap = None
    if s.problem.planner.objective == "mapping":
        from tic3_mav.plan.mapping.capacity import mapping_capacity

        cap = mapping_capacity(s.problem)
    rows = mission_rows(s, cap)
    if args.json:
        p = s.problem
        print(json.dumps({
            "scenario": s.name, "ok": True, "area_km2": p.area_m2 / 1e6, "no_fly": [z.name for z in p.no_fly],
            "sweep_ceiling_fraction": p.sweep_ceiling_fraction,
            "vehicles": [{"name": v.name, "type": v.kind.value, "sysid": v.sysid, "speed_m_s": v.speed_m_s,
                          "turn_radius_m": v.turn_radius_m, "altitude_m": v.altitude_m,
                          "footprint_radius_m": v.footprint_radius_m, "task_s": v.task_s,
                          "sweep_capacity_km2": v.sweep_capacity_m2 / 1e6} for v in p.vehicles],
            "missions": rows,
            **({"mapping": {"target_km2": cap.target_km2, "enough": cap.enough, "fleet_share": cap.fleet_share,
                            "flyable_km": cap.flyable_km, "no_camera": list(cap.no_camera),
                            "vehicles": [{"vehicle": c.vehicle, "lanes": c.lanes, "photo_run_km": c.photo_run_km,
                                          "needed_km": c.needed_km, "flyable_km": c.flyable_km}
                                         for c in cap.vehicles]}} if cap else {}),
        }, indent=2))
    elif not args.quiet:
        print(describe(s))
        print("\n".join(mission_lines(rows)))
        if cap is not None:
            from tic3_mav.plan.mapping.capacity import describe_capacity

            print("\n".join(describe_capacity(s.problem, cap)))
        print("ok: no problems found" if cap is None or cap.enough else
              "warning: the scenario is valid, but its fleet lacks the capacity to map it at these overlaps")
    return 0


def _run_plan_folder(args: argparse.Namespace) -> int:
    from tic3_mav.export.folder import check_plan_folder

    folder = Path(args.scenario)
    chk = check_plan_folder(folder)  # raises ExportError (exit 2) naming the file and key
    if args.json:
        print(json.dumps({"plan_folder": str(folder), "ok": True, "scenario": chk.scenario.name,
                          "method": chk.plan.method, "status": chk.plan.status.value,
                          "vehicles": [{"name": m.vehicle, "mission_items": len(m.items),
                                        "fence_polygons": len(m.fence), "rally_points": len(m.rally)}
                                       for m in chk.missions]}, indent=2))
    elif not args.quiet:
        print(f"{folder}: plan folder of '{chk.scenario.name}' ({chk.plan.method}, {chk.plan.status.value})")
        for m in chk.missions:
            print(f"  {m.vehicle:<10} {len(m.items):>5} mission items, {len(m.fence)} fence polygons, "
                  f"{len(m.rally)} rally points")
        print("ok: no problems found")
    return 0
