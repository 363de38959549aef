"""``tic3 upload``: not built yet (issue 6)."""

from __future__ import annotations

import argparse

from tic3_mav.commands import add_output_flags, not_built


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("upload", help="(not built yet) see issue 6")
    add_output_flags(p)
    p.set_defaults(func=lambda args: not_built("upload", 6))
