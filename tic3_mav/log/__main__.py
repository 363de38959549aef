"""``python -m tic3_mav.log FILE.mcap [...] [--json]``: print what MCAP files hold (channels, counts, times).

``python -m tic3_mav.log recover FILE.part|DIR [--out FILE.mcap] [--keep]``: turn the partial log a killed
run left (``replay.mcap.XXXXXXXX.part``) into a finished, indexed MCAP file (see
:mod:`tic3_mav.log.recover`).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from tic3_mav.log.summary import print_summary


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if argv[:1] == ["recover"]:
            return recover_main(argv[1:])
        return summary_main(argv)
    except BrokenPipeError:  # the reader went away (| head): not an error of ours, and no traceback
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as e:  # a path the OS refuses (too long, no permission): a message, not a traceback
        name = "" if e.filename is None else str(e.filename)
        name = name if len(name) <= 200 else name[:100] + "..." + name[-60:]
        print(f"python -m tic3_mav.log: {name + ': ' if name else ''}{e.strerror or e}", file=sys.stderr)
        return 2


def summary_main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m tic3_mav.log",
        description="Print what MCAP files hold: channels, message counts, time range, completeness and "
        "metadata, read back with the mcap library (CRCs checked). Exits 1 if a file cannot be read. "
        "'python -m tic3_mav.log recover FILE.part' recovers the partial log of a killed run.")
    ap.add_argument("files", nargs="+", help="MCAP files written by tic3 (plan.mcap, replay.mcap) or any MCAP")
    ap.add_argument("--json", action="store_true", help="one JSON document per file")
    args = ap.parse_args(argv)
    from tic3_mav.log.recover import PART_RE

    for f in args.files:
        if PART_RE.match(Path(f).name):
            print(f"{f}: the partial log of a run that did not finish; recover it with: "
                  f"python -m tic3_mav.log recover {f}", file=sys.stderr)
    try:
        rc = max(print_summary(f, as_json=args.json) for f in args.files)
        sys.stdout.flush()
    except BrokenPipeError:  # the reader went away (| head): not an error of ours, and no traceback
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    return rc


def recover_main(argv: list[str]) -> int:
    from tic3_mav.log.recover import RecoveryError, interrupted_logs, recover_log

    ap = argparse.ArgumentParser(
        prog="python -m tic3_mav.log recover",
        description="Recover the partial MCAP log a killed run left (NAME.mcap.XXXXXXXX.part): every intact "
        "record is written into a finished, indexed MCAP file NAME.recovered-<UTC>.mcap beside it with "
        "tic3.status complete = false; the partial file is then removed. Given a folder, recovers every "
        "partial log in it whose writer is gone. Exit 2 if a file cannot be recovered.")
    ap.add_argument("paths", nargs="+", metavar="FILE|DIR")
    ap.add_argument("--out", help="name of the recovered file (one FILE only; never overwritten)")
    ap.add_argument("--keep", action="store_true", help="keep the partial file")
    ap.add_argument("--json", action="store_true", help="print what was recovered as JSON")
    args = ap.parse_args(argv)
    parts: list[Path] = []
    for p in map(Path, args.paths):
        parts += interrupted_logs(p) if p.is_dir() else [p]
    if args.out and len(parts) != 1:
        ap.error("--out needs exactly one partial file")
    rc, done = 0, []
    for part in parts:
        try:
            r = recover_log(part, out=args.out, remove_part=not args.keep)
        except RecoveryError as e:
            print(f"python -m tic3_mav.log recover: {e}", file=sys.stderr)
            rc = 2
            continue
        done.append(r)
        if not args.json:
            print(r.describe())
    if args.json:
        print(json.dumps([{"source": str(r.source), "path": str(r.path), "messages": r.messages,
                           "channels": r.channels, "first_ns": r.first_ns, "last_ns": r.last_ns,
                           "dropped_bytes": r.size_bytes - r.read_bytes, "ended": r.ended} for r in done], indent=2))
    elif not parts:
        print("no partial logs found")
    return rc


if __name__ == "__main__":
    sys.exit(main())
