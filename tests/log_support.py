"""Test doubles for the MCAP log tests: synthetic sweep trajectories, plans and missions for any scenario,
and readers that check a written file with the mcap library and Foxglove's published JSON Schemas."""

from __future__ import annotations

import json
import math
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
from mcap.reader import NonSeekingReader, make_reader

from tic3_mav.mission import (
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT,
    FencePolygon,
    Mission,
    MissionItem,
    deg_to_e7,
)
from tic3_mav.problem import Problem, Vehicle
from tic3_mav.scenario import Scenario
from tic3_mav.trajectory import Plan, PlanDiagnostics, PlanStatus, Trajectory

REPO = Path(__file__).resolve().parent.parent
FIXTURE_SCHEMAS = REPO / "tests" / "fixtures" / "foxglove_schemas"


def sweep_trajectory(problem: Problem, v: Vehicle, *, dt_s: float = 2.0, lane_fraction: float = 1.0) -> Trajectory:
    """A back-and-forth sweep in y inside the area's bounding box from the vehicle's entry, lanes 2r apart,
    flown at the vehicle's speed for its whole task time, sampled every ``dt_s`` (a stand-in for a planner)."""
    x0, y0, x1, y1 = problem.area.bounds
    r = v.footprint_radius_m
    step = 2 * r * lane_fraction
    x, y = v.entry.x_m, v.entry.y_m
    pts = [(x, y)]
    going_up = v.entry.y_m < (y0 + y1) / 2
    direction = 1.0 if v.entry.x_m < (x0 + x1) / 2 else -1.0
    budget = v.speed_m_s * v.task_s
    length = 0.0
    while length < budget:
        ny = y1 - r if going_up else y0 + r
        pts.append((x, ny))
        length += abs(ny - y)
        y = ny
        nx = x + direction * step
        if not (x0 <= nx <= x1):
            direction = -direction
            nx = x + direction * step
        pts.append((nx, y))
        length += step
        x = nx
        going_up = not going_up
    xy = np.array(pts, dtype=float)
    seg = np.hypot(*np.diff(xy, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(2, int(v.task_s / dt_s) + 1)
    ts = np.linspace(0.0, v.task_s, n)
    ss = np.minimum(ts * v.speed_m_s, s[-1])
    px, py = np.interp(ss, s, xy[:, 0]), np.interp(ss, s, xy[:, 1])
    k = np.clip(np.searchsorted(s, ss, side="right") - 1, 0, len(seg) - 1)
    d = np.diff(xy, axis=0)
    heading = np.arctan2(d[k, 1], d[k, 0])
    return Trajectory(v.name, ts + v.entry.t_s, px, py, heading, np.zeros(n))


def synthetic_plan(problem: Problem, *, dt_s: float = 2.0) -> Plan:
    trajs = tuple(sweep_trajectory(problem, v, dt_s=dt_s) for v in problem.vehicles)
    return Plan("synthetic-sweep", PlanStatus.APPROXIMATE, trajs, problem.planner, runtime_s=0.0,
                diagnostics=PlanDiagnostics(details={"note": "synthetic sweep for log tests", "array": np.arange(3)}))


def synthetic_mission(problem: Problem, tr: Trajectory, *, every: int = 50) -> Mission:
    """A mission through every ``every``-th trajectory sample (home first), with the area as a fence."""
    v = problem.vehicle(tr.vehicle)
    f = problem.frame
    lat, lon = f.to_wgs84(tr.x_m[::every], tr.y_m[::every])
    home_lat, home_lon = f.point_to_wgs84(v.entry.x_m, v.entry.y_m)
    items = [MissionItem(0, MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0,
                         deg_to_e7(home_lat), deg_to_e7(home_lon), f.origin_alt_amsl_m)]
    for a, b in zip(lat, lon, strict=True):
        items.append(MissionItem(len(items), MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_CMD_NAV_WAYPOINT, int(len(items) == 1),
                                 1, 0.0, 50.0, 0.0, math.nan, deg_to_e7(float(a)), deg_to_e7(float(b)), v.altitude_m))
    ring = [f.point_to_wgs84(x, y) for x, y in list(problem.area.exterior.coords)[:-1]]
    zones = [FencePolygon(False, tuple(f.point_to_wgs84(x, y) for x, y in list(z.polygon.exterior.coords)[:-1]))
             for z in problem.no_fly]
    fence = (FencePolygon(True, tuple(ring)), *zones)
    return Mission(v.name, v.sysid, v.kind.value, "ardupilot", home_lat, home_lon, f.origin_alt_amsl_m, v.speed_m_s,
                   tuple(items), fence=fence, altitude_m=v.altitude_m)


def synthetic_missions(scenario: Scenario, plan: Plan) -> list[Mission]:
    return [synthetic_mission(scenario.problem, tr) for tr in plan.trajectories]


# ------------------------------------------------------------------------------------------- reading


def fixture_validators() -> dict[str, jsonschema.protocols.Validator]:
    """A validator per official Foxglove schema kept as a test fixture (never the package's own copy)."""
    out = {}
    for p in sorted(FIXTURE_SCHEMAS.glob("foxglove.*.json")):
        schema = json.loads(p.read_text(encoding="utf-8"))
        cls = jsonschema.validators.validator_for(schema)
        cls.check_schema(schema)
        out[p.name.removesuffix(".json")] = cls(schema)
    return out


@dataclass
class ReadBack:
    """Everything a test wants to know about a written MCAP file, read with the mcap library."""

    path: Path
    topics: dict[str, str] = field(default_factory=dict)  # topic -> schema name
    counts: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    first_ns: dict[str, int] = field(default_factory=dict)
    last_ns: dict[str, int] = field(default_factory=dict)
    messages: dict[str, list[tuple[int, dict[str, Any]]]] = field(default_factory=lambda: defaultdict(list))
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    schemas: dict[str, bytes] = field(default_factory=dict)
    summary_counts: dict[str, int] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        return self.metadata.get("tic3.status", {}).get("complete") == "true"


def read_back(path: Path, *, keep: bool = True) -> ReadBack:
    """Read ``path`` twice: streamed in file order with every CRC checked (data section, chunks, summary),
    and through the summary/index with the seeking reader; check they agree and that per-topic times never
    go backwards in file order."""
    rb = ReadBack(Path(path))
    with open(path, "rb") as f:
        stream = NonSeekingReader(f, validate_crcs=True)
        for schema, channel, message in stream.iter_messages():
            t = channel.topic
            assert schema is not None, f"{t}: no schema"
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema", t
            rb.topics[t] = schema.name
            rb.schemas[schema.name] = schema.data
            if t in rb.last_ns:
                assert message.log_time >= rb.last_ns[t], f"{t}: log time goes backwards"
            rb.first_ns.setdefault(t, message.log_time)
            rb.last_ns[t] = message.log_time
            rb.counts[t] += 1
            if keep:
                rb.messages[t].append((message.log_time, json.loads(message.data)))
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None, "no summary section"
        assert summary.chunk_indexes or not summary.statistics.message_count, "no chunk indexes"
        assert all(ci.compression == "zstd" for ci in summary.chunk_indexes)
        by_id = {c.id: c.topic for c in summary.channels.values()}
        rb.summary_counts = {by_id[k]: v for k, v in summary.statistics.channel_message_counts.items()}
        for m in reader.iter_metadata():
            rb.metadata[m.name] = dict(m.metadata)
        n = sum(1 for _ in reader.iter_messages(log_time_order=True))
    assert rb.summary_counts == dict(rb.counts), "summary statistics disagree with the messages"
    assert n == sum(rb.counts.values())
    return rb


def validate_foxglove_messages(rb: ReadBack) -> int:
    """Validate every message on a foxglove.* channel against the fixture schema; returns how many."""
    validators = fixture_validators()
    n = 0
    for topic, schema_name in rb.topics.items():
        if not schema_name.startswith("foxglove."):
            continue
        assert schema_name in validators, f"{topic}: no fixture for {schema_name}"
        assert json.loads(rb.schemas[schema_name]) == validators[schema_name].schema, \
            f"{schema_name}: the schema registered in the file is not the official one"
        for _, msg in rb.messages[topic]:
            validators[schema_name].validate(msg)
            n += 1
    return n
