"""The in-flight controller: follows every vehicle's live state over MAVLink and keeps the fleet on its plan.

Every ``period_s`` of mission time it looks at each vehicle still flying (position, heading, mission item, mode
from HEARTBEAT / GLOBAL_POSITION_INT / MISSION_CURRENT) and

1. **keeps its schedule**: it learns how the vehicle really flies (speed error and wind, :mod:`.schedule`),
   predicts its exit arrival along the rest of its mission and commands the speed inside its band
   (``speed_range_m_s``) that brings it there on time (MAV_CMD_DO_CHANGE_SPEED);
2. **re-plans** (:mod:`.replan`) when that is not enough or the world changed: see :class:`ReplanSettings`.

The same object drives the mock fleet (``tic3 simulate --replan``, the clock held while it looks) and real
endpoints (``tic3 fly``). Frame: the scenario's local metres; times: mission seconds.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from tic3_mav.fly.faults import PopUpZone
from tic3_mav.fly.live import live_vehicle
from tic3_mav.fly.result import ReplayResult
from tic3_mav.fly.schedule import choose_speed, fit_flight_model
from tic3_mav.link.telemetry import TelemetryRecorder, VehicleRecord
from tic3_mav.mission import MAV_CMD_DO_CHANGE_SPEED, Mission
from tic3_mav.plan.types import Plan
from tic3_mav.problem import Problem, Vehicle, VehicleKind

#: Navigation commands whose position the route to the exit passes through.
_ROUTE_COMMANDS = frozenset({16, 17, 18, 19, 21, 22, 31, 82})
MISSION_STATE_ACTIVE = 3


@dataclass(frozen=True)
class ControlSettings:
    """How the controller behaves (mission seconds unless named otherwise).

    ``period_s``: how often it looks; ``keep_schedule``: command speeds; ``replan``: allow route changes
    (:mod:`tic3_mav.fly.replan`); ``min_speed_step``: smallest speed change worth a command (fraction);
    ``fit_window_s``: how much flown track the flight model is fitted to; ``settle_s``: no speed command in the
    last this-many seconds before the exit time (the vehicle is on its final approach).
    """

    period_s: float = 30.0
    keep_schedule: bool = True
    replan: bool = False
    min_speed_step: float = 0.003
    fit_window_s: float = 1800.0
    settle_s: float = 60.0
    replan_every_s: float = 600.0
    replan_budget_s: float = 5.0
    lost_after_s: float = 10.0


@dataclass
class _Tracked:
    """What the controller keeps per vehicle (mutable, the controller's own)."""

    vehicle: Vehicle
    mission: Mission
    route_xy: list[tuple[float, float] | None]
    commanded_m_s: float
    speed_log: list[tuple[float, float]] = field(default_factory=list)
    start_t_s: float = 0.0
    saturated: bool = False
    predicted_error_s: float = 0.0


class ClosedLoop:
    """The closed-loop controller (see the module docstring); a :class:`tic3_mav.fly.controller.Controller`."""

    def __init__(self, problem: Problem, plan: Plan | None, missions: Sequence[Mission], *,
                 settings: ControlSettings | None = None) -> None:
        self.problem = problem
        self.plan = plan
        self.settings = settings or ControlSettings()
        self.period_s = self.settings.period_s
        self.missions = {m.vehicle: m for m in missions}
        self.tracked: dict[str, _Tracked] = {}
        for m in missions:
            v = problem.vehicle(m.vehicle)
            self.tracked[m.vehicle] = _Tracked(v, m, self._route_points(m), m.cruise_speed_m_s)
        self.recorder: TelemetryRecorder | None = None
        self.urls: Mapping[str, str] = {}
        self.events: list[dict[str, Any]] = []
        self.replans: list[dict[str, Any]] = []
        self.looks = 0
        self.wall_s = 0.0

    # ---------------------------------------------------------------------------------------- protocol
    def begin(self, recorder: TelemetryRecorder, urls: Mapping[str, str], start_times: Mapping[str, float]) -> None:
        self.recorder = recorder
        self.urls = urls
        for name, tr in self.tracked.items():
            tr.start_t_s = float(start_times.get(name, 0.0))
            tr.speed_log = [(tr.start_t_s, tr.commanded_m_s)]

    def look(self, t_s: float, *, lost: Mapping[str, float], news: Sequence[PopUpZone]) -> None:
        assert self.recorder is not None, "begin() first"
        t0 = time.monotonic()
        self.looks += 1
        for name, tr in self.tracked.items():
            rec = self.recorder.records[name]
            if name in lost or rec.complete or rec.mission_state != MISSION_STATE_ACTIVE:
                continue
            if self.settings.keep_schedule:
                self._keep_schedule(t_s, name, tr, rec)
        self.wall_s += time.monotonic() - t0

    def finish(self, result: ReplayResult) -> ReplayResult:
        speed_cmds = [e for e in self.events if e["kind"] == "speed"]
        summary = {"period_s": self.period_s, "looks": self.looks, "wall_s": self.wall_s,
                   "keep_schedule": self.settings.keep_schedule, "replan": self.settings.replan,
                   "speed_commands": len(speed_cmds), "events": self.events,
                   "speed_bands_m_s": {n: list(tr.vehicle.speed_band_m_s) for n, tr in self.tracked.items()}}
        return replace(result, controller=summary, replans=tuple(self.replans))

    # -------------------------------------------------------------------------------------- schedule
    def _keep_schedule(self, t_s: float, name: str, tr: _Tracked, rec: VehicleRecord) -> None:
        v = tr.vehicle
        t_left = v.exit.t_s - t_s
        route = self.route_from(tr, rec)
        if route is None or t_left <= self.settings.settle_s:
            return
        model = self.flight_model(tr, rec, t_s)
        choice = choose_speed(route, now_t_s=t_s, exit_t_s=v.exit.t_s, model=model, band_m_s=v.speed_band_m_s)
        tr.saturated = choice.saturated
        tr.predicted_error_s = choice.predicted_error_s
        if abs(choice.speed_m_s - tr.commanded_m_s) <= self.settings.min_speed_step * v.speed_m_s:
            return
        speed_type = 0 if v.kind == VehicleKind.FIXED_WING else 1  # airspeed for planes, ground speed otherwise
        assert self.recorder is not None
        result = self.recorder.command(name, MAV_CMD_DO_CHANGE_SPEED, (speed_type, choice.speed_m_s, -1.0))
        ok = result == 0
        self.events.append({"kind": "speed", "t_s": t_s, "vehicle": name, "from_m_s": tr.commanded_m_s,
                            "to_m_s": choice.speed_m_s, "accepted": ok, "result": result,
                            "predicted_arrival_t_s": choice.predicted_arrival_t_s,
                            "predicted_error_s": choice.predicted_error_s, "saturated": choice.saturated,
                            "model": {"factor": model.factor, "wind_e_m_s": model.wind_e_m_s,
                                      "wind_n_m_s": model.wind_n_m_s}})
        if ok:
            tr.commanded_m_s = choice.speed_m_s
            tr.speed_log.append((t_s, choice.speed_m_s))

    def flight_model(self, tr: _Tracked, rec: VehicleRecord, t_s: float):
        """The vehicle's flight model fitted to its recent track (scenario frame)."""
        t = np.frombuffer(rec.t_s, dtype=float)
        keep = (t >= max(tr.start_t_s, t_s - self.settings.fit_window_s)) & (t <= t_s + 1e-6)
        if keep.sum() < 3:
            from tic3_mav.fly.schedule import FlightModel

            return FlightModel()
        lat = np.frombuffer(rec.lat_deg, dtype=float)[keep]
        lon = np.frombuffer(rec.lon_deg, dtype=float)[keep]
        hdg = np.frombuffer(rec.heading_deg, dtype=float)[keep]
        x, y = self.problem.frame.to_local(lat, lon)
        heading = np.radians(90.0 - np.where(np.isfinite(hdg), hdg, 0.0))
        times = [s for s, _ in tr.speed_log]
        speeds = [v for _, v in tr.speed_log]
        idx = np.searchsorted(np.asarray(times), t[keep], side="right") - 1
        commanded = np.asarray(speeds)[np.clip(idx, 0, len(speeds) - 1)]
        return fit_flight_model(t[keep], x, y, heading, commanded,
                                fit_wind=tr.vehicle.kind == VehicleKind.FIXED_WING)

    # ---------------------------------------------------------------------------------------- routes
    def _route_points(self, m: Mission) -> list[tuple[float, float] | None]:
        """Each mission item's position in the scenario frame (None for items without one)."""
        out: list[tuple[float, float] | None] = []
        for it in m.items:
            if it.command in _ROUTE_COMMANDS and (it.x or it.y):
                out.append(self.problem.frame.point_to_local(it.lat_deg, it.lon_deg))
            else:
                out.append(None)
        return out

    def route_from(self, tr: _Tracked, rec: VehicleRecord) -> list[tuple[float, float]] | None:
        """The polyline the vehicle still flies to its exit: its position, the mission's positions from the
        current item on (up to the last one farther than α_d from the exit), the exit point."""
        live = live_vehicle(rec, self.problem.frame)
        if live is None:
            return None
        ex = tr.vehicle.exit
        pts = tr.route_xy
        last_far = -1
        first = 1 if tr.mission.firmware == "ardupilot" else 0  # ArduPilot's seq 0 is home
        for i, p in enumerate(pts):
            if p is not None and i >= first and math.hypot(p[0] - ex.x_m, p[1] - ex.y_m) > ex.distance_tolerance_m:
                last_far = i
        seq = max(rec.current_seq, 0)
        route = [(live.x_m, live.y_m)]
        for i in range(seq, last_far + 1):
            p = pts[i] if i < len(pts) else None
            if p is not None:
                route.append(p)
        route.append((ex.x_m, ex.y_m))
        return route
