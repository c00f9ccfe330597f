"""``umvic_experiment EXPERIMENT --out DIR [--controller NAME] [--mode lockstep|realtime]
[--duration S] [--record-profile full|lean]``: run config/experiments/EXPERIMENT.yaml through
DDS (sim and controller as separate processes), record DIR/bag/, write DIR/metrics.json and
DIR/figures/*.png; while it runs, a line every few seconds with sim time, real-time factor and
ETA."""

from __future__ import annotations

import argparse
import os
import sys

from umvic_ros.bags.recording import PROFILES
from umvic_ros.experiments.config import ExperimentError, load_experiment
from umvic_ros.runtime.topics import MODES


def default_domain_id() -> int:
    """ROS_DOMAIN_ID from the environment, else one of 50-79 chosen by process id."""
    env = os.environ.get("ROS_DOMAIN_ID")
    if env and env.isdigit():
        return int(env)
    return 50 + os.getpid() % 30


def parser() -> argparse.ArgumentParser:
    """The command line of ``umvic_experiment``."""
    ap = argparse.ArgumentParser(prog="umvic_experiment", description=__doc__)
    ap.add_argument("experiment", help="name in config/experiments (or a path to a .yaml)")
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--controller", help="controller name (overrides the experiment file)")
    ap.add_argument("--mode", choices=MODES, help="lockstep (deterministic) or realtime (wall-clock 2 kHz)")
    ap.add_argument("--duration", type=float, help="sim time (s), overrides the experiment file")
    ap.add_argument("--seed", type=int, help="simulator noise seed")
    ap.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: env, else 50-79)")
    ap.add_argument("--record-profile", choices=sorted(PROFILES), default="full",
                    help="what the recorder records: full (every topic, every step) or lean (for long runs: "
                         + PROFILES["lean"].doc + ")")
    ap.add_argument("--no-figures", action="store_true", help="skip the figures")
    ap.add_argument("--force", action="store_true", help="replace a previous run in --out")
    return ap


def main(argv: list[str] | None = None) -> int:
    """The ``umvic_experiment`` console script: load the experiment, apply the options, run it
    (``runner.run_experiment``), print the outputs.

    Returns:
        0 on success, 1 when the run failed, 2 for an invalid experiment or domain id (0-232).
    """
    args = parser().parse_args(argv)
    from umvic_ros.experiments.runner import RunError, run_experiment

    try:
        exp = load_experiment(args.experiment).with_options(
            controller=args.controller, mode=args.mode, duration=args.duration, seed=args.seed)
    except ExperimentError as e:
        print(f"umvic_experiment: {e}", file=sys.stderr)
        return 2
    domain = args.domain_id if args.domain_id is not None else default_domain_id()
    if not 0 <= domain <= 232:
        print(f"umvic_experiment: --domain-id {domain} must be in 0..232", file=sys.stderr)
        return 2
    try:
        res = run_experiment(exp, args.out, domain_id=domain, figures=not args.no_figures, force=args.force,
                             record_profile=args.record_profile)
    except RunError as e:
        print(f"umvic_experiment: {exp.name} failed: {e}", file=sys.stderr)
        return 1
    m = res.metrics
    print(f"umvic_experiment: {exp.name} done in {res.wall_time_s:.1f} s wall "
          f"({m.get('sim_steps')} steps, {m.get('sim_steps_per_wall_s')} steps/s)")
    print_outputs(res)
    return 0


def print_outputs(res) -> None:
    """Print where a run's bag, metrics and figures are."""
    print(f"  bag:     {res.bag}")
    print(f"  metrics: {res.metrics_path}")
    for name, path in res.figures.items():
        print(f"  figure:  {path if path else name + ' (skipped: topics not in the bag)'}")


if __name__ == "__main__":
    raise SystemExit(main())
