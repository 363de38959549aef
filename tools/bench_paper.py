#!/usr/bin/env python3
"""Benchmark the planners on the paper scenario (and on 8- and 16-vehicle copies of it).

Each run is a fresh subprocess (this script with ``--worker``): it loads the scenario, builds the problem,
calls :func:`tic3_mav.plan.plan` and measures the result exactly with :func:`tic3_mav.evaluate.evaluate`.
The parent records the subprocess's wall time and peak resident memory (``os.wait4`` rusage of that child).
Prints one markdown table; a full run (no ``--quick``) also writes ``docs/benchmarks.md`` with the table,
the machine (cores, CPU model, RAM, Python) and the date.

    python tools/bench_paper.py            # every row, writes docs/benchmarks.md
    python tools/bench_paper.py --quick    # a fast subset, prints only (add --out FILE to write it)
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as dt
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "missions" / "tic3_paper.toml"
DEFAULT_OUT = ROOT / "docs" / "benchmarks.md"
TARGETS = ("paper scenario ≥ 90 % with a 10 s budget (wall ≤ 10 s) and ≥ 91 % with 60 s; 16 vehicles with "
           "10 s above the lawnmower's 60 s figure and ≥ 90 % with 60 s; tic3-paper ≥ 83 % in ≤ 83 s; peak "
           "memory ≤ 500 MB on every row; every constraint")


@dataclasses.dataclass(frozen=True)
class Run:
    """One benchmark row: which planner, which settings, on which fleet."""

    label: str
    method: str
    settings: dict[str, Any]
    time_limit_s: float
    copies: int = 1  # 1 = the paper's four vehicles; 2 = 8 vehicles; 4 = 16 vehicles
    quick: bool = False
    max_layouts: int | None = None  # lawnmower: a fixed amount of search work instead of the time limit
    growth: bool = False  # a fixed-work row for the planner-time-growth comparison
    scenario: str | None = None  # a file in missions/ instead of the paper's (copies must be 1)
    work_s: float | None = None  # a work budget (plan(work_s=...), clock-free) instead of the time limit
    cli: bool = False  # the whole command `tic3 plan SCENARIO --time-limit S` (wall = the command's, start-up included)

    @property
    def where(self) -> str:
        """The scenario column: the paper's fleet size, or the mission file's name."""
        return self.scenario.removesuffix(".toml") if self.scenario else f"paper, {4 * self.copies} vehicles"


def runs() -> list[Run]:
    """The rows: the baseline and TIC³ on the paper scenario, 8 and 16 vehicles, the small field and the two
    benchmark shapes, with a time budget and (clock-free, bit-identical) with a work budget; the refinement
    stage's contribution (layout_share 0.8); the paper's method as written."""
    stage2 = {"layout_share": 0.8}
    out: list[Run] = [
        Run("lawnmower", "lawnmower", {}, 60.0),
        Run("tic3 (10 s)", "tic3", {}, 10.0, quick=True),
        Run("tic3 plan --time-limit 10 (the command)", "tic3", {}, 10.0, quick=True, cli=True),
        Run("tic3 (work 10)", "tic3", {}, 10.0, quick=True, work_s=10.0),
        Run("tic3 (60 s)", "tic3", {}, 60.0),
        Run("tic3 (work 60)", "tic3", {}, 60.0, work_s=60.0),
        Run("tic3 + RHC refinement (work 10)", "tic3", stage2, 10.0, work_s=10.0),
        Run("tic3 receding horizon alone (work 10)", "tic3", {"layout": False}, 10.0, work_s=10.0),
        Run("tic3-paper (83 s)", "tic3-paper", {}, 83.0, quick=True),
        Run("tic3-paper (work 83)", "tic3-paper", {}, 83.0, work_s=83.0),
    ]
    for copies in (2, 4):
        out += [Run("lawnmower", "lawnmower", {}, 60.0, copies=copies),
                Run("tic3 (10 s)", "tic3", {}, 10.0, copies=copies),
                Run("tic3 (work 10)", "tic3", {}, 10.0, copies=copies, work_s=10.0),
                Run("tic3 (60 s)", "tic3", {}, 60.0, copies=copies),
                Run("tic3 + RHC refinement (work 10)", "tic3", stage2, 10.0, copies=copies, work_s=10.0)]
    for sc in ("small_field.toml", "bench_bay.toml", "bench_one_altitude.toml"):
        out += [Run("lawnmower", "lawnmower", {}, 30.0, scenario=sc),
                Run("tic3 (10 s)", "tic3", {}, 10.0, scenario=sc),
                Run("tic3 (work 10)", "tic3", {}, 10.0, scenario=sc, work_s=10.0),
                Run("tic3-paper (work 83)", "tic3-paper", {}, 83.0, scenario=sc, work_s=83.0)]
    out.append(Run("tic3 (work 10), 5 m turns", "tic3", {}, 10.0, scenario="small_field.toml", work_s=10.0))
    return out


# --- The worker (runs in the subprocess) ---------------------------------------------------------------


def scaled_problem(problem: Any, copies: int) -> Any:
    """``copies`` copies of the paper's problem side by side (x shifted by the area's width each time).

    The area grows in proportion (one rectangle ``copies`` times as wide), each copy keeps its no-fly zone
    and its four vehicles (named ``<name>_<k>`` for copy k ≥ 2, sysids offset by 4 per copy), with entries and
    exits shifted with it. Same-altitude separation applies across copies too.
    """
    if copies == 1:
        return problem
    from shapely.affinity import translate
    from shapely.geometry import box

    from tic3_mav.problem import ExitState, NoFlyZone, Pose

    minx, miny, maxx, maxy = problem.area.bounds
    width = maxx - minx
    area = box(minx, miny, minx + copies * width, maxy)
    if not math.isclose(problem.area.area, (maxx - minx) * (maxy - miny), rel_tol=1e-9):
        raise SystemExit("scaled runs expect a rectangular area (the paper's)")
    no_fly = []
    vehicles = []
    n = len(problem.vehicles)
    for k in range(copies):
        dx = k * width
        suffix = "" if k == 0 else f"_{k + 1}"
        for z in problem.no_fly:
            no_fly.append(NoFlyZone(z.name + suffix, translate(z.polygon, xoff=dx)))
        for v in problem.vehicles:
            e, x = v.entry, v.exit
            vehicles.append(dataclasses.replace(
                v, name=v.name + suffix, sysid=v.sysid + n * k,
                entry=Pose(e.x_m + dx, e.y_m, e.heading_rad, e.t_s),
                exit=ExitState(x.x_m + dx, x.y_m, x.t_s, x.heading_rad, x.distance_tolerance_m, x.time_tolerance_s)))
    return dataclasses.replace(problem, name=f"{problem.name}_x{copies}", area=area, no_fly=tuple(no_fly),
                               vehicles=tuple(vehicles))


def _stages(diag: dict[str, Any]) -> str | None:
    """What each stage of the TIC³ pipeline gave (exact coverage %): the lawnmower start, the best layout run,
    after the receding-horizon refinement (and the separation repair when it ran)."""
    lay = diag.get("layout")
    if not (isinstance(lay, dict) and lay.get("used")):
        return None
    runs_ = lay.get("runs", [])
    start = next((r.get("coverage") for r in runs_ if str(r.get("init", "")).startswith("lawnmower plan")), None)
    best_layout = max((float(r["coverage"]) for r in runs_ if r.get("ok") and "coverage" in r), default=None)
    parts = []
    if start is not None:
        parts.append(f"start {100 * float(start):.1f}")
    if best_layout is not None:
        parts.append(f"layout {100 * best_layout:.1f}")
    if "separation_repair" in lay:
        parts.append(f"repair {100 * float(lay['separation_repair'].get('coverage', 0)):.1f}")
    rhc = lay.get("rhc_refinement")
    if isinstance(rhc, dict):
        gain = float(rhc.get("coverage", 0.0)) - float(lay.get("coverage", 0.0))
        parts.append(f"RHC {100 * gain:+.1f} ({rhc.get('replans', 0)} re-plans)")
    return " → ".join(parts)


def _work(diag: dict[str, Any]) -> str | None:
    """How much search the planner did (its own diagnostics), to explain run-to-run differences."""
    lay = diag.get("layout")
    if isinstance(lay, dict) and lay.get("used"):
        its = sum(int(r.get("iterations", 0)) for r in lay.get("runs", []))
        rhc = lay.get("rhc_refinement", {})
        kept = ", ".join(rhc.get("kept_for", [])) or "none kept"
        return (f"{len(lay.get('runs', []))} layout runs ({its:,} annealing iterations), "
                f"{rhc.get('replans', 0)} receding-horizon re-plans ({kept})")
    if "layouts_tried" in diag:
        cut = " (cut short by the time limit)" if diag.get("stopped_by") == "time" else ""
        return f"{int(diag['layouts_tried'])} layouts{cut}"
    search = diag.get("search")
    if isinstance(search, dict) and "variants_tried" in search:
        return f"{int(search['variants_tried'])} variants"
    if "stages" in diag:
        return f"{diag['stages']} stages"
    return None


def worker(spec: dict[str, Any]) -> dict[str, Any]:
    t_import = time.perf_counter()
    from tic3_mav.evaluate import evaluate
    from tic3_mav.problem import PLANNER_KEYS
    from tic3_mav.scenario import load_scenario

    problem = load_scenario(spec["scenario"]).problem
    problem = scaled_problem(problem, int(spec["copies"]))
    if spec.get("turn_radius_m") is not None:
        problem = dataclasses.replace(problem, vehicles=tuple(
            dataclasses.replace(v, turn_radius_m=float(spec["turn_radius_m"])) for v in problem.vehicles))
    known = set(PLANNER_KEYS)
    unknown = sorted(set(spec["settings"]) - known)
    if unknown:
        return {"error": f"planner settings not known to this version: {', '.join(unknown)}"}
    problem = problem.with_planner(method=spec["method"], time_limit_s=spec["time_limit_s"], **spec["settings"])
    try:
        from tic3_mav.plan import plan
    except ImportError as exc:
        return {"error": f"tic3_mav.plan.plan not importable: {exc}"}
    if spec["method"] == "tic3":
        try:
            import tic3_mav.plan.rhc  # noqa: F401
        except ImportError:
            return {"missing": "the TIC³ planner (tic3_mav/plan/rhc.py) is not committed yet"}
    t0 = time.perf_counter()
    if spec.get("max_layouts") is not None:
        from tic3_mav.plan.lawnmower.search import plan_lawnmower
        from tic3_mav.plan.termination import Budget

        result = plan_lawnmower(problem, Budget.from_limits(time_limit_s=spec["time_limit_s"]),
                                max_layouts=spec["max_layouts"])
    elif spec.get("work_s") is not None:
        result = plan(problem, time_limit_s=spec["time_limit_s"], work_s=spec["work_s"])
    else:
        result = plan(problem, time_limit_s=spec["time_limit_s"])
    plan_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    ev = evaluate(problem, result.trajectories)
    eval_s = time.perf_counter() - t1
    return {
        "vehicles": len(problem.vehicles),
        "area_km2": problem.area_m2 / 1e6,
        "plan_s": plan_s,
        "eval_s": eval_s,
        "startup_s": t0 - t_import,
        "status": str(result.status),
        "coverage": ev.coverage_fraction,
        "planner_estimate": float(result.coverage_fraction[-1]) if len(result.coverage_fraction) else None,
        "work": _work(result.diagnostics.as_dict()),
        "stages": _stages(result.diagnostics.as_dict()),
        "ceiling": problem.sweep_ceiling_fraction,
        "failed": [c.name for c in ev.checks if not c.ok],
        "checks": len(ev.checks),
        "min_separation_m": ev.min_separation_m,
        "per_vehicle": ev.per_vehicle_fraction,
    }


# --- The parent ---------------------------------------------------------------------------------------


def run_cli(run: Run, path: Path, python: str) -> dict[str, Any]:
    """A ``cli`` row: the ``tic3`` console script beside ``python`` plans into a temporary folder; wall time is
    the whole command's (interpreter start-up, planning, exact evaluation, missions, files); coverage and checks
    are from its summary.json."""
    tic3 = Path(python).with_name("tic3")
    with tempfile.TemporaryDirectory() as tmp, tempfile.TemporaryFile(mode="w+") as errf:
        t0 = time.perf_counter()
        proc = subprocess.Popen([str(tic3), "plan", str(path), "--time-limit", f"{run.time_limit_s:g}", "--out",
                                 str(Path(tmp) / "plan"), "--json"], stdout=subprocess.PIPE, stderr=errf, cwd=ROOT,
                                text=True)
        assert proc.stdout is not None
        out = proc.stdout.read()
        proc.stdout.close()
        _pid, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
        wall = time.perf_counter() - t0
        res: dict[str, Any] = {"wall_s": wall, "returncode": proc.returncode,
                               "peak_rss_mb": usage.ru_maxrss / 1024.0, "cpu_s": usage.ru_utime + usage.ru_stime}
        try:
            doc = json.loads(out)
        except json.JSONDecodeError:
            errf.seek(0)
            res["error"] = f"exit {proc.returncode}: {(errf.read().strip().splitlines() or ['no output'])[-1][:160]}"
            return res
    cov = doc.get("coverage", {})
    from tic3_mav.scenario import load_scenario

    problem = load_scenario(path).problem
    res.update({"plan_s": float(doc.get("planning_wall_s", math.nan)), "status": str(doc.get("status")),
                "coverage": float(cov.get("trajectory", math.nan)),
                "planner_estimate": cov.get("planner_estimate"), "ceiling": problem.sweep_ceiling_fraction,
                "failed": [c["name"] for c in doc.get("checks", []) if not c.get("ok")],
                "stages": f"planner budget {doc.get('planning_budget_s', '?')} s of {run.time_limit_s:g} s"})
    return res


def run_one(run: Run, *, scenario: Path, python: str) -> dict[str, Any]:
    path = ROOT / "missions" / run.scenario if run.scenario else scenario
    if run.cli:
        return run_cli(run, path, python)
    spec = {"scenario": str(path), "method": run.method, "settings": run.settings,
            "time_limit_s": run.time_limit_s, "copies": run.copies, "max_layouts": run.max_layouts,
            "work_s": run.work_s, "turn_radius_m": 5.0 if "5 m turns" in run.label else None}
    t0 = time.perf_counter()
    with tempfile.TemporaryFile(mode="w+") as errf:
        proc = subprocess.Popen([python, str(Path(__file__).resolve()), "--worker", json.dumps(spec)],
                                stdout=subprocess.PIPE, stderr=errf, cwd=ROOT, text=True)
        assert proc.stdout is not None
        out = proc.stdout.read()
        proc.stdout.close()
        # wait4 reaps this very child and returns its own rusage: its peak RSS, not the running maximum
        # over all children that getrusage(RUSAGE_CHILDREN) keeps.
        _pid, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
        wall = time.perf_counter() - t0
        errf.seek(0)
        err = errf.read()
    res: dict[str, Any] = {"wall_s": wall, "returncode": proc.returncode,
                           "peak_rss_mb": usage.ru_maxrss / 1024.0, "cpu_s": usage.ru_utime + usage.ru_stime}
    line = next((ln for ln in reversed(out.splitlines()) if ln.startswith("{")), None)
    if proc.returncode != 0 or line is None:
        tail = (err.strip().splitlines() or ["no output"])[-1]
        res["error"] = f"exit {proc.returncode}: {tail[:160]}"
        return res
    child = json.loads(line)
    child["self_peak_rss_mb"] = child.pop("peak_rss_mb", None)
    res.update(child)
    return res


def _fmt_row(run: Run, r: dict[str, Any]) -> str:
    fleet = run.where
    settings = ", ".join(f"{k}={v}" for k, v in run.settings.items()) or "scenario defaults"
    if run.max_layouts is not None:
        settings += f", {run.max_layouts} layouts"
    if run.work_s is not None:
        settings += f", work {run.work_s:g} (no clock)"
    else:
        settings += ", no time limit" if run.time_limit_s >= 3600 else f", limit {run.time_limit_s:g} s"
    if "missing" in r:
        return f"| {fleet} | {run.label} | {settings} | — | — | — | — | — | — | — | not run: {r['missing']} | — |"
    if "error" in r:
        return (f"| {fleet} | {run.label} | {settings} | — | — | — | — | {r['wall_s']:.1f} | — | — | "
                f"error: {r['error']} | — |")
    cov = 100 * r["coverage"]
    est = r.get("planner_estimate")
    est_s = "—" if est is None else f"{100 * est:.1f}"
    of_ceiling = 100 * r["coverage"] / r["ceiling"] if r["ceiling"] > 0 else math.nan
    ok = "all ok" if not r["failed"] else "FAIL: " + ", ".join(r["failed"])
    rss = r.get("peak_rss_mb", math.nan)
    cpu = r.get("cpu_s")
    cpu_s = "—" if cpu is None else f"{cpu:.1f}"
    return (f"| {fleet} | {run.label} | {settings} | {cov:.1f} | {of_ceiling:.1f} | {est_s} | {r['plan_s']:.1f} | "
            f"{r['wall_s']:.1f} | {cpu_s} | {rss:.0f} | {ok} ({r['status']}) | {r.get('stages') or '—'} |")


HEADER = ("| scenario | method | settings | coverage % (exact) | % of ceiling | planner's estimate % | plan s |"
          " wall s | CPU s | peak RSS MB | constraints (status) | stages (exact %) |\n"
          "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---|---|")


def machine() -> dict[str, str]:
    cpu = "unknown"
    try:
        for ln in Path("/proc/cpuinfo").read_text().splitlines():
            if ln.startswith("model name"):
                cpu = ln.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    ram = "unknown"
    try:
        for ln in Path("/proc/meminfo").read_text().splitlines():
            if ln.startswith("MemTotal"):
                ram = f"{int(ln.split()[1]) / 1024 / 1024:.1f} GiB"
                break
    except OSError:
        pass
    try:
        nproc = subprocess.run(["nproc"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        nproc = str(len(os.sched_getaffinity(0)))
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    return {"cores (nproc)": nproc, "CPU": cpu, "RAM": ram, "Python": platform.python_version(),
            "OS": f"{platform.system()} {platform.release()}", "load average at start": load}


def git_rev() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=ROOT, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def dirty_files() -> list[str]:
    """Planner source files with uncommitted changes (the benchmark runs the working tree)."""
    try:
        out = subprocess.run(["git", "status", "--porcelain", "--", "tic3_mav"], capture_output=True, text=True,
                             cwd=ROOT, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return []
    return [ln[3:] for ln in out.splitlines() if ln.strip()]


def render(rows: list[tuple[Run, dict[str, Any]]], *, quick: bool, info: dict[str, str], started: str,
           notes: list[str]) -> str:
    table = "\n".join([HEADER, *(_fmt_row(run, r) for run, r in rows)])
    mach = "\n".join(f"- {k}: {v}" for k, v in info.items())
    paper = [r for run, r in rows if run.copies == 1 and not run.scenario and "coverage" in r]
    lines = [
        "# Benchmarks",
        "",
        f"Produced by `python tools/bench_paper.py{' --quick' if quick else ''}` on {started} (UTC), "
        f"commit {git_rev()}. Scenario: `missions/tic3_paper.toml` (400 × 300 km, one no-fly zone, four "
        "vehicles); 8 and 16 vehicles are 2 and 4 copies of it side by side (area 2× and 4×, see "
        "`scaled_problem` in the script).",
        "",
        "Coverage is exact (`tic3_mav.evaluate`: paths buffered by their footprints, union ∩ Ω, area). "
        "The ceiling is Σ 2·r·v·T / |Ω| (95.9 % for the paper's fleet): no plan can pass it by much. "
        "*plan s* is the `plan()` call; *wall s* the whole fresh subprocess (imports, scenario, planning, "
        "exact evaluation); *peak RSS* the subprocess's maximum resident memory; *planner's estimate* is the "
        "planner's own (cell/raster) coverage count, shown beside the exact figure.",
        "",
        f"Targets (issue 3): {TARGETS}.",
        "",
        table,
        "",
        "## What the rows are",
        "",
        "- **lawnmower** (`tic3_mav/plan/lawnmower.py`): what a QGroundControl Survey user would fly, done "
        "carefully. Ω is split among the vehicles in proportion to 2·r·v·T by guillotine cuts (strips, "
        "two-level splits, one vehicle along an edge); each vehicle flies boustrophedon lanes at most 2r apart "
        "with Dubins turns, leaves its lanes when the shortest no-fly-avoiding route to its exit would "
        "otherwise be late, and loiters if early. A seeded search (cut order and direction, region sizes, lane "
        "direction and order, lane-end inset) scores layouts on a raster and measures the best three exactly.",
        "- **tic3** (`tic3_mav/plan/tic3.py`): the global layout stage (`plan/layout/`: guide routes for the whole "
        "fleet chosen together by seeded simulated annealing on a raster of Ω, compiled loop, started from a quick "
        "lawnmower plan, the best continued with low-temperature reheats; flown as Dubins legs with the timed "
        "final approach, measured exactly) with the whole budget by default. *+ RHC refinement* gives 20 % of "
        "it to the paper's receding-horizon IP re-planning one vehicle at a time against the others (kept only "
        "if the exact coverage grows), the previous default: the *stages* column shows what each stage added "
        "(the lawnmower start, the best layout run, the refinement). *receding horizon alone* (`layout = "
        "false`) is the receding-horizon search with this planner's additions and no layout.",
        "- **tic3-paper** (`tic3_mav/plan/paper.py`): the paper's Sec. III as written (common stage times, one IP "
        "per stage over the fleet), see docs/planner.md and docs/paper_reproduction.md.",
        "- **time and work budgets**: *(10 s)* is a wall-clock budget (the clock stops the stages at their share "
        "of it on a loaded machine, and the plan says how much of the planned work it did); *(work 10)* is the "
        "work the cost model sizes for 10 s of the reference machine with no clock at all: bit-identical on "
        "any machine, so it shows the planner's quality independent of the load. *CPU s* is the CPU time "
        "(user + system) `os.wait4` reports for the row's process; Linux counts its finished worker processes "
        "in it, so it is about what an idle 2-core machine would need.",
        "- **the command**: `tic3 plan SCENARIO --time-limit 10 --out TMP --json` as a user runs it; *wall s* is the "
        "whole command (interpreter start-up, planning, exact evaluation, missions, plan folder, MCAP), *plan s* "
        "its planning, the stages column the planner's share of the 10 s (docs/planner.md).",
        "- **other scenarios**: `small_field` (three quads, L-shaped field with a pond), `bench_bay` (a concave bay "
        "with two lakes and three islands, two UAVs at different altitudes and a USV), `bench_one_altitude` "
        "(five UAVs at one altitude entering 6 km apart); *5 m turns* is the small field with every turn radius "
        "set to 5 m.",
        "",
        "## Machine",
        "",
        mach,
        "",
        "The machine is shared with other jobs while this runs, so wall times are pessimistic and vary by a few "
        "seconds between runs.",
    ]
    dirty = dirty_files()
    if dirty:
        notes = [*notes, "The working tree had uncommitted changes in " + ", ".join(dirty)
                 + " when this ran (the numbers are for that state)."]
    if paper or notes:
        lines += ["", "## Notes", ""]
    lines += [f"- {n}" for n in notes]
    return "\n".join(lines) + "\n"


def auto_notes(rows: list[tuple[Run, dict[str, Any]]]) -> list[str]:
    notes = []
    base = [r for run, r in rows if run.copies == 1 and not run.scenario and run.method == "lawnmower"
            and "coverage" in r]
    tic = [(run, r) for run, r in rows if run.copies == 1 and not run.scenario and run.method.startswith("tic3")
           and "coverage" in r]
    if base:
        b = max(x["coverage"] for x in base)
        notes.append(f"Best lawnmower on the paper scenario: {100 * b:.1f} %.")
        for run, r in tic:
            notes.append(f"{run.label}: {100 * (r['coverage'] - b):+.1f} points over the best lawnmower.")
    work = [f"{run.label} ({run.where}): {r['work']}" for run, r in rows if r.get("work")]
    if work:
        notes.append("Search work done within each budget (anytime planners: more work on a less loaded machine): "
                     + "; ".join(work) + ".")
    missing = [run.label for run, r in rows if "missing" in r]
    if missing:
        notes.append("Not run because the TIC³ planner is not committed yet: " + ", ".join(missing) + ".")
    errors = [f"{run.label} ({run.where}): {r['error']}" for run, r in rows if "error" in r]
    notes += [f"Error: {e}" for e in errors]
    for method in ("lawnmower", "tic3"):
        grow = sorted(((run.copies, r) for run, r in rows if run.growth and run.method == method and "plan_s" in r),
                      key=lambda cr: cr[0])
        if len(grow) >= 2:
            label = next(run.label for run, _ in rows if run.growth and run.method == method)
            steps = " → ".join(f"{r['plan_s']:.1f} s ({4 * c} vehicles)" for c, r in grow)
            base_s = grow[0][1]["plan_s"]
            ratio = ", ".join(f"{r['plan_s'] / base_s:.1f}× at {4 * c}" for c, r in grow[1:]) if base_s > 0 else ""
            notes.append(f"Planning time growth, {label} (fixed work): {steps}; {ratio}.")
    return notes


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="only the fast rows (a few minutes); prints only")
    ap.add_argument("--out", type=Path, help=f"markdown file to write (default {DEFAULT_OUT.relative_to(ROOT)}"
                    " for a full run, none for --quick)")
    ap.add_argument("--no-write", action="store_true", help="print the table only")
    ap.add_argument("--only", help="comma-separated substrings: run only rows whose label contains one")
    ap.add_argument("--scenario", type=Path, default=SCENARIO, help="scenario file (default: the paper's)")
    ap.add_argument("--python", default=sys.executable, help="interpreter for the worker subprocesses")
    ap.add_argument("--note", action="append", default=[], help="extra note line for the markdown file")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        spec = json.loads(args.worker)
        res = worker(spec)
        import resource

        res["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        print(json.dumps(res))
        return 0
    started = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M")
    info = machine()
    todo = [r for r in runs() if r.quick or not args.quick]
    if args.only:
        keys = [k.strip() for k in args.only.split(",") if k.strip()]
        todo = [r for r in todo if any(k in f"{r.label} x{r.copies} {r.where}" for k in keys)]
    rows: list[tuple[Run, dict[str, Any]]] = []
    print(HEADER, flush=True)
    for run in todo:
        r = run_one(run, scenario=args.scenario, python=args.python)
        rows.append((run, r))
        print(_fmt_row(run, r), flush=True)
    out = args.out if args.out is not None else (None if args.quick else DEFAULT_OUT)
    if out is not None and not args.no_write:
        from tic3_mav.fileio import write_text_atomic

        text = render(rows, quick=args.quick, info=info, started=started, notes=[*auto_notes(rows), *args.note])
        write_text_atomic(out, text)
        print(f"\nwrote {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
