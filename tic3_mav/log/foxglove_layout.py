"""A Foxglove layout (the JSON that Foxglove's "Import layout" reads) wired to tic3's MCAP topics.

Four panels: Map (``map``: every GeoJSON and LocationFix topic, centred on the area), 3D (``3D``: ``/scene``
and ``/tf`` in the ``local`` frame, camera set back to see the whole area), Plot (``Plot``: fleet and
per-vehicle coverage fractions from ``/coverage`` over log time) and Raw Messages (``RawMessages``: the
first vehicle's mission items). The panel and config keys follow Foxglove's layout format
(``configById`` + a mosaic ``layout`` tree); the coverage plot's per-vehicle series are addressed by index
(``/coverage.vehicles[i].fraction``), so the layout depends on the scenario's vehicle names and order.
``missions/foxglove_layout.json`` is this function's output for ``missions/tic3_paper.toml``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from tic3_mav.fileio import write_text_atomic
from tic3_mav.log import channels as ch
from tic3_mav.log import foxglove as fx
from tic3_mav.problem import Problem

MAP_ID = "map!tic3map"
SCENE_ID = "3D!tic3scene"
PLOT_ID = "Plot!tic3coverage"
RAW_ID = "RawMessages!tic3items"
PANEL_IDS = (MAP_ID, SCENE_ID, PLOT_ID, RAW_ID)

#: Width in pixels assumed for the map panel when choosing its zoom level.
_MAP_PX = 700


def _hex(c: dict[str, float]) -> str:
    return "#" + "".join(f"{round(255 * c[k]):02x}" for k in ("r", "g", "b"))


def map_zoom(problem: Problem) -> int:
    """A web-map zoom level that shows the whole area in a ~700 px wide panel (256 px tiles)."""
    x0, y0, x1, y1 = problem.area.bounds
    lat0, lon0 = problem.frame.point_to_wgs84(x0, y0)
    lat1, lon1 = problem.frame.point_to_wgs84(x1, y1)
    span = max(abs(lon1 - lon0), abs(lat1 - lat0) / max(0.2, math.cos(math.radians((lat0 + lat1) / 2))), 1e-6)
    return int(max(1, min(19, math.floor(math.log2(360.0 * _MAP_PX / (256.0 * span))))))


def foxglove_layout(problem: Problem) -> dict[str, Any]:
    """The layout for a scenario's plan.mcap / replay.mcap (a JSON-ready dict)."""
    cx, cy = problem.area.centroid.x, problem.area.centroid.y
    clat, clon = problem.frame.point_to_wgs84(cx, cy)
    x0, y0, x1, y1 = problem.area.bounds
    diag = math.hypot(x1 - x0, y1 - y0)
    names = [v.name for v in problem.vehicles]
    topic_colors = {ch.position_topic(n): _hex(fx.color(i)) for i, n in enumerate(names)}
    topic_colors |= {ch.mission_topic(n): _hex(fx.color(i)) for i, n in enumerate(names)}
    topic_colors |= {ch.footprint_topic(n): _hex(fx.color(i)) for i, n in enumerate(names)}
    topic_colors |= {ch.AREA: "#9e9e9e", ch.NO_FLY: "#d62728", ch.COVERAGE_AREA: "#17becf"}
    plot_paths = [{"value": "/coverage.fleet_fraction", "enabled": True, "timestampMethod": "receiveTime",
                   "label": "fleet", "color": "#17becf"}]
    plot_paths += [{"value": f"/coverage.vehicles[{i}].fraction", "enabled": True, "timestampMethod": "receiveTime",
                    "label": n, "color": _hex(fx.color(i))} for i, n in enumerate(names)]
    config_by_id: dict[str, Any] = {
        MAP_ID: {
            "center": {"lat": round(clat, 6), "lon": round(clon, 6)},
            "customTileUrl": "",
            "disabledTopics": [],
            "followTopic": "",
            "layer": "map",
            "topicColors": topic_colors,
            "zoomLevel": map_zoom(problem),
        },
        SCENE_ID: {
            "cameraState": {
                "perspective": True, "distance": round(1.2 * diag, 1), "phi": 40.0, "thetaOffset": 0.0,
                "target": [0, 0, 0], "targetOffset": [round(cx, 1), round(cy, 1), 0],
                "targetOrientation": [0, 0, 0, 1], "fovy": 45, "near": round(max(0.1, diag / 1e4), 3),
                "far": round(20 * diag, 1),
            },
            "followMode": "follow-none",
            "followTf": fx.LOCAL_FRAME,
            "scene": {"enableStats": False, "transforms": {"showLabel": True, "axisScale": 1}},
            "transforms": {},
            "topics": {ch.SCENE: {"visible": True}, ch.TF: {"visible": True}},
            "layers": {},
            "publish": {"type": "point", "poseTopic": "/move_base_simple/goal", "pointTopic": "/clicked_point",
                        "poseEstimateTopic": "/initialpose", "poseEstimateXDeviation": 0.5,
                        "poseEstimateYDeviation": 0.5, "poseEstimateThetaDeviation": 0.26179939},
            "imageMode": {},
        },
        PLOT_ID: {
            "title": "Coverage of the area (exact, fraction)",
            "paths": plot_paths,
            "minYValue": 0,
            "maxYValue": 1,
            "showXAxisLabels": True,
            "showYAxisLabels": True,
            "showLegend": True,
            "legendDisplay": "floating",
            "showPlotValuesInLegend": True,
            "isSynced": True,
            "xAxisVal": "timestamp",
            "sidebarDimension": 240,
        },
        RAW_ID: {
            "topicPath": ch.mission_items_topic(names[0]) if names else ch.COVERAGE_TOPIC,
            "diffEnabled": False,
            "diffMethod": "custom",
            "diffTopicPath": "",
            "showFullMessageForDiff": False,
        },
    }
    return {
        "configById": config_by_id,
        "globalVariables": {},
        "userNodes": {},
        "linkedGlobalVariables": [],
        "playbackConfig": {"speed": 1.0},
        "layout": {
            "direction": "row",
            "first": MAP_ID,
            "second": {
                "direction": "column",
                "first": SCENE_ID,
                "second": {"direction": "row", "first": PLOT_ID, "second": RAW_ID, "splitPercentage": 60},
                "splitPercentage": 55,
            },
            "splitPercentage": 45,
        },
    }


def layout_json(problem: Problem) -> str:
    """The layout as the text written to files (2-space indent, LF, trailing newline)."""
    return json.dumps(foxglove_layout(problem), indent=2, ensure_ascii=False) + "\n"


def write_foxglove_layout(path: str | Path, problem: Problem) -> Path:
    """Write the layout for ``problem`` to ``path`` atomically (e.g. DIR/foxglove_layout.json)."""
    return write_text_atomic(path, layout_json(problem))
