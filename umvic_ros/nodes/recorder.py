"""``umvic_recorder``: record the umvic_ros topics into a rosbag2 bag (MCAP, rosbags library).

    umvic_recorder --out run/bag --mode lockstep [--profile lean] [--meta '{"experiment": "x"}']
    ros2 run umvic_ros umvic_recorder --out run/bag --ros-args -r __node:=recorder

Subscribes (raw: no deserialization in Python) to the topics of
:mod:`umvic_ros.runtime.topics` that the recording profile records (``--profile``: ``full``,
every topic, every message; ``lean``, fewer topics, decimated; see
:mod:`umvic_ros.bags.recording`), names resolved for the controller node name, with the QoS
the topic has in ``--mode`` (``topics.qos_fields``), and writes each message as received
through :class:`umvic_ros.bags.BagWriter` (which checks that rosbags can read it back and
re-serializes with the typestore when Fast-CDR padded an empty float64 array). Log time
(``--log-time``): in lockstep by default the message's sim time (header stamp; sim/truth's
time; a torque_command the stamp of its stamped twin), so the bag's time axis is sim time; in
realtime the DDS receive time. The offered QoS per topic goes to the bag's metadata, ``--meta``
(JSON object) to its ``custom_data`` with ``log_time`` and ``record_profile``. Arguments after
``--ros-args`` (what ``ros2 run`` and launch files append) go to rclpy. Why this design:
docs/decisions/recorder.md.

Loss accounting, from the samples themselves: every DDS sample carries its writer's
publication sequence number (1, 2, ...). Per topic the recorder keeps the highest number seen:
``published_seq`` (what the writer had sent up to the last sample that arrived),
``recorded`` = what was written, ``lost`` = published_seq - recorded (samples dropped by
best-effort transport, overwritten in a KEEP_LAST queue, or sent before the recorder had
matched the writer). Only samples sent after the last received one are invisible here; the
runner compares with the publishers' own counts. rmw_fastrtps gives no writer id with the
sample, so topics with several publishers (``/diagnostics``) get no such count. Messages a
profile leaves out by decimation are counted as ``decimated``, not lost. The statistics go to
the bag (``custom_data['recorder']``) and, with ``--stats``, to a JSON file.

Lockstep: every 50 ms the recorder publishes ``/umvic_recorder/progress`` (rosgraph_msgs/Clock),
the oldest of the latest stamps it has taken on each stamped stream; the lockstep simulator
started by the experiment runner paces on it (its ``pace_topic``), so it never runs further
ahead of the recorder than ``pace_lead`` (docs/decisions/recorder.md).

Stopping: SIGINT or SIGTERM (or ``--duration`` seconds of sim time on ``/clock``, or
``--idle-timeout`` wall seconds without any stream message once recording started) ends
subscription intake after a drain: the recorder keeps taking messages until no message of a
per-step stream (``TopicSpec.stream``; not the periodic /diagnostics) arrived for ``--drain``
s (default 0.5; at most ``--drain-max`` s), then closes the bag. Exit code 0 when the bag was closed.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Sequence

from umvic_ros.bags import BagWriter, from_ros_message
from umvic_ros.bags import recording as R
from umvic_ros.nodes.msgs import msg_class, qos_profile
from umvic_ros.runtime import topics as T

NODE_NAME = "umvic_recorder"


#: the recorder's reader depth in lockstep: 50 s of a 2 kHz topic behind before the oldest goes
LOCKSTEP_READER_DEPTH = 100_000
#: lockstep: every PROGRESS_PERIOD s the recorder publishes how far it has taken the stamped streams
#: on ``topics.RECORDER_PROGRESS``; the simulator paces on it
PROGRESS_PERIOD = 0.05
_STAMP_FIRST = ("sensor_msgs/msg/JointState", "geometry_msgs/msg/WrenchStamped", "rosgraph_msgs/msg/Clock")


def _reader_qos(spec, mode: str):
    """The recorder's subscription QoS: the topic's (``msgs.qos_profile``), and in lockstep KEEP_LAST
    ``LOCKSTEP_READER_DEPTH``: DDS's receive thread takes and acknowledges every sample whatever
    the Python side's backlog, so a recorder that falls behind the loop (a loaded machine, or a
    loop faster than the recorder) loses nothing; with the topic's depth (1000) it lost the oldest
    beyond it, and KEEP_ALL lost more (Fast DDS's resource limits; docs/decisions/recorder.md)."""
    q = qos_profile(spec, mode)
    if mode == T.LOCKSTEP:
        q.depth = LOCKSTEP_READER_DEPTH
    return q

class TopicStats:
    """Per topic counters (see the module docstring for their meaning): ``received``,
    ``recorded``, ``repaired`` (re-serialized by the typestore), ``decimated`` (left out by the
    profile), the highest and first DDS sequence numbers (key 0: the single writer), receive
    times ``first_ns`` / ``last_ns``."""

    __slots__ = ("received", "recorded", "repaired", "decimated", "seq_max", "seq_min", "first_ns", "last_ns")

    def __init__(self) -> None:
        self.received = 0
        self.recorded = 0
        self.repaired = 0
        self.decimated = 0
        self.seq_max: dict[int, int] = {}
        self.seq_min: dict[int, int] = {}
        self.first_ns = 0
        self.last_ns = 0

    def as_dict(self) -> dict:
        """The JSON statistics of the topic: received, recorded, repaired, decimated,
        published_seq, first_seq (None without sequence numbers) and lost = max(0,
        published_seq - recorded - decimated) (None without)."""
        published = self.seq_max.get(0)
        return {
            "received": self.received,
            "recorded": self.recorded,
            "repaired": self.repaired,
            "decimated": self.decimated,
            "published_seq": published,
            "first_seq": self.seq_min.get(0),
            "lost": None if published is None else max(0, published - self.recorded - self.decimated),
        }


class Recorder:
    """Takes raw samples from subscriptions and writes them to a bag in a writer thread.

    Args:
        node: an rclpy Node to create the subscriptions on.
        out: bag directory to create.
        mode: ``lockstep`` or ``realtime`` (the topics' QoS, see ``topics.qos_fields``).
        specs: topics to record (those of ``profile``).
        controller_node: name of the controller node (resolves ``~/`` names).
        meta: custom_data of the bag (``mode``, ``controller_node``, ``log_time`` and
            ``record_profile`` added unless given).
        log_time: ``sim`` or ``receive`` (default: ``sim`` in lockstep, ``receive`` in realtime).
        profile: recording profile name (``bags.recording.PROFILES``).

    The bag is opened and the writer thread started at construction.

    Raises:
        umvic_ros.bags.BagError: ``out`` exists already (a ValueError).
        ValueError: an unknown ``log_time`` or ``profile``.
    """

    def __init__(self, node, out: Path, mode: str, specs: Sequence[T.TopicSpec] = T.ALL_TOPICS,
                 controller_node: str = "umvic_controller", meta: dict | None = None,
                 log_time: str | None = None, profile: str = "full"):
        from rclpy.serialization import deserialize_message

        self.node = node
        self.mode = mode
        prof = R.profile(profile)
        specs = prof.topics(specs)
        log_time = log_time or ("sim" if mode == T.LOCKSTEP else "receive")
        self.timing = R.LogTime(specs, controller_node, log_time)
        self.decimator = R.Decimator({s.resolved(controller_node): round(prof.period_s(s) * 1e9) for s in specs})
        self.meta = dict(meta or {})
        self.meta.setdefault("mode", mode)
        self.meta.setdefault("controller_node", controller_node)
        self.meta.setdefault("log_time", log_time)
        self.meta.setdefault("record_profile", profile)
        self.bag = BagWriter(out, custom_data=self.meta)
        self.bag.open()
        self.queue: collections.deque = collections.deque()
        self.stats: dict[str, TopicStats] = {}
        self._repair = {}
        self._wake = threading.Event()
        self._closing = threading.Event()
        self.last_rx = 0.0          # monotonic time of the last sample of a stream topic
        self.clock_ns = -1          # latest /clock (sim time)
        self.taken_ns: dict[str, int] = {}  # lockstep pacing: the latest stamp taken per stamped stream
        self.error: BaseException | None = None
        self.subs = []
        for spec in specs:
            name = spec.resolved(controller_node)
            cls = msg_class(spec)
            self.bag.add_topic(name, spec.type_name, T.qos_fields(spec, mode))
            self.stats[name] = TopicStats()

            def repair(raw, cls=cls, type_name=spec.type_name):
                return from_ros_message(deserialize_message(raw, cls), type_name)

            self._repair[name] = repair
            stamped = spec.stream and spec.type_name in _STAMP_FIRST
            self.subs.append(node.create_subscription(
                cls, name, self._callback(name, name == T.CLOCK.name, "," not in spec.publisher, spec.stream, stamped),
                _reader_qos(spec, mode), raw=True))
        self.pub_progress = None
        if mode == T.LOCKSTEP:  # how far the streams are taken: the lockstep sim's pace_topic
            self.pub_progress = node.create_publisher(msg_class(T.CLOCK), T.RECORDER_PROGRESS,
                                                      qos_profile(T.CLOCK, mode))
            self._progress_msg = msg_class(T.CLOCK)()
            node.create_timer(PROGRESS_PERIOD, self._publish_progress)
        self.writer = threading.Thread(target=self._write_loop, name="bag_writer", daemon=True)
        self.writer.start()

    def progress_ns(self) -> int | None:
        """The oldest of the latest stamps taken on each stamped stream (ns; None before any)."""
        v = list(self.taken_ns.values())
        return min(v) if v else None

    def _publish_progress(self) -> None:
        p = self.progress_ns()
        if p is not None:
            m = self._progress_msg
            m.clock.sec, m.clock.nanosec = divmod(p, 1_000_000_000)
            self.pub_progress.publish(m)

    def _callback(self, topic: str, is_clock: bool, single: bool, stream: bool, stamped: bool = False):
        stats = self.stats[topic]
        queue = self.queue
        wake = self._wake
        taken = self.taken_ns

        def cb(data: bytes, info: dict):
            if stream:
                self.last_rx = time.monotonic()
            t_ns = info.get("received_timestamp") or time.time_ns()
            stats.received += 1
            seq = info.get("publication_sequence_number") if single else None
            if seq:
                if seq > stats.seq_max.get(0, 0):
                    stats.seq_max[0] = seq
                if 0 not in stats.seq_min:
                    stats.seq_min[0] = seq
            if (is_clock or stamped) and len(data) >= 12:  # the stamp first (little-endian CDR)
                ns = int.from_bytes(data[4:8], "little", signed=True) * 1_000_000_000 \
                    + int.from_bytes(data[8:12], "little")
                if is_clock:
                    self.clock_ns = ns
                if stamped:
                    taken[topic] = ns
            queue.append((topic, t_ns, data))
            wake.set()

        return cb

    def _write_loop(self) -> None:
        queue = self.queue
        try:
            while True:
                if not queue:
                    if self._closing.is_set():
                        return
                    self._wake.wait(0.05)
                    self._wake.clear()
                    continue
                topic, t_ns, data = queue.popleft()
                for item in self.timing.take(topic, t_ns, data):
                    self._write(*item)
        except BaseException as e:  # noqa: BLE001 - reported by close()
            self.error = e

    def _write(self, topic: str, t_ns: int, t_key: int, data) -> None:
        """Write one message at log time ``t_ns`` unless the profile decimates it (at ``t_key``)."""
        stats = self.stats[topic]
        if not self.decimator.keep(topic, t_key):
            stats.decimated += 1
            return
        before = self.bag.repaired[topic]
        self.bag.write_cdr(topic, t_ns, data, repair=self._repair[topic])
        stats.recorded += 1
        stats.repaired += self.bag.repaired[topic] - before

    def publisher_counts(self) -> dict[str, int]:
        """Matched publishers per topic (what DDS discovery has found so far)."""
        return {sub.topic_name: sub.get_publisher_count() for sub in self.subs}

    def summary(self) -> dict:
        """Resolved topic name -> ``TopicStats.as_dict()``."""
        return {name: st.as_dict() for name, st in self.stats.items()}

    def close(self) -> dict:
        """Stop the subscriptions, write what is queued, store the statistics in the bag's
        ``custom_data['recorder']``, close the bag; returns :meth:`summary`.

        Raises:
            RuntimeError: writing a message into the bag failed (the cause chained).
        """
        for sub in self.subs:
            self.node.destroy_subscription(sub)
        self.subs = []
        self._closing.set()
        self._wake.set()
        self.writer.join()
        if self.error is None:
            try:
                for item in self.timing.flush():
                    self._write(*item)
            except BaseException as e:  # noqa: BLE001 - reported below
                self.error = e
        summary = self.summary()
        self.bag.set_custom_data("recorder", summary)
        self.bag.set_custom_data("recorder_log_time", {"log_time": self.meta["log_time"],
                                                       "unstamped_commands": self.timing.unstamped})
        self.bag.close()
        if self.error is not None:
            raise RuntimeError(f"{NODE_NAME}: writing the bag failed: {self.error}") from self.error
        return summary


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """``argv`` (without the program name) -> (own arguments, ROS arguments): every
    ``--ros-args ... [--]`` block goes to the second list (each block with its ``--ros-args``),
    as rcl's ``remove_ros_args`` does, without needing rclpy."""
    own, ros, i = [], [], 0
    argv = list(argv)
    while i < len(argv):
        if argv[i] == "--ros-args":
            j = i + 1
            while j < len(argv) and argv[j] != "--":
                j += 1
            ros += argv[i:j]
            i = j + 1
        else:
            own.append(argv[i])
            i += 1
    return own, ros


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """The command line of ``umvic_recorder`` (``umvic_recorder --help``); ``--ros-args``
    blocks are left out (:func:`split_ros_args`)."""
    ap = argparse.ArgumentParser(
        prog=NODE_NAME, description=__doc__.split("\n\n")[0].replace("``", ""),
        epilog="profiles: " + "; ".join(f"{p.name}: {p.doc}" for p in R.PROFILES.values())
               + ". Arguments after --ros-args go to rclpy (remaps, node name, parameters).")
    ap.add_argument("--out", required=True, help="bag directory to create")
    ap.add_argument("--mode", choices=T.MODES, default=T.LOCKSTEP, help="the topics' QoS (default lockstep)")
    ap.add_argument("--profile", choices=sorted(R.PROFILES), default="full",
                    help="what to record (default full: every topic, every message)")
    ap.add_argument("--log-time", choices=R.LOG_TIMES, default=None,
                    help="bag log time: the message's sim time (default in lockstep) or the DDS receive time "
                         "(default in realtime)")
    ap.add_argument("--meta", default="{}", help="JSON object stored in the bag's custom_data")
    ap.add_argument("--controller-node", default="umvic_controller", help="resolves the ~/ signal names")
    ap.add_argument("--duration", type=float, default=0.0,
                    help="stop once /clock has advanced this many seconds (0: no limit)")
    ap.add_argument("--idle-timeout", type=float, default=0.0,
                    help="stop after this many wall seconds without a message, once one arrived (0: never)")
    ap.add_argument("--drain", type=float, default=0.5, help="quiet time (s) that ends the drain at stop")
    ap.add_argument("--drain-max", type=float, default=10.0, help="longest drain (s), for publishers that never stop")
    ap.add_argument("--stats", help="write the per-topic statistics to this JSON file")
    ap.add_argument("--ready-file", help="touch this file once the subscriptions exist")
    ap.add_argument("--status-file", help="keep this JSON file updated with the matched publishers per topic")
    return ap.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Record until SIGINT / SIGTERM, ``--duration``, ``--idle-timeout`` or a write error,
    drain, close the bag (module docstring).

    Returns:
        0 when the bag was closed; 2 for an invalid ``--meta`` or an existing ``--out``.

    Raises:
        RuntimeError: writing the bag failed (from :meth:`Recorder.close`).
    """
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    args = parse_args(own)
    try:
        meta = json.loads(args.meta)
        if not isinstance(meta, dict):
            raise ValueError("not a JSON object")
    except ValueError as e:
        print(f"{NODE_NAME}: --meta: {e}", file=sys.stderr)
        return 2
    import rclpy
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    stop = threading.Event()
    reason = {"why": ""}

    def on_signal(signum, frame):  # noqa: ARG001
        reason["why"] = reason["why"] or signal.Signals(signum).name
        stop.set()

    rclpy.init(args=[NODE_NAME] + (ros_args or ["--ros-args"]), signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    node = Node(NODE_NAME)
    try:
        from rclpy.executors import SingleThreadedExecutor

        executor = SingleThreadedExecutor()
        executor.add_node(node)
        spinning = threading.Event()
        spinning.set()

        def spin():
            while spinning.is_set():
                executor.spin_once(timeout_sec=0.05)

        try:
            rec = Recorder(node, Path(args.out), args.mode, controller_node=args.controller_node, meta=meta,
                           log_time=args.log_time, profile=args.profile)
        except ValueError as e:
            print(f"{NODE_NAME}: {e}", file=sys.stderr)
            return 2
        spinner = threading.Thread(target=spin, name="executor", daemon=True)
        spinner.start()
        if args.ready_file:
            Path(args.ready_file).write_text(str(os.getpid()))
        clock0 = None
        status_t = 0.0
        while not stop.is_set():
            time.sleep(0.02)
            if args.status_file and time.monotonic() - status_t > 0.1:
                status_t = time.monotonic()
                tmp = Path(args.status_file + ".tmp")
                tmp.write_text(json.dumps({"publishers": rec.publisher_counts(), "clock_ns": rec.clock_ns,
                                           "received": {k: v.received for k, v in rec.stats.items()}}))
                tmp.replace(args.status_file)
            if rec.error is not None:
                reason["why"] = "write error"
                break
            if args.duration > 0 and rec.clock_ns >= 0:
                clock0 = rec.clock_ns if clock0 is None else clock0
                if rec.clock_ns - clock0 >= args.duration * 1e9:
                    reason["why"] = "duration"
                    break
            if args.idle_timeout > 0 and rec.last_rx and time.monotonic() - rec.last_rx > args.idle_timeout:
                reason["why"] = "idle"
                break
        # drain: keep taking until quiet (at most --drain-max s)
        t_drain = time.monotonic()
        while (rec.last_rx and time.monotonic() - rec.last_rx < args.drain
               and time.monotonic() - t_drain < args.drain_max):
            time.sleep(0.02)
        spinning.clear()
        spinner.join()
        summary = rec.close()
        executor.remove_node(node)
        if args.stats:
            Path(args.stats).write_text(json.dumps({"stop": reason["why"], "topics": summary}, indent=1))
        total = sum(s["recorded"] for s in summary.values())
        print(f"{NODE_NAME}: {total} messages in {args.out} (stop: {reason['why']})", flush=True)
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
