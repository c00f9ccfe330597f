"""``umvic_plot BAG --out DIR``: the paper-style figures of a recorded run (PNG, headless)."""

from __future__ import annotations

import argparse
import sys

from umvic_ros.plots.figures import FIGURES, plot_run


def main(argv: list[str] | None = None) -> int:
    """The ``umvic_plot`` console script: draw the figures, print each PNG path (or why it was
    skipped). Returns 0, or 2 when the bag cannot be read or a figure name is unknown."""
    ap = argparse.ArgumentParser(prog="umvic_plot", description=__doc__)
    ap.add_argument("bag", help="rosbag2 directory written by umvic_experiment / the recorder")
    ap.add_argument("--out", required=True, help="directory for the PNG files")
    ap.add_argument("--only", nargs="+", choices=list(FIGURES), help="draw only these figures")
    args = ap.parse_args(argv)
    try:
        result = plot_run(args.bag, args.out, args.only)
    except (FileNotFoundError, ValueError) as exc:
        print(f"umvic_plot: {exc}", file=sys.stderr)
        return 2
    for name, path in result.items():
        print(f"{name}: {path if path else 'skipped (topics not in the bag)'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
