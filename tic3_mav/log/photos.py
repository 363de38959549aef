"""Photos a flight took, read back from its MCAP log: the CAMERA_FEEDBACK messages each vehicle sent (ArduPilot's
AP_Camera sends one per photo) on ``/mavlink/<vehicle>/CAMERA_FEEDBACK``, with the mcap library's reader.

``read_camera_feedback(path) -> {vehicle: [message fields, ...]}`` in log order. The conversion into photo
rectangles in the scenario's local frame is :func:`tic3_mav.overlap.photos_from_feedback`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from tic3_mav.errors import Tic3Error

TOPIC_PREFIX = "/mavlink/"
MESSAGE = "CAMERA_FEEDBACK"


def read_camera_feedback(path: str | Path) -> dict[str, list[dict[str, Any]]]:
    """Every CAMERA_FEEDBACK message of the log, per vehicle (JSON-encoded MAVLink channels)."""
    out: dict[str, list[dict[str, Any]]] = {}
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            for _schema, channel, message in reader.iter_messages():
                topic = channel.topic
                if not (topic.startswith(TOPIC_PREFIX) and topic.endswith("/" + MESSAGE)):
                    continue
                vehicle = topic[len(TOPIC_PREFIX):-len(MESSAGE) - 1]
                out.setdefault(vehicle, []).append(json.loads(message.data))
    except (OSError, ValueError) as e:
        raise Tic3Error(f"cannot read the photos of {path}: {e}") from None
    return out
