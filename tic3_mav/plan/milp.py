"""The MILP solvers behind the stage IPs, through PuLP's current (4.0-ready) API.

PuLP 3.3 deprecates ``LpVariable(...)`` built on its own (use ``prob.add_variable(name, lowBound, upBound,
cat=...)``) and the ``PULP_CBC_CMD`` class (removed in PuLP 4.0: install CBC with ``pip install pulp[cbc]``
and use ``COIN_CMD``). :func:`solver` gives ``COIN_CMD`` the CBC binary of the ``cbcbox`` package
(``pulp[cbc]``) when it is installed, else the CBC binary PuLP 3 still ships, else ``cbc`` on the PATH; and
``HiGHS`` (highspy, in-process) for ``solver = "highs"``.
"""

from __future__ import annotations

import math
import os
import shutil

import pulp

from tic3_mav.errors import PlanningError

SOLVERS = ("cbc", "highs")


def cbc_path() -> str | None:
    """The CBC executable COIN_CMD runs: cbcbox's (``pip install pulp[cbc]``), PuLP 3's bundled one, or the
    PATH's; None when there is none."""
    try:
        import cbcbox

        p = cbcbox.cbc_bin_path()
        if os.access(p, os.X_OK):
            return str(p)
    except (ImportError, RuntimeError, ValueError, OSError):
        pass
    try:
        from pulp.apis.coin_api import pulp_cbc_path  # PuLP 3.x: the binary it bundles (gone in 4.0)

        if os.access(pulp_cbc_path, os.X_OK):
            return str(pulp_cbc_path)
    except ImportError:  # pragma: no cover - PuLP 4
        pass
    return shutil.which("cbc")


def solver(name: str, *, time_limit_s: float | None, msg: bool = False) -> pulp.LpSolver:
    """A PuLP solver for ``name`` (``cbc`` | ``highs``) with a wall-time limit in seconds (None: none; CBC
    takes whole seconds, at least 1). Raises :class:`PlanningError` when the solver is not installed."""
    if name == "highs":
        return pulp.HiGHS(msg=msg, timeLimit=None if time_limit_s is None else max(0.01, float(time_limit_s)))
    if name != "cbc":
        raise PlanningError(f"unknown MILP solver {name!r} (one of {', '.join(SOLVERS)})")
    path = cbc_path()
    if path is None:
        raise PlanningError("no CBC solver found: install it with `pip install pulp[cbc]` (or set "
                            "[planner] solver = \"highs\" with highspy installed)")
    return pulp.COIN_CMD(path=path, msg=msg,
                         timeLimit=None if time_limit_s is None else max(1, math.ceil(time_limit_s)))
