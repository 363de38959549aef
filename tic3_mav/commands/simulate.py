"""``tic3 simulate``: not built yet (issue 5)."""

from __future__ import annotations

import argparse

from tic3_mav.commands import add_output_flags, not_built


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("simulate", help="(not built yet) see issue 5")
    add_output_flags(p)
    p.set_defaults(func=lambda args: not_built("simulate", 5))
