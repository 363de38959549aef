"""One module per ``tic3`` subcommand; each exposes ``register(subparsers)``."""

from __future__ import annotations

import argparse
import sys


def add_output_flags(p: argparse.ArgumentParser) -> None:
    """``--quiet`` and ``--json``, which every subcommand supports."""
    p.add_argument("--quiet", "-q", action="store_true", help="print nothing but errors")
    p.add_argument("--json", action="store_true", help="print a machine-readable JSON summary on stdout")


def not_built(name: str, issue: int) -> int:
    """What a subcommand that is not built yet does: say so plainly and exit 2 (no fake output)."""
    print(f"tic3 {name}: not built yet (tracked in issue {issue}); nothing was done", file=sys.stderr)
    return 2
