"""Study results: the case folders under DIR/cases/, their rows, DIR/results.csv and DIR/results.parquet.

Each finished case is written as one folder, atomically (built under a hidden name, then renamed): the plan
folder ``tic3 plan`` wrote (and ``replay.json`` of ``tic3 simulate``), plus ``case.json`` with the case's row,
the commands run and their output. ``read_finished`` reads them back for ``--resume`` and ``tic3 report``.
Coverage comes from the commands' own exact evaluation (summary.json, replay.json), never re-estimated here.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import shutil
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from tic3_mav.batch.cases import Case
from tic3_mav.batch.run import CaseOutcome
from tic3_mav.batch.study import show_value
from tic3_mav.fileio import write_bytes_atomic, write_text_atomic

CASES_DIR = "cases"
CASE_FILE = "case.json"
CASE_FORMAT = "tic3-batch-case"

#: Columns that depend on the machine and its load (wall clocks, where it ran), not on the case: leave them
#: out when comparing two runs of a study.
WALL_COLUMNS = ("planner_runtime_s", "plan_wall_s", "simulate_wall_s", "case_wall_s", "worker", "host")

_LEAD = ("case", "key", "folder", "scenario")
_TAIL: tuple[tuple[str, str], ...] = (
    ("status", "string"), ("error", "string"), ("plan_exit", "int64"), ("simulate_exit", "int64"),
    ("method", "string"), ("plan_status", "string"),
    ("coverage_planned", "float64"), ("coverage_waypoints", "float64"), ("coverage_flown", "float64"),
    ("checks_ok", "bool"), ("failed_checks", "string"),
    ("exit_error_max_m", "float64"), ("exit_time_error_max_s", "float64"),
    ("flown_complete", "bool"), ("flown_lost", "int64"), ("flown_exit_error_max_m", "float64"),
    ("flown_exit_time_error_max_s", "float64"),
    ("planner_runtime_s", "float64"), ("plan_wall_s", "float64"), ("simulate_wall_s", "float64"),
    ("case_wall_s", "float64"), ("worker", "string"), ("host", "string"),
)


def _json_file(files: dict[str, bytes], name: str) -> dict[str, Any] | None:
    data = files.get(name)
    if data is None:
        return None
    try:
        doc = json.loads(data)
    except ValueError:
        return None
    return doc if isinstance(doc, dict) else None


def _max_abs(values: Iterable[Any]) -> float | None:
    xs = [abs(float(v)) for v in values if isinstance(v, int | float) and math.isfinite(v)]
    return max(xs) if xs else None


def case_row(case: Case, outcome: CaseOutcome) -> dict[str, Any]:
    """One results row: the case's axes, its status and error, coverage planned/flown, constraint checks,
    exit errors (m, s; the largest over the vehicles), wall times (s) and where it ran."""
    files = dict(outcome.files)
    summary = _json_file(files, "summary.json") or {}
    replay = _json_file(files, "replay.json") or {}
    row: dict[str, Any] = {"case": case.number, "key": case.key, "folder": f"{CASES_DIR}/{case.folder_name}",
                           "scenario": case.scenario_label}
    for name, v in case.axes:
        row[name] = v
    codes = {r.argv[0]: r.exit_code for r in outcome.commands if r.argv}
    walls = {r.argv[0]: r.wall_s for r in outcome.commands if r.argv}
    cov = summary.get("coverage") or {}
    checks = summary.get("checks") or []
    wchecks = summary.get("waypoint_checks") or []
    fleet = replay.get("fleet") or {}
    fchecks = replay.get("checks") or fleet.get("checks") or []
    failed = ([f"plan:{c['name']}" for c in checks if not c.get("ok")]
              + [f"waypoints:{c['name']}" for c in wchecks if not c.get("ok")]
              + [f"flown:{c['name']}" for c in fchecks if not c.get("ok")])
    if replay and not replay.get("all_complete", True):
        failed.append("flown:incomplete")
    vehicles = summary.get("vehicles") or []
    flown = replay.get("vehicles") or []
    row.update({
        "status": outcome.status,
        "error": outcome.error,
        "plan_exit": codes.get("plan"),
        "simulate_exit": codes.get("simulate"),
        "method": summary.get("method"),
        "plan_status": summary.get("status"),
        "coverage_planned": cov.get("trajectory"),
        "coverage_waypoints": cov.get("waypoints"),
        "coverage_flown": fleet.get("coverage_fraction"),
        "checks_ok": (not failed) if summary else None,
        "failed_checks": ",".join(failed),
        "exit_error_max_m": _max_abs((v.get("exit_error") or {}).get("trajectory_distance_m") for v in vehicles),
        "exit_time_error_max_s": _max_abs((v.get("exit_error") or {}).get("trajectory_time_s") for v in vehicles),
        "flown_complete": replay.get("all_complete") if replay else None,
        "flown_lost": sum(1 for v in flown if v.get("lost_t_s") is not None) if replay else None,
        "flown_exit_error_max_m": _max_abs(v.get("exit_error_m") for v in flown),
        "flown_exit_time_error_max_s": _max_abs(v.get("exit_time_error_s") for v in flown),
        "planner_runtime_s": summary.get("runtime_s"),
        "plan_wall_s": walls.get("plan"),
        "simulate_wall_s": walls.get("simulate"),
        "case_wall_s": outcome.wall_s,
        "worker": outcome.worker,
        "host": outcome.host,
    })
    for c in checks:
        row[f"check.{c['name']}"] = bool(c.get("ok"))
    for c in fchecks:
        row[f"flown_check.{c['name']}"] = bool(c.get("ok"))
    return row


def _replace_dir(tmp: Path, final: Path) -> None:
    if final.exists():
        trash = final.with_name(f".{final.name}.old-{os.getpid()}")
        os.replace(final, trash)
        os.replace(tmp, final)
        shutil.rmtree(trash, ignore_errors=True)
    else:
        os.replace(tmp, final)


def write_case(out_dir: Path, case: Case, outcome: CaseOutcome, row: dict[str, Any]) -> Path:
    """Write the case's folder DIR/cases/<name>/ atomically (all of it appears at once, or nothing)."""
    parent = out_dir / CASES_DIR
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{case.folder_name}.", suffix=".partial", dir=parent))
    try:
        for rel, data in outcome.files:
            p = tmp / rel
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_bytes(data)
        doc = {"format": CASE_FORMAT, "version": 1, "row": _jsonable(row),
               "scenario": str(case.scenario), "plan_argv": list(case.plan_argv),
               "simulate_argv": None if case.simulate_argv is None else list(case.simulate_argv),
               "commands": [asdict(r) for r in outcome.commands]}
        (tmp / CASE_FILE).write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n", encoding="utf-8")
        os.chmod(tmp, 0o755)
        final = parent / case.folder_name
        _replace_dir(tmp, final)
        return final
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _jsonable(row: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for k, v in row.items():
        if isinstance(v, tuple):
            v = list(v)
        if isinstance(v, float) and not math.isfinite(v):
            v = None
        out[k] = v
    return out


def read_finished(out_dir: Path) -> dict[str, dict[str, Any]]:
    """Rows of the finished cases under DIR/cases/ by case key (unreadable or partial folders are skipped)."""
    rows: dict[str, dict[str, Any]] = {}
    parent = out_dir / CASES_DIR
    if not parent.is_dir():
        return rows
    for p in sorted(parent.iterdir()):
        if p.name.startswith(".") or not (p / CASE_FILE).is_file():
            continue
        try:
            doc = json.loads((p / CASE_FILE).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue
        row = doc.get("row") if isinstance(doc, dict) and doc.get("format") == CASE_FORMAT else None
        if isinstance(row, dict) and isinstance(row.get("key"), str):
            rows[row["key"]] = row
    return rows


def remove_partial(out_dir: Path) -> list[Path]:
    """Remove what an interrupted run left half-built under DIR/cases/ (hidden .partial / .old folders)."""
    parent = out_dir / CASES_DIR
    gone = []
    if parent.is_dir():
        for p in parent.iterdir():
            if p.name.startswith(".") and (p.name.endswith(".partial") or ".old-" in p.name):
                shutil.rmtree(p, ignore_errors=True)
                gone.append(p)
    return gone


def columns(rows: Sequence[dict[str, Any]], axis_names: Sequence[str]) -> list[str]:
    """The results' columns: case identity, the axes (study order), status and measures, then the per-check
    columns in first-seen order."""
    base = [*_LEAD, *axis_names, *(c for c, _ in _TAIL)]
    extra: list[str] = []
    for r in rows:
        for k in r:
            if k not in base and k not in extra:
                extra.append(k)
    return base + sorted(extra, key=lambda k: (not k.startswith("check."), k))


def _arrow_type(name: str, values: list[Any]) -> str:
    known = dict(_TAIL) | {"case": "int64", "key": "string", "folder": "string", "scenario": "string"}
    if name in known:
        return known[name]
    if name.startswith(("check.", "flown_check.")):
        return "bool"
    vs = [v for v in values if v is not None]
    if vs and all(isinstance(v, bool) for v in vs):
        return "bool"
    if vs and all(isinstance(v, int) and not isinstance(v, bool) for v in vs):
        return "int64"
    if vs and all(isinstance(v, int | float) and not isinstance(v, bool) for v in vs):
        return "float64"
    return "string"


def _cell(v: Any, kind: str) -> Any:
    if v is None:
        return None
    if isinstance(v, list | tuple):
        v = show_value(tuple(v))
    if kind == "string":
        return v if isinstance(v, str) else (("true" if v else "false") if isinstance(v, bool) else str(v))
    if kind == "float64":
        return float(v)
    return v


def _csv_text(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def write_results(out_dir: Path, rows: Sequence[dict[str, Any]], axis_names: Sequence[str]) -> tuple[Path, Path]:
    """Write DIR/results.csv and DIR/results.parquet (one row per case, same columns), each atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    arrow_types = {"string": pa.string, "int64": pa.int64, "float64": pa.float64, "bool": pa.bool_}
    cols = columns(rows, [str(a) for a in axis_names])
    kinds = {c: _arrow_type(c, [r.get(c) for r in rows]) for c in cols}
    data = {c: [_cell(r.get(c), kinds[c]) for r in rows] for c in cols}
    table = pa.table({c: pa.array(data[c], type=arrow_types[kinds[c]]()) for c in cols})
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for i in range(len(rows)):
        w.writerow([_csv_text(data[c][i]) for c in cols])
    csv_path = write_text_atomic(out_dir / "results.csv", buf.getvalue())
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    pq_path = write_bytes_atomic(out_dir / "results.parquet", sink.getvalue().to_pybytes())
    with contextlib.suppress(OSError):
        os.chmod(pq_path, 0o644)
    return csv_path, pq_path
