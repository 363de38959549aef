"""The report's pictures, rendered with matplotlib's Agg canvas into PNG bytes (no pyplot, no global state).

``coverage_map_png`` draws Ω, the no-fly zones, every vehicle's path (and flown track), its waypoints,
the swept footprint area and the uncovered remainder, in kilometres of the local frame (x east, y north).
``coverage_time_png`` plots the exact coverage of Ω against mission time.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch, PathPatch
from matplotlib.path import Path as MplPath
from shapely.geometry import GeometryCollection, MultiPolygon, Polygon
from shapely.geometry.base import BaseGeometry

from tic3_mav.evaluate import covered_geometry, swath
from tic3_mav.problem import Problem
from tic3_mav.report.model import ReportInput, Summary, waypoint_path
from tic3_mav.trajectory import Trajectory

#: Vehicle colours: distinct, colour-blind-friendly (Okabe-Ito / tab10 picks), none of them the red of
#: no-fly zones or the amber of uncovered ground.
VEHICLE_COLOURS = ("#0072B2", "#009E73", "#9467BD", "#17BECF", "#8C564B", "#E377C2", "#1F3A93", "#7F7F00",
                   "#2CA02C", "#5D3A9B")
NO_FLY_COLOUR = "#D62728"
UNCOVERED_COLOUR = "#FFB000"
AREA_EDGE = "#303030"
DPI = 110


def vehicle_colour(i: int) -> str:
    return VEHICLE_COLOURS[i % len(VEHICLE_COLOURS)]


def colours_for(problem: Problem) -> dict[str, str]:
    """One colour per vehicle, in scenario order (the same in every picture and in the HTML page)."""
    return {v.name: vehicle_colour(i) for i, v in enumerate(problem.vehicles)}


def polygon_parts(geom: BaseGeometry) -> list[Polygon]:
    if geom.is_empty:
        return []
    if isinstance(geom, Polygon):
        return [geom]
    if isinstance(geom, MultiPolygon | GeometryCollection):
        out: list[Polygon] = []
        for g in geom.geoms:
            out.extend(polygon_parts(g))
        return out
    return []


def geometry_path(geom: BaseGeometry, *, scale: float = 1e-3) -> MplPath | None:
    """A matplotlib Path (with holes) for the polygons of ``geom``, coordinates multiplied by ``scale``."""
    verts: list[np.ndarray] = []
    codes: list[np.ndarray] = []
    for poly in polygon_parts(geom):
        for ring in (poly.exterior, *poly.interiors):
            xy = np.asarray(ring.coords, dtype=float) * scale
            if len(xy) < 3:
                continue
            c = np.full(len(xy), MplPath.LINETO, dtype=np.uint8)
            c[0] = MplPath.MOVETO
            c[-1] = MplPath.CLOSEPOLY
            verts.append(xy)
            codes.append(c)
    if not verts:
        return None
    return MplPath(np.concatenate(verts), np.concatenate(codes))


def add_geometry(ax: Axes, geom: BaseGeometry, **kw: Any) -> None:
    path = geometry_path(geom)
    if path is not None:
        ax.add_patch(PathPatch(path, **kw))


def nice_length_km(span_km: float) -> float:
    """A round scale-bar length (1, 2 or 5 × 10^k km) close to a fifth of ``span_km``."""
    target = max(span_km / 5.0, 1e-6)
    k = math.floor(math.log10(target))
    for m in (5, 2, 1):
        if m * 10**k <= target:
            return m * 10**k
    return 10**k


def _fmt_km(km: float) -> str:
    return f"{km:g} km" if km >= 1 else f"{km:g} km ({km * 1000:g} m)"


def new_canvas(width_in: float, height_in: float) -> tuple[Figure, FigureCanvasAgg]:
    fig = Figure(figsize=(width_in, height_in), dpi=DPI)
    return fig, FigureCanvasAgg(fig)


def png_bytes(fig: Figure, canvas: FigureCanvasAgg) -> bytes:
    buf = io.BytesIO()
    canvas.print_png(buf)
    return buf.getvalue()


def coverage_map_png(inp: ReportInput, *, width_in: float = 10.0) -> bytes:
    """The coverage map as PNG bytes (axes in km of the local frame, x east, y north)."""
    p = inp.problem
    colours = colours_for(p)
    minx, miny, maxx, maxy = inp.extent_m()
    span_x, span_y = (maxx - minx) / 1e3, (maxy - miny) / 1e3
    pad = 0.06 * max(span_x, span_y)
    aspect = (span_y + 2 * pad) / (span_x + 2 * pad)
    # Room on the right for the legend; keep the map itself about width_in * 0.7 wide.
    map_w = width_in * 0.63
    height_in = max(5.0, min(12.0, map_w * aspect / 0.84))
    fig, canvas = new_canvas(width_in, height_in)
    ax = fig.add_axes((0.07, 0.08, 0.63, 0.84))
    ax.set_facecolor("white")

    # Ω, the uncovered remainder, the swaths, the no-fly zones: bottom to top.
    tracks = inp.flown if inp.has_replay else inp.plan.trajectories
    covered = covered_geometry(p, tracks)
    uncovered = p.area.difference(covered)
    add_geometry(ax, p.area, facecolor="#F7F7F7", edgecolor="none", zorder=0)
    add_geometry(ax, uncovered, facecolor=UNCOVERED_COLOUR, alpha=0.45, edgecolor="none", zorder=1)
    for tr in tracks:
        sw = swath(tr, p.vehicle(tr.vehicle).footprint_radius_m).intersection(p.area)
        add_geometry(ax, sw, facecolor=colours[tr.vehicle], alpha=0.16, edgecolor="none", zorder=2)
    add_geometry(ax, p.area, facecolor="none", edgecolor=AREA_EDGE, linewidth=1.6, zorder=5)
    for z in p.no_fly:
        add_geometry(ax, z.polygon, facecolor="#F6C9C9", edgecolor=NO_FLY_COLOUR, hatch="///", linewidth=1.4,
                  zorder=6)

    # Paths: planned (dashed when a replay is drawn over them), flown, waypoints, entry and exit.
    lw = 1.8
    for tr in inp.plan.trajectories:
        c = colours[tr.vehicle]
        ax.plot(tr.x_m / 1e3, tr.y_m / 1e3, color=c, lw=lw if not inp.has_replay else 1.1,
                ls="-" if not inp.has_replay else (0, (4, 3)), alpha=1.0 if not inp.has_replay else 0.75, zorder=8)
    for tr in inp.flown:
        ax.plot(tr.x_m / 1e3, tr.y_m / 1e3, color=colours[tr.vehicle], lw=lw, zorder=9)
    wps = [waypoint_path(p, m) for m in inp.missions if m.vehicle in colours]
    n_wp = sum(len(w) for w in wps)
    # Dense missions get smaller, solid dots so the path under them stays visible.
    dense = n_wp > 400
    for w in wps:
        if len(w):
            c = colours[w.vehicle]
            if dense:
                dark = tuple(0.5 * q for q in to_rgb(c))
                ax.plot(w.x_m / 1e3, w.y_m / 1e3, ls="none", marker="o", ms=2.2, mfc=dark, mew=0, zorder=10)
            else:
                ax.plot(w.x_m / 1e3, w.y_m / 1e3, ls="none", marker="o", ms=3.0, mfc="white", mec=c, mew=0.9,
                        zorder=10)
    planned_names = {tr.vehicle for tr in inp.plan.trajectories}
    placed: list[tuple[float, float]] = []
    near = 0.04 * max(span_x, span_y)
    for v in p.vehicles:
        if v.name not in planned_names:
            continue
        c = colours[v.name]
        ex, ey = v.entry.x_m / 1e3, v.entry.y_m / 1e3
        xx, xy_ = v.exit.x_m / 1e3, v.exit.y_m / 1e3
        # Exit: a large hollow square (so an entry at the same spot stays visible inside it).
        ax.add_patch(Circle((xx, xy_), v.exit.distance_tolerance_m / 1e3, facecolor="none", edgecolor=c,
                            ls=":", lw=1.0, zorder=11))
        ax.plot([xx], [xy_], marker="s", ms=12, mfc="white", mec=c, mew=2.2, zorder=12, ls="none")
        ax.plot([ex], [ey], marker="o", ms=7, mfc=c, mec="black", mew=0.8, zorder=13, ls="none")
        arrow = 0.045 * max(span_x, span_y)
        ax.annotate("", xy=(ex + arrow * math.cos(v.entry.heading_rad), ey + arrow * math.sin(v.entry.heading_rad)),
                    xytext=(ex, ey), arrowprops={"arrowstyle": "-|>", "color": c, "lw": 1.5}, zorder=12)
        leader = next(((px, py) for (px, py) in placed if math.hypot(px - ex, py - ey) < near), (ex, ey))
        crowd = sum(1 for (px, py) in placed if math.hypot(px - leader[0], py - leader[1]) < near)
        placed.append((ex, ey))
        ax.annotate(v.name, leader, xytext=(9, -14 - 11 * crowd), textcoords="offset points", fontsize=8,
                    color=c, fontweight="bold", zorder=14,
                    bbox={"boxstyle": "round,pad=0.1", "fc": "white", "ec": "none", "alpha": 0.7})

    ax.set_xlim(minx / 1e3 - pad, maxx / 1e3 + pad)
    ax.set_ylim(miny / 1e3 - pad, maxy / 1e3 + pad)
    ax.set_aspect("equal", adjustable="box", anchor="NW")
    ax.set_xlabel("x east (km)")
    ax.set_ylabel("y north (km)")
    ax.grid(True, color="#DDDDDD", lw=0.5, zorder=-1)
    ax.tick_params(labelsize=8)
    ax.apply_aspect()
    _scale_bar(fig, ax, nice_length_km(span_x))

    ev = (inp.flown and "flown") or "planned"
    cov = float(covered.area) / p.area_m2
    title = f"{inp.name}: {inp.plan.method} plan, {100 * cov:.1f} % of Ω covered ({ev}, exact)"
    ax.set_title(title, fontsize=11, loc="left")

    handles: list[object] = []
    for tr in inp.plan.trajectories:
        v = p.vehicle(tr.vehicle)
        handles.append(Line2D([], [], color=colours[tr.vehicle], lw=2.5,
                              label=f"{v.name} ({v.kind.value}, r {_short_m(v.footprint_radius_m)})"))
    handles.append(Line2D([], [], ls="none", marker="o", ms=7, mfc="#777777", mec="black",
                          label="entry (arrow: heading)"))
    handles.append(Line2D([], [], ls="none", marker="s", ms=10, mfc="white", mec="#777777", mew=2.2,
                          label="exit (dotted circle: α_d)"))
    if inp.missions:
        handles.append(Line2D([], [], ls="none", marker="o", ms=3 if dense else 5, mfc="#333333" if dense else "white",
                              mec="#555555", mew=0 if dense else 0.9, label="mission waypoints"))
    marks = _replan_points(inp)
    for x_km, y_km, sent in marks:
        ax.plot([x_km], [y_km], ls="none", marker="*", ms=13, mfc="#7B2D8E" if sent else "white", mec="#7B2D8E",
                mew=1.4, zorder=12)
    if marks:
        handles.append(Line2D([], [], ls="none", marker="*", ms=11, mfc="#7B2D8E", mec="#7B2D8E",
                              label="re-planned here (hollow: kept)"))
    if inp.has_replay:
        handles.append(Line2D([], [], color="#555555", lw=1.1, ls=(0, (4, 3)), label="planned"))
        handles.append(Line2D([], [], color="#555555", lw=2.0, label="flown (replay)"))
    handles.append(Patch(facecolor="#AFC8DD", edgecolor="none", label="seen by a footprint (vehicle colour)"))
    handles.append(Patch(facecolor=UNCOVERED_COLOUR, alpha=0.45, edgecolor="none",
                         label=f"not covered ({100 * (1 - cov):.1f} %)"))
    handles.append(Patch(facecolor="#F6C9C9", edgecolor=NO_FLY_COLOUR, hatch="///", label="no-fly zone"))
    handles.append(Patch(facecolor="none", edgecolor=AREA_EDGE, lw=1.6, label=f"area Ω ({_fmt_area_km2(p.area_m2)})"))
    fig.legend(handles=handles, loc="upper left", bbox_to_anchor=(0.715, 0.92), fontsize=8.5, frameon=False)
    fig.text(0.715, 0.06, f"origin {p.frame.origin_lat_deg:.5f}°, {p.frame.origin_lon_deg:.5f}°\n"
             "local frame: x east, y north", fontsize=7.5, color="#555555")
    return png_bytes(fig, canvas)


def _replan_points(inp: ReportInput) -> list[tuple[float, float, bool]]:
    """Where each re-planned vehicle was (flown track, km) at each re-plan."""
    flown = {tr.vehicle: tr for tr in inp.flown}
    out = []
    for t_r, names, sent in inp.replans:
        for n in names:
            tr = flown.get(n)
            if tr is not None and tr.t_s[0] <= t_r <= tr.t_s[-1]:
                out.append((float(np.interp(t_r, tr.t_s, tr.x_m)) / 1e3, float(np.interp(t_r, tr.t_s, tr.y_m)) / 1e3,
                            sent))
    return out


def _scale_bar(fig: Figure, ax: Axes, length_km: float) -> None:
    """A scale bar of ``length_km`` drawn in the right-hand panel, below the legend (never over the map)."""
    pos = ax.get_position()
    x0, x1 = ax.get_xlim()
    frac = length_km / (x1 - x0) * pos.width
    left, y = 0.72, 0.16
    fig.add_artist(Line2D([left, left + frac], [y, y], transform=fig.transFigure, color="black", lw=4,
                          solid_capstyle="butt"))
    for xt in (left, left + frac):
        fig.add_artist(Line2D([xt, xt], [y - 0.008, y + 0.008], transform=fig.transFigure, color="black", lw=1))
    fig.text(left, y + 0.018, f"scale: {_fmt_km(length_km)}", fontsize=8.5)


def _fmt_area_km2(m2: float) -> str:
    km2 = m2 / 1e6
    return f"{km2:,.0f} km²" if km2 >= 100 else f"{km2:.3g} km²"


def _short_m(m: float) -> str:
    return f"{m / 1000:g} km" if m >= 1000 else f"{m:.0f} m"


def coverage_time_png(inp: ReportInput, summary: Summary, *, width_in: float = 9.5) -> bytes:
    """Coverage of Ω (exact, %) against mission time: fleet and per vehicle, planned and flown, with the ceiling."""
    p = inp.problem
    colours = colours_for(p)
    tl = summary.timeline
    if tl is None:
        raise ValueError("summary has no timeline")
    t_end = float(tl.t_s[-1])
    if summary.flown_timeline is not None:
        t_end = max(t_end, float(summary.flown_timeline.t_s[-1]))
    unit, div = ("h", 3600.0) if t_end > 5 * 3600 else ("min", 60.0) if t_end > 600 else ("s", 1.0)
    fig, canvas = new_canvas(width_in, 5.0)
    ax = fig.add_axes((0.08, 0.11, 0.6, 0.8))
    replay = summary.flown_timeline is not None
    ax.plot(tl.t_s / div, 100 * tl.fleet, color="black", lw=2.6, label="fleet" + (" (planned)" if replay else ""))
    for name, f in tl.per_vehicle.items():
        ax.plot(tl.t_s / div, 100 * f, color=colours[name], lw=1.6,
                label=name + " alone" + (" (planned)" if replay else ""))
    if replay:
        ftl = summary.flown_timeline
        assert ftl is not None
        ax.plot(ftl.t_s / div, 100 * ftl.fleet, color="black", lw=2.0, ls=(0, (4, 2)), label="fleet (flown)")
        for name, f in ftl.per_vehicle.items():
            ax.plot(ftl.t_s / div, 100 * f, color=colours.get(name, "grey"), lw=1.2, ls=(0, (4, 2)),
                    label=f"{name} alone (flown)")
    ceil = 100 * p.sweep_ceiling_fraction
    raw = 100 * sum(v.sweep_capacity_m2 for v in p.vehicles) / p.area_m2
    ceil_label = (f"sweep ceiling Σ2rvT/|Ω| = {ceil:.1f} %" if raw <= 100 else
                  f"sweep ceiling Σ2rvT/|Ω| = {raw:.0f} %\n(capped at 100 %)")
    ax.axhline(ceil, color=NO_FLY_COLOUR, lw=1.2, ls="--", label=ceil_label)
    for v in p.vehicles:
        if v.name in tl.per_vehicle:
            ax.axvline(v.exit.t_s / div, color=colours[v.name], lw=0.8, ls=":", alpha=0.8)
    for k, (t_r, _names, sent) in enumerate(inp.replans):
        ax.axvline(t_r / div, color="#7B2D8E", lw=1.3 if sent else 0.9, ls="-" if sent else (0, (1, 2)),
                   alpha=0.9, label=("re-plan (sent; dotted: kept)" if k == 0 else None))
    final = 100 * float(tl.fleet[-1])
    label = f"{final:.1f} %"
    if replay:
        assert summary.flown_timeline is not None
        label = f"planned {final:.1f} %, flown {100 * float(summary.flown_timeline.fleet[-1]):.1f} %"
    ax.annotate(label, (float(tl.t_s[-1]) / div, final), xytext=(-6, 7), textcoords="offset points",
                fontsize=9, fontweight="bold", ha="right")
    ax.set_xlim(0, t_end / div * 1.01)
    ax.set_ylim(0, 105)
    ax.set_xlabel(f"mission time ({unit}); dotted verticals: each vehicle's exit time")
    ax.set_ylabel("area of Ω covered (%)")
    ax.set_title(f"{inp.name}: coverage over time (exact, from the paths)", fontsize=11, loc="left")
    ax.grid(True, color="#DDDDDD", lw=0.5)
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8.5, frameon=False)
    return png_bytes(fig, canvas)


def trajectories_extent_m(trs: Sequence[Trajectory]) -> tuple[float, float, float, float]:
    """(min x, min y, max x, max y) over the trajectories, metres."""
    xs = np.concatenate([tr.x_m for tr in trs])
    ys = np.concatenate([tr.y_m for tr in trs])
    return float(xs.min()), float(ys.min()), float(xs.max()), float(ys.max())
