"""The MCAP writer under every tic3 log: JSON messages with JSON Schemas, one mission clock, safe files.

Life cycle: ``McapLog(path, clock=...)`` -> :meth:`~McapLog.start` -> :meth:`~McapLog.add` /
:meth:`~McapLog.add_metadata` ... -> :meth:`~McapLog.finish`. Use it as a context manager: on an exception
(or Ctrl-C) the file is still finished properly, with a ``tic3.status`` metadata record saying
``complete = "false"`` and why, and the exception propagates.

Files are written to a visible partial name beside ``path`` (``replay.mcap.XXXXXXXX.part``, locked with
``flock`` while being written) and renamed onto ``path`` only once finished (summary, indexes and footer
written, fsync'd), so ``path`` never holds a half-written file. (:func:`tic3_mav.fileio.atomic_open` would
delete the temporary file on an exception; here the interrupted log is exactly what the user wants to
inspect, so it is finished and kept.) A run killed outright leaves the partial file:
:mod:`tic3_mav.log.recover` turns it into a finished MCAP file (``python -m tic3_mav.log recover FILE``),
and the next log started in that folder does so itself (:attr:`McapLog.recovered`). With
``flush_period_s`` (live runs) the chunk in progress is written out at least that often (wall time), so a
kill loses at most the last ``flush_period_s`` seconds.

Chunks are zstd-compressed (``mcap`` 1.6 depends on ``zstandard`` and ``lz4`` itself, no extra
dependency), with chunk, message and metadata indexes, statistics, summary offsets and CRCs (the data
section CRC too).

Time: every ``log_time``/``publish_time`` is nanoseconds since the Unix epoch on one clock,
``clock.start_unix_ns + t_s * 1e9``, where ``t_s`` is mission time (seconds from mission start, the time of
:mod:`tic3_mav.problem`).
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import math
import os
import tempfile
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, IndexType, Writer

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: no advisory lock, recovery trusts the caller
    fcntl = None  # type: ignore[assignment]

from tic3_mav import __version__
from tic3_mav.fileio import target_mode
from tic3_mav.log.schemas import schema_for

#: MCAP profile: none of the registered profiles (ros1, ros2) applies to JSON + JSON Schema.
PROFILE = ""
LIBRARY = f"tic3-mav/{__version__}"
STATUS_METADATA = "tic3.status"
TIME_METADATA = "tic3.time"


@dataclass(frozen=True)
class MissionClock:
    """Mission time (seconds from mission start) <-> MCAP time (nanoseconds since the Unix epoch)."""

    start_unix_ns: int

    @classmethod
    def now(cls) -> MissionClock:
        """Mission start = the current UTC time rounded down to a whole second."""
        return cls(int(time.time()) * 1_000_000_000)

    @classmethod
    def from_utc(cls, iso: str) -> MissionClock:
        """Mission start from an ISO 8601 time with a zone, e.g. ``2026-12-13T06:00:00Z``."""
        t = dt.datetime.fromisoformat(iso.replace("Z", "+00:00"))
        if t.tzinfo is None:
            raise ValueError(f"mission start {iso!r} has no time zone (add 'Z' for UTC)")
        d = t - dt.datetime(1970, 1, 1, tzinfo=dt.UTC)
        return cls((d.days * 86400 + d.seconds) * 1_000_000_000 + d.microseconds * 1000)

    def ns(self, t_s: float) -> int:
        """MCAP time of mission time ``t_s``; negative results are clamped to 0."""
        return max(0, self.start_unix_ns + round(float(t_s) * 1e9))

    def t_s(self, ns: int) -> float:
        """Mission time of an MCAP time."""
        return (ns - self.start_unix_ns) * 1e-9

    def stamp(self, t_s: float) -> dict[str, int]:
        """Foxglove ``time`` ({sec, nsec}) of mission time ``t_s``."""
        return stamp_ns(self.ns(t_s))

    @property
    def start_utc(self) -> str:
        return utc_iso(self.start_unix_ns)


def stamp_ns(ns: int) -> dict[str, int]:
    """Nanoseconds since the Unix epoch -> Foxglove ``time`` ({sec, nsec})."""
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def utc_iso(ns: int) -> str:
    """Nanoseconds since the Unix epoch -> ISO 8601 UTC with millisecond precision and a 'Z'."""
    t = dt.datetime.fromtimestamp(ns / 1e9, tz=dt.UTC)
    return t.isoformat(timespec="milliseconds").replace("+00:00", "Z")


def json_safe(value: Any) -> Any:
    """A copy of ``value`` JSON can encode strictly: NaN/inf -> None, tuples -> lists, bytes -> int lists,
    numpy scalars -> Python numbers."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, bool | int | str) or value is None:
        return value
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, bytes | bytearray):
        return list(value)
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray | np.generic):
        return json_safe(value.tolist())
    raise TypeError(f"cannot log a {type(value).__name__} as JSON")


def encode(message: Mapping[str, Any]) -> bytes:
    """Compact, strict JSON (UTF-8) of one message (fast path first; :func:`json_safe` only when needed)."""
    try:
        text = json.dumps(message, separators=(",", ":"), allow_nan=False, ensure_ascii=False)
    except (ValueError, TypeError):
        text = json.dumps(json_safe(message), separators=(",", ":"), allow_nan=False, ensure_ascii=False)
    return text.encode()


class McapLog:
    """One MCAP file being written: JSON messages on named topics, each with a JSON Schema.

    ``on_backwards`` decides what happens when a message's time is earlier than the previous message on
    the same topic: ``"raise"`` (a bug in the caller; plan logs) or ``"clamp"`` (log it at the previous
    time; live logs fed by several threads).
    """

    def __init__(self, path: str | Path, *, clock: MissionClock, chunk_size: int = 1024 * 1024,
                 on_backwards: str = "raise", flush_period_s: float | None = None,
                 recover_interrupted: bool = True) -> None:
        if on_backwards not in ("raise", "clamp"):
            raise ValueError(f"on_backwards must be 'raise' or 'clamp', got {on_backwards!r}")
        if flush_period_s is not None and not (math.isfinite(flush_period_s) and flush_period_s > 0):
            raise ValueError(f"flush_period_s must be > 0, got {flush_period_s!r}")
        self._flush_period_s = flush_period_s
        self._last_flush = 0.0
        self._recover = recover_interrupted
        #: partial logs of killed runs in this folder recovered by :meth:`start` (tic3_mav.log.recover)
        self.recovered: list[Any] = []
        self.path = Path(path)
        self.clock = clock
        self._chunk_size = chunk_size
        self._on_backwards = on_backwards
        self._writer: Writer | None = None
        self._file: Any = None
        self._tmp: str | None = None
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, str]] = {}
        self._last_ns: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self.message_count = 0
        self.finished = False
        self.complete: bool | None = None

    # ------------------------------------------------------------------------------------ life cycle

    def start(self) -> McapLog:
        """Create the temporary file and write the MCAP header and the ``tic3.time`` metadata."""
        if self._writer is not None:
            raise RuntimeError(f"{self.path}: log already started")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self._recover:
            from tic3_mav.log.recover import recover_folder

            self.recovered = recover_folder(self.path.parent)
        fd, self._tmp = tempfile.mkstemp(prefix=self.path.name + ".", suffix=".part", dir=self.path.parent)
        if fcntl is not None:  # held until the file is closed (or the process dies): "a writer is alive"
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        # mkstemp creates 0600; give the log the mode every other output file gets (umask, or the replaced
        # file's), as tic3_mav.fileio.atomic_open does.
        os.fchmod(fd, target_mode(self.path))
        self._file = os.fdopen(fd, "wb")
        self._writer = Writer(self._file, chunk_size=self._chunk_size, compression=CompressionType.ZSTD,
                              index_types=IndexType.ALL, enable_crcs=True, enable_data_crcs=True)
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._last_flush = time.monotonic()
        self.add_metadata(TIME_METADATA, {
            "mission_start_unix_ns": str(self.clock.start_unix_ns),
            "mission_start_utc": self.clock.start_utc,
            "clock": "log_time = publish_time = mission_start_unix_ns + t_s * 1e9 (t_s: seconds from mission start)",
        })
        return self

    def finish(self, *, complete: bool = True, reason: str = "") -> Path:
        """Write the ``tic3.status`` record, summary, indexes and footer; fsync; rename onto ``path``."""
        if self.finished:
            return self.path
        w = self._require()
        try:
            w.add_metadata(STATUS_METADATA, {
                "complete": "true" if complete else "false",
                "reason": reason,
                "finished_utc": utc_iso(time.time_ns()),
                "messages": str(self.message_count),
            })
            w.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
            assert self._tmp is not None
            os.replace(self._tmp, self.path)
        except BaseException:
            self.abort()
            raise
        self.finished = True
        self.complete = complete
        return self.path

    def abort(self) -> None:
        """Give up: close and delete the temporary file (``path`` is left as it was)."""
        self.finished = True
        with contextlib.suppress(Exception):
            if self._file is not None:
                self._file.close()
        if self._tmp is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self._tmp)

    def __enter__(self) -> McapLog:
        if self._writer is None:
            self.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self.finished:
            return
        if exc is None:
            self.finish(complete=True)
        else:
            self.finish(complete=False, reason=interruption_reason(exc))

    # -------------------------------------------------------------------------------------- content

    def channel(self, topic: str, schema_name: str, schema: Mapping[str, Any] | None = None) -> int:
        """The channel id of ``topic``, registering it (and its schema) on first use.

        ``schema`` defaults to the static schema of that name (:func:`tic3_mav.log.schemas.schema_for`)."""
        if topic in self._channels:
            cid, name = self._channels[topic]
            if name != schema_name:
                raise ValueError(f"topic {topic} already carries {name}, not {schema_name}")
            return cid
        w = self._require()
        if schema_name not in self._schemas:
            data = json.dumps(schema if schema is not None else schema_for(schema_name), separators=(",", ":"))
            self._schemas[schema_name] = w.register_schema(schema_name, SchemaEncoding.JSONSchema, data.encode())
        cid = w.register_channel(topic, MessageEncoding.JSON, self._schemas[schema_name])
        self._channels[topic] = (cid, schema_name)
        return cid

    def add(self, topic: str, schema_name: str, t_s: float, message: Mapping[str, Any], *,
            schema: Mapping[str, Any] | None = None) -> int:
        """Log ``message`` on ``topic`` at mission time ``t_s``; returns the MCAP time used (ns)."""
        return self.add_at_ns(topic, schema_name, self.clock.ns(t_s), message, schema=schema)

    def add_at_ns(self, topic: str, schema_name: str, log_ns: int, message: Mapping[str, Any], *,
                  schema: Mapping[str, Any] | None = None) -> int:
        cid = self.channel(topic, schema_name, schema)
        last = self._last_ns.get(topic)
        if last is not None and log_ns < last:
            if self._on_backwards == "raise":
                raise ValueError(f"{topic}: message at {log_ns} ns is earlier than the previous one ({last} ns)")
            log_ns = last
        seq = self._sequence.get(topic, 0)
        self._require().add_message(cid, log_time=log_ns, data=encode(message), publish_time=log_ns, sequence=seq)
        self._sequence[topic] = seq + 1
        self._last_ns[topic] = log_ns
        self.message_count += 1
        if self._flush_period_s is not None and time.monotonic() - self._last_flush >= self._flush_period_s:
            self.flush()
        return log_ns

    def flush(self) -> None:
        """Write out the chunk in progress and flush the file (a kill after this loses nothing before it)."""
        self._require().flush()
        self._last_flush = time.monotonic()

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        """A metadata record; non-string values are stored as JSON text."""
        flat = {str(k): v if isinstance(v, str) else json.dumps(json_safe(v), allow_nan=False)
                for k, v in data.items()}
        self._require().add_metadata(name, flat)

    @property
    def topics(self) -> dict[str, str]:
        """Registered topics and their schema names."""
        return {t: s for t, (_, s) in self._channels.items()}

    def _require(self) -> Writer:
        if self._writer is None:
            raise RuntimeError(f"{self.path}: log not started (call start())")
        if self.finished:
            raise RuntimeError(f"{self.path}: log already finished")
        return self._writer


def interruption_reason(exc: BaseException) -> str:
    """A short, user-readable reason for an interrupted log."""
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted (Ctrl-C)"
    return f"interrupted by {type(exc).__name__}: {exc}"[:500]
