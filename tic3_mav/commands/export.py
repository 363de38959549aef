"""``tic3 export``: not built yet (issue 4)."""

from __future__ import annotations

import argparse

from tic3_mav.commands import add_output_flags, not_built


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("export", help="(not built yet) see issue 4")
    add_output_flags(p)
    p.set_defaults(func=lambda args: not_built("export", 4))
