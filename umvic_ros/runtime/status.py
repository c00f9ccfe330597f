"""What the controller node says about itself: the start-up summary, why no step runs, the
safe-behaviour transitions. ROS-free: the node logs what these return at the level they give.

    summary(loop, robot)                    # INFO at configure: robot, joints, mode, what a step needs
    waits_for(cfg)                          # "joint_states, motor_states and wrench with identical stamps"
    watch = StallWatch()
    watch.check(loop, received, now_s)      # a WARN text at most every period s, or None
    for level, text in transition_lines(loop, seen):   # RUN -> HOLD -> TERMINAL, with the reason
        ...

Levels are the strings ``info``, ``warn``, ``error``.
"""

from __future__ import annotations

import json
import re
from typing import Mapping

import numpy as np

from umvic_ros.runtime.safety import HOLD, RUN, START, TERMINAL

INFO, WARN, ERROR = "info", "warn", "error"
#: s between two WARNs of the stall watch, and before the first one after an activation
STALL_WARN_PERIOD = 5.0
STALL_GRACE = 2.0
#: the input topics, as the node counts them
INPUTS = ("joint_states", "motor_states", "wrench")


def inputs_used(cfg) -> tuple[str, ...]:
    """The input topics (of ``INPUTS``) the loop reads with ``cfg``: joint_states always;
    motor_states with ``motor_state_source: motor_states``; the wrench when a step waits for it
    (``loop.require_wrench``) or the contact trigger acts on it (``trigger.wrench_source: topic``
    with trigger joints). The node subscribes to these only: on a robot that publishes spring
    torques, with the observer as the trigger's source, that is joint_states alone."""
    trig = cfg.trigger
    wrench = cfg.loop.require_wrench or (trig.enabled and bool(trig.joints) and trig.wrench_source == "topic")
    return tuple(k for k, use in zip(INPUTS, (True, cfg.motor_state_source == "motor_states", wrench)) if use)


def waits_for(cfg) -> str:
    """What one state-triggered step needs (``loop.sync``, ``motor_state_source``,
    ``loop.require_wrench``), or what the timer mode steps with, as text."""
    lp = cfg.loop
    ms = cfg.motor_state_source == "motor_states"
    if lp.mode == "timer":
        need = "the latest joint_states" + (" and motor_states" if ms else "")
        return f"{need}, every 1/{lp.rate_hz:g} s (timer)"
    if lp.sync == "exact":
        topics = ["joint_states"] + (["motor_states"] if ms else []) + (["wrench"] if lp.require_wrench else [])
        if len(topics) == 1:
            return "each joint_states"
        return f"{', '.join(topics[:-1])} and {topics[-1]} with identical stamps (loop.sync: exact)"
    return "each joint_states" + (" (with the latest motor_states)" if ms else "") + " (loop.sync: latest)"


def summary(loop, robot: str) -> str:
    """The start-up line: robot (``robot``: where the description came from), joints, controller,
    loop mode, sync, QoS, the motor-state source, the input topics it reads and what a step waits
    for."""
    cfg = loop.cfg
    lp = cfg.loop
    src = "motor_states" if cfg.motor_state_source == "motor_states" else \
        "th = q + effort / K from joint_states (motor_state_source: spring_torque)"
    extra = []
    if cfg.shadow:
        extra.append("SHADOW: computes and publishes the signals, commands nothing")
    if cfg.torque_scale != 1.0:
        extra.append(f"torque_scale {cfg.torque_scale:g}")
    return (f"robot: {robot}; joints {list(loop.joints)}; controller {cfg.controller}; loop.mode {lp.mode}, "
            f"sync {lp.sync}, qos {loop.qos_mode}; motor state from {src}; terminal_action "
            f"{cfg.safety.terminal_action}, torque_rate_max {cfg.safety.torque_rate_max:g} Nm/s"
            + "".join(f"; {e}" for e in extra) + f"; reads {', '.join(inputs_used(cfg))}"
            + f"; a step waits for {waits_for(cfg)}")


_BAND = re.compile(r"^(.*) gains: K_PJ of (\S+) = (\S+) outside the paper's sufficient band (\(\d+\))")


def config_notes(warnings) -> list[str]:
    """The loader's warnings (``Config.warnings``) for the log: the K_PJ-outside-the-band notes
    of one gain set in one line, the others as they are."""
    groups: dict[tuple[str, str], list[str]] = {}
    out = []
    for w in warnings:
        m = _BAND.match(w)
        if m:
            groups.setdefault((m[1], m[4]), []).append(f"{m[2]} {m[3]}")
        else:
            out.append(w)
    return [f"{label} gains: K_PJ outside the paper's sufficient band {eq} for {', '.join(js)} (sufficient, not "
            "necessary: accepted)" for (label, eq), js in groups.items()] + out


def _hint(error: str, cfg) -> str:
    if "effort non-finite" in error and cfg.motor_state_source == "spring_torque":
        return (" (motor_state_source: spring_torque takes th from the effort, which must be the spring "
                "torque K (th - q); ros2_control's joint_state_broadcaster writes NaN for a joint without an "
                "effort state interface: map one with map_interface_to_joint_state.effort)")
    if "missing from" in error:
        return " (check the `joints` parameter against the driver's joint names)"
    return ""


def _stamp(ns) -> str:
    return "none" if ns is None else f"{ns // 1_000_000_000}.{ns % 1_000_000_000:09d} s"


def no_step_reason(loop, received: Mapping[str, int]) -> str:
    """Why the loop does not step although ``received`` (messages per input topic) arrive: the
    sync rule it waits on, with the latest stamps, or the input it lacks."""
    cfg = loop.cfg
    lp = cfg.loop
    inp = loop.inputs
    counts = loop.counts
    rep = counts.get("joint_states.stamp_repeated", 0) + counts.get("joint_states.stamp_backwards", 0)
    if rep and inp.js is not None and inp.js_consumed:
        return (f"{rep} joint_states dropped for a repeated or earlier stamp: the driver must stamp every "
                "message anew (header.stamp)")
    use_ms = cfg.motor_state_source == "motor_states"
    if use_ms and not received.get("motor_states"):
        return ("no motor_states received (motor_state_source: motor_states); a driver that publishes no motor "
                "angle: motor_state_source: spring_torque (th from the joint_states effort)")
    if lp.mode == "state_triggered" and lp.sync == "exact":
        js = inp.js["stamp"] if inp.js else None
        if lp.require_wrench and not received.get("wrench"):
            return ("no wrench received and loop.require_wrench: true (loop.sync: exact waits for it); without a "
                    "wrench topic: loop.require_wrench: false")
        ms = inp.ms["stamp"] if (use_ms and inp.ms) else None
        wr = inp.wr["stamp"] if (lp.require_wrench and inp.wr) else None
        stamps = [f"joint_states {_stamp(js)}"] + ([f"motor_states {_stamp(ms)}"] if use_ms else []) + \
            ([f"wrench {_stamp(wr)}"] if lp.require_wrench else [])
        topics = ", ".join(x.split(" ")[0] for x in stamps)
        return (f"loop.sync: exact waits for {topics} with identical stamps, and they differ (latest: "
                f"{', '.join(stamps)}): a driver that stamps its topics separately needs loop.sync: latest")
    return "the inputs are not complete (" + ", ".join(f"{k} {received.get(k, 0)}" for k in INPUTS) + ")"


class StallWatch:
    """Says, at most every ``period`` s, why inputs arrive and no step runs, or why the steps
    that run are all refused (the loop never leaves START), or that nothing arrives."""

    def __init__(self, period: float = STALL_WARN_PERIOD, grace: float = STALL_GRACE):
        """Args: period: s between two messages; grace: s after the first check (an
        activation) before the first."""
        self.period, self.grace = period, grace
        self.reset()

    def reset(self) -> None:
        """Forget the last check (a new activation)."""
        self._last: tuple[int, int] | None = None
        self._started: float | None = None
        self._warned_at: float | None = None

    def check(self, loop, received: Mapping[str, int], now_s: float, js_topic: str = "joint_states") -> str | None:
        """Compare with the previous call: ``received`` (messages per input topic since start,
        ``INPUTS``) and the loop's steps at ``now_s`` (s, any monotonic clock). Returns the WARN
        text when due, else None. ``js_topic``: the resolved joint_states name, for the message."""
        n_js = int(received.get("joint_states", 0))
        cur = (n_js, loop.steps)
        prev, self._last = self._last, cur
        if prev is None:
            self._started = now_s
            return None
        text = None
        if loop.state == START:
            if n_js == prev[0]:
                if n_js == 0:
                    text = (f"nothing received on {js_topic} yet (remap it to the driver's topic: "
                            f"-r joint_states:=/your/joint_states)")
            elif loop.steps == prev[1]:
                text = f"{js_topic} arrives ({n_js} so far) but no step runs: {no_step_reason(loop, received)}"
            elif loop.last_error:
                text = (f"{js_topic} arrives but every state is refused, the law has not started: {loop.last_error}"
                        + _hint(loop.last_error, loop.cfg))
        elif n_js > prev[0] and loop.steps == prev[1] and loop.cfg.loop.mode == "state_triggered":
            text = f"{js_topic} arrives but no step runs: {no_step_reason(loop, received)}"
        if text is None or now_s - self._started < self.grace:
            return None
        if self._warned_at is not None and now_s - self._warned_at < self.period:
            return None
        self._warned_at = now_s
        return text


def _describe(loop, tr) -> tuple[str, str]:
    cfg = loop.cfg
    at = f" at t = {tr.t:.3f} s" if tr.t is not None else ""
    reason = tr.reason or loop.last_error
    if reason == "stale":
        reason = f"no fresh joint_states for {loop.stale_timeout():.3f} s (stale)"
    reason = reason + _hint(reason, cfg) if reason else "no reason recorded"
    if tr.new == RUN and tr.old == START:
        q = loop.last_valid.q if loop.last_valid is not None else None
        pose = f" q = {np.round(q[loop.cmd_from_model], 3).tolist()}" if q is not None else ""
        return INFO, f"RUN{at}: the law started from the measured pose{pose} (gains ramping in)"
    if tr.new == RUN:
        return WARN, (f"RUN{at}: recovered from {tr.old.upper()} after {cfg.safety.recovery_samples} valid samples; "
                      "the law restarted from the measured pose (gains ramping in)")
    if tr.new == HOLD:
        return WARN, (f"HOLD{at}: {reason}; commanding g(q_last) for at most safety.hold_time "
                      f"{cfg.safety.hold_time:g} s")
    if tr.new == TERMINAL:
        act = ("publishing zero torque (rate limited)" if cfg.safety.terminal_action == "zero"
               else "publishing nothing (the driver's own command timeout takes over)")
        return ERROR, f"TERMINAL{at} after {tr.old.upper()}: {reason}; terminal_action {cfg.safety.terminal_action}: {act}"
    return INFO, f"{tr.old.upper()} -> {tr.new.upper()}{at}"


def transition_lines(loop, seen: int) -> tuple[list[tuple[str, str]], int]:
    """The safety transitions after the first ``seen`` (``SafetyStates.transition_count``) as
    (level, text) lines, and the new count to pass next time. Transitions older than the kept
    record are summarised in one WARN line."""
    sf = loop.safety
    total = sf.transition_count
    new = total - seen
    if new <= 0:
        return [], total
    kept = list(sf.transitions)[-new:] if new <= len(sf.transitions) else list(sf.transitions)
    lines = []
    if new > len(kept):
        lines.append((WARN, f"{new - len(kept)} safety transitions not shown (more than {len(kept)} since the last "
                            "report)"))
    lines += [_describe(loop, tr) for tr in kept]
    return lines, total


#: diagnostic_msgs/DiagnosticStatus levels
DIAG_OK, DIAG_WARN, DIAG_ERROR = b"\x00", b"\x01", b"\x02"


def diagnostic_parts(loop, lifecycle: str, loop_extra: Mapping, inputs_extra: Mapping) -> list[tuple]:
    """The /diagnostics statuses as (part, level, message, key-values): ``loop``, ``trigger``,
    ``inputs`` of ``loop.diagnostics()`` plus the given extras, the ``loop`` part at level WARN
    in HOLD and ERROR in TERMINAL with the safety state as its message; before configure
    (``loop`` None) one ``loop`` part with the lifecycle state."""
    if loop is None:
        return [("loop", DIAG_OK, lifecycle, {"lifecycle": lifecycle, **loop_extra})]
    d = loop.diagnostics()
    d["loop"].update(loop_extra)
    d["inputs"].update(inputs_extra)
    out = []
    for part, kv in d.items():
        state = kv.get("state", "") if part == "loop" else ""
        level = {HOLD: DIAG_WARN, TERMINAL: DIAG_ERROR}.get(state, DIAG_OK)
        out.append((part, level, state, kv))
    return out



def incompatible_qos(topic: str, side: str, policy: str, count: int, qos_mode: str) -> str:
    """The WARN for a peer whose QoS does not match this node's ``side`` (``publisher`` |
    ``subscription``) on ``topic`` (resolved), ``policy`` the last incompatible policy."""
    peer = "subscriber" if side == "publisher" else "publisher"
    fix = ("a reliable subscriber needs loop.qos: ros2_control (or lockstep)" if side == "publisher"
           else "the state subscriptions are best effort outside lockstep")
    return (f"{topic}: a {peer} with an incompatible QoS ({policy}; {count} so far) gets nothing from this node: "
            f"loop.qos {qos_mode}; {fix}, or qos_overrides.{topic}.{side}.reliability")


def exit_line(loop, received: Mapping[str, int]) -> str:
    """The node's last line: ``loop {json}`` of the loop's diagnostics when it stepped (what
    ``umvic_bench loop`` reads), else why not."""
    if loop is None:
        return "exit: not configured"
    if not loop.steps:
        return f"exit: no step ran (messages received: {dict(received)})"
    return f"loop {json.dumps(loop.diagnostics()['loop'], sort_keys=True)}"


__all__ = ["DIAG_ERROR", "DIAG_OK", "DIAG_WARN", "ERROR", "INFO", "INPUTS", "inputs_used", "STALL_WARN_PERIOD", "StallWatch", "WARN",
           "config_notes", "diagnostic_parts", "exit_line", "incompatible_qos", "no_step_reason", "summary", "transition_lines",
           "waits_for"]
