"""Read area / no-fly polygons drawn elsewhere: GeoJSON files and QGroundControl ``.plan`` files.

Returns polygons in WGS84 as (exterior, holes) rings of (lat_deg, lon_deg) points, ring not closed.
GeoJSON coordinates are [lon, lat] (RFC 7946); a ``.plan`` gives its geofence inclusion polygons, or
the polygon of a Survey complex item when it has no inclusion fence.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

LatLonRing = list[tuple[float, float]]
PolygonLatLon = tuple[LatLonRing, list[LatLonRing]]


def read_polygons(path: Path, *, kind: str, layer: Any = None) -> list[PolygonLatLon]:
    """Polygons from a ``geojson`` or ``qgc_plan`` file; ``layer`` selects GeoJSON features by ``name``
    property, or ``"inclusion"``/``"exclusion"`` fence polygons of a plan. Raises ValueError/OSError."""
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise ValueError(f"not valid JSON (line {e.lineno}: {e.msg})") from None
    if kind == "geojson":
        return _geojson_polygons(doc, layer)
    if kind == "qgc_plan":
        return _plan_polygons(doc, layer)
    raise ValueError(f"unknown polygon source kind {kind!r}")


def _ring(coords: Any) -> LatLonRing:
    pts = [(float(c[1]), float(c[0])) for c in coords]
    if len(pts) > 1 and pts[0] == pts[-1]:
        pts = pts[:-1]
    return pts


def _geojson_polygons(doc: Any, layer: Any) -> list[PolygonLatLon]:
    if not isinstance(doc, dict) or "type" not in doc:
        raise ValueError("not a GeoJSON object (no 'type')")
    feats: list[tuple[dict[str, Any], dict[str, Any]]] = []
    if doc["type"] == "FeatureCollection":
        feats = [(f.get("properties") or {}, f.get("geometry") or {}) for f in doc.get("features", [])]
    elif doc["type"] == "Feature":
        feats = [(doc.get("properties") or {}, doc.get("geometry") or {})]
    else:
        feats = [({}, doc)]
    out: list[PolygonLatLon] = []
    for props, geom in feats:
        if layer is not None and props.get("name") != layer:
            continue
        t = geom.get("type")
        if t == "Polygon":
            rings = geom["coordinates"]
            out.append((_ring(rings[0]), [_ring(h) for h in rings[1:]]))
        elif t == "MultiPolygon":
            for rings in geom["coordinates"]:
                out.append((_ring(rings[0]), [_ring(h) for h in rings[1:]]))
    if not out:
        raise ValueError("no Polygon or MultiPolygon" + (f" named {layer!r}" if layer is not None else ""))
    return out


def _plan_polygons(doc: Any, layer: Any) -> list[PolygonLatLon]:
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise ValueError("not a QGroundControl plan (fileType is not 'Plan')")
    want_inclusion = layer != "exclusion"
    polys = (doc.get("geoFence") or {}).get("polygons") or []
    fence: list[PolygonLatLon] = [([(float(a), float(b)) for a, b in p["polygon"]], [])
                                  for p in polys if bool(p.get("inclusion", True)) == want_inclusion]
    if fence:
        return fence
    if want_inclusion:
        for it in (doc.get("mission") or {}).get("items", []):
            if it.get("type") == "ComplexItem" and it.get("polygon"):
                return [([(float(a), float(b)) for a, b in it["polygon"]], [])]
    raise ValueError(f"no {'inclusion' if want_inclusion else 'exclusion'} geofence polygon or Survey polygon")
