"""Attacks on a running loop (issue 11): an attacker node joins a run in this process and
publishes non-finite, huge-but-finite and stale messages, and floods, on the robots'
topics.  Every run must finish (no callback raises), act on nothing non-finite, keep every
robot within its limits, warn about the second publisher, and end with scores that are
true: recomputed here by hand from the simulator's own trajectory."""
from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import Twist
from helpers import odom_msg, realtime_scenario
from nav_msgs.msg import Odometry
from rclpy.node import Node

from formation_ros.core.metrics import score_poses
from formation_ros.core.simulation import simulate
from formation_ros.nodes.interfaces import QOS
from formation_ros.runner import RunOptions, run_in_process


class Attacker:
    """A node in the run's executor: ``every`` seconds it publishes ``make()`` on ``topic``
    (a list of such streams); what robot topics answer is collected in ``seen``."""

    def __init__(self, streams, watch=()):
        self.streams, self.watch = streams, watch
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
        if not self.sim.done:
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
