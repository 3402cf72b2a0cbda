"""ament_python package: `colcon build` on a ROS 2 install, `pip install .` on plain Python."""
import sys
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "formation_ros"
NODES = ("agent", "simulator", "recorder", "replay", "relay")
# colcon (ament_python) installs with `setup.py ... install` or `setup.py develop`, into
# lib/formation_ros (setup.cfg), where `ros2 run formation_ros agent` finds the node
# executables by their short names.  pip builds a wheel instead (PEP 517) and puts the
# scripts on PATH, where short names like `agent` would be anyone's: there they carry the
# package prefix (`formation-ros-agent`).
ROS_INSTALL = bool({"install", "develop"} & set(sys.argv[1:]))
NODE_SCRIPT = "{}" if ROS_INSTALL else "formation-ros-{}"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml") + glob("config/*.json"))),
        (f"share/{PACKAGE}/launch", sorted(glob("launch/*.launch.py"))),
    ],
    python_requires=">=3.10",
    # ROS 2 itself is not listed here: on a ROS install it comes from the distribution
    # (package.xml); on plain Python the extra "ros" brings it from PyPI.
    install_requires=["setuptools", "numpy", "PyYAML", "mcap>=1.5", "mcap-ros2-support>=0.5"],
    extras_require={
        "ros": ["ros-jazzy-rclpy[fastrtps]", "ros-jazzy-common-interfaces"],
        "plot": ["matplotlib"],
        # independent MCAP readers check the recordings (rosbags); property-based fuzzing (hypothesis); colcon: the test that builds the package as a ROS 2 workspace would (`colcon build
        # --packages-select` needs colcon-package-selection, `install/setup.bash` colcon-bash)
        "test": ["pytest", "hypothesis", "rosbags", "ros-jazzy-domain-coordinator", "colcon-core", "colcon-python-setup-py",
                 "colcon-ros", "colcon-package-selection", "colcon-bash", "colcon-library-path"],
    },
    zip_safe=True,
    maintainer="formation_ros maintainers",
    maintainer_email="maintainers@formation-ros.invalid",
    description="Decentralised formation control around a target with obstacle avoidance (ROS 2)",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "formation-ros = formation_ros.cli:main",
            # the node executables of `ros2 run formation_ros <exe>` (see NODE_SCRIPT)
            *(f"{NODE_SCRIPT.format(n)} = formation_ros.nodes.executables:{n}" for n in NODES),
        ],
    },
)
