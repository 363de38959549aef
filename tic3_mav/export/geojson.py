"""The fleet ``plan.geojson``: area, no-fly zones, and per vehicle its waypoint path, planned trajectory,
footprint swath, entry and exit, with vehicle names and times as properties.

RFC 7946: WGS84, coordinates ``[lon, lat]`` (7 decimals, about 1 cm). Every feature has ``kind``
(area, no_fly, waypoints, trajectory, swath, entry, exit) and, where it belongs to one, ``vehicle``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.geometry import Point, mapping
from shapely.geometry.base import BaseGeometry

from tic3_mav.evaluate import swath
from tic3_mav.export.bundle import PlanExport
from tic3_mav.fileio import write_text_atomic
from tic3_mav.geo import LocalFrame


def to_lonlat(geom: BaseGeometry, frame: LocalFrame) -> BaseGeometry:
    """A local-metre geometry converted to WGS84 with (x, y) = (lon, lat), as GeoJSON wants."""

    def fn(xy: np.ndarray) -> np.ndarray:
        lat, lon = frame.to_wgs84(xy[:, 0], xy[:, 1])
        return np.column_stack([np.round(lon, 7), np.round(lat, 7)])

    return shapely.transform(geom, fn)


def _feature(geom: BaseGeometry, frame: LocalFrame, **props: Any) -> dict[str, Any]:
    return {"type": "Feature", "properties": props, "geometry": mapping(to_lonlat(geom, frame))}


def _listify(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _listify(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_listify(v) for v in obj]
    return obj


def plan_geojson(export: PlanExport, *, scenario_name: str = "") -> dict[str, Any]:
    """The FeatureCollection for a prepared plan export."""
    p = export.problem
    fr = p.frame
    feats = [_feature(p.area, fr, kind="area", name=scenario_name or p.name, area_km2=round(p.area_m2 / 1e6, 3))]
    for z in p.no_fly:
        feats.append(_feature(z.polygon, fr, kind="no_fly", name=z.name))
    for ve in export.vehicles:
        v, tr, wp = ve.vehicle, ve.trajectory, ve.waypoints
        base = {"vehicle": v.name, "type": v.kind.value, "sysid": v.sysid}
        feats.append(_feature(wp.line(), fr, kind="waypoints", **base, count=wp.count,
                              t_s=[round(float(t), 2) for t in wp.t_s],
                              max_deviation_m=round(wp.max_deviation_m, 2), tolerance_m=round(wp.tolerance_m, 2)))
        simple = shapely.simplify(tr.line(), min(1.0, wp.tolerance_m / 10.0))
        feats.append(_feature(simple, fr, kind="trajectory", **base, t_start_s=round(tr.start_t_s, 2),
                              t_end_s=round(tr.end_t_s, 2), length_m=round(tr.length_m, 1)))
        r = v.footprint_radius_m
        sw = shapely.simplify(swath(tr, r).intersection(p.area), 0.002 * r)
        feats.append(_feature(sw, fr, kind="swath", **base, footprint_radius_m=r,
                              coverage_fraction=round(export.evaluation.per_vehicle_fraction.get(v.name, 0.0), 5)))
        feats.append(_feature(Point(tr.x_m[0], tr.y_m[0]), fr, kind="entry", **base, t_s=round(tr.start_t_s, 2)))
        feats.append(_feature(Point(v.exit.x_m, v.exit.y_m), fr, kind="exit", **base, t_s=round(v.exit.t_s, 2),
                              distance_tolerance_m=v.exit.distance_tolerance_m,
                              time_tolerance_s=v.exit.time_tolerance_s))
    return {"type": "FeatureCollection", "name": scenario_name or p.name, "features": _listify(feats)}


def write_geojson(path: str | Path, export: PlanExport, *, scenario_name: str = "") -> Path:
    """Write the fleet ``plan.geojson`` atomically (compact JSON, one feature per line)."""
    doc = plan_geojson(export, scenario_name=scenario_name)
    head = json.dumps({k: v for k, v in doc.items() if k != "features"}, allow_nan=False)[:-1]
    body = ",\n".join(json.dumps(f, allow_nan=False, separators=(",", ":")) for f in doc["features"])
    return write_text_atomic(path, head + ', "features": [\n' + body + "\n]}\n")

