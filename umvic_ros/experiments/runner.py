"""Run one experiment through DDS: ``sea_arm_sim`` and ``umvic_controller`` as separate
processes (the installed console scripts, as ``ros2 run umvic_ros <script>`` starts them),
plus the recorder, then metrics and figures.

Layout of the output directory::

    DIR/bag/                 rosbag2 (MCAP) of the topics of umvic_ros.runtime.topics that the
                             recording profile records (bags/recording.py: full or lean)
    DIR/metrics.json         umvic_ros.experiments.metrics (+ the runner's keys below)
    DIR/figures/*.png        umvic_ros.plots
    DIR/params/*.yaml        the exact parameter files the two nodes were started with
    DIR/logs/*.log           stdout + stderr of each process

Order: the recorder starts first (its subscriptions exist before any publisher), then the
controller; once the recorder has matched every controller publisher, the simulator, which in
lockstep publishes its first state only once the controller listens and ends itself after
``duration`` s of sim time. The runner then waits until the recorder has caught up (lockstep:
one message per step on the sim's streams and torque_command), stops the controller with
SIGINT, and the recorder drains (until the per-step streams are quiet) and closes the bag.
Every process runs in its own process group (``start_new_session``) and is stopped (SIGINT,
SIGTERM, SIGKILL) on any way out, so a failed or interrupted run leaves nothing behind. A
process that exits early fails the run with the end of its log. Why this order and the
repeated lockstep attempts: docs/decisions/experiment-runner.md.

``messages_published`` per topic: the simulator's own count for its per-step topics (its
``counts`` line: one state message of each kind per step, less the states a fault injection
dropped), and for the other topics the highest DDS
publication sequence number the recorder saw (``messages_published_source`` says which);
``messages_decimated``: what the recording profile left out (not lost).

While the simulator runs, a progress line every ``progress_every`` s: sim time (the recorder's
latest ``/clock``), real-time factor and ETA (``experiments/progress.py``).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping, Sequence

import yaml

from umvic_ros.bags.recording import profile as record_profile_of
from umvic_ros.experiments.config import CONTROLLER_NODE, Experiment, controller_parameters, run_meta
from umvic_ros.experiments.progress import PROGRESS_EVERY_S, Progress
from umvic_ros.runtime import topics as T

SIM_NODE = "sea_arm_sim"
#: per-step topics of the simulator: one message per step in both modes
SIM_STEP_TOPICS = (T.JOINT_STATES, T.MOTOR_STATES, T.WRENCH, T.CLOCK)
#: nice increments in lockstep of the sim and controller, and of the recorder (where permitted:
#: a negative increment needs CAP_SYS_NICE), see run_experiment
LOCKSTEP_NICE = 10
RECORDER_NICE = -5
#: lockstep runs whose recording started late (see _late_start) are repeated, up to this many
#: runs in all: DDS discovery races with the simulator's start, which the runner cannot close
#: from outside the nodes (docs/decisions/experiment-runner.md)
LOCKSTEP_ATTEMPTS = 3
#: after the simulator ended, wait until the recorder got nothing new for this long (s)
CATCH_UP_QUIET_S = 4.0
SIM_DONE = re.compile(r"sea_arm_sim: (\d+) steps, sim time ([0-9.]+) s, ([0-9.]+) steps per wall second")
SIM_COUNTS = re.compile(r"sea_arm_sim: counts (\{.*\})")


def sim_published(log_text: str, steps: int) -> dict[str, int]:
    """Messages the sim published on each per-step topic (resolved name): its own counts line
    (``sea_arm_sim: counts {...}``, which leaves out the states a fault injection dropped and
    adds the lockstep resends of an overdue state), else one per step."""
    m = SIM_COUNTS.search(log_text)
    counts = json.loads(m.group(1)) if m else {}
    pub, resent = counts.get("published", {}), int(counts.get("resends", 0))  # a resend: each state topic again
    return {spec.resolved(): int(pub.get(spec.name, steps)) + (resent if spec is not T.CLOCK else 0)
            for spec in SIM_STEP_TOPICS}


class RunError(RuntimeError):
    """The run failed; the message says which process and shows the end of its log."""


def node_command(script: str, module: str) -> list[str]:
    """The command of a console script: ``<prefix>/lib/umvic_ros/<script>`` (where ``ros2 run``
    looks, and where this package's setup.cfg installs them), else on PATH, else
    ``python -m <module>``."""
    for cand in (Path(sys.prefix) / "lib" / "umvic_ros" / script, Path(sys.executable).parent / script):
        if cand.is_file() and os.access(cand, os.X_OK):
            return [str(cand)]
    found = shutil.which(script)
    if found:
        return [found]
    return [sys.executable, "-m", module]


def _nice(increment: int) -> None:
    """os.nice in the child; a raise of priority that is not permitted is skipped."""
    try:
        os.nice(increment)
    except OSError:
        pass


class Proc:
    """One child process in its own process group (``start_new_session``), stdout and stderr
    to the log file ``log``, environment ``env``, ``nice`` increment applied in the child
    (skipped where not permitted)."""

    def __init__(self, name: str, cmd: Sequence[str], log: Path, env: dict, nice: int = 0):
        self.name = name
        self.cmd = list(cmd)
        self.log = log
        self._fh = open(log, "wb")
        self.popen = subprocess.Popen(self.cmd, stdout=self._fh, stderr=subprocess.STDOUT, env=env,
                                      start_new_session=True, preexec_fn=(lambda: _nice(nice)) if nice else None)

    @property
    def pid(self) -> int:
        """The child's process id (also its process group id)."""
        return self.popen.pid

    def poll(self) -> int | None:
        """The exit code, None while it runs."""
        return self.popen.poll()

    def tail(self, lines: int = 25) -> str:
        """The last ``lines`` lines of its log ("" when the log cannot be read)."""
        try:
            text = self.log.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])

    def stop(self, timeout: float = 10.0) -> int | None:
        """SIGINT, then SIGTERM, then SIGKILL (to the process group); returns the exit code."""
        for sig, wait in ((signal.SIGINT, timeout), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
            if self.popen.poll() is not None:
                break
            try:
                os.killpg(self.popen.pid, sig)
            except ProcessLookupError:
                break
            try:
                self.popen.wait(wait)
            except subprocess.TimeoutExpired:
                continue
        rc = self.popen.poll()
        self._fh.close()
        return rc


@dataclass
class RunResult:
    """What :func:`run_experiment` returns: the output directory, the bag, metrics.json (path
    and content), the figures (name -> PNG path, None: skipped) and the wall time (s) of the
    processes' run."""

    out: Path
    bag: Path
    metrics_path: Path
    metrics: dict
    figures: dict = field(default_factory=dict)
    wall_time_s: float = 0.0


def ros_env(domain_id: int) -> dict:
    """This process's environment with ``ROS_DOMAIN_ID`` = ``domain_id``, LOCALHOST discovery
    and unbuffered Python output, for the child processes."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _write_params(path: Path, node: str, params: dict) -> Path:
    path.write_text(yaml.safe_dump({node: {"ros__parameters": params}}, sort_keys=False))
    return path


def _sim_parameters(exp: Experiment, joints: Sequence[str]) -> dict:
    params = {"world": exp.world, "mode": exp.mode, "duration": float(exp.duration), "seed": int(exp.seed),
              "joints": list(joints)}
    if exp.world_overrides:
        params["world_overrides"] = yaml.safe_dump(exp.world_overrides, sort_keys=True)
    params.update(exp.sim)
    if exp.mode == T.LOCKSTEP:
        # the lockstep sim publishes its first state once the controller AND the recorder
        # subscribe each state topic, so the recorder cannot miss the start of a run
        params.setdefault("min_subscribers", 2)
        # and runs at most pace_lead s of sim time ahead of what the recorder has taken
        params.setdefault("pace_topic", T.RECORDER_PROGRESS)
    return params


def _last_diagnostics(run) -> dict[str, dict[str, str]]:
    """name -> key -> value of the last DiagnosticStatus of each name in the bag."""
    rows = run.messages(T.DIAGNOSTICS)
    out: dict[str, dict[str, str]] = {}
    for _, msg in rows:
        for st in msg.status:
            out[st.name] = {kv.key: kv.value for kv in st.values}
    return out


def _run_processes(exp: Experiment, out: Path, bag: Path, meta: dict, env: dict, nice: int, ctl_file: Path,
                   sim_file: Path, wall_timeout: float, domain_id: int, log: Callable[[str], None],
                   record_profile: str = "full", progress_every: float = PROGRESS_EVERY_S):
    """One attempt: start the three processes, run, stop them; returns the sim's final line
    (steps, sim time, steps per wall second) and what it published per step topic."""
    procs: list[Proc] = []
    sim_line, sim_pub = None, {}
    recorded = record_profile_of(record_profile).topics()
    try:
        ready = out / "logs" / "recorder.ready"
        status = out / "logs" / "recorder_status.json"
        for f in (ready, status):
            f.unlink(missing_ok=True)
        rec = Proc("recorder", node_command("umvic_recorder", "umvic_ros.nodes.recorder")
                   + ["--out", str(bag), "--mode", exp.mode, "--profile", record_profile, "--meta", json.dumps(meta),
                      "--controller-node", CONTROLLER_NODE, "--stats", str(out / "logs" / "recorder_stats.json"),
                      "--ready-file", str(ready), "--status-file", str(status)],
                   out / "logs" / "recorder.log", env, nice=RECORDER_NICE if nice else 0)
        procs.append(rec)
        wait_for(lambda: ready.exists(), 30.0, [rec], "the recorder's subscriptions")
        ctl = Proc(CONTROLLER_NODE, node_command("umvic_controller", "umvic_ros.nodes.controller_node")
                   + ["--ros-args", "--params-file", str(ctl_file), "-p", "use_sim_time:=true"],
                   out / "logs" / f"{CONTROLLER_NODE}.log", env, nice=nice)
        procs.append(ctl)
        # the simulator starts only once the recorder has matched every controller publisher,
        # so that both running participants discover the new simulator together
        # (docs/decisions/experiment-runner.md); the sim's lockstep start then waits for the
        # controller (and 0.2 s more)
        wanted = [s.resolved(CONTROLLER_NODE) for s in T.CONTROLLER_OUTPUTS + T.CONTROLLER_SIGNALS if s in recorded]
        wait_for(lambda: matched(status, wanted), 60.0, [rec, ctl], "the recorder to match the controller")
        sim = Proc(SIM_NODE, node_command("sea_arm_sim", "umvic_ros.nodes.sim_node")
                   + ["--ros-args", "--params-file", str(sim_file)], out / "logs" / f"{SIM_NODE}.log", env, nice=nice)
        procs.append(sim)
        log(f"umvic_experiment: {exp.name}: world {exp.world}, controller {meta['controller']}, {exp.mode}, "
            f"{exp.duration:g} s sim time (ROS_DOMAIN_ID {domain_id}, logs in {out / 'logs'})")
        progress = Progress(exp.duration, progress_every)

        def sim_done() -> bool:
            sim_s = max(0.0, recorder_clock_s(status))
            progress.observe(sim_s)
            if progress.due():
                log(f"umvic_experiment: {exp.name}: {progress.sim_line(sim_s)}")
            return sim.poll() is not None

        wait_for(sim_done, wall_timeout, [rec, ctl], f"{exp.duration:g} s of sim time")
        if sim.poll() != 0:
            raise RunError(f"{SIM_NODE} exited with {sim.poll()}:\n{sim.tail()}")
        sim_log = sim.log.read_text(errors="replace")
        m = SIM_DONE.search(sim_log)
        sim_line = m.groups() if m else None
        if sim_line is not None:
            # let the recorder catch up: in lockstep until it has every message the sim published
            # on its streams and one torque_command per state (reliable repairs wait for ~3 s
            # heartbeats), in realtime (best effort: no repairs) until the sim's streams are quiet
            sim_pub = sim_published(sim_log, int(sim_line[0]))
            watched = {spec.resolved(CONTROLLER_NODE): sim_pub[spec.resolved()] for spec in SIM_STEP_TOPICS}
            command = T.TORQUE_COMMAND if T.TORQUE_COMMAND in recorded else T.TORQUE_COMMAND_STAMPED
            watched[command.resolved(CONTROLLER_NODE)] = sim_pub[T.JOINT_STATES.resolved()]
            if exp.mode == T.LOCKSTEP:
                _wait_recorded(status, watched, CATCH_UP_QUIET_S, [rec, ctl])
            else:
                _wait_recorded(status, {k: None for k in list(watched)[:len(SIM_STEP_TOPICS)]}, 0.5, [rec, ctl])
        # the controller first (in realtime its timer loop would go on publishing), then the
        # recorder, which drains until the streams are quiet
        ctl.stop()
        rc = rec.stop(timeout=120.0)
        if rc != 0:
            raise RunError(f"recorder exited with {rc}:\n{rec.tail()}")
    finally:
        for p in reversed(procs):
            p.stop(timeout=5.0)
    return sim_line, sim_pub


def run_experiment(exp: Experiment, out: Path | str, *, domain_id: int, figures: bool = True,
                   force: bool = False, log: Callable[[str], None] = print, record_profile: str = "full",
                   progress_every: float = PROGRESS_EVERY_S) -> RunResult:
    """Run ``exp`` and write everything into ``out`` (see the module docstring).

    Args:
        exp: the experiment (command-line overrides applied).
        out: output directory; an existing ``out/bag`` is refused unless ``force``.
        domain_id: ROS_DOMAIN_ID of the run (traffic stays on localhost).
        figures: draw the figures.
        force: delete a previous run in ``out`` first.
        log: progress messages.
        record_profile: what the recorder records (``bags.recording.PROFILES``: full, lean).
        progress_every: wall seconds between two progress lines while the simulator runs.

    Raises:
        RunError: a process failed or the run exceeded its wall timeout.
        ValueError: an unknown ``record_profile``.
    """
    from umvic_ros.bags.run import Run
    from umvic_ros.experiments.metric_sets import extra_metrics
    from umvic_ros.experiments.metrics import compute_metrics
    from umvic_ros.model.sea import SeaParameters

    record_profile_of(record_profile)  # an unknown profile fails here, before anything starts
    out = Path(out)
    bag = out / "bag"
    if bag.exists():
        if not force:
            raise RunError(f"{bag} exists: choose another --out or pass --force")
        for sub in ("bag", "figures", "logs", "params"):
            shutil.rmtree(out / sub, ignore_errors=True)
        (out / "metrics.json").unlink(missing_ok=True)
    for sub in ("logs", "params"):
        (out / sub).mkdir(parents=True, exist_ok=True)

    ctl_params = controller_parameters(exp)
    joints = list(ctl_params["joints"])
    sim_params = _sim_parameters(exp, joints)
    ctl_file = _write_params(out / "params" / f"{CONTROLLER_NODE}.yaml", CONTROLLER_NODE, ctl_params)
    sim_file = _write_params(out / "params" / f"{SIM_NODE}.yaml", SIM_NODE, sim_params)
    meta = run_meta(exp, ctl_params, SeaParameters.from_yaml(joint_names=joints).tau_max)
    env = ros_env(domain_id)
    # lockstep is deterministic at any speed: the two nodes run at a lower CPU priority than
    # the recorder (and the recorder higher than other processes where permitted), so that on
    # a loaded machine the recorder keeps up (a simulator that exits takes its samples not yet
    # delivered with it); realtime runs keep the normal priority
    nice = LOCKSTEP_NICE if exp.mode == T.LOCKSTEP else 0
    wall_timeout = exp.wall_timeout or max(120.0, 40.0 * exp.duration)
    t_start = time.monotonic()
    attempts = LOCKSTEP_ATTEMPTS if exp.mode == T.LOCKSTEP else 1
    stats_file = out / "logs" / "recorder_stats.json"
    for attempt in range(1, attempts + 1):
        if attempt > 1:
            shutil.rmtree(bag, ignore_errors=True)
        sim_line, sim_pub = _run_processes(exp, out, bag, meta, env, nice, ctl_file, sim_file, wall_timeout, domain_id, log,
                                           record_profile, progress_every)
        late = _late_start(stats_file, exp)
        if not late or attempt == attempts:
            break
        log(f"umvic_experiment: the recorder matched late (first sample numbers {late}); "
            f"lockstep is deterministic: running again ({attempt + 1}/{attempts})")
    wall = time.monotonic() - t_start

    run = Run(bag)
    published, source = {}, {}
    stats = json.loads((out / "logs" / "recorder_stats.json").read_text())["topics"]
    for name, st in stats.items():
        if st.get("published_seq") is not None:
            published[name], source[name] = st["published_seq"], "dds_sequence"
    for name, n in sim_pub.items():
        published[name], source[name] = n, SIM_NODE
    decimated = {name: st["decimated"] for name, st in stats.items() if st.get("decimated")}
    bag_bytes = sum(f.stat().st_size for f in bag.iterdir() if f.is_file())
    diags = _last_diagnostics(run)
    sim_diag = next((v for k, v in diags.items() if k.startswith(SIM_NODE)), {})
    extra = {
        "seed": exp.seed,
        "world_overrides": exp.world_overrides or None,
        "wall_time_s": round(wall, 3),
        "attempts": attempt,
        "sim_steps": int(sim_line[0]) if sim_line else None,
        "sim_steps_per_wall_s": float(sim_line[2]) if sim_line else None,
        "messages_published_source": source,
        "record_profile": record_profile,
        "bag_bytes": bag_bytes,
        "bag_mb_per_sim_min": round(bag_bytes / 1e6 / (exp.duration / 60.0), 2) if exp.duration > 0 else None,
        "recorder_repaired": {k: v["repaired"] for k, v in stats.items() if v["repaired"]},
        "world_hash_sim": sim_diag.get("world_hash"),
        "diagnostics": diags,
    }
    metrics = compute_metrics(run, messages_published=published, messages_decimated=decimated, extra=extra)
    for name in exp.metrics:
        metrics.update(extra_metrics(name, run, exp))
    metrics_path = out / "metrics.json"
    metrics_path.write_text(json.dumps(metrics, indent=1, allow_nan=False))
    figs = {}
    if figures:
        from umvic_ros.plots import plot_run

        figs = plot_run(run, out / "figures")
    return RunResult(out=out, bag=bag, metrics_path=metrics_path, metrics=metrics, figures=figs,
                     wall_time_s=wall)


def _late_start(stats_file: Path, exp: Experiment) -> dict[str, int]:
    """Per-step topics whose first recorded sample was not the publisher's first (DDS
    sequence number > 1): the recorder matched that publisher after it had started."""
    try:
        stats = json.loads(stats_file.read_text())["topics"]
    except (OSError, ValueError, KeyError):
        return {}
    names = [spec.resolved(CONTROLLER_NODE) for spec in SIM_STEP_TOPICS + T.CONTROLLER_OUTPUTS]
    return {k: stats[k]["first_seq"] for k in names if k in stats and (stats[k].get("first_seq") or 1) > 1}


def recorder_clock_s(status: Path) -> float:
    """The latest sim time (s, ``/clock``) the recorder has received, from its ``--status-file``
    (-1 while the file is missing or unreadable, or before the first /clock)."""
    try:
        ns = json.loads(status.read_text())["clock_ns"]
    except (OSError, ValueError, KeyError, TypeError):
        return -1.0
    return ns * 1e-9 if isinstance(ns, int) and ns >= 0 else -1.0


def received_counts(status: Path) -> dict[str, int]:
    """Messages the recorder has received per topic, from its ``--status-file`` ({} while the
    file is missing or unreadable)."""
    try:
        return json.loads(status.read_text())["received"]
    except (OSError, ValueError, KeyError):
        return {}


def _wait_recorded(status: Path, expect: Mapping[str, int | None], quiet: float, watch: Sequence[Proc]) -> None:
    """Until each topic of ``expect`` has its number of messages received (None: no number), or
    none of them got a new message for ``quiet`` s."""
    last, t_change = None, time.monotonic()
    while True:
        rx = received_counts(status)
        got = [rx.get(k, 0) for k in expect]
        if all(n is not None and g >= n for g, n in zip(got, expect.values())):
            return
        if got != last:
            last, t_change = got, time.monotonic()
        elif time.monotonic() - t_change > quiet:
            return
        if any(p.poll() is not None for p in watch):
            return
        time.sleep(0.1)


def matched(status: Path, topics: Sequence[str]) -> bool:
    """Whether the recorder's ``--status-file`` shows at least one matched publisher on every
    topic of ``topics`` (resolved names); False while the file is missing or unreadable."""
    try:
        pubs = json.loads(status.read_text())["publishers"]
    except (OSError, ValueError, KeyError):
        return False
    return all(pubs.get(t, 0) > 0 for t in topics)


def wait_for(done: Callable[[], bool], timeout: float, watch: Sequence[Proc], what: str) -> None:
    """Poll ``done()`` every 50 ms until it is true.

    Raises:
        RunError: a process of ``watch`` exited first (with the end of its log), or
            ``timeout`` s passed (``what`` names what was awaited).
    """
    t0 = time.monotonic()
    while not done():
        for p in watch:
            if p.poll() is not None:
                raise RunError(f"{p.name} exited with {p.poll()} while waiting for {what}:\n{p.tail()}")
        if time.monotonic() - t0 > timeout:
            raise RunError(f"timeout after {timeout:.0f} s waiting for {what}; logs: "
                           + ", ".join(str(p.log) for p in watch))
        time.sleep(0.05)
