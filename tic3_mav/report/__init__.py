"""Reports a person can look at: the coverage map, coverage over time, a self-contained HTML page and a table.

Pure stages: :func:`summarise` (exact evaluation of planned / waypoint / flown paths) and
:func:`render_report` (PNG and HTML bytes); the command ``tic3 report`` reads the plan folder and writes
the files. Frame: local metres (pictures in km), times in seconds from mission start.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from tic3_mav.overlap import OverlapResult
from tic3_mav.report.figures import coverage_map_png, coverage_time_png
from tic3_mav.report.html import render_html
from tic3_mav.report.model import ReportInput, Summary, VehicleRow, WaypointPath, summarise, waypoint_path
from tic3_mav.report.table import format_table

__all__ = [
    "MappingReport",
    "ReportFiles",
    "ReportInput",
    "Summary",
    "VehicleRow",
    "WaypointPath",
    "coverage_map_png",
    "coverage_time_png",
    "format_table",
    "render_html",
    "render_report",
    "summarise",
    "waypoint_path",
]


@dataclass(frozen=True, eq=False)
class ReportFiles:
    """The rendered report: file name -> bytes, plus the summary it shows."""

    summary: Summary
    files: dict[str, bytes]


def render_report(inp: ReportInput, *, summary: Summary | None = None,
                  progress: Callable[[str], None] | None = None, mapping: MappingReport | None = None) -> ReportFiles:
    """Render coverage_map.png, coverage_time.png and report.html for ``inp`` (nothing is written); with
    ``mapping`` (a mapping plan) also overlap_map.png (and overlap_map_flown.png) and the report's mapping section."""
    say = progress or (lambda _m: None)
    s = summary if summary is not None else summarise(inp, progress=say)
    say("drawing coverage_map.png")
    map_png = coverage_map_png(inp)
    say("drawing coverage_time.png")
    time_png = coverage_time_png(inp, s)
    files: dict[str, bytes] = {}
    section = ""
    if mapping is not None:
        import base64

        from tic3_mav.report.overlap_map import mapping_html, overlap_map_png

        say("drawing overlap_map.png")
        pngs = {}
        for name, title, res in (("overlap_map.png", "Photos per point (planned missions)", mapping.planned),
                                 ("overlap_map_flown.png", "Photos per point (flown, CAMERA_FEEDBACK)", mapping.flown)):
            if res is not None:
                files[name] = overlap_map_png(inp.problem, res, title=title)
                pngs[title] = "data:image/png;base64," + base64.b64encode(files[name]).decode("ascii")
        section = mapping_html(mapping.doc, mapping.flown_doc, pngs)
    say("writing report.html")
    page = render_html(inp, s, map_png=map_png, time_png=time_png, extra_html=section)
    return ReportFiles(s, {"coverage_map.png": map_png, "coverage_time.png": time_png, **files,
                           "report.html": page.encode("utf-8")})


@dataclass(frozen=True, eq=False)
class MappingReport:
    """What the mapping section shows: summary.json's ``"mapping"`` figures and the planned overlap (and the
    flown one, from a replay's photos, with its figures)."""

    doc: dict[str, Any]
    planned: OverlapResult | None
    flown: OverlapResult | None = None
    flown_doc: dict[str, Any] | None = None
