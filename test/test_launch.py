"""launch/formation.launch.py: the node list it would start is the one ``run --processes``
starts (runner.plan_nodes); it imports without ``launch`` (not installable here); and
``generate_launch_description`` builds the right actions against stand-ins for
``launch``/``launch_ros`` that record them."""
import importlib.util
import sys
import types
from pathlib import Path

import pytest

from formation_ros.core.schema import ScenarioError
from formation_ros.runner import plan_nodes

LAUNCH_FILE = Path(__file__).resolve().parents[1] / "launch" / "formation.launch.py"


def load_launch_file():
    spec = importlib.util.spec_from_file_location("formation_launch", LAUNCH_FILE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_launch_file_imports_without_launch():
    before = set(sys.modules)
    mod = load_launch_file()
    assert not {m for m in set(sys.modules) - before if m.split(".")[0] in ("launch", "launch_ros")}
    assert set(mod.ARGUMENTS) == {"scenario", "mode", "bag", "simulator"}
    assert Path(mod.ARGUMENTS["scenario"][0]) == LAUNCH_FILE.parents[1] / "config" / "paper.yaml"


@pytest.mark.parametrize("mode,bag,simulator", [("", "", "true"), ("realtime", "run.mcap", "true"),
                                                ("lockstep", "", "true"), ("", "", "false"),
                                                ("realtime", "run.mcap", "false")])
def test_the_launch_node_list_is_the_run_processes_plan(paper, paper_path, mode, bag, simulator):
    nodes = load_launch_file().launch_nodes(str(paper_path), mode, bag, simulator)
    with_sim = simulator == "true"
    plan = plan_nodes(paper, mode or (paper.mode if with_sim else "realtime"), bag or None, with_sim)
    assert [(n["executable"], n["namespace"]) for n in nodes] == [(s.executable, s.namespace or None) for s in plan]
    for n, spec in zip(nodes, plan):
        assert n["package"] == "formation_ros"
        assert n["parameters"] == [str(paper_path.resolve()), spec.parameters]
        assert n["ends_launch"] == (spec.executable == "simulator")
    agents = [n for n in nodes if n["executable"] == "agent"]
    assert [a["namespace"] for a in agents] == [f"/{r}" for r in paper.names]
    assert ("simulator" in [n["executable"] for n in nodes]) == with_sim
    assert ("recorder" in [n["executable"] for n in nodes]) == bool(bag)
    if not with_sim:  # real robots: odometry from (0, 0, 0) at each robot's start pose
        for a, r in zip(agents, paper.robots):
            assert a["parameters"][1]["odom_origin"] == list(r.pose)
            assert a["parameters"][1]["mode"] == "realtime"
    else:
        assert all("odom_origin" not in a["parameters"][1] for a in agents)


def test_run_processes_starts_the_plan(paper, monkeypatch):
    """run_processes starts plan_nodes' list (the launch file's) and nothing else: each
    node's command line is the scenario file, then the run's own values as a parameters
    file by node name (so they beat the scenario's sections); the simulator last, once the
    others are on the graph."""
    import subprocess

    import yaml

    from formation_ros import runner

    started = []
    state = {"over": False}

    class Stop(Exception):
        pass

    class Graph:  # every node is up at once; nothing else of the ROS graph is needed
        t = 0.0

        def __init__(self, domain):
            pass

        def spin(self, seconds):
            pass

        def nodes_up(self, names):
            return len(names)

        def close(self):
            pass

    def fake_popen(cmd, **kw):
        started.append(cmd)
        if len(started) == len(plan_nodes(paper, "realtime", None)):
            state["over"] = True  # no process is left to signal
            overrides = cmd[cmd.index("--params-file", cmd.index("--params-file") + 1) + 1]
            state["overrides"] = yaml.safe_load(open(overrides).read())
            raise Stop
        return types.SimpleNamespace(pid=0, poll=lambda: 0 if state["over"] else None,
                                     wait=lambda timeout=None: 0, returncode=None)

    monkeypatch.setattr(subprocess, "Popen", fake_popen)
    monkeypatch.setattr(runner, "_ClockWatch", Graph)
    with pytest.raises(Stop):
        runner.run_processes(paper, runner.RunOptions("realtime", domain=0))
    specs = plan_nodes(paper, "realtime", None)
    overrides = started[0][started[0].index("--params-file", started[0].index("--params-file") + 1) + 1]
    assert started == [runner.command_line(s, paper, "warn", overrides) for s in specs]
    run_values = state["overrides"]
    assert run_values["/simulator"]["ros__parameters"].pop("trajectory_file")  # the run's own file
    assert run_values == {runner.node_name(s): {"ros__parameters": s.parameters} for s in specs if s.parameters}


def test_bad_launch_arguments_are_one_line_errors(paper_path):
    mod = load_launch_file()
    with pytest.raises(ScenarioError, match="simulator: must be true or false"):
        mod.launch_nodes(str(paper_path), simulator="maybe")
    with pytest.raises(ScenarioError, match="real robots"):
        mod.launch_nodes(str(paper_path), mode="lockstep", simulator="false")


def fake_launch_modules():
    """Stand-ins for launch and launch_ros that record what the launch file builds."""
    launch = types.ModuleType("launch")
    actions = types.ModuleType("launch.actions")
    launch_ros = types.ModuleType("launch_ros")
    ros_actions = types.ModuleType("launch_ros.actions")

    class Recorded:
        def __init__(self, *args, **kwargs):
            self.args, self.kwargs = args, kwargs

    class LaunchDescription(Recorded):
        pass

    class DeclareLaunchArgument(Recorded):
        pass

    class OpaqueFunction(Recorded):
        pass

    class Shutdown(Recorded):
        pass

    class Node(Recorded):
        pass

    launch.LaunchDescription = LaunchDescription
    actions.DeclareLaunchArgument, actions.OpaqueFunction, actions.Shutdown = \
        DeclareLaunchArgument, OpaqueFunction, Shutdown
    ros_actions.Node = Node
    launch.actions, launch_ros.actions = actions, ros_actions
    return {"launch": launch, "launch.actions": actions, "launch_ros": launch_ros, "launch_ros.actions": ros_actions}


def test_generate_launch_description_builds_the_plan(paper, paper_path, monkeypatch, tmp_path):
    fakes = fake_launch_modules()
    for name, mod in fakes.items():
        monkeypatch.setitem(sys.modules, name, mod)
    desc = load_launch_file().generate_launch_description()
    entities = desc.args[0]
    declared = {e.args[0]: e.kwargs["default_value"] for e in entities if type(e).__name__ == "DeclareLaunchArgument"}
    assert set(declared) == {"scenario", "mode", "bag", "simulator"}
    opaque = [e for e in entities if type(e).__name__ == "OpaqueFunction"]
    assert len(opaque) == 1
    context = types.SimpleNamespace(launch_configurations={
        "scenario": str(paper_path), "mode": "realtime", "bag": str(tmp_path / "x.mcap"), "simulator": "true"})
    nodes = opaque[0].kwargs["function"](context)
    plan = plan_nodes(paper, "realtime", str(tmp_path / "x.mcap"))
    assert [(n.kwargs["executable"], n.kwargs["namespace"]) for n in nodes] == \
        [(s.executable, s.namespace or None) for s in plan]
    for n, spec in zip(nodes, plan):
        assert n.kwargs["parameters"] == [str(paper_path.resolve()), spec.parameters]
        ends = n.kwargs.get("on_exit")
        assert (ends is not None) == (spec.executable == "simulator")
        assert "ends_launch" not in n.kwargs
