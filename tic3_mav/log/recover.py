"""Recover the MCAP log of a run that was killed before it could finish its file.

:class:`~tic3_mav.log.writer.McapLog` writes into a visible partial file beside its target
(``replay.mcap.XXXXXXXX.part``), holds an exclusive ``flock`` on it while it writes, and renames it onto the
target once finished. A run killed outright (SIGKILL, power loss, OOM killer) leaves that partial file: a
valid MCAP header and every chunk written so far, then nothing (no summary, no indexes, no footer), maybe
the first bytes of the next chunk. Live loggers flush a chunk every few seconds
(``McapLog(flush_period_s=...)``), so the partial file holds everything up to the last few seconds.

:func:`recover_log` reads such a file with the ``mcap`` library's stream reader, record by record with
CRC checks, up to the last intact record, and writes what it holds (schemas, channels, every message with
its times and sequence numbers, metadata) as a new, finished, indexed MCAP file with a ``tic3.status``
record ``complete = "false"`` that says how it was recovered. The recovered file is named
``<stem>.recovered-<UTC time of the partial file's last write>.mcap`` beside it (never overwriting a
file), so the next run writing ``<stem>.mcap`` cannot replace it. A partial file whose writer is still alive
(its lock held) is never touched.

    python -m tic3_mav.log recover out/paper/replay.mcap.k3j2a8x1.part
    python -m tic3_mav.log recover out/paper          # every partial log of a folder
"""

from __future__ import annotations

import contextlib
import datetime as dt
import os
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

from mcap.records import Channel, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, IndexType, Writer

from tic3_mav.errors import Tic3Error

try:  # POSIX advisory locks: a live writer holds one on its partial file
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

STATUS_METADATA = "tic3.status"

#: ``replay.mcap.k3j2a8x1.part`` (and the hidden ``.replay.mcap.k3j2a8x1.part`` older versions wrote)
PART_RE = re.compile(r"^\.?(?P<target>.+\.mcap)\.[A-Za-z0-9_]+\.part$")


class RecoveryError(Tic3Error):
    """A partial log could not be recovered (not an MCAP file, or nothing readable in it)."""

    exit_code = 2


@dataclass(frozen=True)
class Recovery:
    """What :func:`recover_log` did: ``path`` (the new file) holds ``messages`` messages of ``source``."""

    source: Path
    path: Path
    messages: int
    channels: int
    metadata: int
    first_ns: int | None
    last_ns: int | None
    read_bytes: int
    size_bytes: int
    ended: str  # why reading stopped, for the user

    def describe(self) -> str:
        return (f"recovered {self.source} -> {self.path}: {self.messages:,} messages on {self.channels} channels; "
                f"{self.size_bytes - self.read_bytes:,} trailing bytes dropped ({self.ended})")


def target_of(part: Path) -> Path | None:
    """The log a partial file was going to become (``replay.mcap`` for ``replay.mcap.XXXX.part``), or None."""
    m = PART_RE.match(part.name)
    return part.with_name(m.group("target")) if m else None


def writer_alive(part: Path) -> bool:
    """True when some process still holds the writer's lock on ``part`` (a run in progress)."""
    if fcntl is None:  # pragma: no cover
        return False
    try:
        fd = os.open(part, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError:
        return False
    finally:
        os.close(fd)  # closing releases a lock we took
    return False


def interrupted_logs(folder: Path) -> list[Path]:
    """Partial logs in ``folder`` whose writer is gone (oldest first)."""
    try:
        parts = [p for p in folder.iterdir() if p.is_file() and PART_RE.match(p.name)]
    except OSError:
        return []
    return sorted((p for p in parts if not writer_alive(p)), key=lambda p: p.stat().st_mtime)


def recovered_name(part: Path) -> Path:
    """``<stem>.recovered-<UTC of the last write>.mcap`` beside ``part``; a free name (``-2``, ``-3`` ...)."""
    target = target_of(part) or part.with_name(part.name.removesuffix(".part").lstrip(".") + ".mcap")
    stamp = dt.datetime.fromtimestamp(part.stat().st_mtime, tz=dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    base = f"{target.name.removesuffix('.mcap')}.recovered-{stamp}"
    out, k = target.with_name(base + ".mcap"), 2
    while out.exists():
        out, k = target.with_name(f"{base}-{k}.mcap"), k + 1
    return out


def _read_partial(part: Path) -> tuple[list[object], int, str]:
    """Every intact record of a partial MCAP file (chunks broken up, CRCs checked), the bytes they span,
    and why reading stopped."""
    records: list[object] = []
    with open(part, "rb") as f:
        reader = StreamReader(f, emit_chunks=False, validate_crcs=True, record_size_limit=1 << 31)
        good = 0
        ended = "end of file"
        it = reader.records
        while True:
            try:
                # a chunk is yielded record by record only after it was read whole and its CRC matched
                rec = next(it)
            except StopIteration:
                ended = "the file is complete"
                break
            except Exception as e:  # EndOfFile, a torn record, a CRC or decompression error: stop here
                size = part.stat().st_size
                if good == size:
                    ended = "the file ends after its last whole record (its writer was killed)"
                elif f.tell() >= size:
                    ended = "the file ends mid-record (its writer was killed)"
                else:
                    ended = f"stopped at a damaged record ({type(e).__name__})"
                break
            records.append(rec)
            if isinstance(rec, DataEnd | Footer):
                break
            good = f.tell()
        if not records:
            raise RecoveryError(f"{part}: not an MCAP file, or nothing readable in it (it does not start with an "
                                "MCAP header)")
    return records, good, ended


def recover_log(part: str | Path, *, out: str | Path | None = None, remove_part: bool = True) -> Recovery:
    """Write every intact record of the partial log ``part`` into a finished, indexed MCAP file ``out``
    (default :func:`recovered_name`) with ``tic3.status complete = "false"``; then delete ``part`` (unless
    ``remove_part`` is False). Raises :class:`RecoveryError` if nothing can be read, and refuses a partial
    file whose writer is still running or an ``out`` that exists."""
    part = Path(part)
    if not part.is_file():
        raise RecoveryError(f"{part}: no such file")
    if writer_alive(part):
        raise RecoveryError(f"{part}: its writer is still running (the file is locked); recover it once that "
                            "run has ended")
    out_path = Path(out) if out is not None else recovered_name(part)
    if out_path.exists():
        raise RecoveryError(f"{out_path} exists; give another --out (nothing is overwritten)")
    size = part.stat().st_size
    records, good, ended = _read_partial(part)
    header = next((r for r in records if isinstance(r, Header)), None)
    had_status = any(isinstance(r, Metadata) and r.name == STATUS_METADATA for r in records)

    fd, tmp = tempfile.mkstemp(prefix="." + out_path.name + ".", suffix=".tmp", dir=out_path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            w = Writer(f, compression=CompressionType.ZSTD, index_types=IndexType.ALL, enable_crcs=True,
                       enable_data_crcs=True)
            w.start(profile=header.profile if header else "", library=header.library if header else "tic3-mav")
            schemas: dict[int, int] = {}
            channels: dict[int, int] = {}
            n_msg = n_meta = 0
            first = last = None
            for r in records:
                if isinstance(r, Schema):
                    if r.id not in schemas:
                        schemas[r.id] = w.register_schema(r.name, r.encoding, r.data)
                elif isinstance(r, Channel):
                    if r.id not in channels:
                        channels[r.id] = w.register_channel(r.topic, r.message_encoding,
                                                            schemas.get(r.schema_id, 0), dict(r.metadata))
                elif isinstance(r, Message):
                    if r.channel_id not in channels:
                        continue  # its channel record was lost: the message cannot be decoded
                    w.add_message(channels[r.channel_id], log_time=r.log_time, data=r.data,
                                  publish_time=r.publish_time, sequence=r.sequence)
                    n_msg += 1
                    first = r.log_time if first is None else min(first, r.log_time)
                    last = r.log_time if last is None else max(last, r.log_time)
                elif isinstance(r, Metadata) and r.name != STATUS_METADATA:
                    w.add_metadata(r.name, dict(r.metadata))
                    n_meta += 1
            w.add_metadata(STATUS_METADATA, {
                "complete": "false",
                "reason": ("recovered from the partial file of a run that did not finish"
                           + (" (it had written its status)" if had_status else "")
                           + f": {n_msg} messages read, {ended}"),
                "recovered_from": part.name,
                "finished_utc": dt.datetime.fromtimestamp(part.stat().st_mtime, tz=dt.UTC)
                .isoformat(timespec="milliseconds").replace("+00:00", "Z"),
                "messages": str(n_msg),
            })
            w.finish()
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, part.stat().st_mode & 0o777)
        os.replace(tmp, out_path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    if remove_part:
        part.unlink()
    return Recovery(part, out_path, n_msg, len(channels), n_meta, first, last, good, size, ended)


def recover_folder(folder: str | Path) -> list[Recovery]:
    """Recover every partial log of ``folder`` whose writer is gone (what a new run does first). A partial
    file that cannot be read at all is left in place."""
    done = []
    for part in interrupted_logs(Path(folder)):
        with contextlib.suppress(RecoveryError, OSError):
            done.append(recover_log(part))
    return done
