"""One agent per robot: odometry in, the paper's law, ``cmd_vel`` and the control point's pose out.

In the robot's namespace (e.g. ``/robot_0``): subscribes ``odom`` (nav_msgs/Odometry),
publishes ``cmd_vel`` (geometry_msgs/Twist: ``linear.x`` = v [m/s], ``angular.z`` = w
[rad/s]) and ``pose`` (geometry_msgs/PoseStamped of the control point q, heading theta).
It needs nothing but its own odometry and the target/obstacle parameters.

Modes (parameter ``mode``):

- ``realtime``: a timer at ``control_rate`` turns the latest odometry into a command.
  With no odometry for ``odom_timeout`` seconds it publishes one zero Twist and waits;
  it resumes when odometry comes back.  The pose it acts on is ``age`` old (its stamp
  against this node's clock) and came over a link of latency ``L`` (its stamp against
  its arrival): with ``delay_compensation`` it is predicted forward to ``now + L``, when
  the command will act (the way back taken as long as the way here), from the commands
  sent (:mod:`formation_ros.core.prediction`); a pose older than ``max_pose_age`` gives a
  zero command and a warning instead.
- ``lockstep``: it answers each new odometry message (by stamp) with one command, at
  once; time is the simulator's ``/clock`` (``use_sim_time``).

``ros2 run formation_ros agent --ros-args --params-file config/paper.yaml -r __ns:=/robot_0``
"""
from __future__ import annotations

import math
import time

import numpy as np
from geometry_msgs.msg import PoseStamped, Twist
from nav_msgs.msg import Odometry
from rclpy.node import Node

from ..core.law import control_one, control_point, side_sign
from ..core.prediction import CommandLog, predict
from ..core.schema import AGENT_KEYS, law_from_valid
from ..core.unicycle import yaw_to_quaternion
from .interfaces import CMD_QOS, ODOM_QOS, POSE_QOS, odom_pose, stamp_ns
from .params import LiveParameters, load_parameters

__all__ = ["AgentNode", "main", "AGENT_KEYS"]


class AgentNode(Node):
    """The agent of one robot.  Construct with the usual :class:`rclpy.node.Node` keywords
    (``context``, ``namespace``, ``cli_args``, ``parameter_overrides``)."""

    def __init__(self, node_name: str = "agent", **kwargs):
        super().__init__(node_name, **kwargs)
        values = load_parameters(self, AGENT_KEYS)  # raises ScenarioError with the field
        self.law = law_from_valid(values)
        self.mode = values["mode"]
        self.odom_timeout = values["odom_timeout"]
        self.max_pose_age = values["max_pose_age"]
        self.delay_compensation = values["delay_compensation"]
        self.log = CommandLog()  # realtime: the commands sent, for delay compensation
        self.pose_age = 0.0  # realtime: age (s) of the pose the last command was computed on
        self.link_latency = 0.0  # realtime: stamp-to-arrival time (s) of the latest odometry
        self.stale_steps = 0  # realtime: control periods with a pose older than max_pose_age

        self.pose = None  # latest (x, y, theta) from odometry (m, m, rad)
        self.sign = None  # side sign per obstacle, fixed from the first control point
        self.last_odom_rx = None  # rclpy Time of the latest odometry (this node's clock)
        self.stopped = False  # realtime: a zero Twist was sent for stale odometry
        self.dropped = 0  # odometry messages with a non-finite field
        self.commands_sent = 0
        self.first_command_at = self.last_command_at = None  # monotonic s, for rate measurements
        self._frame = "odom"
        self._stamp = None
        self._answered = None  # lockstep: stamp (ns) of the last odometry answered

        self._cmd_msg, self._pose_msg = Twist(), PoseStamped()
        self.cmd_pub = self.create_publisher(Twist, "cmd_vel", CMD_QOS)
        self.pose_pub = self.create_publisher(PoseStamped, "pose", POSE_QOS)
        self.create_subscription(Odometry, "odom", self._on_odom, ODOM_QOS)
        self.timer = None
        self._start_timer(values["control_rate"])
        self.parameters = LiveParameters(self, AGENT_KEYS, values, self._apply_parameters)

    # -- parameters --------------------------------------------------------------
    def _start_timer(self, rate: float) -> None:
        if self.timer is not None:
            self.destroy_timer(self.timer)
            self.timer = None
        if self.mode == "realtime":
            self.timer = self.create_timer(1.0 / rate, self._on_timer)

    def _apply_parameters(self, new: dict, changed: list[str]) -> None:
        """A validated live change (see :class:`LiveParameters`): applied at once."""
        law = law_from_valid(new)
        geometry_changed = not law.same_geometry(self.law)
        rate_changed = "control_rate" in changed or new["mode"] != self.mode
        self.law = law
        self.mode, self.odom_timeout = new["mode"], new["odom_timeout"]
        self.max_pose_age, self.delay_compensation = new["max_pose_age"], new["delay_compensation"]
        if geometry_changed and self.pose is not None:
            self.sign = self._side_sign(self.pose)  # new problem: sides from where the robot is now
        if rate_changed:
            self._start_timer(new["control_rate"])
        self.get_logger().info("parameters updated: " + ", ".join(changed))

    # -- control -------------------------------------------------------------------
    def _side_sign(self, pose) -> list[float]:
        """The side sign row (one entry per obstacle) from the control point at ``pose``."""
        q = control_point(np.array([pose]), self.law.control_point_offset)
        return side_sign(q, self.law.target, self.law.obstacle_centers)[0].tolist()

    def _on_odom(self, msg: Odometry) -> None:
        pose = odom_pose(msg)
        if pose is None:
            self.dropped += 1
            self.get_logger().warning("dropped odometry with a non-finite field (counting further drops)",
                                      once=True)
            return
        self.pose = pose
        self._frame = msg.header.frame_id or "odom"
        self._stamp = msg.header.stamp
        if self.sign is None:
            self.sign = self._side_sign(pose)
        if self.mode == "lockstep":
            stamp = stamp_ns(msg.header.stamp)
            if stamp != self._answered:
                self._answered = stamp
                self.publish_command()
            return
        self.last_odom_rx = self.get_clock().now()
        # the link's latency, measured on this message: its stamp against its arrival
        self.link_latency = max(0.0, self.last_odom_rx.nanoseconds * 1e-9 - stamp_ns(msg.header.stamp) * 1e-9)
        if self.stopped:
            self.stopped = False
            self.get_logger().info("odometry is back: resuming")

    def _on_timer(self) -> None:
        if self.pose is None:
            return
        now = self.get_clock().now()
        silent = (now - self.last_odom_rx).nanoseconds * 1e-9
        if silent > self.odom_timeout:
            if not self.stopped:
                self.stopped = True
                self.cmd_pub.publish(Twist())
                self.get_logger().warning(
                    f"no odometry for {silent:.2f} s (> odom_timeout {self.odom_timeout:g} s): stopped, waiting")
            return
        now_s = now.nanoseconds * 1e-9
        stamp_s = stamp_ns(self._stamp) * 1e-9
        if stamp_s == 0.0:  # an unstamped pose: its age is unknown
            self.get_logger().warning("odometry carries no stamp: max_pose_age and delay compensation "
                                      "cannot apply", once=True)
            stamp_s = now_s
        age = max(0.0, now_s - stamp_s)  # a stamp from the future (clock skew): taken as fresh
        self.pose_age = age
        if age > self.max_pose_age:
            self.stale_steps += 1
            self.cmd_pub.publish(Twist())
            self.log.add(now_s, 0.0, 0.0)
            self.get_logger().warning(
                f"the pose is {age:.3f} s old (> max_pose_age {self.max_pose_age:g} s): commanding zero",
                throttle_duration_sec=1.0)
            return
        pose = self.pose
        delay = min(self.link_latency, age)  # the way back is taken to be as long as the way here
        if self.delay_compensation and age > 0.0:
            pose = predict(pose, stamp_s, now_s + delay, self.log, delay)
        v, w = self.publish_command(pose)
        self.log.add(now_s, v, w)

    def publish_command(self, pose=None) -> tuple[float, float]:
        """Compute the law on ``pose`` (default: the latest measured one) and publish
        ``cmd_vel`` and ``pose`` (the measured control point); returns ``(v, w)``."""
        x, y, th = self.pose if pose is None else pose
        v, w, qx, qy = control_one(x, y, th, self.sign, self.law)
        if pose is not None:
            x, y, th = self.pose
            d = self.law.control_point_offset
            qx, qy = x + d * math.cos(th), y + d * math.sin(th)
        cmd = self._cmd_msg  # reused: publish() serialises at once
        cmd.linear.x, cmd.angular.z = v, w
        self.cmd_pub.publish(cmd)
        self.commands_sent += 1
        self.last_command_at = time.monotonic()
        if self.first_command_at is None:
            self.first_command_at = self.last_command_at
        msg = self._pose_msg
        msg.header.frame_id = self._frame
        msg.header.stamp = self._stamp
        msg.pose.position.x, msg.pose.position.y = qx, qy
        _, _, msg.pose.orientation.z, msg.pose.orientation.w = yaw_to_quaternion(th)
        self.pose_pub.publish(msg)
        return v, w

    def destroy_node(self):
        if self.dropped:
            self.get_logger().warning(f"dropped {self.dropped} odometry message(s) with non-finite fields")
        return super().destroy_node()


def main(args=None) -> int:
    """Entry point of ``ros2 run formation_ros agent``."""
    from .process import run_node

    return run_node(AgentNode, args)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
