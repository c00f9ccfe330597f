"""``umvic_bench``: benchmarks that print figures (console script, setup.py).

    umvic_bench step --json FILE [--n-steps N]     per-controller step time (bench/step.py)

Subcommands are modules with ``add_parser(subparsers)`` listed in ``SUBCOMMANDS``; ``loop`` and
``lockstep`` (the node loop and the two-process lockstep) are added there by their owners.
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: subcommand modules, each with ``add_parser(subparsers)`` setting ``func(args) -> exit code``
SUBCOMMANDS = (
    "umvic_ros.bench.step",
    "umvic_ros.bench.loop",
    "umvic_ros.bench.lockstep",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="umvic_bench", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name in SUBCOMMANDS:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as e:  # not written yet
            if e.name != name:
                raise
            continue
        mod.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
