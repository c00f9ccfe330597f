"""Opt-in cProfile of a node process, every thread (for ``umvic_bench loop --profile``),
and ``freeze_heap`` (the nodes call it once their start-up is done).

``UMVIC_PROFILE=PREFIX`` in a node's environment: ``start()`` profiles the calling thread and,
through ``threading.setprofile``, every thread started afterwards (cProfile of Python 3.11
profiles only the thread that enabled it); ``stop()`` writes ``PREFIX.<script>.<thread name>.prof``
(pstats files). Without the variable both are no-ops, so the nodes pay nothing.
Profiling slows the profiled code (every call is hooked): use it for what dominates, not for
timings.
"""

from __future__ import annotations

import os
import sys
import threading
from pathlib import Path

_profiles: list = []  # (thread name, cProfile.Profile)
_lock = threading.Lock()


def _enable_here() -> None:
    import cProfile

    p = cProfile.Profile()
    with _lock:
        _profiles.append((threading.current_thread().name, p))
    p.enable()


def _on_thread_start(frame, event, arg):  # the first profile event of a new thread
    _enable_here()  # replaces this hook by cProfile's for this thread


def start() -> bool:
    """Profile this thread and every thread started later when ``UMVIC_PROFILE`` is set;
    returns whether profiling started."""
    if not os.environ.get("UMVIC_PROFILE"):
        return False
    threading.setprofile(_on_thread_start)
    _enable_here()
    return True


def stop() -> list[str]:
    """Stop every profile and write it (``PREFIX.<script>.<thread>.prof``, pstats format);
    returns their paths ([] without ``UMVIC_PROFILE``)."""
    prefix = os.environ.get("UMVIC_PROFILE")
    if not prefix:
        return []
    threading.setprofile(None)
    out = []
    with _lock:
        for name, p in _profiles:
            p.disable()
            path = f"{prefix}.{Path(sys.argv[0]).stem}.{name}.prof"
            p.dump_stats(path)
            out.append(path)
        _profiles.clear()
    return out


def freeze_heap() -> None:
    """Collect once, then move every object of the start-up (models, MuJoCo, messages, modules)
    into the collector's permanent generation (``gc.freeze``): a full collection then scans only
    what the loop allocated since, instead of the whole heap (docs/decisions/gc-freeze.md)."""
    import gc

    gc.collect()
    gc.freeze()
