"""Validation (DESIGN.md section 2): every rule refused, naming the field and the reason."""
import copy
import subprocess
import sys

import pytest
import yaml

from formation_ros.core.scenario import load_scenario, parse_scenario
from formation_ros.core.schema import ScenarioError


@pytest.fixture()
def doc(paper_path):
    return yaml.safe_load(paper_path.read_text())


def shared(doc):
    return doc["/**"]["ros__parameters"]


def sim(doc):
    return doc["simulator"]["ros__parameters"]


def refuse(doc, field, reason):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(doc)
    msg = str(info.value)
    assert "\n" not in msg
    assert info.value.field == field, msg
    assert reason in msg, msg
    assert isinstance(info.value, ValueError)


def test_shipped_scenarios_are_valid(root):
    for path in sorted((root / "config").glob("*.yaml")):
        sc = load_scenario(path)
        assert len(sc.robots) >= 1 and sc.duration > 0


@pytest.mark.parametrize("key", ["circle_radius", "k_a", "k_nu", "u_max", "v_max", "w_max",
                                 "control_rate", "duration", "odom_timeout", "distance_epsilon"])
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_number_refused(doc, key, bad):
    shared(doc)[key] = bad
    refuse(doc, key, "must be finite")


def test_non_finite_list_entries_refused(doc):
    d = copy.deepcopy(doc)
    shared(d)["target"] = [0.0, float("nan")]
    refuse(d, "target[1]", "finite")
    d = copy.deepcopy(doc)
    shared(d)["obstacles"]["x"] = [float("inf")]
    refuse(d, "obstacles.x[0]", "finite")
    d = copy.deepcopy(doc)
    sim(d)["initial_poses"]["robot_2"] = [1.0, 2.0, float("nan")]
    refuse(d, "simulator.initial_poses.robot_2[2]", "finite")


@pytest.mark.parametrize("value", [0.0, -0.1])
def test_circle_radius_must_be_positive(doc, value):
    shared(doc)["circle_radius"] = value
    refuse(doc, "circle_radius", "must be > 0")


def test_obstacle_radius_must_be_nonnegative(doc):
    shared(doc)["obstacles"]["radius"] = [-0.1]
    refuse(doc, "obstacles.radius[0]", "must be >= 0")


def test_zero_radius_obstacle_is_allowed(doc):
    shared(doc)["obstacles"]["radius"] = [0.0]
    assert parse_scenario(doc).law.obstacle_radii.tolist() == [0.0]


def test_control_point_offset_must_be_nonzero(doc):
    shared(doc)["control_point_offset"] = 0.0
    refuse(doc, "control_point_offset", "nonzero")
    shared(doc)["control_point_offset"] = -0.05  # a negative offset is a valid choice
    assert parse_scenario(doc).law.control_point_offset == -0.05


@pytest.mark.parametrize("key", ["k_a", "k_nu", "u_max", "v_max", "w_max", "distance_epsilon"])
@pytest.mark.parametrize("value", [0.0, -1.0])
def test_gains_and_limits_must_be_positive(doc, key, value):
    shared(doc)[key] = value
    refuse(doc, key, "must be > 0")


@pytest.mark.parametrize("value", [0.0, -50.0])
def test_rates_must_be_positive(doc, value):
    d = copy.deepcopy(doc)
    shared(d)["control_rate"] = value
    refuse(d, "control_rate", "must be > 0")
    d = copy.deepcopy(doc)
    sim(d)["simulation_rate"] = value
    refuse(d, "simulator.simulation_rate", "must be > 0")


def test_simulation_rate_must_be_a_multiple_of_control_rate(doc):
    sim(doc)["simulation_rate"] = 125.0
    refuse(doc, "simulator.simulation_rate", "integer multiple")


def test_obstacle_reaching_the_target_circle_refused(doc):
    shared(doc)["obstacles"] = {"x": [0.25], "y": [0.0], "radius": [0.15]}  # |O - C| - r = 0.10 = l
    refuse(doc, "obstacles[0]", "reaches the target circle")


def test_robot_starting_inside_an_obstacle_refused(doc):
    # control point = (1.25 - 0.05, 0) lies at the obstacle's centre (1.2, 0)
    sim(doc)["initial_poses"]["robot_3"] = [1.25, 0.0, 3.141592653589793]
    refuse(doc, "simulator.initial_poses.robot_3", "control point starts inside obstacle 0")


def test_duplicate_robot_names_refused(doc):
    shared(doc)["robots"] = ["robot_0", "robot_1", "robot_0"]
    refuse(doc, "robots", "two robots share the name 'robot_0'")


@pytest.mark.processes
def test_other_structural_errors(doc):
    d = copy.deepcopy(doc)
    shared(d)["k_a"] = 2
    refuse(d, "k_a", "floating-point")
    d = copy.deepcopy(doc)
    shared(d)["typo_gain"] = 1.0
    refuse(d, "typo_gain", "unknown key")
    d = copy.deepcopy(doc)
    del shared(d)["circle_radius"]
    refuse(d, "circle_radius", "is required")
    d = copy.deepcopy(doc)
    del sim(d)["initial_poses"]["robot_5"]
    refuse(d, "simulator.initial_poses.robot_5", "is required")
    d = copy.deepcopy(doc)
    shared(d)["obstacles"]["y"] = [0.0, 1.0]
    refuse(d, "obstacles", "same length")
    d = copy.deepcopy(doc)
    shared(d)["robots"] = ["robot 0"]
    refuse(d, "robots", "not a valid ROS name")
    d = copy.deepcopy(doc)
    d["agent"] = {"ros__parameters": {}}
    refuse(d, "agent", "unknown section")


def cli(*args):
    return subprocess.run([sys.executable, "-m", "formation_ros.cli", *args],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.processes
def test_cli_refuses_bad_scenario_with_one_line_and_exit_2(tmp_path, paper_path):
    text = paper_path.read_text().replace("circle_radius: 0.1 ", "circle_radius: -0.1 ")
    assert text != paper_path.read_text()
    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    r = cli("simulate", str(bad))
    assert r.returncode == 2
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "circle_radius: must be > 0 (got -0.1)" in lines[0]
    assert "Traceback" not in r.stderr


@pytest.mark.processes
def test_cli_missing_file_and_broken_yaml(tmp_path):
    r = cli("simulate", str(tmp_path / "nope.yaml"))
    assert r.returncode == 2 and "cannot read the file" in r.stderr and "Traceback" not in r.stderr
    broken = tmp_path / "broken.yaml"
    broken.write_text("/**:\n  ros__parameters: [\n")
    r = cli("simulate", str(broken))
    assert r.returncode == 2 and "not valid YAML" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_readme_documents_every_scenario_key(root):
    from formation_ros.core.schema import RECORDER_KEYS, SHARED_KEYS, SIMULATOR_KEYS, SIMULATOR_NODE_KEYS

    readme = (root / "README.md").read_text()
    for key in list(SHARED_KEYS) + list(SIMULATOR_KEYS) + list(SIMULATOR_NODE_KEYS) + list(RECORDER_KEYS):
        assert f"| `{key}` |" in readme, key


@pytest.mark.parametrize("key,value,reason", [
    ("cmd_vel_type", "twist_stampd", "cmd_vel_type: must be one of twist, twist_stamped"),
    ("qos.odom.reliability", "sensor", "qos.odom.reliability: must be one of auto, reliable, best_effort"),
    ("qos.cmd_vel.depth", 0, "qos.cmd_vel.depth: must be >= 1"),
    ("pose_source", "gps", "pose_source: must be one of odom, world_pose"),
    ("world_pose_topic", "/a b", "world_pose_topic: must be a ROS topic name"),
])
def test_driver_keys_are_checked(paper_path, tmp_path, key, value, reason):
    import yaml

    from formation_ros.core.scenario import load_scenario
    from formation_ros.core.schema import ScenarioError

    doc = yaml.safe_load(paper_path.read_text())
    doc["/**"]["ros__parameters"][key] = value
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(doc))
    with pytest.raises(ScenarioError) as info:
        load_scenario(bad)
    assert str(info.value).startswith(reason)


def test_odom_rate_above_simulation_rate_is_refused(paper_path, tmp_path):
    import yaml

    from formation_ros.core.scenario import load_scenario
    from formation_ros.core.schema import ScenarioError

    doc = yaml.safe_load(paper_path.read_text())
    doc["simulator"]["ros__parameters"]["odom_rate"] = 400.0
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(doc))
    with pytest.raises(ScenarioError) as info:
        load_scenario(bad)
    assert str(info.value).startswith("simulator.odom_rate: must be <= simulation_rate")
