"""The ``tic3`` command line: parses arguments, calls the pipeline stages, prints. Nothing else.

Each subcommand lives in :mod:`tic3_mav.commands` as a module with ``register(subparsers)``; its handler
returns the process exit code. Errors of tic3-mav (:class:`~tic3_mav.errors.Tic3Error`) are printed
without a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import json
import os
import sys
import time
from collections.abc import Sequence

from tic3_mav import __version__
from tic3_mav.commands import batch, export, fly, plan, report, simulate, upload, validate
from tic3_mav.errors import ScenarioError, Tic3Error

#: OSError numbers that mean the path the user gave cannot be used (exit 2, bad input).
_BAD_PATH_ERRNOS = {errno.ENAMETOOLONG, errno.ENOENT, errno.ENOTDIR, errno.EISDIR, errno.EACCES, errno.EPERM,
                    errno.ELOOP, errno.EROFS, errno.EEXIST}

COMMANDS = (validate, plan, export, simulate, upload, fly, report, batch)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tic3",
        description="Plan cooperative area-coverage missions for a fleet of unmanned vehicles (TIC³) "
        "and turn them into MAVLink missions.",
    )
    parser.add_argument("--version", action="version", version=f"tic3-mav {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for mod in COMMANDS:
        mod.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    t_main = time.monotonic()
    parser = build_parser()
    args = parser.parse_args(argv)
    # when the command started (time.monotonic()): the process's start for the `tic3` command itself (its
    # imports count against a wall-clock budget such as tic3 plan --time-limit), this call's for an in-process one
    args.started_monotonic = t_main - (plan.process_age_s() if argv is None else 0.0)
    want_json = bool(getattr(args, "json", False))
    try:
        return int(args.func(args))
    except ScenarioError as e:
        for line in e.problems:
            print(line, file=sys.stderr)
        n = len(e.problems)
        print(f"{n} problem{'s' if n != 1 else ''} found", file=sys.stderr)
        _json_failure(want_json, args, e.exit_code, e.problems)
        return e.exit_code
    except Tic3Error as e:
        print(f"tic3 {args.command}: {e}", file=sys.stderr)
        _json_failure(want_json, args, e.exit_code, [str(e)])
        return e.exit_code
    except KeyboardInterrupt:
        print(f"tic3 {args.command}: interrupted", file=sys.stderr)
        _json_failure(want_json, args, 130, ["interrupted"])
        return 130
    except BrokenPipeError:
        # The reader (e.g. `| head`) closed early: no traceback, and none at interpreter exit either.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1
    except OSError as e:
        # A path the OS refuses (too long, no permission, a folder where a file belongs) that no check of the
        # command caught: still a message naming it, not a traceback; bad input (exit 2) unless the machine
        # failed (disk full, I/O error: exit 1).
        code = 2 if e.errno in _BAD_PATH_ERRNOS else 1
        name = "" if e.filename is None else str(e.filename)
        where = (name if len(name) <= 200 else name[:100] + "..." + name[-60:]) + ": " if name else ""
        print(f"tic3 {args.command}: {where}{e.strerror or e}", file=sys.stderr)
        _json_failure(want_json, args, code, [f"{where}{e.strerror or e}"])
        return code


def _json_failure(want_json: bool, args: argparse.Namespace, exit_code: int, problems: list[str]) -> None:
    """With --json, a failure still prints a JSON document on stdout (the messages also go to stderr)."""
    if not want_json:
        return
    doc: dict[str, object] = {"ok": False, "command": args.command, "exit_code": exit_code, "problems": problems}
    if isinstance(getattr(args, "scenario", None), str):
        doc["scenario"] = args.scenario
    with contextlib.suppress(BrokenPipeError, ValueError):
        print(json.dumps(doc, indent=2))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
