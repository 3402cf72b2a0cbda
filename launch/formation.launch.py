"""Launch a formation from a scenario file: the simulator, one agent per robot in its
namespace, and the recorder when ``bag`` is given; with ``simulator:=false``, the agents
only (real robots: see the README, "On real robots").

    ros2 launch formation_ros formation.launch.py scenario:=/path/to/scenario.yaml \\
        [mode:=lockstep|realtime] [bag:=run.mcap] [simulator:=true|false]

A thin wrapper over :func:`formation_ros.runner.plan_nodes`, the function that builds the
node list ``formation-ros run --processes`` starts: same nodes, same parameters (the
scenario file, then the plan's overrides).  The launch run ends when the simulator ends
its run.  :func:`launch_nodes` needs no ``launch`` package (it is what the tests check);
``launch`` and ``launch_ros`` are imported only by :func:`generate_launch_description`.
"""
from pathlib import Path

#: Launch arguments: name -> (default, description).
ARGUMENTS = {
    "scenario": (str(Path(__file__).resolve().parents[1] / "config" / "paper.yaml"),
                 "the scenario file (a ROS 2 parameters file; default: the installed config/paper.yaml)"),
    "mode": ("", "lockstep or realtime (default: the scenario's mode)"),
    "bag": ("", "record the run to this MCAP file (a recorder node); empty: no recorder"),
    "simulator": ("true", "true: start the simulator; false: agents only, for real robots (realtime)"),
}


def launch_nodes(scenario: str, mode: str = "", bag: str = "", simulator: str = "true") -> list[dict]:
    """The nodes to start, as keyword arguments of ``launch_ros.actions.Node`` (plus
    ``ends_launch``: the launch run ends when that node exits).  Raises
    ``formation_ros.core.schema.ScenarioError`` (one line) on a bad scenario or argument."""
    from formation_ros.core.scenario import load_scenario
    from formation_ros.core.schema import ScenarioError
    from formation_ros.runner import plan_nodes

    if str(simulator).lower() not in ("true", "false"):
        raise ScenarioError("simulator", f"must be true or false (got {simulator!r})")
    if mode not in ("", "lockstep", "realtime"):
        raise ScenarioError("mode", f"must be lockstep or realtime (got {mode!r})")
    sc = load_scenario(scenario)
    with_sim = str(simulator).lower() == "true"
    path = str(Path(scenario).resolve())
    out = []
    for spec in plan_nodes(sc, mode or ("realtime" if not with_sim else sc.mode), bag or None, with_sim):
        out.append(dict(package="formation_ros", executable=spec.executable, namespace=spec.namespace or None,
                        parameters=[path, dict(spec.parameters)], output="screen",
                        ends_launch=spec.executable == "simulator"))
    return out


def generate_launch_description():
    """What ``ros2 launch`` calls."""
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction, Shutdown
    from launch_ros.actions import Node

    def nodes(context):
        cfg = context.launch_configurations
        actions = []
        for kw in launch_nodes(**{name: cfg.get(name, default) for name, (default, _) in ARGUMENTS.items()}):
            if kw.pop("ends_launch"):
                kw["on_exit"] = [Shutdown(reason="the formation run is over")]
            actions.append(Node(**kw))
        return actions

    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=doc)
         for name, (default, doc) in ARGUMENTS.items()]
        + [OpaqueFunction(function=nodes)])
