"""Read area / no-fly polygons drawn elsewhere: GeoJSON files and QGroundControl ``.plan`` files.

Returns polygons in WGS84 as (exterior, holes) rings of (lat_deg, lon_deg) points, ring not closed.
GeoJSON coordinates are [lon, lat(, alt)] (RFC 7946); Features, FeatureCollections, bare geometries,
MultiPolygons and GeometryCollections are read, features without geometry skipped. A ``.plan`` gives
its geofence polygons (inclusion ones, or exclusion ones with ``layer = "exclusion"``), or, when it has
no inclusion fence, the polygon of its Survey (or other polygon-based) complex item. ``//`` comment lines,
which some hand-edited plans carry (PX4's test plans do), are ignored.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

LatLonRing = list[tuple[float, float]]
PolygonLatLon = tuple[LatLonRing, list[LatLonRing]]


def _loads(text: str) -> Any:
    try:
        return json.loads(text, parse_constant=_no_constant)
    except json.JSONDecodeError as first:
        # Hand-edited plans sometimes carry whole-line // comments; strict JSON has none.
        stripped = "\n".join("" if ln.lstrip().startswith("//") else ln for ln in text.split("\n"))
        if stripped != text:
            try:
                return json.loads(stripped, parse_constant=_no_constant)
            except json.JSONDecodeError:
                pass
        raise ValueError(f"not valid JSON (line {first.lineno}: {first.msg})") from None


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number (strict JSON has no NaN or Infinity)")


def _coordinate(v: Any) -> float:
    """A coordinate: a finite JSON number (not a string, not a boolean), else ValueError."""
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ValueError(v)
    return float(v)


def _enough_points(ring: LatLonRing, where: str) -> None:
    """A ring needs 3 distinct points (GEOS has crashed the interpreter on an empty hole ring)."""
    n = len(set(ring))
    if n < 3:
        raise ValueError(f"{where}: a polygon ring needs at least 3 distinct points, got {n}")


def read_polygons(path: Path, *, kind: str, layer: Any = None) -> list[PolygonLatLon]:
    """Polygons from a ``geojson`` or ``qgc_plan`` file; ``layer`` selects GeoJSON features by ``name``
    property, or ``"inclusion"``/``"exclusion"`` fence polygons of a plan. Raises ValueError/OSError."""
    text = Path(path).read_text(encoding="utf-8-sig")
    doc = _loads(text)
    try:
        if kind == "geojson":
            return _geojson_polygons(doc, layer)
        if kind == "qgc_plan":
            return _plan_polygons(doc, layer)
    except (TypeError, AttributeError, KeyError, IndexError) as e:
        # a member of the wrong JSON type where an object or an array belongs (e.g. "geometry": 5)
        what = "GeoJSON" if kind == "geojson" else "QGroundControl plan"
        raise ValueError(f"not a {what} tic3 can read: a member has the wrong JSON type "
                         f"({type(e).__name__}: {e})") from None
    raise ValueError(f"unknown polygon source kind {kind!r}")


def _ring(coords: Any, where: str) -> LatLonRing:
    try:
        pts = [(_coordinate(c[1]), _coordinate(c[0])) for c in coords]
    except (TypeError, ValueError, IndexError, KeyError):
        raise ValueError(f"{where}: coordinates must be [lon, lat] pairs of finite numbers") from None
    if len(pts) > 1 and pts[0] == pts[-1]:
        pts = pts[:-1]
    _enough_points(pts, where)
    for lat, lon in pts:
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise ValueError(f"{where}: [{lon}, {lat}] is not a valid [lon, lat] (GeoJSON puts longitude first)")
    return pts


def _geometry_polygons(geom: dict[str, Any], where: str) -> list[PolygonLatLon]:
    t = geom.get("type")
    out: list[PolygonLatLon] = []
    if t == "Polygon":
        rings = geom.get("coordinates") or []
        if rings:
            out.append((_ring(rings[0], where), [_ring(h, where) for h in rings[1:]]))
    elif t == "MultiPolygon":
        for rings in geom.get("coordinates") or []:
            if rings:
                out.append((_ring(rings[0], where), [_ring(h, where) for h in rings[1:]]))
    elif t == "GeometryCollection":
        for k, g in enumerate(geom.get("geometries") or []):
            if isinstance(g, dict):
                out.extend(_geometry_polygons(g, f"{where}.geometries[{k}]"))
    return out


def _geojson_polygons(doc: Any, layer: Any) -> list[PolygonLatLon]:
    if not isinstance(doc, dict) or "type" not in doc:
        raise ValueError("not a GeoJSON object (no 'type')")
    feats: list[tuple[dict[str, Any], dict[str, Any], str]] = []
    if doc["type"] == "FeatureCollection":
        for k, f in enumerate(doc.get("features") or []):
            if isinstance(f, dict):
                feats.append((f.get("properties") or {}, f.get("geometry") or {}, f"features[{k}]"))
    elif doc["type"] == "Feature":
        feats = [(doc.get("properties") or {}, doc.get("geometry") or {}, "feature")]
    else:
        feats = [({}, doc, "geometry")]
    out: list[PolygonLatLon] = []
    names: list[str] = []
    for props, geom, where in feats:
        if isinstance(props.get("name"), str):
            names.append(props["name"])
        if layer is not None and props.get("name") != layer:
            continue
        out.extend(_geometry_polygons(geom, where))
    if not out:
        if layer is not None:
            known = f" (feature names: {', '.join(sorted(set(names)))})" if names else " (no feature has a name)"
            raise ValueError(f"no Polygon or MultiPolygon named {layer!r}{known}")
        raise ValueError("no Polygon or MultiPolygon")
    return out


def _latlon_list(pts: Any, where: str) -> LatLonRing:
    try:
        ring = [(_coordinate(p[0]), _coordinate(p[1])) for p in pts]
    except (TypeError, ValueError, IndexError, KeyError):
        raise ValueError(f"{where}: must be a list of [lat, lon] finite numbers") from None
    if len(ring) > 1 and ring[0] == ring[-1]:
        ring = ring[:-1]
    _enough_points(ring, where)
    for lat, lon in ring:
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise ValueError(f"{where}: [{lat}, {lon}] is not a valid [lat, lon] (a .plan puts latitude first)")
    return ring


def _plan_polygons(doc: Any, layer: Any) -> list[PolygonLatLon]:
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise ValueError("not a QGroundControl plan (fileType is not 'Plan')")
    if layer not in (None, "inclusion", "exclusion"):
        raise ValueError(f"layer must be 'inclusion' or 'exclusion' for a .plan, got {layer!r}")
    want_inclusion = layer != "exclusion"
    polys = (doc.get("geoFence") or {}).get("polygons") or []
    fence: list[PolygonLatLon] = [(_latlon_list(p.get("polygon"), f"geoFence.polygons[{k}].polygon"), [])
             for k, p in enumerate(polys) if isinstance(p, dict) and bool(p.get("inclusion", True)) == want_inclusion]
    if fence:
        return fence
    if want_inclusion:
        for k, it in enumerate((doc.get("mission") or {}).get("items") or []):
            if isinstance(it, dict) and it.get("type") == "ComplexItem" and it.get("polygon"):
                return [(_latlon_list(it["polygon"], f"mission.items[{k}].polygon"), [])]
    raise ValueError(f"no {'inclusion' if want_inclusion else 'exclusion'} geofence polygon"
                     + (" or Survey polygon" if want_inclusion else ""))
