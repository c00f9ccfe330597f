"""Instruction counts (callgrind) of experiments/harness.py's stepping loop, per part (--parts),
and of the physics alone (mj_step(m, d, substeps) per control step) in the same process:
``./run.sh NAME CHECKOUT cg_harness.py [--experiment smoke] [--duration 0.5] [--parts]``.
The loop alone is instrumented: the harness's first perf_counter call starts it, the second stops it."""
import argparse, json, os, sys, time as _time
HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import cgctl  # noqa


def wrap_attr(owner, name, label):
    f = getattr(owner, name, None)
    if f is None:
        print("NO", owner, name, file=sys.stderr)
        return None
    run = cgctl.part(label)

    def w(*a, **k):
        if k:
            return run(lambda: f(*a, **k))
        return run(f, *a)
    setattr(owner, name, w)
    return f


class _Clock:
    def __init__(self, cbs):
        self.n = 0
        self.cb = cbs

    def perf_counter(self):
        i = self.n
        self.n += 1
        if i < 2:
            self.cb[i]()
        return _time.perf_counter()

    def __getattr__(self, k):
        return getattr(_time, k)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--experiment", default="smoke")
    ap.add_argument("--duration", type=float, default=0.5)
    ap.add_argument("--parts", action="store_true")
    a = ap.parse_args()
    import mujoco
    import numpy as np
    from umvic_ros.experiments import harness as H
    from umvic_ros.experiments.config import load_experiment
    from umvic_ros.model import ArmModel
    from umvic_ros.sim import SeaArmSim
    from umvic_ros.sim import lockstep as LS
    from umvic_ros.runtime import loop as RL
    from umvic_ros.runtime.loop import ControlLoop

    exp = load_experiment(a.experiment).with_options(duration=a.duration)
    model = ArmModel()
    cgctl.part("noop")
    if a.parts:
        wrap_attr(SeaArmSim, "sensors", "sim.sensors")
        wrap_attr(SeaArmSim, "step", "sim.step (incl. mj_step, events update)")
        wrap_attr(mujoco, "mj_step", "  mj_step (physics)")
        wrap_attr(SeaArmSim, "events", "sim.events")
        wrap_attr(SeaArmSim, "truth", "sim.truth")
        wrap_attr(SeaArmSim, "truth_into", "sim.truth_into")
        wrap_attr(LS, "truth_vector", "truth_vector")
        for nm in ("state", "apply", "events", "truth"):
            wrap_attr(LS.SimCycle, nm, f"SimCycle.{nm}")
        if hasattr(H, "_Rec"):
            wrap_attr(H._Rec, "add", "_Rec.add (all recorders)")
        for nm in ("on_motor_state", "on_wrench", "on_joint_state", "prepare_next"):
            wrap_attr(ControlLoop, nm, f"ControlLoop.{nm}")
        for nm in ("_step", "_assemble", "_consume_wrench"):
            wrap_attr(ControlLoop, nm, f"  ControlLoop.{nm}")
        if hasattr(RL, "pack_signals"):  # checkouts before telemetry.SignalPacker
            wrap_attr(RL, "pack_signals", "  pack_signals")
        else:
            from umvic_ros.runtime.telemetry import SignalPacker
            wrap_attr(SignalPacker, "pack", "  pack_signals")
        from umvic_ros.runtime.safety import TorqueLimiter
        wrap_attr(TorqueLimiter, "limit", "  TorqueLimiter.limit")
        from umvic_ros.control.umvic.law import UmvicController
        wrap_attr(UmvicController, "step", "  law.step")
        wrap_attr(UmvicController, "prepare", "  law.prepare")
        from umvic_ros.control.trigger import ContactTrigger
        wrap_attr(ContactTrigger, "update", "  trigger.update")
        wrap_attr(np, "concatenate", "np.concatenate")
    H.time = _Clock([cgctl.start, cgctl.stop])
    res = H.run_harness(exp, model=model)
    n = int(res.metrics["sim_steps"])
    sim = SeaArmSim(world=exp.world, seed=exp.seed, control_dt=5e-4, model=model)
    sim.reset()
    phys = cgctl.part("PHYSICS only: mj_step(m, d, substeps)")
    tau = np.array(sim.sensors().tau_s)
    cgctl.start()
    for _ in range(n):
        phys(mujoco.mj_step, sim.m, sim.d, sim.substeps)
    cgctl.stop()
    print("CGLABELS " + json.dumps({"labels": cgctl.labels(), "n": n, "skip": 0, "experiment": exp.name,
                                    "duration": a.duration, "loop_wall_s": res.loop_wall_s,
                                    "counts": res.metrics["diagnostics"]["harness"]["counts"]}), flush=True)


if __name__ == "__main__":
    main()
