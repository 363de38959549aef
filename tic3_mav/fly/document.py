"""``replay.json``: the document a replay writes (flown tracks, checks, coverage, difference from the plan)."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tic3_mav.evaluate import Check
from tic3_mav.fly.result import ReplayResult

REPLAY_FORMAT = "tic3-replay"
REPLAY_VERSION = 1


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
            "completion_t_s": num(v.completion_t_s), "lost_t_s": num(v.lost_t_s),
            "exit_arrival_t_s": num(v.exit_arrival_t_s),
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
        "faults": r.faults, "replans": list(r.replans), "controller": r.controller,
        "vehicles": vehicles,
    }
