"""Shared fixtures.

``ros_domain``: a ROS_DOMAIN_ID of its own for this test process (first free id of the range in
``UMVIC_ROS_DOMAIN_RANGE``, default 20-49, held by an flock on /tmp/umvic_ros_domain_<id>.lock
for the whole session) and LOCALHOST discovery, set in os.environ so that rclpy in this process
and every child process started afterwards use it. Parallel test processes never share a domain.
"""

from __future__ import annotations

import fcntl
import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))  # test helpers (plant, nodes_support)


def _domain_range() -> range:
    lo, hi = os.environ.get("UMVIC_ROS_DOMAIN_RANGE", "20-49").split("-")
    return range(int(lo), int(hi) + 1)


@pytest.fixture(scope="session")
def ros_domain():
    for i in _domain_range():
        f = open(f"/tmp/umvic_ros_domain_{i}.lock", "w")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        old = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
        os.environ["ROS_DOMAIN_ID"] = str(i)
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        try:
            yield i
        finally:
            for k, v in old.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
            fcntl.flock(f, fcntl.LOCK_UN)
            f.close()
        return
    pytest.skip(f"no free ROS domain id in {_domain_range()}")


@pytest.fixture(scope="session")
def ros_context(ros_domain):
    rclpy = pytest.importorskip("rclpy")
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        ctx.try_shutdown()
