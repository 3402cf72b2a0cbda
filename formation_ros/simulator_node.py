"""Kinematic unicycle simulator: hosts any number of robots over the topics a real driver uses.

Per robot ``<r>``: subscribes ``/<r>/cmd_vel`` (geometry_msgs/Twist), publishes
``/<r>/odom`` (nav_msgs/Odometry, frame ``odom``, child ``<r>/base_link``, pose and the
held twist).  The unicycle (eq. 1) is integrated exactly along arcs.

Modes (parameter ``mode``):

- ``realtime``: a wall-clock timer at ``simulation_rate`` integrates the latest
  commands; a command older than ``cmd_timeout`` stops its robot (like turtlesim);
  odometry goes out at ``odom_rate``.
- ``lockstep``: simulated time.  Each step publishes ``/clock`` and every robot's
  odometry, waits for one command from every agent, then advances one control period
  (``simulation_rate / control_rate`` exact arcs).  The trajectory is then the same on
  any machine at any load.  An agent that does not answer within ``step_timeout``
  (wall time) is stopped for that step, with a warning, and not waited for again until
  it answers.

A command with a NaN or infinite field is dropped and counted (a warning once per
robot, the counts at shutdown).  The run ends after ``duration``: the node sets
``done``, writes ``trajectory_file`` if one is set, and its ``main`` exits.

``ros2 run formation_ros simulator --ros-args --params-file config/paper.yaml``
"""
from __future__ import annotations

import math
import time

import numpy as np
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from builtin_interfaces.msg import Time as TimeMsg
from rosgraph_msgs.msg import Clock

from .agent_node import QOS
from .ros_params import declare_keys, read_values
from .scenario import (
    SHARED_KEYS, SIMULATOR_KEYS, ScenarioError, check_robot_names, check_value, substeps_of,
)
from .unicycle import integrate_arc, integrate_period, yaw_to_quaternion

__all__ = ["SimulatorNode", "main", "SIM_KEYS"]

SIM_KEYS = {
    **{k: SHARED_KEYS[k] for k in ("robots", "control_rate", "duration", "mode")},
    **{k: v for k, v in SIMULATOR_KEYS.items() if "<" not in k},
}
#: Wall time (s) after which a step's odometry is sent again to the agents that have
#: not answered (they answer each stamp once), in case it went out before they matched.
RESEND_AFTER = 0.5
#: /recorder/ready: latched, so a simulator that starts later still gets it.
READY_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


class SimulatorNode(Node):
    """The simulator.  Usual :class:`rclpy.node.Node` keywords (``context``,
    ``parameter_overrides``, ...); its parameters are read once, at construction."""

    def __init__(self, node_name: str = "simulator", **kwargs):
        super().__init__(node_name, **kwargs)
        declare_keys(self, SIM_KEYS, read_only=True)
        v = read_values(self, SIM_KEYS)
        for name in SIM_KEYS:
            if name not in v:
                raise ScenarioError(name, "is required")
            v[name] = check_value(name, SIM_KEYS[name], v[name])
        names = list(v["robots"])
        check_robot_names(names)
        pose_key = SIMULATOR_KEYS["initial_poses.<robot>"]
        declare_keys(self, {f"initial_poses.{r}": pose_key for r in names}, read_only=True)
        poses = read_values(self, [f"initial_poses.{r}" for r in names])
        for r in names:
            if f"initial_poses.{r}" not in poses:
                raise ScenarioError(f"simulator.initial_poses.{r}", "is required for every robot")
        self.names = names
        self.n = len(names)
        self.poses = np.array([check_value(f"initial_poses.{r}", pose_key, poses[f"initial_poses.{r}"])
                               for r in names], dtype=float)
        self.mode = v["mode"]
        self.substeps = substeps_of(v["simulation_rate"], v["control_rate"])
        self.dt = 1.0 / v["simulation_rate"]
        self.control_period = 1.0 / v["control_rate"]
        self.total_steps = int(round(v["duration"] * v["control_rate"]))
        self.duration = v["duration"]
        self.cmd_timeout = v["cmd_timeout"]
        self.odom_period = 1.0 / v["odom_rate"]
        self.step_timeout = v["step_timeout"]
        self.trajectory_file = v["trajectory_file"]
        self.wait_subscribers = v["wait_subscribers"]
        self.recorder_expected = v["wait_for_recorder"] or v["wait_subscribers"] > 1
        self.hold = v["wait_for_recorder"]  # until /recorder/ready arrives
        if self.hold:
            from std_msgs.msg import String

            self.create_subscription(String, "/recorder/ready", self._on_recorder_ready, READY_QOS)

        self.cmd = np.zeros((self.n, 2))
        self.cmd_rx = np.full(self.n, -math.inf)  # monotonic time of each robot's last command
        self.dropped = np.zeros(self.n, dtype=int)
        self.odom_sent = [0] * self.n  # odometry messages published per robot
        self.step = 0
        self.t = 0.0
        self.done = False
        self.started = False
        self.wall_started = self.wall_finished = None  # monotonic times of the first step and the end
        self._times = [0.0]
        self._hist = [self.poses.copy()]
        self._answered = np.zeros(self.n, dtype=bool)
        self._absent: set[int] = set()
        self._pending = self.n
        self._step_t0 = 0.0
        self._last_send = 0.0
        self._created = time.monotonic()
        self._last_tick = None
        self._last_odom_t = -math.inf
        self._odom_stamps: list[int] = []  # ns, one per odometry publication to every robot
        self._odom_poses: list[np.ndarray] = []

        self.odom_pubs = [self.create_publisher(Odometry, f"/{r}/odom", QOS) for r in names]
        self._odom_msgs = []
        for r in names:
            msg = Odometry()
            msg.header.frame_id = "odom"
            msg.child_frame_id = f"{r}/base_link"
            self._odom_msgs.append(msg)
        self.cmd_subs = [
            self.create_subscription(Twist, f"/{r}/cmd_vel", lambda m, i=i: self._on_cmd(i, m), QOS)
            for i, r in enumerate(names)]
        if self.mode == "lockstep":
            self.clock_pub = self.create_publisher(Clock, "/clock", QOS)
            self.timer = self.create_timer(0.02, self._lockstep_watchdog)
        else:
            self.timer = self.create_timer(self.dt, self._realtime_tick)
        self.get_logger().info(
            f"{self.n} robots, {self.mode}, {self.duration:g} s, "
            f"{1 / self.dt:g} Hz integration, {1 / self.control_period:g} Hz control")

    # -- commands ----------------------------------------------------------------------
    def _on_cmd(self, i: int, msg: Twist) -> None:
        lin, ang = msg.linear, msg.angular
        v, w = lin.x, ang.z
        if not (math.isfinite(v) and math.isfinite(w) and math.isfinite(lin.y) and math.isfinite(lin.z)
                and math.isfinite(ang.x) and math.isfinite(ang.y)):
            self.dropped[i] += 1
            if self.dropped[i] == 1:
                self.get_logger().warning(
                    f"{self.names[i]}: dropped a cmd_vel with a non-finite field (counting further drops)")
            return
        if self.done:
            return
        self.cmd[i] = (v, w)
        if self.mode == "realtime":
            self.cmd_rx[i] = time.monotonic()
        elif self.started and not self._answered[i]:
            self._answered[i] = True
            if i in self._absent:
                self._absent.discard(i)
                self.get_logger().info(f"{self.names[i]}: its agent answers again")
            else:
                self._pending -= 1
            if self._pending == 0:
                self._advance()

    # -- lock-step ---------------------------------------------------------------------
    def _on_recorder_ready(self, msg) -> None:
        if self.hold:
            self.hold = False
            self.get_logger().info(f"recorder ready: {msg.data}")

    def peers_ready(self) -> list[str]:
        """Robots whose agent (and recorder, see ``wait_subscribers``) is not yet matched
        on odom and cmd_vel."""
        return [r for r, pub, sub in zip(self.names, self.odom_pubs, self.cmd_subs)
                if pub.get_subscription_count() < self.wait_subscribers or sub.get_publisher_count() < 1]

    def _try_start(self, now: float) -> bool:
        """Start once every agent is matched (or ``step_timeout`` has passed, with a
        warning) and nothing holds the start (``hold``: a recorder getting ready)."""
        if self.started:
            return True
        missing = self.peers_ready()
        if (missing or self.hold) and now - self._created < self.step_timeout:
            return False
        if missing:
            self.get_logger().warning(
                f"starting without agents for {', '.join(missing)} (not matched in {self.step_timeout:g} s)")
        if self.hold:
            self.get_logger().warning(f"starting without the recorder (not ready in {self.step_timeout:g} s)")
            self.hold = False
        self.started, self.wall_started = True, now
        return True

    def _lockstep_watchdog(self) -> None:
        if self.done:
            return
        now = time.monotonic()
        if not self.started:
            if self._try_start(now):
                self._publish_step()
            return
        waiting = [j for j in range(self.n) if not self._answered[j] and j not in self._absent]
        if not waiting:
            return
        if now - self._step_t0 > self.step_timeout:
            self.get_logger().warning(
                f"step {self.step}: no command from {', '.join(self.names[j] for j in waiting)} "
                f"within {self.step_timeout:g} s: stopped for this step, not waited for until it answers")
            self._absent.update(waiting)
            self._advance()
        elif now - self._last_send > RESEND_AFTER:
            self._publish_odom(waiting)
            self._last_send = now

    def _publish_step(self) -> None:
        clock = Clock()
        clock.clock = self._stamp()
        self.clock_pub.publish(clock)
        self._answered[:] = False
        self._pending = self.n - len(self._absent)  # answers still awaited this step
        self._step_t0 = self._last_send = time.monotonic()
        self._publish_odom(range(self.n))

    def _advance(self) -> None:
        for j in range(self.n):
            if not self._answered[j]:
                self.cmd[j] = 0.0
        period = integrate_period(self.poses, self.cmd[:, 0].copy(), self.cmd[:, 1].copy(),
                                  self.dt, self.substeps)
        self.poses = period[-1]
        self._hist.extend(period)
        self.step += 1
        self.t = self.step * self.control_period
        self._times.extend([0.0] * self.substeps)  # lock-step times are k * dt, set in trajectory()
        if self.step >= self.total_steps:
            self.cmd[:] = 0.0
            self._publish_step()
            self._finish()
        else:
            self._publish_step()

    # -- real time ---------------------------------------------------------------------
    def _realtime_tick(self) -> None:
        if self.done:
            return
        now = time.monotonic()
        if not self._try_start(now):
            return
        dt = self.dt if self._last_tick is None else min(now - self._last_tick, self.cmd_timeout)
        self._last_tick = now
        stale = now - self.cmd_rx > self.cmd_timeout
        self.cmd[stale] = 0.0
        self.poses = integrate_arc(self.poses, self.cmd[:, 0], self.cmd[:, 1], dt)
        self.t += dt
        self._times.append(self.t)
        self._hist.append(self.poses)
        if self.t - self._last_odom_t >= self.odom_period - 1e-9:
            self._last_odom_t = self.t
            self._publish_odom(range(self.n))
        if self.t >= self.duration:
            self.cmd[:] = 0.0
            self._finish()

    # -- output ------------------------------------------------------------------------
    def _stamp(self) -> TimeMsg:
        if self.mode == "lockstep":
            sec, nanosec = divmod(int(round(self.t * 1e9)), 1_000_000_000)
            return TimeMsg(sec=sec, nanosec=nanosec)
        return self.get_clock().now().to_msg()

    def _publish_odom(self, which) -> None:
        stamp = self._stamp()
        if len(which) == self.n:  # the odometry stream, as any subscriber sees it (not resends)
            ns = stamp.sec * 1_000_000_000 + stamp.nanosec
            if not self._odom_stamps or ns != self._odom_stamps[-1]:
                self._odom_stamps.append(ns)
                self._odom_poses.append(self.poses.copy())
        poses, cmds = self.poses.tolist(), self.cmd.tolist()
        for i in which:
            self.odom_sent[i] += 1
            x, y, th = poses[i]
            msg = self._odom_msgs[i]  # reused: publish() serialises at once
            msg.header.stamp = stamp
            pose = msg.pose.pose
            pose.position.x, pose.position.y = x, y
            o = pose.orientation  # x, y stay 0: a rotation about z
            _, _, o.z, o.w = yaw_to_quaternion(th)
            twist = msg.twist.twist
            twist.linear.x, twist.angular.z = cmds[i]
            self.odom_pubs[i].publish(msg)

    def trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """``times (T,)`` s and ``poses (T, n, 3)`` so far (lock-step times are ``k dt``)."""
        poses = np.stack(self._hist)
        if self.mode == "lockstep":
            times = np.arange(len(poses)) * self.dt
        else:
            times = np.array(self._times)
        return times, poses

    def odometry(self) -> tuple[np.ndarray, np.ndarray]:
        """The published odometry stream: ``times (K,)`` s from the first stamp, ``poses (K, n, 3)``.

        This is what a recording of the run holds, so it is what runs are scored on."""
        stamps = np.array(self._odom_stamps, dtype=np.int64)
        times = (stamps - stamps[0]) * 1e-9 if len(stamps) else np.zeros(0)
        return times, np.array(self._odom_poses).reshape(-1, self.n, 3)

    def _finish(self) -> None:
        self.done = True
        self.wall_finished = time.monotonic()
        times, poses = self.trajectory()
        self.get_logger().info(f"run finished: {self.t:.3f} s simulated, {len(times)} samples")
        if self.trajectory_file:
            odom_times, odom_poses = self.odometry()
            np.savez(self.trajectory_file, times=times, poses=poses, names=np.array(self.names),
                     dropped=self.dropped, odom_times=odom_times, odom_poses=odom_poses)

    def drop_summary(self) -> str:
        return ", ".join(f"{r}: {c}" for r, c in zip(self.names, self.dropped) if c)

    def destroy_node(self):
        if self.dropped.any():
            self.get_logger().warning(f"dropped cmd_vel with non-finite fields: {self.drop_summary()}")
        return super().destroy_node()


def _done_and_delivered(node: SimulatorNode) -> bool:
    """The run is over and its last messages were acknowledged by every subscriber
    (or 2 s passed): then the process may exit without losing them."""
    if not node.done:
        return False
    from .ros_main import wait_delivered

    # a recorder must get the last messages; agents need nothing more once the run is over
    wait_delivered(list(node.odom_pubs) + ([node.clock_pub] if node.mode == "lockstep" else []),
                   2.0 if node.recorder_expected else 0.2)
    return True


def main(args=None) -> int:
    """Entry point of ``ros2 run formation_ros simulator``; exits when the run ends."""
    from .ros_main import run_node

    return run_node(SimulatorNode, args, until=_done_and_delivered)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
