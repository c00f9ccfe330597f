"""The two install routes: colcon (robot PC, `ros2 run`) and the pip venv (`make venv`)."""

import importlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from catkin_pkg.package import parse_package

from nodes_support import console_scripts

ROOT = Path(__file__).resolve().parent.parent
PACKAGE_FILES = ("package.xml", "setup.py", "setup.cfg", "pyproject.toml", "resource", "umvic_ros", "config", "urdf",
                 "launch", "rviz")
REQUIRED_EXEC_DEPENDS = {
    "rclpy", "std_msgs", "std_srvs", "sensor_msgs", "geometry_msgs", "trajectory_msgs",
    "diagnostic_msgs", "python3-numpy", "python3-yaml", "pinocchio",
}


def test_package_xml_declares_the_ros_dependencies():
    pkg = parse_package(str(ROOT / "package.xml"))
    assert pkg.package_format == 3
    assert pkg.name == "umvic_ros"
    assert pkg.get_build_type() == "ament_python"
    assert REQUIRED_EXEC_DEPENDS <= {d.name for d in pkg.exec_depends}


def test_every_console_script_resolves_to_a_main():
    scripts = console_scripts()
    assert {"umvic_controller", "sea_arm_sim", "umvic_experiment", "umvic_plot", "umvic_bench", "umvic_recorder"} <= set(scripts)
    in_venv = sys.prefix != sys.base_prefix  # the pip route; colcon puts them in install/lib/umvic_ros
    for name, target in scripts.items():
        module, func = target.split(":")
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as e:
            # pip only (no rosdep key): sea_arm_sim needs mujoco; the recorder, experiments and
            # plots need rosbags; a robot PC may have neither (README, colcon test on a robot PC)
            if (e.name or "").split(".")[0] in ("mujoco", "rosbags"):
                continue
            raise
        assert callable(getattr(mod, func)), name
        if in_venv:
            assert (Path(sys.prefix) / "bin" / name).exists(), f"{name} not installed in the venv's bin"


@pytest.mark.timeout(300)
def test_colcon_build_installs_the_ros2_run_layout(tmp_path):
    """`colcon build` of the package alone: scripts in lib/umvic_ros (where `ros2 run` looks),
    config/ and urdf/ in share/umvic_ros, the ament index marker, and the installed package
    finds its data (and its parameter schema) through the ament index."""
    colcon = Path(sys.prefix) / "bin" / "colcon"
    src = tmp_path / "ws" / "src" / "umvic_ros"
    src.mkdir(parents=True)
    for name in PACKAGE_FILES:
        p = ROOT / name
        if p.is_dir():
            shutil.copytree(p, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
        else:
            shutil.copy2(p, src / name)
    ws = tmp_path / "ws"
    r = subprocess.run([str(colcon), "build"], cwd=ws, capture_output=True, text=True, timeout=280)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    inst = ws / "install" / "umvic_ros"
    for name in console_scripts():
        assert (inst / "lib" / "umvic_ros" / name).is_file(), name
    share = inst / "share" / "umvic_ros"
    assert (share / "config" / "sea_arm.yaml").is_file()
    assert (share / "urdf" / "baxter_left_arm.urdf").is_file()
    for f in ("launch/sim.launch.py", "launch/robot.launch.py", "rviz/umvic.rviz", "config/ros2_control.yaml",
              "config/baxter_hardware.yaml"):
        assert (share / f).is_file(), f
    assert (inst / "share" / "ament_index" / "resource_index" / "packages" / "umvic_ros").is_file()
    site = next(inst.glob("lib/python3*/site-packages"))
    env = dict(os.environ, PYTHONPATH=str(site), AMENT_PREFIX_PATH=str(inst))
    env.pop("UMVIC_ROS_SHARE", None)
    code = (
        "import umvic_ros, umvic_ros.paths as p\n"
        "from umvic_ros.model import ArmModel\n"
        "from umvic_ros.params import load_config_file\n"
        "print(umvic_ros.__file__); print(p.share_dir()); load_config_file(p.config_path('umvic.yaml'), ArmModel())\n"
    )
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    pkg_file, share_dir = r.stdout.split()
    assert pkg_file.startswith(str(site)), "the installed copy must be the one imported"
    assert Path(share_dir) == share
