"""Process lifetime: a helper process that must not outlive the process it works for (no stage logic)."""

from __future__ import annotations

import contextlib
import ctypes
import signal
import sys

_PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """Ask the kernel to SIGKILL this process when its parent goes (Linux PR_SET_PDEATHSIG; nothing elsewhere).

    For worker processes (a batch case's command, the planner's pool workers): a parent killed outright
    (SIGKILL, OOM) gives its children no chance to be told, and a pool worker waiting for its next task would
    otherwise sleep on forever as an orphan. Call it first thing in the child; the caller checks
    ``os.getppid()`` afterwards if the parent may already be gone."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
