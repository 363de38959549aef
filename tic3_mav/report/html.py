"""report.html: one self-contained page (no network: images inlined as base64, plain JS, no CDN).

The interactive map is an inline SVG in kilometres of the local frame (x east, y north) on a plain
background: no map tiles are available offline, so there is no basemap.
"""

from __future__ import annotations

import base64
import html
import json
import math

import numpy as np
from shapely.geometry import LineString
from shapely.geometry.base import BaseGeometry

from tic3_mav import __version__
from tic3_mav.evaluate import Evaluation, swath
from tic3_mav.report.figures import NO_FLY_COLOUR, colours_for, polygon_parts
from tic3_mav.report.model import ReportInput, Summary, waypoint_path
from tic3_mav.report.table import fleet_lines, headers, row_cells
from tic3_mav.trajectory import Trajectory

_CMD_NAMES = {16: "WAYPOINT", 17: "LOITER_UNLIM", 19: "LOITER_TIME", 21: "LAND", 22: "TAKEOFF"}


def _svg_path_d(geom: BaseGeometry, tol_km: float) -> str:
    parts = []
    for poly in polygon_parts(geom.simplify(tol_km * 1e3, preserve_topology=True)):
        for ring in (poly.exterior, *poly.interiors):
            xy = np.asarray(ring.coords) / 1e3
            parts.append("M" + " L".join(f"{x:.3f},{-y:.3f}" for x, y in xy) + " Z")
    return " ".join(parts)


def _svg_polyline(tr: Trajectory, tol_km: float) -> str:
    line = LineString(tr.xy / 1e3).simplify(tol_km, preserve_topology=False)
    return " ".join(f"{x:.3f},{-y:.3f}" for x, y in np.asarray(line.coords))


def _esc(s: object) -> str:
    return html.escape(str(s), quote=True)


def _checks_table(title: str, ev: Evaluation) -> str:
    rows = "".join(
        f"<tr class=\"{'ok' if c.ok else 'fail'}\"><td>{'ok' if c.ok else 'FAIL'}</td><td>{_esc(c.name)}</td>"
        f"<td class=\"num\">{_esc('∞' if not math.isfinite(c.margin) else f'{c.margin:,.2f}')} {_esc(c.unit)}</td>"
        f"<td>{_esc(c.detail)}</td></tr>" for c in ev.checks)
    return (f"<h3>{_esc(title)}</h3><table class=\"checks\"><tr><th></th><th>check</th><th>margin</th>"
            f"<th>detail</th></tr>{rows}</table>")


def interactive_map_svg(inp: ReportInput) -> str:
    """The SVG (km, y flipped for screen) with layers: area, no-fly, swaths, planned, waypoints, flown."""
    p = inp.problem
    colours = colours_for(p)
    minx, miny, maxx, maxy = inp.extent_m()
    w, h = (maxx - minx) / 1e3, (maxy - miny) / 1e3
    pad = 0.05 * max(w, h)
    vb = (minx / 1e3 - pad, -maxy / 1e3 - pad, w + 2 * pad, h + 2 * pad)
    tol = max(w, h) / 3000.0
    # Sizes in screen pixels for a ~900 px wide map; the page's JS rescales them on zoom (no vector-effect,
    # so viewers without JS or without non-scaling strokes draw the same picture).
    unit = max(w, h) / 900.0
    r_wp, r_mark, sq = 2.6 * unit, 6 * unit, 13 * unit

    def sw(px: float) -> str:
        return f'stroke-width="{px * unit:.5f}" data-sw="{px:g}"'
    el: list[str] = []
    el.append(f'<path class="L-area" d="{_svg_path_d(p.area, tol)}" fill="#f4f4f4" fill-rule="evenodd" '
              f'stroke="#303030" {sw(1.6)}><title>area Ω: {p.area_m2 / 1e6:,.3f} km²</title></path>')
    for z in p.no_fly:
        el.append(f'<path class="L-nofly" d="{_svg_path_d(z.polygon, tol)}" fill="{NO_FLY_COLOUR}" fill-opacity="0.25" '
                  f'fill-rule="evenodd" stroke="{NO_FLY_COLOUR}" {sw(1.4)}><title>no-fly zone '
                  f'{_esc(z.name)}: {z.polygon.area / 1e6:,.3f} km²</title></path>')
    tracks = inp.flown if inp.has_replay else inp.plan.trajectories
    for tr in tracks:
        seen = swath(tr, p.vehicle(tr.vehicle).footprint_radius_m).intersection(p.area)
        el.append(f'<path class="L-swath V-{_esc(tr.vehicle)}" d="{_svg_path_d(seen, tol)}" '
                  f'fill="{colours[tr.vehicle]}" '
                  f'fill-opacity="0.15" fill-rule="evenodd" stroke="none"><title>{_esc(tr.vehicle)} footprint swath'
                  f'</title></path>')
    dash = f' stroke-dasharray="{6 * unit:.5f} {4 * unit:.5f}" data-da="6 4"' if inp.has_replay else ""
    for tr in inp.plan.trajectories:
        el.append(f'<polyline class="L-planned V-{_esc(tr.vehicle)}" points="{_svg_polyline(tr, tol)}" fill="none" '
                  f'stroke="{colours[tr.vehicle]}" {sw(1.8)}{dash}>'
                  f'<title>{_esc(tr.vehicle)} planned trajectory, {tr.length_m / 1e3:,.2f} km</title></polyline>')
    for tr in inp.flown:
        el.append(f'<polyline class="L-flown V-{_esc(tr.vehicle)}" points="{_svg_polyline(tr, tol)}" fill="none" '
                  f'stroke="{colours.get(tr.vehicle, "grey")}" {sw(2.2)}><title>{_esc(tr.vehicle)} flown track'
                  f'</title></polyline>')
    for m in inp.missions:
        if m.vehicle not in colours:
            continue
        wp = waypoint_path(p, m)
        if not len(wp):
            continue
        c = colours[m.vehicle]
        pts = " ".join(f"{x / 1e3:.4f},{-y / 1e3:.4f}" for x, y in zip(wp.x_m, wp.y_m, strict=True))
        el.append(f'<polyline class="L-wp V-{_esc(m.vehicle)}" points="{pts}" fill="none" stroke="{c}" '
                  f'{sw(1)} stroke-opacity="0.9"/>')
        for s, cmd, x, y, la, lo in zip(wp.seq, wp.command, wp.x_m, wp.y_m, wp.lat_deg, wp.lon_deg, strict=True):
            el.append(f'<circle class="L-wp V-{_esc(m.vehicle)} wpt" cx="{x / 1e3:.4f}" cy="{-y / 1e3:.4f}" '
                      f'r="{r_wp:.4f}" '
                      f'fill="white" stroke="{c}" {sw(1.2)}><title>{_esc(m.vehicle)} #{s} '
                      f'{_CMD_NAMES.get(cmd, cmd)}  {la:.7f}°, {lo:.7f}°  (x {x / 1e3:,.3f} km, y {y / 1e3:,.3f} km)'
                      f'</title></circle>')
    for v in p.vehicles:
        if v.name not in colours or v.name not in {t.vehicle for t in inp.plan.trajectories}:
            continue
        c = colours[v.name]
        ex, ey = v.exit.x_m / 1e3, -v.exit.y_m / 1e3
        el.append(f'<rect class="L-ends V-{_esc(v.name)} sq" data-cx="{ex:.4f}" data-cy="{ey:.4f}" '
                  f'x="{ex - sq / 2:.4f}" y="{ey - sq / 2:.4f}" width="{sq:.4f}" height="{sq:.4f}" fill="white" '
                  f'stroke="{c}" {sw(2.5)}><title>{_esc(v.name)} exit at t = {v.exit.t_s:g} s '
                  f'(α_d {v.exit.distance_tolerance_m:g} m)</title></rect>')
        el.append(f'<circle class="L-ends V-{_esc(v.name)} mark" cx="{v.entry.x_m / 1e3:.4f}" '
                  f'cy="{-v.entry.y_m / 1e3:.4f}" r="{r_mark:.4f}" fill="{c}" stroke="black" {sw(1)}>'
                  f'<title>{_esc(v.name)} entry at t = {v.entry.t_s:g} s</title></circle>')
    body = "\n".join(el)
    return (f'<svg id="map" viewBox="{vb[0]:.4f} {vb[1]:.4f} {vb[2]:.4f} {vb[3]:.4f}" '
            f'preserveAspectRatio="xMidYMid meet" data-vb="{vb[0]:.4f} {vb[1]:.4f} {vb[2]:.4f} {vb[3]:.4f}">'
            f'\n{body}\n</svg>')


_CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',Roboto,sans-serif;margin:1.5em auto;max-width:1200px;color:#222;
padding:0 1em;line-height:1.4}
h1{font-size:1.5em;margin-bottom:.2em} h2{margin-top:1.6em;border-bottom:1px solid #ddd} h3{margin-bottom:.3em}
table{border-collapse:collapse;margin:.5em 0;font-size:.92em} td,th{border:1px solid #ccc;padding:.25em .6em}
th{background:#f0f0f0;text-align:left} td.num{text-align:right;font-variant-numeric:tabular-nums}
tr.fail td{background:#fde2e2} tr.ok td:first-child{color:#1a7f37} tr.fail td:first-child{color:#b00;font-weight:bold}
img{max-width:100%;border:1px solid #ddd} .muted{color:#666;font-size:.9em}
#mapbox{position:relative;border:1px solid #bbb;background:#fff;height:620px;user-select:none}
#map{width:100%;height:100%;cursor:grab} #map.drag{cursor:grabbing}
#readout{position:absolute;left:8px;bottom:6px;background:rgba(255,255,255,.85);padding:2px 6px;font-size:.85em}
#controls label{margin-right:1em;white-space:nowrap} .swatch{display:inline-block;width:.9em;height:.9em;
vertical-align:middle;margin-right:.25em;border:1px solid #333}
"""

_JS = r"""
(function(){
  const svg=document.getElementById('map'); const box=document.getElementById('mapbox');
  const home=svg.dataset.vb.split(' ').map(Number); let vb=home.slice();
  const readout=document.getElementById('readout');
  function apply(){ svg.setAttribute('viewBox',vb.join(' '));
    const r=svg.getBoundingClientRect();
    const px=Math.max(vb[2]/Math.max(r.width,1),vb[3]/Math.max(r.height,1));
    svg.querySelectorAll('[data-da]').forEach(e=>e.setAttribute('stroke-dasharray',
      e.dataset.da.split(' ').map(v=>(+v*px).toFixed(6)).join(' ')));
    svg.querySelectorAll('[data-sw]').forEach(e=>e.setAttribute('stroke-width',(+e.dataset.sw*px).toFixed(6)));
    svg.querySelectorAll('circle.wpt').forEach(c=>c.setAttribute('r',(2.6*px).toFixed(6)));
    svg.querySelectorAll('circle.mark').forEach(c=>c.setAttribute('r',(6*px).toFixed(6)));
    svg.querySelectorAll('rect.sq').forEach(r=>{ const s=13*px; r.setAttribute('x',(+r.dataset.cx-s/2).toFixed(5));
      r.setAttribute('y',(+r.dataset.cy-s/2).toFixed(5)); r.setAttribute('width',s.toFixed(5));
      r.setAttribute('height',s.toFixed(5)); }); }
  function toMap(ev){ const r=svg.getBoundingClientRect(); const s=Math.max(vb[2]/r.width,vb[3]/r.height);
    const ox=vb[0]+vb[2]/2-s*r.width/2, oy=vb[1]+vb[3]/2-s*r.height/2;
    return [ox+(ev.clientX-r.left)*s, oy+(ev.clientY-r.top)*s]; }
  svg.addEventListener('wheel',ev=>{ ev.preventDefault(); const [mx,my]=toMap(ev);
    const k=Math.exp((ev.deltaY>0?1:-1)*0.15); vb=[mx-(mx-vb[0])*k,my-(my-vb[1])*k,vb[2]*k,vb[3]*k]; apply(); },
    {passive:false});
  let drag=null;
  svg.addEventListener('mousedown',ev=>{ drag=[ev.clientX,ev.clientY,vb[0],vb[1]]; svg.classList.add('drag'); });
  window.addEventListener('mouseup',()=>{ drag=null; svg.classList.remove('drag'); });
  window.addEventListener('mousemove',ev=>{ if(drag){ const r=svg.getBoundingClientRect();
      const s=Math.max(vb[2]/r.width,vb[3]/r.height); vb[0]=drag[2]-(ev.clientX-drag[0])*s;
      vb[1]=drag[3]-(ev.clientY-drag[1])*s; apply(); }
    if(ev.target.closest && ev.target.closest('#map')){ const [x,y]=toMap(ev);
      readout.textContent='x '+x.toFixed(3)+' km east, y '+(-y).toFixed(3)+' km north'; } });
  svg.addEventListener('dblclick',()=>{ vb=home.slice(); apply(); });
  document.getElementById('reset').addEventListener('click',()=>{ vb=home.slice(); apply(); });
  function vis(){ const on={}; document.querySelectorAll('#controls input').forEach(i=>on[i.value]=i.checked);
    svg.querySelectorAll('[class]').forEach(e=>{ let show=true;
      e.getAttribute('class').split(' ').forEach(c=>{ if(c in on && !on[c]) show=false; });
      e.style.display=show?'':'none'; }); }
  document.querySelectorAll('#controls input').forEach(i=>i.addEventListener('change',vis));
  window.addEventListener('resize',apply); apply(); vis();
})();
"""


def _img(png: bytes, alt: str) -> str:
    return f'<img alt="{_esc(alt)}" src="data:image/png;base64,{base64.b64encode(png).decode("ascii")}">'


def render_html(inp: ReportInput, summary: Summary, *, map_png: bytes | None = None,
                time_png: bytes | None = None, extra_html: str = "") -> str:
    """The whole report page as one HTML string (UTF-8, no external references)."""
    p = inp.problem
    colours = colours_for(p)
    h = headers(summary)
    num = ' class="num"'
    table = ("<table class=\"summary\"><tr>" + "".join(f"<th>{_esc(c)}</th>" for c in h) + "</tr>"
             + "".join("<tr>" + "".join(f"<td{num if i >= 2 else ''}>{_esc(c)}</td>"
                                        for i, c in enumerate(row_cells(summary, r))) + "</tr>" for r in summary.rows)
             + "</table>")
    fleet = "<table class=\"fleet\">" + "".join(f"<tr><th>{_esc(k)}</th><td>{_esc(v)}</td></tr>"
                                                for k, v in fleet_lines(summary)) + "</table>"
    checks = _checks_table("Planned trajectories", summary.evaluation)
    if summary.waypoint_evaluation is not None:
        checks += _checks_table("Mission waypoint paths (straight legs)", summary.waypoint_evaluation)
    if summary.flown_evaluation is not None:
        checks += _checks_table("Flown tracks (replay)", summary.flown_evaluation)
    layer_boxes = [("L-area", "area Ω"), ("L-nofly", "no-fly zones"), ("L-swath", "footprint swaths"),
                   ("L-planned", "planned trajectories")]
    if inp.missions:
        layer_boxes.append(("L-wp", "mission waypoints"))
    if inp.has_replay:
        layer_boxes.append(("L-flown", "flown tracks"))
    layer_boxes.append(("L-ends", "entry / exit"))
    controls = "".join(f'<label><input type="checkbox" value="{k}" checked> {_esc(t)}</label>' for k, t in layer_boxes)
    controls += "<br>" + "".join(
        f'<label><input type="checkbox" value="V-{_esc(tr.vehicle)}" checked> <span class="swatch" '
        f'style="background:{colours[tr.vehicle]}"></span>{_esc(tr.vehicle)}</label>' for tr in inp.plan.trajectories)
    pics = ""
    if map_png is not None:
        pics += "<h2>Coverage map</h2>" + _img(map_png, "coverage map")
    if time_png is not None:
        pics += "<h2>Coverage over time</h2>" + _img(time_png, "coverage over time")
    fr = p.frame
    data = json.dumps(summary.to_dict(), default=float).replace("</", "<\\/")
    replay_note = (f"<p class=\"muted\">Flown tracks from {_esc(inp.replay_source)}.</p>" if inp.has_replay else
                   "<p class=\"muted\">No replay in this folder (run <code>tic3 simulate</code> to add flown tracks)."
                   "</p>")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><meta name="viewport" content="width=device-width,initial-scale=1">
<title>{_esc(inp.name)}: coverage report</title><style>{_CSS}</style></head>
<body>
<h1>{_esc(inp.name)}: coverage report</h1>
<p class="muted">{_esc(inp.description)}<br>Plan by <b>{_esc(summary.method)}</b> (status {_esc(summary.status)},
runtime {summary.runtime_s:,.1f} s). Coverage is measured exactly from the paths (footprint disks swept along each
path, union, ∩ Ω), not from the planner's cells. Generated by tic3-mav {_esc(__version__)}.</p>
{replay_note}
<h2>Summary</h2>
{table}
<p class="muted">coverage %: the share of Ω the vehicle's footprint sees along its path; alone %: the share only it
sees (no other vehicle does); wp path %: the same for the straight legs between its mission waypoints; exit error:
distance and time difference (positive = late) from the exit at the end of the path; ! marks an exit outside α_d/α_t.
</p>
{fleet}
<h2>Constraint checks</h2>
{checks}
{extra_html}
<h2>Interactive map</h2>
<p class="muted">Wheel to zoom, drag to pan, double-click to reset; hover a waypoint for its sequence number and
WGS84 position. Plain background: no map tiles are available offline, so there is no basemap. Coordinates are km
in the local frame (x east, y north) around the origin {fr.origin_lat_deg:.6f}°, {fr.origin_lon_deg:.6f}°.</p>
<div id="controls">{controls} <button id="reset" type="button">reset view</button></div>
<div id="mapbox">{interactive_map_svg(inp)}<div id="readout"></div></div>
{pics}
<script type="application/json" id="report-data">{data}</script>
<script>{_JS}</script>
</body></html>
"""
