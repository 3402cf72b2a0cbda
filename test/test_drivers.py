"""The agent against a robot driver that is not the package's simulator (written here, as
a team's own driver would be): best-effort odometry that starts at (0, 0, 0) where the
robot boots, TwistStamped commands, a motion-capture pose, stale and out-of-order
odometry, and the zero command when the agent stops."""
import math
import os
import signal
import subprocess
import sys
import time

import pytest
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from helpers import AGENT_PARAMS, odom_msg, params, poll, spin_for, wait_for
from nav_msgs.msg import Odometry
from rclpy.qos import QoSProfile, ReliabilityPolicy

from formation_ros.nodes.agent import AgentNode
from formation_ros.nodes.interfaces import QOS

BEST_EFFORT = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
#: The law for these tests: circle of 0.5 m (fast convergence), target off the origin.
LAW = dict(AGENT_PARAMS, circle_radius=0.5, target=[0.4, -0.2], **{"obstacles.x": [1.6], "obstacles.y": [-0.2]})
D = AGENT_PARAMS["control_point_offset"]


def stamp_now(node):
    return node.get_clock().now().to_msg()


def to_ns(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class Driver:
    """A unicycle robot driver: integrates the latest ``cmd_vel`` (Twist or TwistStamped)
    along exact arcs on a 50 Hz timer and publishes, stamped with the current time,
    ``odom`` relative to where it started (as a real robot's odometry: (0, 0, 0) at boot)
    and, with ``mocap``, its pose in the world frame as a motion-capture system would on
    ``/vrpn_mocap/<robot>/pose``.  Every command received is kept in ``cmds`` as (v, w)."""

    def __init__(self, ros, robot, start, odom_qos=BEST_EFFORT, cmd_type=Twist, cmd_qos=QOS, mocap=False,
                 odom=True, odom_offset=(0.0, 0.0)):
        self.node = ros.probe(f"driver_{robot}")
        self.start = start
        self.world = list(start)  # the true pose in the world frame (m, m, rad)
        self.v = self.w = 0.0
        self.cmds, self.cmd_msgs = [], []
        self.history = {}  # stamp ns -> true world pose at that stamp
        self.odom_offset = odom_offset
        self.node.create_subscription(cmd_type, f"/{robot}/cmd_vel", self._on_cmd, cmd_qos)
        self.odom_pub = self.node.create_publisher(Odometry, f"/{robot}/odom", odom_qos) if odom else None
        self.mocap_pub = self.node.create_publisher(PoseStamped, f"/vrpn_mocap/{robot}/pose", BEST_EFFORT) \
            if mocap else None
        self.robot = robot
        self.last = time.monotonic()
        self.node.create_timer(0.02, self._tick)

    def _on_cmd(self, msg):
        twist = msg.twist if isinstance(msg, TwistStamped) else msg
        self.v, self.w = twist.linear.x, twist.angular.z
        self.cmds.append((self.v, self.w))
        self.cmd_msgs.append(msg)

    def odom_pose(self):
        """The true pose in the odometry frame (origin = the start pose)."""
        x0, y0, t0 = self.start
        dx, dy = self.world[0] - x0, self.world[1] - y0
        c, s = math.cos(t0), math.sin(t0)
        return c * dx + s * dy + self.odom_offset[0], -s * dx + c * dy + self.odom_offset[1], self.world[2] - t0

    def _tick(self):
        now = time.monotonic()
        dt, self.last = now - self.last, now
        x, y, th = self.world
        a = self.w * dt
        chord = self.v * dt * (1.0 if a == 0 else math.sin(a / 2) / (a / 2))
        self.world = [x + chord * math.cos(th + a / 2), y + chord * math.sin(th + a / 2), th + a]
        stamp = stamp_now(self.node)
        self.history[to_ns(stamp)] = tuple(self.world)
        if self.odom_pub is not None:
            m = odom_msg(*self.odom_pose())
            m.header.stamp = stamp
            m.child_frame_id = f"{self.robot}/base_footprint"
            self.odom_pub.publish(m)
        if self.mocap_pub is not None:
            p = PoseStamped()
            p.header.stamp, p.header.frame_id = stamp, "world"
            p.pose.position.x, p.pose.position.y = self.world[0], self.world[1]
            p.pose.orientation.z, p.pose.orientation.w = math.sin(self.world[2] / 2), math.cos(self.world[2] / 2)
            self.mocap_pub.publish(p)

    def radius_error(self, target, radius):
        x, y, th = self.world
        return abs(math.hypot(x + D * math.cos(th) - target[0], y + D * math.sin(th) - target[1]) - radius)


START = (-0.3, 1.3, -math.pi / 2 + 0.3)


@pytest.mark.realtime
@pytest.mark.parametrize("case", ["odom_offset_best_effort_twist_stamped", "mocap_pose"])
def test_agent_drives_a_foreign_driver_to_the_circle(ros, case):
    """Best-effort odometry from (0, 0, 0) with the start pose as odom_origin and
    TwistStamped commands; or the pose from a motion-capture topic (the driver's
    odometry is then 5 m off, to show that it is not used)."""
    mocap = case == "mocap_pose"
    over = dict(LAW, mode="realtime", control_rate=50.0)
    if mocap:
        over.update(pose_source="world_pose", world_pose_topic="/vrpn_mocap/{robot}/pose")
    else:
        over.update(odom_origin=list(START), cmd_vel_type="twist_stamped")
    agent = ros.add(AgentNode(context=ros.context, namespace="/r", parameter_overrides=params(**over)))
    driver = Driver(ros, "r", START, cmd_type=Twist if mocap else TwistStamped, mocap=mocap,
                    odom_offset=(5.0, 0.0) if mocap else (0.0, 0.0))
    ex = ros.executor
    assert agent.pose_sub.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT  # matches both kinds
    wait_for(ex, lambda: agent.pose is not None, what="the agent's first pose")
    x, y, th = agent.pose
    wx, wy, wth = driver.history[to_ns(agent._stamp)]
    assert (x, y) == pytest.approx((wx, wy), abs=1e-9)  # the world pose, not the odometry's
    assert math.cos(th - wth) == pytest.approx(1.0, abs=1e-12)
    target = LAW["target"]
    wait_for(ex, lambda: driver.radius_error(target, 0.5) < 2e-3, timeout=30.0,
             what="the driven robot on the circle around the target (world frame)")
    assert driver.cmds and all(abs(v) <= 1.0 + 1e-12 and abs(w) <= 20.0 + 1e-12 for v, w in driver.cmds)
    if not mocap:
        msg = driver.cmd_msgs[-1]
        assert isinstance(msg, TwistStamped) and to_ns(msg.header.stamp) > 0
        assert msg.header.frame_id == "r/base_footprint"  # the odometry's child frame
    assert agent.stale == agent.out_of_order == agent.dropped == 0


@pytest.mark.realtime
def test_reliable_odometry_and_reliable_commands_match_too(ros):
    """The default subscription (best effort in real time) also matches a reliable
    publisher, and a driver whose cmd_vel subscription is best effort gets the commands."""
    agent = ros.add(AgentNode(context=ros.context, namespace="/r", parameter_overrides=params(
        **LAW, mode="realtime", odom_origin=list(START))))
    driver = Driver(ros, "r", START, odom_qos=QOS, cmd_qos=BEST_EFFORT)
    wait_for(ros.executor, lambda: len(driver.cmds) >= 10, what="commands over reliable odometry")
    assert agent.pose_sub.get_publisher_count() == 1


def test_stale_and_out_of_order_odometry_is_ignored_and_counted(ros):
    agent = ros.add(AgentNode(context=ros.context, namespace="/r", parameter_overrides=params(
        **AGENT_PARAMS, mode="realtime", control_rate=50.0, odom_timeout=0.5)))
    probe = ros.probe()
    cmds = []
    probe.create_subscription(Twist, "/r/cmd_vel", lambda m: cmds.append((m.linear.x, m.angular.z)), QOS)
    pub = probe.create_publisher(Odometry, "/r/odom", QOS)
    ex = ros.executor
    wait_for(ex, lambda: pub.get_subscription_count() >= 1 and agent.cmd_pub.get_subscription_count() >= 1,
             what="discovery")

    def odom(x, age):
        """Odometry at (x, 0.5, pi) stamped ``age`` seconds before now."""
        now = to_ns(stamp_now(probe))
        return odom_msg(x, 0.5, math.pi, now - int(age * 1e9))

    for _ in range(3):  # a replayed recording: stamps seconds old
        pub.publish(odom(2.0, 10.0))
    wait_for(ex, lambda: agent.stale == 3, what="three stale messages counted")
    spin_for(ex, 0.2)
    assert agent.pose is None and cmds == []  # never acted on
    pub.publish(odom(2.0, 0.0))
    wait_for(ex, lambda: agent.pose == (2.0, 0.5, pytest.approx(math.pi)) and len(cmds) >= 1, what="a fresh one")
    pub.publish(odom(2.5, 0.3))  # older than the newest seen, though not stale
    wait_for(ex, lambda: agent.out_of_order == 1, what="the out-of-order message counted")
    assert agent.pose[0] == 2.0
    pub.publish(odom(1.97, 0.0))  # 3 cm on: within the robot's limits (a jump would be refused)
    wait_for(ex, lambda: agent.pose[0] == 1.97, what="newer odometry accepted again")
    assert agent.stale == 3 and agent.out_of_order == 1 and agent.dropped == 0


def test_lockstep_ignores_out_of_order_stamps_but_not_old_ones(ros):
    """Lock-step stamps are simulated time: no age limit, only the order counts."""
    agent = ros.add(AgentNode(context=ros.context, namespace="/r", parameter_overrides=params(
        **AGENT_PARAMS, mode="lockstep")))
    probe = ros.probe()
    cmds = []
    probe.create_subscription(Twist, "/r/cmd_vel", lambda m: cmds.append(m.linear.x), QOS)
    pub = probe.create_publisher(Odometry, "/r/odom", QOS)
    ex = ros.executor
    wait_for(ex, lambda: pub.get_subscription_count() >= 1 and agent.cmd_pub.get_subscription_count() >= 1,
             what="discovery")
    pub.publish(odom_msg(2.0, 0.5, math.pi, 2_000_000_000))  # 2 s of simulated time: "old" by the wall clock
    pub.publish(odom_msg(2.1, 0.5, math.pi, 1_000_000_000))
    pub.publish(odom_msg(2.2, 0.5, math.pi, 3_000_000_000))
    wait_for(ex, lambda: len(cmds) == 2 and agent.out_of_order == 1, what="two answers, one ignored")
    assert agent.pose[0] == 2.2 and agent.stale == 0


# -- the zero command when the agent stops (its own process) -------------------------------

AGENT_SCRIPT_FAILING = """
import sys
from formation_ros.nodes.agent import AgentNode
from formation_ros.nodes.process import run_node

class FailingAgent(AgentNode):
    def _apply_parameters(self, new, changed):
        raise RuntimeError("an error while applying a parameter change")

sys.exit(run_node(FailingAgent, on_stop=lambda node: node.stop_robot(), prog="agent"))
"""


def start_agent(domain_id, tmp_path, how, extra=()):
    from formation_ros.runner import executable

    cfg = tmp_path / "agent.yaml"
    values = dict(LAW, mode="realtime", control_rate=50.0, odom_origin=list(START), cmd_vel_type="twist_stamped")
    lines = ["/**:", "  ros__parameters:"]
    for k, v in values.items():
        lines.append(f"    {k}: {v!r}".replace("'", '"'))
    cfg.write_text("\n".join(lines) + "\n")
    cmd = executable("agent") if how != "error" else [sys.executable, "-c", AGENT_SCRIPT_FAILING]
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    env.pop("PYTHONWARNINGS", None)
    return subprocess.Popen(cmd + ["--ros-args", "--params-file", str(cfg), "-r", "__ns:=/r", *extra], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.processes
@pytest.mark.realtime
@pytest.mark.parametrize("how", ["SIGINT", "SIGTERM", "error"])
def test_the_last_command_a_driver_gets_from_a_stopping_agent_is_zero(ros, domain_id, tmp_path, how, shm_clean):
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    driver = Driver(ros, "r", START, cmd_type=TwistStamped)
    ex = ros.executor
    agent = start_agent(domain_id, tmp_path, how)
    try:
        wait_for(ex, lambda: sum(1 for c in driver.cmds if c != (0.0, 0.0)) >= 10 or agent.poll() is not None,
                 timeout=60.0, what="the agent process driving the robot")
        assert agent.poll() is None, agent.communicate()
        assert abs(driver.cmds[-1][0]) > 1e-3  # it is driving
        if how == "error":
            client = AsyncParameterClient(driver.node, "/r/agent")
            wait_for(ex, client.services_are_ready, timeout=30.0, what="the agent's parameter services")
            client.set_parameters([Parameter("k_a", value=10.0)])
        else:
            agent.send_signal(getattr(signal, how))
        wait_for(ex, lambda: agent.poll() is not None, timeout=30.0, what="the agent process to exit")
        spin_for(ex, 0.3)  # anything still in flight
        out, err = agent.communicate(timeout=10)
    finally:
        if agent.poll() is None:
            agent.kill()
            agent.wait()
    if how == "error":
        assert agent.returncode == 1 and "an error while applying a parameter change" in err
    else:
        assert agent.returncode == 0 and "Traceback" not in err, err
    assert "DeprecationWarning" not in err, err
    assert driver.cmds[-1] == (0.0, 0.0)
    assert isinstance(driver.cmd_msgs[-1], TwistStamped) and to_ns(driver.cmd_msgs[-1].header.stamp) > 0
    assert sum(1 for c in driver.cmds if c != (0.0, 0.0)) >= 10
