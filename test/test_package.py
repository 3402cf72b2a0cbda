"""package.xml: every third-party module the package, its launch file and its tests import
has a dependency with a rosdep key, nothing unused is listed, and every key is one that
resolves on Jazzy."""
import ast
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: Top-level module -> its rosdep key.  Every key was looked up in ros/rosdistro (commit
#: 8468e88ccd52, 2026-08): the ROS packages in jazzy/distribution.yaml (rclpy, common_interfaces,
#: rcl_interfaces, launch, launch_ros, ament_index, ament_cmake_ros repositories), the others
#: in rosdep/python.yaml (python3-mcap does not exist there; mcap-ros2-support and
#: python3-rosbags-pip are pip keys).
KEYS = {
    "rclpy": "rclpy", "builtin_interfaces": "builtin_interfaces", "geometry_msgs": "geometry_msgs",
    "nav_msgs": "nav_msgs", "rcl_interfaces": "rcl_interfaces", "rosgraph_msgs": "rosgraph_msgs",
    "std_msgs": "std_msgs", "launch": "launch", "launch_ros": "launch_ros", "numpy": "python3-numpy",
    "yaml": "python3-yaml", "mcap": "mcap-ros2-support", "mcap_ros2": "mcap-ros2-support",
    "matplotlib": "python3-matplotlib", "pytest": "python3-pytest", "hypothesis": "python3-hypothesis", "domain_coordinator": "domain_coordinator",
    "rosbags": "python3-rosbags-pip", "ament_index_python": "ament_index_python",
    # issue #9 (not looked up in ros/rosdistro from here: common_interfaces' packages, and
    # rosdep's key for Pillow)
    "visualization_msgs": "visualization_msgs", "diagnostic_msgs": "diagnostic_msgs", "PIL": "python3-pil",
}
#: Imported but not a dependency: lark is imported only to silence its warnings, when rclpy
#: brought it (nodes/interfaces.py); helpers is the tests' own module.
NOT_DEPENDENCIES = {"formation_ros", "lark", "helpers"}
#: Test tools run as programs, not imported: colcon (test_processes builds the package).
TEST_PROGRAMS = {"python3-colcon-common-extensions"}


def imported(paths) -> set[str]:
    out = set()
    todo = [ast.parse(p.read_text()) for p in paths]
    while todo:
        for node in ast.walk(todo.pop()):
            if isinstance(node, ast.Import):
                out |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                out.add(node.module.split(".")[0])
            elif isinstance(node, ast.Constant) and isinstance(node.value, str) and "import " in node.value:
                try:  # code run in a subprocess (python -c "..."): its imports count too
                    todo.append(ast.parse(node.value))
                except SyntaxError:
                    pass
    return out - set(sys.stdlib_module_names) - NOT_DEPENDENCIES


def depends(kind: str) -> set[str]:
    return {e.text.strip() for e in ET.parse(ROOT / "package.xml").getroot().iter(kind)}


def test_run_dependencies_are_exactly_what_the_package_imports():
    mods = imported(list((ROOT / "formation_ros").rglob("*.py")) + list((ROOT / "launch").glob("*.py")))
    unknown = mods - set(KEYS)
    assert not unknown, f"no rosdep key known for {sorted(unknown)}"
    assert depends("exec_depend") == {KEYS[m] for m in mods}


def test_test_dependencies_cover_what_the_tests_import():
    mods = imported(list((ROOT / "test").glob("*.py")))
    unknown = mods - set(KEYS)
    assert not unknown, f"no rosdep key known for {sorted(unknown)}"
    missing = {KEYS[m] for m in mods} - depends("exec_depend") - depends("test_depend")
    assert not missing
    assert depends("test_depend") - {KEYS[m] for m in mods} == TEST_PROGRAMS


def test_every_key_is_a_checked_rosdep_key():
    listed = depends("exec_depend") | depends("test_depend") | depends("depend") | depends("build_depend")
    assert listed <= set(KEYS.values()) | TEST_PROGRAMS
    assert "python3-mcap" not in listed and "ament_index_python" not in depends("exec_depend")
