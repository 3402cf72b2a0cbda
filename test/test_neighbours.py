"""The terms beyond the paper over DDS, still decentralised: each agent uses its own
odometry, the parameters and the other robots' odometry (and a live target's topics);
lock-step equals headless with every term on; a silent robot is dropped, named, and
taken back."""
import math

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from helpers import AGENT_PARAMS, odom_msg, params, spin_for, wait_for
from nav_msgs.msg import Odometry

from formation_ros.core.metrics import score_poses
from formation_ros.core.scenario import load_scenario
from formation_ros.core.simulation import simulate
from formation_ros.nodes.agent import AgentNode
from formation_ros.nodes.interfaces import QOS
from formation_ros.runner import RunOptions, plan_nodes, run_in_process, run_processes


def every_term(root, duration=6.0, tmp_path=None):
    """config/spacing.yaml (spacing, safety filter with obstacle rows) with a moving target
    (written to a file in ``tmp_path`` when given: what a recording carries inside)."""
    if tmp_path is None:
        sc = load_scenario(root / "config" / "spacing.yaml")
        return sc.with_values(duration=duration, **{"target_motion.velocity": [0.0, 0.02]})
    path = tmp_path / "every_term.yaml"
    text = (root / "config" / "spacing.yaml").read_text()
    # neighbour_timeout 4 s: seven Python processes on two busy cores may stall for a second
    path.write_text(text.replace("    duration: 25.0", f"    duration: {duration}\n"
                                 "    target_motion: {velocity: [0.0, 0.02]}\n    neighbour_timeout: 4.0"))
    sc = load_scenario(path)
    assert sc.law.motion.moving and sc.duration == duration
    return sc


def assert_equals_headless(sc, res):
    ref = simulate(sc)
    assert res.poses.shape == ref.poses.shape
    err = np.max(np.abs(res.poses[..., :2] - ref.poses[..., :2]))
    assert err < 1e-9, err
    np.testing.assert_array_equal(res.times, ref.times)
    assert np.any(ref.filter_status)  # the filter acted: the test covers it
    rep = score_poses(res.odom_times, res.odom_poses, res.names, sc)
    k = sc.substeps
    ref_rep = score_poses(ref.times[::k], ref.poses[::k], ref.names, sc)
    assert {c: v["pass"] for c, v in rep.claims.items()} == {c: v["pass"] for c, v in ref_rep.claims.items()}
    assert [r.filter_active for r in rep.robots] == [r.filter_active for r in ref_rep.robots]
    return err


def test_lockstep_with_every_term_equals_headless_in_one_process(root, domain_id):
    sc = every_term(root)
    assert sc.law.spacing.active and sc.law.safety.active and sc.law.safety.obstacles and sc.law.motion.moving
    agents = []
    res = run_in_process(sc, RunOptions("lockstep", domain=domain_id),
                         on_nodes=lambda sim, a, ctx, ex: agents.extend(a))
    assert_equals_headless(sc, res)
    # decentralised: every agent heard the others and the target itself, none was dropped
    assert all(not a.neighbour_events for a in agents)
    assert all(len(a.others) == 5 for a in agents)
    assert sum(a.filter_acted for a in agents) > 0
    assert agents[1].feed is agents[0].feed  # one subscription per topic in the process
    feed = agents[0].feed
    assert len(feed._subs) == 6 + 2 and all(a.pose_sub is feed._subs[f"/{a.robot}/odom"] for a in agents)


@pytest.mark.processes
def test_lockstep_with_every_term_equals_headless_with_processes(root, domain_id, tmp_path, shm_clean):
    sc = every_term(root, 4.0, tmp_path)
    res = run_processes(sc, RunOptions("lockstep", domain=domain_id))
    assert_equals_headless(sc, res)


def test_the_simulator_waits_for_every_listener_of_a_layout(root):
    sc = every_term(root)
    sim_in = [s for s in plan_nodes(sc, "lockstep", shared_feed=True) if s.executable == "simulator"][0]
    sim_proc = [s for s in plan_nodes(sc, "lockstep") if s.executable == "simulator"][0]
    # one process: the shared feed's subscription is every agent's view of the robot, its own agent's too
    assert "min_odom_subscribers" not in sim_in.parameters
    assert sim_proc.parameters["min_odom_subscribers"] == 6  # own agent + the five others
    relayed = [s for s in plan_nodes(sc, "lockstep", shared_feed=True, options=RunOptions(latency=0.05))
               if s.executable == "simulator"][0]
    assert relayed.parameters["min_odom_subscribers"] == 2  # the relay + the shared feed
    paper = load_scenario(root / "config" / "paper.yaml")  # the paper's law listens to no other robot
    assert "min_odom_subscribers" not in [s for s in plan_nodes(paper, "lockstep") if s.executable == "simulator"][0].parameters


# -- one agent and probes in place of the simulator and the other robots -----------------------

SPACING_AGENT = dict(AGENT_PARAMS, k_s=1.0, robots=["r", "b", "c"], neighbour_timeout=0.4)


def agent_and_probe(ros, mode, **extra):
    agent = ros.add(AgentNode(context=ros.context, namespace="/r", parameter_overrides=params(
        **dict(SPACING_AGENT, mode=mode, **extra))))
    probe = ros.probe()
    cmds = []
    probe.create_subscription(Twist, "/r/cmd_vel", lambda m: cmds.append((m.linear.x, m.angular.z)), QOS)
    pubs = {n: probe.create_publisher(Odometry, f"/{n}/odom", QOS) for n in ("r", "b", "c")}
    wait_for(ros.executor, lambda: all(p.get_subscription_count() >= 1 for p in pubs.values())
             and agent.cmd_pub.get_subscription_count() >= 1, what="discovery")
    return agent, pubs, cmds


def test_lockstep_agent_waits_for_every_robot_of_the_step(ros):
    """The command of step k comes once the agent holds step k's pose of every robot, and it
    is the law on exactly those poses."""
    from formation_ros.core.law import control_one, control_point

    agent, pubs, cmds = agent_and_probe(ros, "lockstep")
    ex = ros.executor
    poses = {"r": (2.0, 0.5, math.pi), "b": (1.5, -1.0, 0.3), "c": (-1.0, 1.0, -1.0)}
    ns = 20_000_000
    pubs["r"].publish(odom_msg(*poses["r"], ns))
    pubs["b"].publish(odom_msg(*poses["b"], ns))
    spin_for(ex, 0.2)
    assert cmds == []  # c's pose of this step is still missing
    pubs["c"].publish(odom_msg(*poses["c"], ns))
    wait_for(ex, lambda: len(cmds) == 1, what="the command once every pose is there")
    law = agent.law
    q = {n: control_point(np.array(p), law.control_point_offset) for n, p in poses.items()}
    expected = control_one(*poses["r"], agent.sign, law, 0, [(1, *q["b"]), (2, *q["c"])])
    assert cmds[0] == pytest.approx(expected[:2], abs=1e-12)
    assert cmds[0] != pytest.approx(control_one(*poses["r"], agent.sign, law)[:2], abs=1e-6)  # others mattered


def test_lockstep_agent_drops_a_silent_robot_after_the_timeout_and_takes_it_back(ros):
    agent, pubs, cmds = agent_and_probe(ros, "lockstep")
    ex = ros.executor
    step = 20_000_000
    pubs["b"].publish(odom_msg(1.5, -1.0, 0.3, step))
    pubs["r"].publish(odom_msg(2.0, 0.5, math.pi, step))
    wait_for(ex, lambda: len(cmds) == 1, timeout=10.0, what="a command without c")
    assert agent.neighbour_events == [("dropped", "c")] and set(agent.book.dropped) == {"c"}
    # the next step is not held up by c ...
    pubs["b"].publish(odom_msg(1.5, -1.0, 0.3, 2 * step))
    pubs["r"].publish(odom_msg(2.0, 0.5, math.pi, 2 * step))
    wait_for(ex, lambda: len(cmds) == 2, timeout=0.3, what="the next command at once")
    # ... until c speaks again: then it is waited for again
    pubs["c"].publish(odom_msg(-1.0, 1.0, -1.0, 2 * step))
    spin_for(ex, 0.1)
    pubs["b"].publish(odom_msg(1.5, -1.0, 0.3, 3 * step))
    pubs["r"].publish(odom_msg(2.0, 0.5, math.pi, 3 * step))
    spin_for(ex, 0.2)
    assert len(cmds) == 2 and agent.neighbour_events[-1] == ("back", "c")
    pubs["c"].publish(odom_msg(-1.0, 1.0, -1.0, 3 * step))
    wait_for(ex, lambda: len(cmds) == 3, what="the command with c back")


@pytest.mark.realtime
def test_realtime_agent_drops_a_robot_whose_odometry_stops(ros):
    # the law on the measured poses (no prediction of its own pose forward)
    agent, pubs, cmds = agent_and_probe(ros, "realtime", control_rate=20.0, odom_timeout=5.0,
                                        delay_compensation=False)
    ex = ros.executor
    feeding = {"b": True, "c": True}
    poses = {"r": (2.0, 0.5, math.pi), "b": (1.5, -1.0, 0.3), "c": (-1.0, 1.0, -1.0)}

    feeder = ros.probe("feeder")

    def feed():
        now = feeder.get_clock().now().nanoseconds  # real time: a pose older than odom_timeout is stale
        for n, pub in pubs.items():
            if n == "r" or feeding[n]:
                pub.publish(odom_msg(*poses[n], now))

    feeder.create_timer(0.05, feed)
    wait_for(ex, lambda: len(cmds) >= 5, what="commands")
    assert agent.neighbour_events == []
    with_c = cmds[-1]
    feeding["c"] = False
    wait_for(ex, lambda: ("dropped", "c") in agent.neighbour_events, timeout=5.0, what="c dropped")
    n = len(cmds)
    wait_for(ex, lambda: len(cmds) >= n + 3, what="commands without c")
    assert cmds[-1] != pytest.approx(with_c, abs=1e-6)  # c is not used any more
    assert agent.neighbour_events == [("dropped", "c")]  # named once
    feeding["c"] = True
    wait_for(ex, lambda: ("back", "c") in agent.neighbour_events, what="c back")
    n = len(cmds)
    wait_for(ex, lambda: len(cmds) >= n + 3, what="commands with c")
    assert cmds[-1] == pytest.approx(with_c, abs=1e-9)


def test_agent_follows_a_live_target_topic(ros):
    """A target that moves on its topic moves the circle the agent steers to; its velocity
    topic is fed forward."""
    from formation_ros.core.law import control_one

    agent = ros.add(AgentNode(context=ros.context, namespace="/r", parameter_overrides=params(
        **dict(AGENT_PARAMS, mode="lockstep", target_pose_topic="/tgt/pose", target_twist_topic="/tgt/twist"))))
    probe = ros.probe()
    cmds = []
    probe.create_subscription(Twist, "/r/cmd_vel", lambda m: cmds.append((m.linear.x, m.angular.z)), QOS)
    odom = probe.create_publisher(Odometry, "/r/odom", QOS)
    tpose = probe.create_publisher(PoseStamped, "/tgt/pose", QOS)
    ttwist = probe.create_publisher(TwistStamped, "/tgt/twist", QOS)
    ex = ros.executor
    wait_for(ex, lambda: min(p.get_subscription_count() for p in (odom, tpose, ttwist)) >= 1, what="discovery")
    for k, (cx, vx) in enumerate([(0.0, 0.0), (0.5, 0.1)], start=1):
        stamp = k * 20_000_000
        m = PoseStamped()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        m.pose.position.x, m.pose.position.y = cx, 0.3
        t = TwistStamped()
        t.header.stamp = m.header.stamp
        t.twist.linear.x = vx
        tpose.publish(m)
        ttwist.publish(t)
        odom.publish(odom_msg(2.0, 0.5, math.pi, stamp))
        wait_for(ex, lambda: len(cmds) == k, what=f"command {k}")
        expected = control_one(2.0, 0.5, math.pi, agent.sign, agent.law, 0, (), (cx, 0.3), (vx, 0.0))
        assert cmds[-1] == pytest.approx(expected[:2], abs=1e-12)
    assert cmds[0] != pytest.approx(cmds[1], abs=1e-3)


def test_an_agent_reads_its_own_odometry_from_cdr_bytes_as_rclpy_serialises_it():
    """odometry_cdr (the agent's raw odometry subscription) against rclpy's serialisation:
    stamp, both frames (any length, UTF-8), pose; non-finite -> no pose; short bytes raise
    struct.error (which the agent counts as a drop)."""
    import struct

    from rclpy.serialization import serialize_message

    from formation_ros.nodes.interfaces import odom_pose
    from formation_ros.nodes.cdr import odometry_cdr

    rng = np.random.default_rng(2)
    for k in range(300):
        m = odom_msg(*rng.uniform(-50, 50, 2), rng.uniform(-math.pi, math.pi), int(rng.integers(0, 2**60)))
        m.header.frame_id = "f" * int(rng.integers(0, 9)) + ("é" if k % 7 == 0 else "")
        m.child_frame_id = "c" * int(rng.integers(0, 12))
        m.pose.pose.orientation.x, m.pose.pose.orientation.y = rng.uniform(-0.1, 0.1, 2)  # tilted
        m.twist.twist.linear.x = rng.uniform(-1, 1)
        sec, nsec, frame, child, pose = odometry_cdr(serialize_message(m))
        assert (sec, nsec) == (m.header.stamp.sec, m.header.stamp.nanosec)
        assert (frame, child) == (m.header.frame_id, m.child_frame_id)
        assert pose == odom_pose(m)  # bit for bit the message path's numbers
    for field in ("x", "y"):
        bad = odom_msg(0.0, 0.0, 0.0)
        setattr(bad.pose.pose.position, field, float("inf"))
        assert odometry_cdr(serialize_message(bad))[4] is None
    bad = odom_msg(0.0, 0.0, 0.0)
    bad.pose.pose.orientation.w = float("nan")
    assert odometry_cdr(serialize_message(bad))[4] is None
    data = serialize_message(odom_msg(1.0, 2.0, 0.5))
    for cut in (0, 3, 10, 40, 80):
        with pytest.raises((struct.error, IndexError)):
            odometry_cdr(data[:cut])


def test_the_feed_reads_poses_from_cdr_bytes_as_rclpy_serialises_them():
    from rclpy.serialization import serialize_message

    from formation_ros.core.unicycle import yaw_to_quaternion
    from formation_ros.nodes.cdr import odometry_pose_cdr, pose_stamped_cdr, pose_stamped_pose_cdr, twist_stamped_cdr
    from formation_ros.nodes.neighbours import robot_pose_topic

    for frame, child in (("odom", "r/base_link"), ("", ""), ("a_long_frame_name", "x")):
        m = odom_msg(1.25, -3.5, 2.0, 123_456_789_012)
        m.header.frame_id, m.child_frame_id = frame, child
        stamp, (x, y, th) = odometry_pose_cdr(serialize_message(m))
        assert (stamp, x, y) == (123_456_789_012, 1.25, -3.5) and th == pytest.approx(2.0, abs=1e-15)
        p = PoseStamped()
        p.header.frame_id = frame
        p.header.stamp.sec, p.header.stamp.nanosec = 7, 5
        p.pose.position.x, p.pose.position.y = 0.5, -0.25
        _, _, p.pose.orientation.z, p.pose.orientation.w = yaw_to_quaternion(0.3)
        assert pose_stamped_cdr(serialize_message(p)) == (7_000_000_005, (0.5, -0.25))
        stamp, (x, y, th) = pose_stamped_pose_cdr(serialize_message(p))
        assert (x, y) == (0.5, -0.25) and th == pytest.approx(0.3, abs=1e-15)
        t = TwistStamped()
        t.header.frame_id = frame
        t.twist.linear.x, t.twist.linear.y, t.twist.angular.z = 0.1, -0.2, 3.0
        assert twist_stamped_cdr(serialize_message(t)) == (0, (0.1, -0.2))
    bad = odom_msg(float("nan"), 0.0, 0.0)
    assert odometry_pose_cdr(serialize_message(bad)) is None
    t = TwistStamped()
    t.twist.linear.y = float("inf")
    assert twist_stamped_cdr(serialize_message(t)) is None
    assert robot_pose_topic("odom", "", "b") == "/b/odom"
    assert robot_pose_topic("world_pose", "/vrpn_mocap/{robot}/pose", "b") == "/vrpn_mocap/b/pose"
    assert robot_pose_topic("world_pose", "mocap_pose", "b") == "/b/mocap_pose"  # relative: in b's namespace


def test_a_recorded_run_with_every_term_reports_what_the_live_run_scored(root, domain_id, tmp_path):
    """report = live: the filter's counts, gaps and separations come from the recorded
    odometry (the law again on the scored poses) and the path in the scenario inside."""
    from formation_ros.recording.recorded import load_recorded_run

    sc = every_term(root, 3.0, tmp_path)
    bag = tmp_path / "every.mcap"
    res = run_in_process(sc, RunOptions("lockstep", domain=domain_id, bag=str(bag)))
    live = score_poses(res.odom_times, res.odom_poses, res.names, sc).to_dict()
    run = load_recorded_run(bag)
    again = score_poses(run.times, run.poses, run.names, run.scenario).to_dict()
    assert again["claims"].keys() == live["claims"].keys() and again["not_claimed"] == live["not_claimed"]
    for a, b in zip(again["robots"], live["robots"], strict=True):
        assert a["filter_active"] == b["filter_active"] and a["nearest"] == b["nearest"]
        assert a["min_separation"] == pytest.approx(b["min_separation"], abs=1e-9)
    assert again["final_gaps"] == pytest.approx(live["final_gaps"], abs=1e-9)
    assert sum(r["filter_active"] for r in live["robots"]) > 0


def test_feed_drops_non_finite_odometry_of_another_robot(ros):
    agent, pubs, cmds = agent_and_probe(ros, "lockstep")
    ex = ros.executor
    step = 20_000_000
    pubs["b"].publish(odom_msg(float("nan"), -1.0, 0.3, step))
    pubs["c"].publish(odom_msg(-1.0, 1.0, -1.0, step))
    pubs["b"].publish(odom_msg(1.5, -1.0, 0.3, step))
    pubs["r"].publish(odom_msg(2.0, 0.5, math.pi, step))
    wait_for(ex, lambda: len(cmds) == 1 and agent.feed.dropped == 1, what="one command, one drop")
    assert agent.book.value("b") == (1.5, -1.0, 0.3) and not agent.neighbour_events
    assert all(math.isfinite(x) for x in cmds[0])


def test_a_stalled_process_does_not_drop_a_neighbour_whose_pose_is_queued(ros):
    """The agent waits for c; c's pose arrives while the process is not scheduled for
    longer than neighbour_timeout: the queued pose is handled before the drop."""
    import time

    agent, pubs, cmds = agent_and_probe(ros, "lockstep")
    ex = ros.executor
    step = 20_000_000
    pubs["b"].publish(odom_msg(1.5, -1.0, 0.3, step))
    pubs["r"].publish(odom_msg(2.0, 0.5, math.pi, step))
    wait_for(ex, lambda: agent._need == {"c"}, what="the agent waiting for c")
    pubs["c"].publish(odom_msg(-1.0, 1.0, -1.0, step))
    time.sleep(0.6)  # not spinning: the process is stalled past neighbour_timeout (0.4 s)
    wait_for(ex, lambda: len(cmds) == 1, what="the command")
    assert agent.neighbour_events == [] and not agent.book.dropped


def test_live_target_without_a_velocity_topic_feeds_forward_its_finite_difference(ros):
    from formation_ros.core.law import control_one

    agent = ros.add(AgentNode(context=ros.context, namespace="/r", parameter_overrides=params(
        **dict(AGENT_PARAMS, mode="lockstep", target_pose_topic="/mocap/target"))))
    probe = ros.probe()
    cmds = []
    probe.create_subscription(Twist, "/r/cmd_vel", lambda m: cmds.append((m.linear.x, m.angular.z)), QOS)
    odom = probe.create_publisher(Odometry, "/r/odom", QOS)
    tpose = probe.create_publisher(PoseStamped, "/mocap/target", QOS)
    ex = ros.executor
    wait_for(ex, lambda: min(p.get_subscription_count() for p in (odom, tpose)) >= 1, what="discovery")
    for k, cx in enumerate([0.0, 0.004], start=1):  # 0.2 m/s in x over 20 ms
        stamp = k * 20_000_000
        m = PoseStamped()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        m.pose.position.x, m.pose.position.y = cx, 0.0
        m.pose.orientation.w = 1.0
        tpose.publish(m)
        wait_for(ex, lambda: agent.feed.latest.get("@target") is not None
                 and agent.feed.latest["@target"][0] == stamp, what="the target pose")
        odom.publish(odom_msg(2.0, 0.5, math.pi, stamp))
        wait_for(ex, lambda: len(cmds) == k, what=f"command {k}")
    law = agent.law
    first = control_one(2.0, 0.5, math.pi, agent.sign, law, 0, (), (0.0, 0.0), None)
    second = control_one(2.0, 0.5, math.pi, agent.sign, law, 0, (), (0.004, 0.0), (0.2, 0.0))
    assert cmds[0] == pytest.approx(first[:2], abs=1e-12)  # one pose: no velocity yet
    assert cmds[1] == pytest.approx(second[:2], abs=1e-9)  # two poses: (0.004 - 0) / 0.02 s


def test_switching_spacing_on_live_makes_the_agent_listen_to_the_others(ros):
    from rclpy.parameter import Parameter

    agent = ros.add(AgentNode(context=ros.context, namespace="/r", parameter_overrides=params(
        **dict(AGENT_PARAMS, robots=["r", "b", "c"]))))
    assert agent.others == [] and not agent.feed.subscriptions  # the paper's law needs no one else
    res = agent.set_parameters([Parameter("k_s", value=1.5)])
    assert res[0].successful
    assert agent.others == ["b", "c"] and set(agent.feed.subscriptions) == {"/b/odom", "/c/odom"}
    assert agent.law.spacing.k_s == 1.5
    res = agent.set_parameters_atomically([Parameter("safety.enabled", value=True),
                                           Parameter("safety.distance", value=0.5),
                                           Parameter("safety.sensing_radius", value=2.0)])
    assert not res.successful and "2 l sin(pi/N)" in res.reason  # 3 robots on l = 0.1 m
    assert not agent.law.safety.enabled


def test_with_motion_capture_the_others_poses_come_from_their_world_pose_topics(ros):
    """The same pose source as its own: with pose_source world_pose, an agent listens to
    the other robots' world_pose_topic (PoseStamped), not their odometry."""
    from formation_ros.core.law import control_one, control_point
    from formation_ros.core.unicycle import yaw_to_quaternion

    def stamped(x, y, th, ns):
        m = PoseStamped()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        m.pose.position.x, m.pose.position.y = x, y
        _, _, m.pose.orientation.z, m.pose.orientation.w = yaw_to_quaternion(th)
        return m

    agent = ros.add(AgentNode(context=ros.context, namespace="/r", parameter_overrides=params(
        **dict(SPACING_AGENT, mode="lockstep", pose_source="world_pose"))))
    assert set(agent.feed.subscriptions) == {"/vrpn_mocap/b/pose", "/vrpn_mocap/c/pose"}
    probe = ros.probe()
    cmds = []
    probe.create_subscription(Twist, "/r/cmd_vel", lambda m: cmds.append((m.linear.x, m.angular.z)), QOS)
    pubs = {n: probe.create_publisher(PoseStamped, f"/vrpn_mocap/{n}/pose", QOS) for n in ("r", "b", "c")}
    ex = ros.executor
    wait_for(ex, lambda: all(p.get_subscription_count() >= 1 for p in pubs.values()), what="discovery")
    poses = {"r": (2.0, 0.5, math.pi), "b": (1.5, -1.0, 0.3), "c": (-1.0, 1.0, -1.0)}
    for n in ("b", "r", "c"):
        pubs[n].publish(stamped(*poses[n], 20_000_000))
    wait_for(ex, lambda: len(cmds) == 1, what="the command")
    q = {n: control_point(np.array(p), agent.law.control_point_offset) for n, p in poses.items()}
    expected = control_one(*poses["r"], agent.sign, agent.law, 0, [(1, *q["b"]), (2, *q["c"])])
    assert cmds[0] == pytest.approx(expected[:2], abs=1e-12)


@pytest.mark.realtime
def test_realtime_agent_does_not_use_another_robots_stale_pose(ros):
    """Like its own: a pose of another robot stamped more than odom_timeout ago (a replayed
    recording, an unsynchronised clock) is not used."""
    from formation_ros.core.law import control_one, control_point

    agent, pubs, cmds = agent_and_probe(ros, "realtime", control_rate=20.0, odom_timeout=0.5,
                                        delay_compensation=False)
    feeder = ros.probe("feeder")
    poses = {"r": (2.0, 0.5, math.pi), "b": (1.5, -1.0, 0.3), "c": (-1.0, 1.0, -1.0)}

    def feed():
        now = feeder.get_clock().now().nanoseconds
        for n, pub in pubs.items():
            pub.publish(odom_msg(*poses[n], now - (10_000_000_000 if n == "c" else 0)))

    feeder.create_timer(0.05, feed)
    wait_for(ros.executor, lambda: len(cmds) >= 5 and agent.neighbour_stale > 0, what="commands, c stale")
    q = control_point(np.array(poses["b"]), agent.law.control_point_offset)
    expected = control_one(*poses["r"], agent.sign, agent.law, 0, [(1, *q)])
    assert cmds[-1] == pytest.approx(expected[:2], abs=1e-9)
