"""The error hierarchy: raised at the edges with messages a user can act on."""

from __future__ import annotations


class Tic3Error(Exception):
    """Base of every error tic3-mav raises on purpose; the CLI prints it without a traceback."""

    exit_code: int = 1


class ScenarioError(Tic3Error):
    """A scenario file could not be loaded; ``problems`` lists every problem found, each a full sentence."""

    exit_code = 2

    def __init__(self, problems: list[str]) -> None:
        self.problems = list(problems)
        super().__init__("\n".join(self.problems))


class OptionError(Tic3Error):
    """A command-line option's value is bad input (out of range, not finite, malformed): exit 2."""

    exit_code = 2


class PlanningError(Tic3Error):
    """The planner could not produce a plan (e.g. an exit is unreachable)."""


class ExportError(Tic3Error):
    """A plan folder or mission file could not be read or written: bad input (exit 2), like a bad scenario."""

    exit_code = 2


class CapacityError(Tic3Error):
    """A vehicle's mission does not fit its autopilot's mission storage even with the loosest waypoint tolerance
    (exit 1: the plan is valid, the vehicle cannot hold it)."""


class LinkError(Tic3Error):
    """A MAVLink transfer failed (no heartbeat, rejected item, link lost, ...)."""
