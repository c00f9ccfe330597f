"""Soak benchmark (NOT a CI test): lockstep with injected faults through the real nodes and
the recorder for minutes, reporting memory growth and lost bag messages.

    python -m umvic_ros.bench.soak --minutes 10 --json soak.json [--out DIR] [--domain 80]
           [--faults FILE] [--world free] [--seed 0] [--sample-s 5]

Processes (started as the experiment runner starts them, umvic_ros.experiments.runner): the
recorder (``python -m umvic_ros.nodes.recorder``, every topic of ``topics.ALL_TOPICS``), the
controller (config/umvic.yaml, ``use_sim_time``) and the simulator in lockstep with the fault
spec ``SOAK_FAULTS`` (or ``--faults``; format: umvic_ros.sim.faults) and ``wall_duration`` =
``--minutes``: the simulator stops stepping after that much wall time but stays up (its
reliable writers keep repairing), the soak waits until the recorder has every state message
the simulator counted and the controller's topics are quiet, then stops controller, recorder,
simulator in that order.

Figures (stdout and ``--json``):

* ``rss_mb``: per process, RSS (VmRSS of /proc/PID/status) sampled every ``--sample-s`` s:
  first sample after the warm-up (``--warmup-s``, default 60 s of stepping), last, max, growth
  (last - first after warm-up) and the least-squares slope in MB per minute after warm-up;
  ``samples`` has the whole series.
* ``messages``: per topic, published (the simulator's own count for its topics; for the
  controller's topics the highest DDS sequence number the recorder saw), recorded (the bag's
  metadata), lost = published - recorded. ``lost_total`` over the topics with a publisher count.
* ``sim``: steps, sim time, steps per wall second, the fault counts; the controller's last
  /diagnostics (safety counters) from the bag.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from umvic_ros.runtime import topics as T

SOAK_FAULTS = """\
# umvic_ros.sim.faults format; random faults from 5 s of sim time (after the bring-up)
seed: 0
command_timeout: 0.2
random:
  start: 5.0
  dropout: {rate: 0.5, duration: [0.0005, 0.02]}
  wrench_spike: {rate: 1.0, duration: [0.0005, 0.005], force: 300.0}
  command_drop: {rate: 0.5, duration: [0.0005, 0.005]}
  command_delay: {rate: 0.2, duration: [0.01, 0.05], steps: [1, 4]}
  noise_burst: {rate: 0.5, duration: [0.01, 0.1], std: {q: 0.002, dq: 0.05, tau_s: 0.5, force: 2.0}}
  nan: {rate: 0.5, duration: [0.0005, 0.002]}
"""

CONTROLLER = "umvic_controller"
SIM = "sea_arm_sim"
_COUNTS = re.compile(r"sea_arm_sim: counts (\{.*\})")
_DONE = re.compile(r"sea_arm_sim: (\d+) steps, sim time ([0-9.]+) s, ([0-9.]+) steps per wall second")


def rss_mb(pid: int) -> float | None:
    """Resident set size (VmRSS of /proc/PID/status) in MB; None when it cannot be read."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def summarise_rss(samples: list[tuple[float, float]], warmup: float) -> dict:
    """The ``rss_mb`` figures of one process (module docstring) from ``samples`` of (s since
    stepping began, MB); growth and slope over the samples at ``warmup`` s and later (all
    samples when fewer than two are). {} without samples."""
    if not samples:
        return {}
    t = np.array([s[0] for s in samples])
    m = np.array([s[1] for s in samples])
    after = t >= warmup
    if after.sum() < 2:
        after = np.ones_like(t, dtype=bool)
    ta, ma = t[after], m[after]
    slope = float(np.polyfit(ta / 60.0, ma, 1)[0]) if ta.size >= 2 and np.ptp(ta) > 0 else 0.0
    return {"first_mb": round(float(m[0]), 2), "after_warmup_mb": round(float(ma[0]), 2),
            "last_mb": round(float(m[-1]), 2), "max_mb": round(float(m.max()), 2),
            "growth_after_warmup_mb": round(float(ma[-1] - ma[0]), 2),
            "slope_mb_per_min": round(slope, 3), "warmup_s": warmup, "n_samples": int(t.size)}


def bag_counts(bag: Path) -> dict[str, int]:
    """Messages per topic of a bag, from its metadata.yaml."""
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return {t["topic_metadata"]["name"]: int(t["message_count"]) for t in meta["topics_with_message_count"]}


def run(args) -> dict:
    """The soak run (module docstring) with the options of :func:`main`; returns the figures.

    Raises:
        SystemExit: ``--out``/bag exists; RunError: a process exited while starting up;
        RuntimeError: a process exited, the simulator did not end within ``--minutes`` + 3
        min, or the recorder failed.
    """
    from umvic_ros.experiments.runner import Proc, matched, received_counts, ros_env, wait_for, node_command

    out = Path(args.out or f"/tmp/umvic_soak_{time.strftime('%Y%m%d_%H%M%S')}")
    bag = out / "bag"
    if bag.exists():
        raise SystemExit(f"{bag} exists: choose another --out")
    for sub in ("logs", "params"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    faults = Path(args.faults).read_text() if args.faults else SOAK_FAULTS
    (out / "params" / "faults.yaml").write_text(faults)
    ctl_file = out / "params" / f"{CONTROLLER}.yaml"
    ctl_file.write_text(yaml.safe_dump({CONTROLLER: {"ros__parameters": {
        "autostart": True, "loop": {"signal_decimation": args.signal_decimation}}}}))
    sim_file = out / "params" / f"{SIM}.yaml"
    sim_file.write_text(yaml.safe_dump({SIM: {"ros__parameters": {
        "world": args.world, "mode": T.LOCKSTEP, "duration": 0.0, "seed": args.seed,
        "wall_duration": args.minutes * 60.0, "truth_decimation": args.truth_decimation,
        "faults": faults}}}))
    env = ros_env(args.domain)
    logs = out / "logs"
    ready, status, stats_file = logs / "recorder.ready", logs / "recorder_status.json", logs / "recorder_stats.json"
    procs: dict[str, Proc] = {}
    samples: dict[str, list] = {}
    t_step0 = None
    sim_counts = None
    try:
        procs["recorder"] = Proc("recorder", [sys.executable, "-m", "umvic_ros.nodes.recorder", "--out", str(bag),
                                              "--mode", T.LOCKSTEP, "--meta", json.dumps({"experiment": "soak"}),
                                              "--controller-node", CONTROLLER, "--stats", str(stats_file),
                                              "--ready-file", str(ready), "--status-file", str(status),
                                              "--drain", "2.0", "--drain-max", "60"],
                                 logs / "recorder.log", env)
        wait_for(ready.exists, 60.0, [procs["recorder"]], "the recorder's subscriptions")
        procs[CONTROLLER] = Proc(CONTROLLER, node_command("umvic_controller", "umvic_ros.nodes.controller_node")
                                 + ["--ros-args", "--params-file", str(ctl_file), "-p", "use_sim_time:=true"],
                                 logs / f"{CONTROLLER}.log", env)
        wanted = [s.resolved(CONTROLLER) for s in T.CONTROLLER_OUTPUTS + T.CONTROLLER_SIGNALS]
        wait_for(lambda: matched(status, wanted), 90.0, list(procs.values()), "the recorder to match the controller")
        procs[SIM] = Proc(SIM, node_command("sea_arm_sim", "umvic_ros.nodes.sim_node")
                          + ["--ros-args", "--params-file", str(sim_file)], logs / f"{SIM}.log", env)
        print(f"soak: {args.minutes:g} min lockstep with faults, ROS_DOMAIN_ID {args.domain}, out {out}", flush=True)
        sim_key = T.JOINT_STATES.resolved()
        t0 = time.monotonic()
        next_sample = 0.0
        limit = args.minutes * 60.0 + 180.0
        while True:
            now = time.monotonic()
            if t_step0 is None and received_counts(status).get(sim_key, 0) > 0:
                t_step0 = now
            if now >= next_sample:
                next_sample = now + args.sample_s
                ts = (now - t_step0) if t_step0 is not None else -(now - t0)
                for name, p in procs.items():
                    r = rss_mb(p.pid)
                    if r is not None:
                        samples.setdefault(name, []).append((round(ts, 2), round(r, 3)))
            m = _COUNTS.search(procs[SIM].log.read_text(errors="replace"))
            if m:
                sim_counts = json.loads(m.group(1))
                break
            for name, p in procs.items():
                if p.poll() is not None:
                    raise RuntimeError(f"{name} exited with {p.poll()}:\n{p.tail()}")
            if now - t0 > limit:
                raise RuntimeError(f"no end of the simulator after {limit:.0f} s; logs in {logs}")
            time.sleep(0.5)
        sim_line = _DONE.search(procs[SIM].log.read_text(errors="replace")).groups()
        # catch up: every state message the sim sent, then the controller's topics quiet
        pub = sim_counts["published"]
        watched = {T.JOINT_STATES.resolved(): pub[T.JOINT_STATES.name], T.MOTOR_STATES.resolved(): pub[T.MOTOR_STATES.name],
                   T.WRENCH.resolved(): pub[T.WRENCH.name], T.CLOCK.resolved(): pub[T.CLOCK.name]}
        cmd_key = T.TORQUE_COMMAND_STAMPED.resolved()
        last, t_change, t_wait = None, time.monotonic(), time.monotonic()
        while time.monotonic() - t_wait < 300.0:
            rx = received_counts(status)
            got = [rx.get(k, 0) for k in watched] + [rx.get(cmd_key, 0)]
            if got != last:
                last, t_change = got, time.monotonic()
            if all(rx.get(k, 0) >= n for k, n in watched.items()) and time.monotonic() - t_change > 4.0:
                break
            time.sleep(0.2)
        procs[CONTROLLER].stop(timeout=20.0)
        rc = procs["recorder"].stop(timeout=180.0)
        if rc != 0:
            raise RuntimeError(f"recorder exited with {rc}:\n{procs['recorder'].tail()}")
    finally:
        for p in reversed(list(procs.values())):
            p.stop(timeout=10.0)
    stats = json.loads(stats_file.read_text())["topics"]
    recorded = bag_counts(bag)
    messages = {}
    own = {T.JOINT_STATES: T.JOINT_STATES.name, T.MOTOR_STATES: T.MOTOR_STATES.name, T.WRENCH: T.WRENCH.name,
           T.CLOCK: T.CLOCK.name, T.SIM_EVENTS: T.SIM_EVENTS.name, T.SIM_TRUTH: T.SIM_TRUTH.name}
    for spec in T.ALL_TOPICS:
        name = spec.resolved(CONTROLLER)
        st = stats.get(name, {})
        if spec in own:
            published, source = pub[own[spec]], "simulator"
        else:
            published, source = st.get("published_seq"), "dds_sequence"
        rec = recorded.get(name, 0)
        messages[name] = {"published": published, "published_source": source, "recorded": rec,
                          "lost": None if published is None else published - rec}
    lost_total = sum(v["lost"] for v in messages.values() if v["lost"] is not None)
    diag = _controller_diagnostics(bag)
    result = {
        "minutes": args.minutes,
        "out": str(out),
        "sim": {"steps": int(sim_line[0]), "sim_time_s": float(sim_line[1]), "steps_per_wall_s": float(sim_line[2]),
                "commands": sim_counts.get("commands"), "bad_commands": sim_counts.get("bad_commands"),
                "unmatched_stamps": sim_counts.get("unmatched_stamps"), "faults": sim_counts.get("faults")},
        "rss_mb": {name: summarise_rss(s, args.warmup_s) for name, s in samples.items()},
        "messages": messages,
        "lost_total": lost_total,
        "commands_vs_states": {"torque_command_stamped_recorded": recorded.get(cmd_key, 0),
                               "sim_commands_applied": sim_counts.get("commands")},
        "controller_diagnostics": diag,
        "samples": samples,
    }
    return result


def _controller_diagnostics(bag: Path) -> dict:
    """The last /diagnostics of the controller (inputs and loop parts) in the bag."""
    try:
        from umvic_ros.bags.run import Run

        run = Run(bag)
        last = {}
        for _, msg in run.messages(T.DIAGNOSTICS):
            for st in msg.status:
                if st.name.startswith(CONTROLLER):
                    last[st.name] = {kv.key: kv.value for kv in st.values}
        return last
    except Exception as e:  # a report, not a test: say what failed
        return {"error": f"{type(e).__name__}: {e}"}


def main(argv: list[str] | None = None) -> int:
    """``python -m umvic_ros.bench.soak``: run, print the summary (topics with losses only),
    write ``--json``. Returns 0 when no message was lost, else 1."""
    ap = argparse.ArgumentParser(prog="python -m umvic_ros.bench.soak", description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0, help="wall minutes of lockstep stepping")
    ap.add_argument("--json", help="write the figures to this file")
    ap.add_argument("--out", help="directory for bag, logs, params (default /tmp/umvic_soak_<time>)")
    ap.add_argument("--domain", type=int, default=80, help="ROS_DOMAIN_ID (LOCALHOST discovery)")
    ap.add_argument("--faults", help="fault spec file (default: SOAK_FAULTS)")
    ap.add_argument("--world", default="free")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sample-s", type=float, default=5.0, help="RSS sampling period (s)")
    ap.add_argument("--warmup-s", type=float, default=60.0, help="growth is measured after this many s")
    ap.add_argument("--signal-decimation", type=int, default=1, help="controller loop.signal_decimation")
    ap.add_argument("--truth-decimation", type=int, default=1, help="sim truth_decimation")
    args = ap.parse_args(argv)
    res = run(args)
    summary = {k: v for k, v in res.items() if k not in ("samples", "controller_diagnostics")}
    print(json.dumps({**summary, "messages": {k: v for k, v in res["messages"].items() if v["lost"]}}, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))
    return 0 if res["lost_total"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
