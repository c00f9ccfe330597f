"""`colcon test` on a robot PC: the suite collects without the pip-only packages, and every
third-party package the code or the tests import is declared in package.xml by rosdep key or
named in the README as pip-only.

A robot PC with ROS 2 Jazzy from apt has what `rosdep install` puts there (package.xml) and no
MuJoCo, rosbags or mcap (no rosdep key). The first test collects the whole suite in a child
process whose imports of those packages fail (a meta-path finder raising ModuleNotFoundError, as
a missing package does): every module that needs one must skip, none may error.
"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

from catkin_pkg.package import parse_package

ROOT = Path(__file__).resolve().parent.parent

#: no rosdep key in rosdistro (rosdep/python.yaml, base.yaml): pip only, optional on a robot PC
PIP_ONLY = ("mujoco", "rosbags", "mcap", "mcap_ros2")
#: what a robot PC may lack besides them: the test packages with a rosdep key (test_depend, not
#: installed by `rosdep install --dependency-types exec`)
BLOCKED = PIP_ONLY + ("hypothesis",)
#: imported top-level name -> the rosdep key that provides it (package.xml must declare it)
ROSDEP_KEYS = {
    "numpy": "python3-numpy", "yaml": "python3-yaml", "pinocchio": "pinocchio",
    "matplotlib": "python3-matplotlib", "pytest": "python3-pytest", "hypothesis": "python3-hypothesis",
    "ament_index_python": "ament_index_python", "rclpy": "rclpy", "rcl_interfaces": "rcl_interfaces",
    "builtin_interfaces": "builtin_interfaces", "std_msgs": "std_msgs", "std_srvs": "std_srvs",
    "sensor_msgs": "sensor_msgs", "geometry_msgs": "geometry_msgs", "trajectory_msgs": "trajectory_msgs",
    "diagnostic_msgs": "diagnostic_msgs", "rosgraph_msgs": "rosgraph_msgs", "lifecycle_msgs": "lifecycle_msgs",
    "launch": "launch", "launch_ros": "launch_ros",
}
#: comes with colcon itself (the build tool), which runs `colcon test`
BUILD_TOOL = ("catkin_pkg",)

BLOCKER = """
import importlib.abc, sys
BLOCK = set(sys.argv[1].split(","))
class Missing(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCK:
            raise ModuleNotFoundError(f"No module named {name!r} (not installed)", name=name)
        return None
sys.meta_path.insert(0, Missing())
import pytest
sys.exit(pytest.main(sys.argv[2:]))
"""


def test_the_suite_collects_without_the_pip_only_packages(tmp_path):
    args = [sys.executable, "-c", BLOCKER, ",".join(BLOCKED), "--collect-only", "-q", "-rs",
            "-p", "no:hypothesispytest", "-p", "no:cacheprovider", str(ROOT / "test")]
    r = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out[-4000:]
    assert not re.search(r"\d+ errors?\b", out) and "ERROR collecting" not in out, out[-4000:]
    skipped = set(re.findall(r"SKIPPED \[\d+\] (test/\S+?\.py)", out))
    skipped |= set(re.findall(r"SKIPPED \[\d+\] (\S*test_\w+\.py)", out))
    names = {Path(s).name for s in skipped}
    # the modules that need the simulator, the bags library or hypothesis are skipped, not lost
    for module in ("test_sim.py", "test_bags.py", "test_nodes_fuzz.py", "test_experiment_dds.py"):
        assert module in names, (module, sorted(names), out[-3000:])
    # and what does not need them is still collected (model, control, params, nodes)
    collected = int(re.search(r"(\d+) tests? collected", out).group(1))
    assert collected >= 200, out[-2000:]
    for module in ("test_model.py", "test_derivatives.py", "test_umvic_law.py", "test_nodes_loop.py"):
        assert f"{module}::" in out, module


def _third_party_imports() -> dict[str, set[str]]:
    """Top-level names imported (or importorskip-ed) anywhere in umvic_ros/ and test/ -> files."""
    local = {p.stem for p in (ROOT / "test").glob("*.py")} | {"umvic_ros"}
    found: dict[str, set[str]] = {}
    for base in ("umvic_ros", "test"):
        for p in sorted((ROOT / base).rglob("*.py")):
            for node in ast.walk(ast.parse(p.read_text())):
                names = []
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                elif (isinstance(node, ast.Call) and getattr(node.func, "attr", "") in ("importorskip", "import_module")
                      and node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
                    names = [node.args[0].value]
                for n in names:
                    top = n.split(".")[0]
                    if top not in sys.stdlib_module_names and top not in local and top != "__future__":
                        found.setdefault(top, set()).add(str(p.relative_to(ROOT)))
    return found


def test_every_import_is_declared_by_rosdep_key_or_named_pip_only():
    pkg = parse_package(str(ROOT / "package.xml"))
    declared = {d.name for d in pkg.exec_depends + pkg.test_depends + pkg.build_depends}
    readme = (ROOT / "README.md").read_text()
    missing = []
    for top, files in sorted(_third_party_imports().items()):
        if top in PIP_ONLY or top in BUILD_TOOL:
            continue
        key = ROSDEP_KEYS.get(top)
        if key is None or key not in declared:
            missing.append(f"{top} ({key or 'no key listed here'}) imported by {sorted(files)[:3]}")
    assert not missing, "\n".join(missing)
    # the pip-only ones are named in the README's robot-PC test section, with how to get them
    section = readme.split("### colcon test on a robot PC", 1)
    assert len(section) == 2, "README: no '### colcon test on a robot PC' section"
    text = section[1].split("\n#", 1)[0]
    for name in ("mujoco", "rosbags", "mcap", "mcap-ros2-support"):
        assert name in text, name


def test_package_xml_declares_matplotlib_and_the_test_tools():
    pkg = parse_package(str(ROOT / "package.xml"))
    assert "python3-matplotlib" in {d.name for d in pkg.exec_depends}      # umvic_plot
    tests = {d.name for d in pkg.test_depends}
    assert {"python3-pytest", "python3-pytest-timeout", "python3-hypothesis"} <= tests
    # setup.cfg's pytest timeout needs pytest-timeout (declared above)
    assert re.search(r"^timeout\s*=", (ROOT / "setup.cfg").read_text(), re.M)
