"""``umvic_bench``: benchmarks that print figures (console script, setup.py).

    umvic_bench step --json FILE [--n-steps N]     per-controller step time (bench/step.py)
    umvic_bench sim [--seconds S] [--json FILE]    ROS-free simulator steps per second
                                                   (umvic_ros.sim.bench; MuJoCo needed)
    umvic_bench loop --duration S --json FILE      the 2 kHz realtime loop of sea_arm_sim and
                                                   umvic_controller, end to end (bench/loop.py)
    umvic_bench lockstep [--duration S] --json FILE  lockstep steps per second through DDS and
                                                   in process (bench/lockstep.py)
    umvic_bench torque_rate [--rate-max R]         how fast the law's torque changes in the
                                                   shipped experiments (bench/torque_rate.py)
    umvic_bench stiffness --json FILE              static link stiffness per joint and at the hand,
                                                   measured in the simulator beside the formula,
                                                   nominal and contact gain sets (bench/stiffness.py)

Subcommands are modules with ``add_parser(subparsers)`` listed in ``SUBCOMMANDS``.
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
    "umvic_ros.bench.torque_rate",
    "umvic_ros.bench.stiffness",
)


def _add_sim_parser(sub) -> None:
    """``umvic_bench sim``: umvic_ros.sim.bench, imported only when run (no MuJoCo on a robot PC)."""
    p = sub.add_parser("sim", help="ROS-free simulator steps per second (umvic_ros.sim.bench)")
    p.add_argument("--seconds", type=float, default=4.0, help="simulated seconds per case")
    p.add_argument("--json", help="also write the figures to this file")
    p.add_argument("--case", action="append", help="run only this case (repeatable; see python -m umvic_ros.sim.bench -h)")
    p.add_argument("--repeat", type=int, help="run the cases this many times (median printed)")

    def run(a):
        from umvic_ros.sim.bench import main as sim_bench_main

        argv = ["--seconds", str(a.seconds)] + (["--json", a.json] if a.json else [])
        argv += [x for c in a.case or () for x in ("--case", c)] + (["--repeat", str(a.repeat)] if a.repeat else [])
        return sim_bench_main(argv)

    p.set_defaults(func=run)


def build_parser() -> argparse.ArgumentParser:
    """The ``umvic_bench`` parser: ``sim`` and the ``SUBCOMMANDS`` (a listed module that is
    missing is left out; an import error inside one is raised)."""
    parser = argparse.ArgumentParser(prog="umvic_bench", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    _add_sim_parser(sub)
    for name in SUBCOMMANDS:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as e:  # a subcommand module that is not there is skipped
            if e.name != name:
                raise
            continue
        mod.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """The ``umvic_bench`` console script: run the subcommand; returns its exit code."""
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
