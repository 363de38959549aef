"""``tic3 report DIR``: pictures, an HTML page and a table for a plan folder (and its replay, if present).

Reads DIR/plan.json + DIR/scenario.toml (via :mod:`tic3_mav.export.folder`), the mission files
DIR/<vehicle>.plan, and DIR/replay.json when ``tic3 simulate`` wrote one; writes DIR/coverage_map.png,
DIR/coverage_time.png and DIR/report.html (atomically; they are tic3's own outputs, refreshed on each run).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tic3_mav.commands import add_output_flags
from tic3_mav.errors import ExportError
from tic3_mav.fileio import write_bytes_atomic

if TYPE_CHECKING:  # tic3_mav.report pulls in matplotlib (0.75 s): imported where a report is made, so that
    # every other tic3 command starts without it (tic3 plan --time-limit counts its start-up)
    from tic3_mav.report import MappingReport, ReportInput

REPORT_FILES = ("coverage_map.png", "coverage_time.png", "report.html", "overlap_map.png", "overlap_map_flown.png")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "report", help="coverage map, coverage-over-time plot, HTML page and summary table for a plan folder",
        description="Render DIR/coverage_map.png, DIR/coverage_time.png and a self-contained DIR/report.html "
        "for a plan folder written by 'tic3 plan' (flown tracks are added when DIR/replay.json from "
        "'tic3 simulate' exists), and print the summary table. Coverage is measured exactly from the paths.")
    p.add_argument("dir", metavar="DIR", help="plan folder (from 'tic3 plan SCENARIO --out DIR'), or a study folder "
                   "(from 'tic3 batch STUDY --out DIR': coverage-vs-axis plots and the worst cases)")
    p.add_argument("--mcap", action="store_true",
                   help="also summarise DIR/*.mcap (channels, message counts, time range)")
    p.add_argument("--no-replay", action="store_true", help="ignore DIR/replay.json even when it exists")
    add_output_flags(p)
    p.set_defaults(func=run)


class _Progress:
    """One status line on stderr while working, only on a terminal (nothing when piped, quiet or --json)."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.t0 = time.monotonic()

    def __call__(self, msg: str) -> None:
        if self.enabled:
            sys.stderr.write(f"\r\x1b[2K[{time.monotonic() - self.t0:5.1f} s] {msg}")
            sys.stderr.flush()

    def done(self) -> None:
        if self.enabled:
            sys.stderr.write("\r\x1b[2K")
            sys.stderr.flush()


def load_report_input(folder: Path, *, use_replay: bool = True) -> tuple[ReportInput, list[str]]:
    """Read a plan folder into a :class:`ReportInput` and notes for the user (raises ExportError naming the
    file on bad input). Missing mission files only drop the waypoints from the report (with a note)."""
    from tic3_mav.report import ReportInput
    from tic3_mav.report.flown import flown_exit_errors, flown_tracks

    if not folder.is_dir():
        raise ExportError(f"{folder}: not a folder (give the folder 'tic3 plan --out' wrote)")
    if not (folder / "plan.json").is_file():
        raise ExportError(f"{folder}: no plan.json here; is this a plan folder from 'tic3 plan --out'?")
    try:
        from tic3_mav.export.folder import load_missions, read_plan_folder
    except ImportError as e:  # pragma: no cover - only while the missions helper's module is missing
        raise ExportError(f"reading plan folders is not available in this build ({e})") from None
    scenario, plan = read_plan_folder(folder)
    notes: list[str] = []
    try:
        missions = tuple(load_missions(folder))
    except ExportError as e:
        missions = ()
        notes.append(f"no waypoints in the report: {e}")
    flown: tuple = ()
    replans: tuple[tuple[float, tuple[str, ...], bool], ...] = ()
    flown_exit: dict[str, tuple[float, float]] = {}
    source = ""
    replay = folder / "replay.json"
    if use_replay and replay.is_file():
        try:
            doc = json.loads(replay.read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise ExportError(f"{replay}: cannot read the replay ({e})") from None
        if not isinstance(doc, dict):
            raise ExportError(f"{replay}: expected a JSON object")
        flown = flown_tracks(doc, scenario.problem, source=str(replay), notes=notes)
        flown_exit = flown_exit_errors(doc)
        source = str(replay)
        replans = replan_marks(doc)
    return ReportInput(scenario.name, scenario.problem, plan, missions, flown, scenario.description, source,
                       flown_exit=flown_exit, replans=replans), notes


def replan_marks(doc: dict[str, Any]) -> tuple[tuple[float, tuple[str, ...], bool], ...]:
    """replay.json's re-plans as (mission time, vehicles, sent); malformed entries are skipped."""
    out = []
    for r in doc.get("replans") or []:
        if isinstance(r, dict) and isinstance(r.get("t_s"), int | float) and math.isfinite(r["t_s"]):
            out.append((float(r["t_s"]), tuple(str(v) for v in r.get("vehicles") or []), bool(r.get("sent"))))
    return tuple(out)


def mcap_summaries(folder: Path) -> list[tuple[dict[str, Any], str]]:
    """(JSON dict, text) for every DIR/*.mcap: channels, message counts, time range (tic3_mav.log's reader)."""
    return [_summarise_mcap(f) for f in sorted(folder.glob("*.mcap"))]


def _summarise_mcap(path: Path) -> tuple[dict[str, Any], str]:
    try:
        from tic3_mav.log.summary import McapReadError, format_summary, summarise_mcap
    except ImportError:  # pragma: no cover - only while tic3_mav.log.summary is not in the build
        d = _summarise_mcap_direct(path)
        return d, _format_mcap(d)
    try:
        s = summarise_mcap(path)
    except McapReadError as e:
        raise ExportError(str(e)) from None
    return s.to_dict(), format_summary(s)


def _summarise_mcap_direct(path: Path) -> dict[str, Any]:
    """Fallback: the mcap library's own reader (summary section; streamed when there is none)."""
    from mcap.reader import make_reader

    try:
        with path.open("rb") as f:
            reader = make_reader(f)
            summ = reader.get_summary()
            channels: dict[int, dict[str, Any]] = {}
            t0: int | None
            t1: int | None
            if summ is not None and summ.statistics is not None:
                for cid, ch in summ.channels.items():
                    schema = summ.schemas.get(ch.schema_id)
                    channels[cid] = {"topic": ch.topic, "schema": schema.name if schema else "",
                                     "encoding": ch.message_encoding,
                                     "message_count": int(summ.statistics.channel_message_counts.get(cid, 0))}
                st = summ.statistics
                t0, t1, total = st.message_start_time, st.message_end_time, st.message_count
            else:
                t0 = t1 = None
                total = 0
                for schema, ch, msg in reader.iter_messages():
                    c = channels.setdefault(ch.id, {"topic": ch.topic, "schema": schema.name if schema else "",
                                                    "encoding": ch.message_encoding, "message_count": 0})
                    c["message_count"] += 1
                    total += 1
                    t0 = msg.log_time if t0 is None else min(t0, msg.log_time)
                    t1 = msg.log_time if t1 is None else max(t1, msg.log_time)
    except Exception as e:  # the mcap reader raises a variety of errors on damaged files
        raise ExportError(f"{path}: not a readable MCAP file ({e})") from None
    return {"path": str(path), "start_ns": t0, "end_ns": t1,
            "duration_s": (t1 - t0) / 1e9 if t0 is not None and t1 is not None else None,
            "channels": sorted(channels.values(), key=lambda c: c["topic"]), "message_count": int(total)}


def _format_mcap(s: dict[str, Any]) -> str:
    lines = [f"{s.get('path', '')}: {s.get('message_count', 0):,} messages"
             + (f" over {s['duration_s']:,.1f} s" if s.get("duration_s") is not None else "")]
    for c in s.get("channels", []):
        lines.append(f"  {c.get('topic', ''):<36} {c.get('schema', ''):<28} {c.get('message_count', 0):>8,}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    folder = Path(args.dir)
    from tic3_mav.batch.engine import is_study_dir
    from tic3_mav.report import format_table, render_report

    if is_study_dir(folder):  # a folder `tic3 batch` wrote: the study's plots and worst cases
        return _study_report(folder, args)
    prog = _Progress(sys.stderr.isatty() and not args.quiet and not args.json)
    prog(f"reading {folder}")
    inp, notes = load_report_input(folder, use_replay=not args.no_replay)
    mcaps = mcap_summaries(folder) if args.mcap else []
    mapping = None
    if inp.problem.planner.objective == "mapping":
        prog("measuring the photo overlap")
        mapping = mapping_report(folder, inp, use_replay=not args.no_replay)
    result = render_report(inp, progress=prog, mapping=mapping)
    written = []
    for name, data in result.files.items():
        written.append(str(write_bytes_atomic(folder / name, data)))
    prog.done()
    if not args.quiet:
        for n in notes:
            print(f"tic3 report: {n}", file=sys.stderr)
    if args.json:
        doc = result.summary.to_dict()
        doc["files"] = written
        doc["replay"] = inp.replay_source or None
        doc["notes"] = notes
        if args.mcap:
            doc["mcap"] = [d for d, _ in mcaps]
        print(json.dumps(doc, indent=2, default=_json_default))
    elif not args.quiet:
        print(format_table(result.summary))
        if mapping is not None:
            print(mapping_text(mapping))
        if inp.has_replay:
            print(f"\nflown tracks from {inp.replay_source}")
        for _, text in mcaps:
            print()
            print(text)
        if args.mcap and not mcaps:
            print(f"\nno .mcap files in {folder}")
        print("\nwrote " + ", ".join(written))
    return 0


def _study_report(folder: Path, args: argparse.Namespace) -> int:
    from tic3_mav.batch.report import format_study_report, load_study_rows, write_study_report

    rep = write_study_report(folder)
    doc, _ = load_study_rows(folder)
    if args.json:
        print(json.dumps({"study": doc.get("name"), "files": [str(f) for f in rep.files],
                          "worst": list(rep.worst),
                          "spreads": {a: [{"value": k, "n": n, "min": lo, "mean": m, "max": hi}
                                          for k, n, lo, m, hi in g] for a, g in rep.spreads.items()}},
                         indent=2, default=_json_default))
    elif not args.quiet:
        print(format_study_report(rep, list(doc.get("axes") or [])))
        print("\nwrote " + ", ".join(str(f) for f in rep.files))
    return 0


def mapping_report(folder: Path, inp: ReportInput, *, use_replay: bool = True) -> MappingReport:
    """The mapping figures of a plan folder: the planned missions' overlap (their camera plans re-derived from
    plan.json as ``tic3 plan`` did) and, after ``tic3 simulate``, the flown one from replay.mcap's photos."""
    from tic3_mav.export.bundle import prepare_export
    from tic3_mav.export.mapping import flown_overlap, mapping_figures
    from tic3_mav.report import MappingReport

    export = prepare_export(inp.problem, inp.plan)
    fig = mapping_figures(inp.problem, inp.plan, [ve.waypoints for ve in export.vehicles])
    doc = fig.summary()
    flown = flown_doc = None
    mcap = folder / "replay.mcap"
    if use_replay and mcap.is_file() and (folder / "replay.json").is_file():
        flown, flown_doc = flown_overlap(inp.problem, mcap, planned=doc)
        if flown.photos == 0:
            flown = flown_doc = None
    return MappingReport(doc, fig.overlap, flown, flown_doc)


def mapping_text(m: MappingReport) -> str:
    """The mapping lines ``tic3 report`` prints: overlap, ground under it, flown against planned."""
    from tic3_mav.commands.plan import mapping_lines

    lines = ["", *mapping_lines(m.doc)]
    if m.flown_doc is not None:
        fo = m.flown_doc["overlap"]
        lines.append(f"flown (CAMERA_FEEDBACK): {100 * fo['fraction_at_overlap']:.2f} % at the requested overlap, "
                     f"{fo['photos']} photos ({m.flown_doc['difference_points']:+.2f} points against planned)")
        for u in fo.get("under") or []:
            lines.append(f"  flown under the requested overlap: {u['area_m2']:,.0f} m² around "
                         f"({u['x_m']:,.0f}, {u['y_m']:,.0f}) m")
    return "\n".join(lines)


def _json_default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
