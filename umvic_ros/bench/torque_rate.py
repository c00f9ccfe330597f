"""``umvic_bench torque_rate``: how fast the law's torque changes in the shipped experiments.

    umvic_bench torque_rate [--experiment NAME ...] [--rate-max NM_PER_S] [--json FILE]

Runs each experiment in process (``experiments.harness.run_harness``: the same simulator,
ControlLoop and parameters as ``umvic_experiment``) and reports per joint, from the ``~/tau``
signal of every step (effort = the law's torque before scale, clamp and rate limit; position =
the command after them):

* ``law_step_max``: max |tau_law(k) - tau_law(k-1)| (Nm per control step) and the same as a
  rate (Nm/s, divided by the step's dt);
* ``law_rate_p999``: the 99.9th percentile of |d tau_law / dt| (Nm/s);
* ``cmd_rate_limited``: steps on which the command moved by the full ``torque_rate_max * dt``
  (the limit bound);
* ``rms_error_rad``: the run's RMS tracking error (metrics.json), to see what a binding limit
  costs.

``--rate-max`` runs the experiments with ``safety.torque_rate_max`` set to that value (the
shipped value otherwise). What the figures decided: docs/decisions/torque-rate-limit.md.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np


def rate_figures(stamp: np.ndarray, tau_law: np.ndarray, tau_cmd: np.ndarray, joints, rate_max: float) -> dict:
    """Per-joint figures of one run (module docstring) from the ``~/tau`` series.

    Args:
        stamp: (N,) s; tau_law, tau_cmd: (N, n) Nm in ``joints`` order; rate_max: Nm/s in force.
    Returns:
        {joint: {law_step_max_Nm, law_rate_max_Nm_s, law_rate_p999_Nm_s, cmd_rate_limited}}.
    """
    dt = np.diff(stamp)
    ok = dt > 0
    d_law = np.abs(np.diff(tau_law, axis=0))[ok]
    d_cmd = np.abs(np.diff(tau_cmd, axis=0))[ok]
    dt = dt[ok][:, None]
    out = {}
    for i, j in enumerate(joints):
        r = d_law[:, i] / dt[:, 0]
        out[j] = {
            "law_step_max_Nm": round(float(d_law[:, i].max(initial=0.0)), 4),
            "law_rate_max_Nm_s": round(float(r.max(initial=0.0)), 1),
            "law_rate_p999_Nm_s": round(float(np.percentile(r, 99.9)) if r.size else 0.0, 1),
            "cmd_rate_limited": int(np.count_nonzero(d_cmd[:, i] >= rate_max * dt[:, 0] * (1 - 1e-9))),
        }
    return out


def measure(names, rate_max: float | None = None) -> dict:
    """Run the experiments ``names`` in process and return {experiment: {joint: figures}} with
    ``rms_error_rad`` from each run's metrics; ``rate_max`` (Nm/s) overrides
    ``safety.torque_rate_max``. Raises what ``run_harness`` raises."""
    from umvic_ros.experiments.config import controller_parameters, load_experiment
    from umvic_ros.experiments.harness import run_harness
    from umvic_ros.model import ArmModel
    from umvic_ros.params.schema import PARAMS
    from umvic_ros.runtime import topics as T

    model = ArmModel()
    res = {}
    for name in names:
        over = {"safety": {"torque_rate_max": float(rate_max)}} if rate_max is not None else None
        exp = load_experiment(name)
        r = run_harness(exp, controller_overrides=over, model=model)
        tau = r.run.joint_states(T.SIG_TAU)
        shipped = (controller_parameters(exp).get("safety") or {}).get("torque_rate_max")
        in_force = rate_max if rate_max is not None else (
            shipped if shipped is not None else PARAMS["safety.torque_rate_max"].default)
        fig = rate_figures(tau.stamp, tau.effort, tau.position, tau.names, float(in_force))
        for j, f in fig.items():
            f["rms_error_rad"] = (r.metrics.get("joints", {}).get(j) or {}).get("rms_error_rad")
        res[name] = fig
    return res


def add_parser(sub) -> None:
    """Register ``umvic_bench torque_rate`` (module docstring)."""
    p = sub.add_parser("torque_rate", help="how fast the law's torque changes in the shipped experiments")
    p.add_argument("--experiment", action="append", help="experiment name (repeatable; default: all shipped)")
    p.add_argument("--rate-max", type=float, help="run with safety.torque_rate_max = this (Nm/s)")
    p.add_argument("--json", help="also write the figures to this file")

    def run(a) -> int:
        from umvic_ros.experiments.config import experiment_names

        names = a.experiment or [n for n in experiment_names() if n != "smoke"]
        res = measure(names, a.rate_max)
        for name, fig in res.items():
            for j, f in fig.items():
                print(f"{name:20s} {j:8s} step max {f['law_step_max_Nm']:8.4f} Nm  rate max "
                      f"{f['law_rate_max_Nm_s']:9.1f}  p99.9 {f['law_rate_p999_Nm_s']:8.1f} Nm/s  "
                      f"rate-limited steps {f['cmd_rate_limited']:6d}  rms {f['rms_error_rad']}", flush=True)
        if a.json:
            Path(a.json).write_text(json.dumps(res, indent=1))
        return 0

    p.set_defaults(func=run)


if __name__ == "__main__":
    from umvic_ros.bench.cli import main

    sys.exit(main(["torque_rate"] + sys.argv[1:]))
