"""Instruction counts (callgrind) of the controller's per-state path, per part, as the node runs it
in ``umvic_bench loop`` (state-triggered, realtime QoS: signals every 10th state), on states of a
closed loop recorded by the harness, serialised to the CDR bytes the simulator publishes.

    python cg_node.py --make-states states.npz [--experiment smoke] [--duration 2.6]
    valgrind --tool=callgrind --trace-children=yes --instr-atstart=no \\
        --callgrind-out-file=OUT.%p.cg python cg_node.py --states states.npz [--skip 4000] [--n 400]
    python parse_cg.py LOG OUT.<pid>.cg        (run.sh does the last two)

skip 4000 = settled (after the 2 s bring-up ramp), skip 200 = the ramp.
"""
import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))


def make_states(path, experiment, duration):
    import numpy as np

    from umvic_ros.experiments.config import load_experiment
    from umvic_ros.experiments.harness import run_harness
    from umvic_ros.runtime import topics as T

    exp = load_experiment(experiment).with_options(duration=duration)
    run = run_harness(exp).run
    js, ms, wr = run.joint_states(T.JOINT_STATES), run.joint_states(T.MOTOR_STATES), run.get(T.WRENCH)
    np.savez(path, t=js.stamp, q=js.position, dq=js.velocity, tau_s=js.effort, th=ms.position, dth=ms.velocity,
             tau_m=ms.effort, w=np.c_[wr.force, wr.torque], names=np.array(js.names), experiment=experiment)


def wrap(owner, name, label):
    import cgctl

    f = getattr(owner, name)
    run = cgctl.part(label)
    setattr(owner, name, lambda *a: run(f, *a))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--make-states")
    ap.add_argument("--experiment", default="smoke")
    ap.add_argument("--duration", type=float, default=2.6)
    ap.add_argument("--states")
    ap.add_argument("--skip", type=int, default=4000)
    ap.add_argument("--n", type=int, default=400)
    ap.add_argument("--step-only", action="store_true", help="only the step part (no inner parts)")
    ap.add_argument("--spring-torque", action="store_true",
                    help="motor_state_source: spring_torque (motor state from joint_states; motor_states ignored)")
    a = ap.parse_args()
    if a.make_states:
        return make_states(a.make_states, a.experiment, a.duration)
    import cgctl
    import numpy as np
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from umvic_ros.experiments.config import controller_parameters, load_experiment
    from umvic_ros.model import ArmModel
    from umvic_ros.nodes import msgs
    from umvic_ros.runtime import loop as RL
    from umvic_ros.runtime import topics as T

    S = dict(np.load(a.states))  # arrays in memory (an NpzFile reads the archive per access)
    names = [str(x) for x in S["names"]]
    exp = load_experiment(str(S["experiment"]))
    params = controller_parameters(exp)
    params.setdefault("loop", {}).update({"mode": "state_triggered", "qos": T.REALTIME})
    if a.spring_torque:
        params["motor_state_source"] = "spring_torque"
    model = ArmModel()
    lp = RL.ControlLoop.from_params(model, params, use_sim_time=True)
    from rclpy.serialization import serialize_message

    ns = [int(round(t * 1e9)) for t in S["t"]]
    N = min(a.skip + a.n, len(ns))
    jm, wm = msgs.fill_joint_state(JointState(), names), WrenchStamped()

    def js_bytes(k, p, v, e):
        msgs.set_stamp_ns(jm.header.stamp, ns[k])
        return serialize_message(msgs.set_joint_arrays(jm, S[p][k], S[v][k], S[e][k]))

    def wr_bytes(k):
        msgs.set_stamp_ns(wm.header.stamp, ns[k])
        return serialize_message(msgs.wrench_fill(wm, S["w"][k]))

    data = [(js_bytes(k, "th", "dth", "tau_m"), wr_bytes(k), js_bytes(k, "q", "dq", "tau_s")) for k in range(N)]
    rd = msgs.RawReader()
    cgctl.part("noop")
    if not a.step_only:
        wrap(msgs.RawReader, "joint_state", "RawReader.joint_state (x2)")
        wrap(msgs.RawReader, "wrench_stamped", "RawReader.wrench_stamped")
        wrap(RL.ControlLoop, "on_motor_state", "ControlLoop.on_motor_state")
        wrap(RL.ControlLoop, "on_wrench", "ControlLoop.on_wrench")
        wrap(RL.ControlLoop, "_assemble", "  _assemble (guards, MeasuredState)")
        wrap(RL.ControlLoop, "_consume_wrench", "  _consume_wrench (trigger)")
        if hasattr(RL, "pack_signals"):  # checkouts before telemetry.SignalPacker
            wrap(RL, "pack_signals", "  pack_signals")
        else:
            from umvic_ros.runtime.telemetry import SignalPacker
            wrap(SignalPacker, "pack", "  pack_signals")
        wrap(type(lp.limiter), "limit", "  TorqueLimiter.limit")
        wrap(type(lp.controller), "step", "  law.step")
        if hasattr(lp.controller, "applied"):
            wrap(type(lp.controller), "applied", "  law.applied (the command sent, to the law)")
        wrap(RL.ControlLoop, "prepare_next", "prepare_next")
        wrap(type(lp.spring_est), "update", "  SpringTorqueMotorEstimate.update")
        from umvic_ros.runtime.contact import ContactSensing
        from umvic_ros.runtime.inputs import InputSync
        from umvic_ros.runtime.telemetry import Telemetry

        wrap(InputSync, "joint_state", "  InputSync.joint_state (matching, guards)")
        wrap(ContactSensing, "from_state", "  ContactSensing.from_state (observer)")
        wrap(Telemetry, "step", "  Telemetry.step")
    step = cgctl.part("on_joint_state (= controller_compute_us: matching, _step)")
    pub = cgctl.part("publish refill (stamped JointState, Float64MultiArray CDR templates)")
    JS = msgs.CdrJointState(JointState, lp.joints)  # as nodes/outputs.py refills them
    F = msgs.CdrFloat64Array(Float64MultiArray, len(lp.joints))
    zeros = np.zeros(len(lp.joints))
    idx = lp.cmd_from_model

    def publish(o):
        if o is None or not o.publish:
            return
        JS.fill(o.stamp_ns, zeros if o.q is None else o.q[idx], zeros if o.dq is None else o.dq[idx], o.tau)
        F.fill(o.tau)

    for k in range(N):
        if k == a.skip:
            if not a.step_only:
                wrap(type(lp._reference()), "sample", "  reference sample (step, prepare_next)")
            cgctl.start()
        m, w, j = data[k]
        lp.on_motor_state(rd.joint_state(m), ns[k])
        lp.on_wrench(rd.wrench_stamped(w), ns[k])
        o = step(lp.on_joint_state, rd.joint_state(j), ns[k])
        pub(publish, o)
        if o is not None and o.publish:
            lp.prepare_next(o.stamp_ns)
    cgctl.stop()
    print("CGLABELS " + json.dumps({"labels": cgctl.labels(), "n": N - a.skip, "skip": a.skip,
                                    "counts": lp.counts}), flush=True)


if __name__ == "__main__":
    main()
