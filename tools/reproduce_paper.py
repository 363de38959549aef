#!/usr/bin/env python
"""Rerun the seed paper's Section IV experiment and write docs/paper_reproduction.md.

Runs missions/tic3_paper.toml with budgets that correspond to the paper's two results (long planning,
~90 % in 61 min; fast, ~83 % in 83 s), with our defaults, with the receding horizon alone (no global
layout stage) and with the lawnmower baseline. Coverage is measured exactly from the planned paths
(tic3_mav.evaluate), never from the planner's cells. Pictures go to docs/img/. A planner that is not in
this build is reported as "not available", never faked.

    python tools/reproduce_paper.py                 # all runs, default budgets
    python tools/reproduce_paper.py --long-limit-s 300 --only paper-fast,lawnmower
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tic3_mav.evaluate import evaluate  # noqa: E402
from tic3_mav.fileio import write_bytes_atomic, write_text_atomic  # noqa: E402
from tic3_mav.problem import PLANNER_KEYS  # noqa: E402
from tic3_mav.report import ReportInput, coverage_map_png, coverage_time_png, summarise  # noqa: E402
from tic3_mav.scenario import Scenario, load_scenario  # noqa: E402

PAPER_LONG = (0.90, 61 * 60.0)
PAPER_FAST = (0.83, 83.0)


@dataclass
class Run:
    key: str
    label: str
    method: str
    changes: dict[str, Any]
    time_limit_s: float
    paper: tuple[float, float] | None = None
    result: dict[str, Any] = field(default_factory=dict)


def runs(args: argparse.Namespace, defaults_limit_s: float) -> list[Run]:
    return [
        Run("paper-long", "long planning (paper Fig. 4)", "tic3", {}, args.long_limit_s, PAPER_LONG),
        Run("paper-fast", "fast planning (paper Fig. 5)", "tic3", {}, args.fast_limit_s, PAPER_FAST),
        Run("paper-fast-83s", "the paper's 83 s", "tic3", {}, PAPER_FAST[1], PAPER_FAST),
        Run("default", "our defaults (scenario's [planner])", "tic3", {}, defaults_limit_s),
        Run("rhc-alone", "receding horizon alone (no global layout), horizon 4", "tic3",
            {"layout": False, "horizon_steps": args.long_horizon}, defaults_limit_s),
        Run("lawnmower", "lawnmower baseline (QGC Survey-style)", "lawnmower", {}, args.lawnmower_limit_s),
        Run("paper-method-eq19", "the paper's method as written (tic3-paper, eq. 19 cells only), the paper's 83 s",
            "tic3-paper", {"centre_rule": False}, PAPER_FAST[1], PAPER_FAST),
        Run("paper-method", "the paper's method with the centre rule in its search (tic3-paper), the paper's 83 s",
            "tic3-paper", {}, PAPER_FAST[1], PAPER_FAST),
        Run("paper-method-long", "the paper's method with the centre rule in its search (tic3-paper), long planning",
            "tic3-paper", {},
            args.long_limit_s, PAPER_LONG),
    ]


def planner_available(method: str) -> str | None:
    """None when ``tic3_mav.plan.plan`` can run ``method`` in this build, else the reason."""
    try:
        from tic3_mav.plan import plan  # noqa: F401
    except ImportError as e:
        return f"tic3_mav.plan.plan is not in this build ({e})"
    if method == "lawnmower":
        try:
            import tic3_mav.plan.lawnmower
        except ImportError as e:
            return f"the lawnmower planner is not in this build ({e})"
    else:
        try:
            import tic3_mav.plan.rhc  # noqa: F401
        except ImportError as e:
            return f"the TIC3 receding-horizon planner is not in this build ({e})"
    return None


def do_run(run: Run, scenario: Scenario, img_dir: Path, *, work: bool = False) -> dict[str, Any]:
    why = planner_available(run.method)
    if why is not None:
        return {"available": False, "reason": why}
    from tic3_mav.plan import plan as plan_fn

    known = set(PLANNER_KEYS)
    changes = {k: v for k, v in run.changes.items() if k in known}
    problem = scenario.problem.with_planner(method=run.method, time_limit_s=run.time_limit_s, **changes)
    t0 = time.perf_counter()
    try:
        plan = plan_fn(problem, time_limit_s=run.time_limit_s, work_s=run.time_limit_s if work else None)
    except Exception as e:  # report any failure honestly in the table
        return {"available": True, "error": f"{type(e).__name__}: {e}", "trace": traceback.format_exc(limit=3),
                "wall_s": time.perf_counter() - t0}
    wall = time.perf_counter() - t0
    ev = evaluate(problem, plan.trajectories)
    inp = ReportInput(f"{scenario.name} - {run.label}", problem, plan)
    summ = summarise(inp)
    map_png = img_dir / f"paper_{run.key}_map.png"
    time_png = img_dir / f"paper_{run.key}_time.png"
    write_bytes_atomic(map_png, coverage_map_png(inp))
    write_bytes_atomic(time_png, coverage_time_png(inp, summ))
    return {
        "available": True, "status": plan.status.value, "wall_s": wall, "runtime_s": plan.runtime_s,
        "measured_utc": dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M"),
        "load_1min": round(os.getloadavg()[0], 1),
        "coverage_fraction": ev.coverage_fraction, "planner_coverage_fraction": summ.planner_coverage_fraction,
        "ceiling_fraction": problem.sweep_ceiling_fraction, "all_ok": ev.all_ok,
        "checks": [{"name": c.name, "ok": c.ok, "detail": c.detail} for c in ev.checks],
        "per_vehicle_fraction": ev.per_vehicle_fraction,
        "settings": {k: getattr(plan.settings, k) for k in ("method", "horizon_steps", "step_s", "transition_s",
                                                           "curvature_levels", "time_limit_s", "seed", "solver")
                     if hasattr(plan.settings, k)},
        "map_png": str(map_png.relative_to(img_dir.parent)), "time_png": str(time_png.relative_to(img_dir.parent)),
        "timeline_t_s": summ.timeline.t_s.tolist() if summ.timeline else [],
        "timeline_fleet": summ.timeline.fleet.tolist() if summ.timeline else [],
    }


def compare_png(rs: list[Run], ceiling: float) -> bytes | None:
    """Fleet coverage over mission time for every run that produced a plan, with the paper's two figures."""
    import io

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    done = [r for r in rs if r.result.get("timeline_t_s")]
    if not done:
        return None
    fig = Figure(figsize=(9.5, 4.8), dpi=110)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0.08, 0.12, 0.6, 0.78))
    styles = ["#0072B2", "#009E73", "#9467BD", "#8C564B", "#17BECF"]
    for i, r in enumerate(done):
        res = r.result
        ax.plot([t / 60 for t in res["timeline_t_s"]], [100 * f for f in res["timeline_fleet"]],
                color=styles[i % len(styles)], lw=2.2,
                label=f"{r.label.split(' (')[0]}: {100 * res['coverage_fraction']:.1f} %")
    ax.axhline(100 * ceiling, color="#D62728", ls="--", lw=1.2, label=f"sweep ceiling {100 * ceiling:.1f} %")
    ax.axhline(90, color="#555555", ls=":", lw=1.2, label="paper, long horizon: ≈ 90 %")
    ax.axhline(83, color="#999999", ls=":", lw=1.2, label="paper, fast: ≈ 83 %")
    ax.set_ylim(0, 105)
    ax.set_xlim(0, None)
    ax.set_xlabel("mission time (min)")
    ax.set_ylabel("area of Ω covered (%, exact)")
    ax.set_title("tic3_paper: fleet coverage over mission time, all runs", loc="left", fontsize=11)
    ax.grid(True, color="#DDDDDD", lw=0.5)
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8.5, frameon=False)
    buf = io.BytesIO()
    canvas.print_png(buf)
    return buf.getvalue()


def machine() -> str:
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        import pulp

        solver = f"PuLP {pulp.__version__} with CBC"
    except Exception:
        solver = "PuLP not importable"
    return (f"{os.cpu_count()} cores ({cpu}), {platform.system()} {platform.release()}, Python "
            f"{platform.python_version()}, {solver}; the machine was shared with other jobs while measuring")


def _pct(f: float | None) -> str:
    return "–" if f is None else f"{100 * f:.1f} %"


def _secs(s: float | None) -> str:
    if s is None:
        return "–"
    return f"{s / 60:.0f} min" if s >= 600 else f"{s:.0f} s" if s >= 10 else f"{s:.1f} s"


def reading(rs: list[Run]) -> list[str]:
    """Plain sentences comparing the measured rows with the paper's figures and with the baseline."""
    got = {r.key: r.result for r in rs if r.result.get("available") and "error" not in r.result}
    out: list[str] = []
    for key, (pc, pt) in (("paper-long", PAPER_LONG), ("paper-fast", PAPER_FAST), ("paper-fast-83s", PAPER_FAST)):
        if key in got:
            c, w = got[key]["coverage_fraction"], got[key]["wall_s"]
            gap = 100 * (c - pc)
            out.append(f"- {next(r.label for r in rs if r.key == key)}: {100 * c:.1f} % in {_secs(w)}, "
                       f"{abs(gap):.1f} points {'above' if gap >= 0 else 'below'} the paper's ≈ {100 * pc:.0f} % "
                       f"(paper: {_secs(pt)} of planning; ours {w / pt:.2g}× that time).")
    for key, (pc, _pt) in (("paper-method-eq19", PAPER_FAST), ("paper-method", PAPER_FAST),
                           ("paper-method-long", PAPER_LONG)):
        if key in got:
            c, w = got[key]["coverage_fraction"], got[key]["wall_s"]
            gap = 100 * (c - pc)
            kind = "work" if got[key].get("budget") == "work" else "budget"
            out.append(f"- {next(r.label for r in rs if r.key == key)}: {100 * c:.1f} % in {_secs(w)} ({kind}), "
                       f"{abs(gap):.1f} points {'above' if gap >= 0 else 'below'} the paper's ≈ {100 * pc:.0f} %"
                       + (" (target ≥ 83 % in ≤ 83 s: missed)." if key != "paper-method-long" and c < 0.83 else "."))
    if got.get("rhc-alone", {}).get("status") == "timeout":
        out.append("- The receding horizon alone ran past its 60 s budget on the loaded machine and was cut by the "
                   "clock (status timeout, every constraint still kept); its work-budget figure is in "
                   "docs/benchmarks.md.")
    tic3 = [k for k in ("paper-long", "default", "paper-fast", "paper-fast-83s") if k in got]
    if tic3 and "lawnmower" in got:
        best = max(tic3, key=lambda k: got[k]["coverage_fraction"])
        d = 100 * (got[best]["coverage_fraction"] - got["lawnmower"]["coverage_fraction"])
        out.append(f"- Against the lawnmower baseline ({100 * got['lawnmower']['coverage_fraction']:.1f} %), the best "
                   f"TIC³ row is {abs(d):.1f} points {'better' if d >= 0 else 'worse'}"
                   + (" (issue 3 asks for at least 5)." if d < 5 else "."))
    missing = [r for r in rs if r.key not in got]
    if missing:
        out.append("- Not measured: " + "; ".join(
            f"{r.label} ({r.result.get('reason') or r.result.get('error', '')})" for r in missing) + ".")
    return ["Reading the table:", "", *out] if out else []


def write_doc(path: Path, scenario: Scenario, rs: list[Run], machine_desc: str, started: str,
              notes: list[str] | None = None) -> None:
    p = scenario.problem
    ceil = p.sweep_ceiling_fraction
    when = sorted({r.result["measured_utc"] for r in rs if r.result.get("measured_utc")})
    measured = f", runs measured {when[0]}" + (f" to {when[-1]}" if len(when) > 1 else "") if when else ""
    lines = [
        "# Reproducing the paper's Section IV experiment",
        "",
        f"Generated by `python tools/reproduce_paper.py` on {started} (UTC){measured}. "
        "Scenario: `missions/tic3_paper.toml` "
        f"(400 × 300 km, one 34 × 179 km no-fly zone, uav1, uav2, usv, tactical). Coverage is measured **exactly** "
        "from the planned paths (each path buffered by its footprint radius, union, ∩ Ω; `tic3_mav.evaluate`), "
        "not from the planner's cells. The fleet's sweep capacity Σ 2·r·v·T is "
        f"{100 * ceil:.1f} % of Ω, a ceiling no plan can pass; *of ceiling* is coverage divided by it.",
        "",
        f"Machine: {machine_desc}.",
        "",
        "| run | settings | paper coverage | paper runtime | our coverage (exact) | of ceiling | our wall time "
        "| constraints | status |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rs:
        res = r.result
        paper_cov = f"≈ {100 * r.paper[0]:.0f} %" if r.paper else "–"
        paper_rt = _secs(r.paper[1]) if r.paper else "–"
        sett = ", ".join(f"{k} {v}" for k, v in r.changes.items()) or "scenario defaults"
        kind = "work" if res.get("budget") == "work" else "budget"
        sett += f", {kind} {_secs(r.time_limit_s)}" + (" (no clock)" if kind == "work" else "")
        if not res.get("available", False):
            lines.append(f"| {r.label} | {sett} | {paper_cov} | {paper_rt} | not available | – | – | – | "
                         f"{res.get('reason', 'not run')} |")
            continue
        if "error" in res:
            lines.append(f"| {r.label} | {sett} | {paper_cov} | {paper_rt} | failed | – | {_secs(res['wall_s'])} "
                         f"| – | {res['error'].replace('|', '/')} |")
            continue
        cov = res["coverage_fraction"]
        bad = [c["name"] for c in res["checks"] if not c["ok"]]
        lines.append(f"| {r.label} | {sett} | {paper_cov} | {paper_rt} | **{_pct(cov)}** | {_pct(cov / ceil)} | "
                     f"{_secs(res['wall_s'])} | {'all satisfied' if not bad else 'FAILED: ' + ', '.join(bad)} "
                     f"| {res['status']} |")
    when_rows = [f"{r.label} {r.result['measured_utc']}"
                 + (f" (load {r.result['load_1min']:g})" if r.result.get("load_1min") is not None else "")
                 for r in rs if r.result.get("measured_utc")]
    if when_rows:
        lines += ["", "Measured (UTC; the 1-minute load average of this 2-core machine within a minute of the run's "
                  "end, where recorded: time-budget rows depend on it, work-budget rows do not): "
                  + "; ".join(when_rows) + "."]
    lines += [f"\n{n}" for n in notes or []]
    lines += ["", *reading(rs)]
    lines += [
        "",
        "The paper reports about 90 % coverage after 61 min of planning (Fig. 4) and a faster solution: its "
        "text says \"80 % coverage and 83 seconds\", the caption of Fig. 5 says 83 %; we compare with 83 %. "
        "The paper's two runs differ in the planning horizon; its settings are not stated beyond that. Our TIC³ "
        "planner adds a global layout stage (guide routes for the whole fleet chosen together, then the receding-"
        "horizon IP re-plans against them), so our \"long\" and \"fast\" rows differ only in the time budget; "
        "the \"receding horizon alone\" row is the receding-horizon stage with this planner's additions "
        "(regions, cost-to-go, per-vehicle steps) and no layout. The **tic3-paper** rows are the paper's method as "
        "written (`--method tic3-paper`, docs/planner.md lists its few deviations): common stage times for the "
        "fleet, one IP per stage over all vehicles, the terminal cost alone as the long-range term; its long row "
        "has the same settings with a 300 s budget (its settings search has 16 candidates, all of which fit). Our TIC³ "
        "planner sizes its search from the budget before it starts (so that a run is deterministic), and "
        "may finish before the budget is spent: the wall-time column is what it used.",
        "",
        "Why the paper's method falls short of the paper's figures here: its only long-range term is the "
        "terminal cost, which is zero while a vehicle has more than t_safe of slack, so each vehicle sweeps "
        "greedily what its short horizon sees (H steps of δ, about 45 km for a UAV, 22 km for the tactical UAV). "
        "Over open ground every direction sees the same fresh area, so nothing in the objective prefers a sweep "
        "beside the last one to a diagonal across the open: the vehicles cut the area into triangles, zigzags and "
        "loops, cross ground others will see, and leave gaps that no later stage is drawn to (the tie-break only "
        "breaks ties). The corridor claims (docs/planner.md) remove the part of the double cover the slow USV "
        "cannot avoid (61.7 -> 65.6 %, 2026-12-16); the settings search over the numbers the paper leaves open "
        "(per-vehicle steps: the USV steps 23 stage periods) gives 72.2 % with the paper's cell rule (eq. 19), "
        "the *eq. 19 cells only* row. **The cell rule.** Eq. 19 counts a cell as seen when its whole disk lies "
        "inside the footprint, so a UAV pass 30 km wide is planned as one 23 km wide (R − r with r = 3.5 km): "
        "the strips along each pass's edges stay \"unseen\" in the planner's map and draw later passes back "
        "over ground that was seen. Counting a cell when its centre is inside (the *centre rule*, "
        "`cell_inset = 0`, a deviation listed in docs/planner.md) raised the mean of six single runs "
        "(2026-12-25, work budgets) from 68.4 to 74.3 % here and from 47.2 to 51.2 % on bench_bay; the search "
        "tries it second and fourth (after the scenario's own settings) and keeps whichever plan is better. "
        "**Where the rest goes** (the 75.2 % centre-rule plan, exact areas): the swaths add up to 86.9 % of Ω, "
        "so 11.7 points are seen twice, 7.1 of them by uav2 over ground the USV reaches later and 3.7 by the "
        "tactical UAV over the USV's; the tactical UAV sees 7.2 % of Ω where its sweep capacity is 13.3 %, "
        "because everything within its 22 km look-ahead is seen, claimed or about to be seen by the USV. "
        "**Tried on 2026-12-25 and not kept** (work budgets, every constraint kept, six runs each unless "
        "stated): flying the whole horizon before re-planning, which is one reading of eq. 24's tiling "
        "horizons [kτ, (k+1)τ] (2 steps: mean 63.7 %, 3 steps 67.0 %, against 74.3 % for the first step only); "
        "a second pass in which each vehicle's objective ignores cells another vehicle sees later in the first "
        "pass (mean 71.7-73.9 %); fixing the USV's first-pass path and re-planning the others around its whole "
        "future (mean 71.6 %: uav2 then avoids the USV's ground but doubles up with uav1); planning the vehicles "
        "one at a time, least slack first, each around the others' whole plans (75.1 / 75.2 / 69.0 %); the "
        "capacity-balanced regions of TIC³'s receding horizon as an objective mask (mean 67.9-71.2 %, bench_bay "
        "37.0-49.6 % with the power split); a longer horizon for the tactical UAV alone (H 5-6, single "
        "runs: 74.5-75.5 %, no better than H 3); a tie-break aimed at thick unseen ground or 4-20× stronger "
        "(mean 73.8-74.3 %); wider corridor claims (66.3-69.7 %); finer cells with the centre rule "
        "(r × 0.71 / 0.43: 71.3 / 70.1 %). Single plans swing "
        "by ±3 points for small changes of any number (the greedy sweep is chaotic), so the search's gain is "
        "partly that of drawing more plans. With the paper's method 83 % is out of reach here by about 7.5 "
        "points. What closes it is a long-range term the paper does not have: the *receding horizon alone* row "
        "is TIC³'s receding-horizon stage with its regions, cost-to-go and heading value, and the default "
        "pipeline adds the global layout, which sends the tactical UAV east along the south edge to the middle "
        "(88-90 %). The paper does not state δ1, δ2, m, H, r, t_safe, the turn radii or where the no-fly zone is; "
        "with another no-fly position or smaller turn radii its figures may well be reachable, we cannot tell. "
        "Its own text gives 80 % for the fast run where the caption of Fig. 5 gives 83 %.",
        "",
    ]
    if (path.parent / "img" / "paper_compare.png").is_file() and any(r.result.get("timeline_t_s") for r in rs):
        lines += ["![fleet coverage over mission time, all runs](img/paper_compare.png)", ""]
    for r in rs:
        res = r.result
        if res.get("available") and "error" not in res:
            per = ", ".join(f"{k} {_pct(v)}" for k, v in res["per_vehicle_fraction"].items())
            lines += [f"## {r.label}", "",
                      f"Coverage {_pct(res['coverage_fraction'])} (exact); planner's own cell estimate "
                      f"{_pct(res.get('planner_coverage_fraction'))}; per vehicle alone: {per}. "
                      f"Wall time {res['wall_s']:.1f} s.", "",
                      f"![{r.label}: coverage map]({res['map_png']})", "",
                      f"![{r.label}: coverage over time]({res['time_png']})", ""]
            for c in res["checks"]:
                lines.append(f"- {'ok' if c['ok'] else '**FAIL**'} `{c['name']}`: {c['detail']}")
            lines.append("")
    lines += [
        "## What differs from the paper",
        "",
        "- **The no-fly zone's position.** The paper gives its size (34 × 179 km) and draws it, but not its "
        "coordinates; we centre it on the origin. Where it sits decides which vehicle has to detour around it "
        "and how much of the area is reachable from the entry and exit points, so coverage figures are not "
        "directly comparable.",
        "- **Turn radii.** The paper does not state ρ for any vehicle. We assume "
        + ", ".join(f"{v.name} {v.turn_radius_m / 1000:g} km" for v in p.vehicles)
        + " (scenario file). Larger radii waste more time in turns.",
        "- **Discretisation and settings.** The paper states the method (curvature levels, δ1/δ2 steps, disk "
        "cells, receding horizon, terminal cost) but not the numbers it used (m, δ1, δ2, r, horizon, t_safe); "
        "those are ours, and so is the global layout stage in front of the receding horizon.",
        "- **How coverage is measured.** The paper does not say whether its 90 % / 83 % is the count of "
        "discretised cells or an exact area. Ours is the exact area of Ω within a footprint of any path; the "
        "planner's own cell estimate is listed beside it and is usually a little different.",
        "- **Hardware and solver.** The paper's hardware and IP solver are not stated (2011-era machine); we use "
        "CBC through PuLP on a shared 2-core virtual machine, with explicit time budgets instead of running to "
        "completion. Runtimes therefore compare orders of magnitude, not exact seconds.",
        "- **The ceiling.** With the scenario as given, Σ 2·r·v·T is "
        f"{100 * ceil:.1f} % of Ω; " + "; ".join(
            f"{v.name} can travel {v.speed_m_s * v.task_s / 1000:,.0f} km for a "
            f"{v.straight_line_to_exit_m / 1000:,.0f} km entry-to-exit distance"
            for v in p.vehicles if v.kind.value == "surface")
        + ", so it sweeps little beyond its corridor, and about 90 % is close to what any plan can reach. "
        "Results are also given as a fraction of that ceiling.",
        "",
    ]
    write_text_atomic(path, "\n".join(lines))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default=str(ROOT / "missions" / "tic3_paper.toml"))
    ap.add_argument("--out", default=str(ROOT / "docs" / "paper_reproduction.md"))
    ap.add_argument("--long-horizon", type=int, default=4,
                    help="horizon steps of the receding-horizon-alone run")
    ap.add_argument("--long-limit-s", type=float, default=300.0, help="time budget of the long-horizon run")
    ap.add_argument("--fast-limit-s", type=float, default=10.0, help="time budget of the fast run (paper: 83 s)")
    ap.add_argument("--lawnmower-limit-s", type=float, default=60.0)
    ap.add_argument("--work", action="store_true",
                    help="give each run its budget as a work budget (clock-free, the same plan on any machine and "
                         "load) instead of a wall-clock limit")
    ap.add_argument("--only", default="",
                    help="comma-separated run keys (paper-long, paper-fast, paper-fast-83s, default, rhc-alone, "
                         "lawnmower, paper-method-eq19, paper-method, paper-method-long)")
    ap.add_argument("--note", action="append", default=[], help="a note line under the table (e.g. the commit)")
    args = ap.parse_args(argv)
    started = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M")
    scenario = load_scenario(args.scenario)
    out = Path(args.out)
    img_dir = out.parent / "img"
    rs = runs(args, scenario.problem.planner.budget.time_limit_s)
    only = {k for k in args.only.split(",") if k}
    results_path = out.with_suffix(".json")
    previous: dict[str, Any] = {}
    if only and results_path.is_file():
        previous = json.loads(results_path.read_text())
    for r in rs:
        if only and r.key not in only:
            r.result = previous.get(r.key, {"available": False, "reason": "not run this time"})
            continue
        print(f"{r.key}: {r.label}, budget {r.time_limit_s:g} s ...", flush=True)
        r.result = do_run(r, scenario, img_dir, work=args.work)
        r.result["budget"] = "work" if args.work else "time"
        res = r.result
        if not res.get("available"):
            print(f"  not available: {res['reason']}")
        elif "error" in res:
            print(f"  failed after {res['wall_s']:.1f} s: {res['error']}")
        else:
            print(f"  coverage {100 * res['coverage_fraction']:.1f} % (exact) in {res['wall_s']:.1f} s, "
                  f"status {res['status']}, constraints {'ok' if res['all_ok'] else 'VIOLATED'}")
    write_text_atomic(results_path, json.dumps({r.key: r.result for r in rs}, indent=2, default=str))
    cmp = compare_png(rs, scenario.problem.sweep_ceiling_fraction)
    if cmp is not None:
        write_bytes_atomic(img_dir / "paper_compare.png", cmp)
    write_doc(out, scenario, rs, machine(), started, args.note)
    print(f"wrote {out} and {results_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
