"""sim/ is a pure MAVLink test range: it imports no tic3_mav stage above missions (only the bottom layer:
geo, mission, errors, copter_timing), and tic3_mav reaches it only from the flying edge (fly/, commands/)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: What sim/ may import from tic3_mav: frames, mission items, the error base and ArduCopter's waypoint timing law (a
#: pure base-layer module: the mock copter flies the law the ground side predicts with).
SIM_MAY_IMPORT = {"tic3_mav.geo", "tic3_mav.mission", "tic3_mav.errors", "tic3_mav.copter_timing"}


def _imports(path: Path) -> set[str]:
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


def test_sim_imports_only_the_bottom_of_tic3_mav() -> None:
    bad = {}
    for f in sorted((ROOT / "sim").glob("*.py")):
        up = {m for m in _imports(f) if m.startswith("tic3_mav") and m not in SIM_MAY_IMPORT}
        if up:
            bad[f.name] = sorted(up)
    assert not bad, f"sim/ imports tic3_mav stages above missions: {bad}"


def test_only_the_flying_edge_of_tic3_mav_imports_sim() -> None:
    bad = []
    for f in sorted((ROOT / "tic3_mav").rglob("*.py")):
        rel = f.relative_to(ROOT / "tic3_mav").parts
        if rel[0] in ("fly", "commands"):
            continue
        if any(m == "sim" or m.startswith("sim.") for m in _imports(f)):
            bad.append("/".join(rel))
    assert not bad, f"tic3_mav modules outside fly/ and commands/ import sim: {bad}"
