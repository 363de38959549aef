"""Reading tic3's MCAP files back with the ``mcap`` library: channels, counts, time range, metadata.

:func:`summarise_mcap` is what ``tic3 report DIR --mcap`` prints (via :func:`format_summary`). It uses
the summary section and indexes (seeking reader) and, with ``scan=True`` (default), also streams every
record with CRC checks to get each channel's own time range and to prove the file is intact.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader

from tic3_mav.errors import Tic3Error
from tic3_mav.log.writer import STATUS_METADATA, TIME_METADATA, utc_iso


class McapReadError(Tic3Error):
    """An MCAP file could not be read (missing, truncated, corrupt)."""


@dataclass(frozen=True)
class ChannelSummary:
    topic: str
    schema: str
    message_encoding: str
    message_count: int
    first_ns: int | None = None
    last_ns: int | None = None


@dataclass(frozen=True)
class McapSummary:
    """What an MCAP file holds. Times are ns since the Unix epoch; ``mission_start_unix_ns`` from
    ``tic3.time`` when present (then ``*_t_s`` give mission times)."""

    path: Path
    size_bytes: int
    profile: str
    library: str
    channels: tuple[ChannelSummary, ...]
    schemas: tuple[str, ...]
    message_count: int
    start_ns: int | None
    end_ns: int | None
    chunk_count: int
    compression: tuple[str, ...]
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    crc_checked: bool = False

    @property
    def complete(self) -> bool | None:
        """True/False from ``tic3.status``; None when the file has no status (not written by tic3, or the
        writer was killed before finishing)."""
        st = self.metadata.get(STATUS_METADATA)
        return None if st is None else st.get("complete") == "true"

    @property
    def mission_start_unix_ns(self) -> int | None:
        v = self.metadata.get(TIME_METADATA, {}).get("mission_start_unix_ns")
        return int(v) if v else None

    @property
    def duration_s(self) -> float:
        return 0.0 if self.start_ns is None or self.end_ns is None else (self.end_ns - self.start_ns) * 1e-9

    def channel(self, topic: str) -> ChannelSummary:
        for c in self.channels:
            if c.topic == topic:
                return c
        raise KeyError(topic)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready form (for ``--json``); long metadata values (scenario text) are left out."""
        return {
            "path": str(self.path), "size_bytes": self.size_bytes, "profile": self.profile, "library": self.library,
            "message_count": self.message_count, "start_ns": self.start_ns, "end_ns": self.end_ns,
            "start_utc": None if self.start_ns is None else utc_iso(self.start_ns),
            "end_utc": None if self.end_ns is None else utc_iso(self.end_ns), "duration_s": self.duration_s,
            "mission_start_unix_ns": self.mission_start_unix_ns, "complete": self.complete,
            "chunk_count": self.chunk_count, "compression": list(self.compression), "crc_checked": self.crc_checked,
            "schemas": list(self.schemas),
            "channels": [{"topic": c.topic, "schema": c.schema, "encoding": c.message_encoding,
                          "message_count": c.message_count, "first_ns": c.first_ns, "last_ns": c.last_ns}
                         for c in self.channels],
            "metadata": {k: {kk: vv for kk, vv in v.items() if len(vv) <= 2000} for k, v in self.metadata.items()},
        }


#: Every MCAP file starts and ends with these 8 bytes (MCAP spec, "Magic").
MCAP_MAGIC = b"\x89MCAP0\r\n"


def _check_magic(path: Path) -> None:
    """Plain reasons for the two commonest unreadable files: not MCAP at all, or cut short."""
    try:
        with open(path, "rb") as f:
            head = f.read(len(MCAP_MAGIC))
            f.seek(max(0, path.stat().st_size - len(MCAP_MAGIC)))
            tail = f.read(len(MCAP_MAGIC))
    except FileNotFoundError:
        raise McapReadError(f"{path}: no such file") from None
    except OSError as e:
        raise McapReadError(f"{path}: cannot read: {e.strerror or e}") from None
    if head != MCAP_MAGIC:
        raise McapReadError(f"{path}: not an MCAP file (it does not start with the MCAP magic bytes)")
    if tail != MCAP_MAGIC or path.stat().st_size < 2 * len(MCAP_MAGIC):
        raise McapReadError(f"{path}: incomplete MCAP file: it ends without the MCAP footer (cut short, or its "
                            "writer was killed before it finished)")


def summarise_mcap(path: str | Path, *, scan: bool = True) -> McapSummary:
    """Read ``path``'s header, summary, metadata and (``scan``) every message with CRC checks.

    Raises :class:`McapReadError` with the file name when it is missing or not a valid MCAP file."""
    path = Path(path)
    if path.is_dir():
        raise McapReadError(f"{path}: is a folder, not an MCAP file")
    _check_magic(path)
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            reader = make_reader(f, validate_crcs=True)
            header = reader.get_header()
            summary = reader.get_summary()
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        first: dict[int, int] = {}
        last: dict[int, int] = {}
        counts: dict[int, int] = {}
        if scan:
            with open(path, "rb") as f:
                for _, channel, message in NonSeekingReader(f, validate_crcs=True).iter_messages():
                    first.setdefault(channel.id, message.log_time)
                    first[channel.id] = min(first[channel.id], message.log_time)
                    last[channel.id] = max(last.get(channel.id, message.log_time), message.log_time)
                    counts[channel.id] = counts.get(channel.id, 0) + 1
    except FileNotFoundError:
        raise McapReadError(f"{path}: no such file") from None
    except (McapError, OSError, ValueError, EOFError, AssertionError) as e:  # mcap raises several kinds
        raise McapReadError(f"{path}: not a readable MCAP file ({type(e).__name__}: {e})") from None
    if summary is None:
        raise McapReadError(f"{path}: no summary section (the writer did not finish; the file is incomplete)")
    stats = summary.statistics
    stat_counts = dict(stats.channel_message_counts) if stats else {}
    if scan and stat_counts and stat_counts != counts:
        raise McapReadError(f"{path}: summary statistics disagree with the messages in the file")
    chans = tuple(
        ChannelSummary(c.topic, summary.schemas[c.schema_id].name if c.schema_id in summary.schemas else "",
                       c.message_encoding, stat_counts.get(c.id, counts.get(c.id, 0)), first.get(c.id), last.get(c.id))
        for c in sorted(summary.channels.values(), key=lambda c: c.topic))
    n = stats.message_count if stats else sum(counts.values())
    return McapSummary(
        path=path, size_bytes=size, profile=header.profile, library=header.library, channels=chans,
        schemas=tuple(sorted({s.name for s in summary.schemas.values()})), message_count=n,
        start_ns=stats.message_start_time if stats and n else None,
        end_ns=stats.message_end_time if stats and n else None,
        chunk_count=len(summary.chunk_indexes),
        compression=tuple(sorted({ci.compression or "none" for ci in summary.chunk_indexes})),
        metadata=metadata, crc_checked=scan)


def _t(ns: int | None, start: int | None) -> str:
    if ns is None:
        return "-"
    return f"{(ns - start) * 1e-9:,.1f} s" if start is not None else utc_iso(ns)


def format_summary(s: McapSummary) -> str:
    """A human-readable listing: file, status, time range, then one line per channel."""
    t0 = s.mission_start_unix_ns
    status = {True: "complete", False: "INCOMPLETE", None: "no tic3 status"}[s.complete]
    reason = s.metadata.get(STATUS_METADATA, {}).get("reason", "")
    lines = [f"{s.path}: {s.size_bytes / 1e6:,.2f} MB, {s.message_count:,} messages on {len(s.channels)} channels, "
             f"{s.chunk_count} chunks ({', '.join(s.compression) or 'no chunks'}), {status}"
             + (f" ({reason})" if reason and s.complete is False else "")
             + (", CRCs ok" if s.crc_checked else "")]
    if s.start_ns is not None and s.end_ns is not None:
        lines.append(f"  time {utc_iso(s.start_ns)} .. {utc_iso(s.end_ns)} ({s.duration_s:,.1f} s)"
                     + (f"; mission start {utc_iso(t0)}" if t0 is not None else ""))
    tool = s.metadata.get("tic3.tool")
    if tool:
        lines.append(f"  written by {tool.get('name')} {tool.get('version')} ({tool.get('kind')}), "
                     f"schemas {tool.get('foxglove_schemas')}, {tool.get('encoding')}")
    w = max((len(c.topic) for c in s.channels), default=10)
    ws = max((len(c.schema) for c in s.channels), default=10)
    lines.append(f"  {'topic':<{w}}  {'schema':<{ws}}  {'messages':>9}  {'first':>11}  {'last':>11}")
    for c in s.channels:
        lines.append(f"  {c.topic:<{w}}  {c.schema:<{ws}}  {c.message_count:>9,}  {_t(c.first_ns, t0):>11}  "
                     f"{_t(c.last_ns, t0):>11}")
    summ = s.metadata.get("tic3.summary", {})
    figures = [f"{k} {summ[k]}" for k in ("coverage_fraction", "flown_coverage_fraction", "all_checks_ok") if k in summ]
    if figures:
        lines.append("  summary: " + ", ".join(figures))
    lines.append("  metadata: " + ", ".join(sorted(s.metadata)))
    return "\n".join(lines)


def print_summary(path: str | Path, *, as_json: bool = False) -> int:
    """Print the summary of one file (text or JSON); returns an exit code (0 ok, 1 unreadable)."""
    try:
        s = summarise_mcap(path)
    except McapReadError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(json.dumps(s.to_dict(), indent=2) if as_json else format_summary(s))
    return 0


def mission_start_unix_ns(path: str | Path) -> int | None:
    """The mission-start epoch recorded in a tic3 MCAP file (e.g. DIR/plan.mcap), or None."""
    try:
        with open(path, "rb") as f:
            for m in make_reader(f).iter_metadata():
                if m.name == TIME_METADATA and m.metadata.get("mission_start_unix_ns"):
                    return int(m.metadata["mission_start_unix_ns"])
    except (OSError, McapError, ValueError, EOFError):
        return None
    return None


def mission_start_for_folder(plan_dir: str | Path) -> int | None:
    """The plan folder's mission-start epoch: ``mission_start_unix_ns`` in DIR/plan.json if present,
    else the ``tic3.time`` record of DIR/plan.mcap, else None (then the replay starts its own clock)."""
    d = Path(plan_dir)
    try:
        doc = json.loads((d / "plan.json").read_text(encoding="utf-8"))
        v = doc.get("mission_start_unix_ns") if isinstance(doc, dict) else None
        if isinstance(v, int) and not isinstance(v, bool) and v >= 0:
            return v
    except (OSError, ValueError):
        pass
    return mission_start_unix_ns(d / "plan.mcap")
