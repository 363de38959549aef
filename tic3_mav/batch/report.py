"""``tic3 report DIR`` on a study folder: coverage against each axis (with its spread) and the worst cases.

Reads DIR/study.json (axes, case order) and each finished case's DIR/cases/<case>/case.json row; writes
DIR/coverage_vs_<axis>.png per axis (every case a dot, the mean a line, min–max a band), and DIR/report.html
with those plots and a table of the failed and lowest-coverage cases linking to their folders. Coverage is
the commands' own exact figure (plan: the trajectories; simulate: the flown tracks).
"""

from __future__ import annotations

import base64
import html
import io
import itertools
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tic3_mav.batch.engine import STUDY_FILE
from tic3_mav.batch.results import read_finished
from tic3_mav.batch.study import show_value
from tic3_mav.errors import ExportError
from tic3_mav.fileio import write_bytes_atomic, write_text_atomic

DPI = 110
WORST_ROWS = 10


@dataclass(frozen=True)
class StudyReport:
    """What the study report wrote and found: files, the worst rows, per-axis spreads."""

    files: tuple[Path, ...]
    worst: tuple[dict[str, Any], ...]
    spreads: dict[str, list[tuple[Any, int, float, float, float]]]  # axis -> (value, n, min, mean, max)


def load_study_rows(folder: Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """DIR/study.json and the finished cases' rows in study order (raises ExportError on a bad folder)."""
    try:
        doc = json.loads((folder / STUDY_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise ExportError(f"{folder / STUDY_FILE}: cannot read the study ({e})") from None
    rows = read_finished(folder)
    ordered = [rows[c["key"]] for c in doc.get("cases", []) if c.get("key") in rows]
    return doc, ordered


def coverage_of(row: dict[str, Any]) -> float | None:
    """The row's coverage fraction: flown when the case was simulated, else planned (None: no plan)."""
    for k in ("coverage_flown", "coverage_planned"):
        v = row.get(k)
        if isinstance(v, int | float) and math.isfinite(v):
            return float(v)
    return None


def _axis_groups(rows: Sequence[dict[str, Any]], axis: str) -> list[tuple[Any, list[float]]]:
    groups: dict[Any, list[float]] = {}
    for r in rows:
        c = coverage_of(r)
        v = r.get(axis)
        v = tuple(v) if isinstance(v, list) else v
        if c is not None:
            groups.setdefault(v, []).append(c)
    keys = list(groups)
    if all(isinstance(k, int | float) and not isinstance(k, bool) for k in keys):
        keys.sort()
    else:
        keys.sort(key=str)
    return [(k, groups[k]) for k in keys]


def _label(v: Any) -> str:
    return show_value(v) if isinstance(v, tuple | bool) else str(v)


def _numeric(keys: Sequence[Any]) -> bool:
    return bool(keys) and all(isinstance(k, int | float) and not isinstance(k, bool) for k in keys)


def plot_axis(rows: Sequence[dict[str, Any]], axis: str, *, metric_label: str) -> bytes:
    """PNG: coverage (%) of every case against one axis, the mean per value and its min–max band."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    groups = _axis_groups(rows, axis)
    keys = [k for k, _ in groups]
    many = _numeric(keys) and len(keys) > 12  # a random draw of a continuous value: bin it
    fig = Figure(figsize=(6.4, 4.0), dpi=DPI)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    if many:
        xs = [float(k) for k, vs in groups for _ in vs]
        ys = [100 * v for _, vs in groups for v in vs]
        ax.scatter(xs, ys, s=14, alpha=0.6, color="tab:blue", label="case")
        lo, hi = min(xs), max(xs)
        n_bins = 8
        edges = [lo + (hi - lo) * i / n_bins for i in range(n_bins + 1)]
        mids, means, mins, maxs = [], [], [], []
        for a, b in itertools.pairwise(edges):
            sel = [y for x, y in zip(xs, ys, strict=True) if a <= x <= b]
            if sel:
                mids.append((a + b) / 2)
                means.append(sum(sel) / len(sel))
                mins.append(min(sel))
                maxs.append(max(sel))
        ax.plot(mids, means, color="tab:red", label="mean (8 bins)")
        ax.fill_between(mids, mins, maxs, color="tab:red", alpha=0.15, label="min–max")
    else:
        pos = [float(k) for k in keys] if _numeric(keys) else list(range(len(keys)))
        for p, (_, vs) in zip(pos, groups, strict=True):
            ax.scatter([p] * len(vs), [100 * v for v in vs], s=18, alpha=0.6, color="tab:blue")
        means = [100 * sum(vs) / len(vs) for _, vs in groups]
        mins = [100 * min(vs) for _, vs in groups]
        maxs = [100 * max(vs) for _, vs in groups]
        ax.plot(pos, means, marker="o", color="tab:red", label="mean")
        ax.fill_between(pos, mins, maxs, color="tab:red", alpha=0.15, label="min–max")
        if all(isinstance(k, int) and not isinstance(k, bool) for k in keys) or not _numeric(keys):
            ax.set_xticks(pos)
            ax.set_xticklabels([_label(k) for k in keys], rotation=20 if len(keys) > 4 else 0)
    ax.set_xlabel(axis)
    ax.set_ylabel(f"{metric_label} coverage (%)")
    ax.set_title(f"coverage vs {axis} ({sum(len(v) for _, v in groups)} cases)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def worst_cases(rows: Sequence[dict[str, Any]], n: int = WORST_ROWS) -> list[dict[str, Any]]:
    """Failed and timed-out cases first (case order), then the lowest coverage (ties by case number)."""
    bad = [r for r in rows if r.get("status") in ("error", "timeout")]
    rest = sorted((r for r in rows if r not in bad and coverage_of(r) is not None),
                  key=lambda r: (coverage_of(r), r.get("case", 0)))
    return (bad + rest)[:max(n, len(bad))]


def _tup(v: Any) -> Any:
    return tuple(v) if isinstance(v, list) else v


def _pct(v: float | None) -> str:
    return "" if v is None else f"{100 * v:.2f} %"


def _table_html(worst: Sequence[dict[str, Any]], axes: Sequence[str], folder: Path) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in
                   ["case", "scenario", *axes, "status", "coverage", "failed checks / error", "folder"])
    body = []
    for r in worst:
        link = r.get("folder", "")
        page = f"{link}/report.html" if (folder / link / "report.html").is_file() else f"{link}/"
        cells = [str(r.get("case", "")), r.get("scenario", ""), *(_label(_tup(r.get(a, ""))) for a in axes),
                 r.get("status", ""), _pct(coverage_of(r)), r.get("error") or r.get("failed_checks") or ""]
        tds = "".join(f"<td>{html.escape(str(c))}</td>" for c in cells)
        body.append(f"<tr>{tds}<td><a href=\"{html.escape(page)}\">{html.escape(link)}</a></td></tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def write_study_report(folder: Path) -> StudyReport:
    """Write the study's plots and DIR/report.html (atomically); see the module docstring."""
    doc, rows = load_study_rows(folder)
    if not rows:
        raise ExportError(f"{folder}: the study has no finished case yet (run tic3 batch ... --resume)")
    axes = list(doc.get("axes") or [])
    if len({r.get("scenario") for r in rows}) > 1:
        axes = ["scenario", *axes]
    flown = any(isinstance(r.get("coverage_flown"), int | float) for r in rows)
    label = "flown" if flown else "planned"
    files: list[Path] = []
    images: list[tuple[str, bytes]] = []
    spreads: dict[str, list[tuple[Any, int, float, float, float]]] = {}
    for a in axes:
        png = plot_axis(rows, a, metric_label=label)
        name = f"coverage_vs_{a.replace('/', '_')}.png"
        files.append(write_bytes_atomic(folder / name, png))
        images.append((name, png))
        spreads[a] = [(k, len(vs), min(vs), sum(vs) / len(vs), max(vs)) for k, vs in _axis_groups(rows, a)]
    worst = worst_cases(rows)
    counts: dict[str, int] = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    total = len(doc.get("cases") or [])
    imgs = "".join(f"<figure><img alt=\"{html.escape(n)}\" src=\"data:image/png;base64,"
                   f"{base64.b64encode(p).decode()}\"><figcaption>{html.escape(n)}</figcaption></figure>"
                   for n, p in images)
    title = html.escape(str(doc.get("name", folder.name)))
    page = (f"<!doctype html><html><head><meta charset=\"utf-8\"><title>{title}: study report</title><style>"
            "body{font-family:sans-serif;margin:1.5em;max-width:1100px}table{border-collapse:collapse}"
            "td,th{border:1px solid #ccc;padding:3px 6px;font-size:13px}th{background:#eee}"
            "figure{display:inline-block;margin:0 1em 1em 0}</style></head><body>"
            f"<h1>{title}</h1><p>{html.escape(str(doc.get('description', '')))}</p>"
            f"<p>{len(rows)} of {total} cases finished: "
            + ", ".join(f"{v} {html.escape(k)}" for k, v in sorted(counts.items()))
            + f". Coverage: {label} (exact, from each case's own evaluation).</p>"
            f"{imgs}<h2>Worst cases</h2>{_table_html(worst, [a for a in axes if a != 'scenario'], folder)}"
            "</body></html>\n")
    files.append(write_text_atomic(folder / "report.html", page))
    return StudyReport(tuple(files), tuple(worst), spreads)


def format_study_report(rep: StudyReport, axes: Sequence[str]) -> str:
    """The text ``tic3 report`` prints for a study: spread per axis value and the worst cases."""
    lines = []
    for a, groups in rep.spreads.items():
        lines.append(f"coverage vs {a}:")
        for k, n, lo, mean, hi in groups:
            lines.append(f"  {_label(k):>12}  n {n:3d}  min {100 * lo:6.2f} %  mean {100 * mean:6.2f} %  "
                         f"max {100 * hi:6.2f} %")
    lines.append("worst cases:")
    for r in rep.worst:
        what = " ".join(f"{a}={_label(_tup(r.get(a)))}" for a in axes)
        err = r.get("error") or r.get("failed_checks") or ""
        lines.append(f"  case {r.get('case')} {r.get('status')} {_pct(coverage_of(r)) or '-':>9}  "
                     f"{r.get('scenario')} {what}  {r.get('folder')}" + (f"  ({err[:100]})" if err else ""))
    return "\n".join(lines)
