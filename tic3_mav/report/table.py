"""The summary table as plain text for a terminal (and the same cells for the HTML page)."""

from __future__ import annotations

import math

from tic3_mav.evaluate import Evaluation
from tic3_mav.report.model import Summary, VehicleRow


def fmt_km(m: float) -> str:
    km = m / 1000.0
    return f"{km:,.0f}" if km >= 100 else f"{km:,.1f}" if km >= 10 else f"{km:,.2f}"


def fmt_min(s: float) -> str:
    return f"{s / 60:,.1f}"


def fmt_pct(f: float | None) -> str:
    return "-" if f is None else f"{100 * f:.1f}"


def fmt_dist(m: float | None) -> str:
    if m is None or not math.isfinite(m):
        return "-"
    return f"{m / 1000:,.2f} km" if m >= 10_000 else f"{m:,.0f} m" if m >= 10 else f"{m:.1f} m"


def headers(summary: Summary) -> list[str]:
    h = ["vehicle", "type", "waypoints", "path km", "flight/task min", "exit error", "coverage %", "alone %"]
    if summary.waypoint_evaluation is not None:
        h.append("wp path %")
    if summary.flown_evaluation is not None:
        h += ["flown %", "flown exit error"]
    if _cameras(summary):
        h += ["photos", "GSD cm/px"]
    return h


def _cameras(summary: Summary) -> bool:
    return any(r.photos is not None or r.gsd_cm_px is not None for r in summary.rows)


def row_cells(summary: Summary, r: VehicleRow) -> list[str]:
    cells = [r.vehicle, r.kind, "-" if r.waypoints is None else str(r.waypoints), fmt_km(r.path_length_m),
             f"{fmt_min(r.flight_time_s)} / {fmt_min(r.task_s)}",
             f"{fmt_dist(r.exit_error_m)} {r.exit_time_error_s:+.0f} s" + ("" if r.exit_ok else " !"),
             fmt_pct(r.coverage_fraction), fmt_pct(r.unique_fraction)]
    if summary.waypoint_evaluation is not None:
        cells.append(fmt_pct(r.waypoint_coverage_fraction))
    if summary.flown_evaluation is not None:
        cells.append(fmt_pct(r.flown_coverage_fraction))
        cells.append("-" if r.flown_exit_error_m is None else
                     f"{fmt_dist(r.flown_exit_error_m)} {r.flown_exit_time_error_s or 0.0:+.0f} s")
    if _cameras(summary):
        cells.append("-" if r.photos is None else f"{r.photos:,}")
        cells.append("-" if r.gsd_cm_px is None else f"{r.gsd_cm_px:.2f}")
    return cells


def fleet_lines(summary: Summary) -> list[tuple[str, str]]:
    """(label, value) pairs for the fleet figures under the table."""
    ev = summary.evaluation
    ceil = summary.sweep_ceiling_fraction
    cov = f"{fmt_pct(ev.coverage_fraction)} % of Ω (exact, planned trajectories)"
    if ceil > 0:
        cov += f"; {100 * ev.coverage_fraction / ceil:.1f} % of the sweep ceiling {fmt_pct(ceil)} %"
    out = [("fleet coverage", cov)]
    if summary.waypoint_coverage_fraction is not None:
        out.append(("waypoint paths", f"{fmt_pct(summary.waypoint_coverage_fraction)} % of Ω (straight legs between "
                                      "mission waypoints)"))
    fe = summary.flown_evaluation
    if fe is not None:
        out.append(("flown (replay)", f"{fmt_pct(fe.coverage_fraction)} % of Ω "
                                      f"({100 * (fe.coverage_fraction - ev.coverage_fraction):+.1f} points vs plan)"))
    if summary.planner_coverage_fraction is not None:
        out.append(("planner's estimate", f"{fmt_pct(summary.planner_coverage_fraction)} % (its own cell count, "
                                          "for comparison only)"))
    out.append(("min separation", _sep(ev, summary.d_safe_m)))
    if summary.flown_evaluation is not None:
        out.append(("min separation flown", _sep(summary.flown_evaluation, summary.d_safe_m)))
    out.append(("no-fly intrusion", f"{ev.no_fly_intrusion_m:,.1f} m of path inside a no-fly zone"
                + (f" (flown: {fe.no_fly_intrusion_m:,.1f} m)" if fe is not None else "")))
    out.append(("planner", f"{summary.method}, status {summary.status}, runtime {summary.runtime_s:,.1f} s"))
    return out


def _sep(ev: Evaluation, d_safe_m: float) -> str:
    if ev.min_separation_m is None:
        return "n/a (no two vehicles share an altitude)"
    ok = "ok" if ev.min_separation_m >= d_safe_m - 1e-6 else "VIOLATED"
    return f"{fmt_dist(ev.min_separation_m)} (d_safe {fmt_dist(d_safe_m)}, {ok})"


def format_table(summary: Summary) -> str:
    """The terminal summary: a fixed-width table per vehicle, the fleet figures and the constraint checks."""
    h = headers(summary)
    rows = [row_cells(summary, r) for r in summary.rows]
    widths = [max(len(h[i]), *(len(r[i]) for r in rows)) if rows else len(h[i]) for i in range(len(h))]
    left = {0, 1}

    def line(cells: list[str]) -> str:
        pairs = enumerate(zip(cells, widths, strict=True))
        return "  ".join(c.ljust(w) if i in left else c.rjust(w) for i, (c, w) in pairs)

    out = [f"{summary.name}", line(h), "  ".join("-" * w for w in widths)]
    out += [line(r) for r in rows]
    out.append("(coverage %: of Ω, seen by the vehicle; alone %: seen by it and no other vehicle)")
    out.append("")
    lw = max(len(k) for k, _ in fleet_lines(summary))
    out += [f"{k.ljust(lw)}  {v}" for k, v in fleet_lines(summary)]
    out.append("")
    out.append("constraint checks (planned trajectories):")
    out += ["  " + c.line() for c in summary.evaluation.checks]
    if summary.flown_evaluation is not None:
        out.append("constraint checks (flown tracks):")
        out += ["  " + c.line() for c in summary.flown_evaluation.checks]
    return "\n".join(out)
