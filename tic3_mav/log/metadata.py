"""The metadata records every tic3 MCAP file carries (values are strings; structured ones are JSON text).

``tic3.tool`` (name, version, kind plan|replay, library versions, schema package), ``tic3.scenario`` (the
scenario file's text), ``tic3.planner`` (method, status, runtime, settings, diagnostics), ``tic3.summary``
(figures: area, coverage, checks, missions), plus ``tic3.time`` and ``tic3.status`` from the writer.
"""

from __future__ import annotations

import platform
from collections.abc import Mapping, Sequence
from importlib.metadata import PackageNotFoundError, version
from typing import Any

from tic3_mav import __version__
from tic3_mav.evaluate import Evaluation
from tic3_mav.log.schemas import FOXGLOVE_SCHEMAS_PACKAGE, FOXGLOVE_SCHEMAS_VERSION
from tic3_mav.log.writer import McapLog, json_safe
from tic3_mav.mission import Mission
from tic3_mav.scenario import Scenario, settings_dict
from tic3_mav.trajectory import Plan


def write_metadata(log: McapLog, *, scenario: Scenario, plan: Plan | None = None, missions: Sequence[Mission] = (),
                   evaluation: Evaluation | None = None, extra: Mapping[str, Mapping[str, Any]] | None = None,
                   kind: str, with_summary: bool = True) -> None:
    """The metadata records every tic3 MCAP carries: tool, scenario, planner settings, summary figures
    (``with_summary=False`` leaves ``tic3.summary`` for later, e.g. a replay's end)."""
    log.add_metadata("tic3.tool", {
        "name": "tic3-mav", "version": __version__, "kind": kind, "python": platform.python_version(),
        "mcap": _dist_version("mcap"),
        "foxglove_schemas": f"{FOXGLOVE_SCHEMAS_PACKAGE}@{FOXGLOVE_SCHEMAS_VERSION}",
        "encoding": "json + jsonschema"})
    log.add_metadata("tic3.scenario", {"name": scenario.name, "path": str(scenario.path),
                                       "description": scenario.description, "text": scenario.text})
    p = scenario.problem
    if plan is not None:
        log.add_metadata("tic3.planner", {
            "method": plan.method, "status": str(plan.status), "runtime_s": f"{plan.runtime_s:.3f}",
            "settings": settings_dict(plan.settings), "mission": settings_dict(p.mission),
            "diagnostics": _jsonable(plan.diagnostics.as_dict())})
    if with_summary:
        log.add_metadata("tic3.summary", summary_record(scenario, plan=plan, missions=missions, evaluation=evaluation))
    for name, rec in (extra or {}).items():
        log.add_metadata(name, rec)


def summary_record(scenario: Scenario, *, plan: Plan | None = None, missions: Sequence[Mission] = (),
                   evaluation: Evaluation | None = None) -> dict[str, Any]:
    """The ``tic3.summary`` figures: area, vehicles, missions, path lengths, exact coverage and checks."""
    p = scenario.problem
    summary: dict[str, Any] = {
        "area_km2": f"{p.area_m2 * 1e-6:.6f}", "vehicles": [v.name for v in p.vehicles],
        "d_safe_m": f"{p.d_safe_m:g}",
        "missions": {m.vehicle: {"items": len(m.items), "fence": len(m.fence_items()), "rally": len(m.rally)}
                     for m in missions}}
    if plan is not None:
        summary["mission_end_t_s"] = f"{max((tr.end_t_s for tr in plan.trajectories), default=0.0):.3f}"
        summary["path_length_km"] = {tr.vehicle: round(tr.length_m / 1000, 3) for tr in plan.trajectories}
    if evaluation is not None:
        summary.update({
            "coverage_fraction": f"{evaluation.coverage_fraction:.6f}",
            "covered_area_km2": f"{evaluation.covered_area_m2 * 1e-6:.6f}",
            "per_vehicle_fraction": {k: round(v, 6) for k, v in evaluation.per_vehicle_fraction.items()},
            "all_checks_ok": "true" if evaluation.all_ok else "false",
            "checks": {c.name: {"ok": c.ok, "margin": c.margin, "unit": c.unit, "detail": c.detail}
                       for c in evaluation.checks},
            "min_separation_m": "" if evaluation.min_separation_m is None else f"{evaluation.min_separation_m:.3f}"})
    return summary


def _jsonable(d: dict[str, Any]) -> dict[str, Any]:
    """Planner diagnostics reduced to what JSON can hold (arrays to lists, other objects to repr)."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        try:
            out[str(k)] = json_safe(v)
        except TypeError:
            out[str(k)] = repr(v)[:1000]
    return out


def _dist_version(name: str) -> str:
    try:
        return version(name)
    except PackageNotFoundError:
        return ""
