"""`make demo`: a pHRI experiment end to end, through DDS, recorded and plotted.

    python -m umvic_ros.demo --out out/demo [--duration S] [--experiment NAME]

Runs ``config/experiments/phri_slow.yaml`` with ``umvic_experiment`` (the ``sea_arm_sim`` and
``umvic_controller`` nodes as separate processes, the recorder beside them, lockstep so the run
is deterministic): the arm homes to where a simulated person stands, tracks a slow sinusoid,
the person pushes the forearm, the contact trigger drops the e1/w1 stiffness and restores it
afterwards. Writes ``OUT/bag`` (rosbag2, MCAP), ``OUT/metrics.json`` and ``OUT/figures/*.png``
and prints where they are with a few of the numbers. A previous demo in OUT is replaced.
"""

from __future__ import annotations

import argparse
import sys

#: the default covers the first push (5-7 s) and the restore ramp of the gains after it
DEMO_DURATION_S = 11.5


def summary(metrics: dict) -> list[str]:
    """A few lines of the run's numbers from its metrics.json content: RMS tracking error
    (mrad) and peak law torque / limit (Nm) per joint, trigger events, the energy tank (floor
    steps, minimum, delivered PSS power), command chatter and largest step, messages recorded
    and lost."""
    lines = []
    joints = metrics.get("joints") or {}
    rms = ", ".join(f"{j.split('_', 1)[-1]} {1e3 * v['rms_error_rad']:.2f}" for j, v in joints.items()
                    if v.get("rms_error_rad") is not None)
    lines.append(f"tracking rms error [mrad]: {rms}")
    peak = ", ".join(f"{j.split('_', 1)[-1]} {v['max_abs_torque_cmd_Nm']:.1f}/{v['tau_max_Nm']:.0f}"
                     for j, v in joints.items() if v.get("max_abs_torque_cmd_Nm") is not None)
    lines.append(f"peak law torque / limit [Nm]: {peak}")
    en = metrics.get("energy") or {}
    lines.append(f"contact trigger events: {metrics.get('trigger_events')}, tank: floor steps "
                 f"{en.get('floor_steps')}, min E_psi {en.get('E_psi_min_J')} J, PSS power delivered "
                 f"{en.get('pss_delivered_frac')}; command chatter max {metrics.get('torque_chatter_max_Nm')} Nm, "
                 f"largest step {metrics.get('max_command_step_Nm')} Nm")
    lost = {k: v for k, v in (metrics.get("messages_lost") or {}).items() if v}
    rec = metrics.get("messages_recorded") or {}
    lines.append(f"messages recorded: {sum(rec.values())} on {sum(1 for v in rec.values() if v)} topics, "
                 f"lost: {sum(lost.values()) if lost else 0}" + (f" {lost}" if lost else ""))
    return lines


def main(argv: list[str] | None = None) -> int:
    """Run the demo (module docstring); prints progress, the summary and the outputs.

    Returns:
        0 on success, 1 when the run failed, 2 for an invalid experiment.
    """
    ap = argparse.ArgumentParser(prog="umvic_ros.demo", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="out/demo")
    ap.add_argument("--experiment", default="phri_slow")
    ap.add_argument("--duration", type=float, default=DEMO_DURATION_S, help="sim time (s)")
    ap.add_argument("--domain-id", type=int, default=None)
    args = ap.parse_args(argv)

    from umvic_ros.experiments.cli import default_domain_id, print_outputs
    from umvic_ros.experiments.config import ExperimentError, load_experiment
    from umvic_ros.experiments.runner import RunError, run_experiment

    try:
        exp = load_experiment(args.experiment).with_options(duration=args.duration)
    except ExperimentError as e:
        print(f"demo: {e}", file=sys.stderr)
        return 2
    domain = args.domain_id if args.domain_id is not None else default_domain_id()
    print(f"demo: {exp.name}: {exp.description}")
    try:
        res = run_experiment(exp, args.out, domain_id=domain, force=True)
    except RunError as e:
        print(f"demo: the run failed: {e}", file=sys.stderr)
        return 1
    m = res.metrics
    print(f"demo: done in {res.wall_time_s:.0f} s wall for {exp.duration:g} s of sim time "
          f"({m.get('sim_steps')} lockstep steps)")
    for line in summary(m):
        print(f"  {line}")
    print_outputs(res)
    print(f"  re-plot: umvic_plot {res.bag} --out {res.out / 'figures'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
