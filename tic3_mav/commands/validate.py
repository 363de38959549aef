"""``tic3 validate FILE``: load a scenario, print every problem (exit 2) or a one-screen summary (exit 0)."""

from __future__ import annotations

import argparse
import json

from tic3_mav.commands import add_output_flags
from tic3_mav.scenario import describe, load_scenario


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("validate", help="check a scenario file and summarise it",
                       description="Check a scenario file. Prints every problem found (file, key, vehicle) and "
                       "exits 2, or prints a summary of the scenario and exits 0.")
    p.add_argument("scenario", help="scenario file (TOML, see docs/scenario.md)")
    add_output_flags(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    s = load_scenario(args.scenario)  # a ScenarioError is printed by tic3_mav.cli (also as JSON with --json)
    if args.json:
        p = s.problem
        print(json.dumps({
            "scenario": s.name, "ok": True, "area_km2": p.area_m2 / 1e6, "no_fly": [z.name for z in p.no_fly],
            "sweep_ceiling_fraction": p.sweep_ceiling_fraction,
            "vehicles": [{"name": v.name, "type": v.kind.value, "sysid": v.sysid, "speed_m_s": v.speed_m_s,
                          "turn_radius_m": v.turn_radius_m, "altitude_m": v.altitude_m,
                          "footprint_radius_m": v.footprint_radius_m, "task_s": v.task_s,
                          "sweep_capacity_km2": v.sweep_capacity_m2 / 1e6} for v in p.vehicles],
        }, indent=2))
    elif not args.quiet:
        print(describe(s))
        print("ok: no problems found")
    return 0
