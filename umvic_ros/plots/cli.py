"""``umvic_plot BAG --out DIR``: the paper-style figures of a recorded run (headless).
``umvic_plot --compare RUN_A RUN_B ... --out DIR``: runs overlaid (Fig. 7 style).

``--format png|pdf|svg``; ``--topic KEY=/recorded/name`` (repeatable) reads a bag recorded
under other topic names, e.g. with ``ros2 bag record`` on a robot:
``--topic joint_states=/robot/joint_states``."""

from __future__ import annotations

import argparse
import sys

from umvic_ros.bags.run import Run, parse_topic_map
from umvic_ros.plots.compare import COMPARE_FIGURES, plot_compare
from umvic_ros.plots.figures import FIGURES, FORMATS, plot_run


def parser() -> argparse.ArgumentParser:
    """The command line of ``umvic_plot``."""
    ap = argparse.ArgumentParser(prog="umvic_plot", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bag", nargs="?", help="rosbag2 directory (umvic_experiment's DIR/bag, the recorder's, "
                                           "or ros2 bag record's)")
    ap.add_argument("--compare", nargs="+", metavar="RUN",
                    help="overlay these runs (run directories or bags; two or more)")
    ap.add_argument("--out", required=True, help="directory for the figure files")
    ap.add_argument("--format", choices=FORMATS, default="png", help="file format (default png)")
    ap.add_argument("--topic", action="append", default=[], metavar="KEY=/NAME",
                    help="a topic recorded under another name (keys: joint_states, q_d, torque_command_stamped, "
                         "gains, ...: the topic names without ~/ or /)")
    ap.add_argument("--only", nargs="+", choices=list(FIGURES) + list(COMPARE_FIGURES),
                    help="draw only these figures")
    ap.add_argument("--labels", nargs="+", help="with --compare: a legend label per run")
    ap.add_argument("--joints", nargs="+", help="with --compare: joints to draw (e.g. s1 e1 w1; default all)")
    return ap


def main(argv: list[str] | None = None) -> int:
    """The ``umvic_plot`` console script: draw the figures, print each file path (or why it was
    skipped). Returns 0, or 2 for bad arguments, a bag that cannot be read or an unknown name."""
    ap = parser()
    args = ap.parse_args(argv)
    if (args.bag is None) == (args.compare is None):
        ap.print_usage(sys.stderr)
        print("umvic_plot: give either BAG or --compare RUN_A RUN_B ...", file=sys.stderr)
        return 2
    known = COMPARE_FIGURES if args.compare else FIGURES
    wrong = [x for x in args.only or () if x not in known]
    if wrong:
        print(f"umvic_plot: figures {wrong} are not drawn {'with' if args.compare else 'without'} --compare; "
              f"these are: {list(known)}", file=sys.stderr)
        return 2
    if (args.labels or args.joints) and not args.compare:
        print("umvic_plot: --labels and --joints go with --compare", file=sys.stderr)
        return 2
    try:
        topics = parse_topic_map(args.topic)
        if args.compare:
            result = plot_compare(args.compare, args.out, labels=args.labels, joints=args.joints, names=args.only,
                                  fmt=args.format, topics=topics)
        else:
            result = plot_run(Run(args.bag, topics=topics, rebase=True), args.out, args.only, fmt=args.format)
    except (FileNotFoundError, ValueError) as exc:
        print(f"umvic_plot: {exc}", file=sys.stderr)
        return 2
    for name, path in result.items():
        print(f"{name}: {path if path else 'skipped (topics not in the bag)'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
