"""Attacks on a running loop (issues 11 and 17): an attacker node joins a run in this
process and publishes non-finite, huge-but-finite, implausible, future-stamped and stale
messages, and floods, on the robots' topics.  Every run must finish (no callback raises),
act on nothing non-finite or implausible, keep every robot within its limits, name the
foreign source (the run's ``foreign``, the agent's diagnostics ERROR), and end with
scores that are true: recomputed here by hand from the simulator's own trajectory.  A
node killed and started again is not a foreign source."""
from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from geometry_msgs.msg import Twist
from helpers import AGENT_PARAMS, odom_msg, params, poll, realtime_scenario
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.serialization import serialize_message

from formation_ros.core.health import ERROR, WARN
from formation_ros.core.metrics import score_poses
from formation_ros.core.simulation import simulate
from formation_ros.nodes.interfaces import QOS
from formation_ros.runner import RunOptions, run_in_process, scenario_bound


class Attacker:
    """A node in the run's executor: ``every`` seconds it publishes ``make()`` on ``topic``
    (a list of such streams); what robot topics answer is collected in ``seen``."""

    def __init__(self, streams, watch=(), burst=1):
        self.streams, self.watch, self.burst = streams, watch, burst
        self.node = None
        self.sent = 0
        self.seen: dict[str, list] = {t: [] for t in watch}

    def __call__(self, sim, agents, ctx, ex):
        self.sim, self.agents = sim, agents
        self.node = Node("attacker", context=ctx)
        for topic, cls, every, make in self.streams:
            pub = self.node.create_publisher(cls, topic, QOS)
            self.node.create_timer(every, lambda pub=pub, make=make: self._send(pub, make))
        for topic in self.watch:
            self.node.create_subscription(Twist, topic, lambda m, t=topic: self.seen[t].append(
                (m.linear.x, m.angular.z)), QOS)
        ex.add_node(self.node)

    def _send(self, pub, make):
        for _ in range(self.burst):
            if self.sim.done:
                return
            pub.publish(make(self.sent))
            self.sent += 1


def twist(v, w=0.0, **extra):
    m = Twist()
    m.linear.x, m.angular.z = v, w
    for k, x in extra.items():
        obj, field = k.split("_")
        setattr(getattr(m, obj), field, x)
    return m


def true_scores(res, sc):
    """The report, and the same figures recomputed by hand from the simulator's poses."""
    rep = score_poses(res.odom_times, res.odom_poses, res.names, sc)
    d = sc.law.control_point_offset
    th = res.odom_poses[..., 2]
    q = np.stack([res.odom_poses[..., 0] + d * np.cos(th), res.odom_poses[..., 1] + d * np.sin(th)], axis=-1)
    radius_err = np.abs(np.hypot(q[..., 0] - sc.law.target[0], q[..., 1] - sc.law.target[1]) - sc.law.circle_radius)
    for i, r in enumerate(rep.robots):
        assert r.final_radius_error == pytest.approx(radius_err[-1, i], abs=1e-12)
        o, rad = sc.law.obstacle_centers[0], sc.law.obstacle_radii[0]
        clearance = np.min(np.hypot(q[:, i, 0] - o[0], q[:, i, 1] - o[1]) - rad)
        assert r.min_clearance == pytest.approx(clearance, abs=1e-12)
    outside = ~(radius_err < sc.radius_tolerance)  # (K, n): not (yet) within the tolerance
    converged = [not outside[-1, i] for i in range(len(rep.robots))]
    assert rep.claims["convergence"]["pass"] == all(converged)
    assert rep.claims["obstacle_clearance"]["pass"] == bool(np.all(
        [r.min_clearance > sc.min_clearance for r in rep.robots]))
    return rep


def within_limits(res, sc):
    """Every integration sample moved each robot no faster than its own limits."""
    v_max, w_max = sc.robot_limits
    dt = np.diff(res.times)[:, None]
    step = np.hypot(*np.diff(res.poses[..., :2], axis=0).transpose(2, 0, 1))
    assert np.isfinite(res.poses).all()
    assert np.all(step <= v_max * dt * (1 + 1e-9) + 1e-12)
    assert np.all(np.abs(np.diff(res.poses[..., 2], axis=0)) <= w_max * dt * (1 + 1e-9) + 1e-12)


def test_non_finite_floods_are_dropped_counted_and_never_acted_on(paper, domain_id):
    """NaN and infinite fields in every slot an attacker can reach: the lock-step run is
    still the headless one to 1e-9 m, and the summary counts the drops of both sides."""
    sc = paper.with_values(duration=4.0)
    bad = [math.nan, math.inf, -math.inf]
    cmd = lambda k: twist(bad[k % 3]) if k % 2 else twist(0.1, linear_y=bad[k % 3])  # noqa: E731

    def odom(k):
        m = odom_msg(1.0, 0.0, 0.0, stamp_ns=k)
        if k % 2:
            m.pose.pose.position.x = bad[k % 3]
        else:
            m.pose.pose.orientation.w = bad[k % 3]
        return m

    attacker = Attacker([("/robot_0/cmd_vel", Twist, 0.002, cmd), ("/robot_1/odom", Odometry, 0.002, odom)])
    res = run_in_process(sc, RunOptions("lockstep", domain=domain_id), on_nodes=attacker)
    ref = simulate(sc)
    assert attacker.sent > 100
    assert np.max(np.abs(res.poses[..., :2] - ref.poses[..., :2])) < 1e-9
    assert res.dropped[0] > 0 and res.agent_dropped[1] > 0
    assert sum(res.dropped) + sum(res.agent_dropped) <= attacker.sent
    rep = true_scores(res, sc)
    assert rep.claims["obstacle_clearance"]["pass"] and rep.claims["lyapunov"]["pass"]
    assert attacker.sim.publisher_watch.warnings >= 1 and attacker.agents[1].publisher_watch.warnings >= 1


def test_huge_but_finite_messages_raise_nothing_and_are_clamped(paper, domain_id):
    """1e300 m/s commands and odometry 1e300 m away: the simulator clamps to the robot's
    limits and counts, the agent computes bounded commands (no OverflowError), the run
    finishes with every robot within its limits."""
    sc = paper.with_values(duration=4.0)
    huge = [1e300, -1e300, 1.7e308, 1e-300]
    cmd = lambda k: twist(huge[k % 4], -huge[(k + 1) % 4])  # noqa: E731

    def odom(k):
        return odom_msg(huge[k % 4], -huge[(k + 2) % 4], 1e300 * (k % 2), stamp_ns=10**9 * (1000 + k))

    attacker = Attacker([("/robot_2/cmd_vel", Twist, 0.005, cmd), ("/robot_1/odom", Odometry, 0.005, odom)],
                        watch=["/robot_1/cmd_vel"])
    res = run_in_process(sc, RunOptions("lockstep", domain=domain_id), on_nodes=attacker)
    assert res.clamped[2] > 0 and res.clamped.sum() == res.clamped[2]
    within_limits(res, sc)
    cmds = np.array(attacker.seen["/robot_1/cmd_vel"])
    assert len(cmds) > 50 and np.isfinite(cmds).all()
    assert np.abs(cmds[:, 0]).max() <= sc.law.v_max * (1 + 1e-12)
    assert np.abs(cmds[:, 1]).max() <= sc.law.w_max * (1 + 1e-12)
    true_scores(res, sc)


def test_a_second_publisher_flooding_zeros_is_warned_about_and_scores_stay_true(paper, domain_id):
    """2 kHz of valid zero commands on robot_0's cmd_vel in lock-step: both the simulator
    and robot_0's agent warn about the second publisher, the run finishes, every robot
    stays within its limits and the scores are true.  (In lock-step the step advances on
    the agents' answers, so the zeros rarely take a step; in real time they do, below.)"""
    sc = paper.with_values(duration=4.0)
    attacker = Attacker([("/robot_0/cmd_vel", Twist, 0.0005, lambda k: Twist())])
    res = run_in_process(sc, RunOptions("lockstep", domain=domain_id), on_nodes=attacker)
    assert attacker.sent > 100
    assert attacker.sim.publisher_watch.warnings >= 1
    assert attacker.agents[0].publisher_watch.warnings >= 1
    within_limits(res, sc)
    true_scores(res, sc)
    ref = simulate(sc)  # the law never couples the robots: the others are untouched
    assert np.max(np.abs(res.poses[:, 1:, :2] - ref.poses[:, 1:, :2])) < 1e-9


@pytest.mark.realtime
def test_realtime_zero_flood_starves_the_robot_and_the_report_says_so(domain_id):
    """In real time the simulator holds the latest command: 2 kHz of zeros beat the agent's
    50 Hz, robot a hardly moves; warned about, and its scores say it did not converge."""
    sc = realtime_scenario(duration=3.0)
    attacker = Attacker([("/a/cmd_vel", Twist, 0.0005, lambda k: Twist())])
    res = run_in_process(sc, RunOptions(domain=domain_id), on_nodes=attacker)
    assert attacker.sim.publisher_watch.warnings >= 1
    path = np.hypot(*np.diff(res.poses[..., :2], axis=0).transpose(2, 0, 1)).sum(axis=0)
    assert path[0] < 0.5 * path[1], path
    rep = score_poses(res.odom_times, res.odom_poses, res.names, sc)
    assert rep.robots[0].final_radius_error > rep.robots[1].final_radius_error
    within_limits(res, sc)


def test_stale_and_spoofed_odometry_does_not_stop_the_run(paper, domain_id):
    """Odometry of robot_3's start pose with the first step's stamp, replayed at 100 Hz:
    the run finishes, every command stays finite and within the limits, scores are true."""
    sc = paper.with_values(duration=4.0)
    x, y, th = sc.initial_poses[3]
    attacker = Attacker([("/robot_3/odom", Odometry, 0.01, lambda k: odom_msg(x, y, th, stamp_ns=0))],
                        watch=["/robot_3/cmd_vel"])
    res = run_in_process(sc, RunOptions("lockstep", domain=domain_id), on_nodes=attacker)
    assert res.odom_times[-1] == pytest.approx(sc.duration)
    cmds = np.array(attacker.seen["/robot_3/cmd_vel"])
    assert np.isfinite(cmds).all() and np.abs(cmds[:, 0]).max() <= sc.law.v_max * (1 + 1e-12)
    within_limits(res, sc)
    true_scores(res, sc)


@pytest.mark.realtime
def test_realtime_huge_commands_at_50_hz_leave_the_run_standing(domain_id):
    """The issue's case: linear.x = 1e300 on a cmd_vel at 50 Hz for 1 s of a real-time run.
    It used to end the run with OverflowError in the agent; now the simulator clamps and
    counts, the agent keeps computing, the run ends on time with its table."""
    sc = realtime_scenario(duration=3.0)
    attacker = Attacker([("/a/cmd_vel", Twist, 0.02, lambda k: twist(1e300 if k < 50 else 1e6))])
    res = run_in_process(sc, RunOptions(domain=domain_id), on_nodes=attacker)
    assert res.times[-1] >= sc.duration
    assert res.clamped[0] > 10
    within_limits(res, sc)
    rep = score_poses(res.odom_times, res.odom_poses, res.names, sc)
    assert all(r.finite for r in rep.robots)


def test_1e300_odometry_flooded_at_20_khz_is_refused_and_reaches_nothing(paper, domain_id):
    """The issue's case: odometry with x = 1e300 flooded at ~20 kHz into /robot_1/odom
    ended the one-process run with OverflowError in the trail.  Now every such pose is
    refused (outside the world bound), counted, never reaches the law (the run is the
    headless one to 1e-9 m) nor the views (the trail stays inside the bound), and the run
    names the foreign source; robot_1's diagnostics go ERROR."""
    sc = paper.with_values(duration=3.0)
    bound = scenario_bound(sc)

    def odom(k):  # the simulator's frames, stamped at the current step: only the bound refuses it
        m = odom_msg(1e300 if k % 2 else -1e300, 0.5, 0.0, stamp_ns=int(attacker.sim.t * 1e9))
        m.child_frame_id = "robot_1/base_link"
        return m

    attacker = Attacker([("/robot_1/odom", Odometry, 0.001, odom)], burst=20)
    res = run_in_process(sc, RunOptions("lockstep", domain=domain_id, visualize=True), on_nodes=attacker)
    agent = attacker.agents[1]
    assert attacker.sent > 2000
    assert np.max(np.abs(res.poses[..., :2] - simulate(sc).poses[..., :2])) < 1e-9
    # the subscription keeps the last 10: many are overwritten before they are taken
    assert agent.refused["bound"] > 200 and agent.refused["bound"] <= attacker.sent
    assert res.agent_dropped[1] >= agent.refused["bound"]
    trail = agent.visual.trail.array()
    assert len(trail) > 10 and np.isfinite(trail).all() and bound.inside(trail).all()
    assert any(f.startswith("/robot_1/odom: ") and "/attacker" in f for f in res.foreign)
    assert agent.diagnostics.last.level == ERROR and "/robot_1/odom" in agent.diagnostics.last.message
    true_scores(res, sc)


@pytest.mark.realtime
def test_realtime_1e300_odometry_flood_stamped_now_leaves_the_run_standing(domain_id):
    """The issue's run: in real time, 1e300 odometry stamped with this computer's clock at
    ~20 kHz on b's odom ended the run with OverflowError (the trail) within a second.  Now
    the run ends on time, every such pose is refused by the bound, b's trail and pose stay
    inside it, every robot within its limits, the foreign source named."""
    import time

    sc = realtime_scenario(duration=3.0)
    bound = scenario_bound(sc)

    def odom(k):
        m = odom_msg(1e300 if k % 2 else -1e300, 0.5, 0.0, stamp_ns=time.time_ns())
        m.child_frame_id = "b/base_link"
        return m

    attacker = Attacker([("/b/odom", Odometry, 0.001, odom)], burst=20)
    res = run_in_process(sc, RunOptions(domain=domain_id, visualize=True), on_nodes=attacker)
    agent = attacker.agents[1]
    assert res.times[-1] >= sc.duration and agent.refused["bound"] > 200
    assert bound.contains(*agent.pose[:2]) and bound.inside(agent.visual.trail.array()).all()
    assert any(f.startswith("/b/odom: ") for f in res.foreign)
    within_limits(res, sc)
    assert all(r.finite for r in score_poses(res.odom_times, res.odom_poses, res.names, sc).robots)


def test_odometry_stamped_far_in_the_future_never_blinds_the_agent(paper, domain_id):
    """Odometry stamped 1e6 s ahead, 2 kHz on /robot_1/odom: each is refused as from the
    future and counted; none becomes the newest stamp, so no real message after it is out
    of order, and the lock-step run is the headless one."""
    sc = paper.with_values(duration=3.0)
    x, y, th = sc.initial_poses[1]
    attacker = Attacker([("/robot_1/odom", Odometry, 0.0005,
                          lambda k: odom_msg(x, y, th, stamp_ns=10**15 + k * 10**6))])
    res = run_in_process(sc, RunOptions("lockstep", domain=domain_id), on_nodes=attacker)
    agent = attacker.agents[1]
    assert attacker.sent > 100 and agent.refused["future"] > 100
    assert agent.out_of_order == 0
    assert np.max(np.abs(res.poses[..., :2] - simulate(sc).poses[..., :2])) < 1e-9


def _agent(ros, **extra):
    from formation_ros.nodes.agent import AgentNode

    return ros.add(AgentNode(context=ros.context, namespace="/r", parameter_overrides=params(
        **{**AGENT_PARAMS, "mode": "realtime", "diagnostics": True, **extra})))


def _odom_bytes(x, y, th, stamp_ns, frame="odom", child="r/base_link"):
    m = odom_msg(x, y, th, stamp_ns)
    m.header.frame_id, m.child_frame_id = frame, child
    return serialize_message(m)


def test_realtime_agent_refuses_each_implausible_pose_by_reason_and_keeps_the_real_ones(ros):
    """In real time, handed straight to the odometry callback: the real poses (50 Hz,
    0.5 m/s) around a future stamp, a foreign frame, a pose outside the world bound and a
    jump are all used; each bad one is counted under its reason and named in the
    diagnostics (WARN); a quaternion that is no rotation is dropped, one that is only off
    unit by 5 % is used, its yaw exact."""
    import time

    from formation_ros.core.health import assess

    agent = _agent(ros, world_bound=[-10.0, 10.0, -10.0, 10.0])
    now = time.time_ns()
    step = 20_000_000
    used = []
    real = lambda k: _odom_bytes(2.0 - 0.01 * k, 0.5, math.pi, now + k * step)  # noqa: E731
    half = lambda k: now + k * step - step // 2  # noqa: E731 - between two real poses
    bad = {"future": lambda k: _odom_bytes(2.0, 0.5, math.pi, now + 10**15),
           "frame": lambda k: _odom_bytes(2.0, 0.5, math.pi, half(k), frame="map"),
           "bound": lambda k: _odom_bytes(1e300, 0.5, math.pi, half(k)),
           "jump": lambda k: _odom_bytes(5.0, 0.5, math.pi, half(k))}
    agent._on_odom(real(0))
    agent.health_state()  # a report: what follows is new
    for k, (reason, make) in enumerate(bad.items(), start=1):
        agent._on_odom(make(k))
        agent._on_odom(real(k))
        used.append(agent.pose[0])
    assert used == pytest.approx([2.0 - 0.01 * k for k in range(1, 5)])  # every real pose, none of the bad
    assert agent.refused == {"future": 1, "frame": 1, "bound": 1, "jump": 1} and agent.out_of_order == 0
    health = assess(agent.health_state(), agent.law)
    assert health.level == WARN and all(f"1 {r}" in health.message for r in bad), health.message
    for w in (0.0, 1e300, 1e-200, 5e-324):  # no rotation: dropped
        m = odom_msg(2.0 - 0.05, 0.5, 0.0, now + 5 * step)
        m.pose.pose.orientation.z, m.pose.pose.orientation.w = 0.0, w
        agent._on_odom(serialize_message(m))
    assert agent.dropped == 4 and agent.pose[0] == pytest.approx(1.96)
    m = odom_msg(2.0 - 0.05, 0.5, 0.0, now + 5 * step)
    m.child_frame_id = "r/base_link"
    th = math.pi - 0.1  # within w_max of the last heading
    m.pose.pose.orientation.z, m.pose.pose.orientation.w = 1.05 * math.sin(th / 2), 1.05 * math.cos(th / 2)
    agent._on_odom(serialize_message(m))
    assert agent.pose[2] == pytest.approx(th, abs=1e-12)


def test_a_negative_clock_is_ignored_not_raised(ros):
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock

    agent = _agent(ros, mode="lockstep", use_sim_time=True)
    sub = agent._time_source._clock_sub
    sub.callback(Clock(clock=Time(sec=-5)))
    sub.callback(Clock(clock=Time(sec=3)))
    assert agent.clock_refused == 1 and agent.get_clock().now().nanoseconds == 3 * 10**9


@pytest.mark.realtime
def test_realtime_foreign_flood_is_degraded_in_the_run_and_error_in_the_diagnostics(domain_id):
    """2 kHz of valid commands from a second node on robot a's cmd_vel: the run's
    ``foreign`` names the topic and both nodes, robot a's diagnostics go ERROR."""
    sc = realtime_scenario(duration=3.0)
    attacker = Attacker([("/a/cmd_vel", Twist, 0.0005, lambda k: Twist())])
    res = run_in_process(sc, RunOptions(domain=domain_id), on_nodes=attacker)
    assert res.foreign == ["/a/cmd_vel: /a/agent, /attacker"]
    last = attacker.agents[0].diagnostics.last
    assert last.level == ERROR and "/a/cmd_vel: /a/agent, /attacker" in last.message
    assert attacker.agents[1].diagnostics.last.level != ERROR


FLOOD = textwrap.dedent("""
    import sys, rclpy
    from geometry_msgs.msg import Twist
    from rclpy.node import Node
    rclpy.init()
    node = Node(sys.argv[1], namespace=sys.argv[2])
    pub = node.create_publisher(Twist, sys.argv[3], 10)
    node.create_timer(float(sys.argv[4]), lambda: pub.publish(Twist()))
    print("up", flush=True)
    rclpy.spin(node)
""")


def _publisher(domain, name, namespace, topic, every=0.01):
    """A node of its own process publishing zero Twists on ``topic`` every ``every`` s."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    p = subprocess.Popen([sys.executable, "-c", FLOOD, name, namespace, topic, str(every)], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, start_new_session=True)
    assert p.stdout.readline().strip() == "up"
    return p


@pytest.mark.processes
def test_cli_run_with_a_foreign_flood_says_degraded_and_exits_3(tmp_path, domain_id, shm_clean):
    """The same flood from another process, against ``formation-ros run``: its header says
    DEGRADED and names the foreign source, its exit code is 3 (EXIT_DEGRADED)."""
    import yaml

    sc = realtime_scenario(duration=3.0)
    path = tmp_path / "rt.yaml"
    doc = {"/**": {"ros__parameters": {**{k: (list(v) if isinstance(v, tuple) else v) for k, v in {
        "target": [0.0, 0.0], "circle_radius": 0.5, "k_a": 20.0, "k_nu": 5.0, "control_point_offset": 0.05,
        "u_max": 1.0, "v_max": 1.0, "w_max": 20.0, "duration": 3.0, "robots": ["a", "b"],
        "mode": "realtime"}.items()}, "obstacles": {"x": [1.3], "y": [0.0], "radius": [0.3]}}},
        "simulator": {"ros__parameters": {"initial_poses": {
            "a": [2.5, 0.2, math.pi], "b": [2.5, -0.3, math.pi]}}}}
    path.write_text(yaml.safe_dump(doc))
    assert sc.names == ["a", "b"]
    flood = _publisher(domain_id, "intruder", "/", "/a/cmd_vel", every=0.0005)
    try:
        run = subprocess.run([sys.executable, "-m", "formation_ros.cli", "run", str(path), "-q",
                              "--domain", str(domain_id)], capture_output=True, text=True, timeout=120)
    finally:
        os.killpg(flood.pid, signal.SIGKILL)
        flood.wait()
    assert run.returncode == 3, run.stderr
    header = run.stdout.splitlines()[0]
    assert "DEGRADED: a foreign source drove the robots (/a/cmd_vel: /a/agent, /intruder)" in header, run.stdout
    assert "Traceback" not in run.stderr


@pytest.mark.processes
def test_a_node_killed_and_started_again_is_not_a_foreign_source(ros, domain_id, shm_clean):
    """SIGKILL leaves the dead node's endpoints in the graph (Fast DDS's lease): the topic
    has two publishers of /robot_0/agent for a while.  That is one source restarted: no
    warning, nothing foreign.  A node of another name then is one."""
    from formation_ros.nodes.graph import PublisherWatch

    probe = ros.probe("watcher")
    watch = PublisherWatch(probe, ["/robot_0/cmd_vel"], period=0.1)
    first = _publisher(domain_id, "agent", "/robot_0", "/robot_0/cmd_vel")
    try:
        poll(lambda: watch.check() or watch.sources["/robot_0/cmd_vel"], timeout=20, what="the first agent",
             between=lambda: ros.executor.spin_once(timeout_sec=0.05))
        os.killpg(first.pid, signal.SIGKILL)
        first.wait()
        again = _publisher(domain_id, "agent", "/robot_0", "/robot_0/cmd_vel")
        poll(lambda: probe.count_publishers("/robot_0/cmd_vel") == 2, timeout=20,
             what="the dead and the restarted agent's endpoints",
             between=lambda: ros.executor.spin_once(timeout_sec=0.05))
        for _ in range(5):
            ros.executor.spin_once(timeout_sec=0.1)
            watch.check()
        assert watch.warnings == 0 and watch.foreign == [], watch.sources
        other = _publisher(domain_id, "teleop", "/", "/robot_0/cmd_vel")
        poll(lambda: watch.check() or watch.foreign, timeout=20, what="the foreign source",
             between=lambda: ros.executor.spin_once(timeout_sec=0.05))
        assert watch.foreign == ["/robot_0/cmd_vel: /robot_0/agent, /teleop"] and watch.warnings == 1
    finally:
        for p in (first, locals().get("again"), locals().get("other")):
            if p is not None and p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
