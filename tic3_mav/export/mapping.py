"""Mapping figures of a plan: the overlap its missions achieve (measured from the photos of their camera plans,
:mod:`tic3_mav.overlap`), per-vehicle photos, lanes and GSD, and the QGroundControl Survey baseline beside it.

``mapping_figures(problem, plan, waypoints) -> MappingFigures``; ``.summary()`` is what summary.json keeps
under ``"mapping"``. Pure (no I/O). Frame: local metres; times in seconds from mission start.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tic3_mav.geo import compass_deg_to_math_rad
from tic3_mav.overlap import OverlapResult, Photo, mapping_target, measure_missions, measure_overlap
from tic3_mav.plan.mapping.baseline import QgcSurvey, qgc_photos, qgc_survey
from tic3_mav.problem import CameraFootprint, Problem
from tic3_mav.trajectory import Plan, Waypoints


@dataclass(frozen=True, eq=False)
class MappingFigures:
    """The fleet's overlap and photos, and the single-vehicle QGC Survey with its own overlap."""

    overlap: OverlapResult
    photos: tuple[Photo, ...]
    vehicles: dict[str, dict[str, Any]]
    survey_done_s: float
    mission_end_s: float
    baseline: QgcSurvey | None
    baseline_overlap: OverlapResult | None
    planner_problems: tuple[str, ...]
    #: the overlap of the photos taken by each vehicle's exit time (+ α_t): what a vehicle that cannot finish maps
    in_time: OverlapResult | None = None

    def summary(self) -> dict[str, Any]:
        doc: dict[str, Any] = {"overlap": self.overlap.summary(), "vehicles": self.vehicles,
                               "fraction_at_overlap_in_time": (self.in_time.fraction_at_overlap if self.in_time
                                                               else self.overlap.fraction_at_overlap),
                               "photos": len(self.photos), "survey_done_s": self.survey_done_s,
                               "mission_end_s": self.mission_end_s, "problems": list(self.planner_problems)}
        if self.baseline is not None and self.baseline_overlap is not None:
            b = self.baseline
            doc["qgc_baseline"] = {
                "vehicle": b.vehicle, "lanes": b.lanes, "photos": b.photos, "spacing_m": b.spacing_m,
                "trigger_distance_m": b.trigger_m, "turnaround_m": b.turnaround_m, "survey_km": b.survey_m / 1000,
                "flight_km": b.flight_m / 1000, "time_to_finish_s": b.flight_s, "no_fly_m": b.no_fly_m,
                "fraction_at_overlap": self.baseline_overlap.fraction_at_overlap,
                "overlap_met": self.baseline_overlap.overlap_met,
                "min_front_overlap": self.baseline_overlap.min_front_overlap,
                "min_side_overlap": self.baseline_overlap.min_side_overlap,
            }
        return doc


def mapping_figures(problem: Problem, plan: Plan, waypoints: Sequence[Waypoints], *,
                    resolution_m: float = 2.0) -> MappingFigures:
    """The mapping figures of a plan whose ``waypoints`` carry their camera plans (see the module docstring)."""
    result, photos = measure_missions(problem, waypoints, resolution_m=resolution_m)
    diag = plan.diagnostics.mapping or {}
    per: dict[str, dict[str, Any]] = {}
    done = 0.0
    for wp in waypoints:
        v = problem.vehicle(wp.vehicle)
        mine = [p for p in photos if p.vehicle == v.name]
        d = (diag.get("vehicles") or {}).get(v.name) or {}
        cam = v.footprint
        per[v.name] = {
            "photos": len(mine), "lanes": d.get("lanes"), "lane_km": d.get("lane_km"),
            "gsd_cm_px": cam.gsd_cm_px if isinstance(cam, CameraFootprint) else None,
            "spacing_m": d.get("spacing_m"), "trigger_distance_m": d.get("trigger_distance_m"),
            "last_photo_s": max((p.t_s for p in mine), default=None), "can_finish": d.get("can_finish", True),
        }
        done = max(done, max((p.t_s for p in mine), default=0.0))
    end = max((float(wp.t_s[-1]) for wp in waypoints), default=0.0)
    baseline = baseline_overlap = None
    cams = [v for v in problem.vehicles if isinstance(v.footprint, CameraFootprint)]
    regions = diag.get("regions") or []
    if cams:
        heading = compass_deg_to_math_rad(float(regions[0]["heading_deg"])) if regions else 0.0
        # QGC's grid angle is the transects' compass direction; the lanes' heading mod π is the same line
        v0 = cams[0]
        baseline = qgc_survey(problem, v0, heading)
        assert isinstance(v0.footprint, CameraFootprint)
        baseline_overlap = measure_overlap(mapping_target(problem), qgc_photos(baseline, v0.footprint),
                                           side_overlap=problem.mission.side_overlap,
                                           front_overlap=problem.mission.front_overlap, resolution_m=resolution_m)
    in_time = None
    due = {v.name: v.exit.t_s + v.exit.time_tolerance_s for v in problem.vehicles}
    kept = [p for p in photos if p.t_s <= due[p.vehicle]]
    if len(kept) < len(photos):
        in_time = measure_overlap(mapping_target(problem), kept, side_overlap=problem.mission.side_overlap,
                                  front_overlap=problem.mission.front_overlap, resolution_m=resolution_m)
    return MappingFigures(result, photos, per, done, end, baseline, baseline_overlap,
                          tuple(diag.get("problems") or ()), in_time)


def format_minutes(t_s: float) -> str:
    return f"{t_s / 60:,.1f} min" if math.isfinite(t_s) else "n/a"


def flown_overlap(problem: Problem, mcap_path: str | Path, *, planned: dict[str, Any] | None = None,
                  resolution_m: float = 2.0) -> tuple[OverlapResult, dict[str, Any]]:
    """The overlap a flight achieved, from the photos its vehicles reported (CAMERA_FEEDBACK in its MCAP log), and
    the figures replay.json keeps under ``"mapping"`` (``planned``: summary.json's, for the difference)."""
    from tic3_mav.log.photos import read_camera_feedback
    from tic3_mav.overlap import photos_from_feedback

    feedback = read_camera_feedback(mcap_path)
    # one photo per image index (a message seen twice, e.g. on two links, is one photo)
    feedback = {n: list({int(m.get("img_idx", k)): m for k, m in enumerate(msgs)}.values())
                for n, msgs in feedback.items()}
    photos = [p for name, msgs in feedback.items() if name in {v.name for v in problem.vehicles}
              for p in photos_from_feedback(problem, name, msgs)]
    res = measure_overlap(mapping_target(problem), photos, side_overlap=problem.mission.side_overlap,
                          front_overlap=problem.mission.front_overlap, resolution_m=resolution_m)
    doc: dict[str, Any] = {"overlap": res.summary(), "photos_per_vehicle": {n: len(m) for n, m in feedback.items()},
                           "source": str(mcap_path)}
    if planned:
        p = planned["overlap"]["fraction_at_overlap"]
        doc["planned_fraction_at_overlap"] = p
        doc["difference_points"] = 100.0 * (res.fraction_at_overlap - p)
        doc["planned_photos"] = planned.get("photos")
    return res, doc
