"""ament_python package umvic_ros.

On a robot PC (ROS 2 Jazzy from apt): rosdep install --from-paths src -y && colcon build, then
``ros2 run umvic_ros <script>``. Dependencies are declared in package.xml (rosdep keys); they are
deliberately not install_requires, so colcon never tries to pip-install ROS packages. The pip
route (`make venv`) installs them from requirements.txt instead.
"""

from glob import glob

from setuptools import find_packages, setup

package_name = "umvic_ros"

data_files = [
    ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
    ("share/" + package_name, ["package.xml"]),
    ("share/" + package_name + "/urdf", glob("urdf/*.urdf")),
    ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
    ("share/" + package_name + "/rviz", glob("rviz/*.rviz")),
    ("share/" + package_name + "/config", glob("config/*.yaml")),
]
for sub in ("worlds", "experiments", "controllers"):
    files = glob(f"config/{sub}/*.yaml")
    if files:
        data_files.append((f"share/{package_name}/config/{sub}", files))

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    package_data={"umvic_ros.params": ["schema.yaml"]},
    data_files=data_files,
    install_requires=["setuptools"],
    extras_require={
        # pip route only; on a robot PC these come from package.xml / rosdep
        "core": ["numpy", "PyYAML", "pin"],
        "sim": ["mujoco"],
        "bags": ["rosbags", "matplotlib"],
    },
    zip_safe=False,
    maintainer="umvic_ros maintainers",
    maintainer_email="umvic-ros@example.com",
    description="UMVIC power-shaping tracking and variable impedance control for series-elastic arms",
    license="BSD-3-Clause",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "umvic_controller = umvic_ros.nodes.controller_node:main",
            "sea_arm_sim = umvic_ros.nodes.sim_node:main",
            "umvic_experiment = umvic_ros.experiments.cli:main",
            "umvic_plot = umvic_ros.plots.cli:main",
            "umvic_bench = umvic_ros.bench.cli:main",
            "umvic_report = umvic_ros.report.cli:main",
            "umvic_recorder = umvic_ros.nodes.recorder:main",
        ],
    },
)
