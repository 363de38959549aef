"""``replay.mcap``: what a (simulated or real) fleet did, on the same clock and channels as plan.mcap.

:class:`ReplayLogger` is what ``tic3 simulate`` feeds while it runs::

    with ReplayLogger.open(out_dir / "replay.mcap", scenario=scenario, missions=missions,
                           mission_start_unix_ns=start_ns) as log:
        log.log_mavlink("uav1", "out", msg, t_s)                  # every MAVLink message, both ways
        log.log_position("uav1", t_s, lat_deg, lon_deg, alt_m, heading_deg)   # flown telemetry
        ...
        log.close({"result": "all missions complete"})          # optional: the with-block closes too

On :meth:`~ReplayLogger.close` the exact coverage of the flown tracks (:mod:`tic3_mav.evaluate`) is
computed and logged on ``/coverage``, ``/coverage/area`` and ``/vehicles/<name>/footprint``, and the
flown paths are added to ``/scene``. An exception or Ctrl-C inside the with-block still closes the file,
marked incomplete. Methods are thread-safe (one lock), so link threads may log concurrently; a message
stamped earlier than the previous one on its topic is logged at the previous time (never reordered).
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from array import array
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from tic3_mav.evaluate import coverage_timeline
from tic3_mav.geo import compass_deg_to_math_rad
from tic3_mav.log import channels as ch
from tic3_mav.log import foxglove as fx
from tic3_mav.log.metadata import summary_record, write_metadata
from tic3_mav.log.plan_log import COVERAGE_POINTS, FOOTPRINT_EVERY, LogResult, auto_position_period_s
from tic3_mav.log.schemas import COVERAGE, FRAME_TRANSFORMS, LOCATION_FIX, LOG, mavlink_schema
from tic3_mav.log.writer import McapLog, MissionClock, interruption_reason, json_safe
from tic3_mav.mission import Mission
from tic3_mav.scenario import Scenario
from tic3_mav.trajectory import Plan, Trajectory

DIRECTIONS = ("in", "out")

#: A live log writes its chunk in progress out at least this often (wall seconds): a run killed outright
#: loses at most this much of its log (tic3_mav.log.recover recovers the rest).
LIVE_FLUSH_PERIOD_S = 2.0


#: The in-flight controller's log (re-plans, kept missions, speed commands), foxglove.Log.
REPLANS_TOPIC = "/replans"


class ReplayLogger:
    """Logs one run of the fleet into an MCAP file. Build it with :meth:`open`.

    - ``mission_start_unix_ns``: the plan's mission-start epoch (from plan.json or
      :func:`tic3_mav.log.summary.mission_start_unix_ns` of DIR/plan.mcap) so replay and plan share one
      clock; None means now (whole second).
    - ``plan``: the plan being flown (optional): its positions go on ``/planned/vehicles/<name>/position``
      and its paths into ``/scene``, for comparison with the flown ones in the same file.
    - ``position_period_s``: at most one ``/vehicles/<name>/position`` and ``/tf`` message per vehicle per
      period (every sample is still kept for the coverage computation, down to ``track_period_s``).
    """

    def __init__(self, path: str | Path, *, scenario: Scenario, missions: Sequence[Mission] = (),
                 plan: Plan | None = None, mission_start_unix_ns: int | None = None, position_period_s: float = 1.0,
                 track_period_s: float = 0.2, coverage_points: int = COVERAGE_POINTS,
                 extra_metadata: Mapping[str, Mapping[str, Any]] | None = None) -> None:
        if not (position_period_s >= 0 and math.isfinite(position_period_s)):
            raise ValueError(f"position_period_s must be >= 0, got {position_period_s!r}")
        self.scenario = scenario
        self.problem = scenario.problem
        self.clock = MissionClock(mission_start_unix_ns) if mission_start_unix_ns is not None else MissionClock.now()
        self._log = McapLog(path, clock=self.clock, on_backwards="clamp", flush_period_s=LIVE_FLUSH_PERIOD_S)
        self._lock = threading.Lock()
        self._position_period_s = position_period_s
        self._track_period_s = track_period_s
        self._coverage_points = coverage_points
        self._missions = list(missions)
        self._planned = list(plan.trajectories) if plan is not None else []
        self._extra = dict(extra_metadata or {})
        self._names = {v.name for v in self.problem.vehicles}
        self._last_pos_t: dict[str, float] = {}
        self._tracks: dict[str, tuple[array, array, array, array]] = {}
        self._mav_schemas: dict[type, tuple[str, dict[str, Any]]] = {}
        self._coverage_logged = False
        self._last_t_s = 0.0
        self.counts: dict[str, int] = {}
        self.result: LogResult | None = None

    @classmethod
    def open(cls, path: str | Path, *, scenario: Scenario, missions: Sequence[Mission] = (), plan: Plan | None = None,
             mission_start_unix_ns: int | None = None, **options: Any) -> ReplayLogger:
        """Create the file (under a temporary name until closed) and log the set-up at mission start:
        metadata, ``/area``, ``/no_fly``, the missions and the ``/scene``; with ``plan``, also the planned
        positions on ``/planned/vehicles/<name>/position`` and the planned paths in the scene, so one file
        compares plan and flight (opening plan.mcap and replay.mcap together would merge equal topics)."""
        self = cls(path, scenario=scenario, missions=missions, plan=plan, mission_start_unix_ns=mission_start_unix_ns,
                   **options)
        self._log.start()
        try:
            write_metadata(self._log, scenario=scenario, missions=missions, kind="replay", with_summary=False,
                           extra={"tic3.replay": {"position_period_s": f"{self._position_period_s:g}",
                                                  "track_period_s": f"{self._track_period_s:g}"}, **self._extra})
            t0 = self.clock.ns(0.0)
            for e in ch.area_events(self.problem, t0) + ch.mission_events(missions, t0):
                self._log.add_at_ns(e.topic, e.schema, e.ns, e.message)
            e = ch.scene_event(self.problem, t0, missions=missions, planned=self._planned)
            self._log.add_at_ns(e.topic, e.schema, e.ns, e.message)
            if self._planned:
                end = max(tr.end_t_s for tr in self._planned)
                for e in ch.ordered(ch.position_events(self.problem, self._planned, self.clock.start_unix_ns,
                                                       period_s=auto_position_period_s(end), planned=True)):
                    self._log.add_at_ns(e.topic, e.schema, e.ns, e.message)
        except BaseException:
            self._log.abort()
            raise
        return self

    @property
    def path(self) -> Path:
        return self._log.path

    # ------------------------------------------------------------------------------------------ logging

    def log_position(self, vehicle: str, t_s: float, lat_deg: float, lon_deg: float, alt_m: float,
                     heading_deg: float | None = None) -> None:
        """A flown position: WGS84 degrees, altitude AMSL in metres, heading in compass degrees (clockwise
        from north; None when unknown), at mission time ``t_s``."""
        self._check_vehicle(vehicle)
        if not all(math.isfinite(v) for v in (t_s, lat_deg, lon_deg, alt_m)):
            return  # a telemetry gap (NaN) is not a position
        with self._lock:
            x, y = self.problem.frame.point_to_local(lat_deg, lon_deg)
            h = compass_deg_to_math_rad(heading_deg) if heading_deg is not None and math.isfinite(heading_deg) \
                else math.nan
            tr = self._tracks.setdefault(vehicle, (array("d"), array("d"), array("d"), array("d")))
            if not tr[0] or t_s - tr[0][-1] >= self._track_period_s:
                for arr, val in zip(tr, (t_s, x, y, h), strict=True):
                    arr.append(val)
            self._last_t_s = max(self._last_t_s, t_s)
            last = self._last_pos_t.get(vehicle)
            if last is not None and t_s - last < self._position_period_s:
                return
            self._last_pos_t[vehicle] = t_s
            i = ch.vehicle_index(self.problem, vehicle)
            ns = self._add(ch.position_topic(vehicle), LOCATION_FIX, t_s, fx.location_fix(
                self.clock.ns(t_s), frame_id=vehicle, lat_deg=lat_deg, lon_deg=lon_deg, alt_m=alt_m,
                heading_rad_cw_north=None if heading_deg is None else math.radians(heading_deg),
                rgba_color=fx.color(i)))
            yaw = 0.0 if math.isnan(h) else h
            z = alt_m - self.problem.frame.origin_alt_amsl_m
            self._add(ch.TF, FRAME_TRANSFORMS, t_s, fx.frame_transforms(
                [fx.frame_transform(ns, vehicle, x_m=x, y_m=y, z_m=z, yaw_rad=yaw)]))

    def log_mavlink(self, vehicle: str, direction: str, msg: Any, t_s: float) -> None:
        """One MAVLink message (a pymavlink message object) sent to (``"out"``) or received from (``"in"``)
        ``vehicle``, on ``/mavlink/<vehicle>/<MSG_NAME>`` with every field."""
        self._check_vehicle(vehicle)
        if direction not in DIRECTIONS:
            raise ValueError(f"direction must be 'in' or 'out', got {direction!r}")
        cls = type(msg)
        with self._lock:
            if cls not in self._mav_schemas:
                self._mav_schemas[cls] = mavlink_schema(cls)
            name, schema = self._mav_schemas[cls]
            body = json_safe(msg.to_dict())
            link: dict[str, Any] = {"direction": direction, "t_s": float(t_s)}
            for key, getter in (("src_system", "get_srcSystem"), ("src_component", "get_srcComponent"),
                                ("seq", "get_seq"), ("msg_id", "get_msgId")):
                with contextlib.suppress(Exception):  # pymavlink lacks some getters (e.g. BAD_DATA)
                    val = getattr(msg, getter)()
                    if isinstance(val, int):
                        link[key] = val
            body["_link"] = link
            self._last_t_s = max(self._last_t_s, t_s)
            self._add(ch.mavlink_topic(vehicle, str(body.get("mavpackettype", msg.get_type()))), name, t_s, body,
                      schema=schema)

    def log_missions(self, missions: Sequence[Mission], t_s: float) -> None:
        """Missions as uploaded at mission time ``t_s`` (when they differ from those given to :meth:`open`)."""
        with self._lock:
            for e in ch.mission_events(missions, self.clock.ns(t_s)):
                self._add(e.topic, e.schema, t_s, e.message)
            known = {m.vehicle for m in missions}
            self._missions = [m for m in self._missions if m.vehicle not in known] + list(missions)

    def log_replan(self, t_s: float, text: str, *, level: int = 2, name: str = "tic3.fly") -> None:
        """One line of the in-flight controller's log on ``/replans`` (foxglove.Log; level 2 INFO, 3 WARNING)."""
        with self._lock:
            ns = self.clock.ns(t_s)
            self._add(REPLANS_TOPIC, LOG, t_s, {"timestamp": {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000},
                                                "level": int(level), "message": text, "name": name, "file": "",
                                                "line": 0})

    def log_coverage(self, t_s: float, *, fleet_fraction: float, per_vehicle_fraction: Mapping[str, float]) -> None:
        """Coverage figures the caller computed with :mod:`tic3_mav.evaluate` (e.g. live); when used, close()
        does not compute ``/coverage`` itself (it still draws the seen areas)."""
        with self._lock:
            self._coverage_logged = True
            self._add(ch.COVERAGE_TOPIC, COVERAGE, t_s, ch.coverage_message(
                self.problem, float(t_s), float(fleet_fraction),
                {k: float(v) for k, v in per_vehicle_fraction.items()}))

    # ------------------------------------------------------------------------------------------- ending

    def close(self, summary: Mapping[str, Any] | None = None, *, complete: bool = True, reason: str = ""
              ) -> LogResult:
        """Log the flown coverage and paths, the ``tic3.summary`` record (with ``summary`` merged in) and
        finish the file (renamed onto its final name). Safe to call twice."""
        if self.result is not None:
            return self.result
        t0 = time.perf_counter()
        with self._lock:
            try:
                self._close_content(summary)
            except BaseException as exc:  # still finish the file, marked incomplete, then re-raise
                self._log.finish(complete=False, reason=interruption_reason(exc))
                self.result = self._result(time.perf_counter() - t0)
                raise
            self._log.finish(complete=complete, reason=reason)
            self.result = self._result(time.perf_counter() - t0)
        return self.result

    def _close_content(self, summary: Mapping[str, Any] | None) -> None:
        flown = self.flown_trajectories()
        end_ns = self.clock.ns(self._last_t_s)
        rec = summary_record(self.scenario, missions=self._missions)
        if flown:
            ts, fleet, per = coverage_timeline(self.problem, flown, n_points=max(2, self._coverage_points))
            events = ch.coverage_events(self.problem, flown, self.clock.start_unix_ns, times_s=ts,
                                        fleet_fraction=fleet, per_vehicle_fraction=per,
                                        footprint_every=FOOTPRINT_EVERY)
            if self._coverage_logged:
                events = [e for e in events if e.topic != ch.COVERAGE_TOPIC]
            for e in ch.ordered(events):
                self._log.add_at_ns(e.topic, e.schema, e.ns, e.message)
            rec.update({"flown_coverage_fraction": f"{fleet[-1]:.6f}",
                        "flown_per_vehicle_fraction": {k: round(float(v[-1]), 6) for k, v in per.items()},
                        "flown_end_t_s": f"{self._last_t_s:.3f}",
                        "flown_length_km": {tr.vehicle: round(tr.length_m / 1000, 3) for tr in flown}})
            e = ch.scene_event(self.problem, end_ns, paths=flown, missions=self._missions, planned=self._planned)
            self._log.add_at_ns(e.topic, e.schema, e.ns, e.message)
        rec["messages_by_topic"] = dict(self.counts)
        if summary:
            rec["run"] = json_safe(dict(summary))
        self._log.add_metadata("tic3.summary", rec)

    def _result(self, write_s: float) -> LogResult:
        p = self._log.path
        return LogResult(p, p.stat().st_size if p.exists() else 0, self._log.message_count, self._log.topics,
                         self.clock.start_unix_ns, write_s, bool(self._log.complete))

    def __enter__(self) -> ReplayLogger:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self.result is not None:
            return
        if exc is None:
            self.close()
        else:
            self.close(complete=False, reason=interruption_reason(exc))

    # ---------------------------------------------------------------------------------------- helpers

    def flown_trajectories(self) -> list[Trajectory]:
        """The flown tracks so far as trajectories (local metres; vehicles with at least 2 samples)."""
        out = []
        for name, (t, x, y, h) in self._tracks.items():
            ta = np.asarray(t)
            if len(ta) < 2:
                continue
            order = np.argsort(ta, kind="stable")
            ta = ta[order]
            keep = np.concatenate([[True], np.diff(ta) > 0])
            ta = ta[keep]
            if len(ta) < 2:
                continue
            xa, ya = np.asarray(x)[order][keep], np.asarray(y)[order][keep]
            ha = np.asarray(h)[order][keep]
            if np.isnan(ha).any():  # unknown headings: from the track itself
                d = np.arctan2(np.diff(ya, append=ya[-1]), np.diff(xa, append=xa[-1]))
                ha = np.where(np.isnan(ha), d, ha)
            out.append(Trajectory(name, ta, xa, ya, ha, np.zeros_like(ta)))
        return out

    def _add(self, topic: str, schema_name: str, t_s: float, message: Mapping[str, Any], *,
             schema: Mapping[str, Any] | None = None) -> int:
        ns = self._log.add(topic, schema_name, t_s, message, schema=schema)
        self.counts[topic] = self.counts.get(topic, 0) + 1
        return ns

    def _check_vehicle(self, vehicle: str) -> None:
        if vehicle not in self._names:
            raise ValueError(f"unknown vehicle {vehicle!r} (the scenario has {', '.join(sorted(self._names))})")
