"""The nodes over DDS, in-process, private contexts, deadlines (never blind sleeps)."""
import math

import numpy as np
import yaml
import pytest
from geometry_msgs.msg import Twist
from helpers import AGENT_PARAMS, odom_msg, params, realtime_scenario, spin_for, wait_for
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter

from formation_ros.core.metrics import score
from formation_ros.core.simulation import simulate
from formation_ros.nodes.agent import AgentNode
from formation_ros.nodes.interfaces import QOS
from formation_ros.nodes.simulator import SimulatorNode
from formation_ros.runner import RunOptions, run_in_process


@pytest.mark.parametrize("executor", ["events", "single"])
def test_lockstep_over_dds_matches_headless(paper, domain_id, executor):
    sc = paper if executor == "events" else paper.with_values(duration=3.0)
    res = run_in_process(sc, RunOptions("lockstep", domain=domain_id, executor=executor))
    ref = simulate(sc)
    assert res.poses.shape == ref.poses.shape
    assert np.max(np.abs(res.poses[..., :2] - ref.poses[..., :2])) < 1e-9
    np.testing.assert_array_equal(res.times, ref.times)
    if executor == "events":
        rep = score(res.times, res.control_points(0.05), res.names, sc.law, sc.min_clearance,
                    sc.radius_tolerance)
        assert rep.passed, rep.format_table()
        assert all(r.min_clearance > 0.2 and r.final_radius_error < 1e-3 for r in rep.robots)


@pytest.mark.realtime
def test_realtime_run_converges(domain_id):
    sc = realtime_scenario()
    res = run_in_process(sc, RunOptions(domain=domain_id))
    assert res.mode == "realtime"
    assert res.times[-1] >= sc.duration
    # real time: about simulation_rate samples per second of run
    assert len(res.times) > 0.5 * sc.duration * sc.simulation_rate
    rep = score(res.times, res.control_points(0.05), res.names, sc.law, 0.0, 1e-3)
    assert rep.passed, rep.format_table()
    assert all(r.min_clearance > 0.0 for r in rep.robots)


def realtime_agent_with_probe(ros, odom_timeout):
    """A real-time agent on /r and a probe node in the robot's place: odometry at 20 Hz
    while ``feeding["on"]``, every command collected in ``cmds`` as (v, w).  The probe's
    robot never moves, so the agent must not predict it forward (no delay compensation)."""
    agent = ros.add(AgentNode(context=ros.context, namespace="/r", parameter_overrides=params(
        **AGENT_PARAMS, mode="realtime", control_rate=20.0, odom_timeout=odom_timeout,
        delay_compensation=False)))
    probe = ros.probe()
    cmds = []
    probe.create_subscription(Twist, "/r/cmd_vel", lambda m: cmds.append((m.linear.x, m.angular.z)), QOS)
    pub = probe.create_publisher(Odometry, "/r/odom", QOS)
    feeding = {"on": True}
    # stamped now: the agent ignores odometry older than odom_timeout
    probe.create_timer(0.05, lambda: feeding["on"] and pub.publish(
        odom_msg(2.0, 0.5, math.pi, probe.get_clock().now().nanoseconds)))
    return agent, probe, cmds, feeding, ros.executor


@pytest.mark.realtime
def test_agent_with_stale_odometry_commands_zero_then_resumes(ros):
    agent, probe, cmds, feeding, ex = realtime_agent_with_probe(ros, odom_timeout=0.3)
    wait_for(ex, lambda: sum(1 for c in cmds if c != (0.0, 0.0)) >= 5, what="commands from fresh odometry")
    assert all(math.isfinite(v) and math.isfinite(w) and abs(v) > 0.1 for v, w in cmds)
    feeding["on"] = False
    n_before = len(cmds)
    wait_for(ex, lambda: (0.0, 0.0) in cmds[n_before:], what="a zero Twist after odom_timeout")
    assert agent.stopped
    n_zero = len(cmds)
    spin_for(ex, 1.0)  # 20 control periods: it must stay silent while it waits
    assert len(cmds) == n_zero
    assert cmds[n_zero - 1] == (0.0, 0.0) and cmds.count((0.0, 0.0)) == 1
    feeding["on"] = True
    wait_for(ex, lambda: len(cmds) > n_zero + 2, what="commands after odometry came back")
    assert not agent.stopped and cmds[-1] != (0.0, 0.0)


def test_agent_drops_non_finite_odometry(ros):
    agent = ros.add(AgentNode(context=ros.context, namespace="/r",
                              parameter_overrides=params(**AGENT_PARAMS, mode="lockstep")))
    probe = ros.probe()
    cmds = []
    probe.create_subscription(Twist, "/r/cmd_vel", lambda m: cmds.append(m.linear.x), QOS)
    pub = probe.create_publisher(Odometry, "/r/odom", QOS)
    ex = ros.executor
    wait_for(ex, lambda: pub.get_subscription_count() >= 1 and agent.cmd_pub.get_subscription_count() >= 1,
             what="discovery")
    pub.publish(odom_msg(float("nan"), 0.0, 0.0, 1))
    bad = odom_msg(2.0, 0.0, 0.0, 2)
    bad.pose.pose.orientation.w = float("inf")
    pub.publish(bad)
    pub.publish(odom_msg(2.0, 0.5, math.pi, 3))
    wait_for(ex, lambda: len(cmds) == 1 and agent.dropped == 2, what="one command, two drops")
    assert math.isfinite(cmds[0]) and agent.sign is not None


@pytest.mark.realtime
def test_simulator_drops_nan_command_and_stays_finite(ros):
    sim = ros.add(SimulatorNode(context=ros.context, parameter_overrides=params(
        robots=["r"], **{"initial_poses.r": [0.0, 0.0, 0.0]}, mode="realtime", duration=60.0,
        control_rate=50.0, simulation_rate=200.0, cmd_timeout=5.0)))
    probe = ros.probe()
    odoms = []
    probe.create_subscription(Odometry, "/r/odom", lambda m: odoms.append(
        (m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.orientation.z)), QOS)
    pub = probe.create_publisher(Twist, "/r/cmd_vel", QOS)
    ex = ros.executor
    wait_for(ex, lambda: pub.get_subscription_count() >= 1 and len(odoms) > 0, what="discovery")
    good = Twist()
    good.linear.x = 0.5
    pub.publish(good)
    wait_for(ex, lambda: sim.cmd[0, 0] == 0.5, what="the valid command")
    for k, field in enumerate(("lx", "az", "ly")):
        bad = Twist()
        bad.linear.x = 0.5
        if field == "lx":
            bad.linear.x = float("nan")
        elif field == "az":
            bad.angular.z = float("inf")
        else:
            bad.linear.y = float("nan")
        pub.publish(bad)  # one at a time: commands are latest-value (depth 1)
        wait_for(ex, lambda: sim.dropped[0] == k + 1, what=f"dropped command {k + 1}")
    n = len(odoms)
    wait_for(ex, lambda: len(odoms) > n + 10, what="more odometry")
    assert np.all(np.isfinite(sim.poses))
    assert all(all(math.isfinite(v) for v in o) for o in odoms)
    assert sim.cmd[0].tolist() == [0.5, 0.0]  # still the last valid command
    x, y, _ = odoms[-1]
    assert x > 0.05 and abs(y) < 1e-12  # drove straight ahead, only on the valid command
    assert "r: 3" in sim.drop_summary()


@pytest.mark.realtime
def test_simulator_stops_a_robot_whose_command_is_stale(ros):
    sim = ros.add(SimulatorNode(context=ros.context, parameter_overrides=params(
        robots=["r"], **{"initial_poses.r": [0.0, 0.0, 0.0]}, mode="realtime", duration=60.0,
        cmd_timeout=0.2)))
    probe = ros.probe()  # in the agent's place: cmd_vel out, odom in
    pub = probe.create_publisher(Twist, "/r/cmd_vel", QOS)
    probe.create_subscription(Odometry, "/r/odom", lambda m: None, QOS)
    ex = ros.executor
    wait_for(ex, lambda: pub.get_subscription_count() >= 1 and sim.started, what="discovery and start")
    cmd = Twist()
    cmd.linear.x = 1.0
    pub.publish(cmd)
    wait_for(ex, lambda: sim.cmd[0, 0] == 1.0, what="the command")
    wait_for(ex, lambda: sim.cmd[0, 0] == 0.0, timeout=5.0, what="the stale command to stop the robot")
    x = sim.poses[0, 0]
    assert 0.1 < x < 1.0  # moved for about cmd_timeout, then stopped
    spin_for(ex, 0.3)
    assert sim.poses[0, 0] == x


@pytest.mark.realtime
def test_invalid_live_parameter_is_refused_and_the_agent_keeps_running(ros):
    from rclpy.parameter_client import AsyncParameterClient

    agent, probe, cmds, _, ex = realtime_agent_with_probe(ros, odom_timeout=5.0)
    client = AsyncParameterClient(probe, "/r/agent")

    def set_params(*ps):
        fut = client.set_parameters(list(ps))
        wait_for(ex, fut.done, what="the set_parameters service")
        return fut.result().results

    wait_for(ex, lambda: client.services_are_ready(), what="the parameter services")
    wait_for(ex, lambda: len(cmds) >= 3, what="commands")
    before = cmds[-1]
    res = set_params(Parameter("circle_radius", value=-1.0))
    assert not res[0].successful and "circle_radius: must be > 0" in res[0].reason
    res = set_params(Parameter("circle_radius", value=1.5))  # would reach the obstacle
    assert not res[0].successful and "reaches the target circle" in res[0].reason
    res = set_params(Parameter("k_a", value=float("nan")))
    assert not res[0].successful and "k_a" in res[0].reason
    assert agent.law.circle_radius == 0.1 and agent.get_parameter("circle_radius").value == 0.1
    n = len(cmds)
    wait_for(ex, lambda: len(cmds) >= n + 3, what="commands after the refusals")
    assert cmds[-1] == pytest.approx(before)  # same pose, same law: same command
    # a valid change is applied: move the target behind the robot
    res = set_params(Parameter("target", value=[4.0, 0.5]))
    assert res[0].successful, res[0].reason
    assert agent.law.target.tolist() == [4.0, 0.5]
    n = len(cmds)
    wait_for(ex, lambda: len(cmds) >= n + 3, what="commands for the new target")
    v, _ = cmds[-1]
    assert v < 0  # the new target lies behind the robot (it faces -x)


def test_lockstep_missing_agent_does_not_hang(ros):
    ctx = ros.context
    shared = dict(AGENT_PARAMS, robots=["a", "b"], mode="lockstep", duration=0.4, control_rate=50.0)
    sim = ros.add(SimulatorNode(context=ctx, parameter_overrides=params(
        **shared, **{"initial_poses.a": [2.0, 0.5, math.pi], "initial_poses.b": [2.0, -0.5, math.pi]},
        step_timeout=0.5, allow_missing_agents=True)))  # b's agent never comes: start without it
    ros.add(AgentNode(context=ctx, namespace="/a", parameter_overrides=params(
        **{k: v for k, v in shared.items() if k != "robots" and k != "duration"}, use_sim_time=True)))
    wait_for(ros.executor, lambda: sim.done, timeout=20.0, what="the run to end without agent b")
    assert sim.driver.step == 20
    assert sim.driver.book.absent == {1}
    assert sim.poses[1].tolist() == [2.0, -0.5, math.pi]  # b was stopped every step
    assert sim.poses[0, 0] < 2.0 - 0.1  # a moved towards the target


def test_bad_node_parameter_is_a_one_line_error(ros_context):
    from formation_ros.core.schema import ScenarioError

    with pytest.raises(ScenarioError) as info:
        AgentNode(context=ros_context, namespace="/r", parameter_overrides=params(
            **dict(AGENT_PARAMS, control_point_offset=0.0)))
    assert str(info.value).startswith("control_point_offset: must be nonzero")
    with pytest.raises(ScenarioError) as info:
        AgentNode(context=ros_context, namespace="/r2", parameter_overrides=params(
            **dict(AGENT_PARAMS, k_a=3)))
    assert str(info.value).startswith("k_a: has the wrong type")


def test_simulator_node_checks_what_a_scenario_file_checks(ros_context):
    """One parameter path: the node refuses a robot whose control point starts inside an
    obstacle, and a missing start pose, with the same reasons as a file."""
    from formation_ros.core.schema import ScenarioError

    obstacle = {"obstacles.x": [1.0], "obstacles.y": [0.0], "obstacles.radius": [0.3]}
    with pytest.raises(ScenarioError) as info:
        SimulatorNode(context=ros_context, parameter_overrides=params(
            robots=["r"], **{"initial_poses.r": [0.9, 0.0, 0.0]}, duration=1.0, **obstacle))
    assert str(info.value).startswith("initial_poses.r: control point starts inside obstacle 0")
    with pytest.raises(ScenarioError) as info:
        SimulatorNode(node_name="sim2", context=ros_context, parameter_overrides=params(
            robots=["r", "s"], **{"initial_poses.r": [3.0, 0.0, 0.0]}, duration=1.0))
    assert str(info.value) == "initial_poses.s: is required for every robot"
    with pytest.raises(ScenarioError) as info:
        SimulatorNode(node_name="sim3", context=ros_context, parameter_overrides=params(
            robots=["r"], **{"initial_poses.r": [3.0, 0.0, 0.0]}, duration=1.0, simulation_rate=75.0))
    assert str(info.value).startswith("simulation_rate: must be an integer multiple of control_rate")


def test_every_parameter_has_a_descriptor_and_read_once_nodes_refuse_changes(ros, tmp_path):
    from formation_ros.nodes.agent import AGENT_KEYS
    from formation_ros.nodes.recorder import RecorderNode
    from formation_ros.nodes.simulator import SIM_KEYS

    ctx = ros.context
    agent = ros.add(AgentNode(context=ctx, namespace="/r", parameter_overrides=params(**AGENT_PARAMS)))
    sim = ros.add(SimulatorNode(context=ctx, parameter_overrides=params(
        robots=["r"], **{"initial_poses.r": [0.0, 0.0, 0.0]}, duration=1.0)))
    rec = ros.add(RecorderNode(context=ctx, parameter_overrides=params(
        robots=["r"], output=str(tmp_path / "x.mcap"))))
    for node, keys in ((agent, AGENT_KEYS), (sim, SIM_KEYS)):
        for d in node.describe_parameters(list(keys)):
            assert d.description and d.additional_constraints, d.name
    assert [d.read_only for d in agent.describe_parameters(list(AGENT_KEYS))] == [False] * len(AGENT_KEYS)
    res = sim.set_parameters([Parameter("cmd_timeout", value=2.0)])
    assert not res[0].successful and sim.cmd_timeout == pytest.approx(0.1)  # refused, not ignored
    res = rec.set_parameters([Parameter("flush_period", value=2.0)])
    assert not res[0].successful


def test_recorder_needs_no_robots_when_given_topics(ros, tmp_path):
    """A recorder of named topics (no scenario) starts; robot names are still checked."""
    from formation_ros.core.schema import ScenarioError
    from formation_ros.nodes.recorder import RecorderNode

    rec = ros.add(RecorderNode(context=ros.context, parameter_overrides=params(
        topics=["/load/t000"], output=str(tmp_path / "t.mcap"))))
    assert rec.explicit == ["/load/t000"]
    with pytest.raises(ScenarioError) as info:
        RecorderNode(node_name="rec2", context=ros.context, parameter_overrides=params(
            robots=["a", "a"], output=str(tmp_path / "u.mcap")))
    assert str(info.value) == "robots: two robots share the name 'a'"


@pytest.mark.realtime
@pytest.mark.parametrize("odom_rate", [50.0, 30.0])
def test_simulator_odometry_rate_is_odom_rate(ros, odom_rate):
    """Odometry goes out on the tick at or after each multiple of the period (the period
    is added, not re-anchored on the late tick): the rate is odom_rate, also when the
    period is not a whole number of integration steps (30 Hz at 200 Hz)."""
    sim = ros.add(SimulatorNode(context=ros.context, parameter_overrides=params(
        robots=["r"], **{"initial_poses.r": [0.0, 0.0, 0.0]}, mode="realtime", duration=60.0,
        simulation_rate=200.0, odom_rate=odom_rate, cmd_timeout=5.0)))
    probe = ros.probe()
    stamps = []
    probe.create_subscription(Odometry, "/r/odom", lambda m: stamps.append(
        m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec), QOS)
    probe.create_publisher(Twist, "/r/cmd_vel", QOS)
    ex = ros.executor
    wait_for(ex, lambda: sim.started and len(stamps) > 0, what="the simulator to start")
    first = len(stamps)
    wait_for(ex, lambda: len(stamps) > first and stamps[-1] - stamps[first] >= 4.0, timeout=30.0,
             what="4 s of odometry")
    window = stamps[first:]
    rate = (len(window) - 1) / (window[-1] - window[0])
    print(f"odom_rate {odom_rate:g} Hz: measured {rate:.2f} Hz over {window[-1] - window[0]:.2f} s")
    assert rate == pytest.approx(odom_rate, rel=0.02)


def test_simulator_takes_twist_stamped_commands(ros):
    sim = ros.add(SimulatorNode(context=ros.context, parameter_overrides=params(
        robots=["r"], **{"initial_poses.r": [0.0, 0.0, 0.0]}, mode="realtime", duration=60.0,
        cmd_vel_type="twist_stamped", cmd_timeout=5.0)))
    from geometry_msgs.msg import TwistStamped

    probe = ros.probe()
    pub = probe.create_publisher(TwistStamped, "/r/cmd_vel", QOS)
    probe.create_subscription(Odometry, "/r/odom", lambda m: None, QOS)
    ex = ros.executor
    wait_for(ex, lambda: pub.get_subscription_count() >= 1, what="discovery")
    msg = TwistStamped()
    msg.twist.linear.x, msg.twist.angular.z = 0.3, -0.2
    pub.publish(msg)
    wait_for(ex, lambda: sim.cmd[0].tolist() == [0.3, -0.2], what="the TwistStamped command")


def test_lockstep_with_twist_stamped_and_explicit_qos_matches_headless(paper, domain_id):
    sc = paper.with_values(duration=2.0, cmd_vel_type="twist_stamped", **{
        "qos.odom.reliability": "reliable", "qos.cmd_vel.reliability": "reliable", "qos.odom.depth": 5})
    res = run_in_process(sc, RunOptions("lockstep", domain=domain_id))
    ref = simulate(sc)
    assert np.max(np.abs(res.poses[..., :2] - ref.poses[..., :2])) < 1e-9


def test_lockstep_with_robot_limits_below_the_laws_equals_headless(paper, domain_id):
    """The simulator clamps to the robots' own limits exactly as the headless run does, and
    counts the same commands (one per step in lock-step)."""
    sc = paper.with_values(duration=3.0)
    doc = yaml.safe_load(sc.text)
    doc["/**"]["ros__parameters"]["duration"] = 3.0
    doc["simulator"]["ros__parameters"].update(v_max=0.6, w_max=3.0)
    from formation_ros.core.scenario import parse_scenario

    sc = parse_scenario(doc, path=sc.path)
    res = run_in_process(sc, RunOptions("lockstep", domain=domain_id))
    ref = simulate(sc)
    assert np.max(np.abs(res.poses[..., :2] - ref.poses[..., :2])) < 1e-9
    assert res.clamped.tolist() == ref.clamped.tolist() and res.clamped.min() > 0


def test_lockstep_with_every_agent_gone_still_ends(ros):
    """Every agent absent (none answered within step_timeout): no answer can advance a step,
    so the simulator's watchdog does; the run ends, robots stopped (it used to hang)."""
    shared = dict(AGENT_PARAMS, robots=["a", "b"], mode="lockstep", duration=0.4, control_rate=50.0)
    sim = ros.add(SimulatorNode(context=ros.context, parameter_overrides=params(
        **shared, **{"initial_poses.a": [2.0, 0.5, math.pi], "initial_poses.b": [2.0, -0.5, math.pi]},
        step_timeout=0.3, allow_missing_agents=True)))  # asked for: start without them
    wait_for(ros.executor, lambda: sim.done, timeout=20.0, what="the run to end without any agent")
    assert sim.driver.step == 20 and sim.driver.book.absent == {0, 1}
    assert sim.poses.tolist() == [[2.0, 0.5, math.pi], [2.0, -0.5, math.pi]]
