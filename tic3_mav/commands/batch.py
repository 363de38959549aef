"""``tic3 batch STUDY.toml --out DIR``: run a study's cases (plan, + simulate when asked) on Dask.

Writes one folder per case under DIR/cases/ (atomically), DIR/results.csv and DIR/results.parquet (one row
per case), DIR/study.toml and DIR/study.json. Exit 0 when every case is ok, 1 when a case failed, timed out
or broke a hard constraint (all recorded; the study goes on), 2 on a bad study file or options, 130 on
Ctrl-C (finished cases stay; ``--resume`` runs the rest).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from tic3_mav.commands import add_output_flags
from tic3_mav.errors import ScenarioError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "batch", help="run a study: many plan (+ simulate) cases over scenarios and swept options, on Dask",
        description="Expand a study file (scenarios x axes of 'tic3 plan' / 'tic3 simulate' options, as a product "
        "or seeded random draws) into cases, run each on a Dask worker (a local cluster, or a running one), and "
        "write DIR/cases/<case>/, DIR/results.csv and DIR/results.parquet. See docs/batch.md.")
    p.add_argument("study", help="study file (TOML, see docs/batch.md)")
    p.add_argument("--out", "-o", required=True, metavar="DIR", help="study folder to write")
    p.add_argument("--scheduler", default="local", metavar="local|tcp://HOST:PORT",
                   help="'local' (default): a Dask LocalCluster with one worker per core; or the address of a "
                   "running Dask scheduler (its workers need tic3-mav installed)")
    p.add_argument("--workers", type=int, metavar="N", help="with --scheduler local: N workers (default: one per core)")
    p.add_argument("--resume", action="store_true",
                   help="continue the study in DIR: run only the cases it has not finished")
    p.add_argument("--retry-failed", action="store_true",
                   help="with --resume: also run the cases that failed or timed out again")
    p.add_argument("--dry-run", action="store_true", help="list the cases and their commands; run nothing")
    add_output_flags(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tic3_mav.batch import expand_cases, load_study, run_study

    study = load_study(args.study)
    out = Path(args.out)
    if args.retry_failed and not args.resume:
        raise ScenarioError(["--retry-failed only makes sense with --resume"])
    if args.dry_run:
        for c in expand_cases(study):
            sim = "" if c.simulate_argv is None else f" && tic3 simulate DIR {' '.join(c.simulate_argv)}"
            print(f"{c.number:4d} {c.folder_name}: tic3 plan {c.scenario} --out DIR {' '.join(c.plan_argv)}{sim}")
        return 0
    try:
        result = run_study(study, out, scheduler=args.scheduler, workers=args.workers, resume=args.resume,
                           retry_failed=args.retry_failed, quiet=args.quiet or args.json, tty=sys.stderr.isatty())
    except KeyboardInterrupt:
        print(f"tic3 batch: interrupted; the finished cases are in {out} (continue with: tic3 batch {args.study} "
              f"--out {out} --resume)", file=sys.stderr)
        return 130
    ok = result.counts.get("ok", 0) == result.total
    if args.json:
        print(json.dumps({"ok": ok, "study": study.name, "out": str(out), "cases": result.total,
                          "skipped": result.skipped, "counts": result.counts, "workers": result.workers,
                          "wall_s": result.wall_s, "results": [str(out / "results.csv"),
                                                               str(out / "results.parquet")]}, indent=2))
    elif not args.quiet:
        tally = ", ".join(f"{v} {k}" for k, v in sorted(result.counts.items()))
        skipped = f" ({result.skipped} finished before)" if result.skipped else ""
        print(f"{study.name}: {result.total} cases{skipped}: {tally}; {result.wall_s:,.1f} s wall")
        for r in result.rows:
            if r["status"] != "ok":
                print(f"  case {r['case']} {r['status']} ({r['folder']}): {r['error'] or r['failed_checks']}")
        print(f"wrote {out / 'results.csv'}, {out / 'results.parquet'} and {len(result.rows)} case folders "
              f"under {out / 'cases'}/")
    return 0 if ok else 1
