"""``python -m tic3_mav.batch.child --parent-pid PID COMMAND ...``: one ``tic3`` command run for a batch case.

It is ``tic3_mav.cli.main`` (the very command a user types), in a process that dies with the worker that
started it: on Linux the kernel sends it SIGKILL when that worker goes (PR_SET_PDEATHSIG), and it exits at
once if that worker is already gone. So a killed Dask worker leaves no planner running behind it.
"""

from __future__ import annotations

import os
import sys

from tic3_mav.lifetime import die_with_parent


def _die_with_parent(parent_pid: int) -> None:
    die_with_parent()
    if os.getppid() != parent_pid:  # the worker died before the line above took effect
        os._exit(137)


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) < 2 or args[0] != "--parent-pid" or not args[1].isdigit():
        print("usage: python -m tic3_mav.batch.child --parent-pid PID COMMAND [ARGS...]", file=sys.stderr)
        return 2
    _die_with_parent(int(args[1]))
    from tic3_mav.cli import main as cli_main

    return cli_main(args[2:])


if __name__ == "__main__":
    sys.exit(main())
