"""The overlap map of a mapping plan: photos per point over the ground to map (a colour map), the ground under the
requested overlap outlined, and the mapping section of the HTML report (overlap figures, per-vehicle photos and
GSD, the QGroundControl Survey baseline beside the fleet, planned against flown).

Frame: local metres (pictures in km, x east, y north).
"""

from __future__ import annotations

import html
from typing import Any

import numpy as np
from matplotlib.colors import BoundaryNorm, ListedColormap

from tic3_mav.overlap import OverlapResult
from tic3_mav.problem import Problem
from tic3_mav.report.figures import add_geometry, new_canvas, png_bytes


def overlap_map_png(problem: Problem, overlap: OverlapResult, *, title: str, width_in: float = 9.0) -> bytes:
    """Photos per point (colour; grey = at least one photo but under the requested overlap, red outline) over the
    ground to map, with Ω's outline and the no-fly zones."""
    m = overlap.map
    x0, x1, y0, y1 = (v / 1e3 for v in m.extent_m())
    aspect = (y1 - y0) / max(x1 - x0, 1e-9)
    fig, canvas = new_canvas(width_in, max(4.0, min(12.0, 0.8 * width_in * aspect + 1.2)))
    ax = fig.add_axes((0.08, 0.08, 0.74, 0.84))
    counts = np.where(m.inside, m.counts, -1).astype(float)
    top = max(int(np.percentile(m.counts[m.inside], 99)) if m.inside.any() else 1, overlap.n_side * overlap.n_front)
    bounds = [-1.5, -0.5, 0.5] + [k + 0.5 for k in range(1, top + 1)]
    base = ["#ffffff", "#d62728"]  # outside the ground, no photo
    ramp = [_ramp((k - 1) / max(top - 1, 1)) for k in range(1, top + 1)]
    cmap = ListedColormap(base + ramp)
    norm = BoundaryNorm(bounds, cmap.N)
    im = ax.imshow(counts, origin="lower", extent=(x0, x1, y0, y1), cmap=cmap, norm=norm, interpolation="nearest")
    under = m.inside & ~m.ok
    if under.any():
        ax.contour(np.where(under, 1.0, 0.0), levels=[0.5], colors="#d62728", linewidths=1.2, origin="lower",
                   extent=(x0, x1, y0, y1))
    add_geometry(ax, problem.area, facecolor="none", edgecolor="#333333", linewidth=1.0)
    for z in problem.no_fly:
        add_geometry(ax, z.polygon, facecolor="#444444", alpha=0.5, edgecolor="#222222", linewidth=0.8)
    ax.set_xlabel("x east (km)")
    ax.set_ylabel("y north (km)")
    ax.set_aspect("equal")
    ax.set_title(f"{title}: {100 * overlap.fraction_at_overlap:.2f} % at side {overlap.side_overlap:.2f} / front "
                 f"{overlap.front_overlap:.2f} (≥ {overlap.n_side} strips × {overlap.n_front} photos)", fontsize=9)
    cax = fig.add_axes((0.85, 0.15, 0.03, 0.7))
    cb = fig.colorbar(im, cax=cax, ticks=[0, *list(range(1, top + 1, max(1, top // 10)))])
    cb.set_label("photos per point (red: none; outlined: under the requested overlap)")
    return png_bytes(fig, canvas)


def _ramp(f: float) -> str:
    """Pale yellow (few photos) to dark blue (many)."""
    a = np.array([255, 237, 160]) * (1 - f) + np.array([8, 48, 107]) * f
    return "#{:02x}{:02x}{:02x}".format(*tuple(int(v) for v in a))


def _gsd(x: float | None) -> str:
    return "" if x is None else f"{x:.2f}"


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:.1f} %"


def mapping_html(doc: dict[str, Any], flown: dict[str, Any] | None, pngs: dict[str, str]) -> str:
    """The mapping section: ``doc`` is summary.json's ``"mapping"``, ``flown`` replay.json's (or None), ``pngs``
    data-URI images by title."""
    e = html.escape
    o = doc["overlap"]
    rows = "".join(f"<tr><td>{e(n)}</td><td class=num>{v.get('lanes')}</td><td class=num>{v.get('photos')}</td>"
                   f"<td class=num>{(v.get('lane_km') or 0):.1f}</td><td class=num>{_gsd(v.get('gsd_cm_px'))}</td>"
                   f"<td>{'' if v.get('can_finish', True) else 'CANNOT FINISH'}</td></tr>"
                   for n, v in doc["vehicles"].items())
    under = "".join(f"<li>{u['area_m2']:,.0f} m² around ({u['x_m']:,.0f}, {u['y_m']:,.0f}) m</li>"
                    for u in o.get("under") or []) or "<li>none</li>"
    b = doc.get("qgc_baseline")
    side = ""
    if b:
        side = ("<table class=fleet><tr><th></th><th>fleet (tic3 mapping)</th><th>QGC Survey, "
                f"{e(b['vehicle'])} alone</th></tr>"
                f"<tr><th>lanes</th><td>{sum((v.get('lanes') or 0) for v in doc['vehicles'].values())}</td>"
                f"<td>{b['lanes']}</td></tr>"
                f"<tr><th>photos</th><td>{doc['photos']}</td><td>{b['photos']}</td></tr>"
                f"<tr><th>time to finish</th><td>{doc['survey_done_s'] / 60:.1f} min (last photo)</td>"
                f"<td>{b['time_to_finish_s'] / 60:.1f} min (entry to exit)</td></tr>"
                f"<tr><th>at the requested overlap</th><td>{_pct(o['fraction_at_overlap'])}</td>"
                f"<td>{_pct(b['fraction_at_overlap'])}</td></tr></table>")
    fl = ""
    if flown:
        fo = flown["overlap"]
        fl = (f"<p>Flown (photos from CAMERA_FEEDBACK in replay.mcap): <b>{_pct(fo['fraction_at_overlap'])}</b> at the "
              f"requested overlap, {fo['photos']} photos, min front {_pct(fo['min_front_overlap'])}, min side "
              f"{_pct(fo['min_side_overlap'])}; planned {_pct(o['fraction_at_overlap'])} "
              f"({100 * (fo['fraction_at_overlap'] - o['fraction_at_overlap']):+.2f} points).</p>")
    imgs = "".join(f"<h3>{e(t)}</h3><img alt=\"{e(t)}\" src=\"{src}\">" for t, src in pngs.items())
    return (f"<h2>Mapping: photogrammetric overlap</h2><p>{_pct(o['fraction_at_overlap'])} of the "
            f"{o['target_km2']:.3f} km² to map at side {o['side_overlap']:.2f} / front {o['front_overlap']:.2f} "
            f"(measured from the photo rectangles of the missions' camera plans: every point in ≥ {o['n_side']} strips "
            f"with ≥ {o['n_front']} photos each; min measured front overlap {_pct(o['min_front_overlap'])}, side "
            f"{_pct(o['min_side_overlap'])}; median {o['median_photos_per_point']:.0f} photos per point).</p>{fl}"
            "<table class=summary><tr><th>vehicle</th><th>lanes</th><th>photos</th><th>photo runs km</th>"
            f"<th>GSD cm/px</th><th></th></tr>{rows}</table><p>Ground under the requested overlap:</p><ul>{under}</ul>"
            f"{side}{imgs}")
