"""``umvic_report --out DIR [--read] [--duration S] [--workers N] [--jobs KEY ...]``: run the
paper's section VI experiments with the in-process harness (or read finished runs in DIR/runs
with ``--read``) and write DIR/report.md (umvic_ros/report/build.py)."""

from __future__ import annotations

import argparse
import sys


def parser() -> argparse.ArgumentParser:
    """The command line of ``umvic_report``."""
    ap = argparse.ArgumentParser(prog="umvic_report", description=__doc__)
    ap.add_argument("--out", required=True, help="output directory (report.md, claims.json, runs/)")
    ap.add_argument("--read", action="store_true", help="do not run: read the finished runs in OUT/runs")
    ap.add_argument("--duration", type=float, default=None, help="override every run's duration (s): a reduced set")
    ap.add_argument("--workers", type=int, default=2, help="parallel harness processes (default 2)")
    ap.add_argument("--jobs", nargs="*", default=None, help="only these job keys (robustness.py naming)")
    ap.add_argument("--no-figures", action="store_true", help="skip the figures")
    ap.add_argument("--no-diagnostics", action="store_true", help="skip the diagnostic runs")
    return ap


def main(argv: list[str] | None = None) -> int:
    """The ``umvic_report`` console script: build the report, print one line per claim (id,
    verdict, claim) and where report.md is. Returns 0, or 1 when a run of the set failed."""
    args = parser().parse_args(argv)
    from umvic_ros.report.build import build

    cmd = "umvic_report " + " ".join(sys.argv[1:] if argv is None else argv)
    res = build(args.out, run=not args.read, jobs=args.jobs, duration=args.duration, workers=args.workers,
                figures=not args.no_figures, diagnostics=not args.no_diagnostics, command=cmd.strip())
    for r in res["rows"]:
        print(f"  {r['id']:13s} {r['verdict']:14s} {r['claim']}")
    print(f"umvic_report: {res['report']} ({res['meta']['jobs']} runs, wall {res['wall_time_s']:.1f} s)")
    failed = res["meta"].get("failed") or {}
    for k, e in failed.items():
        print(f"  FAILED {k}: {e}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
