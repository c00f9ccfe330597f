"""The controller node's outputs: the command and signal publishers and their messages, built
once and refilled every step: as CDR bytes refilled in place (``msgs.Cdr*`` templates: no
message setters, no conversion, no serialisation per message), else as messages.

    out = Outputs(node, loop, qos_opts, on_incompatible)   # lifecycle publishers of the node
    out.publish(step_output)                                # torque_command_stamped, torque_command, signals
    out.command(tau)                                        # torque_command only (unstamped)
    out.retry_unsent()                                      # lockstep: a stamped command no reader got
    out.entities                                            # what to destroy at cleanup

Layouts of the signals: ``runtime/topics.py``.
"""

from __future__ import annotations

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.qos_overriding_options import QoSOverridingOptions, QoSPolicyKind

from umvic_ros.nodes import msgs
from umvic_ros.runtime import topics as T
from umvic_ros.runtime.loop import Output


def qos_overriding() -> QoSOverridingOptions:
    """rclpy's QoS overrides for the command publishers and the state subscriptions:
    reliability, history, depth, durability, as parameters ``qos_overrides.<topic after
    remapping>.publisher.<policy>`` (``.subscription.`` for subscriptions); a depth below 1 is
    refused."""
    def check(qos) -> SetParametersResult:
        ok = qos.depth >= 1
        return SetParametersResult(successful=ok, reason="" if ok else "depth must be >= 1")

    return QoSOverridingOptions([QoSPolicyKind.RELIABILITY, QoSPolicyKind.HISTORY, QoSPolicyKind.DEPTH,
                                 QoSPolicyKind.DURABILITY], callback=check)


class Outputs:
    """Lifecycle publishers of ``torque_command``, ``torque_command_stamped`` (both taking the
    QoS overrides ``qos_opts``) and the ``~/`` signals, in the loop's QoS mode;
    ``on_incompatible(topic, side)`` makes the incompatible-QoS callback of each."""

    def __init__(self, node, loop, qos_opts, on_incompatible):
        """Create the publishers on ``node`` (a LifecycleNode) for ``loop`` (a ControlLoop)."""
        self.loop = loop
        mode = loop.qos_mode

        def pub(spec, overridable=False):
            kw = {"qos_overriding_options": qos_opts} if overridable else {}
            return node.create_lifecycle_publisher(
                msgs.msg_class(spec), spec.name, msgs.qos_profile(spec, mode),
                event_callbacks=PublisherEventCallbacks(incompatible_qos=on_incompatible(spec.name, "publisher")),
                **kw)

        self.pub_cmd = pub(T.TORQUE_COMMAND, True)
        self.pub_cmd_stamped = pub(T.TORQUE_COMMAND_STAMPED, True)
        self.pub_sig = {s.name[2:]: pub(s) for s in T.CONTROLLER_SIGNALS}
        self.entities = [self.pub_cmd, self.pub_cmd_stamped, *self.pub_sig.values()]
        self.JointState = msgs.msg_class(T.JOINT_STATE)
        self._zeros = np.zeros(len(loop.joints))
        self._msg_cmd = msgs.msg_class(T.FLOAT64_ARRAY)()
        self._joint_states: dict = {}  # key -> (names, CdrJointState or JointState message)
        self._gain_names: dict = {}
        self._unsent: bytes | None = None  # lockstep: the stamped command written while no reader matched
        try:
            self._cdr_cmd = msgs.CdrFloat64Array(msgs.msg_class(T.FLOAT64_ARRAY), len(loop.joints))
        except ValueError:  # not a plain CDR layout here: a message
            self._cdr_cmd = None

    def command(self, tau) -> None:
        """Publish ``tau`` (command order, Nm) on torque_command only."""
        if self._cdr_cmd is not None and len(tau) == self._cdr_cmd.data.size:
            self.pub_cmd.publish(self._cdr_cmd.fill(tau))
            return
        m = self._msg_cmd
        m.data = msgs.f64_array(tau)
        self.pub_cmd.publish(m)

    def publish(self, out: Output | None) -> None:
        """Publish one step's output: the stamped command first (the simulator steps on it),
        the command, then the signals; after the command, the loop prepares the next state's
        reference part (``ControlLoop.prepare_next``)."""
        if out is None:
            return
        if out.publish:
            if out.stamped:
                idx = self.loop.cmd_from_model
                data = self._joint_state(T.TORQUE_COMMAND_STAMPED.name, self.loop.joints, out.stamp_ns,
                                         self._zeros if out.q is None else out.q[idx],
                                         self._zeros if out.dq is None else out.dq[idx], out.tau)
                # lockstep (volatile, reliable): a command written while no reader has matched
                # reaches none, and the simulator would wait for it for ever; kept for retry_unsent
                unmatched = self.loop.qos_mode == T.LOCKSTEP and self.pub_cmd_stamped.get_subscription_count() == 0
                self.pub_cmd_stamped.publish(data)
                self._unsent = None
                if unmatched:
                    from rclpy.serialization import serialize_message

                    self._unsent = data if isinstance(data, bytes) else serialize_message(data)
            self.command(out.tau)
            self.loop.prepare_next(out.stamp_ns)  # the next state's reference part, while the sim steps
        if out.signals:
            self._signals(out)

    def retry_unsent(self) -> bool:
        """Lockstep: publish again the last stamped command if it was written while no reader
        had matched and one has now (counted: ``command.republished``). Returns whether it did."""
        if self._unsent is None or self.pub_cmd_stamped.get_subscription_count() == 0:
            return False
        data, self._unsent = self._unsent, None
        self.pub_cmd_stamped.publish(data)
        with self.loop.lock:
            self.loop.count("command.republished")
        return True

    def _joint_state(self, key: str, names, stamp_ns: int, p, v, e):
        """JointState ``key`` (one per topic, made again when its names change) with this stamp
        and these arrays: the CDR bytes of its template, else the refilled message."""
        m = self._joint_states.get(key)
        if m is None or m[0] != names:
            try:
                t = msgs.CdrJointState(self.JointState, names)
            except ValueError:  # not a plain CDR layout here: a message
                t = msgs.fill_joint_state(self.JointState(), names)
            m = self._joint_states[key] = (names, t)
        t = m[1]
        if isinstance(t, msgs.CdrJointState):
            return t.fill(stamp_ns, p, v, e)
        msgs.set_stamp_ns(t.header.stamp, stamp_ns)
        return msgs.set_joint_arrays(t, p, v, e)

    def _send(self, key: str, names, stamp_ns: int, p, v, e) -> None:
        self.pub_sig[key].publish(self._joint_state(key, names, stamp_ns, p, v, e))

    def _signals(self, out: Output) -> None:
        s, idx, names, st = out.signals, self.loop.cmd_from_model, self.loop.joints, out.stamp_ns
        for key in ("q_d", "theta_d", "tau_pss", "tau"):
            if key in s:
                p, v, e = s[key]
                self._send(key, names, st, p[idx], v[idx], e[idx])
        if "gains" in s:
            gn = self._gain_names.get(names)
            if gn is None:
                gn = self._gain_names[names] = [f"{j}/{g}" for g in T.GAIN_NAMES for j in names]
            self._send("gains", gn, st, *[np.concatenate([x[i][idx] for x in s["gains"]]) for i in range(3)])
        for key, labels in (("energy", T.ENERGY_NAMES), ("contact", T.CONTACT_NAMES), ("timing", T.TIMING_NAMES)):
            if key in s:
                z = np.zeros(len(labels))
                self._send(key, list(labels), st, s[key], z, z)


__all__ = ["Outputs", "qos_overriding"]
