#!/usr/bin/env python3
"""The mapping scenarios planned, flown and reported, beside QGroundControl's Survey: the figures of docs/mapping.md.

For each scenario: ``tic3 plan`` (the fleet's mapping plan, its missions' overlap measured from their photos and the
QGC Survey baseline of one vehicle alone), ``tic3 simulate`` (the missions flown on the mock autopilots; the flown
overlap from the photos the vehicles report, CAMERA_FEEDBACK) and ``tic3 report`` (overlap_map.png, coverage_map.png),
all through the real commands in a temporary folder. Prints one markdown table; ``--images DIR`` copies the maps
there as ``mapping_<scenario>_{plan,overlap,overlap_flown}.png``.

    python tools/mapping_compare.py                       # both scenarios, table only
    python tools/mapping_compare.py --images docs/img     # and the pictures docs/mapping.md shows
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tic3_mav.cli import main as tic3  # noqa: E402 - after the path set-up above

SCENARIOS = ("small_field_mapping", "mixed_fleet_mapping")


def run(scenario: str, work: Path, images: Path | None) -> dict[str, Any]:
    out = work / scenario
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()):
        rc_plan = tic3(["plan", str(ROOT / "missions" / f"{scenario}.toml"), "--out", str(out)])
        plan_s = time.perf_counter() - t0
        rc_sim = tic3(["simulate", str(out)])
        rc_rep = tic3(["report", str(out)])
    summary = json.loads((out / "summary.json").read_text())
    replay = json.loads((out / "replay.json").read_text())
    if images is not None:
        images.mkdir(parents=True, exist_ok=True)
        for src, dst in (("coverage_map.png", "plan"), ("overlap_map.png", "overlap"),
                         ("overlap_map_flown.png", "overlap_flown")):
            if (out / src).is_file():
                shutil.copy(out / src, images / f"mapping_{scenario}_{dst}.png")
    m = summary["mapping"]
    fm = replay.get("mapping") or {}
    items = {r["vehicle"]: r["mission_items"] for r in summary.get("vehicles", []) if "mission_items" in r}
    return {"scenario": scenario, "rc": (rc_plan, rc_sim, rc_rep), "plan_s": plan_s, "mapping": m, "flown": fm,
            "items": items, "checks": [c for c in replay.get("checks") or [] if not c["ok"]]}


def table(rows: list[dict[str, Any]]) -> str:
    head = ("| scenario | lanes | photos | at overlap (planned) | flown | flown − planned | min front / side | "
            "survey done | mission items | QGC alone: lanes, photos, time, at overlap |")
    lines = [head, "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        m, f = r["mapping"], r["flown"]
        o, b = m["overlap"], m.get("qgc_baseline") or {}
        fo = f.get("overlap") or {}
        flown = f"{100 * fo['fraction_at_overlap']:.2f} %" if fo.get("photos") else "no photos"
        diff = f"{f['difference_points']:+.2f}" if fo.get("photos") else "—"
        lanes = sum((v.get("lanes") or 0) for v in m["vehicles"].values())
        lines.append(
            f"| {r['scenario']} | {lanes} | {m['photos']} | {100 * o['fraction_at_overlap']:.2f} % | {flown} | "
            f"{diff} | "
            f"{o['min_front_overlap']:.3f} / {o['min_side_overlap']:.3f} | {m['survey_done_s'] / 60:.1f} min | "
            f"{', '.join(f'{k} {v}' for k, v in r['items'].items())} | {b.get('lanes')}, {b.get('photos')}, "
            f"{b.get('time_to_finish_s', 0) / 60:.1f} min, {100 * b.get('fraction_at_overlap', 0):.2f} % |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", type=Path, help="copy the maps into this folder")
    ap.add_argument("--scenario", action="append", choices=SCENARIOS, help="only this scenario (repeatable)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        rows = [run(s, Path(d), args.images) for s in (args.scenario or SCENARIOS)]
    print(table(rows))
    for r in rows:
        if r["checks"] or any(r["rc"]):
            print(f"{r['scenario']}: exit codes plan/simulate/report {r['rc']}; failed flown checks "
                  f"{[c['name'] for c in r['checks']]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
