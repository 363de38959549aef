#!/usr/bin/env python3
"""Measure tic3 batch: the paper scenario x seeds x work budgets, three ways, and compare the rows.

    nice -n 10 python tools/bench_batch.py [--seeds 20] [--work 5 10] [--out /tmp/bench_batch]

1. ``--scheduler local --workers 1``  (one case after another: the sequential run)
2. ``--scheduler local``              (a LocalCluster, one worker per core)
3. ``--scheduler tcp://127.0.0.1:P``  (``dask scheduler`` + 2 ``dask worker --nthreads 1`` on loopback)

Prints a Markdown table (wall time, speed-up, machine load) and whether the three runs' rows are identical
on every column but the wall clocks (tic3_mav.batch.WALL_COLUMNS); writes OUT/bench.json. Results go in
docs/batch.md with the machine and its load stated.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from tic3_mav.batch import WALL_COLUMNS  # noqa: E402
from tic3_mav.batch.loopback import LoopbackCluster  # noqa: E402


def _code_state() -> str:
    """The checkout's commit and uncommitted changes: the cases import tic3_mav from it while they run, so a
    rebase during the benchmark would compare different code (checked after every run)."""
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True).stdout.strip()
    diff = subprocess.run(["git", "diff", "HEAD", "--", "tic3_mav", "sim"], cwd=REPO, capture_output=True,
                          text=True).stdout
    return f"{head} {hashlib.sha256(diff.encode()).hexdigest()[:12]}"


def _rows(out: Path) -> list[dict[str, str]]:
    with open(out / "results.csv", newline="") as f:
        return list(csv.DictReader(f))


def _run(name: str, study: Path, out: Path, extra: list[str]) -> dict:
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    cmd = [sys.executable, "-m", "tic3_mav.cli", "batch", str(study), "--out", str(out), "--json", *extra]
    p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    doc = json.loads(p.stdout) if p.stdout.strip().startswith("{") else {}
    rows = _rows(out) if (out / "results.csv").is_file() else []
    case_walls = [float(r["case_wall_s"]) for r in rows if r.get("case_wall_s")]
    res = {"name": name, "args": extra, "exit": p.returncode, "wall_s": wall, "load_before": load0,
           "load_after": os.getloadavg(), "counts": doc.get("counts"), "workers": doc.get("workers"),
           "cases": len(rows), "case_wall_mean_s": sum(case_walls) / len(case_walls) if case_walls else None,
           "case_wall_sum_s": sum(case_walls)}
    print(f"{name}: exit {p.returncode}, {wall:,.0f} s, {res['counts']}, load {load0[0]:.1f} -> "
          f"{res['load_after'][0]:.1f}", flush=True)
    if p.returncode not in (0, 1):
        print(p.stderr[-3000:], file=sys.stderr)
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--work", type=float, nargs="+", default=[5.0, 10.0])
    ap.add_argument("--out", type=Path, default=Path("/tmp/bench_batch"))
    ap.add_argument("--skip-sequential", action="store_true")
    args = ap.parse_args()
    out: Path = args.out
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    study = out / "study.toml"
    works = ", ".join(f"{w:g}" for w in args.work)
    study.write_text(f'name = "paper_{args.seeds}_seeds"\nscenarios = ["{REPO / "missions" / "tic3_paper.toml"}"]\n'
                     f'case_timeout_s = 900\n[plan]\nno-mcap = true\n[axes]\n'
                     f'plan.seed = [{", ".join(str(s) for s in range(args.seeds))}]\nplan.work = [{works}]\n')
    code = _code_state()
    runs = []
    runs.append(_run("local (LocalCluster, 1 worker per core)", study, out / "local", []))
    with LoopbackCluster(out / "dask", 2) as cluster:
        runs.append(_run("tcp (dask scheduler + 2 dask workers, loopback)", study, out / "tcp",
                         ["--scheduler", cluster.address]))
    if not args.skip_sequential:
        runs.append(_run("sequential (local, --workers 1)", study, out / "sequential", ["--workers", "1"]))
    if _code_state() != code:
        print("WARNING: the code changed during the benchmark (a rebase?): the rows compare different code",
              file=sys.stderr)
    base = [{k: v for k, v in r.items() if k not in WALL_COLUMNS} for r in _rows(out / "local")]
    same = {}
    for name in ("tcp", "sequential"):
        if (out / name / "results.csv").is_file():
            other = [{k: v for k, v in r.items() if k not in WALL_COLUMNS} for r in _rows(out / name)]
            same[name] = {"identical_rows": sum(a == b for a, b in zip(base, other, strict=False)),
                          "rows": len(other), "all_identical": base == other}
    cov: dict[str, list[float]] = {}
    for r in _rows(out / "local"):
        if r["coverage_planned"]:
            cov.setdefault(r["plan.work"], []).append(float(r["coverage_planned"]))
    seq = next((r for r in runs if r["name"].startswith("sequential")), None)
    print("\n| run | workers | cases | wall (s) | speed-up vs sequential | sum of case walls (s) "
          "| load 1-min before → after |")
    print("|---|---|---|---|---|---|---|")
    for r in runs:
        sp = f"{seq['wall_s'] / r['wall_s']:.2f}x" if seq else "n/a"
        print(f"| {r['name']} | {r['workers']} | {r['cases']} | {r['wall_s']:,.0f} | {sp} | "
              f"{r['case_wall_sum_s']:,.0f} | {r['load_before'][0]:.1f} → {r['load_after'][0]:.1f} |")
    print()
    for name, s in same.items():
        print(f"{name} vs local: {s['identical_rows']} of {s['rows']} rows identical (all columns but the wall clocks)")
    for w, xs in sorted(cov.items(), key=lambda kv: float(kv[0])):
        print(f"work {w} s: coverage min {100 * min(xs):.2f} % mean {100 * sum(xs) / len(xs):.2f} % "
              f"max {100 * max(xs):.2f} % over {len(xs)} seeds")
    doc = {"code": code, "code_changed": _code_state() != code,
           "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version()},
           "runs": runs, "same_rows": same, "coverage_by_work": cov}
    (out / "bench.json").write_text(json.dumps(doc, indent=1))
    print(f"\nwrote {out / 'bench.json'}")
    return 0 if all(s["all_identical"] for s in same.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
