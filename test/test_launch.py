"""launch/*.launch.py start what umvic_experiment starts (umvic_ros/experiments/runner.py).

The comparisons with the runner import it, which needs rosbags (pip only): without it they skip;
the parse of robot.launch.py, package.xml and the loading of the files do not need it.

Where launch_ros imports (a robot PC), each file's LaunchDescription is loaded and its Node
actions compared with the parsed ones. Everywhere, the files are parsed (ast, nothing imported)
and compared with the runner's source and setup.py: the executables are the console scripts of
the modules the runner starts, the simulator gets every parameter the runner gives it (but the
ones listed in SIM_DEFAULTED), the controller a parameter file plus use_sim_time, controller,
loop.mode and autostart, the recorder the runner's flags; robot.launch.py is a LifecycleNode
remapping exactly the controller's relative state and command topics. package.xml declares the
packages the launch files start.
"""

from __future__ import annotations

import ast
import importlib.util
from pathlib import Path

import pytest
from catkin_pkg.package import parse_package

from nodes_support import console_scripts as all_scripts
from umvic_ros.runtime import topics as T

ROOT = Path(__file__).resolve().parents[1]
CONTROLLER_NODE = "umvic_controller"  # umvic_ros.experiments.config.CONTROLLER_NODE (checked below)
SIM, ROBOT = ROOT / "launch" / "sim.launch.py", ROOT / "launch" / "robot.launch.py"
#: simulator parameters the runner sets that the launch leaves at the node's default, and why
SIM_DEFAULTED = {"joints": "the simulator's default is the model's joint order, the controller's too",
                 "world_overrides": "experiment variants only"}
#: controller parameters the runner writes into its file that the launch sets on top of its file
CONTROLLER_SET = {"use_sim_time", "controller", "loop.mode", "autostart"}
RECORDER_FLAGS = {"--out", "--mode", "--controller-node"}


def _name(f: ast.AST) -> str | None:
    return f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None


def _consts(tree: ast.Module) -> dict[str, object]:
    out = {}
    for st in tree.body:
        if isinstance(st, ast.Assign) and len(st.targets) == 1 and isinstance(st.targets[0], ast.Name):
            try:
                out[st.targets[0].id] = ast.literal_eval(st.value)
            except ValueError:
                pass
    return out


def _value(node: ast.AST, consts: dict):
    """A literal, a module constant, else the marker '<expr>'."""
    if isinstance(node, ast.Name) and node.id in consts:
        return consts[node.id]
    try:
        return ast.literal_eval(node)
    except ValueError:
        return "<expr>"


def launch_nodes(path: Path) -> list[dict]:
    """Node / LifecycleNode calls of a launch file: kind, package, executable, name, the keys of
    the dict literals in ``parameters`` and the number of other entries (files), the ``--flags``
    of ``arguments``, the remapped names, whether it has a condition."""
    tree = ast.parse(path.read_text())
    consts = _consts(tree)
    nodes = []
    for call in ast.walk(tree):
        if not (isinstance(call, ast.Call) and _name(call.func) in ("Node", "LifecycleNode")):
            continue
        kw = {k.arg: k.value for k in call.keywords}
        params, files = set(), 0
        for item in getattr(kw.get("parameters"), "elts", []):
            if isinstance(item, ast.Dict):
                params |= {_value(k, consts) for k in item.keys}
            else:
                files += 1
        args = [_value(a, consts) for a in getattr(kw.get("arguments"), "elts", [])]
        nodes.append({"kind": _name(call.func), "package": _value(kw["package"], consts),
                      "executable": _value(kw["executable"], consts),
                      "name": _value(kw["name"], consts) if "name" in kw else None,
                      "params": params, "param_files": files,
                      "flags": {a for a in args if isinstance(a, str) and a.startswith("--")},
                      "remaps": {_value(t.elts[0], consts) for t in getattr(kw.get("remappings"), "elts", [])},
                      "conditional": "condition" in kw})
    return nodes


@pytest.fixture(scope="module")
def runner():
    return pytest.importorskip("umvic_ros.experiments.runner", reason="the runner needs rosbags (pip only)")


def runner_commands(runner) -> dict[str, dict]:
    """From runner.py's source: per ``node_command(script, module)`` call, the module and the
    ``--flags`` of the argument list added to it (``node_command(...) + [...]``)."""
    tree = ast.parse(Path(runner.__file__).read_text())
    out: dict[str, dict] = {}
    for node in ast.walk(tree):
        call, extra = node, None
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add) and isinstance(node.left, ast.Call):
            call, extra = node.left, node.right
        if not (isinstance(call, ast.Call) and _name(call.func) == "node_command"):
            continue
        script, module = ast.literal_eval(call.args[0]), ast.literal_eval(call.args[1])
        entry = out.setdefault(script, {"module": module, "flags": set()})
        if isinstance(extra, ast.List):
            entry["flags"] |= {e.value for e in extra.elts if isinstance(e, ast.Constant) and
                               isinstance(e.value, str) and e.value.startswith("--")}
    return out


def console_scripts() -> dict[str, str]:
    """setup.py's console_scripts: name -> module."""
    return {name: target.split(":")[0] for name, target in all_scripts().items()}


def by_name(nodes):
    return {n["name"]: n for n in nodes}


def test_sim_launch_starts_what_the_runner_starts(runner):
    from umvic_ros.experiments.config import CONTROLLER_NODE as RUNNERS_NODE
    from umvic_ros.experiments.config import controller_parameters, load_experiment

    assert RUNNERS_NODE == CONTROLLER_NODE
    nodes = by_name(launch_nodes(SIM))
    rc, scripts = runner_commands(runner), console_scripts()
    sim, ctl = nodes[runner.SIM_NODE], nodes[CONTROLLER_NODE]
    ours = [n for n in nodes.values() if n["package"] == "umvic_ros"]
    for node in ours:
        assert node["executable"] in scripts, f"{node['executable']} is not a console script of setup.py"
    for script, entry in rc.items():  # the same console scripts, for the runner's modules
        assert scripts[script] == entry["module"], script
    assert {n["executable"] for n in ours} == set(rc)
    exp = load_experiment("smoke")
    sim_keys = set(runner._sim_parameters(exp, ["j"]))
    missing = sim_keys - sim["params"] - set(SIM_DEFAULTED)
    assert not missing, f"sim parameters the runner sets but the launch does not: {missing}"
    assert ctl["param_files"] == 1 and ctl["params"] == CONTROLLER_SET
    ctl_params = controller_parameters(exp)
    assert ctl_params["autostart"] is True and ctl_params["loop"]["mode"] == "state_triggered"
    rsp = nodes["robot_state_publisher"]  # TF for RViz, on the sim clock
    assert rsp["package"] == rsp["executable"] == "robot_state_publisher"
    assert rsp["params"] == {"robot_description", "use_sim_time"}


def test_sim_launch_records_with_the_runners_recorder(runner):
    rec = by_name(launch_nodes(SIM))["umvic_recorder"]
    rc = runner_commands(runner)
    assert rec["package"] == "umvic_ros" and rec["executable"] == "umvic_recorder" and rec["conditional"]
    assert RECORDER_FLAGS <= rc["umvic_recorder"]["flags"] and RECORDER_FLAGS <= rec["flags"]
    assert console_scripts()["umvic_recorder"] == rc["umvic_recorder"]["module"]


def test_robot_launch_is_the_managed_controller_with_remaps():
    (ctl,) = [n for n in launch_nodes(ROBOT) if n["executable"] == "umvic_controller"]
    assert ctl["kind"] == "LifecycleNode" and ctl["name"] == CONTROLLER_NODE and ctl["package"] == "umvic_ros"
    assert ctl["param_files"] == 1 and ctl["params"] == {"autostart"}
    inputs = {s.name for s in (T.JOINT_STATES, T.MOTOR_STATES, T.WRENCH, T.TORQUE_COMMAND)}
    assert ctl["remaps"] == inputs, "remap exactly the controller's relative state and command topics"
    assert '"ros2_control.yaml"' in ROBOT.read_text()


def test_package_xml_declares_what_the_launch_files_start():
    pkg = parse_package(str(ROOT / "package.xml"))
    deps = {d.name for d in pkg.exec_depends}
    started = {n["package"] for p in (SIM, ROBOT) for n in launch_nodes(p)} - {"umvic_ros"}
    assert started <= deps, started - deps
    assert {"launch", "launch_ros", "lifecycle_msgs"} <= deps


@pytest.mark.skipif(importlib.util.find_spec("launch_ros") is None, reason="launch_ros not installed (pip route)")
@pytest.mark.parametrize("path", [SIM, ROBOT], ids=lambda p: p.name)
def test_launch_description_loads(path):
    from launch.launch_description_sources import get_launch_description_from_python_launch_file
    from launch_ros.actions import Node

    ld = get_launch_description_from_python_launch_file(str(path))
    parsed = {(n["package"], n["executable"]) for n in launch_nodes(path)} - {("robot_state_publisher",
                                                                            "robot_state_publisher")}
    loaded = {(n.node_package, n.node_executable) for n in ld.entities if isinstance(n, Node)}
    assert loaded == parsed  # robot_state_publisher comes from an OpaqueFunction, at launch time
