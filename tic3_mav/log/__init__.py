"""MCAP logs of plans and replays for Foxglove (JSON encoding with Foxglove's official JSON Schemas).

- :func:`write_plan_mcap` — ``DIR/plan.mcap`` for ``tic3 plan``;
- :class:`ReplayLogger` — ``DIR/replay.mcap`` for ``tic3 simulate``;
- :func:`summarise_mcap` / :func:`format_summary` / :func:`print_summary` — for ``tic3 report --mcap``;
- :func:`foxglove_layout` / :func:`write_foxglove_layout` — a Foxglove layout wired to the topics.

Channels, schemas and the time epoch are documented in docs/mcap.md.
"""

from tic3_mav.log.foxglove_layout import foxglove_layout, write_foxglove_layout
from tic3_mav.log.plan_log import LogResult, write_plan_mcap
from tic3_mav.log.replay_log import ReplayLogger
from tic3_mav.log.summary import (
    McapReadError,
    McapSummary,
    format_summary,
    mission_start_for_folder,
    mission_start_unix_ns,
    print_summary,
    summarise_mcap,
)
from tic3_mav.log.writer import McapLog, MissionClock

__all__ = [
    "LogResult",
    "McapLog",
    "McapReadError",
    "McapSummary",
    "MissionClock",
    "ReplayLogger",
    "format_summary",
    "foxglove_layout",
    "mission_start_for_folder",
    "mission_start_unix_ns",
    "print_summary",
    "summarise_mcap",
    "write_foxglove_layout",
    "write_plan_mcap",
]
