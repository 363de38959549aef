"""The closed loop's interface: what :func:`tic3_mav.fly.replay.run_replay` (``tic3 simulate --replan``) and
``tic3 fly`` call while the fleet flies.

A controller is ground-station code: it reads the live state from a
:class:`~tic3_mav.link.telemetry.TelemetryRecorder` and acts over MAVLink (speed commands, in-flight mission
uploads). Times are mission seconds.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Protocol

from tic3_mav.fly.faults import PopUpZone
from tic3_mav.fly.result import ReplayResult
from tic3_mav.link.telemetry import TelemetryRecorder
from tic3_mav.mission import Mission


class Controller(Protocol):
    """Looks at the fleet every ``period_s`` of mission time and acts."""

    period_s: float

    def begin(self, recorder: TelemetryRecorder, urls: Mapping[str, str], start_times: Mapping[str, float]) -> None:
        """The missions are started: ``recorder`` reads every vehicle, ``urls`` reach them for uploads."""

    def look(self, t_s: float, *, lost: Mapping[str, float], news: Sequence[PopUpZone]) -> None:
        """The fleet at mission time ``t_s`` (telemetry read up to it): ``lost`` vehicles {name: last heard},
        ``news``: the no-fly zones known to have appeared so far."""

    def finish(self, result: ReplayResult) -> ReplayResult:
        """The flight is over: add the controller's record to the measured result."""

    def missions_now(self) -> list[Mission]:
        """The mission each vehicle holds now (what the flight is measured against)."""
