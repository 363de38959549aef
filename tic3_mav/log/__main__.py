"""``python -m tic3_mav.log FILE.mcap [...] [--json]``: print what MCAP files hold (channels, counts, times)."""

from __future__ import annotations

import argparse
import os
import sys

from tic3_mav.log.summary import print_summary


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m tic3_mav.log",
        description="Print what MCAP files hold: channels, message counts, time range, completeness and "
        "metadata, read back with the mcap library (CRCs checked). Exits 1 if a file cannot be read.")
    ap.add_argument("files", nargs="+", help="MCAP files written by tic3 (plan.mcap, replay.mcap) or any MCAP")
    ap.add_argument("--json", action="store_true", help="one JSON document per file")
    args = ap.parse_args(argv)
    try:
        rc = max(print_summary(f, as_json=args.json) for f in args.files)
        sys.stdout.flush()
    except BrokenPipeError:  # the reader went away (| head): not an error of ours, and no traceback
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    return rc


if __name__ == "__main__":
    sys.exit(main())
