"""``tic3 export DIR --format plan|waypoints|geojson``: re-export a plan folder's missions from plan.json.

Reads DIR/plan.json and DIR/scenario.toml, rebuilds waypoints and missions (same tolerances as the plan,
firmware as stored or ``--firmware``) and rewrites only the files of the chosen format.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from tic3_mav.commands import add_output_flags
from tic3_mav.export.bundle import prepare_export
from tic3_mav.export.folder import plan_folder_settings, read_plan_folder, write_exports


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="re-export a plan folder as QGC .plan, .waypoints or GeoJSON",
                       description="Rebuild the missions of a plan folder written by 'tic3 plan' from its plan.json "
                       "and rewrite the files of one format: plan (<vehicle>.plan for QGroundControl/MAVSDK), "
                       "waypoints (<vehicle>.waypoints for Mission Planner) or geojson (plan.geojson).")
    p.add_argument("dir", metavar="DIR", help="plan folder written by tic3 plan")
    p.add_argument("--format", "-f", required=True, choices=("plan", "waypoints", "geojson"), action="append",
                   help="format to write (repeat for several)")
    p.add_argument("--firmware", choices=("ardupilot", "px4"),
                   help="mission style (default: as planned): ArduPilot home at seq 0, or PX4 without home item")
    add_output_flags(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    folder = Path(args.dir)
    scenario, plan = read_plan_folder(folder)
    stored = plan_folder_settings(folder)
    firmware = args.firmware or stored["firmware"]
    export = prepare_export(scenario.problem, plan, firmware=firmware, tolerance_m=stored["tolerance_m"] or None)
    files = write_exports(folder, scenario, export, tuple(args.format))
    if args.json:
        print(json.dumps({"dir": str(folder), "firmware": export.firmware, "formats": args.format,
                          "files": [str(f) for f in files],
                          "vehicles": [{"vehicle": v.name, "waypoints": v.waypoints.count,
                                        "mission_items": len(v.mission.items)} for v in export.vehicles]}, indent=2))
    elif not args.quiet:
        for f in files:
            print(f"wrote {f}")
    return 0
