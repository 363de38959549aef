"""The plan folder ``tic3 plan --out DIR`` writes, and the readers that take it back.

DIR/<vehicle>.plan, DIR/<vehicle>.waypoints, DIR/plan.geojson, DIR/summary.json, DIR/plan.json
(trajectories + settings: enough to re-export or report without planning again) and DIR/scenario.toml
(the scenario text as it was planned). Every file is written atomically. A folder that exists, is not
empty and has no tic3 ``summary.json`` is refused unless ``force``; refreshing a tic3 plan folder removes
the previous plan's replay, report, MCAP and the mission files of vehicles no longer planned.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from tic3_mav import __version__
from tic3_mav.checks import Reader, loads_strict_json, number_problem, type_name
from tic3_mav.errors import ExportError, ScenarioError
from tic3_mav.evaluate import Evaluation
from tic3_mav.export.bundle import PlanExport, prepare_export
from tic3_mav.export.geojson import write_geojson
from tic3_mav.export.qgc_plan import read_plan, write_plan
from tic3_mav.export.waypoints_file import write_waypoints
from tic3_mav.fileio import write_bytes_atomic, write_text_atomic
from tic3_mav.mission import Mission
from tic3_mav.problem import PLANNER_KEYS, PlannerSettings
from tic3_mav.scenario import Scenario, load_scenario, settings_dict
from tic3_mav.trajectory import Plan, PlanDiagnostics, PlanStatus, Trajectory

#: ``format`` marker in summary.json and plan.json: what makes a folder "a tic3 plan folder".
SUMMARY_FORMAT = "tic3-plan-summary"
PLAN_FORMAT = "tic3-plan"
FORMAT_VERSION = 1


@dataclass(frozen=True, eq=False)
class PlanFolder:
    """What :func:`write_plan_folder` wrote: the folder, the files, the export and the summary."""

    path: Path
    files: tuple[Path, ...]
    export: PlanExport
    summary: dict[str, Any]
    #: files of the previous plan removed on refresh (see :func:`remove_stale_files`)
    removed: tuple[Path, ...] = ()


def _jsonable(obj: Any) -> Any:
    """Numbers, arrays and dataclass-free values made strict-JSON safe (NaN/inf -> null)."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        f = float(obj)
        return f if math.isfinite(f) else None
    if obj is None or isinstance(obj, str):
        return obj
    return str(obj)


#: Files tic3 derives from a plan folder's plan (tic3 plan's MCAP, tic3 simulate, tic3 report): stale, and
#: removed, once the folder is refreshed with a new plan.
DERIVED_FILES = ("plan.mcap", "replay.json", "replay.mcap", "coverage_map.png", "coverage_time.png", "report.html")


def is_plan_folder(out_dir: Path) -> bool:
    """True when ``out_dir`` holds a tic3 summary.json (a plan folder tic3 wrote)."""
    try:
        return json.loads((out_dir / "summary.json").read_text(encoding="utf-8")).get("format") == SUMMARY_FORMAT
    except (OSError, ValueError, AttributeError):
        return False


def check_out_dir(out_dir: Path, *, force: bool = False) -> None:
    """Refuse a folder that exists, is not empty and is not a tic3 plan folder (unless ``force``), or that
    cannot be created or written (checked with a temporary probe, so no planning budget is spent in vain)."""
    if out_dir.exists():
        if not out_dir.is_dir():
            raise ExportError(f"{out_dir} exists and is not a folder")
        if not force and any(out_dir.iterdir()) and not is_plan_folder(out_dir):
            raise ExportError(f"{out_dir} exists, is not empty and is not a tic3 plan folder (no tic3 summary.json); "
                              "choose another --out or pass --force to write into it")
    _probe_writable(out_dir)


def _probe_writable(out_dir: Path) -> None:
    base = out_dir
    while not base.exists() and base != base.parent:
        base = base.parent
    try:
        if not base.is_dir():
            raise NotADirectoryError(20, "not a folder", str(base))
        if base == out_dir:
            fd, probe = tempfile.mkstemp(prefix=".tic3-probe-", dir=out_dir)
            os.close(fd)
            os.unlink(probe)
        else:
            os.rmdir(tempfile.mkdtemp(prefix=".tic3-probe-", dir=base))
    except OSError as e:
        where = "" if base == out_dir else f" (in {base})"
        raise ExportError(f"cannot write the plan folder {out_dir}{where}: {e.strerror or e}") from None


def remove_stale_files(out_dir: Path, vehicles: list[str]) -> list[Path]:
    """Before a tic3 plan folder is refreshed: remove what belongs to the previous plan only, i.e. the
    mission files of vehicles the new plan does not have and :data:`DERIVED_FILES` (a replay or report of
    the old plan shown with the new one would mislead). Nothing is removed from a folder tic3 did not write."""
    if not is_plan_folder(out_dir):
        return []
    try:
        old = json.loads((out_dir / "plan.json").read_text(encoding="utf-8")).get("vehicles") or []
    except (OSError, ValueError, AttributeError):
        old = []
    names = [f"{v}.{ext}" for v in old if isinstance(v, str) and v not in vehicles and "/" not in v
             for ext in ("plan", "waypoints")]
    removed = []
    for name in [*names, *DERIVED_FILES]:
        f = out_dir / name
        if f.is_file():
            try:
                f.unlink()
            except OSError as e:
                raise ExportError(f"cannot remove the stale {f} of the previous plan: {e.strerror or e}") from None
            removed.append(f)
    return removed


def summary_dict(scenario: Scenario, export: PlanExport, *, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The content of summary.json."""
    ev, wev = export.evaluation, export.waypoint_evaluation
    plan = export.plan

    def checks(e: Evaluation) -> list[dict[str, Any]]:
        return [{"name": c.name, "ok": c.ok, "margin": c.margin, "unit": c.unit, "detail": c.detail} for c in e.checks]

    d = {
        "format": SUMMARY_FORMAT, "version": FORMAT_VERSION, "tic3_mav": __version__,
        "scenario": scenario.name, "description": scenario.description,
        "method": plan.method, "status": plan.status.value, "runtime_s": plan.runtime_s,
        "planner_settings": settings_dict(plan.settings), "mission_settings": settings_dict(export.problem.mission),
        "firmware": export.firmware, "altitude_frame": export.altitude_frame,
        "area_km2": export.problem.area_m2 / 1e6,
        "coverage": {"trajectory": ev.coverage_fraction, "waypoints": wev.coverage_fraction,
                     "difference_points": export.coverage_gap_points,
                     "planner_estimate": float(plan.coverage_fraction[-1]) if len(plan.coverage_fraction) else None},
        "checks": checks(ev), "all_ok": ev.all_ok,
        "waypoint_checks": [c for c in checks(wev) if c["name"] in ("no_fly", "separation", "inside_area")],
        "vehicles": export.vehicle_rows(),
        "geofence": export.fence_summary(),
        "warnings": export.warnings(),
    }
    if extra:
        d.update(extra)
    return _jsonable(d)


def plan_dict(scenario: Scenario, export: PlanExport, *, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The content of plan.json: the plan itself (trajectories, settings, coverage timeline, diagnostics)."""
    plan = export.plan
    d = {
        "format": PLAN_FORMAT, "version": FORMAT_VERSION, "tic3_mav": __version__,
        "scenario": scenario.name, "scenario_path": str(scenario.path),
        "vehicles": [tr.vehicle for tr in plan.trajectories],
        "method": plan.method, "status": plan.status.value, "runtime_s": plan.runtime_s,
        "settings": settings_dict(plan.settings),
        "firmware": export.firmware, "tolerance_m": export.tolerance_m,
        "coverage_t_s": plan.coverage_t_s, "coverage_fraction": plan.coverage_fraction,
        "diagnostics": plan.diagnostics.as_dict(),
        "trajectories": [tr.to_dict() for tr in plan.trajectories],
    }
    if extra:
        d.update(extra)
    return _jsonable(d)


def referenced_files(text: str) -> list[str]:
    """Relative file names a scenario refers to (``geojson``/``qgc_plan`` keys), for copying beside it."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return []
    out: list[str] = []
    tables = [doc.get("area"), *list(doc.get("no_fly") or [])]
    for t in tables:
        if isinstance(t, dict):
            for k in ("geojson", "qgc_plan"):
                v = t.get(k)
                if isinstance(v, str) and not Path(v).is_absolute() and ".." not in Path(v).parts:
                    out.append(v)
    return out


def output_names(vehicles: list[str]) -> set[str]:
    """Every file name tic3 writes into a plan folder (itself and by simulate/report)."""
    return ({f"{v}.{ext}" for v in vehicles for ext in ("plan", "waypoints")}
            | {"plan.geojson", "summary.json", "plan.json", "scenario.toml"} | set(DERIVED_FILES))


def check_referenced_files(scenario: Scenario) -> None:
    """Refuse a scenario whose area/no-fly file (copied beside scenario.toml in the plan folder) has the name
    of a plan-folder output: one would overwrite the other (raises ScenarioError, exit 2)."""
    taken = output_names([v.name for v in scenario.problem.vehicles])
    clash = sorted({rel for rel in referenced_files(scenario.text) if rel in taken})
    if clash:
        raise ScenarioError([f"{scenario.path}: the file '{rel}' the scenario refers to has the name of a file "
                             "tic3 writes into the plan folder (it is copied there beside scenario.toml); "
                             "rename it" for rel in clash])


def write_exports(out_dir: Path, scenario: Scenario, export: PlanExport, formats: tuple[str, ...]) -> list[Path]:
    """Write the per-vehicle/fleet mission files of the given formats (plan, waypoints, geojson)."""
    files: list[Path] = []
    for ve in export.vehicles:
        if "plan" in formats:
            files.append(write_plan(out_dir / f"{ve.name}.plan", ve.mission))
        if "waypoints" in formats:
            files.append(write_waypoints(out_dir / f"{ve.name}.waypoints", ve.mission))
    if "geojson" in formats:
        files.append(write_geojson(out_dir / "plan.geojson", export, scenario_name=scenario.name))
    return files


def write_plan_folder(out_dir: str | Path, scenario: Scenario, plan: Plan, evaluation: Evaluation | None = None, *,
                      firmware: str | None = None, tolerance_m: float | dict[str, float] | None = None,
                      force: bool = False, export: PlanExport | None = None,
                      extra: dict[str, Any] | None = None) -> PlanFolder:
    """Prepare the missions of ``plan`` (unless ``export`` is given) and write the whole plan folder.

    ``scenario.problem`` must be the problem the plan was made for (restricted to its vehicles).
    ``extra`` adds keys to summary.json and plan.json (e.g. ``covered_from``). Raises ExportError."""
    out = Path(out_dir)
    check_out_dir(out, force=force)
    check_referenced_files(scenario)
    if export is None:
        export = prepare_export(scenario.problem, plan, evaluation, firmware=firmware, tolerance_m=tolerance_m)
    removed = remove_stale_files(out, [ve.name for ve in export.vehicles]) if out.is_dir() else []
    try:
        out.mkdir(parents=True, exist_ok=True)
        files = write_exports(out, scenario, export, ("plan", "waypoints", "geojson"))
        files.append(write_text_atomic(out / "scenario.toml", scenario.text))
        for rel in referenced_files(scenario.text):
            src = (scenario.path.parent / rel).resolve()
            dst = out / rel
            if src.is_file() and src != dst.resolve():
                dst.parent.mkdir(parents=True, exist_ok=True)
                files.append(write_bytes_atomic(dst, src.read_bytes()))
        files.append(write_text_atomic(out / "plan.json", json.dumps(plan_dict(scenario, export, extra=extra),
                                                                      allow_nan=False) + "\n"))
        summary = summary_dict(scenario, export, extra=extra)
        # summary.json last: its presence marks a complete tic3 plan folder.
        files.append(write_text_atomic(out / "summary.json", json.dumps(summary, indent=2, allow_nan=False) + "\n"))
    except OSError as e:
        raise ExportError(f"cannot write the plan folder {out}: {e.strerror or e}") from None
    return PlanFolder(out, tuple(files), export, summary, tuple(removed))


def _read_json(path: Path, fmt: str) -> dict[str, Any]:
    try:
        doc = loads_strict_json(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ExportError(f"{path}: missing (is {path.parent} a folder written by tic3 plan?)") from None
    except (OSError, ValueError) as e:
        raise ExportError(f"{path}: cannot read: {e}") from None
    if not isinstance(doc, dict) or doc.get("format") != fmt:
        raise ExportError(f"{path}: not a {fmt} file")
    return doc


def read_plan_folder(path: str | Path) -> tuple[Scenario, Plan]:
    """The scenario (from DIR/scenario.toml, restricted to the planned vehicles) and the Plan (DIR/plan.json)."""
    d = Path(path)
    if not d.is_dir():
        raise ExportError(f"{d}: no such plan folder")
    doc = _read_json(d / "plan.json", PLAN_FORMAT)
    try:
        scenario = load_scenario(d / "scenario.toml")
    except ScenarioError as first:
        orig = Path(doc.get("scenario_path", ""))
        copy = (d / "scenario.toml").read_text(encoding="utf-8") if (d / "scenario.toml").is_file() else None
        if orig.is_file() and copy is not None and orig.read_text(encoding="utf-8") == copy:
            scenario = load_scenario(orig)
        else:
            where = str(d / "scenario.toml")
            text = "; ".join(first.problems)
            raise ExportError(text if text.startswith(where) else f"{where}: {text}") from None
    problems = check_plan_document(d / "plan.json", doc, [v.name for v in scenario.problem.vehicles])
    if problems:
        raise ExportError("\n".join(problems))
    try:
        trajectories = tuple(Trajectory.from_dict(t) for t in doc["trajectories"])
        settings_d = {k: v for k, v in (doc.get("settings") or {}).items() if k in PLANNER_KEYS}
        plan = Plan(method=str(doc["method"]), status=PlanStatus(doc["status"]), trajectories=trajectories,
                    settings=PlannerSettings.of(**settings_d), runtime_s=float(doc.get("runtime_s") or 0.0),
                    coverage_t_s=np.asarray(doc.get("coverage_t_s") or [], dtype=float),
                    coverage_fraction=np.asarray(doc.get("coverage_fraction") or [], dtype=float),
                    diagnostics=PlanDiagnostics.from_dict(doc.get("diagnostics") or {}))
        names = [tr.vehicle for tr in trajectories]
        problem = scenario.problem.with_vehicles(names)
    except KeyError as e:
        raise ExportError(f"{d / 'plan.json'}: missing or unknown {e}") from None
    except (TypeError, ValueError) as e:
        raise ExportError(f"{d / 'plan.json'}: {e}") from None
    return replace(scenario, problem=problem), plan


#: Coordinates of a planned trajectory farther than this from the frame origin are not a plan (m).
_TRAJECTORY_MAX_M = 2_000_000.0
_TRAJECTORY_ARRAYS = ("t_s", "x_m", "y_m", "heading_rad", "curvature_1_m")


def check_plan_document(path: Path, doc: dict[str, Any], vehicles: list[str]) -> list[str]:
    """Every problem of a plan.json document (keys, types, finite numbers, array lengths, known vehicles),
    each naming the file and the key path; ``vehicles`` are the scenario's vehicle names."""
    r = Reader(path)
    r.string(doc, "", "method", required=True)
    r.string(doc, "", "status", required=True, choices=tuple(s.value for s in PlanStatus))
    _optional(r, doc, "", "runtime_s", lo=0)
    _optional(r, doc, "", "planning_wall_s", lo=0)
    r.number(doc, "", "mission_start_unix_ns", integer=True, lo=0, hi=2**63 - 1)
    if doc.get("firmware") is not None:
        r.string(doc, "", "firmware", choices=("ardupilot", "px4"))
    tol = doc.get("tolerance_m")
    if isinstance(tol, dict):
        for k in tol:
            if k not in vehicles:
                r.err("tolerance_m", f"'{k}' is not a vehicle of the scenario ({', '.join(vehicles)})")
            else:
                r.number(tol, "tolerance_m", k, lo=0, lo_open=True, hi=_TRAJECTORY_MAX_M)
    elif tol is not None:
        r.err("", f"'tolerance_m' must be a table of vehicle = metres, got {type_name(tol)}")
    n_cov = [_number_array(r, doc, "", k, required=False) for k in ("coverage_t_s", "coverage_fraction")]
    if None not in n_cov and n_cov[0] != n_cov[1]:
        r.err("", f"'coverage_t_s' has {n_cov[0]} values, 'coverage_fraction' {n_cov[1]}")
    for k in ("settings", "diagnostics"):
        if k in doc and doc[k] is not None and not isinstance(doc[k], dict):
            r.err("", f"'{k}' must be a table, got {type_name(doc[k])}")
    if isinstance(doc.get("settings"), dict):
        _check_settings(r, doc["settings"])
    if isinstance(doc.get("diagnostics"), dict):
        _check_diagnostics(r, doc["diagnostics"])
    trs = doc.get("trajectories")
    if not isinstance(trs, list) or not trs:
        r.err("", "'trajectories' must be a non-empty array of tables" if "trajectories" in doc
              else "missing required key 'trajectories'")
        return r.problems
    seen: set[str] = set()
    for i, t in enumerate(trs):
        where = f"trajectories[{i}]"
        if not isinstance(t, dict):
            r.err(where, f"must be a table, got {type_name(t)}")
            continue
        name = r.string(t, where, "vehicle", required=True)
        if name is not None:
            where = f"trajectories[{i}] '{name}'"
            if name not in vehicles:
                r.err(where, f"vehicle '{name}' is not in scenario.toml ({', '.join(vehicles)})")
            elif name in seen:
                r.err(where, f"vehicle '{name}' has two trajectories")
            seen.add(name)
        lengths = {k: _number_array(r, t, where, k, required=True,
                                    hi=None if k in ("t_s", "curvature_1_m") else _TRAJECTORY_MAX_M)
                   for k in _TRAJECTORY_ARRAYS}
        n_t = lengths["t_s"]
        if n_t is None or None in lengths.values():
            continue
        if len(set(lengths.values())) > 1:
            r.err(where, "the arrays differ in length (" + ", ".join(f"{k} {n}" for k, n in lengths.items()) + ")")
        elif n_t < 2:
            r.err(where, f"'t_s' needs at least 2 samples, got {n_t}")
        elif not bool(np.all(np.diff(np.asarray(t["t_s"], dtype=float)) >= 0)):
            r.err(where, "'t_s' must not decrease from sample to sample")
    return r.problems


def _optional(r: Reader, d: dict[str, Any], where: str, key: str, **kw: Any) -> None:
    """A number that may also be null (tic3 writes NaN/inf as null)."""
    if d.get(key) is not None:
        r.number(d, where, key, **kw)


def _number_array(r: Reader, d: dict[str, Any], where: str, key: str, *, required: bool,
                  hi: float | None = None) -> int | None:
    """Length of ``d[key]`` if it is an array of finite numbers (``|v| <= hi``), else None (problem noted)."""
    if key not in d:
        if required:
            r.err(where, f"missing required key '{key}'")
        return None
    v = d[key]
    if not isinstance(v, list):
        r.err(where, f"'{key}' must be an array of numbers, got {type_name(v)}")
        return None
    for k, x in enumerate(v):
        why = number_problem(x, lo=None if hi is None else -hi, hi=hi)
        if why is not None:
            r.err(where, f"'{key}'[{k}] {why}")
            return None
    return len(v)


def _check_diagnostics(r: Reader, d: dict[str, Any]) -> None:
    """plan.json's diagnostics: the keys :class:`~tic3_mav.trajectory.PlanDiagnostics` reads as typed fields
    (the rest is the planner's free-form record)."""
    _optional(r, d, "diagnostics", "exact_coverage", lo=0, hi=1)
    for key in ("reason", "stage"):
        if d.get(key) is not None:
            r.string(d, "diagnostics", key)
    cut = d.get("clock_cut")
    if cut is not None and not (isinstance(cut, list) and all(isinstance(c, str) for c in cut)):
        r.err("diagnostics", f"'clock_cut' must be an array of strings, got {type_name(cut)}")
    for key in ("work", "layout", "search", "mapping", "decision_states"):
        if d.get(key) is not None and not isinstance(d[key], dict):
            r.err("diagnostics", f"'{key}' must be a table, got {type_name(d[key])}")


def _check_settings(r: Reader, s: dict[str, Any]) -> None:
    """plan.json's planner settings: each known field of the type PlannerSettings gives it (unknown ignored)."""
    defaults = PlannerSettings()
    for name, f in PlannerSettings.key_fields().items():
        if name not in s:
            continue
        v, typ, where = s[name], str(f.type), "settings"
        if v is None and "None" in typ:
            continue
        if typ.startswith("bool"):
            r.boolean(s, where, name, default=False)
        elif typ.startswith("int"):
            r.number(s, where, name, integer=True, hi=2**63 - 1)
        elif typ.startswith("float"):
            r.number(s, where, name)
        elif typ.startswith("str"):
            r.string(s, where, name)
        elif isinstance(defaults.value(name), bool | int | float | str):  # pragma: no cover - new field types
            r.err(where, f"'{name}' has an unexpected value {v!r}")


def plan_folder_settings(path: str | Path) -> dict[str, Any]:
    """firmware and tolerance_m stored in DIR/plan.json (for re-exporting the same way)."""
    doc = _read_json(Path(path) / "plan.json", PLAN_FORMAT)
    return {"firmware": doc.get("firmware"), "tolerance_m": doc.get("tolerance_m") or {}}


def load_missions(path: str | Path) -> list[Mission]:
    """The missions of a plan folder, read from its DIR/<vehicle>.plan files (scenario order), with each
    vehicle's sysid and kind from the scenario. Used by ``tic3 simulate`` and ``tic3 upload``."""
    d = Path(path)
    scenario, plan = read_plan_folder(d)
    out = []
    for tr in plan.trajectories:
        v = scenario.problem.vehicle(tr.vehicle)
        f = d / f"{v.name}.plan"
        if not f.is_file():
            raise ExportError(f"{f}: missing (re-create it with: tic3 export {d} --format plan)")
        m = read_plan(f, vehicle=v.name, sysid=v.sysid, kind=v.kind.value)
        out.append(replace(m, altitude_m=0.0 if v.kind.value == "surface" else v.altitude_m))
    return out



@dataclass(frozen=True, eq=False)
class PlanFolderCheck:
    """What :func:`check_plan_folder` read: the scenario and plan, each vehicle's mission, summary.json."""

    scenario: Scenario
    plan: Plan
    missions: tuple[Mission, ...]
    summary: dict[str, Any]


def check_plan_folder(path: str | Path) -> PlanFolderCheck:
    """Read a plan folder the way export/simulate/upload/report do (scenario.toml, plan.json,
    summary.json, every <vehicle>.plan); raises ExportError (exit 2) naming the file and the key."""
    d = Path(path)
    scenario, plan = read_plan_folder(d)
    plan_folder_settings(d)
    missions = tuple(load_missions(d))
    summary = read_summary(d)
    return PlanFolderCheck(scenario, plan, missions, summary)


def read_summary(path: str | Path) -> dict[str, Any]:
    """DIR/summary.json, with the figures commands read back from it checked (``coverage.trajectory`` /
    ``.waypoints`` fractions, ``checks[].name`` / ``.margin``); raises ExportError naming the key."""
    f = Path(path) / "summary.json"
    doc = _read_json(f, SUMMARY_FORMAT)
    r = Reader(f)
    cov = doc.get("coverage")
    if isinstance(cov, dict):
        for k in ("trajectory", "waypoints"):
            _optional(r, cov, "coverage", k, lo=0, hi=1)
    elif cov is not None:
        r.err("", f"'coverage' must be a table, got {type_name(cov)}")
    checks = doc.get("checks")
    if isinstance(checks, list):
        for i, c in enumerate(checks):
            if not isinstance(c, dict):
                r.err(f"checks[{i}]", f"must be a table, got {type_name(c)}")
                continue
            r.string(c, f"checks[{i}]", "name", required=True)
            _optional(r, c, f"checks[{i}]", "margin")
    elif checks is not None:
        r.err("", f"'checks' must be an array of tables, got {type_name(checks)}")
    if r.problems:
        raise ExportError("\n".join(r.problems))
    return doc
