"""JSON Schemas registered in tic3-mav's MCAP files.

Foxglove's well-known schemas (``foxglove.*``) are the official files of the npm package
``@foxglove/schemas`` (version in :data:`FOXGLOVE_SCHEMAS_VERSION`), shipped unchanged as package data in
``tic3_mav/log/schemas/``; Foxglove recognises them by their exact name. tic3's own schemas (``tic3.*``)
are built here, for data no Foxglove schema describes: mission items, coverage figures and raw MAVLink.
"""

from __future__ import annotations

import functools
import json
from importlib import resources
from typing import Any

#: Where the ``foxglove.*`` schema files come from (see tests/fixtures/foxglove_schemas/README.md).
FOXGLOVE_SCHEMAS_PACKAGE = "@foxglove/schemas"
FOXGLOVE_SCHEMAS_VERSION = "2.1.0"

GEOJSON = "foxglove.GeoJSON"
LOCATION_FIX = "foxglove.LocationFix"
SCENE_UPDATE = "foxglove.SceneUpdate"
FRAME_TRANSFORM = "foxglove.FrameTransform"
FRAME_TRANSFORMS = "foxglove.FrameTransforms"
LOG = "foxglove.Log"
FOXGLOVE_NAMES = (GEOJSON, LOCATION_FIX, SCENE_UPDATE, FRAME_TRANSFORM, FRAME_TRANSFORMS, LOG)

MISSION_ITEMS = "tic3.MissionItemIntList"
COVERAGE = "tic3.Coverage"
MAVLINK_PREFIX = "tic3.mavlink."

_NUMBER_OR_NULL: dict[str, Any] = {"type": ["number", "null"]}

#: Every MISSION_ITEM_INT field (common.xml), as uploaded; NaN params are written as null (JSON has no NaN).
MISSION_ITEM_INT_FIELDS = ("target_system", "target_component", "seq", "frame", "command", "current",
                           "autocontinue", "param1", "param2", "param3", "param4", "x", "y", "z", "mission_type")

_MISSION_ITEM_SCHEMA: dict[str, Any] = {
    "title": "tic3.MissionItemInt",
    "description": "One MAVLink MISSION_ITEM_INT, field for field (x/y: latitude/longitude in 1e-7 degrees for "
                   "global frames; z: metres in the frame's sense; NaN params as null)",
    "type": "object",
    "properties": {
        **{k: {"type": "integer"} for k in ("target_system", "target_component", "seq", "frame", "command",
                                            "current", "autocontinue", "x", "y", "mission_type")},
        **{k: _NUMBER_OR_NULL for k in ("param1", "param2", "param3", "param4", "z")},
    },
    "required": list(MISSION_ITEM_INT_FIELDS),
    "additionalProperties": False,
}

_OWN: dict[str, dict[str, Any]] = {
    MISSION_ITEMS: {
        "title": MISSION_ITEMS,
        "description": "A vehicle's MAVLink mission, fence and rally items exactly as uploaded (MISSION_ITEM_INT)",
        "type": "object",
        "properties": {
            "vehicle": {"type": "string"},
            "sysid": {"type": "integer"},
            "firmware": {"type": "string"},
            "kind": {"type": "string"},
            "home_lat_deg": {"type": "number"},
            "home_lon_deg": {"type": "number"},
            "home_alt_amsl_m": {"type": "number"},
            "mission_count": {"type": "integer"},
            "fence_count": {"type": "integer"},
            "rally_count": {"type": "integer"},
            "mission": {"type": "array", "items": _MISSION_ITEM_SCHEMA},
            "fence": {"type": "array", "items": _MISSION_ITEM_SCHEMA},
            "rally": {"type": "array", "items": _MISSION_ITEM_SCHEMA},
        },
        "required": ["vehicle", "sysid", "mission_count", "fence_count", "rally_count", "mission", "fence", "rally"],
    },
    COVERAGE: {
        "title": COVERAGE,
        "description": "Exact fraction of the area Ω seen so far (tic3_mav.evaluate), fleet and per vehicle",
        "type": "object",
        "properties": {
            "t_s": {"type": "number", "description": "mission time, seconds from mission start"},
            "fleet_fraction": {"type": "number", "minimum": 0, "maximum": 1.000001},
            "fleet_percent": {"type": "number"},
            "covered_area_km2": {"type": "number"},
            "area_km2": {"type": "number"},
            "per_vehicle_fraction": {"type": "object", "additionalProperties": {"type": "number"}},
            "vehicles": {"type": "array", "description": "per-vehicle fractions in scenario order",
                         "items": {"type": "object", "properties": {"name": {"type": "string"},
                                                                     "fraction": {"type": "number"}},
                                   "required": ["name", "fraction"]}},
        },
        "required": ["t_s", "fleet_fraction", "fleet_percent", "covered_area_km2", "area_km2", "per_vehicle_fraction",
                     "vehicles"],
    },
}


@functools.cache
def foxglove_schema(name: str) -> dict[str, Any]:
    """The official JSON Schema of a Foxglove well-known type (``foxglove.GeoJSON``, ...), as shipped."""
    if name not in FOXGLOVE_NAMES:
        raise KeyError(f"no shipped Foxglove schema {name!r} (have {', '.join(FOXGLOVE_NAMES)})")
    text = resources.files("tic3_mav.log").joinpath("schemas", f"{name}.json").read_text(encoding="utf-8")
    return json.loads(text)


def own_schema(name: str) -> dict[str, Any]:
    """One of tic3's own schemas (``tic3.MissionItemIntList``, ``tic3.Coverage``)."""
    return _OWN[name]


def schema_for(name: str) -> dict[str, Any]:
    """Any static schema by name: Foxglove's official ones or tic3's own."""
    return foxglove_schema(name) if name.startswith("foxglove.") else own_schema(name)


_MAV_INT = {"int8_t", "uint8_t", "int16_t", "uint16_t", "int32_t", "uint32_t", "int64_t", "uint64_t",
            "uint8_t_mavlink_version"}


def mavlink_schema(msg_type: type) -> tuple[str, dict[str, Any]]:
    """(name, JSON Schema) for a pymavlink message class: every field, typed from the message definition,
    plus ``_link`` (direction, source ids, sequence, message id, mission time)."""
    name = getattr(msg_type, "msgname", None) or getattr(msg_type, "name", None) or msg_type.__name__
    props: dict[str, Any] = {"mavpackettype": {"type": "string"}}
    fieldnames = list(getattr(msg_type, "fieldnames", []))
    fieldtypes = list(getattr(msg_type, "fieldtypes", []))
    lengths = list(getattr(msg_type, "array_lengths", [0] * len(fieldnames)))
    for fname, ftype, n in zip(fieldnames, fieldtypes, lengths, strict=False):
        scalar: dict[str, Any] = {"type": "integer"} if ftype in _MAV_INT else _NUMBER_OR_NULL
        if ftype == "char":
            props[fname] = {"type": "string"}
        elif n:
            props[fname] = {"type": "array", "items": scalar, "maxItems": n}
        else:
            props[fname] = scalar
    props["_link"] = {
        "type": "object",
        "properties": {
            "direction": {"enum": ["in", "out"], "description": "in: received by tic3 from the vehicle; out: sent"},
            "src_system": {"type": "integer"},
            "src_component": {"type": "integer"},
            "seq": {"type": "integer"},
            "msg_id": {"type": "integer"},
            "t_s": {"type": "number"},
        },
        "required": ["direction", "t_s"],
    }
    return MAVLINK_PREFIX + str(name), {
        "title": MAVLINK_PREFIX + str(name),
        "description": f"MAVLink {name}: every field as pymavlink decodes it (NaN as null), plus link details",
        "type": "object",
        "properties": props,
        "required": ["mavpackettype", *fieldnames, "_link"],
    }
