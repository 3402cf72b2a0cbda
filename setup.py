"""ament_python package: `colcon build` on a ROS 2 install, `pip install .` on plain Python."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "formation_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml"))),
    ],
    python_requires=">=3.10",
    # ROS 2 itself is not listed here: on a ROS install it comes from the distribution
    # (package.xml); on plain Python the extra "ros" brings it from PyPI.
    install_requires=["setuptools", "numpy", "PyYAML", "mcap>=1.5", "mcap-ros2-support>=0.5"],
    extras_require={
        "ros": ["ros-jazzy-rclpy[fastrtps]", "ros-jazzy-common-interfaces"],
        "plot": ["matplotlib"],
        # colcon: the test that builds the package as a ROS 2 workspace would
        # independent MCAP readers check the recordings; colcon builds the package as ROS does
        "test": ["pytest", "rosbags", "ros-jazzy-domain-coordinator", "colcon-core", "colcon-python-setup-py",
                 "colcon-ros"],
    },
    zip_safe=True,
    maintainer="formation_ros maintainers",
    maintainer_email="maintainers@formation-ros.invalid",
    description="Decentralised formation control around a target with obstacle avoidance (ROS 2)",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "formation-ros = formation_ros.cli:main",
            # the node executables of `ros2 run formation_ros <exe>`
            "agent = formation_ros.nodes.executables:agent",
            "simulator = formation_ros.nodes.executables:simulator",
            "recorder = formation_ros.nodes.executables:recorder",
            "replay = formation_ros.nodes.executables:replay",
            "relay = formation_ros.nodes.executables:relay",
        ],
    },
)
