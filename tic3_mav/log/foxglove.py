"""Pure builders of Foxglove messages (dicts matching the official JSON Schemas) from tic3 values.

Frames: GeoJSON and LocationFix are WGS84 (GeoJSON positions are ``[lon, lat]``); SceneUpdate and
FrameTransform use the scenario's local frame ``local`` (x east, y north, z up, metres), with one child
frame per vehicle (its name) whose x axis points along the vehicle's heading.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from shapely.geometry import LineString, MultiPolygon, Polygon
from shapely.geometry.base import BaseGeometry

from tic3_mav.geo import LocalFrame
from tic3_mav.log.writer import stamp_ns
from tic3_mav.mission import (
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_MISSION,
    Mission,
    MissionItem,
)

LOCAL_FRAME = "local"
#: Decimal places kept for GeoJSON degrees: 1e-7° is about 1 cm, the resolution of MISSION_ITEM_INT.
GEOJSON_DECIMALS = 7

#: Commands whose x/y/z is a place the vehicle goes to (drawn on the mission path).
NAV_COMMANDS = frozenset({MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_UNLIM, MAV_CMD_NAV_LOITER_TIME,
                          MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF, 31})  # 31: NAV_LOITER_TO_ALT
MAV_CMD_NAMES = {16: "NAV_WAYPOINT", 17: "NAV_LOITER_UNLIM", 19: "NAV_LOITER_TIME", 20: "NAV_RETURN_TO_LAUNCH",
                 21: "NAV_LAND", 22: "NAV_TAKEOFF", 31: "NAV_LOITER_TO_ALT", 178: "DO_CHANGE_SPEED",
                 189: "DO_LAND_START", 206: "DO_SET_CAM_TRIGG_DIST"}

#: Vehicle colours (RGBA 0..1), in scenario order.
PALETTE = ((0.12, 0.47, 0.71), (1.0, 0.50, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16), (0.58, 0.40, 0.74),
           (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.50, 0.50, 0.50), (0.74, 0.74, 0.13), (0.09, 0.75, 0.81))


def color(i: int, alpha: float = 1.0) -> dict[str, float]:
    r, g, b = PALETTE[i % len(PALETTE)]
    return {"r": r, "g": g, "b": b, "a": alpha}


def rgba(r: float, g: float, b: float, a: float = 1.0) -> dict[str, float]:
    return {"r": r, "g": g, "b": b, "a": a}


# ---------------------------------------------------------------------------------------------- GeoJSON


def _ring_lonlat(frame: LocalFrame, coords: Any) -> list[list[float]]:
    xy = np.asarray(coords, dtype=float)[:, :2]
    lat, lon = frame.to_wgs84(xy[:, 0], xy[:, 1])
    return [[round(float(a), GEOJSON_DECIMALS), round(float(b), GEOJSON_DECIMALS)]
            for a, b in zip(lon, lat, strict=True)]


def geometry_lonlat(frame: LocalFrame, geom: BaseGeometry) -> dict[str, Any] | None:
    """A local-frame shapely geometry as a GeoJSON geometry in WGS84 ``[lon, lat]`` (None when empty).

    Polygons keep their holes; collections keep only their polygonal and linear parts."""
    if geom.is_empty:
        return None
    if isinstance(geom, Polygon):
        return {"type": "Polygon", "coordinates": [_ring_lonlat(frame, geom.exterior.coords),
                                                   *(_ring_lonlat(frame, r.coords) for r in geom.interiors)]}
    if isinstance(geom, MultiPolygon):
        return {"type": "MultiPolygon", "coordinates": [
            [_ring_lonlat(frame, p.exterior.coords), *(_ring_lonlat(frame, r.coords) for r in p.interiors)]
            for p in geom.geoms]}
    if isinstance(geom, LineString):
        return {"type": "LineString", "coordinates": _ring_lonlat(frame, geom.coords)}
    polys = [g for g in getattr(geom, "geoms", []) if isinstance(g, Polygon | MultiPolygon) and not g.is_empty]
    if polys:
        parts: list[Polygon] = []
        for g in polys:
            parts.extend(g.geoms if isinstance(g, MultiPolygon) else [g])
        return geometry_lonlat(frame, MultiPolygon(parts))
    return None


def feature(geometry: dict[str, Any] | None, properties: dict[str, Any]) -> dict[str, Any]:
    return {"type": "Feature", "geometry": geometry, "properties": properties}


def geojson_message(features: Iterable[dict[str, Any]]) -> dict[str, Any]:
    """A ``foxglove.GeoJSON`` message: a FeatureCollection as a string."""
    fc = {"type": "FeatureCollection", "features": [f for f in features if f["geometry"] is not None]}
    return {"geojson": json.dumps(fc, separators=(",", ":"), allow_nan=False)}


def mission_features(mission: Mission) -> list[dict[str, Any]]:
    """The mission as GeoJSON: the waypoint path (a LineString through every positional item, home
    first when the mission has one) and one Point per positional item with its item number ``seq``."""
    pts: list[dict[str, Any]] = []
    line: list[list[float]] = []
    for it in mission.items:
        if not _positional(it):
            continue
        pos = [round(it.lon_deg, GEOJSON_DECIMALS), round(it.lat_deg, GEOJSON_DECIMALS)]
        line.append(pos)
        pts.append(feature({"type": "Point", "coordinates": pos}, {
            "name": str(it.seq), "seq": it.seq, "command": it.command,
            "command_name": MAV_CMD_NAMES.get(it.command, str(it.command)), "frame": it.frame,
            "alt_m": float(it.z), "vehicle": mission.vehicle}))
    feats = []
    if len(line) >= 2:
        feats.append(feature({"type": "LineString", "coordinates": line},
                             {"name": f"{mission.vehicle} mission", "vehicle": mission.vehicle,
                              "items": len(mission.items)}))
    return feats + pts


def _positional(it: MissionItem) -> bool:
    return it.frame != MAV_FRAME_MISSION and (it.x != 0 or it.y != 0) and it.command != MAV_CMD_NAV_RETURN_TO_LAUNCH


def mission_local_xy(mission: Mission, frame: LocalFrame) -> np.ndarray:
    """(n, 2) local positions of the mission's positional items, in order."""
    ll = [(it.lat_deg, it.lon_deg) for it in mission.items if _positional(it)]
    if not ll:
        return np.zeros((0, 2))
    lat, lon = np.array(ll).T
    x, y = frame.to_local(lat, lon)
    return np.column_stack([x, y])


# ---------------------------------------------------------------------------------------- LocationFix


def location_fix(ns: int, *, frame_id: str, lat_deg: float, lon_deg: float, alt_m: float,
                 heading_rad_cw_north: float | None = None, rgba_color: dict[str, float] | None = None
                 ) -> dict[str, Any]:
    """A ``foxglove.LocationFix``: WGS84 degrees, altitude in metres; covariance unknown (type 0).

    ``heading_rad_cw_north`` is Foxglove's heading: radians clockwise from north."""
    msg: dict[str, Any] = {
        "timestamp": stamp_ns(ns),
        "frame_id": frame_id,
        "latitude": float(lat_deg),
        "longitude": float(lon_deg),
        "altitude": float(alt_m),
        "position_covariance": [0.0] * 9,
        "position_covariance_type": 0,
    }
    if heading_rad_cw_north is not None and math.isfinite(heading_rad_cw_north):
        msg["heading"] = float(heading_rad_cw_north % (2 * math.pi))
    if rgba_color is not None:
        msg["color"] = rgba_color
    return msg


def math_to_foxglove_heading(heading_rad: float) -> float:
    """Local-frame heading (radians CCW from east) -> Foxglove's (radians clockwise from north)."""
    return (math.pi / 2 - heading_rad) % (2 * math.pi)


# ------------------------------------------------------------------------------------ transforms, 3D


def quat_yaw(yaw_rad: float) -> dict[str, float]:
    """Quaternion of a rotation by ``yaw_rad`` about +z (CCW seen from above)."""
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw_rad / 2), "w": math.cos(yaw_rad / 2)}


def pose(x: float = 0.0, y: float = 0.0, z: float = 0.0, yaw_rad: float = 0.0) -> dict[str, Any]:
    return {"position": {"x": float(x), "y": float(y), "z": float(z)}, "orientation": quat_yaw(yaw_rad)}


def frame_transform(ns: int, child: str, *, x_m: float, y_m: float, z_m: float, yaw_rad: float,
                    parent: str = LOCAL_FRAME) -> dict[str, Any]:
    """A ``foxglove.FrameTransform`` placing frame ``child`` at (x, y, z) of ``parent``, rotated by yaw."""
    return {"timestamp": stamp_ns(ns), "parent_frame_id": parent, "child_frame_id": child,
            "translation": {"x": float(x_m), "y": float(y_m), "z": float(z_m)}, "rotation": quat_yaw(yaw_rad)}


def frame_transforms(transforms: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """A ``foxglove.FrameTransforms`` message."""
    return {"transforms": list(transforms)}


def entity(ns: int, entity_id: str, *, frame_id: str = LOCAL_FRAME, frame_locked: bool = False,
           lines: Sequence[dict[str, Any]] = (), cylinders: Sequence[dict[str, Any]] = (),
           arrows: Sequence[dict[str, Any]] = (), texts: Sequence[dict[str, Any]] = (),
           triangles: Sequence[dict[str, Any]] = (), metadata: dict[str, str] | None = None) -> dict[str, Any]:
    """A ``foxglove.SceneEntity`` with every required field (lifetime 0: until replaced)."""
    return {"timestamp": stamp_ns(ns), "frame_id": frame_id, "id": entity_id,
            "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": frame_locked,
            "metadata": [{"key": k, "value": v} for k, v in (metadata or {}).items()],
            "arrows": list(arrows), "cubes": [], "spheres": [], "cylinders": list(cylinders),
            "lines": list(lines), "triangles": list(triangles), "texts": list(texts), "models": []}


def line(points_xy: np.ndarray, *, z_m: float, rgba_color: dict[str, float], thickness_px: float = 2.0,
         loop: bool = False) -> dict[str, Any]:
    """A ``foxglove.LinePrimitive`` (screen-space thickness in pixels) through local points."""
    pts = [{"x": float(x), "y": float(y), "z": float(z_m)} for x, y in np.asarray(points_xy, dtype=float)[:, :2]]
    return {"type": 1 if loop else 0, "pose": pose(), "thickness": float(thickness_px), "scale_invariant": True,
            "points": pts, "color": rgba_color, "colors": [], "indices": []}


def polygon_lines(geom: BaseGeometry, *, z_m: float, rgba_color: dict[str, float], thickness_px: float = 2.0
                  ) -> list[dict[str, Any]]:
    """Outline loops (exterior and holes) of a polygonal geometry."""
    polys = list(geom.geoms) if isinstance(geom, MultiPolygon) else [geom] if isinstance(geom, Polygon) else []
    out = []
    for p in polys:
        for ring in (p.exterior, *p.interiors):
            xy = np.asarray(ring.coords)[:-1]
            if len(xy) >= 2:
                out.append(line(xy, z_m=z_m, rgba_color=rgba_color, thickness_px=thickness_px, loop=True))
    return out


def vehicle_marker(ns: int, name: str, *, index: int, footprint_radius_m: float, size_m: float) -> dict[str, Any]:
    """Entity drawn in the vehicle's own frame: a heading arrow, the footprint disk and the name."""
    c = color(index)
    arrow = {"pose": pose(), "shaft_length": 0.7 * size_m, "shaft_diameter": 0.12 * size_m,
             "head_length": 0.3 * size_m, "head_diameter": 0.3 * size_m, "color": c}
    disk = {"pose": pose(), "size": {"x": 2 * footprint_radius_m, "y": 2 * footprint_radius_m, "z": 0.01 * size_m},
            "bottom_scale": 1.0, "top_scale": 1.0, "color": color(index, 0.18)}
    text = {"pose": pose(z=0.5 * size_m), "billboard": True, "font_size": 14.0, "scale_invariant": True,
            "color": rgba(1, 1, 1, 1), "text": name}
    return entity(ns, f"vehicle/{name}", frame_id=name, frame_locked=True, arrows=[arrow], cylinders=[disk],
                  texts=[text], metadata={"vehicle": name})


def scene_update(entities: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """A ``foxglove.SceneUpdate`` adding/replacing the given entities."""
    return {"deletions": [], "entities": list(entities)}
