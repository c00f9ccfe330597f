"""``umvic_bench loop``: the 2 kHz loop of two processes, measured end to end.

    umvic_bench loop --duration 10 --json loop.json [--domain 60] [--rt thread|process|none]
                     [--sim-cpu 0] [--controller-cpu 1] [--fifo 50] [--controller umvic]

Starts ``sea_arm_sim`` (``mode: realtime``, ``rate_hz`` 2000, world ``free``,
``command_source: stamped``, ``telemetry_file``) and ``umvic_controller`` (``loop.mode:
state_triggered``: one step per received state, ``loop.qos: realtime``: best-effort streams,
``use_sim_time`` false) as two processes, as ``ros2 run`` would, in ROS domain ``--domain``
with LOCALHOST discovery. The controller starts first; the measurement window opens
``--warmup`` s after the simulator received its first command and lasts ``--duration`` s; then
the simulator is stopped (SIGINT: it writes its per-step records,
``umvic_ros.sim.telemetry.StepTelemetry``) and the controller.

Real-time set-up (``--rt``): ``thread`` = the nodes' own parameters: the sim's loop, which
runs in its executor thread (the one that also receives the commands), SCHED_FIFO ``--fifo`` on
``--sim-cpu``, the controller's executor thread (where state-triggered steps run) SCHED_FIFO
``--controller-fifo`` on ``--controller-cpu``; ``process`` = additionally the whole process (so
every DDS thread too) is started with that policy and CPU, as ``chrt -f P taskset -c C ros2
run ...`` would (default); ``none`` = neither. ``--controller-fifo`` defaults to ``--fifo`` -
10 (at least 1). ``--keep-warm`` (default on): a SCHED_IDLE busy loop on each loop CPU during
the run (``keep_warm``; why: docs/decisions/keep-warm.md); ``--no-keep-warm`` to compare.

The simulator is the clock. Its loop has 2 kHz slots on absolute deadlines ``d_k`` (CLOCK_MONOTONIC);
step k starts at ``start_k`` >= ``d_k``, applies the latest command received, steps the physics
and publishes state k+1 (joint_states last). Figures, over the steps whose slot deadline lies
inside the window (all times from that one clock, in the simulator process):

* ``rate_hz``: steps per wall second, (steps - 1) / (start_last - start_first).
* ``period_us`` {p50, p99, max}: start_k - start_(k-1) over consecutive steps.
* ``missed_deadlines_pct``: 100 x missed / slots, slots = the deadlines from the window's first
  to its last step; a missed deadline is a slot in which no step started because the previous
  step (physics + publication) ended after that slot's deadline (skipped, not caught up).
* ``fresh_torque_pct``: 100 x the share of steps k whose applied torque was computed from state k,
  the state published immediately before (the ``header.stamp`` of ``torque_command_stamped``,
  the stamp of the state the controller used, equals state k's stamp).
* ``state_age_us`` {p50, p99}: start_k - (publish time of the state the applied torque was
  computed from), over the steps that applied a stamped command: how old the measurement behind
  the torque is when the plant gets it (>= 500 us for a stale torque).
* ``round_trip_us`` {p50, p99}: (first receipt at the sim of a command stamped with state j) -
  (time state j was handed to the joint_states publisher), over the states of the window that
  got an answer: DDS there and back plus the controller's three callbacks and its step.
* ``cpu_pct`` {sim, controller}: 100 x the change of utime + stime (``/proc/PID/stat``, all
  threads) over the window / the window's wall time (100 = one core busy).
* ``cpu_threads_pct``: the same per thread name (the node's main thread is named after its
  command; Fast DDS's threads ``dds.*``), where the CPU of a process goes.
* ``counts``: steps, slots, missed, fresh, stamped (steps that applied a stamped command),
  answered (states of the window with a command back), states, window_s (the window's wall
  length), stalls (gaps of more than 5 ms between two step starts), missed_in_stalls (the
  missed slots inside them) and stalls_in_wait (stalls in which the step itself took < 5 ms:
  the time went by while the loop waited for its next deadline).
* ``state_publish_us`` {p50, p99}: start_k -> state k+1 handed to the joint_states publisher
  (physics, sensors, the other two state topics): how much of the slot is left for the round
  trip.
* ``controller_compute_us`` {p50, p99}: the controller's own compute per state (its ControlLoop
  step with the law, from its exit line); ``law_step_us`` {p50, p99}: the law's step alone
  (``umvic_bench step``'s ``step_us`` of the same controller, measured in this invocation right
  after the window); ``controller_compute_over_step`` = their p50 ratio; ``machine_noise_us``
  (``bench.step.time_machine_noise``: a fixed amount of step-like work, this machine's tail).
* ``setup``: what was asked and what the nodes reported (their real-time set-up),
  ``loadavg`` (1, 5, 15 min) at the start and the end.

``--probe`` (instead of the loop): the cost of one message and of one wake-up on this
machine, the units the loop is made of. ``pipe_wakeup``: round trip of one byte between two
processes through pipes, on two CPUs and on one (``round_trip_us``; ``cpu_us_one_side``);
``message_objects`` / ``raw``: a publisher (CPU 0) sends ``PROBE_N`` 7-joint JointStates at
2 kHz, best effort, to a subscriber (CPU 1, EventsExecutor, empty callback, rclpy message
objects or raw CDR bytes): ``publish_us`` (the publish call), ``executor_thread_cpu_us_per_msg``
and ``process_cpu_us_per_msg`` at the subscriber.

The controller's own view (its ``~/timing`` and diagnostics: period, compute, state age) is not
used: the simulator's clock is the one that matters to the plant.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from umvic_ros.runtime import topics as T

SIM = "sea_arm_sim"
CONTROLLER = "umvic_controller"
RATE_HZ = 2000.0
#: a gap between two step starts longer than this is a stall (counts ``stalls``, ``missed_in_stalls``)
STALL_NS = 5_000_000
_FIRST = re.compile(r"sea_arm_sim: first command at step (\d+)")


# ------------------------------------------------------------------------------ figures
def _pcts(x: np.ndarray, keys=("p50", "p99")) -> dict:
    if x.size == 0:
        return {k: float("nan") for k in keys}
    out = {}
    for k in keys:
        out[k] = round(float(np.max(x) if k == "max" else np.percentile(x, float(k[1:]))), 1)
    return out


def loop_figures(tel: dict, t0_ns: int, t1_ns: int) -> dict:
    """The figures of the module docstring from ``StepTelemetry`` arrays (``tel``: deadline,
    start, end, cmd, pub, rx, period_ns) over the steps whose slot deadline is in [t0_ns, t1_ns)."""
    start, deadline = np.asarray(tel["start"]), np.asarray(tel["deadline"])
    cmd, pub, rx = np.asarray(tel["cmd"]), np.asarray(tel["pub"]), np.asarray(tel["rx"])
    period = int(tel["period_ns"])
    ks = np.flatnonzero((deadline >= t0_ns) & (deadline < t1_ns) & (start >= 0))
    if ks.size < 2:
        raise RuntimeError(f"only {ks.size} steps in the window: the simulator did not run")
    st = start[ks]
    slots = int(round((deadline[ks[-1]] - deadline[ks[0]]) / period)) + 1
    missed = slots - ks.size
    c = cmd[ks]
    stamped = c >= 0
    fresh = int(np.count_nonzero(c == ks))
    src = c[stamped]
    age = (st[stamped] - pub[src]) * 1e-3
    age = age[pub[src] >= 0]
    states = np.arange(ks[0], ks[-1] + 1)
    states = states[(states < pub.size) & (pub[np.minimum(states, pub.size - 1)] >= 0)]
    ok = rx[states] >= 0
    rt = (rx[states][ok] - pub[states][ok]) * 1e-3
    gaps = np.diff(st)
    stall = gaps > STALL_NS
    stall_slots = int(np.sum(np.round(gaps[stall] / period)) - np.count_nonzero(stall))
    end = np.asarray(tel["end"])[ks]
    in_wait = int(np.count_nonzero(stall & (end[:-1] >= 0) & (end[:-1] - st[:-1] < STALL_NS)))
    nxt = ks + 1  # state k+1 is published by step k
    pub_next = pub[np.minimum(nxt, pub.size - 1)]
    okp = (nxt < pub.size) & (pub_next >= 0)
    to_pub = (pub_next[okp] - st[okp]) * 1e-3
    return {
        "rate_hz": round(float((ks.size - 1) / ((st[-1] - st[0]) * 1e-9)), 1),
        "period_us": _pcts(np.diff(st) * 1e-3, ("p50", "p99", "max")),
        "missed_deadlines_pct": round(100.0 * missed / slots, 3),
        "state_age_us": _pcts(age),
        "fresh_torque_pct": round(100.0 * fresh / ks.size, 2),
        "round_trip_us": _pcts(rt),
        "counts": {"steps": int(ks.size), "slots": slots, "missed": int(missed), "fresh": fresh,
                   "stamped": int(np.count_nonzero(stamped)), "states": int(states.size),
                   "answered": int(np.count_nonzero(ok)), "window_s": round(float(t1_ns - t0_ns) * 1e-9, 4),
                   "stalls": int(np.count_nonzero(stall)), "missed_in_stalls": stall_slots,
                   "stalls_in_wait": in_wait},
        "state_publish_us": _pcts(to_pub),
    }


def cpu_ticks(pid: int) -> int | None:
    """utime + stime of a process (all its threads), in clock ticks."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2:].split()  # after "pid (comm) "
    return int(fields[11]) + int(fields[12])  # fields 14, 15 of proc(5)


def thread_ticks(pid: int) -> dict[str, int]:
    """utime + stime per thread name (``comm``; threads of one name summed), in clock ticks."""
    out: dict[str, int] = {}
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            text = (task / "stat").read_text()
        except OSError:
            continue
        name = text[text.index("(") + 1:text.rindex(")")]
        f = text[text.rindex(")") + 2:].split()
        out[name] = out.get(name, 0) + int(f[11]) + int(f[12])
    return out


def loadavg() -> list[float]:
    """The 1, 5 and 15 min load averages (/proc/loadavg)."""
    return [float(x) for x in Path("/proc/loadavg").read_text().split()[:3]]


# ------------------------------------------------------------------------------ the run
def _rt_preexec(policy_prio: int, cpu: int):
    def f():  # where not permitted the process runs without (the node reports its own set-up)
        os.setsid()  # Proc's start_new_session is replaced by this preexec
        try:
            if cpu >= 0:
                os.sched_setaffinity(0, {cpu})
            if policy_prio > 0:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(policy_prio))
        except OSError:
            pass
    return f


class RtProc:
    """``experiments.runner.Proc`` with an optional whole-process SCHED_FIFO / affinity."""

    def __new__(cls, name, cmd, log, env, prio: int, cpu: int):
        import subprocess

        from umvic_ros.experiments.runner import Proc

        if prio <= 0 and cpu < 0:
            return Proc(name, cmd, log, env)
        p = Proc.__new__(Proc)
        p.name, p.cmd, p.log = name, list(cmd), log
        p._fh = open(log, "wb")
        p.popen = subprocess.Popen(p.cmd, stdout=p._fh, stderr=subprocess.STDOUT, env=env,
                                   preexec_fn=_rt_preexec(prio, cpu))
        return p


def run(args) -> dict:
    """``umvic_bench loop`` (module docstring): start the two nodes, measure the window, stop
    them; returns the figures in the order of the module docstring.

    Raises:
        RunError: a node exited or sent no first command within ``--start-timeout``;
        RuntimeError: a node exited during the window, no telemetry file, or fewer than two
        steps in the window.
    """
    from umvic_ros.experiments.runner import Proc, node_command, ros_env, wait_for

    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="umvic_bench_loop_"))
    out.mkdir(parents=True, exist_ok=True)
    tel_file = out / "sim_telemetry.npz"
    tel_file.unlink(missing_ok=True)
    rt_thread = args.rt in ("thread", "process")
    fifo = args.fifo if args.rt != "none" else 0
    ctl_fifo = (args.controller_fifo if args.controller_fifo is not None else max(fifo - 10, 1)) if fifo else 0
    sim_cpu = args.sim_cpu if args.rt != "none" else -1
    ctl_cpu = args.controller_cpu if args.rt != "none" else -1
    ctl_params = {"controller": args.controller, "autostart": True,
                  "loop": {"mode": "state_triggered", "qos": T.REALTIME, "sync": args.sync,
                           "fifo_priority": ctl_fifo if rt_thread else 0, "cpu": ctl_cpu if rt_thread else -1}}
    if args.inputs == "spring_torque":  # th, th' from joint_states' effort: no motor_states subscription
        ctl_params["motor_state_source"] = "spring_torque"
    if args.signal_decimation is not None:
        ctl_params["loop"]["signal_decimation"] = args.signal_decimation
    for kv in args.controller_param or ():
        _set_dotted(ctl_params, kv)
    sim_params = {"world": args.world, "mode": T.REALTIME, "rate_hz": RATE_HZ, "duration": 0.0,
                  "truth_decimation": args.truth_decimation, "clock_decimation": args.clock_decimation,
                  "command_source": "stamped", "telemetry_file": str(tel_file), "spin_us": args.spin_us,
                  "fifo_priority": fifo if rt_thread else 0, "cpu": sim_cpu if rt_thread else -1,
                  "wall_duration": args.warmup + args.duration + args.start_timeout + 5.0}
    for kv in args.sim_param or ():
        _set_dotted(sim_params, kv)
    files = {}
    for node, params in ((CONTROLLER, ctl_params), (SIM, sim_params)):
        files[node] = out / f"{node}.yaml"
        files[node].write_text(yaml.safe_dump({node: {"ros__parameters": params}}, sort_keys=False))
    env = ros_env(args.domain)
    if args.profile:
        Path(args.profile).mkdir(parents=True, exist_ok=True)
    procs: dict[str, Proc] = {}
    whole = args.rt == "process"
    load0 = loadavg()
    warm = []
    try:
        if args.keep_warm:
            warm = [keep_warm(c) for c in sorted({sim_cpu, ctl_cpu}) if c >= 0]
        for node, script, module, cpu, prio in (
                (CONTROLLER, "umvic_controller", "umvic_ros.nodes.controller_node", ctl_cpu, ctl_fifo),
                (SIM, "sea_arm_sim", "umvic_ros.nodes.sim_node", sim_cpu, fifo)):
            e = dict(env)
            if args.profile:
                e["UMVIC_PROFILE"] = str(Path(args.profile) / "prof")
            procs[node] = RtProc(node, node_command(script, module) + ["--ros-args", "--params-file", str(files[node])],
                                  out / f"{node}.log", e, prio if whole else 0, cpu if whole else -1)
            if node == CONTROLLER:
                time.sleep(1.0)  # the controller's subscriptions exist before the sim publishes
        sim = procs[SIM]
        wait_for(lambda: _FIRST.search(sim.log.read_text(errors="replace")) is not None, args.start_timeout,
                  list(procs.values()), "the simulator's first command")
        time.sleep(args.warmup)
        c0 = {k: cpu_ticks(p.pid) for k, p in procs.items()}
        th0 = {k: thread_ticks(p.pid) for k, p in procs.items()}
        w0 = time.monotonic_ns()
        time.sleep(args.duration)
        w1 = time.monotonic_ns()
        c1 = {k: cpu_ticks(p.pid) for k, p in procs.items()}
        th1 = {k: thread_ticks(p.pid) for k, p in procs.items()}
        for name, p in procs.items():
            if p.poll() is not None:
                raise RuntimeError(f"{name} exited with {p.poll()} during the run:\n{p.tail()}")
        rc = sim.stop(timeout=10.0)
        if not tel_file.exists():
            raise RuntimeError(f"{SIM} (exit {rc}) wrote no telemetry {tel_file}:\n{sim.tail()}")
    finally:
        for p in reversed(list(procs.values())):
            p.stop(timeout=10.0)
        for w in warm:
            w.kill()
            w.wait()
    tel = dict(np.load(tel_file))
    fig = loop_figures(tel, w0, w1)
    fig.update(_law_step_figures(args, _node_reports(procs).get("controller_compute_us")))
    hz = os.sysconf("SC_CLK_TCK")
    wall = (w1 - w0) * 1e-9
    fig["cpu_pct"] = {("sim" if k == SIM else "controller"):
                      (round(100.0 * (c1[k] - c0[k]) / hz / wall, 1) if c0[k] is not None and c1[k] is not None
                       else float("nan")) for k in (SIM, CONTROLLER)}
    fig["cpu_threads_pct"] = {("sim" if k == SIM else "controller"):
                              {n: round(100.0 * (v - th0[k].get(n, 0)) / hz / wall, 1)
                               for n, v in sorted(th1[k].items()) if v - th0[k].get(n, 0) > 0}
                              for k in (SIM, CONTROLLER)}
    fig["setup"] = {"duration_s": args.duration, "warmup_s": args.warmup, "rt": args.rt, "fifo_priority": fifo, "controller_fifo_priority": ctl_fifo,
                    "sim_cpu": sim_cpu, "controller_cpu": ctl_cpu, "controller": args.controller,
                    "world": args.world, "sync": args.sync, "inputs": args.inputs, "spin_us": args.spin_us,
                    "signal_decimation": args.signal_decimation, "keep_warm": args.keep_warm, "clock_decimation": args.clock_decimation,
                    "truth_decimation": args.truth_decimation, "domain": args.domain,
                    "controller_params": args.controller_param or [], "sim_params": args.sim_param or [],
                    "rmw": os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp (default)"),
                    "loadavg_start": load0, "loadavg_end": loadavg(), "out": str(out),
                    "nodes": _node_reports(procs)}
    order = ("rate_hz", "period_us", "missed_deadlines_pct", "state_age_us", "fresh_torque_pct", "round_trip_us",
             "cpu_pct", "cpu_threads_pct", "state_publish_us", "controller_compute_us", "law_step_us",
             "controller_compute_over_step", "machine_noise_us", "counts", "setup")
    return {k: fig[k] for k in order}


# ------------------------------------------------------------------------------ --probe
PROBE_N = 6000  # messages per probe run (3 s at 2 kHz)


def _pingpong(same_cpu: bool, n: int = 5000) -> dict:
    """Round trip of one byte between two processes through pipes (a wake-up each way)."""
    r1, w1 = os.pipe()
    r2, w2 = os.pipe()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - child
        try:
            os.sched_setaffinity(0, {0 if same_cpu else 1})
            for _ in range(n):
                os.read(r1, 1)
                os.write(w2, b"x")
        finally:
            os._exit(0)
    old = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {0})
    time.sleep(0.2)
    c, t = time.process_time(), time.perf_counter()
    for _ in range(n):
        os.write(w1, b"x")
        os.read(r2, 1)
    w, c = time.perf_counter() - t, time.process_time() - c
    os.waitpid(pid, 0)
    os.sched_setaffinity(0, old)
    for fd in (r1, w1, r2, w2):
        os.close(fd)
    return {"round_trip_us": round(w / n * 1e6, 1), "cpu_us_one_side": round(c / n * 1e6, 1)}


def probe(args) -> dict:
    """``--probe``: what one message and one wake-up cost on this machine (module docstring)."""
    import subprocess

    from umvic_ros.experiments.runner import ros_env

    env = ros_env(args.domain)
    out: dict = {"pipe_wakeup": {"two_cpus": _pingpong(False), "one_cpu": _pingpong(True)}}
    for raw in (False, True):
        cmd = [sys.executable, "-m", "umvic_ros.nodes.probe"]
        sub = subprocess.Popen(cmd + ["sub", str(int(raw)), "1", str(PROBE_N)], env=env, stdout=subprocess.PIPE, text=True)
        time.sleep(0.5)
        pub = subprocess.run(cmd + ["pub", "0", "0", str(PROBE_N)], env=env, stdout=subprocess.PIPE, text=True,
                             timeout=120)
        s_out, _ = sub.communicate(timeout=120)
        key = "raw" if raw else "message_objects"
        out[key] = {**json.loads(pub.stdout.strip().splitlines()[-1]), **json.loads(s_out.strip().splitlines()[-1])}
    out["setup"] = {"messages": PROBE_N, "rate_hz": RATE_HZ, "publisher_cpu": 0, "subscriber_cpu": 1,
                    "qos": "best effort, keep last 1", "rmw": os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp (default)"),
                    "loadavg": loadavg()}
    return out


def keep_warm(cpu: int):
    """A busy loop on ``cpu`` at SCHED_IDLE (it runs only when nothing else wants that CPU, so it
    takes no time from any other process), so that the CPU never idles between two steps (why:
    docs/decisions/keep-warm.md). Returns the Popen of the loop (kill it when done); where
    SCHED_IDLE or the affinity is not permitted the child exits at once. A robot PC gets the
    same from ``idle=poll`` or the ``haltpoll`` cpuidle governor on its control cores."""
    import subprocess

    def pre():
        try:
            os.sched_setaffinity(0, {cpu})
            os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
        except OSError:  # not permitted: no busy loop at normal priority
            os._exit(0)

    return subprocess.Popen([sys.executable, "-c", "while True: pass"], preexec_fn=pre)


def _set_dotted(params: dict, kv: str) -> None:
    """``a.b=VALUE`` (VALUE as YAML) into a nested parameter mapping."""
    key, _, text = kv.partition("=")
    d = params
    parts = key.split(".")
    for part in parts[:-1]:
        d = d.setdefault(part, {})
    d[parts[-1]] = yaml.safe_load(text)


def _node_reports(procs) -> dict:
    """What each node said about its real-time set-up (their final log lines)."""
    out = {}
    for name, p in procs.items():
        try:
            text = p.log.read_text(errors="replace")
        except OSError:
            continue
        m = re.findall(r"(?:sea_arm_sim|umvic_controller): realtime (.*)", text)
        if m:
            out[name] = m[-1]
        m = re.findall(r"umvic_controller: loop (\{.*\})", text)
        if m:  # the controller's own step statistics (last 4000 steps), ms -> us
            d = json.loads(m[-1])
            out["controller_compute_us"] = {k: round(float(d[f"compute_ms_{k}"]) * 1e3, 1) for k in ("p50", "p99")
                                            if f"compute_ms_{k}" in d}
    return out


def _law_step_figures(args, compute: dict | None) -> dict:
    """In the same invocation, after the loop: the law's own step (``bench.step``, the loop's
    controller on a replay of the simulator's closed loop) and the machine's timing tail, and
    ``controller_compute_over_step`` = the node's compute p50 (its ControlLoop step with the law)
    / the law's ``step_us`` p50."""
    from umvic_ros.bench.step import default_params, record_closed_loop, time_controller, time_machine_noise
    from umvic_ros.model import ArmModel

    model = ArmModel()
    params = default_params()
    replay = record_closed_loop(model, params, 2000)
    law = time_controller(args.controller, model, params, replay)["step_us"]
    noise = time_machine_noise(len(replay))
    ratio = compute["p50"] / law["p50"] if compute and compute.get("p50") else float("nan")
    return {"controller_compute_us": compute, "law_step_us": {k: round(law[k], 1) for k in ("p50", "p99")},
            "controller_compute_over_step": round(ratio, 2),
            "machine_noise_us": {k: round(noise[k], 1) for k in ("work_us", "p50", "p99")}}


def add_parser(sub) -> None:
    """Add the ``loop`` subcommand to the ``umvic_bench`` subparsers ``sub``."""
    p = sub.add_parser("loop", help="the 2 kHz two-process loop measured end to end (bench/loop.py)")
    p.add_argument("--duration", type=float, default=10.0, help="measured wall seconds")
    p.add_argument("--warmup", type=float, default=1.0, help="s after the first command before the window")
    p.add_argument("--json", help="also write the figures to this file")
    p.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", 60)),
                   help="ROS_DOMAIN_ID (LOCALHOST discovery); default $ROS_DOMAIN_ID or 60")
    p.add_argument("--rt", choices=("thread", "process", "none"), default="process",
                   help="real-time set-up (module docstring)")
    p.add_argument("--fifo", type=int, default=50, help="SCHED_FIFO priority of the simulator (0: none)")
    p.add_argument("--controller-fifo", type=int, default=None,
                   help="SCHED_FIFO priority of the controller (default: --fifo - 10)")
    p.add_argument("--sim-cpu", type=int, default=0)
    p.add_argument("--controller-cpu", type=int, default=1)
    p.add_argument("--controller", default="umvic")
    p.add_argument("--world", default="free")
    p.add_argument("--sync", choices=("exact", "latest"), default="exact", help="controller loop.sync")
    p.add_argument("--inputs", choices=("motor_states", "spring_torque"), default="motor_states",
                   help="controller motor_state_source: spring_torque subscribes joint_states and wrench only")
    p.add_argument("--spin-us", type=float, default=0.0, help="sim spin_us (0: sleep to the deadline)")
    p.add_argument("--signal-decimation", type=int, default=None,
                   help="controller loop.signal_decimation (default: the node's)")
    p.add_argument("--clock-decimation", type=int, default=20, help="sim clock_decimation")
    p.add_argument("--truth-decimation", type=int, default=0, help="sim truth_decimation (0: none)")
    p.add_argument("--start-timeout", type=float, default=60.0, help="s to wait for the first command")
    p.add_argument("--controller-param", action="append", metavar="KEY=VALUE",
                   help="extra controller parameter (dotted key, YAML value; repeatable)")
    p.add_argument("--sim-param", action="append", metavar="KEY=VALUE", help="extra simulator parameter")
    p.add_argument("--keep-warm", action=argparse.BooleanOptionalAction, default=True,
                   help="a SCHED_IDLE busy loop on each loop CPU for the run (keep_warm; --no-keep-warm: none)")
    p.add_argument("--profile", help="cProfile both nodes (every thread) into this directory (slows them)")
    p.add_argument("--out", help="directory for parameters, logs, telemetry (default: a new temp dir)")

    p.add_argument("--probe", action="store_true",
                   help="instead of the loop: what one DDS message and one wake-up cost here (module docstring)")
    p.set_defaults(func=lambda a: print_json(probe(a) if a.probe else run(a), a.json))


def print_json(res: dict, path: str | None) -> int:
    """Print the figures; also write them to ``path`` (its directory created)."""
    text = json.dumps(res, indent=1)
    print(text)
    if path:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    from umvic_ros.bench.cli import main as _main

    sys.exit(_main(["loop"] + sys.argv[1:]))
