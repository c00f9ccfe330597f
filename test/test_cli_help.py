"""``--help`` on every console script prints its usage and exits 0 without starting anything; the
nodes list their parameters with the descriptions: umvic_controller every key of the schema,
sea_arm_sim every parameter it declares."""

from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import pytest

from nodes_support import console_scripts
from umvic_ros.params.schema import PARAMS

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.prefix) / "bin"


def scripts() -> list[str]:
    return sorted(console_scripts())


#: pip-only packages (no rosdep key) a console script may need; a robot PC may lack them
PIP_ONLY = ("mujoco", "rosbags")


def help_of(script: str, flag: str = "--help") -> str:
    exe = BIN / script
    if not exe.exists():
        pytest.skip(f"{script} is not installed in {BIN} (make venv)")
    try:
        importlib.import_module(console_scripts()[script].split(":")[0])
    except ModuleNotFoundError as e:
        if (e.name or "").split(".")[0] in PIP_ONLY:
            pytest.skip(f"{script} needs {e.name} (pip only)")
        raise
    r = subprocess.run([str(exe), flag], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 0, (script, r.returncode, r.stderr[-2000:])
    assert r.stdout.startswith("usage:"), (script, r.stdout[:500])
    return r.stdout


@pytest.mark.parametrize("script", scripts())
def test_help_prints_usage_and_exits_0(script):
    help_of(script)


def test_the_controller_help_lists_the_schema():
    out = help_of("umvic_controller", "-h")
    assert "ros2 lifecycle set /umvic_controller configure" in out
    lines = out.splitlines()
    for key, p in PARAMS.items():
        i = next((k for k, line in enumerate(lines) if line.startswith(f"  {key} (")), None)
        assert i is not None, key
        words = " ".join(x.strip() for x in lines[i + 1:i + 4])
        assert p.description.split()[0] in words, (key, words)
    assert "safety.torque_rate_max (double, default 50000.0, runtime)" in out


def test_the_simulator_help_lists_its_parameters():
    out = help_of("sea_arm_sim")
    from umvic_ros.sim.parameters import SIM_PARAMETERS

    for d in SIM_PARAMETERS:
        assert f"\n  {d.name} ({d.ros_type}, default " in out, d.name
    assert "--export-mjcf" in out
