"""Executor and real-time set-up, and the one ``main`` both nodes run.

``make_executor()``: the EventsExecutor where rclpy has one, else the SingleThreadedExecutor
(why: docs/decisions/events-executor.md). ``set_realtime(priority, cpu)``: SCHED_FIFO and CPU
affinity of the calling thread, where permitted. ``run_node``: init, the node, the executor,
``gc.freeze`` after start-up (docs/decisions/gc-freeze.md), spin until shutdown, clean up.
"""

from __future__ import annotations

import os
import sys
from typing import Callable

import rclpy

from umvic_ros.nodes import profiling


def set_realtime(priority: int, cpu: int) -> str:
    """SCHED_FIFO ``priority`` (1-99; 0: do not try) and affinity to ``cpu`` (-1: none) for the
    calling thread, where permitted. Never raises: a refusal is reported in the result.

    Returns:
        What happened, for the diagnostics, e.g. ``"cpu 1, SCHED_FIFO 50"``,
        ``"SCHED_FIFO refused (Operation not permitted)"`` or ``"not requested"``.
    """
    done = []
    if cpu >= 0:
        try:
            os.sched_setaffinity(0, {cpu})
            done.append(f"cpu {cpu}")
        except OSError as e:
            done.append(f"affinity refused ({e.strerror})")
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            done.append(f"SCHED_FIFO {priority}")
        except (OSError, AttributeError) as e:
            done.append(f"SCHED_FIFO refused ({getattr(e, 'strerror', e)})")
    return ", ".join(done) or "not requested"


def wants_help(argv) -> bool:
    """Whether a node's command line asks for its help (``-h`` or ``--help`` before any
    ``--ros-args``)."""
    argv = list(argv)
    if "--ros-args" in argv:
        argv = argv[: argv.index("--ros-args")]
    return "-h" in argv or "--help" in argv


def make_executor():
    """A new executor: rclpy's EventsExecutor (``rclpy.experimental``) where it exists, else a
    SingleThreadedExecutor."""
    try:
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    except ImportError:  # older rclpy
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor()


def spin_until_shutdown(executor, done: Callable[[], bool] = lambda: False) -> None:
    """``executor.spin_once`` (0.1 s timeout) in a loop until rclpy shuts down or ``done()`` is
    true. A loop instead of ``executor.spin()``: the EventsExecutor.spin() of the Jazzy wheels
    runs no callbacks."""
    while rclpy.ok() and not done():
        executor.spin_once(timeout_sec=0.1)


def run_node(make_node: Callable, args=None, *, run: Callable | None = None, finish: Callable | None = None) -> int:
    """Run a node process: ``rclpy.init(args)``, ``profiling.start()``, ``make_node()``, the
    executor with the node, ``gc.freeze``, then ``run(node, executor)`` (default: spin until
    shutdown), then ``finish(node)``, ``destroy_node`` and ``profiling.stop()`` on any way out.

    Returns:
        The exit code: 0, or 2 when ``make_node()`` raised SystemExit (its message is printed
        to stderr: invalid parameters). KeyboardInterrupt and rclpy's
        ExternalShutdownException (SIGINT/SIGTERM) end the run normally.

    Raises:
        Any other exception of ``make_node``, ``run`` or ``finish`` (and a SystemExit once the
        node exists).
    """
    rclpy.init(args=args)
    profiling.start()
    node = None
    try:
        node = make_node()
        executor = make_executor()
        executor.add_node(node)
        profiling.freeze_heap()
        (run or (lambda n, ex: spin_until_shutdown(ex)))(node, executor)
    except KeyboardInterrupt:
        pass
    except SystemExit as e:
        if node is None:
            print(e, file=sys.stderr)
            rclpy.try_shutdown()
            profiling.stop()
            return 2
        raise
    except Exception as e:  # rclpy.executors.ExternalShutdownException on SIGINT/SIGTERM
        if type(e).__name__ != "ExternalShutdownException":
            raise
    finally:
        if node is not None:
            if finish is not None:
                finish(node)
            node.destroy_node()
        profiling.stop()
        rclpy.try_shutdown()
    return 0
