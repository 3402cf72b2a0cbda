"""The walls between the rooms (README, "Layout"): core/ and recording/ work with no ROS
at all, and no node module imports another node module."""
import ast
import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "formation_ros"

#: Importing any of these fails in the subprocess below, as on a laptop with no ROS.
ROS_MODULES = ["rclpy", "rcl_interfaces", "builtin_interfaces", "geometry_msgs", "nav_msgs", "std_msgs",
               "rosgraph_msgs", "sensor_msgs", "visualization_msgs", "diagnostic_msgs", "rosidl_parser",
               "rpyutils", "ament_index_python"]

NO_ROS = f"""
import importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {ROS_MODULES!r}:
            raise ImportError("ROS is not installed here: " + name)
sys.meta_path.insert(0, Block())
"""


def pure_modules(room):
    return sorted("formation_ros." + ".".join(p.relative_to(PKG.parent).with_suffix("").parts[1:])
                  for p in (PKG / room).rglob("*.py"))


@pytest.mark.processes
def test_core_and_recording_import_and_score_a_bag_without_ros(tmp_path, paper):
    """Every module of core/ and recording/ imports with ROS made unimportable, and a real
    recording (written here with rclpy) is read, decoded, scored and animated there (what
    ``report``, ``plot`` and ``animate`` do), and a Foxglove layout is written."""
    from helpers import odom_msg
    from rclpy.serialization import serialize_message

    from formation_ros.core.simulation import simulate
    from formation_ros.recording.bag import SCENARIO_ATTACHMENT, BagWriter

    traj = simulate(paper)
    k = paper.substeps
    bag = tmp_path / "run.mcap"
    w = BagWriter(bag)
    w.attach(SCENARIO_ATTACHMENT, paper.text.encode(), "application/yaml", 0)
    for name in paper.names:
        w.add_channel(f"/{name}/odom", "nav_msgs/msg/Odometry")
    for step, poses in enumerate(traj.poses[::k]):
        ns = step * 20_000_000
        for name, (x, y, th) in zip(paper.names, poses):
            w.write(f"/{name}/odom", serialize_message(odom_msg(float(x), float(y), float(th), ns)), ns, ns)
    w.close()

    modules = pure_modules("core") + pure_modules("recording")
    assert "formation_ros.core.law.pipeline" in modules and "formation_ros.recording.recorded" in modules
    script = NO_ROS + f"""
import importlib, json
for m in {modules!r} + ["formation_ros.core", "formation_ros.recording", "formation_ros.plot",
                         "formation_ros.animate", "formation_ros.layout"]:
    importlib.import_module(m)
from formation_ros.animate import animate_run
from formation_ros.core.metrics import score_poses
from formation_ros.layout import write_layout
from formation_ros.recording.recorded import load_recorded_run
run = load_recorded_run({str(bag)!r})
rep = score_poses(run.times, run.poses, run.names, run.scenario)
a = animate_run({str(tmp_path / "run.gif")!r}, run.times, run.poses, run.names, run.scenario.law, fps=2, speed=5)
write_layout(run.scenario, {str(tmp_path / "layout.json")!r})
print(json.dumps(rep.to_dict()))
from formation_ros.cli import main  # the command line's report and plot, too
assert main(["report", {str(bag)!r}, "--strict"]) == 0, "report"
assert main(["plot", {str(bag)!r}, "-o", {str(tmp_path / "run.png")!r}]) == 0, "plot"
assert not any(name.split(".")[0] in {ROS_MODULES!r} for name in sys.modules)
"""
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    import json

    from PIL import Image

    with Image.open(tmp_path / "run.gif") as im:
        assert im.n_frames == 11  # 25 s at 5x, 2 fps
    assert "/robot_0/trail" in (tmp_path / "layout.json").read_text()

    from formation_ros.core.metrics import score_poses

    ref = score_poses(traj.times[::k], traj.poses[::k], traj.names, paper).to_dict()
    assert (tmp_path / "run.png").stat().st_size > 10_000
    got = json.loads(r.stdout.splitlines()[0])
    assert {c: v["pass"] for c, v in got["claims"].items()} == {c: v["pass"] for c, v in ref["claims"].items()}
    assert all(v["pass"] for v in got["claims"].values())
    for a, b in zip(got["robots"], ref["robots"], strict=True):
        assert a["name"] == b["name"] and a["side_changes"] == b["side_changes"]
        for key in ("min_clearance", "final_radius_error", "convergence_time"):
            assert a[key] == pytest.approx(b[key], abs=1e-9), key


@pytest.mark.processes
def test_the_no_ros_check_does_block_ros(tmp_path):
    r = subprocess.run([sys.executable, "-c", NO_ROS + "import formation_ros.nodes.agent"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode != 0 and "ROS is not installed here: " in r.stderr


NODE_MODULES = {"agent", "simulator", "recorder", "replay", "relay"}


def imported_modules(path: Path, text: str | None = None) -> set[str]:
    """Every module a file (or ``text`` standing for it) imports, as absolute names
    (relative imports resolved)."""
    package = "formation_ros." + ".".join(path.relative_to(PKG).with_suffix("").parts[:-1])
    package = package.rstrip(".")
    out = set()
    for node in ast.walk(ast.parse(path.read_text() if text is None else text)):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)
    return out


def test_no_node_module_imports_another_node_module():
    for name in sorted(NODE_MODULES):
        others = {f"formation_ros.nodes.{o}" for o in NODE_MODULES - {name}}
        found = imported_modules(PKG / "nodes" / f"{name}.py") & others
        assert not found, f"nodes/{name}.py imports {sorted(found)}"


def test_the_rooms_import_only_downwards():
    """core imports nothing else of the package; recording only core; nodes only core,
    recording and themselves."""
    allowed = {"core": {"core"}, "recording": {"core", "recording"}, "nodes": {"core", "recording", "nodes"}}
    for room, ok in allowed.items():
        for path in (PKG / room).rglob("*.py"):
            for mod in imported_modules(path):
                parts = mod.split(".")
                if parts[0] == "formation_ros" and len(parts) > 1 and parts[1] not in ("__version__",):
                    assert parts[1] in ok, f"{path.relative_to(PKG)} imports {mod}"


def test_the_import_checker_sees_a_sideways_import():
    """The checker is not blind: sibling imports in either form are found."""
    agent = PKG / "nodes" / "agent.py"
    for line in ("from .simulator import SimulatorNode", "from . import recorder",
                 "import formation_ros.nodes.replay", "from ..nodes.simulator import SIM_KEYS"):
        found = imported_modules(agent, agent.read_text() + "\n" + line + "\n")
        assert found & {f"formation_ros.nodes.{o}" for o in ("simulator", "recorder", "replay")}, line
